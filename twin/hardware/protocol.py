"""The Robotino 4 REST API (``restapid``) as data: paths, payload parsing and validation, speed limiting.

Shared by the client (`twin.hardware.client`) and the served twin (`twin.hardware.server`), so both
sides agree on the formats of ``shared/reference/robotino4.md`` §4:

    POST|PUT /data/omnidrive             body [vx, vy, omega]   (m/s, m/s, rad/s, robot frame)
    GET  /data/odometry                  [x, y, rot, vx, vy, omega, seq]
    GET  /data/bumper                    {"value": true|false}
    GET  /data/distancesensorarray       9 numbers (the twin serves metres)
    GET  /data/powermanagement           {"voltage": V, "current": A, ...}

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

OMNIDRIVE = "/data/omnidrive"
ODOMETRY = "/data/odometry"
BUMPER = "/data/bumper"
DISTANCES = "/data/distancesensorarray"
POWER = "/data/powermanagement"
# Twin-only endpoints (not on a real robot): the served twin's ground truth, the part a motion-capture
# system would give in a lab, and the server's real-time status.
TRUTH = "/twin/truth"
STATUS = "/twin/status"

WATCHDOG = 0.2
"""The robot stops when no omnidrive command arrived for longer than this, in [s]."""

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


def loads(text: bytes | str, what: str) -> Any:
    """Strict JSON (NaN/Infinity literals rejected as ``not_finite``), else ``malformed``."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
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
    """The omnidrive body ``[vx, vy, omega]`` in [m/s, m/s, rad/s], sent as JSON or as raw data."""
    if isinstance(body, bytes):
        body = body.decode("utf-8", "replace")
    text = body.strip()
    if not text:
        raise ProtocolError("malformed", "omnidrive body is empty; expected [vx, vy, omega]")
    return _numbers(loads(text, "omnidrive body"), 3, "omnidrive body")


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
