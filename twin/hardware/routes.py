"""The served twin's answers in the robot's formats: power, chargers, I/O, controller info, images.

Formats from the Robotino OS REST API documentation (Festo, https://wiki.openrobotino.org/Rest_api.html)
and from public clients of the real robot that read them key by key (ROS 2 REST power nodes, a Python
wrapper of the whole API, a battery monitor): the key names below are the ones those clients read.
Values the twin has no physics for (charger temperatures, service lists) are plausible constants,
marked ``"simulated": true`` where the format leaves room for it.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.energy import drain
from twin.errors import ConfigError
from twin.params import BATTERY, BatteryParams

N_DIGITAL = 8
"""Digital inputs and outputs of the Robotino 4 I/O connector."""
N_ANALOG = 8
"""Analog inputs of the I/O connector, read in [V] (0–10 V)."""
N_RELAYS = 2
"""Relays of the I/O connector."""
POWER_OUTPUT_RANGE = 100.0
"""``/data/poweroutput`` takes a set point in [-100, 100] percent."""
HARDWARE_VERSION = "twin"
"""What ``/data/controllerinfo`` names as hardware: the twin, so a client can tell it from a robot."""


@dataclass
class Battery:
    """A battery good enough for ``/data/powermanagement``: charge counted from the energy drawn.

    `twin.params.BatteryParams` holds its figures; the drive's power is the energy model's
    (`twin.energy.electrical_power`), plus the idle draw; the charge falls as `twin.energy.drain` says.

    Attributes:
        params: The battery's figures.
        charge: Charge left as a fraction of the capacity.
        current: Current drawn in the last update in [A].
    """

    params: BatteryParams = BATTERY
    charge: float = 1.0
    current: float = BATTERY.idle_current
    _low_since: float | None = field(default=None, repr=False)

    def update(self, drive_power: float, dt: float, now: float) -> None:
        """Draw for ``dt`` [s] with the drive taking ``drive_power`` [W] of electrical power (≥ 0)."""
        p = self.params
        power = max(drive_power, 0.0) + p.idle_power
        self.current = power / max(self.open_voltage(), 1.0)
        self.charge = drain(self.charge, power * dt, p)
        if self.voltage() < p.low_voltage:
            self._low_since = now if self._low_since is None else self._low_since
        else:
            self._low_since = None

    def open_voltage(self) -> float:
        p = self.params
        return p.empty_voltage + (p.full_voltage - p.empty_voltage) * self.charge

    def voltage(self) -> float:
        """Terminal voltage under the present load in [V]."""
        return self.open_voltage() - self.params.resistance * self.current

    def powermanagement(self) -> dict[str, Any]:
        """``/data/powermanagement`` with the keys clients of the robot read."""
        low = self._low_since is not None
        return {
            "voltage": round(self.voltage(), 4),
            "current": round(self.current, 4),
            "ext_power": False,
            "num_chargers": 0,
            "batteryType": "LiIon",
            "batteryLow": low,
            # the robot counts down to a shutdown once the battery is low, in [ms]; the twin never shuts down
            "batteryLowShutdownCounter": 0,
            "simulated": True,
        }

    def festoolcharger(self) -> dict[str, Any]:
        """``/data/festoolcharger``: arrays per battery slot (4), capacity [%], -1 for an empty slot."""
        pct = round(100 * self.charge)
        half = round(self.voltage() / 2, 3)
        return {
            "payload": {
                "accuConnected": [1, 1, 0, 0],
                "accuLoading": [0, 0, 0, 0],
                "capacities": [pct, pct, -1, -1],
                "voltages": [half, half, 0.0, 0.0],
            },
            "simulated": True,
        }

    def charger(self, number: int) -> dict[str, Any]:
        """``/data/chargerN``: a charger with nothing to charge (the twin never docks)."""
        return {
            "chargerNumber": number,
            "time": 0,
            "batteryVoltage": round(self.voltage(), 4),
            "chargingCurrent": 0.0,
            "bat1temp": 25.0,
            "bat2temp": 25.0,
            "state_number": 0,
            "state": "idle",
            "version": "twin",
        }


@dataclass
class IOState:
    """The I/O connector: digital/analog inputs (set by twin-only routes), outputs and relays (set by the
    robot's write routes), power output set point and current."""

    digital_in: list[bool] = field(default_factory=lambda: [False] * N_DIGITAL)
    analog_in: list[float] = field(default_factory=lambda: [0.0] * N_ANALOG)
    digital_out: list[bool] = field(default_factory=lambda: [False] * N_DIGITAL)
    relays: list[bool] = field(default_factory=lambda: [False] * N_RELAYS)
    power_output: float = 0.0

    def power_output_current(self) -> dict[str, float]:
        """``/data/poweroutputcurrent``: the twin's power output drives nothing; it draws 0.01 A per
        percent of set point, so a client sees its write take effect."""
        return {"current": round(0.01 * abs(self.power_output), 4)}

    def set_one(self, which: str, value: Any) -> None:
        """``/data/digitaloutput`` or ``/data/relay`` body ``{"num": i, "val": bool}``."""
        target = self.digital_out if which == "digitaloutput" else self.relays
        if not isinstance(value, dict) or set(value) != {"num", "val"}:
            raise ConfigError(f'/data/{which} body must be {{"num": i, "val": true|false}}, got {value!r}')
        num, val = value["num"], value["val"]
        if isinstance(num, bool) or not isinstance(num, int) or not 0 <= num < len(target):
            raise ConfigError(f"/data/{which} num must be an integer in [0, {len(target) - 1}], got {num!r}")
        if not isinstance(val, bool):
            raise ConfigError(f"/data/{which} val must be true or false, got {val!r}")
        target[num] = val

    def set_all(self, which: str, value: Any) -> None:
        """``/data/digitaloutputarray`` (8 booleans) or ``/data/relayarray`` (2 booleans)."""
        target = self.digital_out if which == "digitaloutputarray" else self.relays
        if (
            not isinstance(value, list)
            or len(value) != len(target)
            or not all(isinstance(v, bool) for v in value)
        ):
            raise ConfigError(f"/data/{which} body must be {len(target)} booleans, got {value!r}")
        target[:] = value

    def set_power(self, value: Any) -> None:
        """``/data/poweroutput`` body ``{"value": -100..100}``."""
        v = value.get("value") if isinstance(value, dict) else None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f'/data/poweroutput body must be {{"value": number}}, got {value!r}')
        if abs(v) > POWER_OUTPUT_RANGE:
            raise ConfigError(f"/data/poweroutput value must be in [-100, 100], got {v}")
        self.power_output = float(v)

    def set_inputs(self, value: Any) -> None:
        """Twin-only ``/twin/inputs`` body ``{"digital": [8 booleans], "analog": [8 numbers in V]}``."""
        if not isinstance(value, dict) or not set(value) <= {"digital", "analog"}:
            raise ConfigError(
                f'/twin/inputs body must be {{"digital": [...], "analog": [...]}}, got {value!r}'
            )
        d, a = value.get("digital"), value.get("analog")
        if d is not None and (
            not isinstance(d, list) or len(d) != N_DIGITAL or not all(isinstance(v, bool) for v in d)
        ):
            raise ConfigError(f"/twin/inputs digital must be {N_DIGITAL} booleans, got {d!r}")
        if a is not None:
            ok = isinstance(a, list) and len(a) == N_ANALOG
            ok = ok and all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and 0.0 <= v <= 10.0 for v in a
            )
            if not ok:
                raise ConfigError(f"/twin/inputs analog must be {N_ANALOG} numbers in [0, 10] V, got {a!r}")
        if d is not None:
            self.digital_in[:] = d
        if a is not None:
            self.analog_in[:] = [float(v) for v in a]


