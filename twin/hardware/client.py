"""A client for the Robotino 4 REST API that fails safe, behind the same `twin.robot.Robot` face as the twin.

`RobotinoClient` keeps two background threads, each with its own ``requests.Session``:

- the command loop resends the current twist set point to ``/data/omnidrive`` at `command_rate`
  (20 Hz by default, at least 10 Hz, well inside the robot's 200 ms watchdog) and immediately on every new
  set point;
- the odometry loop polls ``/data/odometry`` at `odometry_rate` and keeps every valid reading
  (`OdometrySample`: send and receive times, round-trip time, seq, pose).

Every response is validated (`twin.hardware.protocol`): shape, finite numbers, seq never decreasing,
seq not frozen for longer than `stale_after`, and the motion plausible (`Plausibility`): the odometry must
have moved as the acknowledged commands say it should (commanded motion through the robot's response,
integrated over the last 0.4 s, against the observed displacement), which catches a frozen pose, and a
stale one (readings replayed late), served with an advancing seq, within 0.5 s. Each reading is placed
at the time it describes (`OdometrySample.t_state`): mid-round-trip, less the age a served twin states
(`protocol.STATE_AGE`) when its physics trails the wall clock, so a late served twin is not implausible.

Link discipline (the robot's API carries no timestamp, so a command that arrives late is applied as if it
were new, and restarts a robot its watchdog stopped): at most one command is in flight; once a command's
answer is overdue (`timeout`) no motion command is sent, only zeros, until one is acknowledged (the link is
back, the set point resumes) or `link_loss` has passed (a fault). An odometry request whose answer is lost
is retried for `link_loss` (0.3 s). On a link lost that long, an HTTP error or an invalid answer the client
records a `Fault` (kind, time, detail), stops commanding motion, sends the fail-safe zero, retried with a
longer timeout until the robot acknowledges it (for `failsafe_retry`), and ends both loops; invalid data
is never applied. After a fault `command` is ignored and `advance` raises `RobotFault`, so a control loop
stops cleanly.

Zero is also sent on `close` (context manager exit, including Ctrl-C and SIGTERM, which the client turns
into a KeyboardInterrupt while connected in the main thread) and at interpreter exit (atexit); every zero
is recorded (`CommandRecord.kind` ``"failsafe"``), and `stop_confirmed` says whether the robot
acknowledged one. A set point is held only while the caller keeps talking to the robot: when neither
`command` nor `advance` was called for `hold` seconds (a stalled control loop), the command loop sends
zero instead.

Memory stays bounded on long runs: the client keeps the last `RING` readings and commands; a consumer
streams them to disk with `drain_samples` / `drain_commands` (what is not drained within `RING` entries is
dropped and counted in `dropped`).

Odometry frame: the first reading is taken as the robot's zero (the API has no reset) and mapped to
`start_pose`; heading is unwrapped into a continuous angle.
"""

from __future__ import annotations

import atexit
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np
import requests

from twin import kinematics
from twin._validate import finite_vector, positive
from twin.errors import ConfigError, TwinError
from twin.hardware import protocol
from twin.hardware.protocol import OdometryReading, PowerReading, ProtocolError
from twin.types import Pose2D, Readings

FAULT_KINDS = (
    "timeout",
    "connection",
    "http_status",
    "malformed",
    "shape",
    "not_finite",
    "seq_regressed",
    "stale",
    "implausible",
    "interrupted",
)
"""What a `Fault` can be: link faults (timeout, connection, http_status), invalid data (malformed,
shape, not_finite, seq_regressed, stale, implausible) and a Ctrl-C or SIGTERM while commanding
(interrupted)."""

RETRY_PAUSE = 0.01
"""Pause before retrying a request whose answer was lost in [s]."""

FAILSAFE_RETRY = 2.0
"""How long the fail-safe zero is retried until acknowledged, by default, in [s]."""

FAILSAFE_TIMEOUT = 1.0
"""Read timeout of a fail-safe zero in [s]: long enough for the answer of a slow link (a zero that arrives
late is harmless), so "not acknowledged" means it did not arrive."""

RING = 6000
"""Readings and commands the client keeps (and holds for draining): 60 s of odometry at 100 Hz."""


