"""Mirror runs: the control stack drives the robot at a URL while a local twin replays the same commands.

`MirroredRobot` is a `twin.robot.Robot` made of two: a `RobotinoClient` (the robot, in real time) and a
`TwinReplay` (the twin, a `twin.robot.plants.TwinRobot` simulated in its own process). The control stack
(`twin.experiments.run_experiment`) closes its loop on the *robot's* odometry; every command it sends goes
to the robot and, time-stamped on the robot's clock, into the twin's queue; the twin replays the stream in
its process (each command at its time, to the twin's 10 ms control period), open loop beside the robot. So
the two differ only by what differs between them: physics, parameters, timing.

The loop that reads the robot and commands it never waits on the twin, the recorder or the viewer: the
twin is another process (no shared interpreter lock), the streams are written by a writer thread and the
recording is made after the run. A twin that cannot keep up falls behind (`MirrorResult.twin_lag`: how far
its clock trailed the robot's) and catches up after the run; the comparison is time-aligned (the twin's
rows carry the robot-clock times of the commands they replay), live (`MirrorResult.live`: the robot's
odometry against the twin's at the twin's time) and afterwards (`twin compare`).

A mirror run folder (see `mirror`):

    mirror.json             settings, timing (round trips), fault if any, the comparison, the layout below
    mirror.rrd              one rerun recording, twin and real side by side (`twin.viz.record_runs`)
    real/                   the run as the control stack saw it (`twin.experiments` run folder: config.toml,
                            timeseries.csv at the PID period, plans.npz, summary.json); x_odom… is the
                            robot's odometry as received, x_true… its ground truth if the robot offers
                            one (`twin serve`'s /twin/truth, like a lab's motion capture), else NaN
    real/odometry/          every odometry reading as received (timeseries.csv): t (receive time),
                            t_send, rtt [s], seq, x_odom, y_odom, theta_odom (run frame), vx_odom, vy_odom,
                            omega_odom, x_raw, y_raw, rot_raw (as the robot sent them), age [s] (how old
                            a served twin says its state was: `protocol.STATE_AGE`; 0 on a real robot)
    real/commands/          every omnidrive request: t (send time), rtt [s], vx_cmd, vy_cmd, omega_cmd, ok,
                            failsafe (1 for the zeros sent on a fault, an interrupt or the end)
    real/truth/             ground truth as received (only with /twin/truth): t, x_true, y_true, theta_true,
                            sim_time, seq
    twin/                   the twin every 10 ms (timeseries.csv): t, x_true…, x_odom…, vx_cmd…, w1_ref…,
                            w1_meas…, wheel1_angle…

Each of these folders is a run folder (`twin.runlog.RunLog.load`), so ``twin compare`` takes any two.

All times are on the robot's clock [s] from the start of the run (the client's monotonic clock).

Every stream is written to disk as it arrives (memory stays bounded however long the run); Ctrl-C and
SIGTERM end the run the same way: zero sent to the robot (and recorded), files flushed, summaries written.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import queue
import random
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Collection
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import requests

from twin.control.pid import PIDGains, WheelPID
from twin.errors import ConfigError
from twin.experiments.metrics import compare_logs
from twin.experiments.record import run_experiment
from twin.faults.remote import SERVED_TAU, RemoteMonitor
from twin.hardware import protocol
from twin.hardware.client import RobotFault, RobotinoClient
from twin.hardware.protocol import ProtocolError
from twin.robot.plants import TwinRobot
from twin.robot.sim import Perturbation, Twin
from twin.runlog import RunLog, RunWriter
from twin.serialize import jsonable
from twin.types import Pose2D, Readings

TWIN_PERIOD = 0.01
"""Control period of the in-process twin in [s] (the same as `twin serve`'s)."""

TWIN_COLUMNS = (
    ["t", "x_true", "y_true", "theta_true", "x_odom", "y_odom", "theta_odom", "vx_cmd", "vy_cmd", "omega_cmd"]
    + [f"w{i}_ref" for i in (1, 2, 3)]
    + [f"w{i}_meas" for i in (1, 2, 3)]
    + [f"wheel{i}_angle" for i in (1, 2, 3)]
)
ODOMETRY_COLUMNS = [
    "t", "t_send", "rtt", "seq", "x_odom", "y_odom", "theta_odom", "vx_odom", "vy_odom", "omega_odom",
    "x_raw", "y_raw", "rot_raw", "age",
]  # fmt: skip
COMMAND_COLUMNS = ["t", "rtt", "vx_cmd", "vy_cmd", "omega_cmd", "ok", "failsafe"]
TRUTH_COLUMNS = ["t", "x_true", "y_true", "theta_true", "sim_time", "seq"]


_compose = protocol.rebase

RECENT = 3000
"""Robot odometry readings kept for the live comparison with a trailing twin (60 s at 50 Hz)."""

RESERVOIR = 20000
"""Round-trip times kept for the percentiles of a run (a uniform sample of all of them)."""


class RttStats:
    """p50 / p99 / max of round-trip times in bounded memory: exact count and max, percentiles from a
    uniform reservoir sample of `RESERVOIR` values (exact for shorter runs)."""

    def __init__(self, size: int = RESERVOIR, seed: int = 0) -> None:
        self.size = size
        self.values: list[float] = []
        self.n = 0
        self.max = -math.inf
        self._rng = random.Random(seed)

    def add(self, v: float) -> None:
        self.n += 1
        self.max = max(self.max, v)
        if len(self.values) < self.size:
            self.values.append(v)
        else:
            j = self._rng.randrange(self.n)
            if j < self.size:
                self.values[j] = v

    def as_dict(self) -> dict[str, float]:
        if not self.n:
            return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
        a = np.asarray(self.values)
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": self.max,
                "n": self.n}  # fmt: skip


