"""The paper's figures as PNG files, drawn headless (matplotlib's Agg canvas, no pyplot state).

Fig. 7 `motor_figure` (one panel per motor: set point, measured speed, its fitted K/(τs+1), the paper's
response), Fig. 9 `xy_figure` (the paths in the plane over the world's walls and obstacles, the goal and
the controller's position box), Fig. 10 `states_figure`, Fig. 11 `wheels_figure`, Fig. 12 `errors_figure`
(tracking errors with the MSE at the MPC instants, as the run's summary prints it). Each ``*_figure``
returns the matplotlib `Figure`; `write_figures` saves whichever of Figs. 9–12 a run log's columns allow,
drawn with the run folder's `Scene` (`scene_of`). Each figure is `SIZE_PX` pixels.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.patches import Rectangle

from twin.errors import ConfigError
from twin.kinematics import wrap_angle
from twin.planning.references import PLAN
from twin.runlog import RunLog, mpc_instants
from twin.worlds import load_config_world

DPI = 100
SIZE_IN = (9.0, 6.75)
SIZE_PX = (round(SIZE_IN[0] * DPI), round(SIZE_IN[1] * DPI))
"""(width, height) of every figure in [px]."""

FIG07 = "fig07_motor.png"
FIG09 = "fig09_xy.png"
FIG10 = "fig10_states.png"
FIG11 = "fig11_wheels.png"
FIG12 = "fig12_errors.png"

_STYLE = {
    "ref": dict(color="0.25", ls="--", lw=1.4, label="reference"),
    "true": dict(color="tab:blue", lw=1.4, label="truth"),
    "est": dict(color="tab:orange", lw=1.0, label="estimate"),
    "odom": dict(color="tab:green", lw=1.0, label="odometry"),
}
_ACTUAL = ("true", "est", "odom")
_RUN_COLORS = ("tab:blue", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
_KIND_LS = {"ref": "--", "true": "-", "est": ":", "odom": "-."}


@dataclass(frozen=True)
class Scene:
    """What a run's figures draw besides its own columns.

    Attributes:
        world: The run's `twin.worlds.World` (walls, obstacles, moving ones, other robots), or None.
        goal: Goal pose (x, y [m], θ [rad]) of a planned run, or None.
        box: The controller's position bounds ((x_min, y_min), (x_max, y_max)) in [m], or None.
        ts: MPC period in [s]: Fig. 12's MSE is taken at the MPC instants k·ts, as the summary's (None: over
            all samples, and the legend says so).
    """

    world: Any = None
    goal: tuple[float, float, float] | None = None
    box: tuple[tuple[float, float], tuple[float, float]] | None = None
    ts: float | None = None


def scene_of(run_dir: Path) -> Scene:
    """The `Scene` of a run folder, from its ``config.toml`` and ``summary.json``; what cannot be read is
    left out (a figure never fails for want of its background)."""
    d = Path(run_dir)
    world = goal = box = ts = None
    try:  # config.toml as twin writes it (every section complete), read as plain TOML
        cfg = tomllib.loads((d / "config.toml").read_text(encoding="utf-8"))
        ctrl, ref = cfg.get("controller", {}), cfg.get("reference", {})
        world = load_config_world(cfg.get("world", {}))
        ts = float(ctrl["ts"]) if "ts" in ctrl else None
        if "x_min" in ctrl and "x_max" in ctrl:
            box = (tuple(ctrl["x_min"])[:2], tuple(ctrl["x_max"])[:2])
        if world is not None:  # in a world the MPC's box is its bounds (twin.experiments.loop)
            box = ((world.bounds[0], world.bounds[1]), (world.bounds[2], world.bounds[3]))
        if ref.get("kind") == PLAN:
            goal = ref.get("goal")
            if goal is None and world is not None and world.goal is not None:
                goal = (world.goal.x, world.goal.y, world.goal.theta)
    except (ConfigError, OSError, ValueError, TypeError, KeyError, tomllib.TOMLDecodeError):
        pass
    try:
        summary = json.loads((d / "summary.json").read_text())
        bounds = (summary.get("constraints") or {}).get("position_bounds")
        if bounds is not None:
            box = (tuple(bounds[0][:2]), tuple(bounds[1][:2]))
        ts = float(summary.get("ts", ts)) if summary.get("ts", ts) is not None else None
    except (OSError, ValueError, TypeError, IndexError, AttributeError):
        pass
    return Scene(world=world, goal=tuple(goal) if goal is not None else None, box=box, ts=ts)


def _new(
    rows: int = 1, sharex: bool = True, *, hspace: float = 0.14, top: float = 0.93
) -> tuple[Figure, list]:
    fig = Figure(figsize=SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    # fixed margins: a constrained layout costs about as much again as drawing the figure
    fig.subplots_adjust(left=0.1, right=0.975, top=top, bottom=0.085, hspace=hspace)
    return fig, list(axes)


def _head(fig: Figure, title: str, handles: list, ncols: int) -> None:
    """Title and one legend for all panels, both above the plots (so no legend covers data)."""
    fig.suptitle(title, y=0.985)
    if handles:
        fig.legend(handles=handles, loc="center", bbox_to_anchor=(0.5, 0.935), ncols=ncols, frameon=False)


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at `DPI` (folders made as needed); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _poses(log: RunLog) -> dict[str, np.ndarray]:
    out = {}
    for kind in _STYLE:
        p = log.xyt(kind)
        if p is not None and np.isfinite(p).all(axis=1).any():
            out[kind] = np.asarray(p, dtype=float)
    return out


def _unwrap(theta: np.ndarray) -> np.ndarray:
    out = np.array(theta, dtype=float)
    ok = np.isfinite(out)
    out[ok] = np.unwrap(out[ok])
    return out


def _title(log: RunLog, what: str) -> str:
    name = log.meta.get("name") or log.meta.get("scenario")
    return f"{what} — {name}" if name else what


# ------------------------------------------------------------------------------------------ Fig. 9
def _draw_world(ax, world: Any, times: np.ndarray) -> None:
    """Walls (dark), static obstacles (grey), moving obstacles and other robots where they are at t = 0,
    with the paths they take over ``times`` [s] (dotted)."""
    from twin.worlds.world import Cylinder

    def patch(g, label: str, **style: Any) -> None:
        xy = np.asarray(g.exterior.coords)
        ax.add_patch(PolygonPatch(xy[:, :2], closed=True, label=label, **style))

    for i, w in enumerate(world.walls):
        patch(w.footprint(), "wall" if i == 0 else "_wall", facecolor="0.3", edgecolor="0.15", lw=0.8)
    for i, o in enumerate(world.obstacles):
        patch(
            o.footprint(), "obstacle" if i == 0 else "_obstacle", facecolor="0.78", edgecolor="0.35", lw=0.8
        )
    t0 = float(times[0]) if len(times) else 0.0
    movers = [(m.footprint_at(t0), m.position, "moving obstacle", "tab:red", "//") for m in world.moving]
    for r in world.robots:
        ref = r.reference()

        def at(t: float, ref: Any = ref) -> np.ndarray:
            return ref.sample(np.array([t]))[0, :2]

        movers.append((Cylinder(at(t0), r.radius).footprint(), at, "other robot", "tab:purple", None))
    seen: set[str] = set()
    for g, where, what, color, hatch in movers:
        first = what not in seen
        seen.add(what)
        patch(
            g,
            f"{what} at t = {t0:g} s" if first else "_",
            facecolor="none",
            edgecolor=color,
            hatch=hatch,
            lw=1.0,
        )
        if len(times) > 1:
            path = np.array([where(float(t)) for t in np.linspace(times[0], times[-1], 200)])
            ax.plot(
                path[:, 0], path[:, 1], ls=":", color=color, lw=1.0, label=f"{what}'s path" if first else "_"
            )


def xy_figure(runs: RunLog | Sequence[tuple[str, RunLog]], scene: Scene | None = None) -> Figure | None:
    """Fig. 9: the paths in the plane against the reference, over the world, the goal and the position box.

    Args:
        runs: One run log, or ``(name, log)`` pairs of several robots (their paths labelled by name).
        scene: World, goal and position box to draw (`scene_of`); None draws the paths alone.

    Returns:
        The figure, or None if no run has poses.
    """
    pairs = [("", runs)] if isinstance(runs, RunLog) else list(runs)
    poses = [(name, _poses(log)) for name, log in pairs]
    if not any(p for _, p in poses):
        return None
    scene = scene or Scene()
    fig, (ax,) = _new()
    fig.subplots_adjust(right=0.71)
    if scene.world is not None:
        _draw_world(ax, scene.world, np.asarray(pairs[0][1]["t"], dtype=float))
    if scene.box is not None:
        (x0, y0), (x1, y1) = scene.box
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                fill=False,
                ec="tab:red",
                ls=(0, (6, 3)),
                lw=1.3,
                label=f"position box (MPC) {x1 - x0:g} m × {y1 - y0:g} m",
            )
        )
    several = len(pairs) > 1
    for r, (name, p) in enumerate(poses):
        for kind, xyt in p.items():
            style = dict(_STYLE[kind])
            if several:
                style.update(
                    color=_RUN_COLORS[r % len(_RUN_COLORS)],
                    ls=_KIND_LS[kind],
                    label=f"{name}: {style['label']}",
                )
            ax.plot(xyt[:, 0], xyt[:, 1], **style)
        first = next(iter(p.values()), None)
        if first is not None and (ok := np.isfinite(first).all(axis=1)).any():
            ax.plot(*first[ok][0, :2], "o", color="k", ms=5, label="start" if r == 0 else "_start")
    if scene.goal is not None:
        gx, gy, gth = scene.goal
        ax.plot(gx, gy, marker="*", color="gold", mec="k", ms=14, ls="none", label="goal", zorder=5)
        ax.annotate(
            "",
            xy=(gx + 0.25 * math.cos(gth), gy + 0.25 * math.sin(gth)),
            xytext=(gx, gy),
            arrowprops=dict(arrowstyle="->", color="k", lw=1.2),
            zorder=5,
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=9)
    what = "Fig. 9 — path in the plane vs reference"
    if scene.world is not None:
        what += f", world {scene.world.name}"
    ax.set_title(_title(pairs[0][1], what) if not several else what)
    return fig


# ------------------------------------------------------------------------------------- Figs. 10, 11
def states_figure(log: RunLog) -> Figure | None:
    """Fig. 10: x, y and θ against time (reference, truth, estimate, odometry as present)."""
    poses = _poses(log)
    if not poses:
        return None
    t = np.asarray(log["t"], dtype=float)
    fig, axes = _new(3, top=0.9)
    handles = []
    for i, (ax, label) in enumerate(zip(axes, ("x [m]", "y [m]", "θ [rad]"), strict=True)):
        for kind, p in poses.items():
            (line,) = ax.plot(t, _unwrap(p[:, 2]) if i == 2 else p[:, i], **_STYLE[kind])
            if i == 0:
                handles.append(line)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    _head(fig, _title(log, "Fig. 10 — pose against time (θ continuous)"), handles, len(handles))
    return fig


def wheels_figure(log: RunLog) -> Figure | None:
    """Fig. 11: each wheel's speed reference against its measurement [rad/s]."""
    have = [n for n in (1, 2, 3) if f"w{n}_ref" in log or f"w{n}_meas" in log]
    if not have:
        return None
    t = np.asarray(log["t"], dtype=float)
    fig, axes = _new(3, top=0.9)
    handles: dict[str, Any] = {}
    for n, ax in zip((1, 2, 3), axes, strict=True):
        if f"w{n}_ref" in log:
            (handles["reference"],) = ax.plot(
                t, log[f"w{n}_ref"], color="0.25", ls="--", lw=1.4, label="reference"
            )
        if f"w{n}_meas" in log:
            (handles["measured"],) = ax.plot(t, log[f"w{n}_meas"], color="tab:blue", lw=1.0, label="measured")
        ax.set_ylabel(f"wheel {n} [rad/s]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    _head(fig, _title(log, "Fig. 11 — wheel speeds, reference vs measured"), list(handles.values()), 2)
    return fig


# ------------------------------------------------------------------------------------------ Fig. 12
def tracking_error(log: RunLog) -> tuple[str, np.ndarray] | None:
    """``(kind, (N, 3) actual - reference)`` with θ wrapped to (-π, π]; None without a reference.

    The sign is the run log's ``err_*`` columns' (`twin.runlog`); "actual" is truth, else the estimate,
    else odometry.
    """
    poses = _poses(log)
    actual = next((k for k in _ACTUAL if k in poses), None)
    if "ref" not in poses or actual is None:
        return None
    e = poses[actual] - poses["ref"]
    e[:, 2] = wrap_angle(e[:, 2])
    return actual, e


def errors_figure(log: RunLog, ts: float | None = None) -> Figure | None:
    """Fig. 12: tracking errors in x, y [m] and θ [rad], each with its mean squared error.

    With ``ts`` (the MPC period [s]) the MSE is the run summary's: at the MPC instants k·ts
    (`twin.experiments.record.mse_at`), which are marked; without it, over all samples. The legend says
    which.
    """
    got = tracking_error(log)
    if got is None:
        return None
    actual, e = got
    t = np.asarray(log["t"], dtype=float)
    idx = None
    if ts is not None and len(t):
        idx = np.flatnonzero(np.isin(np.round(t, 9), mpc_instants(float(t[-1]), ts)))
    fig, axes = _new(3, hspace=0.32, top=0.905)
    units = (("x", "m"), ("y", "m"), ("θ", "rad"))
    for i, (ax, (name, unit)) in enumerate(zip(axes, units, strict=True)):
        ax.plot(t, e[:, i], color="tab:red", lw=1.0, label=f"e_{name}")
        if idx is not None and idx.size:
            ok = np.isfinite(e[idx, i])
            mse = float(np.mean(e[idx[ok], i] ** 2)) if ok.any() else math.nan
            where = f"at the {idx.size} MPC instants (Ts = {ts:g} s, as printed)"
            ax.plot(t[idx], e[idx, i], "o", color="k", ms=2.5, label="MPC instants")
        else:
            ok = np.isfinite(e[:, i])
            mse = float(np.mean(e[ok, i] ** 2)) if ok.any() else math.nan
            where = f"over all {int(ok.sum())} samples"
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"e_{name} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(
            title=f"MSE {mse:.4e} {unit}² {where}",
            loc="lower right",
            bbox_to_anchor=(1.0, 1.0),
            ncols=2,
            frameon=False,
            fontsize=8,
            title_fontsize=8,
            borderaxespad=0.1,
        )
        ax.get_legend()._legend_box.align = "right"
    axes[-1].set_xlabel("time [s]")
    label = _STYLE[actual]["label"]
    fig.suptitle(_title(log, f"Fig. 12 — tracking error, {label} − reference (θ wrapped)"), y=0.985)
    return fig


