"""Identify the free-wheel model of `twin.faults.tolerance` on the physical twin and print it.

For wheel i unpowered (``Twin.set_fault(i, "free")``), 16 steady open-loop drives (8 directions at
0.25 m/s × ω ∈ {0, 0.3} rad/s, 1.5 s to settle, 1.5 s averaged) give the realised twists; their best
plane's normal is g_i (scaled so g_ω = 1). Printed per wheel: g_i, the plane's singular values (how flat
the set is), the driven wheels' rim-speed error, the linear model's worst twist error, g_1 turned to
wheel i (the symmetry the tolerance uses), and the momentum argument's g for comparison.

    python benchmarks/identify_free_wheel.py
"""

from __future__ import annotations

import math

import numpy as np

from twin import kinematics
from twin.faults.tolerance import FREE_WHEEL_G1, free_wheel_row
from twin.params import ROBOTINO4
from twin.robot.sim import Twin


def identify(i: int) -> None:
    j = kinematics.jacobian()
    tw = Twin(control_period=0.01)
    tw.set_fault(i, "free")
    cmds, real = [], []
    for ang in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False):
        for w in (0.0, 0.3):
            u = np.array([0.25 * math.cos(ang), 0.25 * math.sin(ang), w])
            tw.reset((0.0, 0.0, 0.0))
            wheels = kinematics.twist_to_wheel_speeds(u)
            got = []
            for k in range(300):
                tw.step(wheels)
                if k >= 150:
                    got.append(tw.twist())
            cmds.append(u)
            real.append(np.mean(got, axis=0))
    u, ur = np.array(cmds), np.array(real)
    _, sv, vt = np.linalg.svd(ur)
    g = vt[-1] / vt[-1][2]
    others = [k for k in range(3) if k != i]
    n = np.linalg.svd(j[others])[2][-1]
    pred = u - np.outer(u @ g, n) / (g @ n)
    # yaw inertia: chassis + three wheels at L (hub and rollers as point masses, an estimate)
    p = ROBOTINO4
    m = np.diag([p.mass, p.mass, p.base_inertia[2] + 3 * p.wheel_mass * p.wheel_distance**2])
    gm = m @ n
    print(f"wheel {i + 1}: g = {np.round(g, 3)}  singular values {np.round(sv, 3)}")
    print(f"  driven wheels' rim-speed error max {np.abs((ur - u) @ j[others].T).max():.4f} m/s")
    print(f"  linear model twist error max (vx, vy, ω) {np.round(np.abs(pred - ur).max(axis=0), 3)}")
    print(f"  g_1 turned to wheel {i + 1}: {np.round(free_wheel_row(i), 3)} (g_1 = {FREE_WHEEL_G1})")
    print(f"  momentum argument (n · M u conserved): g = {np.round(gm / gm[2], 2)}")


if __name__ == "__main__":
    for wheel in range(3):
        identify(wheel)
