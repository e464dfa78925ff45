"""``twin drive``: an open-loop run of the physical twin at a constant local twist.

The wheel set points are J · twist / r with r the rollers' envelope radius (0.0625 m); no feedback on the
pose. It reports what the robot really did (ground truth) beside what its odometry believes.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import kinematics
from twin._validate import finite_float, finite_vector, in_range, output_dir
from twin.cli import Summary
from twin.errors import ConfigError
from twin.params import ROBOTINO4
from twin.progress import progress
from twin.robot.sim import Twin
from twin.runlog import RunWriter
from twin.types import Pose2D

MAX_DURATION = 3600.0
"""Longest drive accepted in [s]."""
MAX_SPEED = 10.0
"""Largest |vx|, |vy| accepted in [m/s] (five times the wheel limit; faster is scaled down to it)."""
MAX_RATE = 30.0
"""Largest |omega| accepted in [rad/s]."""
MAX_START = 100.0
"""Largest |x|, |y| of the start pose in [m]: the floor of the scene; MuJoCo loses precision far out."""


@dataclass(frozen=True)
class DriveResult:
    """Outcome of an open-loop drive; poses in the world frame, start pose subtracted nowhere."""

    duration: float
    distance: float
    final_pose: Pose2D
    odometry: Pose2D
    wheel_speeds: np.ndarray
    limited: bool
    warnings: dict[str, int]
    interrupted: bool = False

    @property
    def error(self) -> np.ndarray:
        """Odometry minus truth: (dx, dy [m], dθ [rad], θ wrapped)."""
        d = self.odometry.as_array() - self.final_pose.as_array()
        d[2] = kinematics.wrap_angle(d[2])
        return d


def drive(
    twist: np.ndarray,
    duration: float,
    *,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    twin: Twin | None = None,
    out: Path | None = None,
    show_progress: bool = False,
) -> DriveResult:
    """Drive the twin open loop at ``twist`` [m/s, m/s, rad/s] for ``duration`` [s].

    Writes the time series to ``out/timeseries.csv`` when ``out`` is given (kept if interrupted).
    """
    twist = finite_vector("twist", twist, 3)
    duration = in_range("duration", duration, 0.0, MAX_DURATION)
    twin = twin or Twin()
    twin.reset(start)
    wheels, scale = kinematics.scale_to_limit(
        kinematics.twist_to_wheel_speeds(twist, twin.params), twin.wheel_speed_limit
    )
    limited = scale < 1.0
    n = round(duration / twin.control_period)
    writer = None
    if out is not None:
        cols = ["t", "x_true", "y_true", "theta_true", "x_odom", "y_odom", "theta_odom"]
        cols += [f"w{i}_ref" for i in (1, 2, 3)] + [f"w{i}_meas" for i in (1, 2, 3)]
        cols += [f"wheel{i}_angle" for i in (1, 2, 3)]
        writer = RunWriter(out, cols)
    interrupted = False
    bar = progress(n * twin.control_period, "drive") if show_progress else None
    try:
        for _ in range(n):
            twin.step(wheels)
            if writer is not None:
                p, o = twin.pose(), twin.odometry()
                row = {"t": twin.time, "x_true": p.x, "y_true": p.y, "theta_true": p.theta}
                row.update(x_odom=o.x, y_odom=o.y, theta_odom=o.theta)
                ref, meas, ang = twin.wheel_command(), twin.wheel_speeds(), twin.wheel_angles()
                for i in range(3):
                    row[f"w{i + 1}_ref"] = ref[i]
                    row[f"w{i + 1}_meas"] = meas[i]
                    row[f"wheel{i + 1}_angle"] = ang[i]
                writer.write(row)
            if bar is not None:
                bar.update(twin.control_period)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if writer is not None:
            writer.close()
        if bar is not None:
            bar.close()
    return DriveResult(
        duration=twin.time,
        distance=twin.distance_travelled(),
        final_pose=twin.pose(),
        odometry=twin.odometry(),
        wheel_speeds=wheels,
        limited=limited,
        warnings=twin.warnings(),
        interrupted=interrupted,
    )


def robot_twin(profile: str | Path | None, config: Path | None) -> Twin:
    """The twin of the robot that ``profile`` and ``config`` describe (defaults <- profile <- the config's
    ``[robot]``; nominal without either); only the robot's tables are used."""
    if profile is None and config is None:
        return Twin()
    from twin.experiments.profiles import robot_config
    from twin.robot.sim import Perturbation

    r = robot_config(profile, config)
    return Twin(r.params(), perturbation=Perturbation(floor_friction=r.floor))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vx", type=float, default=None, help=f"forward speed in [m/s], |vx| <= {MAX_SPEED:g}")
    p.add_argument("--vy", type=float, default=None, help=f"sideways speed in [m/s], |vy| <= {MAX_SPEED:g}")
    p.add_argument("--omega", type=float, default=None, help=f"turn rate in [rad/s], |omega| <= {MAX_RATE:g}")
    p.epilog = "With no speed given: vx = 0.5 m/s, the paper's odometry test (§3.1.3); unset speeds are 0."
    p.add_argument("--duration", type=float, default=10.0, help=f"in [s], 0..{MAX_DURATION:g} (default 10)")
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "THETA"),
        help=f"start pose in [m, m, rad], |x|, |y| <= {MAX_START:g}",
    )
    p.add_argument("--out", type=Path, default=None, help="write timeseries.csv into this folder")
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="the robot of a profile: a named one such as 'lab', or a TOML file from twin calibrate "
        "(default: the nominal robot)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="take the robot from a run configuration's [robot] tables (over --profile)",
    )
    p.add_argument(
        "--drift",
        action="store_true",
        help="the paper's odometry test (§3.1.3): 4 s at 0.5 m/s in x, the same in y, 10 s at 0.5 rad/s, "
        "each from rest through the wheel PID, stopped and settled; odometry error beside the paper's",
    )

    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files")