@dataclass(frozen=True)
class TruthSample:
    """One ``/twin/truth`` reading: client receive time [s], pose [m, m, rad], sim time [s], seq."""

    t_recv: float
    pose: np.ndarray
    sim_time: float
    seq: int


class TruthTracker:
    """Polls a served twin's ``/twin/truth`` (motion capture, in effect) in a thread; absent on a real robot.

    A lost answer (timeout, refused or dropped connection) is retried for the client's `link_loss`; a
    link lost longer, an HTTP error or an invalid answer ends the tracking quietly (truth columns become
    NaN): it is no reason to stop the robot, the client watches the link.
    """

    def __init__(self, client: RobotinoClient, rate: float = 50.0) -> None:
        self.client = client
        self.link_loss = client.link_loss
        self._lost = False
        self.period = 1.0 / rate
        self._session = requests.Session()
        self._latest: TruthSample | None = None
        self._pending: deque[TruthSample] = deque(maxlen=6000)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    def _poll(self) -> TruthSample | None:
        t_send = self.client.time()
        try:
            r = self._session.get(
                f"{self.client.url}{protocol.TRUTH}",
                params={"sid": self.client.sid},
                timeout=(self.client.timeout / 2, self.client.timeout),
            )
            if r.status_code != 200:
                self.error = f"HTTP {r.status_code}"
                return None
            d = protocol.loads(r.content, protocol.TRUTH)
            if not isinstance(d, dict):
                raise ProtocolError("shape", f"{protocol.TRUTH} must be an object")
            pose = protocol._numbers(d.get("pose"), 3, "truth pose")
            sim_time = float(protocol._numbers([d.get("time")], 1, "truth time")[0])
            seq = int(protocol._numbers([d.get("seq")], 1, "truth seq")[0])
        except (requests.RequestException, ProtocolError) as e:
            self.error = f"{type(e).__name__}: {e}"
            self._lost = isinstance(e, requests.RequestException)
            return None
        self._lost = False
        s = TruthSample(0.5 * (t_send + self.client.time()), pose, sim_time, seq)
        with self._lock:
            self._latest = s
            self._pending.append(s)
        return s

    def probe(self) -> bool:
        """True when the robot answers ``/twin/truth`` with a valid pose."""
        return self._poll() is not None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="truth-tracker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_good = time.monotonic()
        while not self._stop.wait(self.period):
            if self._poll() is not None:
                last_good = time.monotonic()
            elif not self._lost or time.monotonic() - last_good > self.link_loss:
                break

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._session.close()

    def latest(self) -> TruthSample | None:
        with self._lock:
            return self._latest

    def drain(self) -> list[TruthSample]:
        """The readings since the previous call."""
        with self._lock:
            out = list(self._pending)
            self._pending.clear()
        return out

REPLAY_START_TIMEOUT = 120.0
"""Seconds the twin's process may take to start (import, build the model) on a loaded machine."""
REPLAY_FINISH_TIMEOUT = 600.0
"""Seconds the twin's process may take, after the run, to replay what it has not yet (a slow twin)."""


