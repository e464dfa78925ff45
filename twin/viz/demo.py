"""A small closed-loop twin run for the recorder's tests and benchmark: a P controller on a circle.

It fills every column ``twin run`` writes (reference, estimate, truth, odometry, command, wheel speeds
and angles, distance sensors, bumper, a solve time and status every "MPC" period, and predicted
horizons), with a box next to the circle so the distance sensors see something. Not a controller of the
paper's stack: that is ``twin.control``; this only needs to be real physics with a seeded estimate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import kinematics
from twin.runlog import RunWriter
from twin.sim import DISTANCE_SENSORS, Obstacle, Twin

COLUMNS = [
    "t",
    *(f"{a}_{k}" for k in ("ref", "est", "true", "odom") for a in ("x", "y", "theta")),
    "vx_cmd",
    "vy_cmd",
    "omega_cmd",
    "w1_ref",
    "w2_ref",
    "w3_ref",
    "w1_meas",
    "w2_meas",
    "w3_meas",
    "wheel1_angle",
    "wheel2_angle",
    "wheel3_angle",
    *DISTANCE_SENSORS,
    "bumper",
    "solve_time",
    "status",
]


@dataclass(frozen=True)
class CircleRun:
    """Settings of the demo run.

    Attributes:
        duration: Simulated time in [s].
        radius: Circle radius in [m].
        period: Time for one lap in [s].
        centre: Circle centre (x, y) in [m].
        gain: Position / heading feedback gain in [1/s].
        noise: Standard deviation of the estimate's position error in [m] (θ gets noise / radius [rad]).
        plan_period: Time between "MPC steps" (solve time, status, predicted horizon) in [s].
        horizon: Predicted steps per plan.
        seed: Seed of the estimate's noise.
    """

    duration: float = 4.0
    radius: float = 0.5
    period: float = 12.0
    centre: tuple[float, float] = (1.0, 1.0)
    gain: float = 2.0
    noise: float = 0.002
    plan_period: float = 0.5
    horizon: int = 5
    seed: int = 0

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference pose (x, y, θ) [m, m, rad] and its world velocity at time ``t`` [s]."""
        w = 2 * math.pi / self.period
        a = w * t - math.pi / 2
        cx, cy = self.centre
        pose = np.array([cx + self.radius * math.cos(a), cy + self.radius * math.sin(a), a + math.pi / 2])
        vel = np.array([-self.radius * w * math.sin(a), self.radius * w * math.cos(a), w])
        return pose, vel


def run_circle(
    run_dir: Path | None, cfg: CircleRun = CircleRun(), *, twin: Twin | None = None
) -> dict[str, np.ndarray]:
    """Simulate ``cfg`` and return its columns; with ``run_dir`` also write them there via `RunWriter`."""
    tw = twin or Twin(
        obstacles=(Obstacle(cfg.centre[0] + cfg.radius + 0.35, cfg.centre[1], (0.05, 0.3, 0.15)),)
    )
    rng = np.random.default_rng(cfg.seed)
    start, _ = cfg.reference(0.0)
    tw.reset(tuple(start))
    dt = tw.control_period
    n = round(cfg.duration / dt)
    every = max(1, round(cfg.plan_period / dt))
    writer = RunWriter(run_dir, COLUMNS) if run_dir is not None else None
    rows: dict[str, list[float]] = {c: [] for c in COLUMNS}
    try:
        for k in range(n):
            t = tw.time
            ref, ref_vel = cfg.reference(t)
            odo = tw.odometry().as_array()
            est = odo + rng.normal(0.0, cfg.noise, 3) * np.array([1.0, 1.0, 1.0 / cfg.radius])
            c0 = time.perf_counter()
            err = ref - est
            err[2] = kinematics.wrap_angle(err[2])
            twist = kinematics.world_to_body(ref_vel + cfg.gain * err, est[2])
            wheel_ref = kinematics.twist_to_wheel_speeds(twist, tw.params)
            solve = time.perf_counter() - c0
            truth = tw.pose().as_array()
            row = dict(zip(COLUMNS[1:13], [*ref, *est, *truth, *odo], strict=True))
            row.update(vx_cmd=twist[0], vy_cmd=twist[1], omega_cmd=twist[2], bumper=float(tw.bumper()))
            for i, (wr, wm, wa) in enumerate(
                zip(wheel_ref, tw.wheel_speeds(), tw.wheel_angles(), strict=True), 1
            ):
                row.update({f"w{i}_ref": wr, f"w{i}_meas": wm, f"wheel{i}_angle": wa})
            row.update(zip(DISTANCE_SENSORS, tw.distances(), strict=True))
            if k % every == 0:
                row.update(solve_time=solve, status=1.0)
                plan = np.array([cfg.reference(t + j * cfg.plan_period)[0] for j in range(cfg.horizon + 1)])
                plan[0] = est
                if writer is not None:
                    writer.write_plan(t, plan)
            row["t"] = t
            if writer is not None:
                writer.write(row)
            for c in COLUMNS:
                rows[c].append(float(row.get(c, np.nan)))
            tw.step(wheel_ref)
    finally:
        if writer is not None:
            writer.close()
    return {c: np.asarray(v) for c, v in rows.items()}
