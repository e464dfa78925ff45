"""Wall time of 1, 2 and 4 Robotinos in one physics for the same simulated time, side by side in one run.

Every robot runs its whole stack (estimator, LPV-MPC, wheel PID) on the paper's lemniscate (error off),
robot i's lemniscate centred 2.5 m further along y than robot i-1's (so no two meet; each MPC box moves
with it), all in one `twin.robot.fleet.Fleet` through `twin.experiments.team`. The one-robot row on the
package's one-robot path (`twin.robot.sim.Twin`, no fleet) is the reference. Rounds interleave the cases and
keep the best of ``--repeat`` (the machine is shared). Printed: wall time, physics time, the cost per
robot over the one-robot path (target ≤ 1.1), and each robot's MSE beside its run alone.

With ``--corridor N``: instead, N seeded variations of two robots swapping the ends of a 1.2 m wide
corridor head-on with cooperative MPC (`twin.experiments.team.corridor_data`): collisions, closest
approach and each arrival over the time the slower robot takes alone (no deadlock: <= 2).

    python benchmarks/bench_robots.py [--duration 20] [--repeat 3] [--corridor N] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

from twin.experiments import ExperimentConfig, build
from twin.experiments.team import Trace, build_team, corridor_arrivals, corridor_data, team_config


def _robot(i: int) -> dict:
    cy = 1.0 + 2.5 * i
    return {
        "name": f"r{i}",
        "reference": {"x0": [2.4, cy, 0.6747], "params": {"center": [2.4, cy]}},
        "controller": {"x_min": [0.0, cy - 1.0], "x_max": [5.0, cy + 1.0]},
    }


def _team_data(n: int, duration: float) -> dict:
    return {
        "estimator": {"noise": 0.0},
        "run": {"duration": duration},
        "robots": [_robot(i) for i in range(n)],
    }


def run_one(duration: float) -> tuple[float, float]:
    exp = build(ExperimentConfig().with_overrides({"estimator.noise": 0.0, "run.duration": duration}))
    exp.add_observer(Trace())
    t0 = time.perf_counter()
    exp.run()
    return time.perf_counter() - t0, exp.robot.timing["physics"]


def run_team(n: int, duration: float) -> tuple[float, float, list]:
    team = build_team(team_config(_team_data(n, duration)))
    t0 = time.perf_counter()
    team.run()
    wall = time.perf_counter() - t0
    return wall, team.fleet.physics_time, [r["mse"] for r in team.summary()["robots"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time per case [s]")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (best kept)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--corridor", type=int, default=0, metavar="N", help="N corridor swaps instead")
    args = ap.parse_args()
    if args.corridor:
        corridor(args.corridor, args.json)
        return
    best: dict[str, tuple] = {}
    for _ in range(args.repeat):
        for name, fn in (
            ("one-robot path", lambda: (*run_one(args.duration), None)),
            *((f"fleet of {n}", lambda n=n: run_team(n, args.duration)) for n in (1, 2, 4)),
        ):
            res = fn()
            if name not in best or res[0] < best[name][0]:
                best[name] = res
    ref = best["one-robot path"][0]
    rows = []
    for name, (wall, phys, mse) in best.items():
        n = 1 if mse is None else len(mse)
        rows.append(
            {
                "case": name,
                "robots": n,
                "wall_s": wall,
                "physics_s": phys,
                "per_robot": wall / (n * ref),
                "mse_x": None if mse is None else [m["x"] for m in mse],
            }
        )
    if args.json:
        print(json.dumps({"duration": args.duration, "rows": rows}))
        return
    print(f"{args.duration:g} s simulated per case, best of {args.repeat}")
    print(
        f"  {'case':<16} {'wall [s]':>9} {'physics [s]':>12} {'per robot / one-robot path':>27}"
        "  MSE x per robot"
    )
    for r in rows:
        mse = "" if r["mse_x"] is None else " ".join(f"{v:.3e}" for v in r["mse_x"])
        print(f"  {r['case']:<16} {r['wall_s']:9.2f} {r['physics_s']:12.2f} {r['per_robot']:27.2f}  {mse}")


def corridor(n: int, as_json: bool) -> None:
    rows = []
    for seed in range(n):
        data, alone = corridor_data(seed)
        team = build_team(team_config(data)).run()
        s = team.summary()
        ratio = max(corridor_arrivals(team, data)) / alone
        rows.append(
            {
                "seed": seed,
                "collisions": s["collisions"],
                "robot_collisions": s["robot_collisions"],
                "min_centre_distance": s["min_centre_distance"],
                "arrival_over_alone": ratio,
            }
        )
    ok = sum(r["collisions"] == 0 and r["arrival_over_alone"] <= 2.0 for r in rows)
    if as_json:
        print(json.dumps({"corridor": rows, "passed": ok}))
        return
    print(f"corridor swap, 1.2 m wide, cooperative MPC: {ok} of {n} variations without contact or deadlock")
    for r in rows:
        print(
            f"  seed {r['seed']:>2}: {r['collisions']} collisions ({r['robot_collisions']} robot-robot), "
            f"closest {r['min_centre_distance']:.3f} m between centres, arrival {r['arrival_over_alone']:.2f}"
            " x alone"
        )


if __name__ == "__main__":
    main()
