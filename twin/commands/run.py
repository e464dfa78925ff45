"""``twin run``: the paper's multilayer control stack in closed loop, headless; prints the MSE beside Table 2.

With no options: the paper's scenario (§3.2): LPV-MPC, Ts 0.5 s, Hp 5, Q = I, R = 0, |u| ≤ 0.5, |Δu| ≤ 0.25,
0 ≤ x ≤ 5 m, 0 ≤ y ≤ 2 m, x0 = (2.4, 1, 0.6747), the lemniscate for one period, on the physical twin, the MPC
seeing ground truth + the injected error. Precedence: defaults ← ``--profile`` ← ``--config FILE.toml`` ←
``--set KEY=VALUE`` ← the named options given (`twin.experiments.config`). Writes a run folder
(`twin.experiments.record`) plus ``run.rrd`` and the figures (`twin.viz`).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from twin._validate import missing_dirs, output_dir, remove_if_empty, timestamped_dir
from twin.cli import Summary
from twin.errors import ConfigError
from twin.estimation.injected import DISTRIBUTIONS, SOURCES
from twin.experiments import config as exp_config
from twin.planning.references import REFERENCES
from twin.robot import PLANTS

RUNS_DIR = Path("runs")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = (
        "With no options: the paper's scenario on the physical twin. Numbers are in SI units. "
        "Named options given override --set, which overrides --config, which overrides --profile, "
        "which overrides the defaults. "
        "Every configuration key: twin run --keys"
    )
    _stack_arguments(p)
    _fault_and_world_arguments(p)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any configuration key, e.g. --set controller.r=[0.1,0.1,0.1] (TOML value; repeatable)",
    )
    p.add_argument("--config", type=Path, metavar="FILE.toml", help="experiment configuration file (TOML)")
    p.add_argument(
        "--scenario",
        nargs="?",
        const="",
        metavar="NAME",
        help="several robots in one world: follow, rendezvous (twin/assets/scenarios/); "
        "without a name: list them",
    )
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="robot profile under --config (a named one such as 'lab', or a TOML file from twin calibrate)",
    )
    p.add_argument("--keys", action="store_true", help="list every configuration key (default, unit, range)")
    p.add_argument("--out", type=Path, metavar="DIR", help="run folder (default runs/<timestamp>)")
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files")
    p.add_argument("--no-record", action="store_true", help="skip run.rrd and the figures")
    p.add_argument("--spawn", action="store_true", help="open a rerun viewer on the recording at the end")
    from twin.live_target import add_live_argument

    add_live_argument(p)


def _stack_arguments(p: argparse.ArgumentParser) -> None:
    """The control stack's named options: controller, plant, reference, periods, injected error, run."""
    p.add_argument("--controller", help=f"MPC variant: {', '.join(exp_config.CONTROLLERS)} (default lpv)")
    p.add_argument("--plant", help=f"{', '.join(PLANTS)} (default twin: MuJoCo physics)")
    p.add_argument("--trajectory", help=f"reference: {', '.join(REFERENCES)} (default lemniscate)")
    p.add_argument("--period", metavar="S", help="period of the lemniscate/circle reference in [s]")
    p.add_argument("--ts", metavar="S", help="MPC period Ts in [s] (default 0.5)")
    p.add_argument("--horizon", metavar="HP", help="prediction horizon Hp in MPC steps (default 5)")
    p.add_argument("--pid-period", metavar="S", help="wheel PID period in [s] (default Ts/10)")
    p.add_argument(
        "--noise",
        metavar="SCALE",
        help="injected estimation error: 'paper' (= 1, default: ±0.05 m, ±0.05 m, ±2°), 'off' (= 0), "
        "or a scale",
    )
    p.add_argument("--noise-distribution", help=f"{', '.join(DISTRIBUTIONS)} (default uniform in ±bound)")
    p.add_argument("--estimate", help=f"what the MPC sees (+ error): {', '.join(SOURCES)} (default truth)")
    p.add_argument("--duration", metavar="S", help="simulated time in [s] (default one reference period)")
    p.add_argument("--seed", metavar="N", help="seed of the injected error (default 0)")
    p.add_argument("--x0", nargs=3, metavar=("X", "Y", "THETA"), help="initial pose in [m, m, rad]")


