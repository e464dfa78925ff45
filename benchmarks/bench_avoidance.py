"""The cost of obstacle avoidance in the closed loop: sensors every PID period and half-planes every MPC step.

In one run, interleaved and repeated (best of ``--repeat``; the machine is shared), the paper's lemniscate
(Ts 0.5 s, Hp 5, PID 0.05 s, injected error off) on the physical twin, built once and stepped with no
observer but the world monitor:

  off            the paper's box world (5 m x 2 m, no obstacle), avoidance off: the reference
  off + box      the same with the box of the mpc case moved off the curve (what one more geom costs the
                 physics, so the mpc row's ratio can be read without it)
  stop           the same world, the stop layer (nine IR beam fans every PID period)
  mpc            a box on the curve, the stop layer + map and IR half-planes in the MPC every step
  mpc + laser    the same with the 683-beam laser scan added to the MPC's sensed points every step
  replan         the lab, planner path to the storage station, a box the map lacks on it, IR + laser

Ratios are each mode's wall time over ``off`` (target ≤ 1.3× for stop and mpc). Also the per-call cost of
the parts: one IR reading (9 × 7 rays), one laser scan, one half-plane build (Hp 5 × 6 slots, one box), and
the planner on the lab map (target ≤ 100 ms).

With ``--clutter N``: the planner in closed loop (``stop`` mode) on N seeded random worlds
(``clutter:0`` .. ``clutter:N-1``, each generated with a path): share that reached the goal, collisions.

    python benchmarks/bench_avoidance.py [--repeat 3] [--clutter 50] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from twin.avoidance import obstacle_half_planes
from twin.errors import ConfigError
from twin.experiments import ExperimentConfig, build
from twin.planning.planner import plan
from twin.robot.sim import Twin
from twin.worlds import load_world, world_to_dict

BOX = {"shape": "box", "center": [3.08, 0.49], "half_size": [0.1, 0.1], "height": 0.4}
PAPER = {"name": "paper", "bounds": [0, 0, 5, 2], "start": [2.4, 1.0, 0.6747]}


def _cases() -> dict[str, dict]:
    lab = world_to_dict(load_world("lab"))["world"]
    lab["moving"] = [{"shape": "box", "half_size": [0.15, 0.15], "height": 0.4,
                      "path": [[0.5, 1.8], [0.5, 1.801]], "speed": 0.001}]
    base = {"estimator.noise": 0.0}
    return {
        "off": base | {"world": PAPER},
        "off + box": base | {"world": PAPER | {"obstacles": [BOX | {"center": [4.8, 1.8]}]}},
        "stop": base | {"world": PAPER, "avoidance.mode": "stop"},
        "mpc": base | {"world": PAPER | {"obstacles": [BOX]}, "avoidance.mode": "mpc"},
        "mpc + laser": base | {"world": PAPER | {"obstacles": [BOX]}, "avoidance.mode": "mpc",
                               "avoidance.sensors": "both"},
        "replan": base | {"world": lab, "reference.kind": "plan", "avoidance.mode": "replan",
                          "avoidance.sensors": "both"},
    }


def _run(over: dict) -> tuple[float, float, dict]:
    exp = build(ExperimentConfig().with_overrides(over))
    t0 = time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    layers = exp.avoidance.report() if exp.avoidance is not None else {}
    return wall, exp.t, {"collisions": exp.monitor.report(None)["collisions"], **layers}


def _per_call(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def _clutter(n: int) -> None:
    reached, collisions, walls, no_path = [], [], [], []
    for seed in range(n):
        over = {"estimator.noise": 0.0, "world": {"load": f"clutter:{seed}"}, "reference.kind": "plan",
                "avoidance.mode": "stop"}
        try:
            exp = build(ExperimentConfig().with_overrides(over))
        except ConfigError:  # no path at avoidance.margin (the worlds are drawn with a path at 0.05 m)
            no_path.append(seed)
            continue
        t0 = time.perf_counter()
        exp.run()
        walls.append(time.perf_counter() - t0)
        rep = exp.monitor.report(exp.avoidance.reference.final_pose())
        reached.append(bool(rep["reached_goal"]))
        collisions.append(rep["collisions"])
    ran = [s for s in range(n) if s not in no_path]
    missed = [s for s, r in zip(ran, reached, strict=True) if not r]
    m = len(reached)
    share = 100 * sum(reached) / max(m, 1)
    print(f"clutter: {sum(reached)}/{m} with a path reached the goal ({share:.0f} %), "
          f"{sum(collisions)} collisions, {sum(walls):.1f} s wall; missed {missed}; no path at the margin "
          f"{no_path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--clutter", type=int, default=0, metavar="N", help="also N seeded random worlds")
    args = ap.parse_args()
    if args.clutter:
        _clutter(args.clutter)
    cases = _cases()
    best = {k: np.inf for k in cases}
    sim_t, info = {}, {}
    for _ in range(args.repeat):
        for name, over in cases.items():
            wall, t, rep = _run(over)
            best[name] = min(best[name], wall)
            sim_t[name], info[name] = t, rep
    twin = Twin(world=load_world("lab"), control_period=0.05)
    twin.reset((0.4, 0.4, 0.0))

    def ir():
        twin._ir = None  # a fresh reading each call (one per instant otherwise)
        twin.distances()

    lab = load_world("lab")
    pred = np.column_stack([np.linspace(2.6, 3.0, 5), np.full(5, 0.8)])
    parts = {
        "ir_reading_ms": 1e3 * _per_call(ir, 200),
        "laser_scan_ms": 1e3 * _per_call(twin.scan, 50),
        "half_planes_ms": 1e3 * _per_call(lambda: obstacle_half_planes(pred, lab.footprints(), slots=6), 200),
        "planner_lab_ms": 1e3 * _per_call(lambda: plan(lab, margin=0.08), 10),
    }
    out = {
        "wall_s": best,
        "sim_s": sim_t,
        "ratio_to_off": {k: best[k] / best["off"] for k in best},
        "per_call": parts,
        "outcome": info,
    }
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return
    print(f"closed loop, best of {args.repeat} (wall [s], simulated [s], ratio to off):")
    for k in cases:
        print(f"  {k:<12} {best[k]:7.3f}  {sim_t[k]:5.1f}  {best[k] / best['off']:5.2f}x   {info[k]}")
    print("per call: " + ", ".join(f"{k} {v:.3f}" for k, v in parts.items()))


if __name__ == "__main__":
    main()
