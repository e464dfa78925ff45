"""The twin on the network: a real HTTP server that serves the Robotino 4 REST API from a live twin.

`TwinServer` runs a `twin.sim.Twin` in real time in a physics thread (one control period per step, paced
by the wall clock) and answers the robot's endpoints (`twin.hardware.protocol`) from a stdlib
``ThreadingHTTPServer``, so any client written for the robot (curl, MATLAB, ROS 2 REST nodes, our own
`twin.hardware.client.RobotinoClient`) drives the twin unchanged.

What it does like the robot:
- ``?sid=`` (any query string) is accepted and ignored.
- ``POST`` and ``PUT /data/omnidrive``: the JSON array ``[vx, vy, omega]`` is read from the body whatever the
  content type (JSON body or raw data). The set point is limited as described in
  `twin.hardware.protocol.limit_twist` (the whole twist is scaled so no wheel exceeds its speed limit), then
  turned into wheel speeds by J at the twin's roller envelope radius.
- Watchdog: when no command arrived for more than 200 ms, the set point drops to zero.
- ``GET /data/odometry``: the twin's robot-style odometry (encoders, nominal r), ``rot`` wrapped to (-π, π],
  ``seq`` = physics step count (a new reading every control period).
- ``/data/bumper``, ``/data/distancesensorarray`` (metres), ``/data/powermanagement`` (simulated: fixed,
  plausible values, with ``"simulated": true``).

Twin-only extras: ``GET /twin/truth`` (ground-truth pose, as a lab's motion capture would give) and
``GET /twin/status`` (sim time, wall time, real-time lag). Bad requests get a 4xx with a JSON
``{"error": ...}`` message; the physics thread is not affected.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from twin import kinematics
from twin.errors import ConfigError
from twin.hardware import protocol
from twin.hardware.protocol import ProtocolError
from twin.params import ROBOTINO4, RobotParams
from twin.sim import Perturbation, Pose2D, Twin

MAX_BODY = 4096
"""Largest request body accepted in [bytes]; an omnidrive command is a few dozen."""

HISTORY = 2000
"""Published states kept for `TwinServer.history` (20 s at the default 10 ms period)."""

RESYNC_LAG = 1.0
"""When the physics falls this far behind the wall clock in [s] (process suspended), it stops catching up
and restarts its clock; the event is counted in `RealTimeStats.resyncs`."""

SIMULATED_POWER = {
    "voltage": 24.1,
    "current": 1.2,
    "ext_power": False,
    "num_chargers": 0,
    "battery_low": False,
    "battery_low_shutdown": False,
    "simulated": True,
}
"""What ``/data/powermanagement`` answers: fixed values of a charged 24 V battery, marked as simulated."""


@dataclass(frozen=True)
class ServedState:
    """The twin after one physics step, as the endpoints serve it.

    Attributes:
        seq: Physics step count since start (the odometry's seq).
        sim_time: Simulated time in [s].
        wall_time: ``time.perf_counter()`` when this state was published, in [s].
        due_time: ``time.perf_counter()`` at which this state was due in real time (the end of the step;
            ``wall_time - due_time`` is the lag), in [s].
        odometry: Robot-style odometry ``[x, y, rot, vx, vy, omega]`` (rot wrapped) in
            [m, m, rad, m/s, m/s, rad/s].
        truth: Ground-truth pose ``[x, y, theta]`` (theta continuous) in [m, m, rad].
        twist: Ground-truth local twist in [m/s, m/s, rad/s].
        command: The (limited) twist set point applied during the step, zero after the watchdog fired.
        bumper: Bumper pressed.
        distances: The nine distance sensors in [m].
    """

    seq: int
    sim_time: float
    wall_time: float
    due_time: float
    odometry: tuple[float, ...]
    truth: tuple[float, float, float]
    twist: tuple[float, float, float]
    command: tuple[float, float, float]
    bumper: bool
    distances: tuple[float, ...]


@dataclass(frozen=True)
class RealTimeStats:
    """How well the physics thread keeps real time.

    Attributes:
        steps: Physics steps taken.
        sim_time: Simulated time in [s].
        wall_time: Wall time since the physics started in [s].
        state_wall_time: Wall time since start when the latest state (the one at ``sim_time``) was
            published in [s]; ``sim_time - state_wall_time`` is minus its lag, free of sampling jitter.
        lag: Current lag of the published state behind its wall-clock due time in [s].
        max_lag: Largest lag seen in [s].
        mean_lag: Mean lag over all steps in [s].
        late_steps: Steps published more than one control period after their due time.
        resyncs: Times the clock was restarted after falling more than `RESYNC_LAG` behind.
        step_time_mean: Mean compute time of one step in [s].
        requests: HTTP requests answered.
        bad_requests: Requests answered with a 4xx.
        commands: Omnidrive commands accepted.
        limited_commands: Commands that had to be scaled down to the wheel speed limit.
        watchdog_stops: Times the watchdog set the set point to zero.
    """

    steps: int
    sim_time: float
    wall_time: float
    state_wall_time: float
    lag: float
    max_lag: float
    mean_lag: float
    late_steps: int
    resyncs: int
    step_time_mean: float
    requests: int
    bad_requests: int
    commands: int
    limited_commands: int
    watchdog_stops: int


class _DirectDrive:
    """Fallback drive when `twin.plants.TwinRobot` is unavailable: wheel set points J twist / r, no PID."""

    def __init__(self, twin: Twin) -> None:
        self.plant = twin
        self._twist = np.zeros(3)

    def command(self, twist: np.ndarray) -> None:
        self._twist = np.asarray(twist, dtype=float)

    def advance(self, duration: float) -> None:
        self.plant.step_twist(self._twist)


def make_drive(twin: Twin) -> Any:
    """What turns twists into wheel set points on the served twin: a `twin.plants.TwinRobot` (J + the
    wheel-speed PID every control period, the same face the control stack drives in simulation), else J
    alone."""
    try:
        from twin.control.pid import WheelPID
        from twin.plants import TwinRobot
    except ImportError:
        return _DirectDrive(twin)
    # the wheel loops run every physics period, like a robot's fast embedded motor controller: a command
    # takes effect at the next 10 ms step, not at a slower PID tick of unknown phase
    return TwinRobot(twin, WheelPID(twin.control_period, limit=twin.wheel_speed_limit))


class _Http(ThreadingHTTPServer):
    """ThreadingHTTPServer that can close its keep-alive connections, so `stop` really stops serving."""

    daemon_threads = True

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._conns: set[socket.socket] = set()
        self._conns_lock = threading.Lock()

    def process_request(self, request: Any, client_address: Any) -> None:
        with self._conns_lock:
            self._conns.add(request)
        super().process_request(request, client_address)

    def shutdown_request(self, request: Any) -> None:
        with self._conns_lock:
            self._conns.discard(request)
        super().shutdown_request(request)

    def close_connections(self) -> None:
        with self._conns_lock:
            conns = list(self._conns)
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class _HttpError(Exception):
    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.headers = headers or {}


class TwinServer:
    """A twin served over HTTP in real time. Use as a context manager, or `start` / `stop`.

    Args:
        host: Address to bind; loopback by default.
        port: TCP port; 0 picks a free one (see `url`).
        params: Robot parameters of the served twin.
        perturbation: Departures from the nominal robot, so the served twin can play a "different" robot.
        control_period: Physics step between command updates in [s] (an integer multiple of 2 ms).
        start_pose: Initial pose of the served twin (x, y [m], theta [rad]).
        watchdog: Set point drops to zero after this long without a command in [s].
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        params: RobotParams = ROBOTINO4,
        perturbation: Perturbation | None = None,
        control_period: float = 0.01,
        start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        watchdog: float = protocol.WATCHDOG,
    ) -> None:
        if not 0 <= int(port) <= 65535:
            raise ConfigError(f"port must be in [0, 65535], got {port}")
        self.params = params
        self.twin = Twin(params, control_period=control_period, perturbation=perturbation)
        self.twin.reset(start_pose)
        self.drive = make_drive(self.twin)
        self.perturbation = self.twin.perturbation
        self.dt = self.twin.control_period
        self.watchdog = float(watchdog)
        self._lock = threading.Lock()
        self._setpoint = np.zeros(3)
        self._last_command = -math.inf
        self._stop = threading.Event()
        self._counts = {"requests": 0, "bad_requests": 0, "commands": 0, "limited_commands": 0}
        self._lag = {"lag": 0.0, "max": 0.0, "sum": 0.0, "late": 0, "resyncs": 0, "compute": 0.0}
        self._watchdog_stops = 0
        self._seq = 0
        self._truth_theta = self.twin.pose().theta
        self._t0 = time.perf_counter()
        self._state = self._snapshot(np.zeros(3), self._t0)
        self._history: deque[ServedState] = deque(maxlen=HISTORY)
        try:
            self._http = _Http((host, int(port)), _make_handler(self))
        except OSError as e:
            raise ConfigError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------------------------ lifecycle
    @property
    def url(self) -> str:
        """``http://host:port`` the server listens on."""
        host, port = self._http.server_address[:2]
        return f"http://{host}:{port}"

    def start(self) -> TwinServer:
        """Start the physics thread and the HTTP server thread."""
        if self._threads:
            return self
        self._t0 = time.perf_counter()
        self._state = self._snapshot(np.zeros(3), self._t0)
        self._history.append(self._state)
        physics = threading.Thread(target=self._physics, name="twin-physics", daemon=True)
        http = threading.Thread(
            target=self._http.serve_forever, kwargs={"poll_interval": 0.05}, name="twin-http", daemon=True
        )
        self._threads = [physics, http]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        """Stop serving and the physics; safe to call twice."""
        self._stop.set()
        if self._threads:
            self._http.shutdown()
        self._http.server_close()
        self._http.close_connections()
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> TwinServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -------------------------------------------------------------------------------------- state
    def state(self) -> ServedState:
        """The latest published state of the served twin."""
        return self._state

    @property
    def last_command_time(self) -> float:
        """``time.perf_counter()`` when the last valid omnidrive command arrived, in [s] (-inf if none)."""
        with self._lock:
            return self._last_command

    def history(self) -> list[ServedState]:
        """The last `HISTORY` published states, oldest first."""
        return list(self._history)

    def stats(self) -> RealTimeStats:
        """Real-time keeping and request counters so far."""
        s = self._state
        lag = self._lag
        n = max(s.seq, 1)
        with self._lock:
            counts = dict(self._counts)
        return RealTimeStats(
            steps=s.seq,
            sim_time=s.sim_time,
            wall_time=time.perf_counter() - self._t0,
            state_wall_time=s.wall_time - self._t0,
            lag=lag["lag"],
            max_lag=lag["max"],
            mean_lag=lag["sum"] / n,
            late_steps=lag["late"],
            resyncs=lag["resyncs"],
            step_time_mean=lag["compute"] / n,
            watchdog_stops=self._watchdog_stops,
            **counts,
        )

    def set_twist(self, twist: np.ndarray) -> tuple[np.ndarray, float]:
        """Take a new set point (limited to the wheel speed limit) and feed the watchdog."""
        limited, scale = protocol.limit_twist(twist, self.params)
        with self._lock:
            self._setpoint = limited
            self._last_command = time.perf_counter()
            self._counts["commands"] += 1
            if scale < 1.0:
                self._counts["limited_commands"] += 1
        return limited, scale

    def _count(self, key: str) -> None:
        with self._lock:
            self._counts[key] += 1

    # ------------------------------------------------------------------------------------ physics
    def _snapshot(self, command: np.ndarray, wall: float, due: float | None = None) -> ServedState:
        tw = self.twin
        odo = tw.odometry()
        ot = tw.odometry_twist()
        p = tw.pose()
        return ServedState(
            seq=self._seq,
            sim_time=tw.time,
            wall_time=wall,
            due_time=wall if due is None else due,
            odometry=(odo.x, odo.y, float(kinematics.wrap_angle(odo.theta)), *map(float, ot)),
            truth=(p.x, p.y, float(self._truth_theta)),
            twist=tuple(float(v) for v in tw.twist()),
            command=tuple(float(v) for v in command),
            bumper=tw.bumper(),
            distances=tuple(float(v) for v in tw.distances()),
        )

    def _physics(self) -> None:
        dt = self.dt
        t0 = self._t0
        k = 0
        stopped = True
        while not self._stop.is_set():
            due = t0 + (k + 1) * dt
            wait = due - time.perf_counter()
            if wait > 0:
                self._stop.wait(wait)
                if self._stop.is_set():
                    break
            now = time.perf_counter()
            with self._lock:
                cmd = self._setpoint.copy()
                # judged at the due time: the stop comes within (watchdog, watchdog + dt] of the last command
                fresh = due - self._last_command <= self.watchdog
            if not fresh:
                if not stopped and np.any(cmd != 0.0):
                    self._watchdog_stops += 1
                cmd = np.zeros(3)
                with self._lock:
                    self._setpoint = np.zeros(3)
            stopped = not fresh
            prev = self.twin.pose().theta
            self.drive.command(cmd)
            self.drive.advance(self.dt)
            self._truth_theta += float(kinematics.wrap_angle(self.twin.pose().theta - prev))
            self._seq += 1
            k += 1
            done = time.perf_counter()
            self._state = self._snapshot(cmd, done, due)
            self._history.append(self._state)
            lag = done - due
            self._lag["lag"] = lag
            self._lag["max"] = max(self._lag["max"], lag)
            self._lag["sum"] += lag
            self._lag["compute"] += done - now
            if lag > dt:
                self._lag["late"] += 1
            if lag > RESYNC_LAG:
                self._lag["resyncs"] += 1
                t0 = done - k * dt
                self._t0 = t0

    # ------------------------------------------------------------------------------------ answers
    def answer(self, method: str, path: str, body: bytes) -> tuple[int, Any]:
        """Status and JSON payload for one request; raises `_HttpError` for a bad request."""
        route = urlsplit(path).path.rstrip("/") or "/"
        gets = {
            protocol.ODOMETRY: self._odometry,
            protocol.BUMPER: lambda: {"value": self._state.bumper},
            protocol.DISTANCES: lambda: list(self._state.distances),
            protocol.POWER: lambda: dict(SIMULATED_POWER),
            protocol.TRUTH: self._truth,
            protocol.STATUS: lambda: asdict(self.stats()),
        }
        if route == protocol.OMNIDRIVE:
            if method not in ("POST", "PUT"):
                raise _HttpError(405, f"{route} accepts POST or PUT, not {method}", {"Allow": "POST, PUT"})
            try:
                twist = protocol.parse_twist(body)
            except ProtocolError as e:
                raise _HttpError(
                    400, f"{e}; expected a JSON array [vx, vy, omega] of finite numbers"
                ) from None
            limited, scale = self.set_twist(twist)
            return 200, {"applied": limited.tolist(), "scale": scale}
        if route in gets:
            if method != "GET":
                raise _HttpError(405, f"{route} accepts GET, not {method}", {"Allow": "GET"})
            return 200, gets[route]()
        known = ", ".join([protocol.OMNIDRIVE, *gets])
        raise _HttpError(404, f"unknown path {route!r}; this twin serves {known}")

    def _odometry(self) -> list[float]:
        s = self._state
        return [*s.odometry, s.seq]

    def _truth(self) -> dict[str, Any]:
        s = self._state
        return {"pose": list(s.truth), "twist": list(s.twist), "time": s.sim_time, "seq": s.seq}

    def truth_pose(self) -> Pose2D:
        """Ground-truth pose of the served twin (theta continuous)."""
        return Pose2D(*self._state.truth)


