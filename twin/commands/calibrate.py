"""``twin calibrate RUN... [--fit PARAMS] [--out PROFILE.toml]``: fit the twin to recorded drives.

Each RUN is a mirror run folder or a log CSV (`twin.calibration.logs`); ``--holdout RUN`` logs are only
replayed, before and after, to check the fit on drives it did not see. The fit replays each log's command
stream through the twin and adjusts the chosen parameters (`twin.calibration.fit.FITTABLE`) until the
twin's odometry and truth match the robot's; the result is a profile TOML for ``--profile``. A bad log is
a one-line error before anything is written.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from twin.cli import Summary


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="mirror run folder or log CSV")
    p.add_argument(
        "--fit",
        metavar="PARAMS",
        help="comma-separated parameters (default: per-wheel rolling and "
        "odometry radii, and L or gyro_scale); an unknown name lists the valid ones",
    )
    p.add_argument(
        "--holdout",
        action="append",
        default=[],
        type=Path,
        metavar="RUN",
        help="a log checked but not fitted (repeatable)",
    )
    p.add_argument(
        "--profile", metavar="NAME|FILE", help="start from this profile (default: the nominal robot)"
    )
    p.add_argument(
        "--heading",
        choices=("wheels", "gyro"),
        help="the robot's odometry heading source (default: the profile's, else wheels)",
    )
    p.add_argument("--pid-period", type=float, default=0.05, metavar="S", help="robot's wheel PID period [s]")
    p.add_argument("--out", type=Path, metavar="PROFILE.toml", help="write the fitted profile here")
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite --out even if it is not a profile twin calibrate wrote",
    )


def _rms(ds) -> str:
    return ", ".join(f"{d.position * 100:.2f} cm" for d in ds)


def run(args: argparse.Namespace) -> Summary:
    from dataclasses import replace

    from twin.calibration import fit as F
    from twin.calibration.logs import read_log
    from twin.errors import ConfigError
    from twin.experiments.profiles import check_profile_out, load_profile, profile_of, robot_of, write_profile

    if not 0.002 <= args.pid_period <= 1.0 or not math.isfinite(args.pid_period):
        raise ConfigError(f"--pid-period must be in [0.002, 1] s, got {args.pid_period}")
    base = load_profile(args.profile) if args.profile else {}
    params, floor = robot_of(base)
    if args.heading:
        params = replace(params, odometry=replace(params.odometry, heading=args.heading))
    names = F.parse_fit(args.fit, params)
    logs = [read_log(r) for r in args.runs]
    hold = [read_log(r) for r in args.holdout]
    if args.out is not None:  # before the fit: its work is not to be lost to a bad --out
        check_profile_out(args.out, args.force)
    from twin.progress import progress

    bar = progress(F.max_replays(len(logs), names, len(hold)), "twin calibrate (at most)", unit="replay")
    try:
        res = F.calibrate(
            logs, params, names, holdout=hold, pid_period=args.pid_period, floor_friction=floor,
            on_replay=bar.update,
        )  # fmt: skip
    except KeyboardInterrupt:
        print("twin calibrate: interrupted before the fit finished; no profile written", file=sys.stderr)
        raise
    finally:
        bar.close()
    lines = [
        f"twin calibrate: {len(logs)} log(s), {sum(lg.duration for lg in logs):.1f} s; "
        f"{res.iterations} outer iterations, {res.replays} twin replays",
        f"  {'parameter':<26}{'start':>11}{'fitted':>11}{'± 1σ':>11}   bounds",
    ]
    for e in res.estimates:
        std = "n/a" if math.isnan(e.std) else f"{e.std:.2g}"
        lines.append(
            f"  {e.name:<26}{e.start:>11.5g}{e.value:>11.5g}{std:>11}   [{e.lo:g}, {e.hi:g}] {e.unit}"
        )
    lines.append(
        "  identifiability (singular values, columns scaled by bound width): "
        + " ".join(f"{s:.3g}" for s in res.singular_values)
        + f"; residuals correlated over {res.residual_correlation:.3g} samples (σ include it)"
    )
    lines.append(
        f"  twin vs robot position RMSE, fitted logs: before {_rms(res.before)}; after {_rms(res.after)}"
    )
    if hold:
        lines.append(f"  hold-out logs: before {_rms(res.holdout_before)}; after {_rms(res.holdout_after)}")
    lines += [f"  note: {n}" for n in res.notes]
    profile = profile_of(res.params, base)
    if args.out is not None:
        header = "\n".join([f"twin calibrate {' '.join(str(r) for r in args.runs)}", *lines[1:]])
        write_profile(args.out, profile, header)
        lines.append(f"  profile: {args.out}")
    data = {
        "estimates": {e.name: e.as_dict() for e in res.estimates},
        "singular_values": res.singular_values.tolist(),
        "residual_correlation": res.residual_correlation,
        "before": [d.__dict__ for d in res.before],
        "after": [d.__dict__ for d in res.after],
        "holdout_before": [d.__dict__ for d in res.holdout_before],
        "holdout_after": [d.__dict__ for d in res.holdout_after],
        "profile": profile,
        "out": None if args.out is None else str(args.out),
        "notes": list(res.notes),
    }
    return Summary("\n".join(lines), data)