def _fault_and_world_arguments(p: argparse.ArgumentParser) -> None:
    """Faults, tolerance, the world, a goal and the avoidance mode."""
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[=VALUE]:WHEEL@T",
        help="inject a fault at T [s] (repeatable; replaces the config's [[faults]]): locked, free, weak=F, "
        "worn=F, encoder_stuck, encoder_noise=SIGMA, gyro_bias=B (no wheel), ir_dead (no wheel); "
        "e.g. locked:2@15, weak=0.5:1@10, gyro_bias=0.05@5",
    )
    p.add_argument(
        "--no-tolerance",
        action="store_true",
        help="diagnose faults but do not reconfigure (tolerance.enabled)",
    )
    p.add_argument(
        "--world",
        metavar="NAME|FILE",
        help="the world: lab (the paper's 4 m x 4 m room), box (its 5 m x 2 m), clutter:SEED, or a TOML file",
    )
    p.add_argument(
        "--goal",
        nargs="+",
        metavar="X",
        help="drive to X Y [THETA] (m, m, rad) through the map planner",
    )
    p.add_argument(
        "--avoid",
        metavar="MODE",
        help="obstacle avoidance: stop (brake and resume), mpc (obstacles as MPC constraints), replan",
    )


def _number(name: str, text: str | None, kind: type = float) -> Any:
    if text is None:
        return None
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"--{name} must be a number, got {text!r}") from None
    if kind is int:
        if not math.isfinite(v) or not v.is_integer():
            raise ConfigError(f"--{name} must be an integer, got {text!r}")
        return int(v)
    return v


def _noise(text: str | None) -> float | None:
    if text is None:
        return None
    t = text.strip().lower()
    if t in ("off", "none", "no"):
        return 0.0
    if t == "paper":
        return 1.0
    try:
        return float(t)
    except ValueError:
        raise ConfigError(f"--noise must be 'paper', 'off' or a scale in [0, 100], got {text!r}") from None


