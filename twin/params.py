"""Robot parameters of the Festo Robotino 4: the one source of truth.

Every number the package needs about the robot lives here. ``twin.robot.sim.load_spec`` writes them into the
MJCF at load time (masses, inertias, wheel poses from L and α, the rollers from the radius and the counts,
motors, sensor sites, timestep), so the numbers in ``twin/assets/robotino4.xml`` are placeholders that
only keep the file loadable on its own; ``tests/test_model.py`` compiles changed parameters and checks
that the model has them.

Sources: Festo's Robotino 4 documentation (geometry, mass, gear 32 : 1, 3000 rpm), the paper's Eq. 6
(α, L) and §3.1.2 (motor response τ = 0.05 s); the roller layout: `RobotParams.roller_half_length`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from twin.errors import ConfigError
from twin.schema import Section, param
from twin.types import MotorModel


class WheelParams(Section):
    """Departures of one wheel from the robot's nominal wheel (the per-wheel parameters).

    A field left at None takes the robot's nominal value (`RobotParams`), so the nominal numbers exist
    once. `RobotParams.wheel` resolves them. In an experiment these are the ``[[robot.wheels]]`` tables.

    Attributes:
        radius_scale: Factor on the roller envelope radius this wheel rolls on [-] (0.9 = a wheel 10 %
            small, e.g. worn); the commands keep using the nominal radius.
        roller_friction: Sliding friction coefficient of this wheel's roller-floor contacts [-]; None is
            MuJoCo's mix of the roller's and the floor's coefficients (the larger of the two).
        torque_limit: Motor shaft torque limit in [N m]; None: `RobotParams.motor_torque_limit`.
        kv: Gain of the motor's velocity servo at the motor shaft in [N m s/rad]; None:
            `RobotParams.motor_kv`.
        loop_gain: Steady-state gain K of this wheel's speed loop [-]: the wheel settles at K times its
            commanded speed (a drive whose speed scaling is off, e.g. a wrong gear constant in its
            rad/s-to-rpm conversion); the encoders read the speed the wheel reaches.
        response_time: Time constant τ of this wheel motor's first-order lag in [s]. On the twin it sits
            behind the motor controller's set-point ramp (None: `RobotParams.motor_lag`, 5 ms; ramp and
            lag together identify as the paper's τ = 0.05 s); on the kinematic plant, which has no ramp,
            it is the whole first-order response (None: `RobotParams.motor_response_time`). The motor's
            servo reaches ``loop_gain`` × its set point, and the wheel PID's reference model and the
            fault diagnosis follow each wheel's own motor (`twin.types.MotorModel`).
    """

    PATH = "robot.wheels[]"

    radius_scale: float = param(1.0, lo=0.5, hi=1.5, doc="factor on the roller envelope radius (worn < 1)")
    roller_friction: float | None = param(
        None, kind="float", lo=0.0, hi=10.0, optional=True, doc="roller-floor sliding friction"
    )
    torque_limit: float | None = param(
        None, kind="float", unit="N m", lo=0.0, hi=10.0, optional=True, doc="motor shaft torque limit"
    )
    kv: float | None = param(
        None, kind="float", unit="N m s/rad", lo=0.0, hi=10.0, optional=True, doc="motor servo gain"
    )
    loop_gain: float = param(
        1.0, lo=0.5, hi=1.5, doc="wheel loop's steady-state gain K: reached / commanded wheel speed"
    )
    response_time: float | None = param(
        None, kind="float", unit="s", lo=0.001, hi=1.0, optional=True,
        doc="motor lag τ (twin: behind the ramp, None: robot.motor_lag 5 ms; kinematic plant: 0.05 s)",
    )

    def changed(self, **values: float | None) -> WheelParams:
        """A copy with the given fields set; None leaves a field as it is."""
        return self.replace(**{k: v for k, v in values.items() if v is not None})


ODOMETRY_HEADINGS = ("wheels", "gyro")
"""Where the odometry's heading comes from (`OdometryParams.heading`)."""