@dataclass(frozen=True)
class Plausibility:
    """Motion expected vs observed: the check that catches a frozen or stale pose while seq advances.

    Over the last `window` of readings, the displacement (and turn) the acknowledged commands should have
    produced, each command as the robot can do it (a twist beyond its wheel speed limit scaled down, as it
    does) and taking effect through a first-order response of time constant `response` (the motors'
    ramp and lag), is compared with the observed one. The miss may be up to `ratio` of the expected motion
    plus `tolerance` (`angle_tolerance` for the turn) plus what the readings' timing uncertainty allows
    (the fastest commanded speed times the two round trips): generous enough for wheel slip, an odometry
    off by a few per cent and a loaded host; a pose that stands still while it should move, or jumps back
    to where the robot was seconds ago, misses by far more.

    Attributes:
        window: Length of the judged stretch in [s].
        response: Time constant of the robot's response to a command in [s].
        ratio: Fraction of the expected displacement (and turn) the observed one may miss by.
        tolerance: Displacement miss always accepted in [m].
        angle_tolerance: Turn miss always accepted in [rad].
    """

    window: float = 0.4
    response: float = 0.1
    ratio: float = 0.35
    tolerance: float = 0.02
    angle_tolerance: float = 0.1

    def judge(self, commands: list[tuple[float, np.ndarray]], t0: float, t1: float,
              theta0: float) -> tuple[float, float, float, float, float]:
        """What the commands should have done over [t0, t1] [s]: displacement dx, dy [m] (client frame, from
        heading ``theta0`` [rad]), turn [rad], and the fastest commanded speed [m/s] and rate [rad/s].
        ``commands``: (arrival time [s], twist), oldest first, the first at least 5 `response` before t0
        (the robot is taken at rest then)."""
        dt = 0.01
        a = 1.0 - math.exp(-dt / self.response)
        t = commands[0][0]
        i, n = 0, len(commands)
        vx = vy = w = 0.0
        dx = dy = 0.0
        th = theta0
        vmax = wmax = 0.0
        while t < t1:
            while i + 1 < n and commands[i + 1][0] <= t:
                i += 1
            c = commands[i][1]
            cx, cy, cw = float(c[0]), float(c[1]), float(c[2])
            vx += (cx - vx) * a
            vy += (cy - vy) * a
            w += (cw - w) * a
            if t + dt > t0:
                vmax = max(vmax, math.hypot(cx, cy))
                wmax = max(wmax, abs(cw))
                h = min(t + dt, t1) - max(t, t0)
                cs, sn = math.cos(th), math.sin(th)
                dx += h * (cs * vx - sn * vy)
                dy += h * (sn * vx + cs * vy)
                th += h * w
            t += dt
        return dx, dy, th - theta0, vmax, wmax


@dataclass(frozen=True)
class Fault:
    """What made the client stop commanding motion.

    Attributes:
        kind: One of `FAULT_KINDS`.
        time: Client clock when it was seen in [s] (see `RobotinoClient.time`).
        detail: Human-readable detail (endpoint, status, offending value).
        endpoint: API path of the request that failed ("" if none).
    """

    kind: str
    time: float
    detail: str
    endpoint: str = ""


class RobotFault(TwinError):
    """The link to the robot failed or it sent invalid data; motion commanding has stopped."""

    def __init__(self, fault: Fault) -> None:
        super().__init__(f"robot link fault ({fault.kind}) at t = {fault.time:.3f} s: {fault.detail}")
        self.fault = fault


@dataclass(frozen=True)
class OdometrySample:
    """One valid odometry reading as received.

    Attributes:
        t_send: Client clock when the request was sent in [s].
        t_recv: Client clock when the answer arrived in [s].
        rtt: Round-trip time in [s].
        seq: The robot's sequence number.
        raw: The reading exactly as the robot sent it.
        pose: Pose in the client frame (first reading = `start_pose`, theta continuous) in [m, m, rad].
        twist: The robot's local twist estimate in [m/s, m/s, rad/s].
        age: How long before it answered the robot's state was taken, in [s]: what a served twin says
            (`protocol.STATE_AGE`: its physics fell behind the wall clock), 0 for a real robot.
    """

    t_send: float
    t_recv: float
    rtt: float
    seq: int
    raw: OdometryReading
    pose: Pose2D
    twist: tuple[float, float, float]
    age: float = 0.0

    @property
    def t_state(self) -> float:
        """Client time [s] the reading describes the robot at: mid-round-trip, less its `age`."""
        return 0.5 * (self.t_send + self.t_recv) - self.age


