"""A fault monitor on what the real robot's REST API offers: the twist we command and the robot's
odometry (``/data/odometry``: pose and local twist, from its wheel encoders), plus a yaw-rate gyro where
the robot has one. No wheel set points, no motor torques, no ground truth.

Residual, per wheel i at every sample (the REST client polls at 20 Hz):

    r_i = J_i · ū − s · J_i · u_odo      [m/s]

J_i · ū is the commanded rim speed through the wheel loop's response, modelled as the motor controller's
set-point ramp (``ramp``, `RobotParams.wheel_acceleration_limit`, the three wheels scaled together) into a
first order with time constant ``tau`` [s] (the wheel PID + motor; `TAU` from fault-free runs on the
twin); u_odo is the odometry's twist; s = r / r_odo corrects the odometry's assumed wheel radius (0.060 m
against the 0.0625 m envelope the commands use). A wheel that does not follow its command (locked, free,
stuck encoder) shows in its own r_i (over a link with delays, J_i ū is the nearest of its values between
the oldest command the reading may reflect and now, each value the band between the responses to every
command taken at its send time and at its acknowledgement (`RemoteMonitor.command`): a late command or
reading is not a fault); ``|r_i| >
threshold + rel · |J_i ū|`` on ``confirm`` consecutive samples confirms it. Kind: with a gyro,
``encoder_stuck`` when the gyro sees the wheel turn as commanded while the odometry does not (the same
ratio ρ as `twin.faults.diagnosis`); else ``locked`` when the odometry sees the wheel at rest (<
`STILL_RIM`), ``free`` otherwise (a weak or free motor cannot be told apart without torques).

On the twin the odometry comes from the plant's true encoder angles, so a stuck encoder (injected in
front of the PID) reaches this monitor only through its effect: the PID winds that wheel up, and it is
reported as ``free``; on the real robot the odometry would read the stuck encoder too.

For `twin mirror`: call `RemoteMonitor.update` with each reply (``t`` the robot's time [s], the command
in effect, the odometry's local twist, the gyro's yaw rate or None); ``detections`` holds the results.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin import kinematics
from twin.faults.diagnosis import Detection
from twin.params import ROBOTINO4, RobotParams

TAU = 0.1
"""[s] command-to-wheel-speed time constant of the wheel loop behind the controller's ramp at the paper's
rates (PID kp 0.5, ki 8 /s at 0.05 s on the ramped motor; a command waits up to a PID period). Fault-free
residual peaks on the twin's lemniscate (seeds 5-7): 0.088-0.1 m/s, against 0.115-0.117 at 0.07 s.
Without modelling the ramp the residual reached 0.157 m/s and confirmed false alarms."""
SERVED_TAU = 0.03
"""[s] the same for the served twin (`twin serve`: PID at 10 ms), which `twin mirror` watches: the largest
fault-free excess over a 4 s mirror run from rest 0.015 m/s, against 0.037 at 0.05 s and 0.07-0.1 at
0.085-0.1 s (the start's 0.25 m/s step, which the ramp takes in 0.09 s, crossed the threshold)."""
THRESHOLD = 0.06
"""[m/s] rim-speed residual beyond the relative part that counts. On fault-free twin runs with the
paper's injected error single samples reach 0.12 m/s (the MPC's command steps), never `CONFIRM` in a
row; a locked or free wheel gives 0.2-0.6 m/s."""
REL = 0.1
"""Relative part of the threshold, × the wheel's commanded rim speed (command steps, slip)."""
CONFIRM = 3
"""Consecutive samples (0.15 s at 20 Hz)."""
MAX_LATENCY = 1.0
"""[s] the longest a reading may lag its command (`RemoteMonitor.update`'s ``since``); kept history."""
STILL_RIM = 0.01
"""[m/s] the odometry sees a wheel at rest below this rim speed."""


class _WheelResponse:
    """The wheel loop's response (ramp, then first order) to a command stream, each command from its time."""

    def __init__(self) -> None:
        self.t: float | None = None
        self.target = np.zeros(3)  # the commanded rim speeds [m/s]
        self.rim = np.zeros(3)  # the ramped set point [m/s]
        self.u = np.zeros(3)  # the lagged rim speeds [m/s]
        self.pending: deque[tuple[float, np.ndarray]] = deque()

    def run_to(self, t: float, m: RemoteMonitor) -> np.ndarray:
        """Integrate through the commands due by ``t`` [s]; returns the rim speeds at ``t`` [m/s]."""
        if self.t is None:
            self.t = min(t, self.pending[0][0]) if self.pending else t
        while self.pending and self.pending[0][0] <= t:
            tc, target = self.pending.popleft()
            self._advance(tc, m)
            self.target = target
        self._advance(t, m)
        return self.u

    def _advance(self, t: float, m: RemoteMonitor) -> None:
        assert self.t is not None
        dt = max(0.0, t - self.t)
        self.t = max(self.t, t)
        target = self.target
        if m.ramp is not None:  # the motor controller's ramp, the three wheels scaled together
            d = target - self.rim
            big = float(np.max(np.abs(d)))
            dv = m.ramp * m.params.wheel_radius * dt
            target = self.rim + (d if big <= dv else d * (dv / big))
        self.rim = target
        a = math.exp(-dt / m.tau) if m.tau > 0 else 0.0
        self.u = target + (self.u - target) * a


@dataclass
class RemoteMonitor:
    """Wheel-fault monitor on commanded twist, odometry and (optionally) gyro (module docstring).

    Attributes:
        params: Robot geometry and radii.
        tau, threshold, rel, confirm: See the module constants.
        ramp: The motor controller's set-point ramp in [rad/s²] at the wheel (None: none).
        detections: Confirmed faults, in order.
    """

    params: RobotParams = ROBOTINO4
    tau: float = TAU
    ramp: float | None = ROBOTINO4.wheel_acceleration_limit
    threshold: float = THRESHOLD
    rel: float = REL
    confirm: int = CONFIRM

    def __post_init__(self) -> None:
        self._j = kinematics.jacobian(self.params)
        self._scale = self.params.wheel_radius / self.params.odometry_wheel_radius
        self._yaw = 1.0 / (3.0 * self.params.wheel_distance)
        self.reset()

    def reset(self) -> None:
        """Forget everything."""
        self._t: float | None = None
        self._early = _WheelResponse()
        self._late = _WheelResponse()
        self._count = [0, 0, 0]
        self._onset = [0.0, 0.0, 0.0]
        self._win: list[list[tuple[float, float, float]]] = [[], [], []]
        self._faulty: set[int] = set()
        self.detections: list[Detection] = []
        self.peak = 0.0
        """Largest |r_i| − rel · |J_i ū| seen [m/s] (calibration)."""
        self.last = np.full(3, math.nan)
        self._hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def command(self, earliest: float, latest: float, command: Any) -> None:
        """A twist command [m/s, m/s, rad/s] that reached the robot at some time in [earliest, latest] [s]
        (over a link: its send time and its acknowledgement); give them in the order they were sent.
        The expected rim speeds are then the band between the two responses, each integrated through
        every command at its time, so neither a command delivered late nor one taking effect between two
        readings is a wheel off its command."""
        target = self._j @ np.asarray(command, dtype=float)
        self._early.pending.append((float(earliest), target))
        self._late.pending.append((float(max(earliest, latest)), target))

    def update(
        self,
        t: float,
        command: Any,
        odometry_twist: Any,
        gyro_z: float | None = None,
        since: float | None = None,
    ) -> list[Detection]:
        """One reply: returns the detections confirmed now.

        ``command``: the twist in effect over the interval since the previous reply, or None when the
        commands are given with `command` (with the times they reached the robot).
        ``since`` [s]: the earliest time whose command the reading may reflect (its request's send time
        less the command link's round trip); the residual is then taken to the nearest expected rim speed
        over [since, t], so a late command or a late reading is not a wheel off its command. None: t.
        """
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        if command is not None:
            self.command(t - dt, t - dt, command)
        self._t = t
        early, late = self._early.run_to(t, self), self._late.run_to(t, self)
        lo, hi = np.minimum(early, late), np.maximum(early, late)
        rim_odo = self._scale * (self._j @ np.asarray(odometry_twist, dtype=float))
        start = t if since is None else min(since, t)
        hist = self._hist
        while hist and hist[0][0] < start - MAX_LATENCY:
            hist.popleft()
        hist.append((t, lo, hi))
        band = [(b_lo, b_hi) for tt, b_lo, b_hi in hist if tt >= start] or [(lo, hi)]
        low = np.min([b[0] for b in band], axis=0)
        high = np.max([b[1] for b in band], axis=0)
        rim_cmd = np.clip(rim_odo, low, high)
        r = rim_cmd - rim_odo
        self.last = r
        new: list[Detection] = []
        for i in range(3):
            excess = abs(r[i]) - self.rel * abs(rim_cmd[i])
            self.peak = max(self.peak, excess)
            if excess > self.threshold:
                if self._count[i] == 0:
                    self._onset[i] = t - dt
                    self._win[i] = []
                self._count[i] += 1
                yaw_res = math.nan if gyro_z is None else gyro_z - self._scale * float(odometry_twist[2])
                self._win[i].append((float(r[i]), float(rim_odo[i]), yaw_res))
                if self._count[i] == self.confirm and i + 1 not in self._faulty:
                    new.append(self._confirm(i, t))
            else:
                self._count[i] = 0
        return new

    def _confirm(self, i: int, t: float) -> Detection:
        win = np.array(self._win[i])
        r, rim, yaw = win[:, 0], win[:, 1], win[:, 2]
        still = abs(rim[-1]) < STILL_RIM
        kind, why = (
            ("locked", "odometry sees the wheel at rest") if still else ("free", "wheel off its command")
        )
        if not np.any(np.isnan(yaw)):
            rho = yaw / (self._yaw * r)  # a lying encoder: the gyro sees the missing rim speed r / (3L)
            if np.all((rho > 0.5) & (rho < 2.0)):
                kind, why = (
                    "encoder_stuck",
                    f"gyro sees the wheel turn, odometry does not (ρ ≈ {rho.mean():.2f})",
                )
        d = Detection(kind, i + 1, float(t), float(self._onset[i]), None, f"REST monitor: {why}")
        self._faulty.add(i + 1)
        self.detections.append(d)
        return d
