"""Physics quality of the twin's drive: start-up slip, torque chatter, wheel lift-off, normal-force ripple,
bumper chatter; before (the old defaults: no set-point ramp, MuJoCo's default bumper contact) and after
(today's `RobotParams` defaults: the motor controller's ramp, the soft bumper strip), side by side.

    python benchmarks/bench_physics_quality.py [--ramp RAD_PER_S2]   # --ramp: an extra row with that ramp

- slip at start: step command 0.5 m/s along x from rest (wheel PID at 50 ms); the mean slip
  1 - (J v_true)_i / (r ω_i) over the driven wheels (|r ω_i| > 0.05 m/s) in the first 0.5 s, its largest
  value (spin: the wheels turn faster than the robot moves) and its most negative (skid: the robot runs
  ahead of its wheels), and the time to 90 % of 0.5 m/s;
- torque flips: the squares excitation (steps forward, left, turn, back, ...; 14 s): sign changes of a
  motor's torque between values beyond ±50 % of its limit, per second and motor;
- lift-off: fraction of control periods (10 ms) in which a wheel has no floor contact, same drive;
- ripple: std / mean of each wheel's floor normal force while cruising at 0.3 m/s (2-6 s);
- bumper: toggles of the bumper reading in 2 s pushing at 0.2 m/s against a wall, floor and rollers μ 0.3
  (and on the nominal floor, μ 0.9), and the strip's largest compression [mm] on the nominal floor (the
  chassis is 3.5 mm behind it).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from twin import kinematics
from twin.calibration.logs import excitation
from twin.control.pid import WheelPID
from twin.params import ROBOTINO4, RobotParams
from twin.robot.plants import TwinRobot
from twin.robot.sim import Obstacle, Perturbation, Twin


def robot(params: RobotParams, **kw) -> TwinRobot:
    twin = Twin(params, control_period=0.01, **kw)
    return TwinRobot(twin, WheelPID(0.05, limit=twin.wheel_speed_limit))


def start_slip(params: RobotParams) -> tuple[float, float, float]:
    r = robot(params)
    r.reset()
    r.command(np.array([0.5, 0.0, 0.0]))
    worst, skid, t90 = 0.0, 0.0, float("nan")
    for k in range(50):
        r.advance(0.01)
        tw = r.plant.twist()
        rim = r.plant.wheel_speeds() * params.wheel_radius
        ground = kinematics.twist_to_rim_speeds(tw, params)
        driven = np.abs(rim) > 0.05
        if driven.any():
            s = float(np.mean(1.0 - ground[driven] / rim[driven]))
            worst, skid = max(worst, s), min(skid, s)
        if np.isnan(t90) and tw[0] >= 0.45:
            t90 = (k + 1) * 0.01
    return worst, skid, t90


def chatter_and_liftoff(params: RobotParams) -> tuple[float, float]:
    r = robot(params)
    r.reset()
    t, cmd = excitation("squares", 14.0)
    lim = params.motor_torque_limit
    flips, off, n = 0, 0, 0
    last_sign = np.zeros(3)
    for k in range(len(t)):
        r.command(cmd[k])
        for _ in range(5):
            r.advance(0.01)
            tau = r.plant.motor_torques()
            big = np.abs(tau) > 0.5 * lim
            s = np.sign(tau) * big
            flips += int(np.sum((s != 0) & (last_sign != 0) & (s != last_sign)))
            last_sign = np.where(big, s, last_sign)
            off += int(np.sum(r.plant.wheel_normal_forces() <= 0.0))
            n += 3
    return flips / (3 * t[-1]), off / n


def ripple(params: RobotParams) -> float:
    r = robot(params)
    r.reset()
    r.command(np.array([0.3, 0.0, 0.0]))
    r.advance(2.0)
    f = []
    for _ in range(400):
        r.advance(0.01)
        f.append(r.plant.wheel_normal_forces())
    f = np.array(f)
    return float(np.mean(f.std(axis=0) / f.mean(axis=0)))


def bumper(params: RobotParams, mu: float) -> tuple[int, float]:
    wall = Obstacle(x=0.45, y=0.0, half_size=(0.1, 1.0, 0.2), yaw=0.0)
    p = replace(params, roller_friction=mu) if mu < params.roller_friction else params
    r = robot(p, perturbation=Perturbation(floor_friction=mu), obstacles=(wall,))
    r.reset()
    r.command(np.array([0.2, 0.0, 0.0]))
    r.advance(1.5)  # reach the wall (0.12 m away)
    tw = r.plant
    strip = tw.model.geom("bumper").id
    toggles, last, depth = 0, tw.bumper(), 0.0
    for _ in range(200):
        r.advance(0.01)
        b = tw.bumper()
        toggles += int(b != last)
        last = b
        for c in tw.data.contact[: tw.data.ncon]:
            if strip in (c.geom1, c.geom2):
                depth = max(depth, -float(c.dist))
    return toggles, depth


OLD_DEFAULTS = replace(
    ROBOTINO4,
    wheel_acceleration_limit=None,
    motor_lag=0.05,  # the whole identified response was the lag
    body_contact_solref=(0.02, 1.0),  # MuJoCo's defaults, what the bumper had before
    body_contact_solimp=(0.9, 0.95, 0.001),
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ramp", type=float, default=None, help="extra row: this ramp [rad/s²]")
    args = ap.parse_args()
    cases = {
        "before (old defaults)": OLD_DEFAULTS,
        f"after (ramp {ROBOTINO4.wheel_acceleration_limit:.1f} rad/s²)": ROBOTINO4,
    }
    if args.ramp is not None:
        cases[f"ramp {args.ramp:g} rad/s²"] = replace(ROBOTINO4, wheel_acceleration_limit=args.ramp)
    rows = {}
    for name, p in cases.items():
        slip, skid, t90 = start_slip(p)
        flips, off = chatter_and_liftoff(p)
        (b3, _), (b9, depth) = bumper(p, 0.3), bumper(p, 0.9)
        rows[name] = (slip, skid, t90, flips, off, ripple(p), b3, b9, depth)
    print(
        f"{'case':<28}{'spin':>7}{'skid':>8}{'t90 [s]':>9}{'flips/s':>9}{'off floor':>10}{'ripple':>8}"
        f"{'bumper μ.3':>11}{'μ.9':>5}{'[mm]':>6}"
    )
    for name, (slip, skid, t90, flips, off, rip, b3, b9, depth) in rows.items():
        print(
            f"{name:<28}{slip:>7.1%}{skid:>8.1%}{t90:>9.3f}{flips:>9.2f}{off:>10.2%}{rip:>8.1%}"
            f"{b3:>11d}{b9:>5d}{1000 * depth:>6.2f}"
        )


if __name__ == "__main__":
    main()
