"""Plants the control stack can drive, and `TwinRobot`: a simulated plant + wheel PID behind the Robot face.

Plants (the ``--plant`` switch):
    twin       the physical MuJoCo twin (`twin.robot.sim.Twin`): rollers, contacts, friction, motor torque
    limits.
    kinematic  the paper's MATLAB plant (§3.2): the kinematics of Eqs. 1-10 driven by the identified
               first-order motors K/(τs + 1), K = 1, τ = 0.05 s. The motors are integrated exactly for a
               set point held over each period; the pose by exact arcs over 2 ms sub-steps.

Both offer the same wheel-level interface (`WheelPlant`): wheel speed set points in, pose, wheel speeds,
wheel angles and robot-style odometry out. `TwinRobot` adds the wheel-speed PID and J in front, so the
stack above it sees one `twin.robot.Robot` whether the plant is simulated or (elsewhere) real.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Collection
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin import kinematics
from twin._validate import choice, finite_vector, multiple_of, non_negative, positive
from twin.control.pid import PIDGains, WheelPID
from twin.errors import ConfigError
from twin.params import ROBOTINO4, RobotParams
from twin.robot import PLANTS
from twin.robot.sim import Odometry, Twin, WheelState, fault_with, quantise, wheel_index
from twin.types import MotorModel, Pose2D, Readings, WheelFaults


@runtime_checkable
class WheelPlant(Protocol):
    """A simulated robot at wheel level (implemented by `twin.robot.sim.Twin` and `KinematicPlant`)."""

    params: RobotParams
    control_period: float
    wheel_speed_limit: float
    capabilities: frozenset[str]
    """What the plant reports (`twin.types.CAPABILITIES`); gyro and motor_effort need their methods."""

    @property
    def time(self) -> float: ...
    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None: ...
    def step(self, wheel_speeds: np.ndarray) -> None: ...
    def pose(self) -> Pose2D: ...
    def wheel_speeds(self) -> np.ndarray: ...
    def wheel_angles(self) -> np.ndarray: ...
    def odometry(self) -> Pose2D: ...
    def distances(self) -> np.ndarray: ...
    def bumper(self) -> bool: ...
    def warnings(self) -> dict[str, int]: ...


class KinematicPlant(WheelState):
    """The paper's plant: kinematics + identified first-order motors, no physics.

    Per-wheel parameters and faults (`twin.params.WheelParams`, `twin.types.WHEEL_FAULTS`) act where
    kinematics can express them: ``radius_scale`` and ``worn`` change the radius wheel i rolls on,
    ``loop_gain`` and ``response_time`` its motor's K and τ;
    ``locked`` holds wheel i at rest (whatever its set point) and the robot moves as J⁻¹ of the rim
    speeds with that wheel's at 0, the no-slip answer (the physical twin gives it within 5 %). There is
    no torque, friction or slip here, so ``torque_limit``, ``kv``, ``roller_friction`` and ``weak`` are
    recorded and have no effect (on the twin a 50 % weaker motor changes only the transients), and a
    ``free`` wheel is refused: how the robot moves with an unpowered wheel is set by forces that this
    plant does not have (the twin's answer is not any least-squares projection of the two driven wheels).

    Args:
        params: Robot parameters (geometry, wheel speed limit, per-wheel radius scales, odometry model).
        control_period: Period a set point is held for in [s]; multiple of ``params.timestep``.
        motor_gain: K of the motor + embedded controller response [-] (paper: 1), all wheels; None: each
            wheel's `WheelParams.loop_gain`.
        motor_tau: τ of that response in [s] (paper: 0.05), all wheels; None: each wheel's
            `WheelParams.response_time` (nominal `RobotParams.motor_response_time`).
        wheel_radius: Nominal radius the wheels roll on in [m] (times each wheel's ``radius_scale``);
            defaults to the envelope radius the commands use.
    """

    capabilities = frozenset({"odometry", "wheels", "distances", "bumper", "truth"})

    def __init__(
        self,
        params: RobotParams = ROBOTINO4,
        *,
        control_period: float = 0.01,
        motor_gain: float | None = None,
        motor_tau: float | None = None,
        wheel_radius: float | None = None,
    ) -> None:
        self.params = params
        self.timestep = params.timestep
        positive("control_period", control_period)
        self.n_substeps = multiple_of("control_period", control_period, self.timestep, "timestep")
        self.control_period = self.n_substeps * self.timestep
        wheels = [params.wheel(i) for i in range(3)]
        self.motor_gain = np.array(
            [positive("motor_gain", w.loop_gain if motor_gain is None else motor_gain) for w in wheels]
        )
        # no ramp here: a wheel's own lag is its whole first-order response, nominally the identified τ
        nominal = params.motor_response_time
        taus = [nominal if w.response_time is None else w.response_time for w in params.wheels]
        self.motor_tau = np.array(
            [non_negative("motor_tau", t if motor_tau is None else motor_tau) for t in taus]
        )
        self.wheel_radius = positive("wheel_radius", wheel_radius or params.wheel_radius)
        self.wheel_speed_limit = params.wheel_speed_limit
        self._j_inv = kinematics.jacobian_inverse(params)
        self._odometry = Odometry.of(params)
        self._counts = params.odometry.encoder_counts_per_turn
        self._wheels = [params.wheel(i) for i in range(3)]
        self._faults = [WheelFaults() for _ in range(3)]
        self._a = np.array([math.exp(-self.timestep / t) if t > 0 else 0.0 for t in self.motor_tau])
        # wheel turn over one sub-step per unit of (speed - gain * set point), exact for the first-order lag
        self._b = np.array(
            [t * (1.0 - a) if t > 0 else 0.0 for t, a in zip(self.motor_tau, self._a, strict=True)]
        )
        self.reset()

    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """At rest at ``pose`` (x, y [m], θ [rad]); odometry restarts there. Wheels and faults stay."""
        p = finite_vector("pose", pose.as_array() if isinstance(pose, Pose2D) else pose, 3)
        self._pose = p.copy()
        self._odometry.reset(p, np.zeros(3))
        self._w = np.zeros(3)
        self._angles = np.zeros(3)
        self._command = np.zeros(3)
        self._t = 0.0
        self._steps = 0
        self._distance = 0.0

    @property
    def time(self) -> float:
        """Simulated time in [s]."""
        return self._t

    @property
    def motor_model(self) -> MotorModel:
        """The motors as the robot knows them (`twin.types.MotorModel`): each wheel's first order, no
        ramp, at its `WheelParams.loop_gain` (a ``motor_gain`` given here is a disturbance, e.g. a weak
        motor, which the wheel PID is to remove)."""
        return MotorModel(
            tuple(float(w.loop_gain) for w in self.params.wheels),  # type: ignore[arg-type]
            tuple(float(t) for t in self.motor_tau),  # type: ignore[arg-type]
            None,
        )

    def step(self, wheel_speeds: np.ndarray) -> None:
        """Hold wheel speed set points [rad/s] (limited to the motor limit) for one control period."""
        cmd = np.clip(
            finite_vector("wheel_speeds", wheel_speeds, 3), -self.wheel_speed_limit, self.wheel_speed_limit
        )
        self._command = cmd
        target = self.motor_gain * cmd
        turning = np.array([not f.locked for f in self._faults], dtype=float)
        target = target * turning
        self._w = self._w * turning
        r_true = self.wheel_radii()
        x0, y0 = self._pose[0], self._pose[1]
        for _ in range(self.n_substeps):
            dphi = target * self.timestep + (self._w - target) * self._b
            self._w = target + (self._w - target) * self._a
            self._angles += dphi
            d = self._j_inv @ (dphi * r_true)
            kinematics.integrate_arc(self._pose, d)
            # the odometry sees whole encoder counts (if it has any) and the gyro the true rotation
            self._odometry.update(quantise(self._angles, self._counts), self.timestep, float(d[2]))
        self._distance += math.hypot(self._pose[0] - x0, self._pose[1] - y0)
        self._steps += 1
        self._t = self._steps * self.control_period

    def pose(self) -> Pose2D:
        """Ground-truth pose, θ wrapped to (-π, π] like the twin's."""
        return Pose2D(float(self._pose[0]), float(self._pose[1]), float(kinematics.wrap_angle(self._pose[2])))

    def twist(self) -> np.ndarray:
        """Local twist [m/s, m/s, rad/s] from the current wheel speeds."""
        return self._j_inv @ (self._w * self.wheel_radii())

    def wheel_speeds(self) -> np.ndarray:
        """Wheel speeds [rad/s]."""
        return self._w.copy()

    def wheel_angles(self) -> np.ndarray:
        """Encoder angles [rad] (quantised to the encoder's counts if it has any)."""
        return quantise(self._angles.copy(), self._counts)

    def wheel_command(self) -> np.ndarray:
        """Set points of the last step after limiting [rad/s]."""
        return self._command.copy()

    def odometry(self) -> Pose2D:
        """Dead reckoning from the encoder angles with the odometry's radii and L (every 2 ms sub-step)."""
        p = self._odometry.pose
        return Pose2D(float(p[0]), float(p[1]), float(p[2]))

    def distances(self) -> np.ndarray:
        """No world to see: every IR sensor reads its maximum range [m] (nothing seen)."""
        return np.full(len(self.params.distance_sensor_angles_deg), self.params.distance_sensor_range[1])

    def bumper(self) -> bool:
        """Nothing to bump into."""
        return False

    def distance_travelled(self) -> float:
        """Path length since reset [m] (sampled every control period)."""
        return self._distance

    def warnings(self) -> dict[str, int]:
        """No solver, no warnings."""
        return {}

    # ------------------------------------------------------------------------------- wheels, faults
    def wheel_radii(self) -> np.ndarray:
        """Radius each wheel rolls on now in [m]."""
        return self.wheel_radius * np.array([self.wheel(i).radius_scale for i in range(3)])

    def set_fault(self, i: int, kind: str, value: float | None = None) -> None:
        """Give wheel ``i`` (0..2) a fault from now on; same kinds and values as
        `twin.robot.sim.Twin.set_fault`."""
        i = wheel_index(i)
        if kind == "free":
            raise ConfigError(
                "fault 'free' cannot be simulated on the kinematic plant (an unpowered wheel's motion is set "
                "by forces it does not model); use the twin plant"
            )
        self._faults[i] = fault_with(self._faults[i], kind, value)

    def clear_faults(self, i: int | None = None) -> None:
        """Heal wheel ``i`` (0..2), or all wheels when ``i`` is None."""
        for k in range(3) if i is None else (wheel_index(i),):
            self._faults[k] = WheelFaults()



def make_plant(
    name: str, control_period: float, params: RobotParams = ROBOTINO4, **twin_options: Any
) -> WheelPlant:
    """The plant called ``name`` (one of `PLANTS`) stepping at ``control_period`` [s].

    ``twin_options`` go to `twin.robot.sim.Twin` (``obstacles``, ``scene``, ``perturbation``, ...); the
    kinematic plant takes none.
    """
    choice("plant", name, PLANTS)
    if name == "twin":
        return Twin(params, control_period=control_period, **twin_options)
    if twin_options:
        raise ConfigError(f"the kinematic plant takes no {', '.join(sorted(twin_options))}")
    return KinematicPlant(params, control_period=control_period)


class TwinRobot:
    """A simulated plant with J and the wheel-speed PID in front: the `twin.robot.Robot` face of the twin.

    ``command(twist)`` sets the wheel speed references ``J twist / r`` (r the envelope radius), scaled down
    uniformly if a wheel would exceed its limit; ``advance(duration)`` runs the PID every ``pid.period``
    on the measured wheel speeds and steps the plant in between. The measured speeds are encoder-style:
    the angle each wheel turned over the last PID period divided by the period (see `twin.control.pid`).

    Args:
        plant: The simulated robot at wheel level (`Twin` or `KinematicPlant`).
        pid: The wheel-speed loops; its period must be a multiple of the plant's control period.
    """

    def __init__(self, plant: WheelPlant, pid: WheelPID | None = None) -> None:
        self.plant = plant
        self.params = plant.params
        self.pid = pid or WheelPID(0.05, limit=plant.wheel_speed_limit)
        motor = getattr(plant, "motor_model", None)
        if motor is not None:  # the PID's reference model is the plant's motors, wheel by wheel
            self.pid.follow(motor)
        self.steps_per_pid = multiple_of(
            "pid_period", self.pid.period, plant.control_period, "control_period"
        )
        self._w_ref = np.zeros(3)
        self._w_set = np.zeros(3)
        self._twist = np.zeros(3)
        self._phase = 0
        self._meas = np.zeros(3)
        self.limited_commands = 0
        self.timing = {"physics": 0.0, "pid": 0.0}
        self.capabilities: frozenset[str] = frozenset(plant.capabilities)
        self.clear_sensor_faults()
        self._angles = self._encoders()

    # ------------------------------------------------------------------------------------ Robot face
    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Plant at rest at ``pose``; PID and references cleared."""
        self.plant.reset(pose)
        self.pid.reset()
        self._w_ref = np.zeros(3)
        self._w_set = np.zeros(3)
        self._twist = np.zeros(3)
        self._phase = 0
        self._angles = self._encoders()
        self._meas = np.zeros(3)

    # ------------------------------------------------------------------------------- sensor faults
    def set_sensor_fault(
        self, kind: str, wheel: int | None = None, value: float | None = None, seed: int = 0
    ):
        """Give a sensor a fault from now on (`twin.faults.kinds.SENSOR_KINDS`; ``wheel`` 0..2).

        ``encoder_stuck``: wheel ``wheel``'s encoder angle freezes where it is (the PID then measures 0
        and the readings' angles stop); ``encoder_noise``: the speed the PID measures for that wheel (and
        ``wheel_measured``) gets zero-mean Gaussian noise of σ = ``value`` [rad/s], a new draw every PID
        period from a generator seeded with ``seed``; ``gyro_bias``: the gyro's yaw rate reads ``value``
        [rad/s] too high; ``ir_dead``: the IR sensors read their maximum range (nothing seen). The
        plant's own odometry keeps seeing the true wheel angles.
        """
        from twin.faults.kinds import SENSOR_KINDS, check_fault

        check_fault(kind, None if wheel is None else wheel + 1, 0.0, value, "sensor fault")
        if kind not in SENSOR_KINDS:
            raise ConfigError(f"{kind!r} is not a sensor fault; valid: {', '.join(SENSOR_KINDS)}")
        if kind == "encoder_stuck":
            self._stuck[wheel] = float(self.plant.wheel_angles()[wheel])
        elif kind == "encoder_noise":
            self._noise_sigma[wheel] = float(value)  # type: ignore[arg-type]
            self._rng = np.random.default_rng(seed)
            self._noise_next = self._rng.standard_normal(3) * self._noise_sigma
        elif kind == "gyro_bias":
            self._gyro_bias = float(value)  # type: ignore[arg-type]
        else:
            self._ir_dead = True

    def bypass_pid(self, i: int) -> None:
        """Run wheel ``i`` (0..2) open loop from now on: its set point is its reference (fault tolerance for
        a lying encoder; the motor's own speed loop still runs)."""
        self._bypass[wheel_index(i)] = True
        self._bypassed = True

    def set_wheel_gain(self, i: int, gain: float) -> None:
        """Scale wheel ``i``'s (0..2) speed references by ``gain`` from the next command on (e.g. 1 / (1 − f)
        for a wheel worn by a fraction f, so that it rolls the commanded rim speed)."""
        self._gain[wheel_index(i)] = positive("wheel gain", gain)

    def clear_sensor_faults(self) -> None:
        """Every sensor healthy again (and no wheel bypassed or rescaled)."""
        self._bypass = np.zeros(3, dtype=bool)
        self._bypassed = False  # any wheel bypassed (a flag: numpy's any() per PID period cost more)
        self._gain = np.ones(3)
        self._stuck: dict[int, float] = {}
        self._noise_sigma = np.zeros(3)
        self._noise_next = np.zeros(3)
        self._rng: np.random.Generator | None = None
        self._gyro_bias = 0.0
        self._ir_dead = False

    def _encoders(self) -> np.ndarray:
        """The encoder angles as read [rad] (stuck ones frozen)."""
        ang = self.plant.wheel_angles()
        for i, a in self._stuck.items():
            ang[i] = a
        return ang

    def command(self, twist: np.ndarray) -> None:
        """Local twist set point [m/s, m/s, rad/s], held until the next command."""
        tw = finite_vector("twist", twist, 3)
        w = kinematics.twist_to_wheel_speeds(tw, self.params)
        w, scale = kinematics.scale_to_limit(w, self.plant.wheel_speed_limit)
        if scale < 1.0:
            self.limited_commands += 1
        self._twist = tw
        self._w_ref = w * self._gain

    def set_wheel_reference(self, wheel_speeds: np.ndarray) -> None:
        """Wheel speed references [rad/s] directly (bypasses J; for identification)."""
        self._w_ref = finite_vector("wheel speed reference", wheel_speeds, 3)

    def advance(self, duration: float) -> None:
        """Simulate ``duration`` [s] (a multiple of the plant's control period) under the current command."""
        n = (
            0
            if duration == 0
            else multiple_of("duration", duration, self.plant.control_period, "control_period")
        )
        pc = _time.perf_counter
        for _ in range(n):
            if self._phase == 0:
                t0 = pc()
                angles = self._encoders()
                if self.pid.averaged:
                    self._meas = (angles - self._angles) / self.pid.period
                else:
                    self._meas = self.plant.wheel_speeds()
                    for i in self._stuck:
                        self._meas[i] = 0.0
                if self._rng is not None:
                    self._meas = self._meas + self._noise_next
                    self._noise_next = self._rng.standard_normal(3) * self._noise_sigma
                self._angles = angles
                self._w_set = self.pid.update(self._w_ref, self._meas)
                if self._bypassed:
                    self._w_set = np.where(self._bypass, self._w_ref, self._w_set)
                self.timing["pid"] += pc() - t0
            t0 = pc()
            self.plant.step(self._w_set)
            self.timing["physics"] += pc() - t0
            self._phase = (self._phase + 1) % self.steps_per_pid

    def odometry(self) -> Pose2D:
        """The robot-style odometry pose."""
        return self.plant.odometry()

    def time(self) -> float:
        """Simulated time since reset in [s]."""
        return self.plant.time

    def stop(self) -> None:
        """Zero twist set point (never raises)."""
        self._twist = np.zeros(3)
        self._w_ref = np.zeros(3)

    # ------------------------------------------------------------------------ what a simulation adds
    def truth(self) -> Pose2D:
        """Ground-truth pose."""
        return self.plant.pose()

    def wheel_reference(self) -> np.ndarray:
        """Wheel speed references [rad/s] the PID tracks (J twist / r)."""
        return self._w_ref.copy()

    def measured_wheel_speeds(self) -> np.ndarray:
        """The wheel speeds the PID last measured [rad/s] (mean over the PID period before its update)."""
        return self._meas.copy()

    def wheel_set_point(self) -> np.ndarray:
        """The PID's output, the set points sent to the motors [rad/s]."""
        return self._w_set.copy()

    def read(self, what: Collection[str] | None = None) -> Readings:
        """What the simulated robot reports now (`twin.types.Readings`): the capabilities in ``what``
        (None: all of them); the others are None, so a caller that needs only the pose skips the sensors.

        ``wheel_measured`` is the mean wheel speed over the PID period that ends now (the encoder reading
        the PID uses next); ``wheel_set_point`` the PID output being applied.
        """
        plant = self.plant
        if what is not None and set(what) <= {"odometry", "truth"}:  # the pose only: no sensor work
            return Readings(
                t=plant.time,
                odometry=plant.odometry() if "odometry" in what else None,
                truth=plant.pose() if "truth" in what else None,
            )
        return self._read_all(self.capabilities if what is None else what)

    def _read_all(self, what: Collection[str]) -> Readings:
        plant = self.plant
        ang = self._encoders()
        since = (self._phase or self.steps_per_pid) * plant.control_period
        has = self.capabilities & frozenset(what)  # a frozenset's frozenset is itself: no copy
        measured = (ang - self._angles) / since
        if self._rng is not None and self._phase == 0:  # the reading the PID takes next
            measured = measured + self._noise_next
        gyro = plant.gyro() if "gyro" in has else None
        if gyro is not None and self._gyro_bias:
            gyro = gyro + np.array([0.0, 0.0, self._gyro_bias])
        distances = plant.distances() if "distances" in has else None
        if distances is not None and self._ir_dead:
            distances = np.full_like(distances, self.params.distance_sensor_range[1])
        return Readings(
            t=plant.time,
            odometry=plant.odometry(),
            wheel_angles=ang,
            wheel_reference=self._w_ref.copy(),
            wheel_measured=measured,
            wheel_set_point=self._w_set.copy(),
            motor_effort=plant.motor_torques() if "motor_effort" in has else None,
            gyro=gyro,
            distances=distances,
            bumper=plant.bumper() if "bumper" in has else None,
            truth=plant.pose(),
        )


def make_robot(
    plant: str = "twin",
    *,
    pid_period: float = 0.05,
    control_period: float | None = None,
    gains: PIDGains | None = None,
    params: RobotParams = ROBOTINO4,
) -> TwinRobot:
    """A `TwinRobot` on the plant called ``plant``; the plant steps every ``control_period`` [s]
    (default: once per PID period, which must be a multiple of it)."""
    p = make_plant(plant, control_period or pid_period, params)
    return TwinRobot(p, WheelPID(pid_period, gains, limit=p.wheel_speed_limit))
