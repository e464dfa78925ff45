"""Live rerun streams (`twin.viz.live`) into a real ``rerun --serve-grpc --save FILE`` sink on 127.0.0.1.

The sink's file is read back with rerun's own reader (`twin.viz.read_recording`) and compared with the run
folder's ``run.rrd``; a sink stopped with SIGSTOP stands for a viewer that stops answering.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.experiments.config import resolve
from twin.experiments.record import run_experiment
from twin.viz import read_recording, read_scalars
from twin.viz.live import LiveObserver, LiveStream, LiveTarget, experiment_setup, parse_live, start_target
from twin.viz.viewer import rerun_executable

CLI = [sys.executable, "-m", "twin.cli"]


class Sink:
    """``rerun --serve-grpc --save FILE`` on a free loopback port: a viewer that saves what it gets."""

    def __init__(self, path: Path) -> None:
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.path = path
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.proc = subprocess.Popen(
            [*rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(self.port),
             "--save", str(path)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("rerun --serve-grpc did not listen")

    def close(self) -> Path:
        """Stop the sink (resumed first if stopped) and return its file once written."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            time.sleep(0.5)  # let it take in what is still in flight
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.path


def _read(path: Path):
    with warnings.catch_warnings():  # a sink ended by a signal writes no footer: rerun warns, reads all
        warnings.simplefilter("ignore")
        return read_recording(path)