class OdometryParams(Section):
    """The robot's own dead reckoning: what it assumes about its wheels, and its gyro.

    The odometry integrates ``J_odo⁻¹ · (r_odo,i · Δφi)`` over each control period, with ``J_odo`` built
    from the robot's wheel angles and the wheel distance given here (exact arcs, `twin.kinematics`).
    With ``heading = "gyro"`` the rotation of each period is the gyroscope's instead of the wheels'
    (``Δθ = gyro_scale · Δθ_true + gyro_bias · Δt``) and the wheels' translation is integrated along that
    heading, so L no longer enters the pose. This is how the robot combines the two: the Robotino 3/4 has
    a gyroscope (MPU6050) on its internal I/O board; Robotino OS zeroes its bias 500 ms after all three
    encoders read zero and corrects its scale, whose error is up to ±2 % (360° read as 353°), with the
    ``gyrocal`` program (OpenRobotino wiki, "MPU6050", wiki.openrobotino.org). Robotino OS's own sources
    are not public; the combination modelled here (yaw from the gyro, translation from the wheels rotated
    by that yaw, wheel yaw only as a fall-back) is the one of the Fawkes Robotino driver's ``calc``
    odometry mode (carologistics/fawkes-robotino, ``src/plugins/robotino/act_thread.cpp``).
    In an experiment this is the ``[robot.odometry]`` table.

    Attributes:
        wheel_radii: Radius each wheel is assumed to roll on in [m]; None: three times
            `RobotParams.odometry_wheel_radius` (0.060 m, the robot's drive configuration).
        wheel_distance: Centre-to-wheel distance L the odometry assumes in [m]; None: the robot's L.
        encoder_counts_per_turn: Encoder counts per wheel turn (motor counts × gear); the angles the
            odometry sees are quantised to them. None: no quantisation (the Robotino 4's encoder
            resolution is not given in the documentation this package draws on).
        heading: ``wheels``: the rotation from the wheels through J_odo⁻¹ (today's default);
            ``gyro``: from the gyroscope, as above.
        gyro_scale: Factor the gyro reads the true rotation with [-] (1 ± 0.02 uncalibrated).
        gyro_bias: Residual gyro offset in [rad/s] (after the at-rest zeroing).
    """

    PATH = "robot.odometry"

    wheel_radii: tuple[float, float, float] | None = param(
        None, kind="vector", size=3, unit="m", lo=0.01, hi=0.2, optional=True,
        doc="radius each wheel is assumed to roll on (None: 0.060 m)",
    )
    wheel_distance: float | None = param(
        None, kind="float", unit="m", lo=0.05, hi=0.5, optional=True, doc="L the odometry assumes"
    )
    encoder_counts_per_turn: int | None = param(
        None, kind="int", lo=1, hi=10**9, optional=True, doc="encoder counts per wheel turn (None: exact)"
    )
    heading: str = param("wheels", choices=ODOMETRY_HEADINGS, doc="rotation from the wheels or the gyro")
    gyro_scale: float = param(1.0, lo=0.8, hi=1.2, doc="gyro scale factor on the true rotation")
    gyro_bias: float = param(0.0, unit="rad/s", lo=-0.1, hi=0.1, doc="residual gyro offset")