def parse_set(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` options as dotted overrides; VALUE is read as a TOML value (else as a string)."""
    import tomllib

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set takes KEY=VALUE (e.g. controller.horizon=10), got {item!r}")
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text.strip()
    return out


def named_overrides(args: argparse.Namespace, names: dict[str, tuple[str, Any]]) -> dict[str, Any]:
    """The dotted keys of the named options GIVEN on the command line: ``names`` maps a dotted key to
    (argparse attribute, converter of its text); an option left out (None) sets nothing, so it cannot
    undo what ``--set`` or the file gave."""
    out: dict[str, Any] = {}
    for key, (attr, conv) in names.items():
        text = getattr(args, attr, None)
        if text is not None:
            out[key] = conv(text)
    return out


RUN_OPTIONS: dict[str, tuple[str, Any]] = {
    "controller.kind": ("controller", str),
    "robot.plant": ("plant", str),
    "reference.kind": ("trajectory", str),
    "controller.ts": ("ts", lambda t: _number("ts", t)),
    "controller.horizon": ("horizon", lambda t: _number("horizon", t, int)),
    "pid.period": ("pid_period", lambda t: _number("pid-period", t)),
    "estimator.noise": ("noise", _noise),
    "estimator.distribution": ("noise_distribution", str),
    "estimator.source": ("estimate", str),
    "run.duration": ("duration", lambda t: _number("duration", t)),
    "run.seed": ("seed", lambda t: _number("seed", t, int)),
    "reference.x0": ("x0", lambda v: [_number("x0", x) for x in v]),
    "reference.params.period": ("period", lambda t: _number("period", t)),
}
"""`twin run`'s named options: dotted key -> (argparse attribute, converter)."""


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted configuration keys the command line sets: ``--set``, then the named options given
    (they win over ``--set``); options not given set nothing."""
    ov = parse_set(args.set)
    ov.update(named_overrides(args, RUN_OPTIONS))
    if getattr(args, "fault", None):
        from twin.faults.kinds import parse_fault

        ov["faults"] = [parse_fault(f) for f in args.fault]
    if getattr(args, "no_tolerance", False):
        ov["tolerance.enabled"] = False
    ov.update(world_overrides(args))
    return ov


def _goal(values: list[str] | None) -> list[float] | None:
    if values is None:
        return None
    if len(values) not in (2, 3):
        raise ConfigError(
            f"--goal takes X Y [THETA] (m, m, rad; THETA default 0), got {len(values)} values: "
            + " ".join(values)
        )
    v = [_number("goal", x) for x in values]
    return v if len(v) == 3 else [*v, 0.0]


def world_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--world``, ``--goal`` and ``--avoid`` as dotted overrides (the world is checked here, so a bad
    one is a one-line error before anything runs)."""
    ov: dict[str, Any] = {}
    if args.world is not None:
        from twin.worlds import load_config_world

        load_config_world({"load": args.world})
        ov["world"] = {"load": args.world}
    goal = _goal(args.goal)
    if goal is not None:
        ov["reference.kind"] = exp_config.PLAN
        ov["reference.goal"] = goal
    if args.avoid is not None:
        ov["avoidance.mode"] = args.avoid
    return ov


def open_live(args: argparse.Namespace, command: str) -> Any:
    """The ``--live`` stream of a one-run command (None without ``--live``): the target checked and
    started now, before anything runs; the stream opened when the experiment is built."""
    from twin.live_target import parse_live

    target = parse_live(getattr(args, "live", None))
    if target is None:
        return None
    from twin.viz.live import LiveRun

    return LiveRun(target, command)


def _default_out() -> Path:
    return timestamped_dir(RUNS_DIR)


def _record(run_dir: Path, result: Any, spawn: bool) -> tuple[list[str], str | None]:
    """run.rrd and figures; returns (file names, note if skipped)."""
    try:
        from twin.viz import write_run_outputs
    except ImportError as e:
        return [], f"recording skipped: twin.viz is not available ({e})"
    from twin.runlog import RunLog

    log = result.log if result is not None else RunLog.load(run_dir)
    params = result.config.robot.params() if result is not None else None  # the run's robot, drawn
    files = write_run_outputs(run_dir, log, spawn=spawn, params=params)
    return sorted(files), None


def _fmt_table(s: dict[str, Any]) -> list[str]:
    from twin.experiments import PAPER_MSE

    m, a = s.get("mse"), s.get("mse_after_start")
    if m is None:
        return ["  MSE: no ground truth on this robot"]
    lines = ["  MSE at the MPC instants   this run      paper (Table 2)   ratio     after the first 5 s"]
    for key, unit in (("x", "m²"), ("y", "m²"), ("theta", "rad²")):
        ratio = m[key] / PAPER_MSE[key]
        after = a.get(key) if a else None
        after_text = f"{after:.4e}" if after is not None and math.isfinite(after) else "(run < 5 s)"
        lines.append(
            f"    {key:<5} [{unit:<4}]            {m[key]:.4e}    {PAPER_MSE[key]:.4e}        {ratio:7.2f}   "
            f"{after_text}"
        )
    return lines


def fault_lines(f: dict[str, Any] | None) -> list[str]:
    """The injected faults beside the detections and what the tolerance did (empty without any)."""
    from twin.faults.kinds import fault_text

    if not f or not (f["injected"] or f["detected"] or f["pending"]):
        return []
    lines = ["  faults        injected            detected (delay)                      reconfigured"]
    det = list(f["detected"])
    for inj in f["injected"]:
        match = next((d for d in det if d["wheel"] == inj["wheel"] and d["t"] >= inj["t"] - 1e-9), None)
        if match is not None:
            det.remove(match)
            v = "" if match["value"] is None else f"={match['value']:.3g}"
            delay = match["t"] - inj["t"]
            found = f"{match['kind']}{v}:{match['wheel'] or '-'} @ {match['t']:.2f} s ({delay:.2f} s)"
        else:
            found = "not detected"
        rec = next((r["action"] for r in f["reconfigured"] if match and r["t"] == match["t"]), "")
        lines.append(
            f"    {fault_text(inj['kind'], inj['wheel'], inj['t'], inj['value']):<26}{found:<38}{rec}"
        )
    for p in f["pending"]:
        lines.append(f"    {fault_text(p['kind'], p['wheel'], p['t']):<26}not reached (run ended first)")
    for d in det:
        v = "" if d["value"] is None else f"={d['value']:.3g}"
        lines.append(f"    {'(none)':<26}{d['kind']}{v}:{d['wheel'] or '-'} @ {d['t']:.2f} s: FALSE ALARM")
    for e in f["events"]:
        lines.append(f"  event: {e['event']} at t = {e['t']:.2f} s (wheels {e.get('wheels')})")
    return lines


def world_lines(s: dict[str, Any]) -> list[str]:
    """The summary's world and avoidance figures as text lines (none without a world or avoidance)."""
    lines = []
    if "world" in s:
        clear = s.get("min_clearance")
        clear_text = f"{clear * 100:.1f} cm" if clear is not None else "n/a"
        lines.append(f"  world {s['world']}: {s['collisions']} collisions, min clearance {clear_text}")
        lines.extend(f"  WARNING: {w}" for w in s.get("world_warnings", ()))
        if s.get("goal") is not None:
            g = s["goal"]
            mean, last = s.get("goal_error", math.nan), s.get("final_goal_error", math.nan)
            window = s.get("goal_window", 0.0)
            off = (
                f"{mean * 100:.1f} cm off on the mean of the last {window:g} s, "
                f"last sample {last * 100:.1f} cm"
                if window
                else f"{last * 100:.1f} cm off"
            )
            reached = (
                f"reached in {s['time_to_goal']:.2f} s ({off})"
                if s.get("reached_goal")
                else f"NOT reached ({off}; tolerance {s.get('goal_tolerance', math.nan) * 100:.0f} cm)"
            )
            lines.append(f"  goal ({g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f}): {reached}")
    a = s.get("avoidance")
    if a is not None:
        text = f"  avoidance {a['mode']}: {a['stops']} stops ({a['stopped_time']:.2f} s stopped)"
        if "replans" in a:
            text += f", {a['replans']} replans, {a['replan_failures']} without a path"
        if a.get("mpc_relaxed_steps"):
            text += f", relaxed half-planes {a['mpc_relaxed_steps']}"
        lines.append(text)
    return lines


def _markers_line(e: dict | None) -> str:
    if not e:
        return "  estimate: markers (odometry + gyro + camera fixes, EKF)"
    return (f"  estimate: markers (odometry + gyro + camera fixes, EKF): {e['fixes']} fixes of {e['frames']} "
            f"frames, longest gap {e['max_gap']:.1f} s; error RMS {e['rms_position'] * 100:.1f} cm, "
            f"max {e['max_position'] * 100:.1f} cm, heading RMS {math.degrees(e['rms_heading']):.2f}°")



@contextlib.contextmanager
def _run_folder(out: Path, new_dirs: list[Path]) -> Iterator[None]:
    """Around a run into ``out``: a ConfigError (found while building, before anything was written) leaves
    no empty folder (``new_dirs``, from `missing_dirs`); Ctrl-C says where the run so far is."""
    try:
        yield
    except ConfigError:
        remove_if_empty(new_dirs)
        raise
    except KeyboardInterrupt:
        print(f"twin run: interrupted; the run so far is in {out} (summary.json says interrupted)",
              file=sys.stderr)  # fmt: skip
        raise

def run(args: argparse.Namespace) -> Summary:
    if args.keys:
        return _keys_summary()
    team = _team_config(args)
    if team is not None:
        return team if isinstance(team, Summary) else _run_team(args, team)
    cfg = _one_robot_config(args)
    out = args.out if args.out is not None else _default_out()
    new_dirs = missing_dirs(out)
    out = output_dir("--out", out, force=args.force)
    from twin.experiments.record import SUMMARY_FILE

    live = open_live(args, "twin run")
    result, files, record_note = _run_and_record(args, cfg, out, new_dirs, live)
    s = result.summary
    lines = _figure_lines(cfg, s)
    lines.extend(fault_lines(s.get("faults")))
    if result.stopped:
        lines.append(f"  STOPPED: {result.stopped}")
    if live is not None and live.stats is not None:
        from twin.viz.live import summary_lines

        lines.extend(summary_lines(live.stats))
        s["live"] = live.stats_dict()
    lines.append(f"  run folder: {out}" + (f" ({', '.join(files)})" if files else ""))
    if record_note:
        lines.append(f"  {record_note}")
    data = dict(s)
    data["run_dir"] = str(out)
    data["summary_file"] = str(out / SUMMARY_FILE)
    data["outputs"] = files
    data["record_note"] = record_note
    return Summary("\n".join(lines), data, exit_code=1 if result.stopped else 0)


def _keys_summary() -> Summary:
    """``--keys``: every configuration key with its default, unit and range."""
    from twin.schema import describe

    rows = describe(exp_config.ExperimentConfig)
    data = {"keys": [{"key": k, "default": d, "unit_range": u, "doc": doc} for k, d, u, doc in rows]}
    return Summary(exp_config.reference_text(), data)


def _one_robot_config(args: argparse.Namespace) -> Any:
    """The one-robot run's configuration: defaults <- --profile <- --config <- the command line."""
    if args.profile is not None:
        from twin.experiments.profiles import resolve_with_profile

        return resolve_with_profile(args.profile, args.config, overrides(args))
    else:
        return exp_config.resolve(args.config, overrides(args))


def _run_and_record(args: argparse.Namespace, cfg: Any, out: Path, new_dirs: list[Path],
                    live: Any) -> tuple[Any, list[str], str | None]:  # fmt: skip
    """Run the experiment into ``out`` (streamed to ``live``), then write run.rrd and the figures even
    when the run failed; returns (the result, the recording's files, a note if it was skipped)."""
    from twin.experiments.record import SUMMARY_FILE, run_experiment

    result = None
    record_note = None
    files: list[str] = []
    try:
        on_build = live.on_build if live else None
        with _run_folder(out, new_dirs):
            result = run_experiment(cfg, out=out, show_progress=True, on_build=on_build)
    finally:
        if live is not None:
            live.close(out / SUMMARY_FILE)
        if not args.no_record and (out / "timeseries.csv").is_file():
            try:
                files, record_note = _record(out, result, args.spawn)
            except Exception as e:  # the recording must never cost the run's data
                record_note = f"recording failed: {type(e).__name__}: {e}"
            if record_note and result is None:
                print(f"twin run: {record_note}", file=sys.stderr)
    return result, files, record_note


def _figure_lines(cfg: Any, s: dict[str, Any]) -> list[str]:
    """The summary's figures: the control stack, the estimate, the MSE table, solve times, the applied
    limits, the world and the wall time."""
    from twin.estimation.injected import PAPER_ERROR_BOUND

    est, ctl = cfg.estimator, cfg.controller
    noise = "off" if est.noise == 0 else f"{est.noise:g} × paper ({est.distribution})"
    c, st, fb, tm = s["constraints"], s["solve_time"], s["fallback"], s["timing"]
    lines = [
        f"twin run: {ctl.kind.upper()}-MPC on the {cfg.robot.plant} plant, {cfg.reference.kind}, "
        f"Ts {ctl.ts:g} s, Hp {ctl.horizon}, PID {cfg.pid_period:g} s, "
        f"{s['duration']:.1f} s simulated",
        f"  estimate: {est.source} + injected error {noise}, seed {cfg.run.seed}"
        if est.source != "markers"
        else _markers_line(s.get("estimation")),
        *_fmt_table(s),
    ]
    if est.noise > 0 and s.get("mse") is not None:
        var = (PAPER_ERROR_BOUND[0] * est.noise) ** 2 / (3.0 if est.distribution == "uniform" else 1.0)
        lines.append(
            "  note: with R = 0 the MPC chases each step's injected error, so the truth inherits its "
            f"variance (x, y: {var:.1e} m²); --noise 0 shows what the physics alone costs"
        )
    if st:
        lines.append(
            f"  MPC solve time p50 {st['p50'] * 1e3:.3f} ms, p99 {st['p99'] * 1e3:.3f} ms; "
            f"{fb['solved']} solved, {fb['shifted']} shifted, {fb['stopping']} stopping"
        )
    if c.get("u_max") is not None:
        umax = max(max(abs(v) for v in c["u_max"]), max(abs(v) for v in c["u_min"]))
        dumax = max(max(abs(v) for v in c["du_max"]), max(abs(v) for v in c["du_min"]))
        lines.append(f"  applied |u| ≤ {umax:.3f}, |Δu| ≤ {dumax:.3f} per MPC step")
    if "position_violation" in c:
        pmin, pmax = c["position_min"], c["position_max"]
        lo, hi = c.get("position_bounds", (ctl.x_min, ctl.x_max))
        lines.append(
            f"  true path x {pmin[0]:.3f}..{pmax[0]:.3f} m, y {pmin[1]:.3f}..{pmax[1]:.3f} m "
            f"(bounds {lo[0]:g}..{hi[0]:g}, {lo[1]:g}..{hi[1]:g})"
        )
    lines.extend(world_lines(s))
    lines.append(f"  wall {tm['wall_s']:.2f} s = {tm['real_time_factor']:.1f}× real time")
    return lines


def _team_config(args: argparse.Namespace) -> Any:
    """The team configuration of ``--scenario`` or of a ``--config`` file with ``[[robots]]``, the
    scenario list for ``--scenario`` without a name, else None (one robot, as before)."""
    from twin.experiments import team

    if args.scenario == "":
        lines = ["twin run --scenario NAME: several robots in one world"]
        lines += [f"  {n:<11} {team.scenario_path(n)}" for n in team.SCENARIOS]
        paths = {n: str(team.scenario_path(n)) for n in team.SCENARIOS}
        return Summary("\n".join(lines), {"scenarios": paths})
    if args.scenario is not None:
        if args.config is not None:
            raise ConfigError("--scenario and --config both name a configuration; give one")
        path = team.scenario_path(args.scenario)
    elif args.config is not None and team.is_team(exp_config.load_toml(args.config)):
        path = args.config
    else:
        return None
    if args.profile is not None:
        raise ConfigError("--profile applies to one robot; give each robot's [robots.robot] table instead")
    return team.load_team(path, overrides(args))


def _run_team(args: argparse.Namespace, cfg: Any) -> Summary:
    from twin.experiments.team import run_team, team_lines

    out = args.out if args.out is not None else _default_out()
    new_dirs = missing_dirs(out)
    out = output_dir("--out", out, force=args.force)
    live = None
    try:
        with _run_folder(out, new_dirs):  # a bad --live leaves no empty run folder
            live = open_live(args, "twin run")
            _, s = run_team(cfg, out, record=not args.no_record, spawn=args.spawn,
                            on_build=live.on_team_build if live else None)  # fmt: skip
    finally:
        if live is not None:
            live.close(out / "summary.json")
    files = s.pop("outputs", [])
    note = s.pop("record_note", None)
    lines = team_lines(s, cfg)
    if live is not None and live.stats is not None:
        from twin.viz.live import summary_lines

        lines.extend(summary_lines(live.stats))
        s["live"] = live.stats_dict()
    lines.append(f"  run folder: {out} (config.toml, summary.json, {', '.join(files)})")
    if note:
        lines.append(f"  {note}")
    data = dict(s, run_dir=str(out), summary_file=str(out / "summary.json"), outputs=files, record_note=note)
    stopped = any(r["stopped"] for r in s["robots"])
    return Summary("\n".join(lines), data, exit_code=1 if stopped and cfg.scenario.kind != "handover" else 0)