def drift_summary(twin: Twin, profile: str | None) -> Summary:
    """The paper's three odometry-drift figures of ``twin``'s robot (`twin.calibration.drift`)."""
    from twin.calibration.drift import PAPER_DRIFT, drift_figures

    d = drift_figures(twin.params, twin.perturbation.floor_friction).as_dict()
    robot = f"profile {profile}" if profile else "this robot"
    lines = [
        f"odometry drift ({robot}; paper §3.1.3): each drive from rest through the wheel PID, then stopped",
        "                           this twin   paper",
        f"  x, 4 s at 0.5 m/s        {d['x_cm_per_m']:5.2f}       {PAPER_DRIFT['x_cm_per_m']:g}  cm per m",
        f"  y, 4 s at 0.5 m/s        {d['y_cm_per_m']:5.2f}       {PAPER_DRIFT['y_cm_per_m']:g}  cm per m",
        f"  turn, 10 s at 0.5 rad/s  {d['rotation_deg']:5.2f}       {PAPER_DRIFT['rotation_deg']:g}  deg",
    ]
    return Summary("\n".join(lines), {"drift": d, "paper": dict(PAPER_DRIFT), "profile": profile})


def run(args: argparse.Namespace) -> Summary:
    twin = robot_twin(args.profile, args.config)
    if args.drift:
        if any(getattr(args, n) is not None for n in ("vx", "vy", "omega")) or args.out is not None:
            raise ConfigError("--drift runs its own three drives: leave out --vx, --vy, --omega and --out")
        return drift_summary(twin, args.profile)
    given = [getattr(args, n) for n in ("vx", "vy", "omega")]
    if all(v is None for v in given):
        given = [0.5, 0.0, 0.0]
    limits = (MAX_SPEED, MAX_SPEED, MAX_RATE)
    twist = np.array(
        [
            in_range(f"--{n}", v or 0.0, -lim, lim)
            for n, v, lim in zip(("vx", "vy", "omega"), given, limits, strict=True)
        ]
    )
    if not 0 <= finite_float("--duration", args.duration) <= MAX_DURATION:
        raise ConfigError(f"--duration must be in [0, {MAX_DURATION:g}] s, got {args.duration}")
    start = (
        in_range("--start X", args.start[0], -MAX_START, MAX_START),
        in_range("--start Y", args.start[1], -MAX_START, MAX_START),
        in_range("--start THETA", args.start[2], -1e3, 1e3),
    )
    out = None if args.out is None else output_dir("--out", args.out, force=args.force)
    res = drive(twist, args.duration, start=start, twin=twin, out=out, show_progress=True)
    p0 = np.asarray(args.start, dtype=float)
    p, o, e = res.final_pose, res.odometry, res.error
    straight = float(np.hypot(p.x - p0[0], p.y - p0[1]))
    rpm = kinematics.wheel_speed_to_rpm(res.wheel_speeds, ROBOTINO4.gear_ratio)
    lines = [
        f"open-loop drive: vx {twist[0]:g} m/s, vy {twist[1]:g} m/s, omega {twist[2]:g} rad/s "
        f"for {res.duration:.2f} s" + (" (interrupted)" if res.interrupted else ""),
        f"  motor set points   {', '.join(f'{r:.0f}' for r in rpm)} rpm"
        + ("  (twist scaled down to the 3000 rpm limit)" if res.limited else ""),
        f"  distance travelled {res.distance:.4f} m (path), {straight:.4f} m (start to end)",
        f"  final pose (truth) x {p.x:+.4f} m  y {p.y:+.4f} m  theta {math.degrees(p.theta):+.3f} deg",
        f"  odometry estimate  x {o.x:+.4f} m  y {o.y:+.4f} m  theta {math.degrees(o.theta):+.3f} deg",
        f"  odometry - truth   x {e[0]:+.4f} m  y {e[1]:+.4f} m  theta {math.degrees(e[2]):+.3f} deg"
        + (f"  ({100 * math.hypot(e[0], e[1]) / res.distance:.2f} cm per m)" if res.distance > 0.01 else ""),
    ]
    if res.warnings:
        lines.append(f"  MuJoCo warnings: {res.warnings}")
    if args.out is not None:
        lines.append(f"  time series: {args.out / 'timeseries.csv'}")
    data = {
        "command": {"vx": twist[0], "vy": twist[1], "omega": twist[2]},
        "duration_s": res.duration,
        "interrupted": res.interrupted,
        "distance_m": res.distance,
        "displacement_m": straight,
        "final_pose": {"x": p.x, "y": p.y, "theta": p.theta},
        "odometry": {"x": o.x, "y": o.y, "theta": o.theta},
        "odometry_error": {"x": e[0], "y": e[1], "theta": e[2]},
        "motor_rpm": rpm,
        "limited": res.limited,
        "mujoco_warnings": res.warnings,
    }
    return Summary("\n".join(lines), data, exit_code=130 if res.interrupted else 0)
