"""``twin mirror --robot URL``: the control stack drives the robot at URL, a local twin mirrors it.

The paper's closed loop (`twin.experiments`, the lemniscate by default) runs on the robot's odometry (the
robot has no ground truth; the estimate is its odometry, with no injected error unless ``--noise``); the twin,
in its own process, replays exactly the same commands at the same robot-clock times, open loop beside it
(it may fall behind on a busy machine: the summary says by how much; the robot never waits on it). Writes
one mirror run folder (layout: `twin.experiments.mirror`) with both runs, the raw odometry stream with
receive times and round-trip times, and one rerun recording with twin and real side by side; then prints
the twin-vs-real comparison (`twin compare` on the same folder gives it again, with figures).

Try it on loopback: ``twin serve --port 8080 --wheel-radius-scale 1.05`` in one shell, then
``twin mirror --robot http://127.0.0.1:8080 --duration 10``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from twin._validate import output_dir
from twin.cli import Summary
from twin.experiments.config import resolve


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot", required=True, metavar="URL", help="the robot's REST API, e.g. http://192.168.0.1"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="mirror run folder (default runs/mirror-<UTC time>)"
    )
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files")
    p.add_argument("--config", type=Path, default=None, help="run configuration TOML (as for twin run)")
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="the local twin's robot profile under --config (a named one such as 'lab', or a TOML "
        "file from twin calibrate)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any configuration key, as for twin run (over --config; the named options given win)",
    )
    p.add_argument(
        "--trajectory", default=None, help="reference: lemniscate (default), circle, line, waypoints"
    )
    p.add_argument("--controller", default=None, help="lpv (default) or nominal")
    p.add_argument(
        "--duration", type=float, default=None, help="in [s] (default: one period of the reference)"
    )
    p.add_argument("--ts", type=float, default=None, help="MPC period in [s] (default 0.5)")
    p.add_argument("--pid-period", type=float, default=None, help="command/log period in [s] (default Ts/10)")
    p.add_argument("--noise", type=float, default=None, help="injected estimation error scale (default 0)")
    p.add_argument("--seed", type=int, default=None, help="seed of the injected error")
    p.add_argument("--x0", type=float, nargs=3, default=None, metavar=("X", "Y", "THETA"),
                   help="pose the robot's first odometry reading is taken as, in [m, m, rad]")  # fmt: skip
    p.add_argument("--sid", default="twin-mirror", help="client name sent as ?sid=")
    p.add_argument("--no-record", action="store_true", help="skip the rerun recording")
    from twin.live_target import add_live_argument

    add_live_argument(p)


def _cm(v: Any) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v * 100:.2f} cm"


def run(args: argparse.Namespace) -> Summary:
    from twin.experiments.mirror import mirror_report, run_mirror

    cfg = _mirror_config(args)
    out = output_dir(
        "--out",
        args.out or Path("runs") / time.strftime("mirror-%Y%m%d-%H%M%S", time.gmtime()),
        force=args.force,
    )
    from twin.commands.run import open_live

    live = open_live(args, "twin mirror")
    try:
        result = run_mirror(args.robot, cfg, out, sid=args.sid, record=not args.no_record, show_progress=True,
                            live=live)  # fmt: skip
    finally:
        if live is not None:
            live.close(out / "mirror.json")
    data = mirror_report(result, args.robot)
    lines = [*_link_lines(result, args.robot), *_fault_lines(result), *_comparison_lines(result)]
    if live is not None and live.stats is not None:
        from twin.viz.live import summary_lines

        lines.extend(summary_lines(live.stats))
        data["live"] = live.stats_dict()
    lines.append(
        f"  run folder   {result.run_dir}" + (f"; recording {result.recording}" if result.recording else "")
    )
    code = 130 if result.interrupted else (1 if result.fault is not None else 0)
    return Summary("\n".join(lines), data, exit_code=code)


def _mirror_config(args: argparse.Namespace) -> Any:
    """The run's configuration: on the robot's odometry, then the profile, the file and the options."""
    from twin.commands.run import parse_set

    named = {
        "reference.kind": args.trajectory,
        "controller.kind": args.controller,
        "run.duration": args.duration,
        "controller.ts": args.ts,
        "pid.period": args.pid_period,
        "estimator.noise": args.noise,
        "run.seed": args.seed,
        "reference.x0": list(args.x0) if args.x0 is not None else None,
    }
    cli = {**parse_set(args.set), **{k: v for k, v in named.items() if v is not None}}
    # a robot has no ground truth: the control stack sees its odometry, with no injected error by default;
    # precedence: these defaults < the profile < the TOML file < --set < the named options given
    base = {"estimator.source": "odometry", "estimator.noise": 0.0}
    if args.profile is not None:
        from twin.experiments.profiles import resolve_with_profile

        return resolve_with_profile(args.profile, args.config, cli, base=base)
    else:
        return resolve(args.config, cli, base=base)


def _link_lines(result: Any, robot: str) -> list[str]:
    """The summary's first lines: duration, readings, round trips, the twin's lag, the robot's age."""
    n_odo, n_cmd = result.counts.get("odometry", 0), result.counts.get("commands", 0)
    o_rtt, c_rtt = result.odometry_rtt, result.command_rtt
    lines = [
        f"mirror run on {robot}: {result.duration:.2f} s"
        + (" (interrupted)" if result.interrupted else "")
        + f", {n_odo} odometry readings, {n_cmd} commands",
        f"  round trips  odometry p50 {o_rtt['p50'] * 1e3:.1f} ms, p99 {o_rtt['p99'] * 1e3:.1f} ms; "
        f"omnidrive p50 {c_rtt['p50'] * 1e3:.1f} ms"
        + (f"; {result.counts['retries']} lost answers retried" if result.counts.get("retries") else ""),
    ]
    lag, live_cmp = result.twin_lag, result.live
    if lag:
        behind = lag.get("max", 0.0) > 0.1
        text = (f"  twin         replayed in its own process; lag behind the robot max "
                f"{lag['max'] * 1e3:.0f} ms, {lag['final'] * 1e3:.0f} ms when the robot stopped")  # fmt: skip
        if behind:
            text += " (it fell behind and caught up after the run; the robot's commands never waited)"
        if live_cmp.get("compared"):
            text += f"; live odometry deviation max {_cm(live_cmp.get('max_deviation'))}"
        lines.append(text)
    age = result.robot_state_age
    if age.get("n") and age["max"] > 0.02:  # a served twin that trailed the wall clock (a busy host)
        lines.append(f"  robot late   its state was up to {age['max'] * 1e3:.0f} ms old (p99 "
                     f"{age['p99'] * 1e3:.0f} ms: a served twin behind real time); readings judged at the "
                     "time they describe")  # fmt: skip
    return lines


