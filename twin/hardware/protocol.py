"""The Robotino 4 REST API (``restapid``) as data: paths, payload parsing and validation, speed limiting.

Shared by the client (`twin.hardware.client`) and the served twin (`twin.hardware.server`), so both
sides agree on the formats of the Robotino OS REST API (Festo, https://wiki.openrobotino.org/Rest_api.html):

    POST|PUT /data/omnidrive             body [vx, vy, omega]   (m/s, m/s, rad/s, robot frame)
    GET  /data/odometry                  [x, y, rot, vx, vy, omega, seq]
    GET  /data/bumper                    {"value": true|false}
    GET  /data/distancesensorarray       9 numbers (the twin serves metres)
    GET  /data/powermanagement           {"voltage": V, "current": A, "batteryLow": ..., ...}

The full route table the served twin answers is `twin.hardware.server.ROUTES`.

Every parser raises `ProtocolError` with a ``kind`` (``malformed``, ``shape``, ``not_finite``) and a
message that names the value and what was expected; nothing invalid gets through as a number.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin import kinematics
from twin.errors import TwinError
from twin.params import ROBOTINO4, RobotParams

MAX_SERVE_TIME = 7 * 24 * 3600.0
"""Longest a served twin runs in [s] of simulated time (a week): ``twin serve --duration`` and the latest
onset of a scheduled fault (`twin.hardware.faults.MAX_ONSET`) stop there."""

OMNIDRIVE = "/data/omnidrive"
ODOMETRY = "/data/odometry"
BUMPER = "/data/bumper"
DISTANCES = "/data/distancesensorarray"
POWER = "/data/powermanagement"
# Twin-only endpoints (not on a real robot): the served twin's ground truth, the part a motion-capture
# system would give in a lab, and the server's real-time status.
TRUTH = "/twin/truth"
STATUS = "/twin/status"
STATE_AGE = "X-Twin-State-Age"
"""Twin-only response header of ``/data/odometry``: how long ago in real time [s] the state it reports was
due (a served twin whose physics fell behind the wall clock on a busy host answers with an older state;
a real robot's odometry is current and sends no such header)."""
MAX_STATE_AGE = 2.0
"""Largest `STATE_AGE` accepted in [s] (a served twin restarts its clock 1 s behind)."""

WATCHDOG = 0.2
"""The robot stops when no omnidrive command arrived for longer than this, in [s]."""

MAX_TWIST = 100.0
"""Largest magnitude of a twist component accepted, in [m/s] or [rad/s]: fifty times what the robot can
do. Beyond it a command is a client bug (or ``1e308``, whose wheel speeds overflow to inf and would scale
to a silent stop), answered 400; below it over-limit twists are scaled down as the robot does."""

MAX_DEPTH = 32
"""Deepest JSON nesting accepted in a request body; every body of the API is at most 2 deep."""

N_DISTANCES = 9


class ProtocolError(TwinError):
    """A payload that does not follow the API; ``kind`` says how (malformed, shape, not_finite)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class OdometryReading:
    """One ``/data/odometry`` answer: pose in [m, m, rad], local twist in [m/s, m/s, rad/s], seq."""

    x: float
    y: float
    rot: float
    vx: float
    vy: float
    omega: float
    seq: int


@dataclass(frozen=True)
class PowerReading:
    """``/data/powermanagement``: battery voltage in [V], current in [A], and the other fields as sent."""

    voltage: float
    current: float
    fields: dict[str, Any]


def _reject_constant(name: str) -> float:
    # JSON has no NaN or Infinity; Python's json accepts them unless told not to.
    raise ValueError(f"non-standard JSON constant {name}")


def _depth_ok(text: str, limit: int) -> bool:
    # bracket depth outside strings, checked before parsing: json.loads recurses once per level
    depth, in_str, esc = 0, False, False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return False
        elif ch in "]}":
            depth -= 1
    return True


def _parse_int(digits: str) -> int | float:
    # an integer written out in 400 digits is a finite JSON number but no float: make it inf, so the
    # finiteness check names it, instead of an OverflowError deep inside numpy
    v = int(digits)
    return v if abs(v) < 2**63 else float("inf") if v > 0 else float("-inf")


def loads(text: bytes | str, what: str) -> Any:
    """Strict JSON (NaN/Infinity literals and numbers beyond a float rejected as ``not_finite``), at most
    `MAX_DEPTH` deep, else ``malformed``."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if not _depth_ok(text, MAX_DEPTH):
        raise ProtocolError("malformed", f"{what}: JSON nested deeper than {MAX_DEPTH} levels")
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_int=_parse_int)
    except RecursionError:
        raise ProtocolError("malformed", f"{what}: JSON nested too deep") from None
    except ValueError as e:
        if "non-standard JSON constant" in str(e):
            raise ProtocolError("not_finite", f"{what}: {e}") from None
        snippet = text[:60] if isinstance(text, str) else text[:60].decode("utf-8", "replace")
        raise ProtocolError("malformed", f"{what}: not valid JSON ({snippet!r})") from None


