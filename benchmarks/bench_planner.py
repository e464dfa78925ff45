"""Cost of planning, sensing and obstacle constraints, beside the physics they ride on.

Figures (best of ``--repeat`` runs of each, one thread; on a shared machine take them as upper bounds):
  plan lab          planner.plan on the lab map, corner → storage station (target <= 100 ms)
  plan clutter      the same on seeded clutter worlds (mean over seeds 0..9)
  physics / 50 ms   mj_step for one 20 Hz wheel-PID period on the lab scene (25 steps of 2 ms)
  IR 9 beams        sensors.ir_distances (9 × 7 rays, voltage model, noise)
  laser scan        sensors.laser_scan (683 rays, noise)
  half-planes       avoidance.obstacle_half_planes, Hp = 5, K = 4, lab map + 50 scan hits
  stop decision     avoidance.StopAndResume on IR points
The ratios put each per-period cost over the physics of one 50 ms period.

    python benchmarks/bench_planner.py [--repeat 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from twin.avoidance import StopAndResume, ir_points_local, obstacle_half_planes, thin
from twin.planning.planner import plan
from twin.robot import sim
from twin.robot.sensors import ir_distances, laser_scan
from twin.worlds import load_world
from twin.worlds.clutter import clutter_world
from twin.worlds.scene import add_world_to_spec


def best(fn, repeat: int, inner: int) -> float:
    """Best mean seconds per call over ``repeat`` batches of ``inner`` calls."""
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        out.append((time.perf_counter() - t0) / inner)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    lab = load_world("lab")
    clutter = [clutter_world(s) for s in range(10)]
    spec = mujoco.MjSpec.from_file(str(sim.SCENE_XML))
    add_world_to_spec(spec, lab)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:3] = [lab.start.x, lab.start.y, 0.0625]
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    ref = plan(lab)
    window = ref.sample(2.0 + 0.5 * np.arange(1, 6))[:, :2]
    hits = thin(laser_scan(model, data).points(), 0.05)[:50]
    footprints = lab.footprints()
    stop = StopAndResume()
    ir = ir_distances(model, data)
    twist = np.array([0.3, 0.0, 0.0])

    def physics():
        mujoco.mj_step(model, data, nstep=25)

    fig = {
        "plan_lab_ms": 1e3 * best(lambda: plan(lab), args.repeat, 5),
        "plan_clutter_ms": 1e3 * best(lambda: [plan(w) for w in clutter], args.repeat, 1) / len(clutter),
        "physics_50ms_us": 1e6 * best(physics, args.repeat, 40),
        "ir_us": 1e6 * best(lambda: ir_distances(model, data, rng), args.repeat, 100),
        "laser_us": 1e6 * best(lambda: laser_scan(model, data, rng), args.repeat, 100),
        "half_planes_us": 1e6 * best(lambda: obstacle_half_planes(window, footprints, hits), args.repeat, 50),
        "stop_us": 1e6 * best(lambda: stop(0.0, twist, ir_points_local(ir)), args.repeat, 200),
    }
    phys = fig["physics_50ms_us"]
    for k in ("ir_us", "laser_us", "half_planes_us", "stop_us"):
        fig[k.replace("_us", "_over_physics")] = fig[k] / phys
    if args.json:
        print(json.dumps(fig))
        return
    print(f"plan lab           {fig['plan_lab_ms']:8.1f} ms   (target <= 100 ms)")
    print(f"plan clutter       {fig['plan_clutter_ms']:8.1f} ms   (mean of 10 seeded worlds)")
    print(f"physics / 50 ms    {phys:8.0f} us")
    for name, k in (("IR 9 beams", "ir"), ("laser scan", "laser"), ("half-planes", "half_planes"),
                    ("stop decision", "stop")):
        ratio = fig[k + "_over_physics"]
        print(f"{name:18s} {fig[k + '_us']:8.0f} us   {ratio:6.3f} × physics of one period")


if __name__ == "__main__":
    main()