def _replay_main(cfg: Any, perturbation: Any, out: Path | None, inbox: Any, outbox: Any, shared: Any,
                 step_hook: Callable[[], None] | None) -> None:  # fmt: skip
    """The twin's process: replay ("reset", pose), ("cmd", t, twist), ("to", t), ("finish", t) messages
    (("stop",): end with what is written); publish (twin time, odometry x, y, theta) in ``shared`` after
    every step."""
    try:
        twin = make_twin(cfg, perturbation)
        writer = RunWriter(Path(out) / "twin", list(TWIN_COLUMNS)) if out is not None else None
    except Exception as e:  # say why, do not hang the parent
        outbox.put(("error", f"{type(e).__name__}: {e}"))
        return
    dt = float(twin.plant.control_period)
    cmd = np.zeros(3)
    rows = 0

    def record() -> None:
        nonlocal rows
        rows += 1
        if writer is not None:
            writer.write(_twin_row(twin, cmd))

    def publish() -> None:
        o = twin.plant.odometry()
        shared[:] = [twin.time(), o.x, o.y, o.theta]

    def catch_up(t: float) -> None:
        # the twin steps in 10 ms periods; a command lands on the period boundary nearest its send time
        # (a row at t holds the state at t and the command applied from t, as in the control stack's log)
        while twin.time() + 0.5 * dt <= t:
            record()
            twin.advance(dt)
            if step_hook is not None:
                step_hook()
            publish()

    outbox.put(("ready",))
    while True:
        msg = inbox.get()
        kind = msg[0]
        if kind == "reset":
            twin.reset(tuple(msg[1]))
            cmd = np.zeros(3)
            publish()
        elif kind == "cmd":
            catch_up(msg[1])
            cmd = np.asarray(msg[2], dtype=float)
            twin.command(cmd)
        elif kind == "to":
            catch_up(msg[1])
        elif kind == "finish":
            catch_up(msg[1])
            record()
            if writer is not None:
                writer.close()
            outbox.put(("done", rows))
            return
        elif kind == "stop":  # the run ended without a finish (the robot's link failed): keep what is written
            if writer is not None:
                writer.close()
            return


def _twin_row(twin: Any, cmd: np.ndarray) -> dict[str, float]:
    plant = twin.plant
    p, o = plant.pose(), plant.odometry()
    row = {"t": twin.time(), "x_true": p.x, "y_true": p.y, "theta_true": p.theta,
           "x_odom": o.x, "y_odom": o.y, "theta_odom": o.theta,
           "vx_cmd": cmd[0], "vy_cmd": cmd[1], "omega_cmd": cmd[2]}  # fmt: skip
    ref, meas, ang = twin.wheel_reference(), plant.wheel_speeds(), plant.wheel_angles()
    for i in range(3):
        row[f"w{i + 1}_ref"] = float(ref[i])
        row[f"w{i + 1}_meas"] = float(meas[i])
        row[f"wheel{i + 1}_angle"] = float(ang[i])
    return row


class TwinReplay:
    """The mirror's twin in its own process (its own interpreter: it cannot slow the command loop), fed
    the time-stamped command stream through a queue that never blocks the sender.

    Args:
        cfg: The run's `twin.experiments.ExperimentConfig` (the twin is `make_twin` of it).
        perturbation: Departures of the twin from ``cfg.robot`` (`twin.robot.sim.Perturbation`).
        out: Mirror run folder (the twin writes ``twin/timeseries.csv`` there), None: no file.
        step_hook: Called in the twin's process after every 10 ms step (e.g. to slow it down in a test);
            must be picklable.
    """

    control_period = TWIN_PERIOD

    def __init__(self, cfg: Any, perturbation: Any = None, out: Path | None = None,
                 step_hook: Callable[[], None] | None = None) -> None:  # fmt: skip
        ctx = mp.get_context("spawn")  # no fork of a process with threads and a MuJoCo model
        self._inbox = ctx.Queue()
        self._outbox = ctx.Queue()
        self._shared = ctx.Array("d", 4, lock=False)
        self._proc = ctx.Process(
            target=_replay_main,
            args=(cfg, perturbation, out, self._inbox, self._outbox, self._shared, step_hook),
            name="twin-replay",
            daemon=True,
        )
        self._proc.start()
        self._t = 0.0
        self.max_lag = 0.0
        self.rows = 0

    def wait_ready(self, timeout: float = REPLAY_START_TIMEOUT) -> None:
        """Block until the twin's process has built its model; raises ConfigError if it failed."""
        end = time.monotonic() + timeout
        while True:
            try:
                msg = self._outbox.get(timeout=0.2)
                break
            except queue.Empty:
                if not self._proc.is_alive():
                    raise ConfigError(
                        f"the mirror's twin process ended at start-up (exit code {self._proc.exitcode})"
                    ) from None
                if time.monotonic() > end:
                    self.close()
                    raise ConfigError(f"the mirror's twin did not start within {timeout:g} s") from None
        if msg[0] != "ready":
            self.close()
            raise ConfigError(f"the mirror's twin failed to start: {msg[1]}")

    def reset(self, pose: tuple[float, float, float]) -> None:
        self._t = 0.0
        self._shared[0] = 0.0
        self._inbox.put(("reset", tuple(float(v) for v in pose)))

    def command(self, t: float, twist: np.ndarray) -> None:
        """The twist [m/s, m/s, rad/s] in force from robot time ``t`` [s]."""
        self._t = max(self._t, t)
        self._inbox.put(("cmd", float(t), tuple(float(v) for v in twist)))
        self._note_lag()

    def advance_to(self, t: float) -> None:
        """The robot's clock has reached ``t`` [s]."""
        self._t = max(self._t, t)
        self._inbox.put(("to", float(t)))
        self._note_lag()

    def time(self) -> float:
        """The twin's clock [s] (robot time it has replayed up to)."""
        return float(self._shared[0])

    def state(self) -> tuple[float, np.ndarray]:
        """(twin time [s], twin odometry pose [m, m, rad]) as last published (read without a lock: a pose
        torn by a concurrent write is at most one step off)."""
        v = list(self._shared)
        return v[0], np.array(v[1:4])

    def lag(self) -> float:
        """How far the twin trails the robot's clock as last told, in [s]."""
        return max(0.0, self._t - self.time())

    def _note_lag(self) -> None:
        self.max_lag = max(self.max_lag, self.lag())

    def finish(self, t: float, timeout: float = REPLAY_FINISH_TIMEOUT) -> int:
        """Replay up to ``t`` [s], write the last row, close the file; returns the twin's rows (-1 when it
        did not finish within ``timeout`` [s])."""
        self._t = max(self._t, t)
        self._note_lag()
        self._inbox.put(("finish", float(t)))
        self.rows = -1
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                msg = self._outbox.get(timeout=0.2)
            except queue.Empty:
                if not self._proc.is_alive():
                    break
                continue
            if msg[0] == "done":
                self.rows = int(msg[1])
                break
        self.close()
        return self.rows

    def close(self) -> None:
        """End the twin's process: told to stop (a no-op after `finish`), given 5 s, then killed."""
        if self._proc.is_alive():
            try:
                self._inbox.put(("stop",))
            except (OSError, ValueError):  # the queue is already closed
                pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=5.0)



