"""`twin serve` latency under load, and whether the served twin keeps real time meanwhile.

Starts ``twin serve --port 0`` as its own process, then from two other processes (multiprocessing) runs a
20 Hz omnidrive command stream and 100 Hz odometry polling for a bounded time, each with its own
keep-alive ``requests.Session``, as a robot client would. Reports the round-trip latency p50 / p99 / max of
both streams, the rate each achieved, and the served twin's real-time keeping over the same window:
simulated time advanced / wall time elapsed (from ``/twin/status``), its step lag behind the wall clock
(mean, max) and late steps. Loopback only; every loop is bounded and stops by itself.

    python benchmarks/bench_serve.py [--duration 10] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import subprocess
import sys
import time

import numpy as np
import requests

WATCHDOG_MS = 200.0


def _worker(kind: str, url: str, rate: float, duration: float, start_at: float, out: mp.Queue) -> None:
    s = requests.Session()
    period = 1.0 / rate
    lat: list[float] = []
    errors = 0
    k = 0
    while time.time() < start_at:
        time.sleep(0.001)
    t0 = time.perf_counter()
    while True:
        due = t0 + k * period
        if due - t0 >= duration:
            break
        wait = due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        a = time.perf_counter()
        try:
            if kind == "command":
                vx = 0.2 * np.sin(0.5 * (a - t0))
                r = s.post(f"{url}/data/omnidrive?sid=bench", data=json.dumps([vx, 0.0, 0.1]), timeout=1.0)
            else:
                r = s.get(f"{url}/data/odometry?sid=bench", timeout=1.0)
            ok = r.status_code == 200
        except requests.RequestException:
            ok = False
        b = time.perf_counter()
        if ok:
            lat.append(b - a)
        else:
            errors += 1
        k += 1
    s.close()
    out.put((kind, lat, errors, k, time.perf_counter() - t0))


def _status(url: str) -> dict:
    return requests.get(f"{url}/twin/status", timeout=1.0).json()


def _stats(lat: list[float]) -> dict[str, float]:
    a = np.asarray(lat) * 1e3
    if a.size == 0:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan"), "n": 0}
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
        "n": int(a.size),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="load time in [s] (default 10, max 120)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    duration = min(max(args.duration, 1.0), 120.0)

    serve = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "twin.cli",
            "serve",
            "--port",
            "0",
            "--duration",
            str(duration + 6.0),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = serve.stderr.readline()
        if " on " not in line:
            raise SystemExit(f"twin serve did not start: {line!r}")
        url = line.split(" on ")[1].split()[0]
        for _ in range(100):  # bounded wait for the first answer
            try:
                if requests.get(url + "/data/odometry", timeout=0.5).ok:
                    break
            except requests.RequestException:
                time.sleep(0.05)
        time.sleep(0.5)  # let it settle
        idle0 = _status(url)
        time.sleep(2.0)
        idle1 = _status(url)

        q: mp.Queue = mp.Queue()
        start_at = time.time() + 0.5
        procs = [
            mp.Process(target=_worker, args=("command", url, 20.0, duration, start_at, q)),
            mp.Process(target=_worker, args=("odometry", url, 100.0, duration, start_at, q)),
        ]
        for p in procs:
            p.start()
        while time.time() < start_at:
            time.sleep(0.01)
        s0 = _status(url)
        results = {}
        for _ in procs:
            kind, lat, errors, n, elapsed = q.get(timeout=duration + 30)
            results[kind] = {**_stats(lat), "errors": errors, "sent": n, "rate_hz": n / elapsed}
        s1 = _status(url)
        for p in procs:
            p.join(timeout=5)
        out, _ = serve.communicate(timeout=duration + 20)
        final = json.loads(out)
    finally:
        if serve.poll() is None:
            serve.kill()

    def rt(a: dict, b: dict) -> float:
        # both times of the same published state: no sampling jitter from when the status was asked
        return (b["sim_time"] - a["sim_time"]) / (b["state_wall_time"] - a["state_wall_time"])

    report = {
        "duration_s": duration,
        "command": results["command"],
        "odometry": results["odometry"],
        "real_time_factor_idle": rt(idle0, idle1),
        "real_time_factor_loaded": rt(s0, s1),
        "sim_minus_wall_loaded_ms": ((s1["sim_time"] - s0["sim_time"]) - (s1["wall_time"] - s0["wall_time"]))
        * 1e3,
        "step_lag_mean_ms": final["mean_lag"] * 1e3,
        "step_lag_max_ms": final["max_lag"] * 1e3,
        "late_steps": final["late_steps"],
        "steps": final["steps"],
        "resyncs": final["resyncs"],
        "step_compute_mean_ms": final["step_time_mean"] * 1e3,
        "watchdog_stops": final["watchdog_stops"],
        "bad_requests": final["bad_requests"],
    }
    if args.json:
        print(json.dumps(report))
        return 0
    c, o = report["command"], report["odometry"]
    print(f"twin serve under load for {duration:g} s (loopback, client processes separate from the server)")
    print(f"  {'stream':<22}{'rate':>10}{'p50':>10}{'p99':>10}{'max':>10}{'errors':>8}")
    for name, s in (("omnidrive POST 20 Hz", c), ("odometry GET 100 Hz", o)):
        print(
            f"  {name:<22}{s['rate_hz']:>7.1f} Hz{s['p50_ms']:>7.2f} ms{s['p99_ms']:>7.2f} ms"
            f"{s['max_ms']:>7.2f} ms{s['errors']:>8d}"
        )
    print(
        f"  p99 latency / watchdog: command {c['p99_ms'] / WATCHDOG_MS:.3f}, "
        f"odometry {o['p99_ms'] / WATCHDOG_MS:.3f}"
    )
    print(
        f"  real time: sim/wall idle {report['real_time_factor_idle']:.4f}, loaded "
        f"{report['real_time_factor_loaded']:.4f} "
        f"(sim − wall {report['sim_minus_wall_loaded_ms']:+.1f} ms over the load)"
    )
    print(
        f"  physics steps: {report['steps']} of 10 ms, compute {report['step_compute_mean_ms']:.2f} ms mean, "
        f"lag mean {report['step_lag_mean_ms']:.2f} ms, max {report['step_lag_max_ms']:.2f} ms, "
        f"{report['late_steps']} late by > 1 period, {report['resyncs']} resyncs, "
        f"{report['watchdog_stops']} watchdog stops (1 expected: when the stream ends)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