def _make_handler(server: TwinServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive, so a client's Session reuses its connection
        server_version = "twin-restapid/0.1"
        disable_nagle_algorithm = True  # headers and body go out in two writes; Nagle would hold the second

        def _reply(self, status: int, payload: Any, headers: dict[str, str] | None = None) -> None:
            data = json.dumps(payload).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data)

        def _handle(self) -> None:
            server._count("requests")
            try:
                body = b""
                if self.command in ("POST", "PUT"):
                    length = self.headers.get("Content-Length")
                    try:
                        n = int(length) if length is not None else 0
                    except ValueError:
                        raise _HttpError(400, f"Content-Length must be an integer, got {length!r}") from None
                    if n < 0 or n > MAX_BODY:
                        # the body stays unread, so this connection cannot be reused
                        self.close_connection = True
                        raise _HttpError(413, f"body of {n} bytes; at most {MAX_BODY} accepted")
                    body = self.rfile.read(n)
                status, payload = server.answer(self.command, self.path, body)
                self._reply(status, payload)
            except _HttpError as e:
                server._count("bad_requests")
                self._reply(e.status, {"error": str(e)}, e.headers)

        do_GET = _handle
        do_POST = _handle
        do_PUT = _handle
        do_DELETE = _handle
        do_PATCH = _handle
        do_OPTIONS = _handle

        def send_error(self, code: int, message: str | None = None, explain: str | None = None) -> None:
            # errors raised by http.server itself (bad request line, unknown method, oversized headers):
            # answer them in JSON like ours, and an unsupported method as 405, not 501
            server._count("requests")
            server._count("bad_requests")
            if code == 501:
                code, message = 405, f"method {self.command!r} is not supported; use GET, POST or PUT"
            self.close_connection = True
            try:
                self._reply(code, {"error": message or explain or "bad request"}, {"Connection": "close"})
            except OSError:
                pass

        def log_message(self, format: str, *args: Any) -> None:
            pass

    return Handler