class _Streams:
    """The mirror's streams written to disk by a thread of their own, so the command loop never waits on
    the disk: ``put(name, row)`` queues a row; `close` writes what is queued and closes the files."""

    def __init__(self, folders: dict[str, tuple[Path, list[str]]]) -> None:
        self._folders = folders
        self._queue: queue.SimpleQueue[tuple[str, dict[str, float]] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="mirror-writer", daemon=True)
        self._thread.start()

    def put(self, name: str, row: dict[str, float]) -> None:
        if name in self._folders:
            self._queue.put((name, row))

    def _run(self) -> None:
        writers: dict[str, RunWriter] = {}
        try:
            while (item := self._queue.get()) is not None:
                name, row = item
                w = writers.get(name)
                if w is None:
                    folder, columns = self._folders[name]
                    w = writers[name] = RunWriter(folder, columns)
                w.write(row)
        finally:
            for w in writers.values():
                w.close()

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()


class MirroredRobot:
    """The robot at the client's URL with the twin shadowing it, behind one `twin.robot.Robot` face.

    Args:
        client: A connected `RobotinoClient` (the robot).
        twin: The twin (a `TwinReplay`, ready), replaying every command at its robot-clock time.
        out: Mirror run folder for ``real/odometry``, ``real/commands`` and ``real/truth`` (None: no
            files).
        tracker: Ground truth of the robot if it offers one.
    """

    def __init__(self, client: RobotinoClient, twin: TwinReplay, out: Path | None = None,
                 tracker: TruthTracker | None = None) -> None:  # fmt: skip
        self.client = client
        self.twin = twin
        self.tracker = tracker
        self.dt = float(twin.control_period)
        self._origin = np.zeros(3)
        self._base = client.odometry().as_array()
        self._truth_base: np.ndarray | None = None
        self._t0 = client.time()
        self._cmd = np.zeros(3)
        self.commands: deque[tuple[float, np.ndarray]] = deque(maxlen=1000)
        self.monitor = RemoteMonitor(tau=SERVED_TAU)
        """The fault monitor on what the REST API offers (`twin.faults.remote`), fed every reading."""
        self._counts = {"odometry": 0, "commands": 0, "truth": 0, "failsafe_zeros": 0}
        self._acked: deque[tuple[float, float]] = deque()
        """Acknowledged commands (client ack time, send time) [s], oldest still needed first."""
        self._sent_upto = -math.inf
        """Client send time [s] of the latest omnidrive request recorded."""
        self._unjudged: deque[Any] = deque()
        """Odometry readings the fault monitor has not judged yet (a command sent before them in flight)."""
        self.odometry_rtt = RttStats()
        self.command_rtt = RttStats()
        self.state_age = RttStats()
        """How old the robot said its odometry's state was [s] (a served twin trailing the wall clock)."""
        self._recent: deque[tuple[float, np.ndarray]] = deque(maxlen=RECENT)
        """The robot's odometry (run time [s], pose in the run frame) for the live comparison."""
        self.live = {"max_deviation": 0.0, "deviation": math.nan, "compared": 0}
        """Robot vs twin odometry at the twin's time, as the run goes [m]."""
        folders: dict[str, tuple[Path, list[str]]] = {}
        if out is not None:
            folders = {"odometry": (Path(out) / "real" / "odometry", ODOMETRY_COLUMNS),
                       "commands": (Path(out) / "real" / "commands", COMMAND_COLUMNS),
                       "truth": (Path(out) / "real" / "truth", TRUTH_COLUMNS)}  # fmt: skip
        self._streams = _Streams(folders)

    capabilities: frozenset[str] = frozenset({"odometry"})

    def read(self, what: Collection[str] | None = None) -> Readings:
        """The robot's side: its odometry as received, and its ground truth if it offers one."""
        return Readings(t=self.time(), odometry=self.odometry(), truth=self.real_truth())

    # ----------------------------------------------------------------------------------- Robot face
    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Start the run here: the robot's current odometry maps to ``pose``; the twin is reset to it."""
        p = pose.as_array() if isinstance(pose, Pose2D) else np.asarray(pose, dtype=float)
        self._origin = p.copy()
        self._base = self.client.odometry().as_array()
        if self.tracker is not None:
            s = self.tracker.latest()
            self._truth_base = None if s is None else s.pose.copy()
        self.twin.reset(tuple(p))
        self._t0 = self.client.time()
        self.client.restart_cadence()

    def command(self, twist: np.ndarray) -> None:
        """Send ``twist`` [m/s, m/s, rad/s] to the robot and, time-stamped on the robot's clock, to the twin's
        queue (it never waits on the twin)."""
        self.client.command(twist)
        t = self.time()
        self._cmd = np.asarray(twist, dtype=float).copy()
        self.twin.command(t, self._cmd)
        self.commands.append((t, self._cmd.copy()))
        self._drain()
        self._compare_live()

    def advance(self, duration: float) -> None:
        """Let ``duration`` [s] pass on the robot (real time); the twin is told the robot's clock."""
        self.client.advance(duration)
        self.twin.advance_to(self.time())
        self._drain()
        self._compare_live()

    def odometry(self) -> Pose2D:
        """The robot's odometry as received, in the run frame."""
        p = _compose(self._origin, self._base, self.client.odometry().as_array())
        return Pose2D(*p.tolist())

    def time(self) -> float:
        """Robot clock since `reset` in [s]."""
        return self.client.time() - self._t0

    @property
    def start(self) -> float:
        """Client time [s] of the run's time 0 (the last `reset`)."""
        return self._t0

    def stop(self) -> None:
        """Zero to both (never raises)."""
        self.client.stop()
        try:
            self.twin.command(self.time(), np.zeros(3))
        except Exception:
            pass

    def telemetry(self) -> dict[str, float]:
        """The robot's side of a run-log row (odometry as received; truth if offered, else NaN)."""
        o = self.odometry()
        row = {"x_odom": o.x, "y_odom": o.y, "theta_odom": o.theta}
        tr = self.real_truth()
        if tr is not None:
            row.update(x_true=tr.x, y_true=tr.y, theta_true=tr.theta)
        return row

    # ------------------------------------------------------------------------------------- extras
    def real_truth(self) -> Pose2D | None:
        """The robot's ground truth in the run frame, if it offers one."""
        if self.tracker is None:
            return None
        s = self.tracker.latest()
        if s is None:
            return None
        if self._truth_base is None:
            self._truth_base = s.pose.copy()
        return Pose2D(*_compose(self._origin, self._truth_base, s.pose).tolist())

    def finish(self) -> dict[str, int]:
        """Write what is left (the client's closing zeros included, so call it after ``client.close()``),
        let the twin replay up to the robot's clock (it may trail: a slow twin) and close the files."""
        self._drain(final=True)
        try:
            rows = self.twin.finish(self.time())
        except KeyboardInterrupt:  # the robot is already stopped: only the twin's tail is lost
            self.twin.close()
            rows = -1
        finally:
            self._streams.close()
        return {**self._counts, "twin": rows}

    def _compare_live(self) -> None:
        t_tw, pose = self.twin.state()
        recent = self._recent
        while len(recent) > 1 and recent[1][0] <= t_tw:
            recent.popleft()
        if not recent or recent[0][0] > t_tw or (len(recent) == 1 and t_tw - recent[0][0] > 0.1):
            return
        d = float(math.hypot(*(recent[0][1][:2] - pose[:2])))
        live = self.live
        live["deviation"] = d
        live["max_deviation"] = max(live["max_deviation"], d)
        live["compared"] += 1

    def _reflects_since(self, t_send: float) -> float | None:
        """Run time [s] of the oldest command a reading requested at client time ``t_send`` may reflect:
        the last command the robot had acknowledged by then (later ones may not have arrived)."""
        acked = self._acked
        while len(acked) > 1 and acked[1][0] <= t_send:
            acked.popleft()
        if not acked or acked[0][0] > t_send:
            return None
        return acked[0][1] - self._t0

    def _drain(self, final: bool = False) -> None:
        put = self._streams.put
        for c in self.client.drain_commands():
            self._counts["commands"] += 1
            self._counts["failsafe_zeros"] += c.kind == "failsafe"
            if c.ok:
                self.command_rtt.add(c.rtt)
                self._acked.append((c.t_send + c.rtt, c.t_send))
                # it reached the robot somewhere in its round trip (a loaded host or robot: anywhere)
                self.monitor.command(c.t_send - self._t0, c.t_send + c.rtt - self._t0, c.twist)
            self._sent_upto = max(self._sent_upto, c.t_send)
            put("commands", {"t": c.t_send - self._t0, "rtt": c.rtt, "vx_cmd": c.twist[0],
                             "vy_cmd": c.twist[1], "omega_cmd": c.twist[2], "ok": float(c.ok),
                             "failsafe": float(c.kind == "failsafe")})  # fmt: skip
        waiting = self._unjudged
        for s in self.client.drain_samples():
            waiting.append(s)
            self._counts["odometry"] += 1
            self.odometry_rtt.add(s.rtt)
            self.state_age.add(s.age)
            t = s.t_recv - self._t0
            p = _compose(self._origin, self._base, s.pose.as_array())
            self._recent.append((s.t_state - self._t0, p))
            put("odometry", {"t": t, "t_send": s.t_send - self._t0, "rtt": s.rtt, "seq": s.seq,
                             "x_odom": p[0], "y_odom": p[1], "theta_odom": p[2],
                             "vx_odom": s.twist[0], "vy_odom": s.twist[1], "omega_odom": s.twist[2],
                             "x_raw": s.raw.x, "y_raw": s.raw.y, "rot_raw": s.raw.rot,
                             "age": s.age})  # fmt: skip
        # a reading is judged once every command sent before it arrived is known (the client sends one at
        # a time, so a later send time says so): a command still in flight may already drive the robot
        while waiting and (final or waiting[0].t_recv <= self._sent_upto):
            r = waiting.popleft()
            # on the robot's time (a served twin trailing the wall clock says by how much: late, not faulty)
            since = self._reflects_since(r.t_send - r.age)
            self.monitor.update(r.t_recv - r.age - self._t0, None, r.twist, since=since)
        if self.tracker is None:
            return
        truth = self.tracker.drain()
        if self._truth_base is None:
            return
        for ts in truth:
            self._counts["truth"] += 1
            p = _compose(self._origin, self._truth_base, ts.pose)
            put("truth", {"t": ts.t_recv - self._t0, "x_true": p[0], "y_true": p[1], "theta_true": p[2],
                          "sim_time": ts.sim_time, "seq": ts.seq})  # fmt: skip