@dataclass(frozen=True)
class RobotParams:
    """Physical and kinematic parameters of a Robotino 4, SI units throughout.

    Attributes:
        wheel_angles_deg: Wheel directions α1..α3 from the robot's local X axis in [deg] (paper Eq. 6).
        wheel_distance: Centre-to-wheel distance L in [m].
        wheel_radius: Outer radius of the omni wheel's roller envelope in [m]; this is the radius the
            rollers actually roll on, so the twin's commands use it.
        odometry_wheel_radius: Nominal radius the robot's own odometry assumes in [m] (rw = 0.06).
        gear_ratio: Motor-to-wheel reduction (32 : 1).
        motor_speed_limit_rpm: Motor shaft speed limit in [rpm].
        motor_torque_limit: Motor shaft torque limit in [N m] (wheel torque = gear_ratio × this).
        motor_kv: Gain of the motor's velocity servo at the motor shaft in [N m s / rad].
        motor_response_time: Time constant of the motor's response to a set-point step as identified
            on the robot in [s] (paper §3.1.2: τ = 0.05 s for a 1000 rpm step); the first-order model
            the wheel PID's reference model and the kinematic plant use. The twin does not filter with
            it: its motor is the controller's ramp (`wheel_acceleration_limit`) into `motor_lag`, which
            `twin identify-motor` identifies as K = 1.010, τ = 0.052 s (first-order fit residual 5.4 %).
        motor_lag: Time constant of the first-order lag between the ramped set point and the motor's
            velocity servo in the twin in [s] (the motor's current loop and the controller's filtering).
            Behind the 12000 rpm/s ramp, 5 ms reproduces the paper's identified τ = 0.05 s (a 1000 rpm
            step is ramped over 83 ms, 63 % at 52 ms); 10 ms identified as 0.055 s, 50 ms as 0.077 s.
            Without the ramp (the twin before) 0.05 s was the whole response.
        motor_armature: Reflected rotor + gearbox inertia at the wheel hinge in [kg m²].
        base_mass: Mass of the chassis body alone in [kg].
        base_inertia: Principal inertia of the chassis about its centre of mass (Ixx, Iyy, Izz) in [kg m²].
        base_com_height: Height of the chassis centre of mass above the floor in [m].
        wheel_hub_mass: Mass of one wheel hub without rollers in [kg].
        wheel_hub_inertia: Principal inertia of a wheel hub (radial, radial, axial) in [kg m²].
        roller_mass: Mass of one passive roller in [kg].
        roller_rows: Number of staggered roller rows per wheel.
        rollers_per_row: Rollers in each row.
        roller_radius: Capsule radius of a roller in [m].
        roller_damping: Viscous friction of a roller's hinge in [N m s/rad].
        roller_armature: Added inertia of a roller about its axle in [kg m²] (keeps the light rollers'
            dynamics well conditioned).
        roller_row_offset: Distance of each roller row from the wheel's plane along the axle in [m].
        roller_friction: Sliding friction coefficient of the roller geoms [-] (the contact takes the
            larger of this and the floor's, see `WheelParams.roller_friction`).
        body_radius: Chassis radius in [m].
        body_height: Chassis height above the floor in [m].
        bumper_radius: Radius of the bumper strip around the chassis foot in [m].
        bumper_span: (bottom, top) of the bumper strip above the floor in [m]; the chassis starts at its top.
        distance_sensor_angles_deg: Directions of the nine IR distance sensors in [deg].
        distance_sensor_range: (min, max) range of a distance sensor in [m].
        timestep: Physics timestep in [s].
        wheel_acceleration_limit: Ramp of the wheel speed set points in [rad/s²], as the robot's motor
            controller ramps them (None: no ramp, the set point steps). Robotino OS's I/O daemon
            (``rec::robotino3::iocom::IOCom``) sends the Robotino 3/4 I/O board motor acceleration
            limits of ±12000 rpm/s at the motor shaft by default (parameters ``Motor<n>/minaccel``,
            ``Motor<n>/maxaccel``): 12000 rpm/s / 32 = 39.3 rad/s² at the wheel, 2.45 m/s² at the rim,
            0 → 3000 rpm in 0.25 s. It is consistent with the paper's identification (§3.1.2): a
            1000 rpm step ramped over 83 ms passes 63 % at 52 ms, which a first order reads as
            τ = 0.05 s (with `motor_lag` behind it `twin identify-motor` gives K = 1.010,
            τ = 0.052 s). `twin.robot.sim.Twin` ramps every physics step and scales the three wheels'
            change together, so the robot keeps the commanded direction while it accelerates. It takes
            the start-up wheel spin from 65 % to 3 % and the wheels' time off the floor from 0.21 % to 0
            (`benchmarks/bench_physics_quality.py`).
        body_contact_solref: MuJoCo solref (time constant [s], damping ratio [-]) of the bumper strip's
            and the chassis' contacts with the world (walls, obstacles, other robots). The Robotino's
            bumper is a rubber switching strip around the chassis foot, 3.5 mm proud of the chassis
            here (`bumper_radius` − `body_radius`). MuJoCo's default (0.02 s, 1; solimp 0.9, 0.95,
            1 mm) made it a hard stop compressed by 0.2-0.5 mm, which the robot's sub-millimetre
            rocking while it pushes opened and closed (94 bumper toggles in 2 s against a wall on a
            μ 0.3 floor, 18 on the nominal floor: `benchmarks/bench_physics_quality.py`). 0.05 s at
            damping ratio 2 (overdamped, no bounce) with `body_contact_solimp` compresses it by
            about 1 mm under the 35 N a μ 0.3 floor lets the wheels push with and 2.6 mm under the
            full 110 N, so it stays closed and the chassis behind it stays clear of the wall (32 and 0
            toggles; on μ 0.3 the rest is the slipping wheels' hop, a quarter of the samples with a
            wheel off the floor). The roller-floor contacts keep their own 0.0125 s
            (`twin/assets/robotino4.xml`).
        body_contact_solimp: MuJoCo solimp (dmin, dmax, width [m]) of the same contacts: the impedance
            rises from 0.3 at first touch to 0.95 at 3 mm of compression, a strip that is soft at
            first and stiffens as it is squeezed (the rubber profile's progressive stiffness).
        wheels: Per-wheel departures from the nominal wheel, wheels 1..3 (`WheelParams`).
        odometry: The robot's odometry model (`OdometryParams`).
        com_offset: Offset (x, y) of the chassis centre of mass from the robot's centre, in the robot's
            frame (x forward) in [m] (a payload or battery off centre); the wheels' masses stay put.
        camera_position: Optical centre of the robot's camera (``/cam0``) in [m]: ahead of the robot's
            centre, to its left, above the floor. The Robotino's camera is a USB webcam on the front of
            the chassis' top plate, looking ahead; (0.11, 0, 0.303) m and level are where Cyberbotics'
            Webots model puts it (``Robotino3Webcam.proto``: a Camera at 0.11 m ahead of the centre and
            0.303 m up, rotated to look along the robot's x; Webots models the Robotino 3, whose chassis
            the Robotino 4 shares). The bracket is adjustable on a real robot: measure yours, set these.
        camera_pitch_deg: Tilt of the camera's optical axis above the horizontal in [deg] (negative:
            looking down); 0 as in the Webots model.
        camera_fovy_deg: Vertical field of view of the camera in [deg]. That model's camera is a Logitech
            HD Pro Webcam C920, 78° diagonal on its 16:9 sensor (Logitech's data sheet), i.e. 70.4° ×
            43.3°; taken for the 4:3 image too (a 4:3 mode crops the sides of the 16:9 sensor; Logitech
            does not give the 4:3 modes' field).
        camera_resolution: Width and height of the camera's image in [px] for the marker fixes
            (`twin.estimation.markers`): 640 × 480, a 4:3 mode the C920 streams at 30 fps (Logitech's data
            sheet
            lists 640 × 480 among its modes). With 43.3° vertical that is a focal length of 604 px and
            55.9° horizontally. ``/cam0`` serves the same camera at `twin.robot.camera.SIZE`.
        camera_frame_rate: Frames per second the camera delivers in [1/s] (the C920's 30 fps). The
            twin renders only the frames the marker estimator uses (`MarkerParams.fix_rate`).
    """

    wheel_angles_deg: tuple[float, float, float] = (60.0, 180.0, 300.0)
    wheel_distance: float = 0.1825
    wheel_radius: float = 0.0625
    odometry_wheel_radius: float = 0.060
    gear_ratio: float = 32.0
    motor_speed_limit_rpm: float = 3000.0
    motor_torque_limit: float = 0.13
    motor_kv: float = 0.01
    motor_response_time: float = 0.05
    motor_lag: float = 0.005
    motor_armature: float = 0.003
    base_mass: float = 18.08
    base_inertia: tuple[float, float, float] = (0.330, 0.330, 0.464)
    base_com_height: float = 0.10
    wheel_hub_mass: float = 0.40
    wheel_hub_inertia: tuple[float, float, float] = (0.0005, 0.0005, 0.0008)
    roller_mass: float = 0.01
    roller_rows: int = 2
    rollers_per_row: int = 12
    roller_radius: float = 0.0125
    roller_row_offset: float = 0.012
    roller_damping: float = 1e-4
    roller_armature: float = 1e-6
    roller_friction: float = 0.9
    body_radius: float = 0.2265
    body_height: float = 0.28
    bumper_radius: float = 0.230
    bumper_span: tuple[float, float] = (0.03, 0.07)
    distance_sensor_angles_deg: tuple[float, ...] = field(default=tuple(40.0 * n for n in range(9)))
    distance_sensor_range: tuple[float, float] = (0.04, 0.30)
    timestep: float = 0.002
    wheel_acceleration_limit: float | None = 12000.0 * 2.0 * math.pi / 60.0 / 32.0
    body_contact_solref: tuple[float, float] = (0.05, 2.0)
    body_contact_solimp: tuple[float, float, float] = (0.3, 0.95, 0.003)
    wheels: tuple[WheelParams, WheelParams, WheelParams] = (WheelParams(), WheelParams(), WheelParams())
    odometry: OdometryParams = field(default_factory=OdometryParams)
    com_offset: tuple[float, float] = (0.0, 0.0)
    camera_position: tuple[float, float, float] = (0.11, 0.0, 0.303)
    camera_pitch_deg: float = 0.0
    camera_fovy_deg: float = 43.3
    camera_resolution: tuple[int, int] = (640, 480)
    camera_frame_rate: float = 30.0

    def __post_init__(self) -> None:
        if len(self.wheels) != 3 or not all(isinstance(w, WheelParams) for w in self.wheels):
            raise ConfigError(f"wheels must be three WheelParams, got {self.wheels!r}")
        if not isinstance(self.odometry, OdometryParams):
            raise ConfigError(f"odometry must be OdometryParams, got {self.odometry!r}")
        if len(self.wheel_angles_deg) != 3:
            raise ConfigError(f"wheel_angles_deg must be 3 numbers, got {self.wheel_angles_deg!r}")
        for name in (
            "wheel_distance",
            "wheel_radius",
            "roller_radius",
            "base_mass",
            "timestep",
            "motor_torque_limit",
            "motor_kv",
            "motor_lag",
            "gear_ratio",
            "body_radius",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        ramp = self.wheel_acceleration_limit
        if ramp is not None and (isinstance(ramp, bool) or not math.isfinite(ramp) or ramp <= 0):
            raise ConfigError(f"wheel_acceleration_limit must be None or a finite number > 0, got {ramp!r}")
        for name, size in (("body_contact_solref", 2), ("body_contact_solimp", 3)):
            v = getattr(self, name)
            ok = all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in v)
            if len(v) != size or not ok:
                raise ConfigError(f"{name} must be {size} finite numbers > 0, got {v!r}")
        c = self.com_offset
        if len(c) != 2 or not all(
            isinstance(v, (int, float)) and math.isfinite(v) and abs(v) < self.body_radius for v in c
        ):
            raise ConfigError(f"com_offset must be 2 finite numbers within the chassis radius [m], got {c!r}")
        cam = self.camera_position
        finite = all(isinstance(v, (int, float)) and math.isfinite(v) for v in cam)
        if len(cam) != 3 or not finite or cam[2] <= 0:
            raise ConfigError(f"camera_position must be 3 finite numbers [m], the height > 0, got {cam!r}")
        if not -90.0 <= self.camera_pitch_deg <= 90.0:
            raise ConfigError(f"camera_pitch_deg must be in [-90, 90], got {self.camera_pitch_deg!r}")
        if not 1.0 <= self.camera_fovy_deg <= 170.0:
            raise ConfigError(f"camera_fovy_deg must be in [1, 170], got {self.camera_fovy_deg!r}")
        res = self.camera_resolution
        if len(res) != 2 or not all(isinstance(v, int) and 16 <= v <= 4096 for v in res):
            raise ConfigError(f"camera_resolution must be 2 integers in [16, 4096] [px], got {res!r}")
        if not 0.0 < self.camera_frame_rate <= 1000.0:
            raise ConfigError(f"camera_frame_rate must be in (0, 1000] [1/s], got {self.camera_frame_rate!r}")
        if not 0 < self.roller_radius < self.wheel_radius:
            raise ConfigError(
                f"roller_radius must be in (0, wheel_radius = {self.wheel_radius}), got {self.roller_radius}"
            )

    def motor_model(self) -> MotorModel:
        """The twin's motors (`twin.types.MotorModel`): the controller's ramp into each wheel's lag,
        settling at its loop gain."""
        ws = [self.wheel(i) for i in range(3)]
        return MotorModel(
            tuple(float(w.loop_gain) for w in ws),  # type: ignore[arg-type]
            tuple(float(w.response_time) for w in ws),  # type: ignore[arg-type]
            self.wheel_acceleration_limit,
        )

    def wheel(self, i: int) -> WheelParams:
        """Wheel ``i``'s (0, 1 or 2) parameters with every None replaced by the robot's nominal value."""
        w = self.wheels[i]
        return WheelParams(
            radius_scale=w.radius_scale,
            roller_friction=w.roller_friction,
            torque_limit=self.motor_torque_limit if w.torque_limit is None else w.torque_limit,
            kv=self.motor_kv if w.kv is None else w.kv,
            loop_gain=w.loop_gain,
            response_time=self.motor_lag if w.response_time is None else w.response_time,
        )

    def with_wheel(self, i: int, **changes: float | None) -> RobotParams:
        """A copy with wheel ``i``'s (0, 1 or 2) `WheelParams` fields changed."""
        if i not in (0, 1, 2):
            raise ConfigError(f"wheel index must be 0, 1 or 2, got {i!r}")
        wheels = list(self.wheels)
        wheels[i] = replace(wheels[i], **changes)
        return replace(self, wheels=tuple(wheels))

    @property
    def wheel_radii(self) -> np.ndarray:
        """Envelope radius each wheel really rolls on in [m] (nominal × `WheelParams.radius_scale`)."""
        return self.wheel_radius * np.array([w.radius_scale for w in self.wheels])

    @property
    def odometry_wheel_radii(self) -> np.ndarray:
        """Radius the odometry assumes for each wheel in [m]."""
        r = self.odometry.wheel_radii
        return np.full(3, self.odometry_wheel_radius) if r is None else np.asarray(r, dtype=float)

    @property
    def odometry_wheel_distance(self) -> float:
        """The wheel distance L the odometry assumes in [m]."""
        L = self.odometry.wheel_distance
        return self.wheel_distance if L is None else float(L)

    @property
    def wheel_angles(self) -> np.ndarray:
        """Wheel directions α1..α3 in [rad]."""
        return np.deg2rad(np.asarray(self.wheel_angles_deg, dtype=float))

    @property
    def wheel_speed_limit(self) -> float:
        """Wheel angular speed limit in [rad/s] (motor limit through the gear)."""
        return self.motor_speed_limit_rpm * 2.0 * math.pi / 60.0 / self.gear_ratio

    @property
    def rim_speed_limit(self) -> float:
        """Wheel rim speed limit in [m/s] at the roller envelope radius."""
        return self.wheel_speed_limit * self.wheel_radius

    @property
    def roller_centre_radius(self) -> float:
        """Distance of a roller's centre from the wheel axle in [m]."""
        return self.wheel_radius - self.roller_radius

    @property
    def roller_half_length(self) -> float:
        """Half-length of a capsule roller's cylinder in [m], chosen for a round envelope.

        With ``n = rows × rollers_per_row`` rollers spread evenly, contact passes from one roller to the
        next every ``2π/n``; a capsule of half-length ``h = R_c tan(π/(2n))`` has its lowest point back at
        the envelope radius exactly at the hand-over, so the support height never dips below ``wheel_radius``
        and bulges by only ``R_c (1/cos(π/(2n)) - 1)`` in between.
        """
        n = self.roller_rows * self.rollers_per_row
        return self.roller_centre_radius * math.tan(math.pi / (2 * n))

    @property
    def mass(self) -> float:
        """Total robot mass in [kg] (chassis + three wheels; 20.0 kg, as the URDF and Webots models give)."""
        return self.base_mass + 3 * self.wheel_mass

    @property
    def wheel_mass(self) -> float:
        """Mass of one wheel with its rollers in [kg]."""
        return self.wheel_hub_mass + self.roller_rows * self.rollers_per_row * self.roller_mass


