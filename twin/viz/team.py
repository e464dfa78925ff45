"""A team run's figures and recording: every robot in its own colour, named in the legends.

`write_team_outputs` writes into the team's run folder ``run.rrd`` (every robot under
``/world/<name>/…`` and ``/plots/<name>/…``, `twin.viz.recorder.record_runs`, one colour each),
``team_xy.png`` (the world, each robot's reference and true path, `twin.viz.figures.xy_figure`) and the
scenario's figure (`SCENARIO_FIGURES`): follow distance over time against the set distance, rendezvous
distance and heading to the goal with the arrivals, handover speeds with the fault, detection, stop and
handover times.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_rgba

from twin.runlog import RunLog
from twin.viz.figures import _RUN_COLORS, Scene, _head, _new, save, xy_figure
from twin.viz.recorder import RRD_NAME, defer_sigint, record_runs

XY_FIGURE = "team_xy.png"
SCENARIO_FIGURES = {
    "follow": "team_follow.png",
    "rendezvous": "team_rendezvous.png",
    "handover": "team_handover.png",
}


def robot_color(i: int) -> str:
    """Robot i's colour (matplotlib name), the same in the figures and the recording."""
    return _RUN_COLORS[i % len(_RUN_COLORS)]


def robot_rgba(i: int) -> tuple[int, int, int, int]:
    """Robot i's colour as RGBA 0-255 (`robot_color`: the recording's and the live stream's)."""
    r, g, b, a = (round(255 * c) for c in to_rgba(robot_color(i)))
    return (r, g, b, a)


def team_colors(names: Iterable[str]) -> dict[str, tuple[int, int, int, int]]:
    """Each robot's RGBA by name, in the team's order."""
    return {n: robot_rgba(i) for i, n in enumerate(names)}


def _paths(log: RunLog) -> RunLog:
    """The reference and true poses only (the team's x-y figure leaves estimate and odometry out)."""
    keep = ["t", *(f"{a}_{k}" for k in ("ref", "true") for a in ("x", "y", "theta"))]
    return RunLog({c: log[c] for c in keep if c in log})


def _xy(log: RunLog) -> np.ndarray:
    return np.column_stack([log["x_true"], log["y_true"]])


def _mark(ax: Any, t: float | None, label: str, color: str, ls: str = "--") -> None:
    if t is not None and math.isfinite(t):
        ax.axvline(t, color=color, ls=ls, lw=1.2, label=f"{label} {t:.2f} s")


def follow_figure(logs: Mapping[str, RunLog], roles: Mapping[str, str], summary: Mapping, distance: float):
    """Centre distance leader-follower [m] over time against the set ``distance`` [m], the settling time
    the summary leaves out (its follow block's ``from_t`` [s]) marked."""
    lead = next(n for n, r in roles.items() if r == "leader")
    fol = next(n for n, r in roles.items() if r == "follower")
    a, b = logs[lead], logs[fol]
    n = min(len(a), len(b))
    t = np.asarray(a["t"][:n])
    d = np.hypot(*(_xy(a)[:n] - _xy(b)[:n]).T)
    fig, (ax,) = _new()
    ax.plot(t, d, color=robot_color(list(logs).index(fol)), lw=1.4, label=f"{fol} to {lead} (centres)")
    ax.axhline(distance, color="k", ls="--", lw=1.2, label=f"set distance {distance:g} m (along the path)")
    radius = (summary["min_centre_distance"] - summary["min_separation"]) / 2
    ax.axhline(2 * radius, color="tab:red", ls=":", lw=1.2, label=f"contact {2 * radius:.2f} m")
    f = summary.get("follow") or {}
    _mark(ax, f.get("from_t"), "figures from", "0.5", ":")
    what = "follow: distance between the robots"
    if f.get("distance_error_rms") is not None:
        what += f" (path error RMS {f['distance_error_rms'] * 100:.2f} cm)"
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    ax.set_title(what)
    return fig


