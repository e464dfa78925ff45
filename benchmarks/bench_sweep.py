"""Sweep throughput: runs per minute of the same seeded runs on 1 and 2 worker processes, against a shell
loop of ``twin run`` (one CLI start per run), and on a Dask cluster whose scheduler and workers are
separate processes (``dask scheduler`` / ``dask worker``) on 127.0.0.1.

    python benchmarks/bench_sweep.py [--runs 8] [--duration 15] [--plant twin] [--skip-dask] [--skip-shell]

Local sweeps run twice per repeat, interleaved: workers reusing compiled models across runs of the same
robot (the default) and rebuilding every run's model (``run_sweep(reuse_models=False)``).

Every engine's wall time counts its workers' start; the fork server the local workers are forked from
(it imports the stack once per sweep command) and the Dask cluster are started before the clocks (the
fork server's start is printed), so 1 and 2 workers pay the same; local sweeps: best of --repeat.
Scaling per core is (rate on 2 workers / rate on 1) / 2. CPU/run is each run's process CPU time (the
whole CLI process for the shell loop); wall/CPU > 1 within the runs is time the workers waited for a
core (other load on a shared machine). The rows of all
engines are compared (all but wall/CPU time and host).
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.experiments.config import ExperimentConfig  # noqa: E402
from twin.experiments.engine import _context  # noqa: E402
from twin.experiments.sweep import Axis, Sweep, deterministic, run_sweep  # noqa: E402

REUSE = {True: "reused", False: "rebuilt"}
"""`run_sweep(reuse_models=...)`: workers copy a compiled model of an earlier run, or build every run's."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sweep(args: argparse.Namespace) -> Sweep:
    base = ExperimentConfig().with_overrides({"robot.plant": args.plant, "run.duration": args.duration})
    return Sweep(base, (Axis("robot.plant", (args.plant,)),), tuple(range(args.runs)))


def _shell_loop(args: argparse.Namespace, tmp: Path) -> tuple[float, float]:
    """Wall time [s] and the CLI processes' CPU time [s] of a sequential loop of ``twin run``."""
    env = {**os.environ, "CI": "1", "PYTHONPATH": str(ROOT)}
    c0 = os.times()
    t0 = time.perf_counter()
    for seed in range(args.runs):
        cmd = [sys.executable, "-m", "twin.cli", "run", "--plant", args.plant]
        cmd += ["--duration", str(args.duration), "--seed", str(seed), "--no-record"]
        cmd += ["--out", str(tmp / f"shell{seed}")]
        subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    c1 = os.times()
    return wall, (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)


def _dask_cluster(workers: int) -> tuple[str, list[subprocess.Popen]]:
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or "dask"
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env, "cwd": ROOT}
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet
        )
    ]
    procs.append(
        subprocess.Popen(
            [
                dask,
                "worker",
                address,
                "--nworkers",
                str(workers),
                "--nthreads",
                "1",
                "--host",
                "127.0.0.1",
                "--no-dashboard",
            ],
            **quiet,
        )
    )
    from distributed import Client

    with Client(address, timeout=60) as c:
        c.wait_for_workers(workers, timeout=120)
        c.run(lambda: __import__("twin.experiments.record"))  # the workers import the stack before the clock
    return address, procs