ROBOTINO4 = RobotParams()
"""The default Robotino 4."""


@dataclass(frozen=True)
class MarkerParams:
    """The fiducial-marker pipeline (`twin.estimation.markers`, `twin.estimation.fusion`): markers, detector,
    fixes, filter.

    Attributes:
        dictionary: OpenCV ArUco dictionary of every marker (``cv2.aruco.DICT_4X4_50``: ids 0-49, the
            smallest cells, so the farthest decoding for a given size).
        size: Side of a wall marker's black square in [m] when a world does not give one (A4 print).
        robot_marker_size: Side of the marker on a world robot's back in [m].
        fix_rate: Frames per second turned into fixes in [1/s]; every other frame of the camera's 30
            goes unused, so the twin does not render it.
        latency: Time from a frame's exposure to its fix being usable in [s]: a 30-fps frame's readout and
            USB transfer (33 ms) plus the detection on the robot's PC (tens of ms); an assumption, to be
            measured on a robot. The filter applies a fix at the frame's time and replays the odometry
            since (`twin.estimation.fusion.PoseEKF`).
        min_side: A marker whose image side is shorter gives no fix, in [px]: below it the corner noise
            (`corner_sigma`) makes the fix worse than the odometry; with 0.2 m markers at 604 px focal
            length that is 6 m.
        corner_sigma: Standard deviation of a detected corner in [px] (sub-pixel refinement on the
            rendered image; measured by ``tests/test_markers.py``); the fix's covariance scales with it.
        reprojection_gate: A marker whose corners reproject worse than this RMS in [px] after the pose fit
            is an outlier and is dropped (the fit is redone without it).
        innovation_gate: Mahalanobis distance² beyond which the filter rejects a fix (χ²(3), 99.9 %).
        fix_inflation: Factor on a fix's covariance in the filter [-]: consecutive frames see the same
            markers from nearly the same place, so their errors are alike (frame-to-frame correlation
            0.3-0.7 over 2 s); on the lab task the mean of 2-4 s of fixes had 2.5-3.1 × the variance the
            fixes' own covariances give it (one fix alone is inside its covariance: χ² 0.8 of 3).
        odometry_sigma: σ of the odometry's scale error [m/m], the prior of the filter's scale state (the
            odometry's error is a scale, not white noise: wheels that roll on another radius than it
            assumes): the paper's lab drift, 5 cm per metre in X and in Y
            (`twin.calibration.drift.PAPER_DRIFT`; the nominal twin under-reads by 3.9-4.2 %).
        heading_sigma: σ of the gyro's scale error [rad/rad], the prior of the filter's gyro-scale state:
            the lab's 2° after 10 s at 0.5 rad/s (`PAPER_DRIFT`), 2° over 5 rad.
        odometry_walk: White translation noise of the odometry in [m/√m] per axis (1σ): what is left of
            the twin's odometry error on the paper's lemniscate once its scale is fitted (2.7-3.5 mm/√m
            over 1-10 s).
        scale_walk: Random walk of the odometry's scale in [1/√m] (1σ): load and floor change it along a
            run; 0.005 lets it move 1.6 % in 10 m.
        heading_walk: Heading random walk of the gyro's turn in [rad/√s] (1σ): the yaw rate sampled at
            the 20-Hz PID period carries the rollers' vibration, and its trapezoid wanders off the true
            heading by 2.4 mrad/√s on the twin's lemniscate (0.1-1 s; the MPU6050's own noise density,
            0.09 mrad/√s, is far below).
        position_walk: Position random walk in [m/√s] (1σ; a robot at rest is not perfectly still).
    """

    dictionary: str = "DICT_4X4_50"
    size: float = 0.2
    robot_marker_size: float = 0.15
    fix_rate: float = 10.0
    latency: float = 0.1
    min_side: float = 20.0
    corner_sigma: float = 0.3
    reprojection_gate: float = 2.0
    innovation_gate: float = 16.27
    fix_inflation: float = 4.0
    odometry_sigma: float = 0.05
    heading_sigma: float = math.radians(2.0) / 5.0
    odometry_walk: float = 0.003
    scale_walk: float = 0.005
    heading_walk: float = 0.0024
    position_walk: float = 0.001


