"""``twin identify-motor``: paper §3.1.2 on the twin: a 1000 rpm set point step on the three motors, the
wheel speeds sampled every 10 ms, K and τ of K/(τs + 1) fitted by least squares, printed beside the paper's
K = 1, τ = 0.05 s. Writes ``samples.csv`` (t, set point, three measured motor speeds, fitted, in rpm),
``summary.json`` and the Fig. 7 equivalent (``fig07_motor.png``) into ``--out``.

The samples and the fit come from `twin.identification.identify_motor`.
"""

from __future__ import annotations

import argparse
import csv
import json
from datetime import datetime
from pathlib import Path
from typing import Any

from twin._validate import missing_dirs, output_dir, remove_if_empty
from twin.calibration.identification import (
    LOOPS,
    PAPER_K,
    PAPER_TAU,
    MotorIdentification,
    first_order_step,
    identify_motor,
)
from twin.cli import Summary
from twin.errors import ConfigError
from twin.robot.plants import PLANTS

SAMPLES_FILE = "samples.csv"
SUMMARY_FILE = "summary.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plant", default=None, help=f"{', '.join(PLANTS)} (default: the --config's robot.plant, else twin)"
    )
    p.add_argument(
        "--loop",
        default="pid",
        help="pid: step the wheel PID's reference (the loop the MPC drives, default); motor: motors alone",
    )
    p.add_argument("--rpm", default="1000", help="motor set point of the step in [rpm] (default 1000)")
    p.add_argument("--duration", default="1.0", help="time recorded after the step in [s] (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/identify-<timestamp>)")
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files")
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="the robot of a profile: a named one such as 'lab', or a TOML file from twin calibrate "
        "(its per-wheel loop gain and response time are what the step shows)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="take the robot from a run configuration (over --profile)",
    )


def _float(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--{name} must be a number, got {text!r}") from None


def write_outputs(ident: MotorIdentification, out: Path) -> dict[str, Any]:
    """samples.csv, summary.json and (if twin.viz is there) the Fig. 7 PNG; returns the summary dict."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / SAMPLES_FILE).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "set_rpm", "m1_rpm", "m2_rpm", "m3_rpm", "fit1_rpm", "fit2_rpm", "fit3_rpm"])
        for i, t in enumerate(ident.t):
            w.writerow(
                [repr(float(v)) for v in (t, ident.set_point[i], *ident.measured[i], *ident.fitted[i])]
            )
    summary = {
        "plant": ident.plant,
        "loop": ident.loop,
        "step_rpm": ident.step_rpm,
        "sample_period_s": ident.sample_period,
        "t_step_s": ident.t_step,
        "K": ident.gain,
        "tau_s": ident.tau,
        "per_motor": [{"K": f.gain, "tau_s": f.tau, "rms": f.rms} for f in ident.fits],
        "paper": {"K": PAPER_K, "tau_s": PAPER_TAU},
        "samples": len(ident.t),
        "outputs": [SAMPLES_FILE, SUMMARY_FILE],
    }
    try:
        from twin.viz.figures import FIG07, motor_response
    except ImportError:
        summary["figure_note"] = "Fig. 7 skipped: twin.viz is not available"
    else:
        motor_response(
            out / FIG07,
            ident.t,
            ident.set_point,
            ident.measured,
            ident.fitted,
            fits=[(f.gain, f.tau) for f in ident.fits],
            paper=(
                first_order_step(ident.t, ident.step_rpm, PAPER_K, PAPER_TAU, ident.t_step),
                f"paper: K = {PAPER_K:g}, τ = {PAPER_TAU * 1e3:g} ms",
            ),
            unit="rpm",
        )
        summary["outputs"].append(FIG07)
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run(args: argparse.Namespace) -> Summary:
    from twin.experiments.profiles import robot_config

    robot = robot_config(args.profile, args.config)
    plant = args.plant if args.plant is not None else robot.plant
    if plant not in PLANTS:
        raise ConfigError(f"--plant must be one of {', '.join(PLANTS)}; got {plant!r}")
    if args.loop not in LOOPS:
        raise ConfigError(f"--loop must be one of {', '.join(LOOPS)}; got {args.loop!r}")
    if plant == "kinematic" and robot.floor is not None:
        raise ConfigError(
            "the kinematic plant has no floor: leave robot.friction and robot.floor_friction unset"
        )
    step_rpm, duration = _float("rpm", args.rpm), _float("duration", args.duration)
    out = args.out or Path("runs") / f"identify-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    new_dirs = missing_dirs(out)
    out = output_dir("--out", out, force=args.force)  # before the identification: a bad --out at once
    try:
        ident = identify_motor(
            plant=plant,
            params=robot.params(),
            floor_friction=robot.floor,
            loop=args.loop,
            step_rpm=step_rpm,
            duration=duration,
        )
    except BaseException:
        remove_if_empty(new_dirs)  # a step or duration out of range leaves no empty folder behind
        raise
    data = write_outputs(ident, out)
    data["out"] = str(out)
    what = "wheel PID + motor" if ident.loop == "pid" else "motor alone"
    lines = [
        f"identify-motor: {ident.step_rpm:g} rpm step on the three motors ({what}, {ident.plant} plant), "
        f"{len(ident.t)} samples every {ident.sample_period * 1e3:g} ms",
        "                 K         τ [s]",
        f"  this twin    {ident.gain:.4f}    {ident.tau:.4f}",
        f"  paper        {PAPER_K:.4f}    {PAPER_TAU:.4f}",
        "  per motor    " + ", ".join(f"K {f.gain:.3f} τ {f.tau:.4f}" for f in ident.fits),
        f"  output: {out} ({', '.join(data['outputs'])})",
    ]
    if "figure_note" in data:
        lines.append(f"  {data['figure_note']}")
    return Summary("\n".join(lines), data)