@dataclass(frozen=True)
class MirrorResult:
    """Outcome of a mirror run.

    Attributes:
        run_dir: The mirror run folder.
        duration: Robot-clock time the run lasted in [s].
        fault: The client's fault record if the link failed (the run ended there), else None.
        interrupted: Ended by Ctrl-C or SIGTERM.
        truth_available: The robot offered ground truth (`twin serve`'s /twin/truth).
        comparison: Twin-vs-real metrics by compared signal (``true``, ``odom``), as dicts.
        odometry_rtt: Round-trip times of the odometry requests [s] (p50, p99, max, n).
        command_rtt: Round-trip times of the omnidrive requests [s].
        counts: Readings and requests recorded (odometry, commands, truth).
        loop_summary: The control stack's own summary (``real/summary.json``).
        recording: The rerun recording written, or None.
        stop_confirmed: The robot acknowledged the closing zero command (False: it never arrived; only
            the robot's watchdog stopped it).
        faults_detected: What the REST-only fault monitor confirmed (`twin.faults.remote.RemoteMonitor`).
        twin_lag: How far the twin's replay trailed the robot's clock [s]: ``max`` during the run and
            ``final`` when the robot stopped (it then replayed the rest); the robot never waited on it.
        live: The live comparison: robot vs twin odometry at the twin's time [m] (``max_deviation``,
            ``deviation`` at the end, ``compared`` instants).
        epoch: ``time.monotonic()`` at client time 0 (the clock of ``fault.time``); the run's time 0 is
            ``start`` [s] later on that clock.
        start: Client time of the run's start in [s].
        closest_call: How near the motion check came to an alarm (largest miss / accepted; > 1 alarms).
        robot_state_age: How old the robot said its odometry's state was [s] (p50, p99, max, n): a served
            twin's physics trailing the wall clock on a busy host (all 0 on a real robot); the checks
            judge each reading at the time it describes, so that lateness is no fault.
    """

    run_dir: Path
    duration: float
    fault: Any
    interrupted: bool
    truth_available: bool
    comparison: dict[str, dict[str, Any]]
    odometry_rtt: dict[str, float]
    command_rtt: dict[str, float]
    counts: dict[str, int]
    loop_summary: dict[str, Any]
    recording: Path | None
    stop_confirmed: bool | None = None
    faults_detected: list[Any] = field(default_factory=list)
    twin_lag: dict[str, float] = field(default_factory=dict)
    live: dict[str, float] = field(default_factory=dict)
    epoch: float = math.nan
    start: float = math.nan
    closest_call: float = 0.0
    robot_state_age: dict[str, float] = field(default_factory=dict)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Any:
    """SIGTERM raises KeyboardInterrupt inside the block (main thread only), so a terminated run ends
    like a Ctrl-C: zero sent, files flushed, summaries written."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt("SIGTERM")

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _interrupts_deferred() -> Any:
    """Ctrl-C and SIGTERM are ignored inside the block (main thread only): the run is already ending."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = {sig: signal.signal(sig, lambda n, f: got.append(n)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def make_twin(cfg: Any, perturbation: Perturbation | None = None) -> Any:
    """The in-process twin of a mirror run: `TwinRobot` on a `Twin` stepping every 10 ms, its wheel loops
    (``cfg``'s gains) updated every 10 ms too, exactly as `twin serve` runs its twin: a command takes
    effect at the next 10 ms step. (``cfg.pid_period`` stays the control stack's command and log cadence.)

    The robot is ``cfg.robot``: its per-wheel parameters, odometry model and floor friction (e.g. from a
    profile); ``perturbation`` acts on top (its floor friction, when set, replaces the config's)."""
    pert = perturbation or Perturbation()
    if pert.floor_friction is None and cfg.robot.floor is not None:
        pert = replace(pert, floor_friction=cfg.robot.floor)
    plant = Twin(cfg.robot.params(), control_period=TWIN_PERIOD, perturbation=pert)
    pid = WheelPID(TWIN_PERIOD, PIDGains(kp=cfg.pid.kp, ki=cfg.pid.ki), limit=plant.wheel_speed_limit)
    return TwinRobot(plant, pid)