MARKERS = MarkerParams()
"""The default marker pipeline."""


@dataclass(frozen=True)
class MotorElectrics:
    """The drive motors' electrical constants for the energy model (`twin.energy`).

    No datasheet figures are available to the twin; these are its assumptions, stated with their basis:

    Attributes:
        torque_constant: k_t in [N m / A] (= the back-EMF constant in [V s / rad]): the 24 V nominal
            supply over the 3000 rpm shaft speed limit (`RobotParams.motor_speed_limit_rpm`), i.e. the
            motor reaches its speed limit at the supply voltage: 24 / (3000 · 2π / 60) = 0.0764.
        resistance: Terminal resistance R in [Ω]; 1.5 Ω is typical of 24 V DC motors of this size
            (tens of W; an assumption, not a measurement).
        supply_voltage: Nominal battery voltage in [V] (`twin.hardware.routes.Battery`'s 24 V).
    """

    torque_constant: float = 24.0 / (3000.0 * 2.0 * math.pi / 60.0)
    resistance: float = 1.5
    supply_voltage: float = 24.0


MOTOR_ELECTRICS = MotorElectrics()
"""The Robotino 4's drive motors as the energy model sees them."""


@dataclass(frozen=True)
class BatteryParams:
    """The robot's battery as the twin models it (served ``/data/powermanagement`` and a run's state of
    charge, `twin.energy.drain`).

    No Festo figures are available; these are the twin's assumptions: two 18 V Li-ion packs in series read
    as a 24 V nominal battery (full 25.2 V, empty 21.0 V, linear in the charge), internal resistance 0.1 Ω,
    5.2 Ah, an idle draw of 1.2 A at the nominal voltage (controller, PC, sensors). "Battery low" below
    22.0 V, as the robot's power management warns before it shuts down. The charge is counted in energy:
    the state of charge falls by the energy drawn over `capacity_j` (5.2 Ah · 24 V = 449.28 kJ).

    Attributes:
        capacity_ah: Charge when full in [A h].
        nominal_voltage: Voltage the capacity's energy is counted at in [V].
        full_voltage: Open-circuit voltage when full in [V].
        empty_voltage: Open-circuit voltage when empty in [V].
        resistance: Internal resistance in [Ω].
        idle_current: Draw of everything but the drive at the nominal voltage in [A].
        low_voltage: Terminal voltage below which the battery reads low in [V].
    """

    capacity_ah: float = 5.2
    nominal_voltage: float = 24.0
    full_voltage: float = 25.2
    empty_voltage: float = 21.0
    resistance: float = 0.1
    idle_current: float = 1.2
    low_voltage: float = 22.0

    @property
    def capacity_j(self) -> float:
        """Energy when full in [J]."""
        return self.capacity_ah * 3600.0 * self.nominal_voltage

    @property
    def idle_power(self) -> float:
        """Power of everything but the drive in [W]."""
        return self.idle_current * self.nominal_voltage


BATTERY = BatteryParams()
"""The Robotino 4's battery as the twin models it."""
