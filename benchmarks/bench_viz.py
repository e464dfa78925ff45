"""Cost of the visual logs: a closed-loop run with and without its recording, side by side in one process.

For each repeat the same seeded run (``twin.loop.run_closed_loop``, the paper's scenario on the physical
twin unless told otherwise) is timed three ways: the run alone (writing its run folder), the run + its
``run.rrd``, and the run + ``run.rrd`` + the PNG figures (what ``twin run`` does). The variants alternate
so a busy machine slows all of them alike; medians are reported. Target: run + recording ≤ 1.3× the run.

    python benchmarks/bench_viz.py [--duration S] [--repeats N] [--plant twin|kinematic] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.config import RunConfig  # noqa: E402
from twin.loop import run_closed_loop  # noqa: E402
from twin.viz import figures, read_recording, record_runs, write_run_outputs  # noqa: E402
from twin.viz.recorder import RRD_NAME  # noqa: E402


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: one lemniscate)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--plant", default="twin", choices=("twin", "kinematic"))
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    cfg = RunConfig(plant=args.plant, duration=args.duration)

    times: dict[str, list[float]] = {"run": [], "run+rrd": [], "run+rrd+figures": []}
    parts: dict[str, list[float]] = {"rrd": [], "figures": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        # warm-up: imports, first MuJoCo compile, matplotlib font cache
        warm = run_closed_loop(cfg.replace(duration=2.0), out=tmp_dir / "warm")
        write_run_outputs(tmp_dir / "warm", warm.log)
        result = None
        for i in range(args.repeats):
            for variant in times:
                d = tmp_dir / f"{variant}-{i}"

                def job(d: Path = d, variant: str = variant) -> None:
                    nonlocal result
                    result = run_closed_loop(cfg, out=d)
                    if variant == "run+rrd":
                        record_runs(d / RRD_NAME, {"": result.log})
                    elif variant == "run+rrd+figures":
                        write_run_outputs(d, result.log)

                times[variant].append(_time(job))
            log = result.log
            parts["rrd"].append(_time(lambda log=log, i=i: record_runs(tmp_dir / f"p{i}.rrd", {"": log})))
            parts["figures"].append(_time(lambda log=log, i=i: figures.write_figures(tmp_dir / f"f{i}", log)))
        info = read_recording(tmp_dir / f"run+rrd-{args.repeats - 1}" / RRD_NAME)
        sim_time = float(log["t"][-1]) if len(log) else 0.0

    med = {k: statistics.median(v) for k, v in times.items()}
    data = {
        "plant": args.plant,
        "simulated_s": sim_time,
        "samples": len(log),
        "mpc_steps": len(log.plan_times),
        "repeats": args.repeats,
        "wall_s": med,
        "ratio_rrd": med["run+rrd"] / med["run"],
        "ratio_rrd_figures": med["run+rrd+figures"] / med["run"],
        "rrd_s": statistics.median(parts["rrd"]),
        "figures_s": statistics.median(parts["figures"]),
        "rrd_bytes": info.size_bytes,
        "rrd_entities": len(info.entities),
        "rrd_bytes_per_simulated_s": info.size_bytes / sim_time if sim_time else None,
        "target_ratio": 1.3,
    }
    if args.json:
        print(json.dumps(data))
        return 0
    print(
        f"closed loop on the {args.plant} plant: {sim_time:.1f} s simulated, {len(log)} samples, "
        f"{data['mpc_steps']} MPC steps; median of {args.repeats}"
    )
    print(f"  run alone                 {med['run']:7.3f} s   1.00x")
    print(
        f"  run + run.rrd             {med['run+rrd']:7.3f} s   {data['ratio_rrd']:.2f}x   (target <= 1.30x)"
    )
    print(f"  run + run.rrd + figures   {med['run+rrd+figures']:7.3f} s   {data['ratio_rrd_figures']:.2f}x")
    print(
        f"  recording alone {data['rrd_s'] * 1e3:.0f} ms, four figures alone {data['figures_s'] * 1e3:.0f} ms"
    )
    print(
        f"  run.rrd: {info.size_bytes / 1e6:.2f} MB, {len(info.entities)} entities, "
        f"{data['rrd_bytes_per_simulated_s'] / 1e3:.1f} kB per simulated second"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