def controllerinfo(version: str) -> dict[str, Any]:
    """``/data/controllerinfo``: hardware and controller software versions (clients read ``payload``)."""
    return {"payload": {"hardware": HARDWARE_VERSION, "software": version}}


def imageversion(version: str) -> dict[str, str]:
    """``/data/imageversion``: the OS image version; the robot's string ends in a newline."""
    return {"version": f"twin {version}\n"}


SERVICES = ("restapid", "controld3", "camd2")
"""Daemons the twin stands in for, as ``/data/services`` lists them on a robot."""


def services() -> list[dict[str, Any]]:
    """``/data/services``: service groups with their entries."""
    return [{"name": "robotino-daemons", "services": [{"name": s, "active": True} for s in SERVICES]}]


def servicestatus(name: str) -> list[str]:
    """``/data/servicestatus/{name}``: status text records; unknown services are inactive."""
    state = "active (running, simulated by the twin)" if name in SERVICES else "inactive (dead)"
    return [f"{name}.service", f"Active: {state}"]


def sensorimage(distances: np.ndarray, bumper: bool, range_max: float, size: int = 240) -> bytes:
    """``/sensorimage``: a PNG of the robot seen from above, its nine IR rays and the bumper (red when
    pressed), like the robot's web page draws them. Needs Pillow (a dependency of matplotlib)."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (size, size), (255, 255, 255))
    d = ImageDraw.Draw(img)
    c, r = size / 2, size * 0.18
    d.ellipse([c - r, c - r, c + r, c + r], outline=(200, 0, 0) if bumper else (60, 60, 60), width=4)
    scale = (size / 2 - r - 4) / range_max
    for i, dist in enumerate(distances):
        a = 2 * math.pi * i / len(distances)  # sensor 1 ahead, counter-clockwise, 40° apart
        x0, y0 = c + r * math.cos(a), c - r * math.sin(a)
        L = r + float(dist) * scale
        d.line([x0, y0, c + L * math.cos(a), c - L * math.sin(a)], fill=(0, 90, 200), width=3)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()
