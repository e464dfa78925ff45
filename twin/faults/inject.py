"""Timed fault injection into a simulated robot: an observer of `twin.experiments.loop.Experiment`.

At the first PID-period sample with ``t >= fault.t`` (samples come before that period's PID update, so
the fault acts from that instant on), a wheel fault goes to the plant's ``set_fault`` (the physical
twin: brake, unpowered motor, torque limit, roller geometry; the kinematic plant: locked and worn) and a
sensor fault to `twin.robot.plants.TwinRobot.set_sensor_fault`. Onsets are thus quantised to the PID period;
the injected time recorded is the instant it took effect.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twin.errors import ConfigError
from twin.faults.kinds import SENSOR_KINDS, WHEEL_KINDS


@dataclass(frozen=True)
class InjectedFault:
    """A fault that took effect.

    Attributes:
        kind: The fault kind (`twin.faults.kinds.FAULT_KINDS`).
        wheel: Wheel 1..3, or None.
        t: When it took effect in [s] (the first PID sample at or after the configured onset).
        value: Its value, or None.
        t_config: The configured onset in [s].
    """

    kind: str
    wheel: int | None
    t: float
    value: float | None
    t_config: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "wheel": self.wheel,
            "t": self.t,
            "value": self.value,
            "t_config": self.t_config,
        }


class FaultInjector:
    """Applies configured faults (``[[faults]]`` tables, `twin.experiments.config.FaultConfig`) on time.

    Args:
        robot: A `twin.robot.plants.TwinRobot` (a real robot cannot be given faults).
        faults: The configured faults, any order.
        seed: Seed of the encoder-noise draws.
    """

    reads: frozenset[str] = frozenset()
    """It reads nothing of the robot (it acts on time)."""

    def __init__(self, robot: Any, faults: Any, seed: int = 0) -> None:
        from twin.robot.plants import TwinRobot

        if faults and not isinstance(robot, TwinRobot):
            raise ConfigError("faults can be injected only into a simulated robot (twin or kinematic plant)")
        self.robot = robot
        self.pending = sorted(faults, key=lambda f: f.t)
        self.seed = seed
        self.injected: list[InjectedFault] = []
        self.listeners: list[Any] = []
        """Callables ``f(InjectedFault)`` told of each fault as it takes effect (e.g. a recorder)."""

    def on_sample(self, s: Any) -> None:
        while self.pending and self.pending[0].t <= s.t + 1e-9:
            f = self.pending.pop(0)
            self.apply(f.kind, f.wheel, f.value)
            event = InjectedFault(f.kind, f.wheel, float(s.t), f.value, float(f.t))
            self.injected.append(event)
            for listener in self.listeners:
                listener(event)

    def apply(self, kind: str, wheel: int | None, value: float | None) -> None:
        """Give the robot the fault now (``wheel`` 1..3 or None)."""
        i = None if wheel is None else wheel - 1
        if kind in WHEEL_KINDS:
            self.robot.plant.set_fault(i, kind, value)
        elif kind in SENSOR_KINDS:
            self.robot.set_sensor_fault(kind, i, value, seed=self.seed + 7919 * (i or 0))
        else:
            raise ConfigError(f"unknown fault kind {kind!r}")

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        pass