@dataclass
class _Drive:
    """What driving the robot with the twin mirroring it left: the link, the mirrored robot, the end."""

    client: RobotinoClient
    mirrored: MirroredRobot
    truth: bool
    """The robot served ground truth (a `TruthTracker` followed it)."""
    fault: Any
    interrupted: bool
    duration: float
    final_lag: float
    counts: dict[str, int]


def _drive(url: str, cfg: Any, run_dir: Path, twin: TwinReplay, *, sid: str, show_progress: bool,
           live: Any) -> _Drive:  # fmt: skip
    """Connect to the robot and run the control stack on it, the twin mirroring; however the run ends,
    the robot is sent zero and the truth tracker and the mirror are stopped (Ctrl-C held off meanwhile)."""
    fault = None
    interrupted = False
    with sigterm_as_interrupt():
        try:
            client = RobotinoClient(url, sid=sid).connect()
        except BaseException:
            twin.close()
            raise
        tracker: TruthTracker | None = None
        try:
            tracker = TruthTracker(client)
            if tracker.probe():
                tracker.start()
            else:
                tracker.stop()
                tracker = None
            mirrored = MirroredRobot(client, twin, run_dir, tracker)
            try:
                on_build = live.mirror(run_dir).on_build if live is not None else None
                run_experiment(cfg, robot=mirrored, out=run_dir / "real", show_progress=show_progress,
                               on_build=on_build)  # fmt: skip
            except RobotFault as e:
                fault = e.fault
            except KeyboardInterrupt:
                interrupted = True
        finally:
            with _interrupts_deferred():  # a second Ctrl-C or SIGTERM must not cut the clean-up short
                client.close()  # the zero, sent and recorded before the files are closed
                if tracker is not None:
                    tracker.stop()
        with _interrupts_deferred():
            duration = mirrored.time()
            mirrored.stop()
            final_lag = twin.lag()
        counts = mirrored.finish()  # waits for a trailing twin: Ctrl-C cuts that short (robot stopped)
        counts["retries"] = client.counts["retries"]
        counts["overdue"] = client.counts["overdue"]
    return _Drive(client, mirrored, tracker is not None, fault, interrupted, duration, final_lag, counts)


