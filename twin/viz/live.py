"""Live rerun streams of a running experiment, the served twin or a mirror (``--live [URL|web]``).

The run never talks to the viewer itself. Observers in the run's thread hand each sample's row (the
`twin.experiments.record.RunRecorder` row, `twin.runlog.RUN_COLUMNS`) to a `LiveStream`, which groups them
into batches of `BATCH_S` wall seconds and puts each on a bounded queue (`MAX_BATCHES`); a full queue drops
the batch and counts its rows (``rows_dropped``). A sender thread pickles the batches into the stdin of a
*sink process* (``python -m twin.viz.live URL``), which logs them with the run recording's own code
(`twin.viz.recorder._RunLogger`: the same entity paths, styles and blueprint as the run folder's ``.rrd``)
into a rerun `GrpcSink`. Why a process: rerun's gRPC client blocks its caller once the viewer stops
reading (its flush never returns, measured on rerun-sdk 0.41 with a SIGSTOPped ``rerun --serve-grpc``), so
whatever a viewer does (absent, slow, stopped, closed), only the sink process waits; its pipe fills, the
run's queue fills, batches are dropped, and at the end the sink is given `GRACE_S` to finish, then killed.
Memory is bounded by the queue, the pipe and rerun's own bounded channel in the sink.

Targets (`parse_live`): ``rerun+http://HOST:PORT/proxy`` (a viewer or ``rerun --serve-grpc``), ``web``
(``rerun --serve-web`` on loopback, bounded server memory; its address is printed), or nothing: a local
native viewer (needs a display; else a one-line error before anything runs).

What is live and how it differs from the ``.rrd``: each path (``/world/…/path/<kind>``) is the path so far,
re-sent at most every `PATH_S` wall seconds and thinned to at most `PATH_POINTS` points; the floor is sized
from the reference (and the world) before the run instead of from the paths after it; fault events appear
as they are confirmed. Everything else is logged by the same code from the same rows.
"""

from __future__ import annotations

import contextlib
import math
import os
import pickle
import queue
import re
import select
import shlex
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import ConfigError
from twin.live_target import SPAWN, URL, LiveTarget, parse_live  # noqa: F401  (re-exported)

BATCH_S = 0.1
"""Wall seconds of samples per batch [s]: a viewer sees the run at about 10 Hz (each batch costs the sink
about 30 ms of CPU, one rerun chunk per entity, whatever its size)."""
MAX_BATCHES = 64
"""Batches waiting for the sink process at most; beyond them batches are dropped (and counted)."""
GRACE_S = 2.0
"""Wall seconds [s] the sink process gets after the run to send what it holds before it is killed."""
READY_S = 60.0
"""Wall seconds [s] the sink process may take to start (imports, connection) on a loaded machine."""
PATH_S = 0.5
"""Wall seconds [s] between re-sends of the paths so far."""
PATH_POINTS = 2000
"""Points per path kept for the live view at most (halved by thinning when exceeded)."""
LATENCIES = 100_000
"""Row latencies kept by the sink for p50/p99 (the most recent)."""
WEB_MEMORY = "256MiB"
"""Server memory of ``--live web``'s gRPC server (oldest data dropped beyond it)."""
_HEADER = struct.Struct("<I")


@dataclass
class LiveStats:
    """What a live stream did (the ``live`` block of ``summary.json``).

    Attributes:
        target: The URL streamed to (``rerun+http://…/proxy``).
        web: The web viewer's address with ``--live web``, else None.
        rows_sent: Samples handed to the sink process.
        rows_dropped: Samples dropped because the sink was behind (queue full) or still held at the end.
        batches_dropped: Batches those were in.
        sink: ``ok``, or what went wrong with the sink process (it stopped answering, exited).
        latency_p50_s, latency_p99_s: From a sample's row to the sink's flush into the gRPC stream [s]
            (None when the sink could not report).
    """

    target: str
    web: str | None = None
    rows_sent: int = 0
    rows_dropped: int = 0
    batches_dropped: int = 0
    sink: str = "ok"
    latency_p50_s: float | None = None
    latency_p99_s: float | None = None
    latency_n: int = 0
    viewer_pid: int | None = None


