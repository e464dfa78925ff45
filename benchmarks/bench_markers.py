"""Cost and error of the marker estimator: render + detect per frame, the lab task's real-time factor with
and without it, and its emergent error beside the paper's injected one. Figures, never asserted.

    MUJOCO_GL=egl python benchmarks/bench_markers.py [--frames 100]
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from twin.estimation.markers import CameraModel, MarkerLocalizer
from twin.experiments import ExperimentConfig, run_experiment
from twin.robot.camera import CameraRenderer
from twin.robot.sim import Twin
from twin.worlds import load_world

LAB = {"world": {"load": "lab"}, "reference.kind": "plan", "reference.goal": [3.2, 3.15, 1.5708]}


def frames(n: int) -> None:
    world = load_world("lab")
    twin = Twin(world=world)
    cam = CameraRenderer(twin.model, twin.params.camera_resolution, plain=True)
    loc = MarkerLocalizer(world.markers, CameraModel.of(twin.params))
    poses = [(0.45, 0.4 + 2.6 * k / n, 0.6 * k / n) for k in range(n)]
    render, total = [], []
    cam.frame(twin.data.qpos)
    for p in poses:
        twin.reset(p)
        t0 = time.perf_counter()
        img = cam.frame(twin.data.qpos)
        t1 = time.perf_counter()
        loc.fix(img)
        total.append(time.perf_counter() - t0)
        render.append(t1 - t0)
    w, h = twin.params.camera_resolution
    print(f"{w}×{h}, plain (no shadows/reflection/skybox), {n} frames along the lab route:")
    for name, v in (("render", render), ("render + detect + fix", total)):
        p50, p99 = np.percentile(v, [50, 99]) * 1e3
        print(f"  {name:<22} p50 {p50:6.1f} ms  p99 {p99:6.1f} ms")
    cam.close()


def loop() -> None:
    rows = []
    for name, extra in (("truth + paper's error", {}), ("odometry", {"estimator.source": "odometry"}),
                        ("markers (10 Hz)", {"estimator.source": "markers"})):  # fmt: skip
        s = run_experiment(ExperimentConfig().with_overrides({**LAB, **extra})).summary
        rows.append((name, s))
    print("lab task (twin run --world lab --goal 3.2 3.15 1.5708):")
    for name, s in rows:
        e = s["estimation"]
        print(f"  {name:<22} {s['timing']['real_time_factor']:5.1f}× real time; estimate error RMS "
              f"{e['rms_position'] * 100:5.2f} cm, max {e['max_position'] * 100:5.2f} cm, heading RMS "
              f"{math.degrees(e['rms_heading']):5.2f}°; goal {s['goal_error'] * 100:5.2f} cm")  # fmt: skip
    b = 0.05
    print(f"  paper's injected model: uniform ±{b * 100:.0f} cm per axis: position RMS "
          f"{math.sqrt(2 * b * b / 3) * 100:.2f} cm, max {math.hypot(b, b) * 100:.2f} cm, heading RMS "
          f"{2 / math.sqrt(3):.2f}°")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    frames(args.frames)
    loop()


if __name__ == "__main__":
    main()