def _compare_runs(run_dir: Path, truth: bool, record: bool) -> tuple[dict[str, dict[str, Any]], Any]:
    """Real vs twin on truth (where the robot had it) and odometry, and the rerun recording of both;
    returns (comparison by signal, the recording or None)."""
    comparison: dict[str, dict[str, Any]] = {}
    recording = None
    real_log = RunLog.load(run_dir / "real")
    twin_log = RunLog.load(run_dir / "twin")
    for sig in ("true", "odom") if truth else ("odom",):
        try:
            comparison[sig] = compare_logs(twin_log, real_log, signal=sig)[0].as_dict()
        except ConfigError as e:  # too short a run to compare: say so, keep the data
            comparison[sig] = {"error": str(e)}
    if record and len(real_log) > 1 and len(twin_log) > 1:
        from twin.viz import record_runs

        recording = record_runs(run_dir / "mirror.rrd", {"twin": twin_log, "real": real_log},
                                difference=("real", "twin"))  # fmt: skip
    return comparison, recording


def run_mirror(
    url: str,
    cfg: Any,
    out: str | Path,
    *,
    sid: str = "twin-mirror",
    twin_perturbation: Any = None,
    record: bool = True,
    show_progress: bool = False,
    live: Any = None,
    twin_step_hook: Callable[[], None] | None = None,
) -> MirrorResult:
    """Run the control stack ``cfg`` (a `twin.experiments.ExperimentConfig`, estimator.source = odometry)
    against the robot at
    ``url`` with the twin mirroring it; write the mirror run folder ``out`` (see the module docstring).

    A link fault ends the run early (the client has already stopped the robot); Ctrl-C and SIGTERM too.
    In every case the robot is sent zero (recorded, with whether it was acknowledged), everything recorded
    so far is kept and the outputs are still written. The twin replays the commands in its own process
    (`TwinReplay`; ``twin_step_hook`` is called there after every 10 ms step). ``live``: a
    `twin.viz.live.LiveRun` to stream to (closed by the caller, after this returns: it follows the twin's
    rows to the end).
    """
    run_dir = Path(out)
    run_dir.mkdir(parents=True, exist_ok=True)
    twin = TwinReplay(cfg, twin_perturbation, run_dir, twin_step_hook)
    twin.wait_ready()  # before the robot is touched: the twin's start-up is no lag
    d = _drive(url, cfg, run_dir, twin, sid=sid, show_progress=show_progress, live=live)
    closest_call = d.client.closest_call
    odo_rtt = d.mirrored.odometry_rtt.as_dict()
    cmd_rtt = d.mirrored.command_rtt.as_dict()
    stop_confirmed = d.client.stop_confirmed
    comparison, recording = _compare_runs(run_dir, d.truth, record)
    summary_path = run_dir / "real" / "summary.json"
    loop_summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    result = MirrorResult(
        run_dir=run_dir,
        duration=d.duration,
        fault=d.fault,
        interrupted=d.interrupted,
        truth_available=d.truth,
        comparison=comparison,
        odometry_rtt=odo_rtt,
        command_rtt=cmd_rtt,
        counts=d.counts,
        loop_summary=loop_summary,
        recording=recording,
        stop_confirmed=stop_confirmed,
        faults_detected=list(d.mirrored.monitor.detections),
        twin_lag={"max": twin.max_lag, "final": d.final_lag},
        live=dict(d.mirrored.live),
        epoch=d.client.epoch,
        start=d.mirrored.start,
        closest_call=closest_call,
        robot_state_age=d.mirrored.state_age.as_dict(),
    )
    (run_dir / "mirror.json").write_text(json.dumps(jsonable(mirror_report(result, url)), indent=2) + "\n")
    return result


