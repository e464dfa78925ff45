"""Cost of a live stream: the same closed-loop run without and with ``--live``, side by side.

Each repeat runs the same seeded scenario (``run_experiment``: the paper's LPV-MPC on the lemniscate on the
physical twin, writing its run folder) three ways, interleaved: no live stream; streamed into a real
``rerun --serve-grpc`` sink on 127.0.0.1 (a viewer that keeps up); and streamed into that sink stopped
with SIGSTOP before the run (a viewer that never answers). The run is timed in wall time (the loop, as
``summary.timing.wall_s``, and the whole call with the run folder) and in this process's CPU time; the
stream's close (the sink's last flush, at most `GRACE_S` when it is stuck) is timed apart. The sink
process runs on the machine's other core: its CPU is reported too (its start, about 1 s of imports before
the run, included). Ratios: median over repeats of
live / none per repeat. Target: ≤ 1.1×. Latency: from a sample's row to the sink's flush into the gRPC
stream, p50 / p99 over all rows of all repeats.

With ``--team SCENARIO`` the run is that team scenario (``run_team``, every robot streamed, as
``twin run --scenario SCENARIO --live``); "loop" is then the team's stepping (``Team.wall``).

    python benchmarks/bench_live.py [--duration S] [--repeats N] [--team follow|handover|rendezvous] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from twin.experiments import ExperimentConfig, run_experiment  # noqa: E402
from twin.viz.live import GRACE_S, LiveObserver, LiveStream, experiment_setup, parse_live, start_target  # noqa: E402
from twin.viz.viewer import rerun_executable  # noqa: E402


def _sink(save: Path) -> tuple[subprocess.Popen, str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [*rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
         "--save", str(save)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    for _ in range(600):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    return proc, f"rerun+http://127.0.0.1:{port}/proxy"


def _child_cpu(pid: int) -> float:
    """CPU seconds [s] a process has used (Linux /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _run(cfg: ExperimentConfig, out: Path, url: str | None) -> dict[str, float]:
    streams: list[LiveStream] = []
    endpoint = start_target(parse_live(url)) if url else None
    if endpoint is not None:
        streams.append(LiveStream(endpoint))  # started before the run, as the commands do

    def on_build(exp, rec):
        streams[0].begin(experiment_setup(exp))
        exp.add_observer(LiveObserver(streams[0], rec))

    w0, c0 = time.perf_counter(), time.process_time()
    res = run_experiment(cfg, out=out, on_build=on_build if streams else None)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    row = {"wall": wall, "loop": res.summary["timing"]["wall_s"], "cpu": cpu, "close": 0.0, "sink_cpu": 0.0}
    if streams:
        pid = streams[0]._proc.pid
        t0 = time.perf_counter()
        sink_cpu = _child_cpu(pid)
        st = streams[0].close()
        row.update(close=time.perf_counter() - t0, sink_cpu=sink_cpu, dropped=st.rows_dropped,
                   sent=st.rows_sent, sink=st.sink)  # fmt: skip
        row["latencies"] = (st.latency_p50_s, st.latency_p99_s, st.latency_n)
    return row


def _run_team(cfg: object, out: Path, url: str | None) -> dict[str, float]:
    from twin.experiments.team import run_team
    from twin.viz.live import LiveRun

    live = LiveRun(parse_live(url), "bench_live") if url else None  # started before the run
    w0, c0 = time.perf_counter(), time.process_time()
    team, _ = run_team(cfg, out, record=False, on_build=live.on_team_build if live else None)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    row = {"wall": wall, "loop": team.wall, "cpu": cpu, "close": 0.0, "sink_cpu": 0.0}
    if live is not None:
        t0 = time.perf_counter()
        sink_cpu = _child_cpu(live.stream._proc.pid)
        st = live.close()
        row.update(close=time.perf_counter() - t0, sink_cpu=sink_cpu, dropped=st.rows_dropped,
                   sent=st.rows_sent, sink=st.sink)  # fmt: skip
        row["latencies"] = (st.latency_p50_s, st.latency_p99_s, st.latency_n)
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: one lemniscate)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--team", default=None, metavar="SCENARIO", help="a team scenario instead of one robot")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    cfg = ExperimentConfig().with_overrides({"run.duration": args.duration})
    run, what = _run, cfg
    if args.team is not None:
        from twin.experiments.team import load_team, scenario_path

        run = _run_team
        what = load_team(scenario_path(args.team), {"run.duration": args.duration} if args.duration else {})
    rows: dict[str, list[dict]] = {"none": [], "live": [], "stopped": []}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        run_experiment(cfg.with_overrides({"run.duration": 2.0}), out=d / "warm")
        for i in range(args.repeats):
            rows["none"].append(run(what, d / f"none{i}", None))
            sink, url = _sink(d / f"sink{i}.rrd")
            rows["live"].append(run(what, d / f"live{i}", url))
            sink.terminate()
            sink.wait()
            sink, url = _sink(d / f"stopped{i}.rrd")
            os.kill(sink.pid, signal.SIGSTOP)
            try:
                rows["stopped"].append(run(what, d / f"stopped{i}", url))
            finally:
                sink.kill()
                sink.wait()
    out: dict[str, object] = {"repeats": args.repeats, "duration": args.duration, "team": args.team,
                              "load": os.getloadavg()}  # fmt: skip
    def ratio(k: str, what: str) -> float:
        return statistics.median(r[what] / n[what] for r, n in zip(rows[k], rows["none"], strict=True))

    for k in ("live", "stopped"):
        out[k] = {
            "loop_ratio": ratio(k, "loop"),
            "wall_ratio": ratio(k, "wall"),
            "cpu_ratio": ratio(k, "cpu"),
            "close_s": statistics.median(r["close"] for r in rows[k]),
            "sink_cpu_s": statistics.median(r["sink_cpu"] for r in rows[k]),
            "dropped": [r["dropped"] for r in rows[k]],
            "sent": [r["sent"] for r in rows[k]],
        }
    out["none"] = {"loop_s": statistics.median(r["loop"] for r in rows["none"]),
                   "wall_s": statistics.median(r["wall"] for r in rows["none"])}  # fmt: skip
    lat = [r["latencies"] for r in rows["live"] if r["latencies"][0] is not None]
    if lat:  # per-repeat p50/p99 (each over that run's rows); the summary: their medians and the worst p99
        out["latency_p50_s"] = float(np.median([x[0] for x in lat]))
        out["latency_p99_s"] = float(np.median([x[1] for x in lat]))
        out["latency_p99_max_s"] = float(max(x[1] for x in lat))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    n = out["none"]
    sim = f"{cfg.run.duration:g} s" if cfg.run.duration else "one lemniscate (45 s)"
    if args.team is not None:
        sim = f"team {args.team}, " + (f"{args.duration:g} s" if args.duration else "its whole scenario")
    print(f"bench_live: {args.repeats} repeats, {sim} simulated, load {out['load'][0]:.2f}; "
          f"no stream: loop {n['loop_s']:.2f} s, run call {n['wall_s']:.2f} s")  # fmt: skip
    for k, label in (("live", "into a rerun --serve-grpc sink"), ("stopped", "into a SIGSTOPped sink")):
        r = out[k]
        print(f"  {label:<32} loop {r['loop_ratio']:.3f}×, run call {r['wall_ratio']:.3f}×, "
              f"CPU here {r['cpu_ratio']:.3f}×; close {r['close_s']:.2f} s (grace {GRACE_S:g} s); "
              f"sink CPU {r['sink_cpu_s']:.2f} s; rows sent {r['sent']}, dropped {r['dropped']}")
    if lat:
        print(f"  latency row → sink flush: p50 {out['latency_p50_s'] * 1e3:.0f} ms, "
              f"p99 {out['latency_p99_s'] * 1e3:.0f} ms "
              f"(worst run's p99 {out['latency_p99_max_s'] * 1e3:.0f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