def _numbers(value: Any, size: int, what: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != size:
        got = f"{len(value)} items" if isinstance(value, list) else type(value).__name__
        raise ProtocolError("shape", f"{what} must be a JSON array of {size} numbers, got {got}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ProtocolError("shape", f"{what}[{i}] must be a number, got {v!r}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ProtocolError("not_finite", f"{what} must be finite numbers, got {value!r}")
    return arr


def parse_twist(body: bytes | str) -> np.ndarray:
    """The omnidrive body ``[vx, vy, omega]`` in [m/s, m/s, rad/s], sent as JSON or as raw data; each
    component finite and at most `MAX_TWIST` in magnitude (``out_of_range`` otherwise)."""
    if isinstance(body, bytes):
        body = body.decode("utf-8", "replace")
    text = body.strip()
    if not text:
        raise ProtocolError("malformed", "omnidrive body is empty; expected [vx, vy, omega]")
    arr = _numbers(loads(text, "omnidrive body"), 3, "omnidrive body")
    if np.any(np.abs(arr) > MAX_TWIST):
        raise ProtocolError(
            "out_of_range",
            f"omnidrive body components must be in [-{MAX_TWIST:g}, {MAX_TWIST:g}], got {arr.tolist()}",
        )
    return arr


def encode_twist(twist: np.ndarray) -> str:
    """The JSON body for a twist; raises ProtocolError unless it is three finite numbers."""
    arr = np.asarray(twist, dtype=float)
    if arr.shape != (3,):
        raise ProtocolError("shape", f"twist must be 3 numbers [vx, vy, omega], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ProtocolError("not_finite", f"twist must be finite, got {arr.tolist()}")
    return json.dumps([float(v) for v in arr])


def parse_odometry(value: Any) -> OdometryReading:
    """``[x, y, rot, vx, vy, omega, seq]``; seq must be a non-negative integer."""
    arr = _numbers(value, 7, "odometry")
    seq = arr[6]
    if seq < 0 or not float(seq).is_integer():
        raise ProtocolError("shape", f"odometry seq must be a non-negative integer, got {value[6]!r}")
    return OdometryReading(*(float(v) for v in arr[:6]), seq=int(seq))


def parse_state_age(value: str | None) -> float:
    """The `STATE_AGE` header in [s]: 0 when absent (a real robot); a number in [0, `MAX_STATE_AGE`]."""
    if value is None:
        return 0.0
    try:
        age = float(value)
    except ValueError:
        msg = f"{STATE_AGE} must be a number of seconds, got {value[:40]!r}"
        raise ProtocolError("malformed", msg) from None
    if not 0.0 <= age <= MAX_STATE_AGE:  # (NaN fails too)
        raise ProtocolError("not_finite" if not math.isfinite(age) else "shape",
                            f"{STATE_AGE} must be in [0, {MAX_STATE_AGE:g}] s, got {value[:40]!r}")
    return age


def parse_bumper(value: Any) -> bool:
    """``{"value": true|false}``."""
    if not isinstance(value, dict) or not isinstance(value.get("value"), bool):
        raise ProtocolError("shape", f'bumper must be {{"value": true|false}}, got {value!r}')
    return bool(value["value"])


def parse_distances(value: Any) -> np.ndarray:
    """The nine distance sensor readings (the twin serves [m])."""
    return _numbers(value, N_DISTANCES, "distancesensorarray")


def parse_power(value: Any) -> PowerReading:
    """``{"voltage": V, "current": A, ...}``; voltage and current must be finite numbers."""
    if not isinstance(value, dict):
        raise ProtocolError("shape", f"powermanagement must be a JSON object, got {type(value).__name__}")
    out = []
    for key in ("voltage", "current"):
        v = value.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ProtocolError("shape", f"powermanagement.{key} must be a number, got {v!r}")
        if not math.isfinite(v):
            raise ProtocolError("not_finite", f"powermanagement.{key} must be finite, got {v!r}")
        out.append(float(v))
    return PowerReading(out[0], out[1], dict(value))


def rebase(origin: np.ndarray, base: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``origin ∘ base⁻¹ ∘ pose`` for planar poses (x, y, θ) [m, m, rad]: ``pose`` re-expressed in the frame
    where ``base`` reads ``origin`` (how an odometry set or a client's "first reading = start" works);
    θ stays continuous."""
    c0, s0 = math.cos(base[2]), math.sin(base[2])
    dx, dy = pose[0] - base[0], pose[1] - base[1]
    lx, ly = c0 * dx + s0 * dy, -s0 * dx + c0 * dy
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return np.array([origin[0] + c * lx - s * ly, origin[1] + s * lx + c * ly, origin[2] + pose[2] - base[2]])


def limit_twist(
    twist: np.ndarray, params: RobotParams = ROBOTINO4, wheel_radius: float | None = None
) -> tuple[np.ndarray, float]:
    """Limit a twist as the robot would: scale it so that no wheel exceeds the wheel speed limit.

    The rule: ``s = min(1, ω_max / max_i |ω_i|)`` with ``ω = J twist / r`` (r the roller envelope radius
    unless given); the twist is multiplied by ``s``. Scaling the whole twist keeps the direction of motion
    and the curvature, where clipping each wheel on its own would bend the path. Returns the limited twist
    and ``s``.
    """
    t = np.asarray(twist, dtype=float)
    _, scale = kinematics.scale_to_limit(
        kinematics.twist_to_wheel_speeds(t, params, wheel_radius), params.wheel_speed_limit
    )
    return t * scale, scale