def mirror_report(result: MirrorResult, url: str) -> dict[str, Any]:
    """What ``mirror.json`` holds (and ``twin mirror --json`` prints)."""
    f = result.fault
    return {
        "robot": url,
        "run_dir": str(result.run_dir),
        "duration": result.duration,
        "fault": None
        if f is None
        else {"kind": f.kind, "time": f.time, "detail": f.detail, "endpoint": f.endpoint},
        "interrupted": result.interrupted,
        "run_start": result.start,
        "closest_call": result.closest_call,
        "stop_confirmed": result.stop_confirmed,
        "faults_detected": [d.as_dict() for d in result.faults_detected],
        "truth_available": result.truth_available,
        "comparison": result.comparison,
        "odometry_rtt": result.odometry_rtt,
        "command_rtt": result.command_rtt,
        "twin_lag": result.twin_lag,
        "robot_state_age": result.robot_state_age,
        "live": result.live,
        "counts": result.counts,
        "mse_real": result.loop_summary.get("mse"),
        "mse_real_odometry": result.loop_summary.get("mse_odometry"),
        "recording": None if result.recording is None else str(result.recording),
        "layout": {
            "real": "the control stack's run on the robot (twin.experiments run folder)",
            "real/odometry": "every odometry reading as received (t = receive time, t_send, rtt, seq, pose)",
            "real/commands": "every omnidrive request (t = send time, rtt, twist, ok)",
            "real/truth": "the robot's ground truth as received, if it offers one",
            "twin": "the twin (own process) every 10 ms under the same commands at their robot-clock times",
        },
    }