def rendezvous_figure(logs: Mapping[str, RunLog], goals: Mapping[str, Any], summary: Mapping):
    """Distance [m] and heading error [°] to each robot's transfer pose over time, arrivals marked."""
    fig, axes = _new(2)
    arrival = (summary.get("rendezvous") or {}).get("arrival") or [None] * len(logs)
    for i, (name, log) in enumerate(logs.items()):
        g = np.asarray(goals[name], dtype=float)
        c = robot_color(i)
        t = np.asarray(log["t"])
        axes[0].plot(t, np.hypot(*(_xy(log) - g[:2]).T), color=c, lw=1.4, label=name)
        dth = (np.asarray(log["theta_true"]) - g[2] + math.pi) % (2 * math.pi) - math.pi
        axes[1].plot(t, np.degrees(dth), color=c, lw=1.4, label=name)
        for ax in axes:
            _mark(ax, arrival[i], f"{name} arrives", c)
    axes[0].set_ylabel("distance to goal [m]")
    axes[1].set_ylabel("heading error [°]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=9)
    gap = (summary.get("rendezvous") or {}).get("arrival_gap")
    what = "rendezvous: to the transfer poses"
    _head(fig, what + (f", arrival gap {gap:.2f} s" if gap is not None else ""), [], 1)
    return fig


def handover_figure(logs: Mapping[str, RunLog], summary: Mapping):
    """Every robot's speed [m/s] over time with the fault, detection, stop and handover times."""
    fig, (ax,) = _new()
    for i, (name, log) in enumerate(logs.items()):
        t = np.asarray(log["t"])
        if len(t) < 2:
            continue
        v = np.hypot(*np.diff(_xy(log), axis=0).T) / np.diff(t)
        ax.plot(t[1:], v, color=robot_color(i), lw=1.4, label=name)
    h = summary.get("handover") or {}
    for key, label, color in (
        ("t_fault", "fault", "tab:red"),
        ("t_detected", "detected", "tab:orange"),
        ("t_stopped", "worker stopped", "0.3"),
        ("t_handover", "handover", "tab:green"),
    ):
        _mark(ax, h.get(key), label, color)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("speed [m/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(f"handover: {h.get('from', 'worker')} to {h.get('by') or 'standby'}")
    return fig


def team_figures(
    logs: Mapping[str, RunLog], config: Any, summary: Mapping, world: Any = None
) -> dict[str, Any]:
    """``{file name: figure}``: the x-y figure and the scenario's figure (robots without rows left out)."""
    logs = {n: lg for n, lg in logs.items() if len(lg)}
    if not logs:
        return {}
    out: dict[str, Any] = {}
    xy = xy_figure([(n, _paths(lg)) for n, lg in logs.items()], Scene(world=world))
    if xy is not None:
        out[XY_FIGURE] = xy
    kind = config.scenario.kind
    members = {m.name: m for m in config.members}
    if kind == "follow" and len(logs) == len(members):
        out[SCENARIO_FIGURES[kind]] = follow_figure(
            logs, {n: m.role for n, m in members.items()}, summary, config.scenario.distance
        )
    elif kind == "rendezvous":
        goals = {n: members[n].config.reference.goal for n in logs}
        if all(g is not None for g in goals.values()):
            out[SCENARIO_FIGURES[kind]] = rendezvous_figure(logs, goals, summary)
    elif kind == "handover":
        out[SCENARIO_FIGURES[kind]] = handover_figure(logs, summary)
    return out


def write_team_outputs(
    run_dir: Path,
    logs: Mapping[str, RunLog],
    config: Any,
    summary: Mapping,
    world: Any = None,
    *,
    spawn: bool = False,
) -> dict[str, Path]:
    """``run.rrd`` and the team's figures into ``run_dir``; ``{file name: path}``. A further Ctrl-C waits
    until the files are written; a figure that fails is reported on stderr and left out."""
    d = Path(run_dir)
    colors = team_colors(logs)
    out: dict[str, Path] = {}
    with defer_sigint():
        members = getattr(config, "members", ())  # each robot drawn with its own geometry (its profile)
        params = {m.name: m.config.robot.params() for m in members}
        out[RRD_NAME] = record_runs(d / RRD_NAME, dict(logs), world=world, colors=colors, params=params)
        try:
            for name, fig in team_figures(logs, config, summary, world).items():
                out[name] = save(fig, d / name)
        except Exception as e:  # a plotting problem must not lose the recording
            print(f"twin: figures not written: {type(e).__name__}: {e}", file=sys.stderr)
    if spawn:
        from twin.viz.viewer import ViewerUnavailable, open_viewer

        try:
            open_viewer(out[RRD_NAME])
        except ViewerUnavailable as e:
            print(f"twin: {e}", file=sys.stderr)
    return out