def _fault_lines(result: Any) -> list[str]:
    """A link fault, the faults the monitor detected and whether the robot acknowledged the zero."""
    from twin.hardware.client import FAILSAFE_RETRY

    lines = []
    if result.fault is not None:
        f = result.fault
        lines.append(f"  LINK FAULT   {f.kind} at t = {f.time:.3f} s: {f.detail}")
    for d in result.faults_detected:
        wheel = "" if d.wheel is None else f" wheel {d.wheel}"
        lines.append(
            f"  FAULT        {d.kind}{wheel} at t = {d.t:.2f} s (onset {d.t_onset:.2f} s): {d.evidence}"
        )
    if result.stop_confirmed is True:
        lines.append("  stopped      the robot acknowledged the zero command")
    elif result.stop_confirmed is False:
        lines.append(
            "  NOT STOPPED  the zero command never reached the robot (no acknowledgment in "
            f"{FAILSAFE_RETRY:g} s of retries): only its own watchdog (200 ms) stops it"
        )
    return lines


def _comparison_lines(result: Any) -> list[str]:
    """Real − twin on truth and odometry (or why not compared)."""
    lines = []
    for signal, c in result.comparison.items():
        label = "truth" if signal == "true" else "odometry"
        if "error" in c:
            lines.append(f"  {label:<9}    not compared: {c['error']}")
            continue
        r, fe = c["rmse"], c["final_error"]
        lines.append(
            f"  {label:<9}    real − twin RMSE x {_cm(r['x'])}, y {_cm(r['y'])}, "
            f"θ {math.degrees(r['theta']):.2f}°; "
            f"final {_cm(fe['position'])}; drift {c['drift_per_metre'] * 100:.2f} cm/m; "
            f"lag {c['time_lag'] * 1e3:.0f} ms"
        )
    if not result.truth_available:
        lines.append("  (the robot offers no ground truth: compared on odometry only)")
    return lines
