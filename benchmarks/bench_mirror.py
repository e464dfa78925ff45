"""The mirror's command-rate jitter: p50 / p99 / max of the interval between acknowledged set points sent
to the robot (`twin serve` in its own process), idle vs beside two busy loops; and, with ``--soak S``, an
S-second healthy mirror run beside a busy loop counting false alarms (link faults and wheel faults).

    python benchmarks/bench_mirror.py [--duration 10] [--soak 600]   (--duration 0: the soak only)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def _run(duration: float, busy: int, out: Path) -> dict:
    from fixtures.served import served

    from twin.experiments.config import PAPER_X0, resolve
    from twin.experiments.mirror import run_mirror
    from twin.runlog import RunLog

    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        # (the lemniscate repeats every 45 s: a soak drives the figure eight at full speed throughout)
        keys = {"estimator.source": "odometry", "estimator.noise": 0.0, "run.duration": duration}
        cfg = resolve(None, keys)
        with served("--start", *map(str, PAPER_X0)) as srv:
            res = run_mirror(srv.url, cfg, out, record=False)
        summary = srv.summary
    finally:
        for p in loops:
            p.kill()
            p.wait()
    cmds = RunLog.load(out / "real" / "commands")
    t = cmds["t"][(cmds["failsafe"] == 0) & (cmds["ok"] == 1) & (cmds["t"] >= 0)]  # the run itself
    gaps = np.diff(t) * 1e3
    return {"p50": np.percentile(gaps, 50), "p99": np.percentile(gaps, 99), "max": gaps.max(), "n": len(t),
            "fault": None if res.fault is None else res.fault.kind, "wheel_faults": len(res.faults_detected),
            "watchdog_stops": summary["watchdog_stops"], "twin_lag_max": res.twin_lag["max"],
            "closest_call": res.closest_call, "robot_age_max": res.robot_state_age["max"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--soak", type=float, default=0.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        cases = (("idle", 0), ("2 busy loops", 2)) if a.duration > 0 else ()
        rows = {name: _run(a.duration, busy, Path(d) / name) for name, busy in cases}
        if rows:
            print(f"mirror command interval (20 Hz set point, {a.duration:g} s runs)")
            print(f"{'':<14}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}{'sent':>6}  fault  wheel faults  "
                  "watchdog stops  twin lag max  closest call")
        for name, r in rows.items():
            print(f"{name:<14}{r['p50']:8.1f}{r['p99']:8.1f}{r['max']:8.1f}{r['n']:6d}  {r['fault']!s:<6}"
                  f" {r['wheel_faults']:12d}  {r['watchdog_stops']:14d}  {r['twin_lag_max'] * 1e3:9.0f} ms"
                  f"  {r['closest_call']:12.2f}")
        if a.soak:
            r = _run(a.soak, 1, Path(d) / "soak")
            alarms = (r["fault"] is not None) + r["wheel_faults"]
            print(f"soak {a.soak:g} s beside a busy loop: {alarms} false alarms (fault {r['fault']}, "
                  f"{r['wheel_faults']} wheel faults), {r['watchdog_stops']} watchdog stops, command "
                  f"interval p99 {r['p99']:.1f} ms, max {r['max']:.1f} ms, closest call "
                  f"{r['closest_call']:.2f} (alarm > 1), robot state age max "
                  f"{r['robot_age_max'] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
