"""The fault kinds a run can inject, what each takes, and the CLI's ``KIND[=VALUE]:WHEEL@T`` spec.

Wheel faults (physics, `twin.types.WHEEL_FAULTS`, applied by the plant's ``set_fault``):

    locked         the wheel brakes (no value)
    free           the motor gives no torque, the wheel rolls (no value; the physical twin only)
    weak=F         motor torque limit × F, F in (0, 1)
    worn=F         rolling radius − F × radius, F in (0, 0.5)

Sensor faults (applied by `twin.robot.plants.TwinRobot` to what the wheel PID and the readings see):

    encoder_stuck  wheel i's encoder angle freezes (no value)
    encoder_noise=S  wheel i's measured speed gets zero-mean Gaussian noise of σ = S [rad/s], S in (0, 50]
    gyro_bias=B    the gyro's yaw rate reads B [rad/s] too high, |B| in (0, 5] (no wheel)
    ir_dead        the nine IR sensors read their maximum range, nothing seen (no wheel)

Only numpy-free standard library here: the CLI parser and `twin.experiments.config` import it.
"""

from __future__ import annotations

import math
from typing import Any

from twin.errors import ConfigError

WHEEL_KINDS = ("locked", "free", "weak", "worn")
"""Physical wheel faults (same names as `twin.types.WHEEL_FAULTS`)."""
SENSOR_KINDS = ("encoder_stuck", "encoder_noise", "gyro_bias", "ir_dead")
"""Sensor faults."""
FAULT_KINDS = WHEEL_KINDS + SENSOR_KINDS
"""Every fault kind a run can inject."""
VALUE_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    # kind: (lo, hi, lo_open, hi_open, unit)
    "weak": (0.0, 1.0, True, True, "factor on the torque limit"),
    "worn": (0.0, 0.5, True, True, "fraction of the rolling radius lost"),
    "encoder_noise": (0.0, 50.0, True, False, "σ [rad/s]"),
    "gyro_bias": (-5.0, 5.0, False, False, "[rad/s], nonzero"),
}
"""Kinds that take a value: its valid range and meaning; the others take none."""
NO_WHEEL = ("gyro_bias", "ir_dead")
"""Kinds that concern no wheel (``wheel`` must be None)."""


def check_fault(kind: str, wheel: int | None, t: float, value: float | None, where: str = "fault") -> None:
    """Raise a one-line ConfigError naming ``where`` when the fault is not valid."""
    if kind not in FAULT_KINDS:
        raise ConfigError(f"{where}: unknown fault kind {kind!r}; valid: {', '.join(FAULT_KINDS)}")
    if kind in NO_WHEEL:
        if wheel is not None:
            raise ConfigError(f"{where}: {kind} concerns no wheel; leave the wheel out, got wheel {wheel}")
    elif wheel is None or isinstance(wheel, bool) or wheel not in (1, 2, 3):
        raise ConfigError(f"{where}: {kind} needs a wheel 1, 2 or 3, got {wheel!r}")
    if not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
        raise ConfigError(f"{where}: onset time must be a finite number >= 0 s, got {t!r}")
    if kind in VALUE_RANGES:
        lo, hi, lo_open, hi_open, unit = VALUE_RANGES[kind]
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        if value is None:
            raise ConfigError(f"{where}: {kind} needs a value in {rng} ({unit}), e.g. {kind}=0.5")
        ok = isinstance(value, (int, float)) and math.isfinite(value)
        ok = ok and (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)
        if not ok or (kind == "gyro_bias" and value == 0):
            raise ConfigError(f"{where}: {kind} value must be in {rng} ({unit}), got {value!r}")
    elif value is not None:
        raise ConfigError(f"{where}: {kind} takes no value, got {value!r}")


def parse_fault(text: str) -> dict[str, Any]:
    """``KIND[=VALUE][:WHEEL]@T`` (e.g. ``locked:2@15``, ``weak=0.5:1@10``, ``gyro_bias=0.05@3``) as the
    ``[[faults]]`` table ``{"kind", "wheel", "t", "value"}``; a one-line ConfigError on a bad spec."""
    where = f"--fault {text!r}"
    spec, at, t_text = text.strip().partition("@")
    if not at or not t_text:
        raise ConfigError(f"{where}: expected KIND[=VALUE]:WHEEL@T, e.g. locked:2@15 (onset T in s)")
    head, colon, wheel_text = spec.partition(":")
    kind, eq, value_text = head.partition("=")
    kind = kind.strip()
    try:
        t = float(t_text)
    except ValueError:
        raise ConfigError(f"{where}: onset time {t_text!r} is not a number [s]") from None
    value: float | None = None
    if eq:
        try:
            value = float(value_text)
        except ValueError:
            raise ConfigError(f"{where}: value {value_text!r} is not a number") from None
    wheel: int | None = None
    if colon:
        try:
            wheel = int(wheel_text)
        except ValueError:
            raise ConfigError(f"{where}: wheel {wheel_text!r} is not 1, 2 or 3") from None
    check_fault(kind, wheel, t, value, where)
    out: dict[str, Any] = {"kind": kind, "t": t}
    if wheel is not None:
        out["wheel"] = wheel
    if value is not None:
        out["value"] = value
    return out


def fault_text(kind: str, wheel: int | None, t: float | None = None, value: float | None = None) -> str:
    """The CLI spelling of a fault, e.g. ``weak=0.5:1@10``."""
    s = kind + (f"={value:g}" if value is not None else "") + (f":{wheel}" if wheel is not None else "")
    return s + (f"@{t:g}" if t is not None else "")