# ----------------------------------------------------------------------------------------- viewers
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_rerun(args: list[str], what: str, settle: float = 1.0) -> subprocess.Popen:
    """Start the rerun binary with ``args`` (its own session: Ctrl-C of the run does not kill it)."""
    import tempfile

    from twin.viz.viewer import _error_line, rerun_executable

    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [*rerun_executable(), *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=err,
        start_new_session=True,
    )
    deadline = time.monotonic() + settle
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is not None:
        err.seek(0)
        why = f"exit code {proc.returncode}: {_error_line(err.read())}"
        raise ConfigError(f"--live: {what} exited at once ({why})")
    err.close()
    return proc


def _wait_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
        time.sleep(0.05)
    return False


@dataclass
class Endpoint:
    """A reachable live target: the gRPC URL, the web viewer's address (``--live web``) and the rerun
    process started for it (ended with the stream for ``web``; a spawned native viewer stays open)."""

    url: str
    web: str | None = None
    process: subprocess.Popen | None = None
    owned: bool = False

    def close(self) -> None:
        if self.owned and self.process is not None:
            _end(self.process)


def start_target(target: LiveTarget) -> Endpoint:
    """Make ``target`` reachable (start a viewer or rerun's web viewer if it asks for one); a one-line
    `ConfigError` when it cannot (no display), before anything runs."""
    from twin.viz.viewer import BIND, display_problem

    if target.mode == URL:
        return Endpoint(str(target.url))
    grpc = _free_port()
    url = f"rerun+http://{BIND}:{grpc}/proxy"
    if target.mode == SPAWN:
        if (why := display_problem()) is not None:
            raise ConfigError(
                f"--live: cannot open a local rerun viewer: {why}; stream to a viewer elsewhere with "
                "--live rerun+http://HOST:PORT/proxy, or to a browser with --live web"
            )
        proc = _start_rerun(["--bind", BIND, "--port", str(grpc)], "the rerun viewer", settle=2.0)
        return Endpoint(url, None, proc, owned=False)
    web = _free_port()
    proc = _start_rerun(
        ["--serve-web", "--bind", BIND, "--port", str(grpc), "--web-viewer-port", str(web),
         "--server-memory-limit", WEB_MEMORY],
        "rerun's web viewer",
    )  # fmt: skip
    if not (_wait_port(grpc, 10.0) and _wait_port(web, 10.0)):
        _end(proc)
        raise ConfigError(f"--live web: rerun's web viewer did not listen on {BIND}:{grpc} and :{web}")
    address = f"http://{BIND}:{web}/?url=rerun%2Bhttp%3A%2F%2F{BIND}%3A{grpc}%2Fproxy"
    return Endpoint(url, address, proc, owned=True)


# ------------------------------------------------------------------------------------- the stream
@dataclass
class _Source:
    """One run in the stream: its name (``""`` alone, else the entity level) and row columns."""

    name: str
    columns: list[str]
    tail: str | None = None
    """A ``timeseries.csv`` the sink follows for this run instead of rows sent (the mirror's twin)."""
    color: tuple[int, int, int, int] | None = None
    """RGBA of the run's one colour (a team's robots, `twin.viz.team.robot_rgba`); None: a tint per run."""
    params: Any = None
    """The run's robot (`twin.params.RobotParams`: its geometry as drawn); None: `LiveSetup.params`."""


@dataclass
class LiveSetup:
    """What the sink process needs before the first row: the runs, the robot, the world, the floor."""

    sources: list[_Source]
    params: Any
    world: dict[str, Any] | None = None
    """The world as a ``[world]`` table (`twin.worlds.world_to_dict`), None without one."""
    floor_xy: list[tuple[float, float]] = field(default_factory=list)
    """Points [m] the floor must cover (the reference sampled, the start, the world's bounds)."""
    difference: tuple[str, str] | None = None
    """``(real, twin)``: also plot real − twin (a mirror)."""
    recording_id: str = "live"