# ------------------------------------------------------------------------------------------- Fig. 7
def motor_figure(
    t: np.ndarray,
    set_point: np.ndarray,
    measured: np.ndarray,
    fitted: np.ndarray,
    *,
    fits: Sequence[tuple[float, float]] | None = None,
    paper: tuple[np.ndarray, str] | None = None,
    unit: str = "rpm",
) -> Figure:
    """Fig. 7: a motor step, one panel per motor: set point, measured speed, its fitted first order.

    Args:
        t: Sample times ``(N,)`` in [s].
        set_point: Set point ``(N,)`` or ``(N, M)`` in ``unit``.
        measured: Measured speeds ``(N, M)`` (or ``(N,)``) in ``unit``, one panel per column.
        fitted: Fitted K/(τs+1) responses ``(N,)`` or ``(N, M)`` in ``unit``.
        fits: Each motor's identified (K [-], τ [s]), shown in its fit's label.
        paper: The paper's response ``(N,)`` in ``unit`` and its label (e.g. "paper: K = 1, τ = 50 ms").
        unit: Unit of the speed arrays, for the axis labels ("rpm" or "rad/s").
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    n = len(t)

    def cols(name: str, a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        a = a.reshape(n, -1) if a.size and a.shape[0] == n else a
        if a.ndim != 2 or a.shape[0] != n:
            raise ConfigError(
                f"{name} must have {n} samples like t (shape (N,) or (N, 3)); got {np.shape(a)}"
            )
        return a

    sp, meas, fit = cols("set_point", set_point), cols("measured", measured), cols("fitted", fitted)
    ref = cols("paper", paper[0])[:, 0] if paper is not None else None
    m = meas.shape[1]
    if fits is not None and len(fits) != m:
        raise ConfigError(f"fits must give (K, tau) for each of the {m} motors; got {len(fits)}")
    fig, axes = _new(m, hspace=0.35 if m > 1 else 0.14, top=0.9)
    colors = ("tab:blue", "tab:orange", "tab:green")
    handles: dict[str, Any] = {}
    for i, ax in enumerate(axes):
        (handles["set point"],) = ax.step(
            t, sp[:, min(i, sp.shape[1] - 1)], where="post", color="0.25", ls="--", lw=1.2, label="set point"
        )
        if ref is not None:
            (handles["paper"],) = ax.plot(
                t, ref, color="tab:red", ls=(0, (1.5, 1.5)), lw=2.0, label=paper[1], zorder=4
            )
        ax.plot(
            t, meas[:, i], color=colors[i % 3], lw=0.9, marker=".", ms=4, label=f"measured, motor {i + 1}"
        )
        fit_label = "fitted K/(τs+1)"
        if fits is not None:
            k, tau = fits[i]
            fit_label += f": K = {k:.3f}, τ = {tau * 1e3:.1f} ms"
        ax.plot(t, fit[:, min(i, fit.shape[1] - 1)], color="k", lw=1.4, label=fit_label)
        ax.legend(handles=ax.get_lines()[-2:], loc="lower right", frameon=False, fontsize=9)
        ax.set_ylabel(f"motor {i + 1} [{unit}]")
        ax.grid(True, alpha=0.3)
    handles["measured"] = Line2D(
        [], [], color="0.4", lw=0.9, marker=".", ms=4, label="measured (colour per motor)"
    )
    handles["fit"] = Line2D([], [], color="k", lw=1.4, label="fitted K/(τs+1), per motor")
    axes[-1].set_xlabel("time [s]")
    _head(fig, "Fig. 7 — motor speed step response, one panel per motor", list(handles.values()), 4)
    return fig


def motor_response(
    path: Path, t: np.ndarray, set_point: np.ndarray, measured: np.ndarray, fitted: np.ndarray, **kwargs: Any
) -> Path:
    """`motor_figure` saved as a PNG at ``path``; returns the path."""
    return save(motor_figure(t, set_point, measured, fitted, **kwargs), path)


# ------------------------------------------------------------------------------------------ a run
def run_figures(log: RunLog, scene: Scene | None = None) -> dict[str, Figure]:
    """Figs. 9–12 of a run as far as the log's columns allow, ``{file name: figure}``."""
    if len(log) == 0:
        return {}
    scene = scene or Scene()
    drawn = {
        FIG09: xy_figure(log, scene),
        FIG10: states_figure(log),
        FIG11: wheels_figure(log),
        FIG12: errors_figure(log, scene.ts),
    }
    return {name: fig for name, fig in drawn.items() if fig is not None}


def write_figures(run_dir: Path, log: RunLog, scene: Scene | None = None) -> dict[str, Path]:
    """Figs. 9–12 into ``run_dir`` (drawn with ``scene``, else the folder's `scene_of`); ``{name: path}``."""
    d = Path(run_dir)
    figs = run_figures(log, scene if scene is not None else scene_of(d))
    return {name: save(fig, d / name) for name, fig in figs.items()}
