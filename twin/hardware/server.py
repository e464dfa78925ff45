"""The twin on the network: a real HTTP server that serves the Robotino 4 REST API from a live twin.

`TwinServer` runs a `twin.robot.sim.Twin` in real time in a physics thread (one control period per step, paced
by the wall clock) and answers every route of the robot's REST API (`ROUTES`; formats in
`twin.hardware.routes`) so any client written for the robot (curl, MATLAB, ROS 2 REST nodes, our own
`twin.hardware.client.RobotinoClient`) drives the twin unchanged.

Real time whatever the clients do: all HTTP is served by one asyncio thread (no thread per connection,
so the physics thread competes for the interpreter with one other thread, not hundreds), the interpreter
switch interval is lowered to `SWITCH_INTERVAL` while a server runs, and every connection is bounded:
an idle keep-alive connection is closed after `IDLE_TIMEOUT`; a request must arrive whole (request
line, headers, body) within `REQUEST_TIMEOUT` of its first byte (else 408 and closed), so a client that
trickles its headers holds a connection at most that long; at most `MAX_CONNECTIONS` are open: when a new
one comes and all are taken, the one that has waited longest for its own client (idle, or its request
still incomplete) is closed to make room (counted in ``evicted_connections``), so slow clients cannot
lock out others; only when every connection is being answered is the new one refused (503). Headers and
bodies are size-limited, and a request with more than one or a malformed Content-Length is refused
(400, closed: RFC 9112 §6.3, its body's end would be ambiguous). Every request gets an answer with a
JSON body, 500 included.

What it does like the robot:
- ``?sid=`` (any query string) is accepted and ignored; OPTIONS answers ``Allow: DELETE, GET, POST, PUT``
  on every route, HEAD answers as GET without a body.
- ``POST`` and ``PUT /data/omnidrive``: ``[vx, vy, omega]`` is read from the body whatever the content
  type. The set point is limited as `twin.hardware.protocol.limit_twist` says (scaled so no wheel exceeds
  its limit), then turned into wheel speeds by J at the twin's roller envelope radius.
- Watchdog: when no command arrived for more than 200 ms, the set point drops to zero. A command counts
  from the moment its first byte arrived: one whose body took longer than the watchdog is never applied
  (408), nor one whose body is shorter than its Content-Length.
- ``GET /data/odometry``: the twin's robot-style odometry (encoders, nominal r), ``rot`` wrapped to (-π, π],
  ``seq`` = physics step count. ``PUT|POST /data/odometry [x, y, rot]`` sets it (the API2 ``Odometry::set``).
- ``/data/scan0``: 200 with an empty body, as a robot without a laser answers, unless a scan provider
  is given. ``/cam0``: a JPEG of the served world from the robot's camera (`twin.robot.camera`), 503 with a
  JSON
  message saying what to install when no OpenGL backend works (``MUJOCO_GL=egl`` and Mesa's EGL), 500 with
  the cause when rendering fails for another reason.

Twin-only routes (`TWIN_ROUTES`): ground truth, status, reset to a pose, pause / step, a time factor,
inputs, and faults at run time (built in: ``freeze_odometry``, ``stale_odometry`` (the odometry of ``age``
seconds ago served with the current seq), ``ignore_commands``; others through a ``fault_hook``).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import copy
import json
import math
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np

from twin import kinematics
from twin.energy import electrical_power
from twin.errors import ConfigError
from twin.hardware import protocol, routes
from twin.hardware.protocol import ProtocolError
from twin.params import ROBOTINO4, RobotParams
from twin.robot import camera as _camera
from twin.robot.sim import Perturbation, Twin
from twin.types import Pose2D

MAX_BODY = 4096
"""Largest request body accepted in [bytes]; an omnidrive command is a few dozen."""
MAX_HEADER_LINE = 8192
"""Longest request or header line in [bytes]."""
MAX_HEADERS = 64
"""Most header lines in one request."""
MAX_CONNECTIONS = 256
"""Connections open at once; a new one then closes the connection waiting longest for its client, or is
answered 503 if every one is being answered."""
BACKLOG = 1024
"""Listen backlog: connections the kernel queues before the server accepts them."""
IDLE_TIMEOUT = 10.0
"""A keep-alive connection with no new request for this long is closed, in [s]."""
REQUEST_TIMEOUT = 1.0
"""A request (its first byte to the last body byte: request line, headers, body) must arrive within this,
in [s]; else 408 and the connection is closed."""
WRITE_TIMEOUT = 2.0
"""A client that does not read its answer within this is disconnected, in [s]."""
SWITCH_INTERVAL = 0.0005
"""Interpreter thread switch interval while a server runs, in [s] (CPython's default is 5 ms): the
physics thread waits at most this long for the interpreter when the HTTP thread is busy."""
LAG_WINDOW = 500
"""Steps over which `RealTimeStats.lag_p99` and ``recent_max_lag`` are taken (5 s at 10 ms)."""
HISTORY = 2000
"""Published states kept for `TwinServer.history` (20 s at the default 10 ms period)."""
RESYNC_LAG = 1.0
"""When the physics falls this far behind the wall clock in [s] (process suspended), it stops catching up
and restarts its clock; the event is counted in `RealTimeStats.resyncs`."""
TIME_FACTOR_RANGE = (0.05, 20.0)
"""Simulated seconds per wall second accepted by ``/twin/timefactor``."""
MAX_STEPS = 6000
"""Most physics steps one ``/twin/step`` call takes (60 s at 10 ms)."""
MAX_FAULT_DURATION = 3600.0
"""Longest built-in fault in [s]."""
ALLOW = "DELETE, GET, POST, PUT"
"""What the robot's OPTIONS answer allows, on every route."""
CAMERA_SIZE = _camera.SIZE
"""``/cam0`` image width and height in [px] (`twin.robot.camera.SIZE`; the pose and field of view are the
robot's
`RobotParams.camera_position`, ``camera_pitch_deg``, ``camera_fovy_deg``)."""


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
            [m, m, rad, m/s, m/s, rad/s], in the frame set by ``PUT /data/odometry``.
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
    """How well the physics thread keeps real time, and what the HTTP side saw.

    Attributes:
        steps: Physics steps taken.
        sim_time: Simulated time in [s].
        wall_time: Wall time since the physics started in [s].
        state_wall_time: Wall time since start when the latest state was published in [s].
        lag: Current lag of the published state behind its wall-clock due time in [s].
        max_lag: Largest lag seen in [s].
        mean_lag: Mean lag over all paced steps in [s].
        lag_p99: 99th percentile of the lag over the last `LAG_WINDOW` steps in [s].
        recent_max_lag: Largest lag over the last `LAG_WINDOW` steps in [s].
        late_steps: Steps published more than one control period after their due time.
        resyncs: Times the clock was restarted after falling more than `RESYNC_LAG` behind.
        step_time_mean: Mean compute time of one step in [s].
        wake_p99: 99th percentile, over the last `LAG_WINDOW` steps, of how late the physics thread began a
            step after its due time in [s]: the wait for a CPU and for the interpreter (other threads of
            this process, e.g. other robots' physics when several share a process), as against
        step_time_p99: the 99th percentile of one step's compute time in [s]; a late step is one where
            the two add up to more than a control period.
        requests: HTTP requests answered.
        bad_requests: Requests answered with a 4xx.
        server_errors: Requests answered 500 (a handler failed) or 503.
        commands: Omnidrive commands accepted.
        limited_commands: Commands that had to be scaled down to the wheel speed limit.
        late_commands: Commands refused because they took longer than the watchdog to arrive.
        short_bodies: Requests whose body ended before its Content-Length (never applied).
        refused_connections: Connections refused because `MAX_CONNECTIONS` were open and being answered.
        timeouts: Connections closed by the idle or request timeout.
        watchdog_stops: Times the watchdog set the set point to zero.
        time_factor: Simulated seconds per wall second.
        paused: Physics paused (advanced only by ``/twin/step``).
        mujoco_warnings: MuJoCo warnings since the last reset, by name (e.g. ``mjWARN_BADQACC``: the
            solver blew up and MuJoCo reset the state); empty while the physics is sound.
        evicted_connections: Connections closed to make room for a new one (`MAX_CONNECTIONS` open):
            each the one that had waited longest for its client.
    """

    steps: int
    sim_time: float
    wall_time: float
    state_wall_time: float
    lag: float
    max_lag: float
    mean_lag: float
    lag_p99: float
    recent_max_lag: float
    late_steps: int
    resyncs: int
    step_time_mean: float
    wake_p99: float
    step_time_p99: float
    requests: int
    bad_requests: int
    server_errors: int
    commands: int
    limited_commands: int
    late_commands: int
    short_bodies: int
    refused_connections: int
    timeouts: int
    watchdog_stops: int
    time_factor: float
    paused: bool
    mujoco_warnings: dict[str, int] = field(default_factory=dict)
    evicted_connections: int = 0


class _DirectDrive:
    """Fallback drive when `twin.robot.plants.TwinRobot` is unavailable: wheel set points J twist / r, no
    PID."""

    def __init__(self, twin: Twin) -> None:
        self.plant = twin
        self._twist = np.zeros(3)

    def command(self, twist: np.ndarray) -> None:
        self._twist = np.asarray(twist, dtype=float)

    def advance(self, duration: float) -> None:
        self.plant.step_twist(self._twist)

    def reset(self, pose: tuple[float, float, float]) -> None:
        self.plant.reset(pose)
        self._twist = np.zeros(3)


def make_drive(twin: Twin) -> Any:
    """What turns twists into wheel set points on the served twin: a `twin.robot.plants.TwinRobot` (J + the
    wheel-speed PID every control period, the same face the control stack drives in simulation), else J
    alone."""
    try:
        from twin.control.pid import WheelPID
        from twin.robot.plants import TwinRobot
    except ImportError:
        return _DirectDrive(twin)
    # the wheel loops run every physics period, like a robot's fast embedded motor controller: a command
    # takes effect at the next 10 ms step, not at a slower PID tick of unknown phase
    return TwinRobot(twin, WheelPID(twin.control_period, limit=twin.wheel_speed_limit))


class HttpError(Exception):
    """A request answered with ``status`` and a JSON ``{"error": message}``; ``close``: then close the
    connection (the request's framing is unknown, so nothing after it can be read)."""

    def __init__(
        self, status: int, message: str, headers: dict[str, str] | None = None, close: bool = False
    ) -> None:
        super().__init__(message)
        self.status = status
        self.headers = headers or {}
        self.close = close


class _Waiting:
    """The open connections that wait for their clients, in the order a full server closes them to make
    room for a new one: first those whose client has not delivered a request (its request incomplete, or
    nothing sent since it connected), then keep-alive clients between requests; within each, the one
    waiting longest first. A connection whose request arrived whole is in neither while it is answered.
    O(1) per change (insertion-ordered dicts: a connection moves to the end when it starts waiting)."""

    def __init__(self) -> None:
        self._queues: tuple[dict[Any, None], dict[Any, None]] = ({}, {})  # (undelivered, kept)

    def wait(self, writer: Any, kept: bool) -> None:
        """``writer`` starts waiting for its client (``kept``: idle after an answer)."""
        self.leave(writer)
        self._queues[kept][writer] = None

    def leave(self, writer: Any) -> None:
        """``writer`` is being answered, or closed."""
        for q in self._queues:
            q.pop(writer, None)

    def first(self) -> Any:
        """The connection to close for a new one, or None if none waits."""
        for q in self._queues:
            if q:
                return next(iter(q))
        return None


@dataclass(frozen=True)
class Request:
    """One parsed request: method, route path (no query, no trailing slash), headers (lower-case
    names), body, and ``received`` = ``time.perf_counter()`` when its first byte was read [s]."""

    method: str
    path: str
    headers: dict[str, str]
    body: bytes
    received: float


@dataclass(frozen=True)
class Response:
    status: int
    body: bytes = b""
    content_type: str = "application/json"
    headers: tuple[tuple[str, str], ...] = ()


def json_response(payload: Any, status: int = 200, headers: dict[str, str] | None = None) -> Response:
    return Response(status, json.dumps(payload).encode(), headers=tuple((headers or {}).items()))


REASONS = {
    200: "OK", 400: "Bad Request", 403: "Forbidden", 404: "Not Found", 405: "Method Not Allowed",
    408: "Request Timeout", 409: "Conflict", 411: "Length Required", 413: "Payload Too Large",
    431: "Request Header Fields Too Large", 500: "Internal Server Error", 501: "Not Implemented",
    503: "Service Unavailable", 505: "HTTP Version Not Supported",
}  # fmt: skip

READ, WRITE = ("GET",), ("POST", "PUT")

ROUTES: dict[str, tuple[tuple[str, ...], str]] = {
    protocol.OMNIDRIVE: (WRITE, "[vx, vy, omega] in [m/s, m/s, rad/s]; answers {applied, scale}"),
    protocol.ODOMETRY: (READ + WRITE, "[x, y, rot, vx, vy, omega, seq]; PUT|POST [x, y, rot] sets it"),
    protocol.BUMPER: (READ, '{"value": bool}'),
    protocol.DISTANCES: (READ, "9 numbers [m], sensor 1 ahead, counter-clockwise, 40° apart"),
    protocol.POWER: (
        READ,
        "voltage [V], current [A], ext_power, num_chargers, batteryType, batteryLow, "
        "batteryLowShutdownCounter",
    ),
    "/data/festoolcharger": (READ, '{"payload": {accuConnected, accuLoading, capacities [%], voltages [V]}}'),
    "/data/charger0": (
        READ,
        "chargerNumber, time, batteryVoltage, chargingCurrent, bat1temp, bat2temp, "
        "state_number, state, version",
    ),
    "/data/charger1": (READ, "as /data/charger0"),
    "/data/controllerinfo": (READ, '{"payload": {"hardware": str, "software": str}}'),
    "/data/imageversion": (READ, '{"version": str}'),
    "/data/services": (READ, "[{name, services: [{name, active}]}]"),
    "/data/servicestatus/{name}": (READ, "[str, ...] status text records"),
    "/data/digitalinputarray": (READ, "8 booleans"),
    "/data/analoginputarray": (READ, "8 numbers [V]"),
    "/data/digitaloutputstatus": (READ, "8 booleans"),
    "/data/relaystatus": (READ, "2 booleans"),
    "/data/poweroutputcurrent": (READ, '{"current": A}'),
    "/data/scan0": (
        READ,
        "empty body (no laser) or {seq, stamp, angle_min, angle_max, angle_increment, "
        "time_increment, scan_time, range_min, range_max, ranges, intensities}",
    ),
    "/data/digitaloutput": (WRITE, '{"num": 0..7, "val": bool}'),
    "/data/digitaloutputarray": (WRITE, "8 booleans"),
    "/data/relay": (WRITE, '{"num": 0..1, "val": bool}'),
    "/data/relayarray": (WRITE, "2 booleans"),
    "/data/poweroutput": (WRITE, '{"value": -100..100}'),
    "/cam0": (READ, "image/jpeg 320×240 from the robot's camera (503 JSON without an OpenGL backend)"),
    "/sensorimage": (READ, "image/png of the distance sensors and bumper"),
}
"""Every route of the robot's REST API the twin answers: methods and format."""

TWIN_ROUTES: dict[str, tuple[tuple[str, ...], str]] = {
    protocol.TRUTH: (READ, "{pose [m, m, rad], twist, time [s], seq}: ground truth (motion capture)"),
    protocol.STATUS: (READ, "RealTimeStats as an object"),
    "/twin/reset": (WRITE, '{"pose": [x, y, theta]}: at rest there, set point zero, odometry restarts'),
    "/twin/pause": (WRITE, '{"paused": bool}'),
    "/twin/step": (WRITE, '{"steps": n}: n physics steps while paused; answers the new state'),
    "/twin/timefactor": (READ + WRITE, '{"factor": f}: simulated seconds per wall second'),
    "/twin/inputs": (WRITE, '{"digital": [8 bool], "analog": [8 V]}: what the I/O connector reads'),
    "/twin/fault": (WRITE, '{"kind": "freeze_odometry"|"stale_odometry"|"ignore_commands", "duration": s'
                           '[, "age": s]} or hook kinds'),
}
"""Twin-only routes (not on a real robot)."""

FAULT_KINDS = ("freeze_odometry", "stale_odometry", "ignore_commands")
MAX_STALE_AGE = 10.0
"""Oldest odometry ``stale_odometry`` replays, in [s] of simulated time."""
"""Built-in run-time faults: serve the same odometry pose while seq advances (a frozen, stale state), or
answer omnidrive commands 200 without applying them (so the watchdog stops the twin)."""


class _Camera:
    """``/cam0``: the robot's camera (`twin.robot.camera.CameraRenderer`, `RobotParams.camera_position`) on a
    copy
    of the served twin's model (its robot, floor and world), in its own thread (a GL context is bound to
    the thread that made it), posed from the state the physics thread last published."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-camera")
        self.error: str | None = None
        """Why no image can ever come (no GL backend, no Pillow); set once, then every request is 503."""
        self._camera: Any = None

    def _render(self, view: tuple[np.ndarray, np.ndarray, np.ndarray]) -> bytes:
        from twin.robot.camera import CameraRenderer

        if self._camera is None:
            self._camera = CameraRenderer(self.model, CAMERA_SIZE)
        return self._camera.jpeg(*view)

    def render(self, view: tuple[np.ndarray, np.ndarray, np.ndarray]) -> concurrent.futures.Future[bytes]:
        """A JPEG of the scene at ``view`` = (qpos, mocap_pos, mocap_quat)."""
        return self.pool.submit(self._render, view)

    def close(self) -> None:
        def _close() -> None:
            if self._camera is not None:
                self._camera.close()

        with contextlib.suppress(Exception):
            self.pool.submit(_close).result(timeout=2.0)
        self.pool.shutdown(wait=False)


class LaserProvider:
    """``/data/scan0`` from the twin's laser (`twin.robot.sensors.laser_scan`, the paper's URG-04LX) at its
    scan
    rate (`twin.robot.sensors.LaserSpec.scan_time`, 10 Hz): a new scan every scan time, the last one
    between."""

    def __init__(self, control_period: float) -> None:
        from twin.robot.sensors import URG04LX

        self.every = max(1, round(URG04LX.scan_time / control_period))
        self.calls = 0
        self.seq = 0
        self.last: dict[str, Any] | None = None

    def __call__(self, twin: Twin) -> dict[str, Any] | None:
        from twin.robot.sensors import scan0_json

        if self.calls % self.every == 0:
            self.last = scan0_json(twin.scan(), self.seq)
            self.seq += 1
        self.calls += 1
        return self.last


def _check_server_options(port: Any, time_factor: float, max_connections: int, idle_timeout: float,
                          request_timeout: float) -> None:  # fmt: skip
    """A `ConfigError` naming the first of a server's options out of its range."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError(f"port must be an integer in [0, 65535], got {port!r}")
    lo, hi = TIME_FACTOR_RANGE
    if not lo <= float(time_factor) <= hi:
        raise ConfigError(f"time_factor must be in [{lo}, {hi}], got {time_factor}")
    if not 1 <= int(max_connections) <= 10000:
        raise ConfigError(f"max_connections must be in [1, 10000], got {max_connections}")
    for name, v in (("idle_timeout", idle_timeout), ("request_timeout", request_timeout)):
        if not 0.01 <= float(v) <= 3600.0:
            raise ConfigError(f"{name} must be in [0.01, 3600] s, got {v}")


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
        time_factor: Simulated seconds per wall second (1 = real time).
        scan_provider: ``f(twin) -> dict | None`` giving ``/data/scan0`` (called in the physics thread
            between steps); None: the robot has no laser.
        world: A `twin.worlds.World` the twin stands in (walls, obstacles, movers), None: the bare floor.
        laser: Serve the laser scanner on ``/data/scan0`` (`LaserProvider`, 10 Hz) unless a
            ``scan_provider`` is given.
        fault_hook: ``f(server, body: dict) -> dict`` for ``/twin/fault`` kinds other than the built-in
            ones, called between physics steps; raise `ConfigError` for a bad body
            (`twin.hardware.faults.wheel_fault_hook`: wheel faults and perturbations, as ``twin serve``).
        camera: Serve ``/cam0`` (False: 503, as without an OpenGL backend).
        max_connections: Connections served at once.
        twin: Serve this robot instead of a twin of its own: a handle of a `twin.robot.fleet.Fleet`, whose
            physics steps once every robot's server has stepped (`shared_world_servers`).
        step_lock: The lock around the twin's steps and queries (the fleet's servers share one).
        idle_timeout: Close a keep-alive connection idle for this long in [s].
        request_timeout: A request must arrive whole within this in [s].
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
        time_factor: float = 1.0,
        scan_provider: Callable[[Twin], dict[str, Any] | None] | None = None,
        fault_hook: Callable[[TwinServer, dict[str, Any]], dict[str, Any]] | None = None,
        world: Any = None,
        laser: bool = False,
        camera: bool = True,
        max_connections: int = MAX_CONNECTIONS,
        idle_timeout: float = IDLE_TIMEOUT,
        request_timeout: float = REQUEST_TIMEOUT,
        twin: Twin | None = None,
        step_lock: Any = None,
    ) -> None:
        _check_server_options(port, time_factor, max_connections, idle_timeout, request_timeout)
        self.idle_timeout = float(idle_timeout)
        self.request_timeout = float(request_timeout)
        self.params = params
        if twin is None:
            twin = Twin(params, control_period=control_period, perturbation=perturbation, world=world)
        else:  # one robot of a shared world (`twin.robot.fleet.Fleet`): no camera copy of the whole fleet
            camera = False
        self.twin = twin
        self.twin.reset(start_pose)
        if laser and scan_provider is None:
            scan_provider = LaserProvider(self.twin.control_period)
        self.drive = make_drive(self.twin)
        self.perturbation = self.twin.perturbation
        self.dt = self.twin.control_period
        self.watchdog = float(watchdog)
        self.scan_provider = scan_provider
        self.fault_hook = fault_hook
        self.max_connections = int(max_connections)
        from twin.version import installed_version

        self.version = installed_version()
        self.battery = routes.Battery()
        self.io = routes.IOState()
        # the camera renders a copy of the served model: the physics may change the twin's own (wheel faults)
        self._camera = _Camera(copy.deepcopy(self.twin.model)) if camera else None
        self._lock = threading.Lock()  # set point, counters
        # the twin itself: one step, reset or query at a time (shared by the servers of a shared world,
        # whose robots step in one physics)
        self._step_lock = step_lock if step_lock is not None else threading.Lock()
        self._init_commands(time_factor, control_period)
        self._init_counters()
        self._init_served_state()
        self._ctl = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="twin-control")
        self._listen(host, port)

    def _init_commands(self, time_factor: float, control_period: float) -> None:
        """The set point, the commands not yet due, the time factor, pause and the built-in faults."""
        self._wake = threading.Event()
        self._setpoint = np.zeros(3)
        self._last_command = -math.inf
        self._last_command_sim = -math.inf
        self._inbox: deque[tuple[float, np.ndarray]] = deque()
        """Commands received and not yet due (arrival ``perf_counter`` [s], set point)."""
        self._applied_command = -math.inf
        """Arrival time [s] of the command in effect (the watchdog's clock)."""
        self._factor = float(time_factor)
        self._paused = False
        self._rebase = False
        self._faults: dict[str, float] = {}  # built-in fault kind -> wall time it ends
        self._frozen_odometry: tuple[float, ...] | None = None
        self._stale_age: float | None = None
        self._past_odometry: deque[tuple[float, tuple[float, ...]]] = deque(
            maxlen=int(MAX_STALE_AGE / control_period) + 2
        )
        """(sim time [s], odometry as served) of the last `MAX_STALE_AGE`, for ``stale_odometry``."""
        self._schedule: list[tuple[float, dict[str, Any]]] = []  # (onset [s], /twin/fault body), by onset
        self._applied: list[dict[str, Any]] = []
        self._stop = threading.Event()

    def _init_counters(self) -> None:
        """The request counters and the real-time figures (lag, steps)."""
        self._counts = dict.fromkeys(
            ("requests", "bad_requests", "server_errors", "commands", "limited_commands", "late_commands",
             "short_bodies", "refused_connections", "timeouts", "evicted_connections"), 0)  # fmt: skip
        self._lag = {"lag": 0.0, "max": 0.0, "sum": 0.0, "n": 0, "late": 0, "resyncs": 0, "compute": 0.0}
        self._recent_lags: deque[float] = deque(maxlen=LAG_WINDOW)
        self._recent_wakes: deque[float] = deque(maxlen=LAG_WINDOW)
        self._recent_steps: deque[float] = deque(maxlen=LAG_WINDOW)
        self._watchdog_stops = 0
        self._seq = 0

    def _init_served_state(self) -> None:
        """What the API serves: the first state, the odometry's frame, the scan, the history."""
        self._truth_theta = self.twin.pose().theta
        self._odo_origin = np.zeros(3)
        self._odo_base = np.zeros(3)
        self._scan: dict[str, Any] | None = None
        self._scan_error: str | None = None
        self._t0 = time.perf_counter()
        self._state = self._snapshot(np.zeros(3), self._t0)
        self._view = self._pose_of_scene()
        self._history: deque[ServedState] = deque(maxlen=HISTORY)

    def _listen(self, host: str, port: int) -> None:
        """Bind the socket (a `ConfigError` if it cannot) and set up the HTTP side."""
        try:
            self._sock = socket.create_server((host, port), backlog=BACKLOG)
        except OSError as e:
            raise ConfigError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
        self._address = self._sock.getsockname()[:2]
        self._threads: list[threading.Thread] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._conns: set[asyncio.StreamWriter] = set()
        self._waiting = _Waiting()
        self._http_ready = threading.Event()
        self._switch_interval: float | None = None

    # ------------------------------------------------------------------------------------ lifecycle
    def prepare_camera(self, timeout: float = 120.0) -> str | None:
        """Render one ``/cam0`` frame now and drop it: None when the camera works, else why not. Call it
        before `start`: the first frame makes the GL context and uploads the scene, which holds the
        interpreter for a few hundred ms, so made under a running physics thread it would make it late."""
        if self._camera is None:
            return "the camera is switched off (camera=False)"
        from twin.robot.camera import RenderError

        try:
            self._camera.render(self._view).result(timeout)
        except RenderError as e:
            if e.setup:
                self._camera.error = f"no camera image: {e}"
            return str(e)
        except Exception as e:  # its own cause; the next request tries again
            return f"rendering failed ({type(e).__name__}: {e})"
        return None

    @property
    def url(self) -> str:
        """``http://host:port`` the server listens on."""
        host, port = self._address
        return f"http://{host}:{port}"

    def start(self) -> TwinServer:
        """Start the physics thread and the HTTP thread."""
        if self._threads:
            return self
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval, SWITCH_INTERVAL))
        self._t0 = time.perf_counter()
        self._state = self._snapshot(np.zeros(3), self._t0)
        self._history.append(self._state)
        physics = threading.Thread(target=self._physics, name="twin-physics", daemon=True)
        http = threading.Thread(target=self._serve_http, name="twin-http", daemon=True)
        self._threads = [physics, http]
        for t in self._threads:
            t.start()
        self._http_ready.wait(5.0)
        return self

    def stop(self) -> None:
        """Stop serving and the physics; safe to call twice."""
        self._stop.set()
        self._wake.set()
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(lambda: None)
        for t in self._threads:
            t.join(timeout=3.0)
        with contextlib.suppress(OSError):
            self._sock.close()
        self._ctl.shutdown(wait=False)
        if self._camera is not None:
            self._camera.close()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None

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
        """``time.perf_counter()`` when the last valid omnidrive command started arriving, in [s]."""
        with self._lock:
            return self._last_command

    def history(self) -> list[ServedState]:
        """The last `HISTORY` published states, oldest first."""
        return list(self._history)

    def stats(self) -> RealTimeStats:
        """Real-time keeping and request counters so far."""
        s = self._state
        lag = self._lag
        n = max(lag["n"], 1)
        recent = list(self._recent_lags)
        wakes, steps = list(self._recent_wakes), list(self._recent_steps)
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
            lag_p99=float(np.percentile(recent, 99)) if recent else 0.0,
            recent_max_lag=max(recent) if recent else 0.0,
            late_steps=lag["late"],
            resyncs=lag["resyncs"],
            step_time_mean=lag["compute"] / max(s.seq, 1),
            wake_p99=float(np.percentile(wakes, 99)) if wakes else 0.0,
            step_time_p99=float(np.percentile(steps, 99)) if steps else 0.0,
            watchdog_stops=self._watchdog_stops,
            time_factor=self._factor,
            paused=self._paused,
            mujoco_warnings=self.twin.warnings(),
            **counts,
        )

    def set_twist(self, twist: np.ndarray, received: float | None = None) -> tuple[np.ndarray, float]:
        """Take a new set point (limited to the wheel speed limit) and feed the watchdog; ``received`` is
        when the command started arriving (``time.perf_counter()``, default now)."""
        limited, scale = protocol.limit_twist(twist, self.params)
        with self._lock:
            self._last_command = time.perf_counter() if received is None else received
            self._last_command_sim = self._state.sim_time
            self._inbox.append((self._last_command, limited))
            self._counts["commands"] += 1
            if scale < 1.0:
                self._counts["limited_commands"] += 1
        return limited, scale

    def truth_pose(self) -> Pose2D:
        """Ground-truth pose of the served twin (theta continuous)."""
        return Pose2D(*self._state.truth)

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counts[key] += n

    # ------------------------------------------------------------------------------- twin controls
    def reset(self, pose: tuple[float, float, float]) -> ServedState:
        """Put the twin at rest at ``pose`` (x, y [m], theta [rad]): set point zero, odometry restarts there
        (in the robot's odometry frame, reset to identity); seq keeps counting."""
        p = tuple(float(v) for v in pose)
        with self._step_lock:
            with self._lock:
                self._setpoint = np.zeros(3)
                self._last_command = -math.inf
                self._last_command_sim = -math.inf
                self._applied_command = -math.inf
                self._inbox.clear()
            self.drive.reset(p)
            self._truth_theta = p[2]
            self._odo_origin = np.zeros(3)
            self._odo_base = np.zeros(3)
            self._frozen_odometry = None
            self._past_odometry.clear()
            self._publish(np.zeros(3), time.perf_counter())
            self._rebase = True
        return self._state

    def set_odometry(self, pose: tuple[float, float, float]) -> None:
        """Make the served odometry read ``pose`` now (x, y [m], rot [rad]), as the robot's odometry set."""
        with self._step_lock:
            o = self.twin.odometry()
            self._odo_base = np.array([o.x, o.y, o.theta])
            self._odo_origin = np.array(pose, dtype=float)
            self._publish(np.array(self._state.command), time.perf_counter())

    def pause(self, paused: bool) -> None:
        """Pause the physics (it then advances only by `step`) or resume real time."""
        with self._lock:
            self._paused = bool(paused)
            self._rebase = True
        self._wake.set()

    def set_time_factor(self, factor: float) -> None:
        """Simulated seconds per wall second, in `TIME_FACTOR_RANGE`."""
        lo, hi = TIME_FACTOR_RANGE
        if not lo <= factor <= hi:
            raise ConfigError(f"time factor must be in [{lo}, {hi}], got {factor}")
        with self._lock:
            self._factor = float(factor)
            self._rebase = True
        self._wake.set()

    def step(self, n: int) -> ServedState:
        """Take ``n`` physics steps now (only while paused); the watchdog counts simulated time then."""
        if not self._paused:
            raise ConfigError("the twin is running in real time; pause it first (POST /twin/pause)")
        for _ in range(n):
            with self._step_lock:
                self._step_once(None, time.perf_counter())
        return self._state

    def inject_fault(self, body: dict[str, Any]) -> dict[str, Any]:
        """A run-time fault: built-in `FAULT_KINDS` for ``duration`` [s], else the ``fault_hook``; applied
        between physics steps."""
        with self._step_lock:
            return self._inject(body)

    def schedule_fault(self, t: float, body: dict[str, Any]) -> None:
        """Apply ``body`` (as ``POST /twin/fault`` would) at ``t`` [s] of simulated time since the server
        was made (``seq`` × period: it keeps counting through resets), between physics steps. What
        each scheduled fault did is in `applied_faults`."""
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0.0 <= t < math.inf:
            raise ConfigError(f"fault onset must be a finite time >= 0 s, got {t!r}")
        if not isinstance(body, dict) or not isinstance(body.get("kind"), str):
            raise ConfigError(f'a scheduled fault must be an object with a "kind", got {body!r}')
        if body["kind"] not in FAULT_KINDS and self.fault_hook is None:
            known = ", ".join(FAULT_KINDS)
            raise ConfigError(f"unknown fault kind {body['kind']!r}; this twin knows {known}")
        with self._step_lock:
            self._schedule.append((float(t), dict(body)))
            self._schedule.sort(key=lambda tb: tb[0])

    @property
    def applied_faults(self) -> list[dict[str, Any]]:
        """Scheduled faults applied so far: ``{"t": onset [s], "body": ..., "result": ...}`` or, if the
        fault could not be applied, ``"error"`` in place of ``"result"``."""
        return list(self._applied)

    def _apply_scheduled(self) -> None:
        """Apply the scheduled faults now due (called with ``_step_lock`` held, before a step)."""
        now = self._seq * self.dt + 1e-9
        while self._schedule and self._schedule[0][0] <= now:
            t, body = self._schedule.pop(0)
            try:
                self._applied.append({"t": t, "body": body, "result": self._inject(body)})
            except ConfigError as e:  # a bad scheduled fault must not stop the physics
                self._applied.append({"t": t, "body": body, "error": str(e)})

    def _inject(self, body: dict[str, Any]) -> dict[str, Any]:
        kind = body.get("kind")
        if kind in FAULT_KINDS:
            extra = {"age"} if kind == "stale_odometry" else set()
            if set(body) - {"kind", "duration"} - extra:
                raise ConfigError(f"fault {kind} takes only duration{' and age' if extra else ''}, got keys "
                                  f"{sorted(body)}")  # fmt: skip
            age = body.get("age", 2.0)
            if extra and (isinstance(age, bool) or not isinstance(age, (int, float))
                          or not 0 < age <= MAX_STALE_AGE):  # fmt: skip
                raise ConfigError(
                    f"stale_odometry age must be a number in (0, {MAX_STALE_AGE:g}] s, got {age!r}"
                )
            d = body.get("duration")
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not 0 < d <= MAX_FAULT_DURATION:
                raise ConfigError(
                    f"fault duration must be a number in (0, {MAX_FAULT_DURATION:g}] s, got {d!r}"
                )
            self._faults[kind] = time.perf_counter() + float(d)
            if kind == "freeze_odometry":
                self._frozen_odometry = self._state.odometry
            if kind == "stale_odometry":
                self._stale_age = float(age)
                return {"kind": kind, "duration": float(d), "age": float(age)}
            return {"kind": kind, "duration": float(d)}
        if self.fault_hook is None:
            raise ConfigError(f"unknown fault kind {kind!r}; this twin knows {', '.join(FAULT_KINDS)}")
        return self.fault_hook(self, body)

    def _fault_active(self, kind: str, now: float) -> bool:
        end = self._faults.get(kind)
        if end is None:
            return False
        if now >= end:
            self._faults.pop(kind, None)
            if kind == "freeze_odometry":
                self._frozen_odometry = None
            if kind == "stale_odometry":
                self._stale_age = None
            return False
        return True

    # ------------------------------------------------------------------------------------ physics
    def _snapshot(self, command: np.ndarray, wall: float, due: float | None = None) -> ServedState:
        tw = self.twin
        o = tw.odometry()
        odo = protocol.rebase(self._odo_origin, self._odo_base, np.array([o.x, o.y, o.theta]))
        ot = tw.odometry_twist()
        served = (float(odo[0]), float(odo[1]), float(kinematics.wrap_angle(odo[2])), *map(float, ot))
        past = self._past_odometry
        past.append((tw.time, served))
        if self._stale_age is not None:
            while len(past) > 1 and past[1][0] <= tw.time - self._stale_age:
                past.popleft()
            served = past[0][1]
        if self._frozen_odometry is not None:
            served = self._frozen_odometry
        p = tw.pose()
        return ServedState(
            seq=self._seq,
            sim_time=tw.time,
            wall_time=wall,
            due_time=wall if due is None else due,
            odometry=served,
            truth=(p.x, p.y, float(self._truth_theta)),
            twist=tuple(float(v) for v in tw.twist()),
            command=tuple(float(v) for v in command),
            bumper=tw.bumper(),
            distances=tuple(float(v) for v in tw.distances()),
        )

    def _pose_of_scene(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the camera needs of the scene now: qpos and the mocap bodies' poses (moving obstacles)."""
        d = self.twin.data
        return d.qpos.copy(), d.mocap_pos.copy(), d.mocap_quat.copy()

    def _publish(self, cmd: np.ndarray, wall: float, due: float | None = None) -> None:
        self._state = self._snapshot(cmd, wall, due)
        if self._camera is not None:
            self._view = self._pose_of_scene()
        self._history.append(self._state)

    def _step_once(self, due: float | None, now: float) -> None:
        """One physics step; ``due`` is its wall-clock due time (None: stepped by hand, watchdog on sim
        time). Called with ``_step_lock`` held."""
        if self._schedule:
            self._apply_scheduled()
        with self._lock:
            # a command takes effect at the step due when it arrived: a physics thread that fell behind
            # the wall clock (a busy host) catches up without applying later commands early
            inbox = self._inbox
            while inbox and (due is None or inbox[0][0] <= due):
                self._applied_command, self._setpoint = inbox.popleft()
            cmd = self._setpoint.copy()
            if due is None:
                fresh = self.twin.time + self.dt - self._last_command_sim <= self.watchdog + 1e-9
            else:
                # judged at the due time: the stop comes within (watchdog, watchdog + dt] of the last command
                fresh = (due - self._applied_command) * self._factor <= self.watchdog
            if not fresh:
                if np.any(cmd != 0.0):
                    self._watchdog_stops += 1
                cmd = np.zeros(3)
                self._setpoint = np.zeros(3)
        prev = self.twin.pose().theta
        self.drive.command(cmd)
        self.drive.advance(self.dt)
        self._truth_theta += float(kinematics.wrap_angle(self.twin.pose().theta - prev))
        if self.twin.fleet is not None:  # the fleet steps in whichever server's thread comes last
            self._truth_theta = self.twin.pose().theta
        power = electrical_power(self.twin.motor_torques(), self.twin.wheel_speeds(), self.twin.params)
        self.battery.update(power, self.dt, now)
        if self.scan_provider is not None:
            try:
                self._scan, self._scan_error = self.scan_provider(self.twin), None
            except Exception as e:  # a broken provider must not stop the physics
                self._scan, self._scan_error = None, f"{type(e).__name__}: {e}"
        self._seq += 1
        self._fault_active("freeze_odometry", now)
        self._fault_active("ignore_commands", now)
        done = time.perf_counter()
        self._publish(cmd, done, due)
        self._lag["compute"] += done - now

    def _physics(self) -> None:
        dt = self.dt
        base, k = time.perf_counter(), 0
        while not self._stop.is_set():
            with self._lock:
                paused, factor, rebase = self._paused, self._factor, self._rebase
                self._rebase = False
            if rebase:
                base, k = time.perf_counter(), 0
            if paused:
                self._wake.wait(0.05)
                self._wake.clear()
                continue
            due = base + (k + 1) * dt / factor
            wait = due - time.perf_counter()
            if wait > 0:
                self._wake.wait(wait)
                self._wake.clear()
                if self._stop.is_set():
                    break
                if time.perf_counter() < due:  # woken early by a pause, a time factor or a reset
                    continue
            now = time.perf_counter()
            with self._step_lock:
                self._step_once(due, now)
            k += 1
            self._recent_wakes.append(now - due)
            self._recent_steps.append(self._state.wall_time - now)
            lag = self._state.wall_time - due
            L = self._lag
            L["lag"] = lag
            L["max"] = max(L["max"], lag)
            L["sum"] += lag
            L["n"] += 1
            self._recent_lags.append(lag)
            if lag > dt:
                L["late"] += 1
            if lag > RESYNC_LAG:
                L["resyncs"] += 1
                base, k = time.perf_counter(), 0

    # ------------------------------------------------------------------------------------ answers
    def answer(self, req: Request) -> Response | concurrent.futures.Future[Response]:
        """The answer to one request (a future for those that wait for the physics or the camera);
        raises `HttpError` for a bad request."""
        method, path = req.method, req.path
        if path.startswith("/data/servicestatus/"):
            key = "/data/servicestatus/{name}"
        else:
            key = path
        spec = ROUTES.get(key) or TWIN_ROUTES.get(key)
        if spec is None:
            raise HttpError(
                404, f"unknown path {path!r}; this twin serves {', '.join([*ROUTES, *TWIN_ROUTES])}"
            )
        if method == "OPTIONS":
            return Response(200, b"", headers=(("Allow", ALLOW),))
        methods = spec[0]
        if (method == "HEAD" and "GET" not in methods) or (method != "HEAD" and method not in methods):
            raise HttpError(
                405, f"{path} accepts {' or '.join(methods)}, not {method}", {"Allow": ", ".join(methods)}
            )
        if method in WRITE:
            origin = req.headers.get("origin")
            ctype = req.headers.get("content-type", "").split(";")[0].strip().lower()
            if origin is not None and ctype != "application/json":
                raise HttpError(
                    403,
                    f"refused: {method} with Content-Type {ctype or '(none)'} from the web page {origin}: "
                    "a browser lets any page send that, so any page could drive the robot. "
                    "Send Content-Type: application/json",
                )
        if path == protocol.OMNIDRIVE:
            return self._omnidrive(req)
        if method in WRITE:
            return self._write(path, req)
        return self._read(path)

    def _body(self, req: Request) -> Any:
        try:
            return protocol.loads(req.body, req.path)
        except ProtocolError as e:
            raise HttpError(400, str(e)) from None

    def _omnidrive(self, req: Request) -> Response:
        try:
            twist = protocol.parse_twist(req.body)
        except ProtocolError as e:
            raise HttpError(400, f"{e}; expected a JSON array [vx, vy, omega] of finite numbers") from None
        age = (time.perf_counter() - req.received) * self._factor
        if age > self.watchdog:
            self._count("late_commands")
            raise HttpError(
                408,
                f"command took {age * 1e3:.0f} ms to arrive, longer than the {self.watchdog * 1e3:.0f} ms "
                "watchdog: not applied",
            )
        if self._faults.get("ignore_commands", -math.inf) > time.perf_counter():
            limited, scale = protocol.limit_twist(twist, self.params)
        else:
            limited, scale = self.set_twist(twist, req.received)
        return json_response({"applied": limited.tolist(), "scale": scale})

    def _defer(self, fn: Callable[[], Any], status: int = 200) -> concurrent.futures.Future[Response]:
        def run() -> Response:
            try:
                return json_response(fn(), status)
            except ConfigError as e:
                return json_response({"error": str(e)}, 400)

        return self._ctl.submit(run)

    def _write(self, path: str, req: Request) -> Response | concurrent.futures.Future[Response]:
        body = self._body(req)
        name = path.rsplit("/", 1)[-1]
        try:
            if name in ("digitaloutput", "relay"):
                self.io.set_one(name, body)
            elif name in ("digitaloutputarray", "relayarray"):
                self.io.set_all(name, body)
            elif name == "poweroutput":
                self.io.set_power(body)
            elif path == "/twin/inputs":
                self.io.set_inputs(body)
            elif path == protocol.ODOMETRY:
                pose = _vector(body, 3, "odometry set body [x, y, rot]")
                return self._defer(lambda: (self.set_odometry(tuple(pose)), self._odometry())[1])
            elif path == "/twin/reset":
                pose = _vector(_field(body, "pose"), 3, "reset pose [x, y, theta]")
                return self._defer(lambda: self._truth(self.reset(tuple(pose))))
            elif path == "/twin/pause":
                paused = _field(body, "paused")
                if not isinstance(paused, bool):
                    raise ConfigError(f'/twin/pause body must be {{"paused": true|false}}, got {body!r}')
                self.pause(paused)
                return json_response({"paused": paused})
            elif path == "/twin/step":
                n = _field(body, "steps")
                if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_STEPS:
                    raise ConfigError(f"/twin/step steps must be an integer in [1, {MAX_STEPS}], got {n!r}")
                return self._defer(lambda: self._truth(self.step(n)))
            elif path == "/twin/timefactor":
                f = _field(body, "factor")
                if isinstance(f, bool) or not isinstance(f, (int, float)):
                    raise ConfigError(f'/twin/timefactor body must be {{"factor": number}}, got {body!r}')
                self.set_time_factor(float(f))
                return json_response({"factor": self._factor})
            elif path == "/twin/fault":
                if not isinstance(body, dict) or not isinstance(body.get("kind"), str):
                    raise ConfigError(f'/twin/fault body must be an object with a "kind", got {body!r}')
                return self._defer(lambda: self.inject_fault(body))
            else:  # pragma: no cover - every write route is handled above
                raise HttpError(404, f"no handler for {path}")
        except ConfigError as e:
            raise HttpError(400, str(e)) from None
        return json_response({"ok": True})

    def _read(self, path: str) -> Response | concurrent.futures.Future[Response]:
        s = self._state
        io_ = self.io
        if path.startswith("/data/servicestatus/"):
            return json_response(routes.servicestatus(unquote(path.rsplit("/", 1)[-1])))
        if path == "/data/scan0":
            if self._scan_error is not None:
                raise RuntimeError(f"the scan provider failed: {self._scan_error}")
            scan = self._scan
            return Response(200, b"" if scan is None else json.dumps(scan).encode())
        if path == "/cam0":
            return self._cam0()
        if path == "/sensorimage":
            try:
                png = routes.sensorimage(
                    np.array(s.distances), s.bumper, self.params.distance_sensor_range[1]
                )
            except ImportError:
                raise HttpError(503, "/sensorimage needs Pillow, which is not installed") from None
            return Response(200, png, "image/png")
        table: dict[str, Callable[[], Any]] = {
            protocol.ODOMETRY: self._odometry,
            protocol.BUMPER: lambda: {"value": s.bumper},
            protocol.DISTANCES: lambda: list(s.distances),
            protocol.POWER: self.battery.powermanagement,
            "/data/festoolcharger": self.battery.festoolcharger,
            "/data/charger0": lambda: self.battery.charger(0),
            "/data/charger1": lambda: self.battery.charger(1),
            "/data/controllerinfo": lambda: routes.controllerinfo(self.version),
            "/data/imageversion": lambda: routes.imageversion(self.version),
            "/data/services": routes.services,
            "/data/digitalinputarray": lambda: list(io_.digital_in),
            "/data/analoginputarray": lambda: list(io_.analog_in),
            "/data/digitaloutputstatus": lambda: list(io_.digital_out),
            "/data/relaystatus": lambda: list(io_.relays),
            "/data/poweroutputcurrent": io_.power_output_current,
            protocol.TRUTH: lambda: self._truth(s),
            protocol.STATUS: lambda: asdict(self.stats()),
            "/twin/timefactor": lambda: {"factor": self._factor},
        }
        if path == protocol.ODOMETRY and not self._paused:
            # how old the state is in real time: a physics thread starved by a busy host answers late
            # states, and a client judging motion against its own clock must know (`protocol.STATE_AGE`)
            age = min(max(time.perf_counter() - s.due_time, 0.0), RESYNC_LAG)
            return json_response([*s.odometry, s.seq], headers={protocol.STATE_AGE: f"{age:.6f}"})
        return json_response(table[path]())

    def _cam0(self) -> Response | concurrent.futures.Future[Response]:
        if self._camera is None:
            raise HttpError(503, "the camera is switched off on this twin (camera=False)")
        if self._camera.error is not None:
            raise HttpError(503, self._camera.error)
        cam = self._camera
        out: concurrent.futures.Future[Response] = concurrent.futures.Future()

        def done(f: concurrent.futures.Future[bytes]) -> None:
            from twin.robot.camera import RenderError

            try:
                out.set_result(Response(200, f.result(), "image/jpeg"))
            except RenderError as e:
                if e.setup:  # the machine lacks a GL backend or Pillow: say so once and for all
                    cam.error = f"no camera image: {e}"
                out.set_result(json_response({"error": f"no camera image: {e}"}, 503))
            except Exception as e:  # a bug, not the GL backend: its own cause, and the next frame tries again
                msg = f"no camera image: rendering failed ({type(e).__name__}: {e})"
                out.set_result(json_response({"error": msg}, 500))

        cam.render(self._view).add_done_callback(done)
        return out

    def _odometry(self) -> list[float]:
        s = self._state
        return [*s.odometry, s.seq]

    @staticmethod
    def _truth(s: ServedState) -> dict[str, Any]:
        return {"pose": list(s.truth), "twist": list(s.twist), "time": s.sim_time, "seq": s.seq}

    # ------------------------------------------------------------------------------------- HTTP
    def _serve_http(self) -> None:
        try:
            asyncio.run(self._http_main())
        finally:
            self._http_ready.set()

    async def _http_main(self) -> None:
        self._loop = asyncio.get_running_loop()
        srv = await asyncio.start_server(
            self._connection, sock=self._sock, limit=MAX_HEADER_LINE, backlog=BACKLOG
        )
        self._http_ready.set()
        try:
            while not self._stop.is_set():
                await asyncio.sleep(0.05)
        finally:
            srv.close()
            for w in list(self._conns):
                w.close()
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _send(self, writer: asyncio.StreamWriter, resp: Response, head_only: bool = False,
                    close: bool = False) -> None:  # fmt: skip
        lines = [f"HTTP/1.1 {resp.status} {REASONS.get(resp.status, 'Status')}",
                 f"Server: twin-restapid/{self.version}", f"Content-Type: {resp.content_type}",
                 f"Content-Length: {len(resp.body)}"]  # fmt: skip
        lines += [f"{k}: {v}" for k, v in resp.headers]
        if close:
            lines.append("Connection: close")
        data = ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + (b"" if head_only else resp.body)
        self._count("requests")
        if 400 <= resp.status < 500:
            self._count("bad_requests")
        elif resp.status >= 500:
            self._count("server_errors")
        writer.write(data)
        await asyncio.wait_for(writer.drain(), WRITE_TIMEOUT)

    async def _connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if len(self._conns) >= self.max_connections and not self._evict():
            self._count("refused_connections")
            with contextlib.suppress(Exception):
                msg = {"error": f"too many connections (at most {self.max_connections}); try again"}
                await self._send(writer, json_response(msg, 503), close=True)
            writer.close()
            return
        self._conns.add(writer)
        answered = False
        try:
            while not self._stop.is_set():
                if not await self._one_request(reader, writer, answered):
                    break
                answered = True
        except (TimeoutError, ConnectionError, OSError, asyncio.CancelledError):
            pass  # the client went away, the server is stopping, or the connection was evicted
        finally:
            self._conns.discard(writer)
            self._waiting.leave(writer)
            writer.close()

    def _evict(self) -> bool:
        """Close the connection that has waited longest for its client (idle, or its request incomplete)
        to make room for a new one; False if every connection is being answered."""
        victim = self._waiting.first()
        if victim is None:
            return False
        self._conns.discard(victim)
        self._waiting.leave(victim)
        self._count("evicted_connections")
        victim.transport.abort()  # its reader wakes with a ConnectionError and the task ends
        return True

    async def _one_request(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, answered: bool
    ) -> bool:
        """Read, answer; False when the connection is to be closed. The idle timeout runs until the
        request's first byte, the request timeout from it to the request's last byte."""
        self._waiting.wait(writer, kept=answered)
        try:
            async with asyncio.timeout(self.idle_timeout):  # no task per wait, unlike wait_for
                first = await reader.readexactly(1)
        except TimeoutError:
            self._count("timeouts")
            return False
        except asyncio.IncompleteReadError:
            return False  # the client closed between requests
        received = time.perf_counter()
        self._waiting.wait(writer, kept=False)
        head_only = False
        try:
            if first == b"\n":  # a stray LF (CRLF: the CR is read with the line) between requests
                return True
            try:
                async with asyncio.timeout(self.request_timeout):
                    method, target, headers, body, close = await self._read_request(first, reader)
            except TimeoutError:
                self._count("timeouts")
                raise HttpError(
                    408, f"request not received whole within {self.request_timeout:g} s: not applied"
                ) from None
            except asyncio.IncompleteReadError as e:
                if writer.transport.is_closing():  # evicted to make room for a new connection
                    return False
                self._count("short_bodies")
                # the client closed before its Content-Length was met: nothing is applied, no one to answer
                with contextlib.suppress(Exception):
                    msg = {"error": f"body ended after {len(e.partial)} bytes, before its Content-Length: "
                                    "not applied"}  # fmt: skip
                    await self._send(writer, json_response(msg, 400), close=True)
                return False
            if method is None:  # a stray CRLF between requests
                return True
            self._waiting.leave(writer)
            head_only = method == "HEAD"
            path = urlsplit(target).path.rstrip("/") or "/"
            resp = self.answer(Request(method, path, headers, body, received))
            if isinstance(resp, concurrent.futures.Future):
                resp = await asyncio.wait_for(asyncio.wrap_future(resp), 30.0)
        except HttpError as e:
            close = e.close or e.status in (408, 411, 413, 431)
            await self._send(writer, json_response({"error": str(e)}, e.status, e.headers), head_only, close)
            return not close
        except (ConnectionError, asyncio.CancelledError):
            raise
        except Exception as e:  # a handler failed: the client still gets an answer, the physics runs on
            msg = {"error": f"internal error: {type(e).__name__}: {e}"}
            await self._send(writer, json_response(msg, 500), head_only, close=True)
            return False
        await self._send(writer, resp, head_only, close)
        return not close

    async def _read_request(
        self, first: bytes, reader: asyncio.StreamReader
    ) -> tuple[Any, str, dict[str, str], bytes, bool]:
        """The request whose first byte is ``first``: (method, target, headers, body, close); method None
        for a stray CRLF between requests."""
        try:
            line = first + await reader.readline()
        except (ValueError, asyncio.LimitOverrunError):
            raise HttpError(431, "request line too long") from None
        if not line.endswith(b"\n"):
            raise ConnectionResetError("the client closed in the middle of a request line")
        if not line.strip():
            return None, "", {}, b"", False
        parts = line.decode("latin-1").strip().split()
        if len(parts) != 3 or not parts[2].startswith("HTTP/"):
            raise HttpError(400, f"bad request line {line[:80]!r}", close=True)
        method, target, version = parts
        if version not in ("HTTP/1.0", "HTTP/1.1"):
            raise HttpError(505, f"HTTP version {version} not supported; use HTTP/1.1")
        headers: dict[str, str] = {}
        for _ in range(MAX_HEADERS + 1):
            try:
                h = await reader.readline()
            except (ValueError, asyncio.LimitOverrunError):
                raise HttpError(431, f"header line longer than {MAX_HEADER_LINE} bytes") from None
            if not h:
                raise asyncio.IncompleteReadError(b"", None)
            if h in (b"\r\n", b"\n"):
                break
            name, sep, value = h.decode("latin-1").partition(":")
            if not sep:
                raise HttpError(400, f"bad header line {h[:80]!r}")
            name = name.strip().lower()
            if name == "content-length" and name in headers:
                raise HttpError(
                    400,
                    f"more than one Content-Length ({headers[name]!r}, {value.strip()!r}): the body's "
                    "length is ambiguous (RFC 9112 §6.3); not applied",
                    close=True,
                )
            headers[name] = value.strip()
        else:
            raise HttpError(431, f"more than {MAX_HEADERS} header lines")
        conn = headers.get("connection", "").lower()
        close = conn == "close" or (version == "HTTP/1.0" and conn != "keep-alive")
        if method not in ("GET", "HEAD", "POST", "PUT", "DELETE", "OPTIONS"):
            raise HttpError(
                405, f"method {method!r} is not supported; use GET, POST or PUT", {"Allow": ALLOW}
            )
        if "transfer-encoding" in headers:
            raise HttpError(411, "chunked bodies are not accepted; send a Content-Length")
        length = headers.get("content-length", "0")
        if not (length.isascii() and length.isdigit()) or len(length) > 12:
            raise HttpError(
                400, f"Content-Length must be one decimal number of bytes, got {length[:40]!r}", close=True
            )
        n = int(length)
        if n < 0 or n > MAX_BODY:
            raise HttpError(413, f"body of {n} bytes; at most {MAX_BODY} accepted")
        body = await reader.readexactly(n) if n else b""
        return method, target, headers, body, close


def _field(body: Any, key: str) -> Any:
    if not isinstance(body, dict) or key not in body:
        raise ConfigError(f'body must be a JSON object with "{key}", got {body!r}')
    return body[key]


def _vector(value: Any, n: int, what: str) -> np.ndarray:
    try:
        return protocol._numbers(value, n, what)
    except ProtocolError as e:
        raise ConfigError(str(e)) from None


def shared_world_servers(
    n: int,
    host: str = "127.0.0.1",
    ports: list[int] | None = None,
    *,
    params: RobotParams = ROBOTINO4,
    perturbation: Perturbation | None = None,
    start_poses: list[tuple[float, float, float]] | None = None,
    world: Any = None,
    control_period: float = 0.01,
    **server_options: Any,
) -> list[TwinServer]:
    """``n`` servers, one per robot of one `twin.robot.fleet.Fleet` (robots ``robot0`` ..): each a whole robot
    API on its own port, all robots in one world and one physics (they see and bump into each other).
    Start poses default to 1 m apart along x from the origin, all facing +x. The physics steps when every
    server has stepped its robot, so a paused server holds the whole world."""
    from twin.robot.fleet import Fleet, Member

    pert = perturbation or Perturbation()
    poses = start_poses or [(float(i), 0.0, 0.0) for i in range(n)]
    if len(poses) != n:
        raise ConfigError(f"{n} robots need {n} start poses, got {len(poses)}")
    fleet = Fleet(
        [Member(f"robot{i}", pert.apply(params)) for i in range(n)],
        control_period=control_period,
        world=world,
        floor_friction=pert.floor_friction,
    )
    lock = threading.Lock()
    servers: list[TwinServer] = []
    try:
        for i in range(n):
            port = ports[i] if ports else 0
            server = TwinServer(
                host,
                port,
                params=params,
                control_period=control_period,
                start_pose=poses[i],
                world=world,
                twin=fleet[i],
                step_lock=lock,
                **server_options,
            )
            servers.append(server)
    except ConfigError:
        for srv in servers:
            srv.stop()
        raise
    return servers