class LiveStream:
    """The run's side of a live stream: a bounded queue, a sender thread, the sink process.

    Args:
        endpoint: Where to stream (`start_target`); ended with the stream if it owns a process.
        setup: The runs, robot and world (sent first, never dropped).
        max_batches: Batches waiting for the sink at most (`MAX_BATCHES`).
    """

    def __init__(self, endpoint: Endpoint, setup: LiveSetup | None = None, max_batches: int = MAX_BATCHES
                 ) -> None:  # fmt: skip
        self.endpoint = endpoint
        self.url = endpoint.url
        pid = None if endpoint.process is None else endpoint.process.pid
        self.stats = LiveStats(self.url, endpoint.web, viewer_pid=pid)
        self._q: queue.Queue[Any] = queue.Queue(max_batches)
        self._lock = threading.Lock()
        self._sender: threading.Thread | None = None
        self._closed = False
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "twin.viz.live", self.url],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # Ctrl-C of the run reaches the run, which ends the sink itself
            env={**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)},
        )
        try:
            self._wait_ready()
        except BaseException:
            self._kill()
            self.endpoint.close()
            raise
        if setup is not None:
            self.begin(setup)

    def begin(self, setup: LiveSetup) -> None:
        """Send the setup (never dropped) and start sending batches; does not wait for the sink."""
        self._write(("setup", setup))
        self._sender = threading.Thread(target=self._send_loop, name="live-sender", daemon=True)
        self._sender.start()

    # -------------------------------------------------------------------------------------- feed
    def send(self, name: str, rows: np.ndarray, walls: np.ndarray, plan_t: list[float],
             plans: list[np.ndarray], faults: dict[str, Any] | None = None) -> None:  # fmt: skip
        """Queue one batch of ``rows`` (their sample wall times ``walls``, `time.monotonic` [s]) without
        waiting: when the sink is behind the batch is dropped and counted."""
        if self._closed:
            return
        try:
            self._q.put_nowait(("batch", name, rows, walls, plan_t, plans, faults))
        except queue.Full:
            with self._lock:
                self.stats.rows_dropped += len(rows)
                self.stats.batches_dropped += 1

    def _send_loop(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            try:
                self._write(item)
            except (OSError, ValueError):  # the sink died or was killed: count the rest as dropped
                with self._lock:
                    self.stats.rows_dropped += len(item[2])
                    self.stats.batches_dropped += 1
                    if self.stats.sink == "ok":
                        self.stats.sink = "the sink process ended early"
                continue
            with self._lock:
                self.stats.rows_sent += len(item[2])

    def _write(self, item: Any) -> None:
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        assert self._proc.stdin is not None
        self._proc.stdin.write(_HEADER.pack(len(data)) + data)
        self._proc.stdin.flush()

    def _wait_ready(self) -> None:
        line = _readline(self._proc, READY_S)
        if line != "ready":
            raise ConfigError(f"--live: the stream to {self.url} did not start ({line or 'no answer'})")

    # ------------------------------------------------------------------------------------ finish
    def close(self, grace: float = GRACE_S) -> LiveStats:
        """Let the sink send what it holds for up to ``grace`` [s], then end it; returns the stats."""
        if self._closed:
            return self.stats
        self._closed = True
        if self._sender is None:  # never began: nothing was streamed
            self._kill()
            self.endpoint.close()
            return self.stats
        deadline = time.monotonic() + grace
        try:
            self._q.put(None, timeout=grace)
        except queue.Full:
            pass
        self._sender.join(max(0.0, deadline - time.monotonic()))
        if self._sender.is_alive():
            self.stats.sink = f"the viewer stopped answering; the stream was cut after {grace:g} s"
            self._kill()
            self._sender.join(1.0)
        else:
            with contextlib.suppress(OSError, ValueError):
                self._write(("end",))
                assert self._proc.stdin is not None
                self._proc.stdin.close()
            line = _readline(self._proc, max(0.1, deadline - time.monotonic()))
            if line.startswith("{"):
                import json

                rep = json.loads(line)
                self.stats.latency_p50_s = rep.get("p50")
                self.stats.latency_p99_s = rep.get("p99")
                self.stats.latency_n = int(rep.get("n", 0))
            elif self.stats.sink == "ok":  # a sink that died says so (its sender saw the pipe break)
                self.stats.sink = f"the viewer stopped answering; the stream was cut after {grace:g} s"
            self._kill()
        while True:  # what was still queued never reached the sink
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
            if item is not None:
                self.stats.rows_dropped += len(item[2])
                self.stats.batches_dropped += 1
        self.endpoint.close()
        return self.stats

    def _kill(self) -> None:
        _end(self._proc)


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(0.5)
        except subprocess.TimeoutExpired:
            proc.kill()  # SIGKILL also ends a stopped process
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(2.0)
    for f in (proc.stdin, proc.stdout):
        with contextlib.suppress(Exception):
            if f is not None:
                f.close()


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    """One line of the sink's stdout within ``timeout`` [s] ("" if none)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = b""
    deadline = time.monotonic() + timeout
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        buf += chunk
    return buf.decode(errors="replace").strip()


# ----------------------------------------------------------------------------------- observers
class LiveObserver:
    """Streams an experiment's rows as the `RunRecorder` makes them (attach it after the recorder).

    ``reads`` is empty: it reads nothing from the robot itself, so the loop reads no more than before.
    """

    reads: frozenset[str] = frozenset()

    def __init__(self, stream: LiveStream, recorder: Any, name: str = "", period: float = BATCH_S) -> None:
        self.stream = stream
        self.recorder = recorder
        self.name = name
        self.period = period
        """Wall seconds [s] per batch (`BATCH_S`; a team's robots share the sink: times their number)."""
        self._rows: list[np.ndarray] = []
        self._walls: list[float] = []
        self._plan_t: list[float] = []
        self._plans: list[np.ndarray] = []
        self._last = time.monotonic()
        self._faults_sent: dict[str, int] = {}

    def on_sample(self, s: Any) -> None:
        now = time.monotonic()
        self._rows.append(self.recorder.rows[-1])
        self._walls.append(now)
        if s.step is not None:
            self._plan_t.append(s.t)
            self._plans.append(np.asarray(s.step.predicted, dtype=float))
        if now - self._last >= self.period:
            self.flush(now)

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        self.flush(time.monotonic())

    def flush(self, now: float) -> None:
        self._last = now
        if not self._rows:
            return
        self.stream.send(self.name, np.array(self._rows), np.array(self._walls), self._plan_t, self._plans,
                         self._new_faults())  # fmt: skip
        self._rows, self._walls, self._plan_t, self._plans = [], [], [], []

    def _new_faults(self) -> dict[str, Any] | None:
        """The fault events confirmed since the last batch, and the thresholds (None without a monitor)."""
        exp = self.recorder.experiment
        if exp.injector is None and exp.diagnosis is None:
            return None
        from twin.faults.report import fault_report

        rep = fault_report(exp)
        out: dict[str, Any] = {"thresholds": rep["thresholds"]}
        for key in ("injected", "detected", "reconfigured", "events"):
            done = self._faults_sent.get(key, 0)
            out[key] = rep[key][done:]
            self._faults_sent[key] = len(rep[key])
        return out


class ServedPoller:
    """Streams a `twin.hardware.server.TwinServer`'s published state at ``rate`` [Hz] from a thread
    (the served twin's physics thread is never touched: it reads the latest published state)."""

    COLUMNS = (["t", "x_true", "y_true", "theta_true", "x_odom", "y_odom", "theta_odom",
                "vx_cmd", "vy_cmd", "omega_cmd"] + [f"ir{i}" for i in range(1, 10)] + ["bumper"])  # fmt: skip

    def __init__(self, stream: LiveStream, servers: list[Any], names: list[str], rate: float = 20.0) -> None:
        self.stream, self.servers, self.names = stream, servers, names
        self.period = 1.0 / rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-poller", daemon=True)
        self._seq = [-1] * len(servers)

    def start(self) -> ServedPoller:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            for i, (srv, name) in enumerate(zip(self.servers, self.names, strict=True)):
                rows = [r for r in srv.history() if r.seq > self._seq[i]]
                if not rows:
                    continue
                self._seq[i] = rows[-1].seq
                rows = rows[:: max(1, len(rows) // 10)] + ([rows[-1]] if len(rows) > 10 else [])
                data = np.array([[r.sim_time, *r.truth, *r.odometry[:3], *r.command, *r.distances,
                                  float(r.bumper)] for r in rows])  # fmt: skip
                self.stream.send(name, data, np.full(len(rows), time.monotonic()), [], [])

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


def floor_points(reference: Any, duration: float, x0: Any, world: Any = None) -> list[tuple[float, float]]:
    """Points [m] a live floor covers: the reference over ``duration`` [s], ``x0``, the world's bounds."""
    pts = [(float(x0[0]), float(x0[1]))]
    if reference is not None and duration > 0:
        t = np.linspace(0.0, duration, 400)
        xy = np.asarray(reference.sample(t), dtype=float)[:, :2]
        pts += [tuple(map(float, p)) for p in xy[np.isfinite(xy).all(axis=1)]]
    if world is not None:
        x_lo, y_lo, x_hi, y_hi = world.bounds
        pts += [(x_lo, y_lo), (x_hi, y_hi)]
    return pts


def world_table(world: Any) -> dict[str, Any] | None:
    """A world as the ``[world]`` table the sink rebuilds it from (None without one)."""
    if world is None:
        return None
    from twin.worlds import world_to_dict

    return world_to_dict(world)["world"]


def attach(stream: LiveStream, name: str = "") -> Any:
    """An ``on_build`` for `twin.experiments.record.run_experiment`: stream the run under ``name``
    (the stream begun with the experiment's setup)."""

    def on_build(exp: Any, recorder: Any) -> None:
        stream.begin(experiment_setup(exp, name))
        exp.add_observer(LiveObserver(stream, recorder, name))

    return on_build


def experiment_setup(exp: Any, name: str = "") -> LiveSetup:
    """The `LiveSetup` of one experiment (before it runs)."""
    from twin.runlog import RUN_COLUMNS

    params = getattr(exp.robot, "params", None) or exp.config.robot.params()
    return LiveSetup(
        [_Source(name, list(RUN_COLUMNS))],
        params,
        world_table(exp.world),
        floor_points(exp.reference, exp.duration, exp.x0, exp.world),
    )


def team_setup(team: Any) -> LiveSetup:
    """The `LiveSetup` of a `twin.experiments.team.Team` (before it runs): each robot's run under its name
    in its colour, as the team's ``run.rrd`` has them (`twin.viz.team.team_colors`), the world once, the
    floor over every robot's reference and start."""
    from dataclasses import replace

    from twin.viz.team import team_colors

    colors = team_colors(team.names)
    setups = [experiment_setup(e, n) for n, e in zip(team.names, team.experiments, strict=True)]
    # each robot drawn with its own geometry (a profile's), as the team's recording draws it
    sources = [replace(s.sources[0], color=colors[s.sources[0].name], params=s.params) for s in setups]
    return LiveSetup(
        sources,
        setups[0].params,
        setups[0].world,
        [p for s in setups for p in s.floor_xy],
        recording_id="team",
    )


class LiveRun:
    """``--live`` for a command that runs one experiment: the target started at once (a bad one is a
    one-line error before anything runs), the stream opened by `on_build`, closed by `close`."""

    def __init__(self, target: LiveTarget, command: str, name: str = "") -> None:
        self.endpoint = start_target(target)
        self.command = command
        self.name = name
        self.tails: dict[str, Path] = {}
        self.difference: tuple[str, str] | None = None
        self.stats: LiveStats | None = None
        # the sink process starts now, before the run: a robot's clock must not run while it starts
        self.stream = LiveStream(self.endpoint)
        announce(self.endpoint, command)

    def mirror(self, run_dir: Path) -> LiveRun:
        """Stream a mirror run: the control stack's run as ``real``, the twin as ``twin`` (followed in its
        ``twin/timeseries.csv`` as it is written), and real − twin."""
        from twin.runlog import TIMESERIES

        self.name = "real"
        self.tails = {"twin": Path(run_dir) / "twin" / TIMESERIES}
        self.difference = ("real", "twin")
        return self

    def on_build(self, exp: Any, recorder: Any) -> None:
        """Open the stream for ``exp`` and watch it (`twin.experiments.record.run_experiment`'s hook)."""
        setup = experiment_setup(exp, self.name)
        # the followed runs first, as `twin.experiments.mirror` records them (twin, then real): same tints
        setup.sources[:0] = [_Source(n, [], tail=str(p)) for n, p in self.tails.items()]
        setup.difference = self.difference
        self.stream.begin(setup)
        exp.add_observer(LiveObserver(self.stream, recorder, self.name))

    def on_team_build(self, team: Any, recorders: list[Any]) -> None:
        """Open the stream for a team and watch every robot (`twin.experiments.team.run_team`'s hook).
        A batch costs the sink the same whatever its rows: each robot's batches come every `BATCH_S` × the
        number of robots, so the sink's CPU stays a one-robot run's."""
        self.stream.begin(team_setup(team))
        period = BATCH_S * len(team.names)
        for name, exp, recorder in zip(team.names, team.experiments, recorders, strict=True):
            exp.add_observer(LiveObserver(self.stream, recorder, name, period))

    def close(self, summary: Path | None = None) -> LiveStats | None:
        """End the stream (at most `GRACE_S` of waiting) and add its stats to ``summary`` if it exists."""
        self.stats = self.stream.close()
        if summary is not None and summary.is_file():
            patch_summary(summary, self.stats)
        return self.stats

    def stats_dict(self) -> dict[str, Any] | None:
        return None if self.stats is None else asdict(self.stats)


def announce(endpoint: Endpoint, command: str) -> None:
    """Say on stderr where the live stream can be watched."""
    where = f"open {endpoint.web} in a browser" if endpoint.web else f"streaming to {endpoint.url}"
    print(f"{command}: live: {where}", file=sys.stderr, flush=True)


def summary_lines(stats: LiveStats) -> list[str]:
    """The live stream's lines of a command's summary."""
    s = stats
    where = s.web or s.target
    lat = (
        f", latency p50 {s.latency_p50_s * 1e3:.0f} ms, p99 {s.latency_p99_s * 1e3:.0f} ms"
        if s.latency_p50_s is not None and s.latency_p99_s is not None
        else ""
    )
    text = f"  live         {where}: {s.rows_sent} samples streamed, {s.rows_dropped} dropped{lat}"
    return [text] + ([f"  live         {s.sink}"] if s.sink != "ok" else [])


def stats_dict(stats: LiveStats) -> dict[str, Any]:
    return asdict(stats)


def patch_summary(path: Path, stats: LiveStats) -> None:
    """Add the ``live`` block to a written ``summary.json`` (or ``mirror.json``)."""
    import json

    with contextlib.suppress(OSError, ValueError):
        data = json.loads(path.read_text())
        data["live"] = asdict(stats)
        path.write_text(json.dumps(data, indent=2) + "\n")


def shell_hint(url: str) -> str:
    return f"rerun {shlex.quote(url)}"


# ------------------------------------------------------------------------------ the sink process
class _OnceStatic:
    """A recording stream that logs each static entity once (a batch re-logs its statics) and leaves the
    whole-path strips to the sink's own re-send (`PATH_S`)."""

    _PATH = re.compile(r"/world(/[^/]+)?/path/[^/]+")

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.seen: set[str] = set()

    def log(self, path: str, *args: Any, static: bool = False, **kw: Any) -> None:
        if static:
            if path in self.seen or self._PATH.fullmatch(path):
                return
            self.seen.add(path)
        self.rec.log(path, *args, static=static, **kw)

    def send_columns(self, *args: Any, **kw: Any) -> None:
        self.rec.send_columns(*args, **kw)

    def set_time(self, *args: Any, **kw: Any) -> None:
        self.rec.set_time(*args, **kw)


def _live_logger() -> type:
    """`twin.viz.recorder._RunLogger` that does not rebuild what is logged already (the plot styles, the
    wheels' rollers): a batch logs only its rows' temporal data after the first."""
    import rerun as rr

    from twin.viz.recorder import _RunLogger

    class LiveLogger(_RunLogger):
        def scalar(self, group: str, path: str, values: np.ndarray, series: str, color: tuple, *,
                   points: bool = False) -> None:  # fmt: skip
            if path not in self.rec.seen:
                return super().scalar(group, path, values, series, color, points=points)
            ok = np.isfinite(values)
            if ok.any():
                self.send(path, ok, rr.Scalars.columns(scalars=values[ok]))
                self.plot_entities.setdefault(group, []).append(path)

        def log_wheels(self, R: str, ok: np.ndarray) -> None:
            if f"{R}/wheel1/spin/rollers" not in self.rec.seen:
                return super().log_wheels(R, ok)
            angles = self.wheel_angles()
            if angles is None:
                return
            from twin.viz.recorder import _yaw_quaternions

            for n in (1, 2, 3):
                a = angles[:, n - 1]
                aok = ok & np.isfinite(a)
                spin = rr.Transform3D.columns(quaternion=_yaw_quaternions(a[aok]))
                self.send(f"{R}/wheel{n}/spin", aok, spin)

    return LiveLogger


class _Sink:
    """The sink process's state: per run the logger's running parts, the groups for the blueprint."""

    def __init__(self, url: str, setup: LiveSetup) -> None:
        import rerun as rr

        from twin.viz import recorder as R

        self.R = R
        self.rr = rr
        self.Logger = _live_logger()
        self.setup = setup
        self.rec = rr.RecordingStream(R.APP_ID, recording_id=setup.recording_id, send_properties=False)
        self.rec.set_sinks(rr.GrpcSink(url))
        self.once = _OnceStatic(self.rec)
        self.index = {s.name: i for i, s in enumerate(setup.sources)}
        self.columns = {s.name: s.columns for s in setup.sources}
        self.colors = {s.name: s.color for s in setup.sources}
        self.params = {s.name: setup.params if s.params is None else s.params for s in setup.sources}
        self.paths: dict[str, np.ndarray] = {}
        self.recent: dict[str, np.ndarray] = {}
        """The last rows of each run (a mirror's difference needs both runs' recent rows)."""
        self.groups: dict[str, list[str]] = {}
        self.blueprint_groups: tuple = ()
        self.path_sent = 0.0
        self.latencies: list[float] = []
        self.tails = {s.name: _Tail(Path(s.tail)) for s in setup.sources if s.tail}
        self.world = None
        if setup.world is not None:
            from twin.worlds import load_config_world

            self.world = load_config_world(setup.world)
        from twin.runlog import RunLog

        pts = np.array(setup.floor_xy or [(0.0, 0.0)], dtype=float)
        floor_log = RunLog({"t": np.zeros(len(pts)), "x_ref": pts[:, 0], "y_ref": pts[:, 1],
                            "theta_ref": np.zeros(len(pts))})  # fmt: skip
        self.floor = R._floor(self.rec, [floor_log])
        if self.world is not None:
            R._log_world_map(self.once, self.world, np.zeros(0))

    def batch(self, name: str, rows: np.ndarray, walls: np.ndarray | None, plan_t: list[float],
              plans: list[np.ndarray], faults: dict[str, Any] | None) -> None:  # fmt: skip
        from twin.runlog import RunLog

        R = self.R
        cols = self.columns[name]
        log = RunLog({c: rows[:, i].copy() for i, c in enumerate(cols)})
        if plans:
            log.plan_times = np.asarray(plan_t, dtype=float)
            log.plans = np.stack(plans)
        if faults:
            log.meta["faults"] = faults
        lg = self.Logger(self.once, log, name, self.index[name], 0.0, self.params[name], self.colors[name])
        if self.world is not None:
            R._log_world_map(self.once, self.world, lg.t)
        lg.log_world()
        lg.log_plots()
        for g, paths in lg.plot_entities.items():
            have = self.groups.setdefault(g, [])
            have.extend(p for p in paths if p not in have)
        self._keep(name, log)
        if self.setup.difference is not None:
            self._difference()
        now = time.monotonic()
        if now - self.path_sent >= PATH_S:
            self.send_paths()
            self.path_sent = now
        self._blueprint()
        self.rec.flush()
        if walls is not None:
            done = time.monotonic()
            self.latencies.extend((done - walls).tolist())
            if len(self.latencies) > 2 * LATENCIES:
                del self.latencies[:-LATENCIES]

    def _keep(self, name: str, log: Any) -> None:
        kinds = [k for k in self.R.POSE_KINDS if log.xyt(k) is not None]
        new = np.column_stack([log["t"]] + [log.xyt(k) for k in kinds]) if kinds else None
        if new is None:
            return
        old = self.paths.get(name)
        both = new if old is None else np.vstack([old, new])
        if len(both) > PATH_POINTS:
            both = np.vstack([both[:-1:2], both[-1:]])
        self.paths[name] = both
        self.path_kinds = getattr(self, "path_kinds", {})
        self.path_kinds[name] = kinds
        rec = self.recent.get(name)
        self.recent[name] = new if rec is None else np.vstack([rec, new])[-2000:]

    def _as_log(self, name: str, data: np.ndarray) -> Any:
        from twin.runlog import RunLog

        cols = {"t": data[:, 0]}
        for j, k in enumerate(self.path_kinds[name]):
            for a, axis in enumerate(("x", "y", "theta")):
                cols[f"{axis}_{k}"] = data[:, 1 + 3 * j + a]
        return RunLog(cols)

    def send_paths(self) -> None:
        for name, data in self.paths.items():
            lg = self.R._RunLogger(self.rec, self._as_log(name, data), name, self.index[name], 0.0,
                                   self.params[name], self.colors[name])  # fmt: skip
            lg.log_paths()

    def _difference(self) -> None:
        real, twin = self.setup.difference
        if real not in self.recent or twin not in self.recent:
            return
        a, b = self._as_log(real, self.recent[real]), self._as_log(twin, self.recent[twin])
        d = self.R.pose_difference(a, b)
        if d is None:
            return
        t, diff, kind = d
        sent = getattr(self, "diff_t", -math.inf)
        new = t > sent
        if not new.any():
            return
        self.diff_t = float(t[new][-1])
        paths = self.R.log_difference(self.once, t[new], diff[new], kind)
        self.groups[self.R.DIFFERENCE] = paths

    def _blueprint(self) -> None:
        key = tuple((g, tuple(p)) for g, p in sorted(self.groups.items()))
        if key == self.blueprint_groups:
            return
        self.blueprint_groups = key
        bp = self.R._blueprint(self.groups, self.floor)
        self.rec.send_blueprint(bp, make_active=True, make_default=True)

    def poll_tails(self) -> None:
        for name, tail in self.tails.items():
            header, rows = tail.read()
            if header is not None:
                self.columns[name] = header
            if rows is not None and len(rows):
                self.batch(name, rows, None, [], [], None)

    def report(self) -> dict[str, Any]:
        if not self.latencies:
            return {"p50": None, "p99": None, "n": 0}
        a = np.asarray(self.latencies[-LATENCIES:])
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "n": len(a)}


class _Tail:
    """Follows a ``timeseries.csv`` being written: the header, then the complete lines added since."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.pos = 0
        self.header: list[str] | None = None
        self.partial = b""

    def read(self) -> tuple[list[str] | None, np.ndarray | None]:
        try:
            with self.path.open("rb") as f:
                f.seek(self.pos)
                data = f.read()
        except OSError:
            return None, None
        self.pos += len(data)
        data = self.partial + data
        lines = data.split(b"\n")
        self.partial = lines.pop()
        new_header = None
        if self.header is None and lines:
            self.header = new_header = lines.pop(0).decode().strip().split(",")
        if self.header is None or not lines:
            return new_header, None
        rows = [[float(v) for v in ln.decode().split(",")] for ln in lines if ln.strip()]
        rows = [r for r in rows if len(r) == len(self.header)]
        return new_header, np.array(rows, dtype=float).reshape(-1, len(self.header))


def _read_frame(fd: int, timeout: float) -> Any:
    """One pickled frame from ``fd`` (None at end of input; ``...`` if none came within ``timeout``)."""
    if not select.select([fd], [], [], timeout)[0]:
        return ...
    head = _read_exact(fd, _HEADER.size)
    if head is None:
        return None
    body = _read_exact(fd, _HEADER.unpack(head)[0])
    return None if body is None else pickle.loads(body)


def _read_exact(fd: int, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def sink_main(url: str) -> int:
    """The sink process: setup, then batches until ``end`` or end of input; prints ``ready`` and, at the
    end, the latency report as one JSON line."""
    import json
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run ends the sink, not the terminal's Ctrl-C
    parent = os.getppid()

    def orphaned() -> None:  # a run killed outright (SIGKILL) cannot end its sink: it ends itself
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=orphaned, name="live-orphan", daemon=True).start()
    import rerun  # noqa: F401  (the imports take the time: before the run, not in it)

    import twin.viz.recorder  # noqa: F401

    fd = sys.stdin.fileno()
    print("ready", flush=True)
    first = _read_frame(fd, 7 * 24 * 3600.0)
    if not isinstance(first, tuple) or first[0] != "setup":
        return 0  # ended before the run began
    sink = _Sink(url, first[1])
    while True:
        msg = _read_frame(fd, 0.1 if sink.tails else 3600.0)
        if msg is ...:
            sink.poll_tails()
            continue
        if msg is None or msg[0] == "end":
            break
        _, name, rows, walls, plan_t, plans, faults = msg
        sink.batch(name, rows, walls, plan_t, plans, faults)
        sink.poll_tails()
    sink.poll_tails()
    sink.send_paths()
    sink.rec.flush()
    print(json.dumps(sink.report()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(sink_main(sys.argv[1]))