def _scalars(path: Path, entity: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_scalars(path, entity)


# ------------------------------------------------------------------------------------------- parsing
def test_parse_live_targets_and_bad_urls():
    assert parse_live(None) is None
    assert parse_live("spawn") == LiveTarget("spawn")
    assert parse_live("web") == LiveTarget("web")
    url = "rerun+http://127.0.0.1:9876/proxy"
    assert parse_live(url) == LiveTarget("url", url)
    for bad in ("http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1:9876", "rerun+http://h:0/proxy",
                "rerun+http://h:70000/proxy", "viewer"):  # fmt: skip
        with pytest.raises(ConfigError, match="--live must be a rerun gRPC URL") as e:
            parse_live(bad)
        assert repr(bad) in str(e.value)


def test_live_without_a_display_is_a_one_line_error_before_anything_runs(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = tmp_path / "run"
    r = subprocess.run([*CLI, "run", "--duration", "1", "--out", str(out), "--live"], env=env,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--live web" in lines[0], r.stderr
    assert not (out / "timeseries.csv").exists()  # nothing ran


# ------------------------------------------------------------------------------------ run into a sink
def test_a_10_s_run_streamed_into_a_grpc_sink_has_the_run_recordings_entities(tmp_path):
    sink = Sink(tmp_path / "sink.rrd")
    try:
        args = ["run", "--duration", "10", "--out", str(tmp_path / "run"), "--live", sink.url, "--json"]
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    finally:
        sink.close()
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    live = summary["live"]
    assert live["sink"] == "ok" and live["rows_dropped"] == 0 and live["rows_sent"] == summary["samples"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["live"] == live
    streamed, recorded = _read(sink.path), _read(tmp_path / "run" / "run.rrd")
    # the same entity paths, by construction (one logger) and as the viewer received them
    assert streamed.entities == recorded.entities
    assert len(streamed.entities) > 50
    # data over at least 90 % of the simulated time: the main plot's samples and their time span
    t, x = _scalars(sink.path, "/plots/x/truth")
    t_rec, x_rec = _scalars(tmp_path / "run" / "run.rrd", "/plots/x/truth")
    assert t_rec[-1] == pytest.approx(10.0)
    assert t.max() - t.min() >= 0.9 * 10.0 and len(t) >= 0.9 * len(t_rec)
    # the values themselves: each streamed sample is the recorded one at its time
    idx = np.searchsorted(t_rec, t)
    assert np.array_equal(t_rec[idx], t) and np.array_equal(x_rec[idx], x)
    for entity in ("/world/robot", "/world/plan", "/plots/wheel1/measured", "/plots/mpc/solve_time"):
        assert streamed.rows.get(entity, 0) >= 0.9 * recorded.rows[entity], entity


def _run_cfg(duration: float):
    return resolve(None, {"run.duration": duration})


def test_a_sink_that_stops_answering_mid_run_changes_no_number_and_drops_what_it_cannot_take(tmp_path):
    # the reference: the same run without a live stream
    plain = run_experiment(_run_cfg(20.0), out=tmp_path / "plain")
    sink = Sink(tmp_path / "sink.rrd")
    endpoint = start_target(parse_live(sink.url))
    streams: list[LiveStream] = []

    class StopSink:  # stops the sink process, and the sink's rerun server, 5 s into the run
        reads = frozenset()

        def on_sample(self, s):
            if s.t >= 5.0 and streams and not hasattr(self, "done"):
                self.done = True
                os.kill(sink.proc.pid, signal.SIGSTOP)
                os.kill(streams[0]._proc.pid, signal.SIGSTOP)  # the pipe to it fills at once

        def on_step(self, r):
            pass

        def on_finish(self, e):
            pass

    def on_build(exp, rec):
        streams.append(LiveStream(endpoint, experiment_setup(exp), max_batches=2))  # (a run has no clock)
        exp.add_observer(LiveObserver(streams[0], rec))
        exp.add_observer(StopSink())

    try:
        live = run_experiment(_run_cfg(20.0), out=tmp_path / "live", on_build=on_build)
        t0 = time.monotonic()
        stats = streams[0].close()
        closing = time.monotonic() - t0
    finally:
        sink.close()
    # the run is the same to the last bit
    for c in plain.log.columns:
        if c != "solve_time":
            assert np.array_equal(plain.log[c], live.log[c], equal_nan=True), c
    assert plain.summary["mse"] == live.summary["mse"]
    # what could not go out was dropped and counted; nothing is lost from the books
    assert stats.rows_dropped > 0 and stats.batches_dropped > 0
    assert stats.rows_sent + stats.rows_dropped == len(live.log)
    assert "stopped answering" in stats.sink and stats.latency_p50_s is None
    assert closing < 2.0 + 3.0  # GRACE_S, then the sink is killed
    assert streams[0]._proc.poll() is not None


# ------------------------------------------------------------------------------------------- mirror
def _mirror_cli(served_url: str, out: Path, sink: Sink, duration: float = 4.0, stop_after: float | None = None
                ) -> dict:  # fmt: skip
    args = [*CLI, "mirror", "--robot", served_url, "--duration", str(duration), "--out", str(out),
            "--live", sink.url, "--json"]  # fmt: skip
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if stop_after is not None:
        # stop the viewer once the mirror's loop runs (its run folder's time series has rows)
        deadline = time.monotonic() + 120
        csv = out / "real" / "timeseries.csv"
        while time.monotonic() < deadline and not (csv.is_file() and csv.stat().st_size > 2000):
            time.sleep(0.05)
        time.sleep(stop_after)
        os.kill(sink.proc.pid, signal.SIGSTOP)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    return json.loads(stdout)


def test_mirror_live_streams_twin_real_and_their_difference(tmp_path):
    from fixtures.served import served

    sink = Sink(tmp_path / "sink.rrd")
    try:
        with served() as srv:
            rep = _mirror_cli(srv.url, tmp_path / "m", sink)
    finally:
        sink.close()
    assert rep["live"]["sink"] == "ok" and rep["live"]["rows_dropped"] == 0
    assert json.loads((tmp_path / "m" / "mirror.json").read_text())["live"] == rep["live"]
    streamed, recorded = _read(sink.path), _read(tmp_path / "m" / "mirror.rrd")
    for e in ("/world/twin/robot", "/world/real/robot", "/plots/twin/x/truth", "/plots/real/x/truth",
              "/plots/real/x/odometry", "/plots/difference/x", "/plots/difference/y",
              "/plots/difference/theta"):  # fmt: skip
        assert e in streamed.entities and e in recorded.entities, e
    # the live difference is the recorded one where both have it: same parameters on both sides, so
    # centimetres at most (the served twin's command timing differs by up to a 10 ms step)
    t, dx = _scalars(sink.path, "/plots/difference/x")
    t_rec, dx_rec = _scalars(tmp_path / "m" / "mirror.rrd", "/plots/difference/x")
    assert t.max() - t.min() >= 0.8 * (t_rec.max() - t_rec.min())
    assert np.max(np.abs(dx)) < 0.05 and np.max(np.abs(dx_rec)) < 0.05
    assert np.interp(t, t_rec, dx_rec) == pytest.approx(dx, abs=2e-3)


@pytest.mark.slow
def test_mirror_command_rate_holds_with_a_viewer_that_stops_answering(tmp_path):
    from fixtures.served import command_gaps, served

    from twin.hardware.protocol import WATCHDOG
    from twin.runlog import RunLog

    sink = Sink(tmp_path / "sink.rrd")
    duration = 6.0
    try:
        with served() as srv:
            rep = _mirror_cli(srv.url, tmp_path / "m", sink, duration=duration, stop_after=1.0)
    finally:
        sink.close()
    served_summary = srv.summary
    # the robot's watchdog stopped it only where the client's own command log shows it fell silent for
    # 200 ms (a loaded machine holding the client's threads)
    silences = int(np.count_nonzero(command_gaps(tmp_path / "m") > WATCHDOG))
    assert rep["fault"] is None and served_summary["watchdog_stops"] <= silences
    # the control stack's 20 Hz set points all went out (the client resends within the watchdog)
    assert rep["counts"]["commands"] >= 0.9 * 20 * duration
    # the whole run, on the wall clock: a loop that falls a period behind restarts its cadence, so a loaded
    # machine stretches it by its late steps (0.8 s at half speed here); a viewer that held the loop would
    # hold it from the moment it stopped answering (5 of the 6 s) to the end of its grace
    assert RunLog.load(tmp_path / "m" / "real")["t"][-1] == pytest.approx(duration)
    assert duration - 0.3 <= rep["duration"] <= 1.25 * duration
    assert rep["live"]["sink"] != "ok"  # the stream was cut at the end, the run was not


# -------------------------------------------------------------------------------------------- serve
def test_serve_live_streams_the_served_twin_as_clients_drive_it(tmp_path):
    import requests
    from fixtures.served import served

    from twin.hardware import protocol

    sink = Sink(tmp_path / "sink.rrd")
    try:
        with served("--live", sink.url) as srv:
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end:  # 0.3 m/s forward at 20 Hz, inside the watchdog
                requests.put(srv.url + protocol.OMNIDRIVE, json=[0.3, 0.0, 0.0], timeout=1.0)
                time.sleep(0.05)
            truth = requests.get(srv.url + protocol.TRUTH, timeout=1.0).json()
    finally:
        sink.close()
    live = srv.summary["live"]
    assert live["sink"] == "ok" and live["rows_sent"] > 0 and live["rows_dropped"] == 0
    streamed = _read(sink.path)
    for e in ("/world/robot", "/world/floor", "/plots/x/truth", "/plots/x/odometry", "/plots/cmd/vx",
              "/plots/ir/ir1"):  # fmt: skip
        assert e in streamed.entities, e
    _, x = _scalars(sink.path, "/plots/x/truth")
    _, vx = _scalars(sink.path, "/plots/cmd/vx")
    # the robot drove about 0.3 m/s × 2 s forward (its start heading is 0), as the viewer saw it
    assert x.max() - x.min() == pytest.approx(0.6, abs=0.2)
    assert x.max() == pytest.approx(truth["pose"][0], abs=0.1)
    assert vx.max() == pytest.approx(0.3, abs=1e-9)


# ------------------------------------------------------------------------------------- the browser
FLOOR_RGB = (60, 80, 100)
"""`twin.viz.recorder`'s floor slab colour (what the viewer draws under the robot, shaded a little)."""


def _floor_share(png: bytes) -> float:
    """Share of the 3-D view's pixels (the left half) that show the floor."""
    import io

    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    view = im[60:-60, : im.shape[1] // 2]
    return float((np.abs(view - np.array(FLOOR_RGB)).max(axis=2) <= 25).mean())


@pytest.mark.slow
def test_live_web_viewer_page_shows_the_scene_in_a_headless_browser(tmp_path):
    from fixtures.browser import chromium, screenshot_until

    if chromium() is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium): the browser check needs one")
    pytest.importorskip("websockets", reason="the DevTools protocol client (websockets) is not installed")
    from fixtures.served import served

    with served("--live", "web") as srv:
        url = next(w for line in srv.said for w in line.split() if w.startswith("http://127.0.0.1:"))
        png, ok = screenshot_until(url, lambda p: _floor_share(p) > 0.1)
    (tmp_path / "viewer.png").write_bytes(png)
    assert ok, f"the floor covers {_floor_share(png):.1%} of the 3-D view ({tmp_path / 'viewer.png'})"
    assert srv.summary["live"]["web"] == url and srv.summary["live"]["rows_sent"] > 0


# -------------------------------------------------------------------------------------------- sweep
def test_sweep_of_one_run_streams_it_and_a_larger_sweep_is_refused(tmp_path):
    from twin.experiments.sweep import read_table

    args = ["sweep", "--seeds", "0-1", "--out", str(tmp_path / "two"), "--live", "rerun+http://127.0.0.1:9/proxy"]
    r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "this sweep has 2 runs" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    sink = Sink(tmp_path / "sink.rrd")
    try:
        args = ["sweep", "--seeds", "3", "--set", "run.duration=5", "--workers", "1", "--no-figures",
                "--out", str(tmp_path / "one"), "--live", sink.url, "--json"]  # fmt: skip
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    finally:
        sink.close()
    assert r.returncode == 0, r.stderr
    (row,) = read_table(next((tmp_path / "one").glob("results.*")))
    assert row["live.sink"] == "ok" and row["live.rows_dropped"] == 0
    assert row["live.rows_sent"] == row["samples"]
    t, _ = _scalars(sink.path, "/plots/x/truth")
    assert len(t) == row["samples"] and t.max() == pytest.approx(5.0)


# ------------------------------------------------------------------------------------------- faults
def test_faults_campaign_of_one_run_streams_it_and_a_fault_run_streams_its_events(tmp_path):
    args = ["faults", "--preset", "quick", "--out", str(tmp_path / "many"), "--live",
            "rerun+http://127.0.0.1:9/proxy"]
    r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "this campaign has 35 runs" in r.stderr
    sink = Sink(tmp_path / "sink.rrd")
    try:
        args = ["faults", "--calibrate", "--free-runs", "1", "--duration", "4", "--onsets", "1",
                "--out", str(tmp_path / "one"), "--live", sink.url, "--json"]  # fmt: skip
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        rep = json.loads(r.stdout)
        live = rep["live"]
        assert live["sink"] == "ok" and live["rows_dropped"] == 0 and live["rows_sent"] > 0
        # one fault run, live (twin run): the events appear as they are confirmed, on the run's clock
        args = ["run", "--fault", "locked:2@3", "--duration", "6", "--out", str(tmp_path / "fault"),
                "--no-record", "--live", sink.url]  # fmt: skip
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    finally:
        sink.close()
    streamed = _read(sink.path)
    assert "/plots/faults/r2_model" in streamed.entities and "/plots/faults/events" in streamed.entities
    t, code = _scalars(sink.path, "/plots/faults/events")
    assert t[code == 1] == pytest.approx([3.0]) and 3.0 < t[code == 2].min() < 4.0


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (an exited child not yet reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_run_killed_outright_leaves_no_sink_process_behind(tmp_path):
    # the sink is stuck in rerun's flush (its viewer stopped) when its run dies: it cannot read its end
    # of input, so it must notice the run is gone by itself
    sink = Sink(tmp_path / "sink.rrd")
    os.kill(sink.proc.pid, signal.SIGSTOP)
    code = (
        "import os, time, numpy as np\n"
        "from twin.params import ROBOTINO4\n"
        "from twin.runlog import RUN_COLUMNS\n"
        "from twin.viz.live import Endpoint, LiveSetup, LiveStream, _Source\n"
        "setup = LiveSetup([_Source('', list(RUN_COLUMNS))], ROBOTINO4, None, [(0.0, 0.0), (1.0, 1.0)])\n"
        f"s = LiveStream(Endpoint({sink.url!r}), setup)\n"
        "rows = np.zeros((5, len(RUN_COLUMNS))); rows[:, 0] = np.arange(5) * 0.05\n"
        "s.send('', rows, np.full(5, time.monotonic()), [], [])\n"
        "print(s._proc.pid, flush=True)\n"
        "time.sleep(1.0)\n"
        "os.kill(os.getpid(), 9)\n"
    )
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        pid = int(r.stdout.split()[0])
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and _running(pid):
            time.sleep(0.1)
        alive = _running(pid)
    finally:
        sink.close()
        if alive:
            os.kill(pid, signal.SIGKILL)
    assert r.returncode == -9 and not alive


# --------------------------------------------------------------------------------------------- team
TEAM_S = 6.0
"""Simulated seconds [s] of the team runs here (the follow figures start at 5 s)."""


def _team_cfg():
    from twin.experiments.team import load_team, scenario_path

    return load_team(scenario_path("follow"), {"run.duration": TEAM_S})


@pytest.fixture(scope="module")
def team_plain(tmp_path_factory):
    """The follow scenario without a live stream: each robot's time series and the team's summary."""
    from twin.experiments.team import run_team
    from twin.runlog import RunLog

    out = tmp_path_factory.mktemp("team") / "plain"
    _, summary = run_team(_team_cfg(), out, record=False)
    logs = {n: RunLog.load(out / "robots" / n) for n in ("leader", "follower")}
    return logs, summary


def _same_team_numbers(plain, out: Path, summary: dict) -> None:
    """Every column but the solver's wall time, bit for bit, and the team's figures, equal."""
    from twin.runlog import RunLog

    logs, s0 = plain
    for name, log in logs.items():
        other = RunLog.load(out / "robots" / name)
        assert len(other) == len(log) == round(TEAM_S / 0.05) + 1, name
        for c in log.columns:
            if c != "solve_time":
                assert np.array_equal(log[c], other[c], equal_nan=True), (name, c)
    for key in ("min_centre_distance", "min_separation", "collisions", "follow"):
        assert summary[key] == s0[key], key
    assert [r["mse"] for r in summary["robots"]] == [r["mse"] for r in s0["robots"]]


def _series_color(path: Path, entity: str) -> tuple[int, ...]:
    """The RGBA of a plot entity's static series style (rerun packs it 0xRRGGBBAA)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():  # a sink ended by a signal writes no footer
        warnings.simplefilter("ignore")
        chunks = list(RrdReader(path).stream())
    for c in chunks:
        if c.entity_path == entity and c.is_static:
            rb = c.to_record_batch()
            if "SeriesLines:colors" in rb.schema.names:
                v = rb.column("SeriesLines:colors").to_pylist()[0][0]
                return tuple((v >> s) & 0xFF for s in (24, 16, 8, 0))
    raise AssertionError(f"no series colour at {entity}")


def test_a_team_run_streams_every_robot_in_its_colour_and_changes_no_number(tmp_path, team_plain):
    from twin.runlog import RunLog
    from twin.viz.team import robot_rgba

    sink = Sink(tmp_path / "sink.rrd")
    out = tmp_path / "live"
    try:
        args = ["run", "--scenario", "follow", "--set", f"run.duration={TEAM_S:g}", "--out", str(out),
                "--live", sink.url, "--json"]  # fmt: skip
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    finally:
        sink.close()
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    live = summary["live"]
    n = round(TEAM_S / 0.05) + 1  # samples per robot
    assert live["sink"] == "ok" and live["rows_dropped"] == 0 and live["rows_sent"] == 2 * n
    assert json.loads((out / "summary.json").read_text())["live"] == live
    _same_team_numbers(team_plain, out, summary)
    streamed, recorded = _read(sink.path), _read(out / "run.rrd")
    assert streamed.entities == recorded.entities  # both robots, the world once, the fault monitors
    for i, name in enumerate(("leader", "follower")):
        assert f"/world/{name}/robot" in streamed.entities
        log = RunLog.load(out / "robots" / name)
        for axis in ("x", "y", "theta"):  # each robot's streamed true pose is its recorded one, every sample
            t, v = _scalars(sink.path, f"/plots/{name}/{axis}/truth")
            assert np.allclose(t, log["t"], rtol=0, atol=1e-9), (name, axis)  # the timeline is in ns
            assert np.array_equal(v, log[f"{axis}_true"]), (name, axis)
        # its colour: the one of the team's recording and figures (twin.viz.team), streamed as recorded
        color = _series_color(sink.path, f"/plots/{name}/x/truth")
        assert color == _series_color(out / "run.rrd", f"/plots/{name}/x/truth") == robot_rgba(i)
    assert robot_rgba(0) != robot_rgba(1)


def test_each_streamed_robot_is_drawn_with_its_own_geometry(tmp_path):
    # a team's robots can differ in geometry (profiles): the stream draws each as the recording does,
    # here one with three IR sensors beside a nominal one with nine (the stream used to draw every robot
    # with the first one's)
    from dataclasses import replace

    from twin.params import ROBOTINO4
    from twin.runlog import RUN_COLUMNS, RunLog
    from twin.viz import record_runs
    from twin.viz.live import Endpoint, LiveSetup, LiveStream, _Source

    three = replace(ROBOTINO4, distance_sensor_angles_deg=ROBOTINO4.distance_sensor_angles_deg[:3])
    rows = np.zeros((5, len(RUN_COLUMNS)))
    rows[:, 0] = np.arange(5) * 0.05
    sink = Sink(tmp_path / "sink.rrd")
    try:
        setup = LiveSetup([_Source("a", list(RUN_COLUMNS)), _Source("b", list(RUN_COLUMNS), params=three)],
                          ROBOTINO4, None, [(0.0, 0.0), (1.0, 1.0)])  # fmt: skip
        stream = LiveStream(Endpoint(sink.url), setup)
        for name in ("a", "b"):
            stream.send(name, rows, np.full(5, time.monotonic()), [], [])
        assert stream.close().rows_dropped == 0
    finally:
        sink.close()
    log = RunLog({c: rows[:, i].copy() for i, c in enumerate(RUN_COLUMNS)})
    recorded = _read(record_runs(tmp_path / "rec.rrd", {"a": log, "b": log}, params={"b": three}))
    streamed = _read(sink.path)
    for name, n in (("a", 9), ("b", 3)):
        for info in (streamed, recorded):
            assert sum(e.startswith(f"/plots/{name}/ir/ir") for e in info.entities) == n, name


def test_a_team_run_whose_sink_dies_runs_on_unchanged(tmp_path, team_plain):
    from twin.experiments.team import run_team
    from twin.viz.live import LiveRun

    sink = Sink(tmp_path / "sink.rrd")
    live = LiveRun(parse_live(sink.url), "test")

    class KillSink:  # kills the sink process 2 s into the run, once it has taken a batch: its pipe breaks
        reads = frozenset()

        def on_sample(self, s):
            if s.t >= 2.0 and live.stream.stats.rows_sent > 0 and not hasattr(self, "done"):
                self.done = True
                os.kill(live.stream._proc.pid, signal.SIGKILL)

        def on_step(self, r):
            pass

        def on_finish(self, e):
            pass

    def on_build(team, recorders):
        live.on_team_build(team, recorders)
        team.experiments[0].add_observer(KillSink())

    out = tmp_path / "live"
    try:
        _, summary = run_team(_team_cfg(), out, record=False, on_build=on_build)
        stats = live.close(out / "summary.json")
    finally:
        sink.close()
    _same_team_numbers(team_plain, out, summary)
    n = round(TEAM_S / 0.05) + 1
    assert stats.rows_dropped > 0 and stats.rows_sent + stats.rows_dropped == 2 * n, stats
    assert stats.rows_sent > 0 and stats.sink == "the sink process ended early", stats
    assert json.loads((out / "summary.json").read_text())["live"]["rows_dropped"] == stats.rows_dropped


def test_serve_shared_world_live_streams_each_robot_in_its_team_colour(tmp_path):
    from twin.viz.team import robot_rgba

    sink = Sink(tmp_path / "sink.rrd")
    try:
        args = ["serve", "--robots", "2", "--shared-world", "--port", "0", "--duration", "2", "--live",
                sink.url, "--json"]  # fmt: skip
        r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    finally:
        sink.close()
    assert r.returncode == 0, r.stderr
    live = json.loads(r.stdout)["live"]
    assert live["sink"] == "ok" and live["rows_sent"] > 0 and live["rows_dropped"] == 0
    streamed = _read(sink.path)
    for i in (0, 1):
        assert f"/world/robot{i}/robot" in streamed.entities
        _, x = _scalars(sink.path, f"/plots/robot{i}/x/truth")
        assert x == pytest.approx(float(i), abs=0.01)  # started 1 m apart along x, left alone
        assert _series_color(sink.path, f"/plots/robot{i}/x/truth") == robot_rgba(i)