def _stretch(rows: list) -> float:
    """Wall time over CPU time inside the runs (1: never waited for a core)."""
    return sum(r["wall_time"] for r in rows) / sum(r["cpu_time"] for r in rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--duration", type=float, default=15.0, help="simulated seconds per run")
    p.add_argument("--plant", default="twin")
    p.add_argument("--skip-shell", action="store_true")
    p.add_argument("--skip-dask", action="store_true")
    p.add_argument("--repeat", type=int, default=2, help="local sweeps: best of this many")
    args = p.parse_args()
    sweep = _sweep(args)
    results: dict[str, tuple[float, list]] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        t0 = time.perf_counter()
        proc = _context().Process(target=int)  # the first fork waits for the fork server's imports
        proc.start()
        proc.join()
        start = time.perf_counter() - t0
        for w in (1, 2):
            best: dict[bool, object] = {}
            for i in range(args.repeat):  # interleaved: model reused, then rebuilt, each repeat
                for reuse in (True, False):
                    res = run_sweep(
                        sweep, tmp / f"w{w}-{reuse}-{i}", workers=w, figures=False, reuse_models=reuse
                    )
                    if reuse not in best or res.wall < best[reuse].wall:
                        best[reuse] = res
            for reuse in (True, False):
                name = f"sweep, {w} worker process{'es' if w > 1 else ''}, model {REUSE[reuse]}"
                results[name] = (best[reuse].wall, best[reuse].rows)
        if not args.skip_dask:
            address, procs = _dask_cluster(2)
            try:
                res = run_sweep(sweep, tmp / "dask", scheduler=address, figures=False)
                results["sweep on Dask (scheduler + 2 workers, separate processes)"] = (res.wall, res.rows)
            finally:
                for proc in reversed(procs):
                    proc.terminate()
                    try:
                        proc.wait(10)
                    except subprocess.TimeoutExpired:
                        proc.kill()
        shell, shell_cpu = (None, 0.0) if args.skip_shell else _shell_loop(args, tmp)
    n = args.runs
    print(
        f"bench_sweep: {n} runs of {args.duration:g} s simulated on the {args.plant} plant, seeds 0..{n - 1}"
    )
    print(
        f"  {'engine':<57} {'wall [s]':>8} {'runs/min':>8} {'vs shell':>8} "
        f"{'CPU/run [s]':>11} {'wall/CPU':>8}"
    )
    if shell is not None:
        name = "shell loop of python -m twin.cli run --no-record"
        print(f"  {name:<57} {shell:>8.2f} {60 * n / shell:>8.1f} {1.0:>8.2f} {shell_cpu / n:>11.2f}")
    for name, (wall, rows) in results.items():
        vs = f"{shell / wall:>8.2f}" if shell is not None else f"{'-':>8}"
        cpu = sum(r["cpu_time"] for r in rows) / len(rows)
        stretch = _stretch(rows)
        print(f"  {name:<57} {wall:>8.2f} {60 * n / wall:>8.1f} {vs} {cpu:>11.2f} {stretch:>8.2f}")
    k1, k2 = "sweep, 1 worker process, model reused", "sweep, 2 worker processes, model reused"
    for w in (1, 2):
        a, b = (
            results[f"sweep, {w} worker process{'es' if w > 1 else ''}, model {REUSE[r]}"][0] for r in (1, 0)
        )
        print(
            f"  {w} worker{'s' if w > 1 else ''}: model reused {60 * n / a:.1f} runs/min, "
            f"rebuilt {60 * n / b:.1f} ({b / a:.2f}x)"
        )
    w1, w2 = results[k1][0], results[k2][0]
    print(f"  scaling per core, 2 workers vs 1: {w1 / w2 / 2:.2f} (1.00 = linear)")
    s1, s2 = (_stretch(results[k][1]) for k in (k1, k2))
    print(
        f"    the same with the runs' waiting for a core taken out (x wall/CPU 2 vs 1): "
        f"{w1 / w2 / 2 * s2 / s1:.2f}"
    )
    print(f"  once per sweep command, before its first run: fork server importing the stack {start:.2f} s")
    rows = [[deterministic(r) for r in rs] for _, rs in results.values()]
    same = all(r == rows[0] for r in rows)
    print(f"  rows identical across the engines (all but wall/CPU time and host): {same}")
    load = os.getloadavg()[0]
    import mujoco
    import numpy as np

    print(
        f"  cores: {os.cpu_count()}, load average {load:.1f} (a shared machine: figures vary); "
        f"MuJoCo {mujoco.__version__}, numpy {np.__version__}"
    )


if __name__ == "__main__":
    main()
