"""Cost of fault diagnosis per PID step and campaign throughput, side by side in one run.

The paper's scenario on the physical twin (45 s, paper noise), recorded in memory as `twin run` does,
diagnosis off vs on (tolerance off, so both runs take the same path), alternated ``--repeat`` times;
then a small campaign on one process. Prints the monitor's wall time per PID sample, its share of the
loop, the run-time ratio on/off, and campaign runs per minute per core.

    python benchmarks/bench_faults.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

from twin.experiments import ExperimentConfig, build
from twin.experiments.campaign import Case, run_matrix


def _run(diagnosis: bool) -> tuple[float, float, int]:
    from twin.experiments.record import RunRecorder

    cfg = ExperimentConfig.from_dict({"diagnosis": {"enabled": diagnosis}, "tolerance": {"enabled": False}})
    exp = build(cfg)
    RunRecorder(exp)  # as in `twin run`: the loop samples every PID period either way
    t0 = time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    mon = exp.diagnosis
    return wall, (mon.cost if mon else 0.0), (mon.samples if mon else 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    off, on, cost, samples = [], [], 0.0, 0
    for _ in range(args.repeat):
        off.append(_run(False)[0])
        w, c, n = _run(True)
        on.append(w)
        cost += c
        samples += n
    off_m, on_m = min(off), min(on)
    print(
        f"paper scenario, 45 s simulated, best of {args.repeat}: diagnosis off {off_m:.3f} s, "
        f"on {on_m:.3f} s, ratio {on_m / off_m:.3f}"
    )
    print(
        f"  monitor: {1e6 * cost / samples:.1f} µs per PID sample, "
        f"{100 * cost / sum(on):.2f} % of the loop's wall time"
    )
    cases = [Case("locked", w, None, 10.0, s, "lemniscate", True, 20.0) for w in (1, 2, 3) for s in (0, 1)]
    t0 = time.perf_counter()
    run_matrix(cases, workers=1)
    wall = time.perf_counter() - t0
    print(
        f"campaign: {len(cases)} runs of 20 s on one process in {wall:.1f} s = "
        f"{60 * len(cases) / wall:.1f} runs/min/core ({20 * len(cases) / wall:.1f}× real time)"
    )


if __name__ == "__main__":
    main()