@dataclass(frozen=True)
class CommandRecord:
    """One omnidrive request: client times in [s], the twist sent, whether it was acknowledged (2xx), kind."""

    t_send: float
    rtt: float
    twist: tuple[float, float, float]
    ok: bool
    kind: str = "setpoint"
    """``setpoint`` (the command loop), ``hold`` (a zero sent while a command's answer is overdue) or
    ``failsafe`` (a zero sent on a fault, close or exit)."""


def _floats(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _classify(e: requests.RequestException) -> str:
    if isinstance(e, requests.Timeout):
        return "timeout"
    return "connection"


class RobotinoClient:
    """The real robot (or `twin serve`) behind `twin.robot.Robot`: command / advance / odometry / time / stop.

    Args:
        url: Base URL of the robot, e.g. ``http://192.168.0.1`` (port 80) or ``http://127.0.0.1:8080``.
        sid: Client name sent as ``?sid=`` with every request.
        timeout: Read timeout of each request in [s]; the connect timeout is half of it.
        link_loss: How long a request whose answer is lost (timeout, refused or dropped connection) is
            retried before the link counts as lost, in [s]. The default rides out a scheduling hiccup of
            a loaded host or a Wi-Fi retransmission, and stays above the robot's 200 ms watchdog; the robot
            stops itself once commands are missing that long.
        command_rate: Resend rate of the set point in [Hz], at least 10.
        odometry_rate: Odometry polling rate in [Hz].
        stale_after: Fault when seq has not increased for this long in [s].
        hold: Send zero when neither command nor advance was called for this long in [s].
        start_pose: Pose the first odometry reading is mapped to (x, y [m], theta [rad]).
        plausibility: Motion expected vs observed check (None: off).
        failsafe_retry: How long the fail-safe zero is retried until the robot acknowledges it, in [s].
        handle_sigterm: Turn SIGTERM into KeyboardInterrupt while connected (main thread only, and only if
            SIGTERM has its default action), so a ``with`` block or a control loop stops the robot.
    """

    def __init__(
        self,
        url: str,
        *,
        sid: str = "twin",
        timeout: float = 0.1,
        link_loss: float = 0.3,
        command_rate: float = 20.0,
        odometry_rate: float = 50.0,
        stale_after: float = 0.5,
        hold: float = 0.5,
        start_pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0),
        plausibility: Plausibility | None = Plausibility(),
        handle_sigterm: bool = True,
        failsafe_retry: float = FAILSAFE_RETRY,
    ) -> None:
        if not isinstance(url, str) or not url.startswith(("http://", "https://")):
            raise ConfigError(f"robot URL must start with http:// or https://, got {url!r}")
        self.url = url.rstrip("/")
        self.sid = str(sid)
        self.timeout = positive("timeout", timeout)
        if self.timeout >= protocol.WATCHDOG:
            raise ConfigError(f"timeout must be < the robot's watchdog {protocol.WATCHDOG} s, got {timeout}")
        self.link_loss = float(link_loss)
        if not 0.0 <= self.link_loss <= 2.0:
            raise ConfigError(f"link_loss must be in [0, 2] s, got {link_loss}")
        self.command_rate = positive("command_rate", command_rate)
        if self.command_rate < 10.0:
            raise ConfigError(f"command_rate must be >= 10 Hz (watchdog 200 ms), got {command_rate}")
        self.odometry_rate = positive("odometry_rate", odometry_rate)
        self.stale_after = positive("stale_after", stale_after)
        self.hold = positive("hold", hold)
        self.failsafe_retry = float(failsafe_retry)
        if not 0.0 <= self.failsafe_retry <= 10.0:
            raise ConfigError(f"failsafe_retry must be in [0, 10] s, got {failsafe_retry}")
        sp = start_pose.as_array() if isinstance(start_pose, Pose2D) else start_pose
        self.start_pose = Pose2D(*finite_vector("start_pose", sp, 3).tolist())

        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._done = threading.Event()
        self._setpoint = np.zeros(3)
        self._hold_until = 0.0
        self._faults: list[Fault] = []
        self.plausibility = plausibility
        self.handle_sigterm = bool(handle_sigterm)
        self._samples: deque[OdometrySample] = deque(maxlen=RING)
        self._pending: deque[OdometrySample] = deque(maxlen=RING)
        self._commands: deque[CommandRecord] = deque(maxlen=RING)
        self._pending_cmds: deque[CommandRecord] = deque(maxlen=RING)
        self._dropped = {"samples": 0, "commands": 0}
        self._n_samples = 0
        self._n_commands = 0
        self._retries = 0
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=400)
        """Acknowledged commands (arrival time estimate [s], twist as the robot can do it), oldest first."""
        self._overdue = 0
        self.closest_call = 0.0
        """The largest miss / accepted ratio the motion check has seen (an alarm at > 1)."""
        """Command answers that were overdue (lost or later than `timeout`)."""
        self._stop_confirmed: bool | None = None
        self._previous_sigterm: Any = None
        self._threads: list[threading.Thread] = []
        self._sync = requests.Session()
        self._sync_lock = threading.Lock()
        self._t0 = time.monotonic()
        self._deadline = 0.0
        self._first: OdometryReading | None = None
        self._theta = 0.0
        self._last_rot = 0.0
        self._last_seq = -1
        self._seq_time = 0.0
        self._connected = False
        self._closed = False

    # ----------------------------------------------------------------------------------- lifecycle
    def connect(self) -> RobotinoClient:
        """Take the first odometry reading as zero and start the command and odometry loops.

        Raises RobotFault when the robot does not answer with valid odometry.
        """
        if self._connected:
            return self
        self._t0 = time.monotonic()
        self._deadline = 0.0
        sample = self._poll_odometry(self._sync)
        if sample is None:
            raise RobotFault(self._faults[0])
        self._connected = True
        atexit.register(self.close)
        self._install_sigterm()
        self._threads = [
            threading.Thread(target=self._command_loop, name="robotino-command", daemon=True),
            threading.Thread(target=self._odometry_loop, name="robotino-odometry", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        """Stop the loops and send zero (best effort); safe to call twice."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            self._setpoint = np.zeros(3)
        self._done.set()
        self._wake.set()
        for t in self._threads:  # the command loop sends its fail-safe zero (retried) before it ends
            t.join(timeout=self.failsafe_retry + FAILSAFE_TIMEOUT + 1.0)
        if self._connected:
            self._send_zero(self._sync, retry=self.stop_confirmed is None)
        self._sync.close()
        atexit.unregister(self.close)
        self._restore_sigterm()

    def _install_sigterm(self) -> None:
        if not self.handle_sigterm or threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
            return  # someone (e.g. twin mirror) already handles it

        def _terminate(signum: int, frame: Any) -> None:
            raise KeyboardInterrupt("SIGTERM")

        self._previous_sigterm = signal.signal(signal.SIGTERM, _terminate)

    def _restore_sigterm(self) -> None:
        if self._previous_sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._previous_sigterm)
            self._previous_sigterm = None

    @property
    def stop_confirmed(self) -> bool | None:
        """Whether the robot acknowledged a fail-safe zero (None: none sent yet). False means no zero was
        acknowledged in `failsafe_retry` of tries with a `FAILSAFE_TIMEOUT` each: it never arrived, only the
        robot's own watchdog (200 ms) stops it."""
        with self._lock:
            return self._stop_confirmed

    def __enter__(self) -> RobotinoClient:
        return self.connect()

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self._fault("interrupted", "Ctrl-C or SIGTERM", "")
        self.close()

    # ---------------------------------------------------------------------------------- Robot face
    def command(self, twist: np.ndarray) -> None:
        """Set the twist set point [m/s, m/s, rad/s]; ignored after a fault. Raises ConfigError unless it
        is three finite numbers (nothing is sent then)."""
        t = finite_vector("twist", twist, 3)
        if self.fault is not None:
            return
        with self._lock:
            self._setpoint = t
            self._hold_until = self.time() + self.hold
        self._wake.set()

    def advance(self, duration: float) -> None:
        """Wait in real time until ``duration`` [s] after the previous advance ended (drift-free cadence;
        restarted from now when the caller is more than a period late), while the command loop keeps the
        watchdog fed. Raises RobotFault once a fault was seen."""
        d = finite_vector("duration", [duration], 1)[0]
        if d < 0:
            raise ConfigError(f"duration must be >= 0 s, got {duration}")
        self._check()
        # drift-free while the caller keeps up; a caller more than one period late (or the first call)
        # restarts the cadence from now rather than rushing through a backlog
        nxt = self._deadline + d
        self._deadline = nxt if nxt >= self.time() else self.time() + d
        with self._lock:
            self._hold_until = max(self._hold_until, self._deadline + self.hold)
        while True:
            remaining = self._deadline - self.time()
            if remaining <= 0 or self._done.wait(min(remaining, 0.05)):
                break
            self._check()
        self._check()

    def restart_cadence(self) -> None:
        """Count the next `advance` from now (e.g. at the start of a run)."""
        self._deadline = self.time()

    capabilities: frozenset[str] = frozenset({"odometry"})
    """What `read` reports: the odometry stream. Distances and bumper are on the API too, but each costs
    a round trip, so they are read on demand (`distances`, `bumper`), not in every `read`."""

    def reset(self, pose: Pose2D | tuple[float, float, float]) -> None:
        """Start a run at ``pose`` (x, y [m], θ [rad]): the robot cannot be moved, so the client frame is
        re-based so that the robot's next odometry reading is ``pose``; nothing is sent to the robot."""
        p = Pose2D(*finite_vector("pose", Pose2D.of(pose).as_array(), 3).tolist())
        with self._lock:
            self.start_pose = p
            self._first = None
            self._samples.clear()

    def read(self, what: Collection[str] | None = None) -> Readings:
        """The latest odometry, on the client clock."""
        return Readings(t=self.time(), odometry=self.odometry())

    def odometry(self) -> Pose2D:
        """The latest valid odometry pose in the client frame."""
        with self._lock:
            return self._samples[-1].pose if self._samples else self.start_pose

    def time(self) -> float:
        """Client clock in [s] since `connect` (monotonic)."""
        return time.monotonic() - self._t0

    @property
    def epoch(self) -> float:
        """``time.monotonic()`` at `connect`: client time ``t`` is monotonic time ``epoch + t``."""
        return self._t0

    def stop(self) -> None:
        """Command zero now (best effort; never raises)."""
        with self._lock:
            self._setpoint = np.zeros(3)
        try:
            self._wake.set()
            if self._connected and not self._threads_alive():
                self._send_zero(self._sync)
        except Exception:  # stop() must never raise
            pass

    # ------------------------------------------------------------------------------------- extras
    @property
    def fault(self) -> Fault | None:
        """The first fault seen, or None while the link is healthy."""
        with self._lock:
            return self._faults[0] if self._faults else None

    @property
    def faults(self) -> list[Fault]:
        """Every fault seen, in order."""
        with self._lock:
            return list(self._faults)

    def samples(self) -> list[OdometrySample]:
        """The last `RING` valid odometry readings, in order."""
        with self._lock:
            return list(self._samples)

    def drain_samples(self) -> list[OdometrySample]:
        """The readings received since the previous call (at most `RING`; older ones are dropped)."""
        with self._lock:
            out = list(self._pending)
            self._pending.clear()
        return out

    def commands_sent(self) -> list[CommandRecord]:
        """The last `RING` omnidrive requests, in order, fail-safe zeros included."""
        with self._lock:
            return list(self._commands)

    def drain_commands(self) -> list[CommandRecord]:
        """The omnidrive requests made since the previous call (at most `RING`)."""
        with self._lock:
            out = list(self._pending_cmds)
            self._pending_cmds.clear()
        return out

    @property
    def counts(self) -> dict[str, int]:
        """Readings and commands seen in total, how many were dropped undrained, how many requests were
        retried after a lost answer, and how many command answers were overdue."""
        with self._lock:
            return {"samples": self._n_samples, "commands": self._n_commands,
                    "dropped_samples": self._dropped["samples"],
                    "dropped_commands": self._dropped["commands"],
                    "retries": self._retries, "overdue": self._overdue}  # fmt: skip

    def latest(self) -> OdometrySample | None:
        """The latest valid odometry reading, or None."""
        with self._lock:
            return self._samples[-1] if self._samples else None

    def setpoint(self) -> np.ndarray:
        """The set point the command loop is sending [m/s, m/s, rad/s]."""
        with self._lock:
            return self._setpoint.copy()

    def bumper(self) -> bool:
        """``/data/bumper``: True while pressed. Raises RobotFault on a failed or invalid answer."""
        return self._get_sync(protocol.BUMPER, protocol.parse_bumper)

    def distances(self) -> np.ndarray:
        """``/data/distancesensorarray``: the nine readings (metres on the twin)."""
        return self._get_sync(protocol.DISTANCES, protocol.parse_distances)

    def power(self) -> PowerReading:
        """``/data/powermanagement``: voltage [V], current [A] and the other fields."""
        return self._get_sync(protocol.POWER, protocol.parse_power)

    # ------------------------------------------------------------------------------------ internals
    def _check(self) -> None:
        f = self.fault
        if f is not None:
            raise RobotFault(f)

    def _threads_alive(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def _fault(self, kind: str, detail: str, endpoint: str) -> None:
        with self._lock:
            self._faults.append(Fault(kind, self.time(), detail, endpoint))
            self._setpoint = np.zeros(3)
        self._done.set()
        self._wake.set()

    def _url(self, path: str) -> str:
        return f"{self.url}{path}"

    def _request(
        self, session: requests.Session, method: str, path: str, **kw: Any
    ) -> requests.Response | None:
        """One request, retried on a lost answer (timeout, refused or dropped connection) until
        `link_loss` has passed since the first try; then records the fault (of the first loss: the cause)
        and returns None. The answer's ``sent`` attribute is the client time its attempt was sent [s]."""
        start = time.monotonic()
        first: requests.RequestException | None = None
        while True:
            sent = self.time()
            try:
                r = session.request(
                    method,
                    self._url(path),
                    params={"sid": self.sid},
                    timeout=(self.timeout / 2, self.timeout),
                    **kw,
                )
                r.sent = sent  # type: ignore[attr-defined]
                break
            except requests.RequestException as e:
                first = first or e
                elapsed = time.monotonic() - start
                if elapsed >= self.link_loss or self._done.is_set():
                    more = f" (retried for {elapsed:.3f} s)" if first is not e else ""
                    detail = f"{method} {path}: {type(first).__name__}: {first}{more}"
                    self._fault(_classify(first), detail, path)
                    return None
                with self._lock:
                    self._retries += 1
                # a refused connection fails at once: do not spin on it
                self._done.wait(RETRY_PAUSE)
        if r.status_code >= 300:
            self._fault("http_status", f"{method} {path}: HTTP {r.status_code} {r.text[:120]!r}", path)
            return None
        return r

    def _get_sync(self, path: str, parse: Any) -> Any:
        with self._sync_lock:
            r = self._request(self._sync, "GET", path)
        if r is None:
            self._check()
        try:
            return parse(protocol.loads(r.content, path))
        except ProtocolError as e:
            self._fault(e.kind, f"GET {path}: {e}", path)
            raise RobotFault(self.fault) from None

    def _post_twist(self, session: requests.Session, twist: np.ndarray, kind: str,
                    timeout: float) -> tuple[str, requests.RequestException | None]:
        """One omnidrive request, recorded: ``ok``, ``lost`` (no answer within ``timeout`` [s] or the
        connection failed) or ``refused`` (an HTTP error: a fault is recorded)."""
        body = protocol.encode_twist(twist)
        t_send = self.time()
        try:
            r = session.post(
                self._url(protocol.OMNIDRIVE),
                params={"sid": self.sid},
                data=body,
                headers={"Content-Type": "application/json"},
                timeout=(min(timeout, self.timeout) / 2, timeout),
            )
        except requests.RequestException as e:
            self._record_command(CommandRecord(t_send, self.time() - t_send, _floats(twist), False, kind))
            return "lost", e
        rtt = self.time() - t_send
        ok = r.status_code < 300
        self._record_command(CommandRecord(t_send, rtt, _floats(twist), ok, kind))
        if not ok:
            if kind != "failsafe":
                detail = f"POST {protocol.OMNIDRIVE}: HTTP {r.status_code} {r.text[:120]!r}"
                self._fault("http_status", detail, protocol.OMNIDRIVE)
            return "refused", None
        # what the robot can do of it (it scales a twist beyond its wheel speed limit down), from when it
        # arrived (half the round trip: the best estimate the client has)
        possible, _ = protocol.limit_twist(np.asarray(twist, dtype=float))
        with self._lock:
            self._sent.append((t_send + 0.5 * rtt, possible))
        return "ok", None

    def _record_command(self, rec: CommandRecord) -> None:
        with self._lock:
            if len(self._pending_cmds) == self._pending_cmds.maxlen:
                self._dropped["commands"] += 1
            self._commands.append(rec)
            self._pending_cmds.append(rec)
            self._n_commands += 1
            if rec.kind == "failsafe" and (rec.ok or self._stop_confirmed is not True):
                self._stop_confirmed = rec.ok

    def _send_zero(self, session: requests.Session, retry: bool = True) -> None:
        """The fail-safe zero, retried until acknowledged (for `failsafe_retry` unless ``retry`` is False);
        never raises."""
        start = time.monotonic()
        while True:
            try:
                status, _ = self._post_twist(session, np.zeros(3), "failsafe", FAILSAFE_TIMEOUT)
            except Exception:  # the fail-safe path must never raise
                status = "lost"
            if status == "ok" or not retry or time.monotonic() - start >= self.failsafe_retry:
                return
            time.sleep(RETRY_PAUSE * 5)  # a refused connection fails at once: do not spin on it

    def _ride_out(self, session: requests.Session, first: requests.RequestException) -> bool:
        """A command's answer is overdue: it may still be in flight, so send no motion, only zeros, until
        one is acknowledged (True: the link is back) or `link_loss` has passed (a fault, False)."""
        start = time.monotonic()
        with self._lock:
            self._overdue += 1
        while True:
            elapsed = time.monotonic() - start
            if self._done.is_set():
                return False
            if elapsed >= self.link_loss:
                detail = (f"POST {protocol.OMNIDRIVE}: {type(first).__name__}: {first} (answer overdue; "
                          f"only zeros sent since, none acknowledged for {elapsed:.3f} s)")  # fmt: skip
                self._fault(_classify(first), detail, protocol.OMNIDRIVE)
                return False
            self._done.wait(RETRY_PAUSE)
            with self._lock:
                self._retries += 1
            status, _ = self._post_twist(session, np.zeros(3), "hold", self.timeout)
            if status == "ok":
                return True
            if status == "refused":
                return False

    def _command_loop(self) -> None:
        session = requests.Session()
        period = 1.0 / self.command_rate
        next_t = self.time()
        try:
            while not self._done.is_set():
                self._wake.clear()  # before reading: a set point arriving during the send wakes us again
                with self._lock:
                    sp = self._setpoint.copy()
                    expired = self.time() > self._hold_until
                if expired:
                    sp = np.zeros(3)
                status, lost = self._post_twist(session, sp, "setpoint", self.timeout)
                if status == "refused" or (lost is not None and not self._ride_out(session, lost)):
                    break
                # at the rate whatever the round trip took (a late send restarts the cadence); a new set
                # point goes out at once and the cadence counts from it
                next_t = max(next_t + period, self.time())
                if self._wake.wait(next_t - self.time()):
                    next_t = self.time()
            # a fault or close: stop the robot before leaving
            self._send_zero(session)
        finally:
            session.close()

    def _odometry_loop(self) -> None:
        session = requests.Session()
        period = 1.0 / self.odometry_rate
        next_t = self.time()
        try:
            while not self._done.is_set():
                if self._poll_odometry(session) is None:
                    break
                next_t += period
                wait = next_t - self.time()
                if wait < 0:
                    next_t = self.time()
                elif self._done.wait(wait):
                    break
        finally:
            session.close()

    def _poll_odometry(self, session: requests.Session) -> OdometrySample | None:
        r = self._request(session, "GET", protocol.ODOMETRY)
        t_recv = self.time()
        if r is None:
            return None
        t_send = r.sent  # of the attempt that was answered: the reading was taken after it
        try:
            reading = protocol.parse_odometry(protocol.loads(r.content, protocol.ODOMETRY))
            age = protocol.parse_state_age(r.headers.get(protocol.STATE_AGE))
        except ProtocolError as e:
            self._fault(e.kind, f"GET {protocol.ODOMETRY}: {e}", protocol.ODOMETRY)
            return None
        if reading.seq < self._last_seq:
            self._fault(
                "seq_regressed",
                f"odometry seq went back from {self._last_seq} to {reading.seq}",
                protocol.ODOMETRY,
            )
            return None
        if reading.seq > self._last_seq:
            self._seq_time = t_recv
        elif t_recv - self._seq_time > self.stale_after:
            self._fault(
                "stale",
                f"odometry seq frozen at {reading.seq} for {t_recv - self._seq_time:.3f} s "
                f"(limit {self.stale_after} s)",
                protocol.ODOMETRY,
            )
            return None
        self._last_seq = reading.seq
        sample = OdometrySample(
            t_send,
            t_recv,
            t_recv - t_send,
            reading.seq,
            reading,
            self._to_frame(reading),
            (reading.vx, reading.vy, reading.omega),
            age,
        )
        with self._lock:
            if len(self._pending) == self._pending.maxlen:
                self._dropped["samples"] += 1
            self._samples.append(sample)
            self._pending.append(sample)
            self._n_samples += 1
        if self.plausibility is not None and not self._plausible(sample):
            return None
        return sample

    def _plausible(self, sample: OdometrySample) -> bool:
        """`Plausibility` over the window ending at this reading; records an ``implausible`` fault."""
        p = self.plausibility
        assert p is not None
        # judged on the robot's time: a served twin whose physics trails the wall clock (a busy host) says
        # how old its state is, and is late, not implausible
        t1 = sample.t_state
        first: OdometrySample | None = None
        with self._lock:
            for s in reversed(self._samples):
                if s.t_state < t1 - p.window:
                    break
                first = s
            sent = list(self._sent)
        if first is None or first is sample:
            return True
        t0 = first.t_state
        start = t0 - 5.0 * p.response
        k = next((j for j in range(len(sent) - 1, -1, -1) if sent[j][0] <= start), None)
        if t1 - t0 < 0.8 * p.window or k is None:
            return True  # too short a stretch, or not all of it under known commands
        dx, dy, turn, vmax, wmax = p.judge(sent[k:], t0, t1, first.pose.theta)
        ox, oy = sample.pose.x - first.pose.x, sample.pose.y - first.pose.y
        oturn = sample.pose.theta - first.pose.theta
        slack = first.rtt + sample.rtt
        miss = math.hypot(ox - dx, oy - dy)
        allowed = p.tolerance + p.ratio * math.hypot(dx, dy) + vmax * slack
        tmiss, tallowed = abs(oturn - turn), p.angle_tolerance + p.ratio * abs(turn) + wmax * slack
        self.closest_call = max(self.closest_call, miss / allowed, tmiss / tallowed)
        if miss <= allowed and tmiss <= tallowed:
            return True
        self._fault(
            "implausible",
            f"over {t1 - t0:.2f} s the commands should have moved the robot {math.hypot(dx, dy):.3f} m and "
            f"turned it {turn:.3f} rad; its odometry moved {math.hypot(ox, oy):.3f} m and turned {oturn:.3f} "
            f"rad (off by {miss:.3f} m, {tmiss:.3f} rad; accepted {allowed:.3f} m, {tallowed:.3f} rad): "
            f"frozen or stale pose with seq advancing to {sample.seq}",
            protocol.ODOMETRY,
        )
        return False

    def _to_frame(self, r: OdometryReading) -> Pose2D:
        if self._first is None:
            self._first = r
            self._theta = 0.0
            self._last_rot = r.rot
        else:
            self._theta += float(kinematics.wrap_angle(r.rot - self._last_rot))
            self._last_rot = r.rot
        f = self._first
        c0, s0 = math.cos(f.rot), math.sin(f.rot)
        dx, dy = r.x - f.x, r.y - f.y
        lx, ly = c0 * dx + s0 * dy, -s0 * dx + c0 * dy
        sp = self.start_pose
        c, s = math.cos(sp.theta), math.sin(sp.theta)
        return Pose2D(sp.x + c * lx - s * ly, sp.y + s * lx + c * ly, sp.theta + self._theta)
