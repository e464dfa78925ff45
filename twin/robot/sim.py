"""The physical twin: a MuJoCo Robotino 4 with roller omni wheels.

`load_spec` builds the robot from `twin.params.RobotParams` (the MJCF's numbers are placeholders);
`Twin` owns the compiled model and data, and between steps changes per-wheel parameters (`Twin.set_wheel`)
and wheel faults (`Twin.set_fault`, `Twin.clear_faults`). It is the only module that indexes MuJoCo
arrays; the rest of the package asks it for poses, twists, wheel states and sensor readings by name.
`Pose2D`, `Obstacle` and `SensorReadings` live in `twin.types` and are re-exported here.

A `twin.worlds.World` (walls, boxes, cylinders, moving obstacles, other robots) goes into the scene with
``Twin(world=...)``: its static parts are geoms, what moves is a mocap body set to the world's time before
every physics step; `Twin.world_contacts` and `Twin.contact_onsets` count the robot body touching it. The
IR readings are the Sharp sensor model of `twin.robot.sensors` (beam fans, response curve, noise; 0.41 m with
nothing in range), and `Twin.scan` gives the optional laser scanner.
"""

from __future__ import annotations

import copy
import math
import threading
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from twin import kinematics
from twin._validate import choice, finite_float, finite_floats, finite_vector, multiple_of, positive
from twin.errors import ConfigError
from twin.params import ROBOTINO4, RobotParams, WheelParams
from twin.types import WHEEL_FAULTS, MotorModel, Obstacle, Pose2D, SensorReadings, WheelFaults

if TYPE_CHECKING:
    from twin.robot.sensors import LaserScan
    from twin.worlds import World
    from twin.worlds.scene import WorldNames

ASSETS = Path(__file__).resolve().parent.parent / "assets"
SCENE_XML = ASSETS / "scene.xml"
ROBOT_XML = ASSETS / "robotino4.xml"

WHEELS = ("wheel1", "wheel2", "wheel3")
MOTORS = ("motor1", "motor2", "motor3")
DISTANCE_SENSORS = tuple(f"ir{n}" for n in range(1, 10))
CAMERA = "cam0"
"""The robot's camera on the base (`RobotParams.camera_position`); cameras do not change the physics."""
BUMPER_THRESHOLD = 1e-3
"""Normal force [N] above which the bumper reads pressed."""
FLOOR_CLEARANCE = 1e-3
"""Height [m] above the floor (and its contact margin) that the base body's lowest point must keep for
the bumper to read 0 without a forward pass (`Twin._bumper_clear`): on its wheels the strip is 3 cm up,
so the shortcut holds up to a tilt of about 7 degrees."""
LOCK_DAMPING = 1e3
"""Damping [N m s/rad] of a locked wheel's hinge: a brake. Against the full motor torque (4.2 N m at the
wheel) it lets the wheel creep at 4 mrad/s (0.26 mm/s at the rim). 1e4 (0.4 mrad/s) injected energy when
braking a turning wheel in closed loop: the body spun at up to 17 rad/s for a fraction of a second with no
MuJoCo warning (measured on the lemniscate and the circle, wheels 1-3); with 1e3 the body's yaw rate
stays at the 0.5 rad/s that the no-slip kinematics predict."""
LOCK_ENGAGE_TIME = 0.05
"""Time [s] over which a brake applied to a turning wheel engages (damping ramps linearly to
`LOCK_DAMPING`). Applied in one 2 ms step to a wheel turning at 4 rad/s, the brake's impulse made the
rollers' contacts blow up (MuJoCo "unstable simulation" within 0.5 s); over 50 ms it stays stable."""
_FLOOR_BIT = 2
"""Contact bit through which the chassis and bumper meet the floor in the broad phase (with floor pairs)."""
_BODY_PRIORITY = 1
"""Geom priority of the chassis and the bumper: above the world's 0, so MuJoCo gives their contacts with
walls and obstacles the body's solref (`RobotParams.body_contact_solref`) instead of mixing it with the
world geom's (friction and condim are the body's too, the same 1.0 and 3 as every world geom's)."""
_TOUCH_MARGIN = (0.006, 0.004)
"""How far [m] the bumper's touch site reaches beyond the strip (radially, axially): it must enclose
the strip's contact points."""


@dataclass(frozen=True)
class Perturbation:
    """Departures of the twin from the nominal robot, e.g. to play a real robot in a mirror run.

    Kept for the serve and mirror commands; per-wheel departures are `RobotParams.wheels`
    (`Perturbation.apply` folds these into them).

    Attributes:
        floor_friction: Sliding friction coefficient of the floor (a contact takes the larger of the
            floor's and the roller's, so values below the rollers' 0.9 only take effect together with
            ``roller_friction``).
        roller_friction: Sliding friction coefficient of the rollers (`RobotParams.roller_friction`).
        wheel_radius_scale: Factor on the roller envelope radius of all three wheels.
    """

    floor_friction: float | None = None
    roller_friction: float | None = None
    wheel_radius_scale: float = 1.0

    def apply(self, params: RobotParams) -> RobotParams:
        """``params`` with the roller friction and the radius scale of this perturbation."""
        s = positive("wheel_radius_scale", self.wheel_radius_scale)
        out = params
        if self.roller_friction is not None:
            out = replace(out, roller_friction=positive("roller_friction", self.roller_friction))
        if s != 1.0:
            out = replace(out, wheels=tuple(replace(w, radius_scale=w.radius_scale * s) for w in out.wheels))
        return out


def yaw_of_quat(q: np.ndarray) -> float:
    """Heading [rad] of a MuJoCo quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat_of_matrix(r: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    return q


def _quat_z(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def _set_quat(element: mujoco.MjsBody, quat: np.ndarray) -> None:
    element.quat = quat
    element.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT


def roller_name(wheel: int, row: int, k: int) -> str:
    """Name of roller ``k`` of row ``row`` (0 = a, 1 = b, ...) of wheel ``wheel`` (0..2): body and geom."""
    return f"{WHEELS[wheel]}_roller_{chr(ord('a') + row)}{k:02d}"


def _apply_params(spec: mujoco.MjSpec, p: RobotParams) -> None:
    """Write every robot number of ``p`` into the robot of ``spec`` (the MJCF's values are placeholders;
    ``spec`` as `parsed_scene` gives it, without the placeholder rollers)."""
    spec.option.timestep = p.timestep
    base = _apply_base(spec, p)
    _apply_body_geoms(spec, p)
    for i in range(len(WHEELS)):
        hub = _apply_wheel_hub(spec, p, i)
        _add_rollers(spec, p, i, hub)
        _apply_motor(spec, p, i)
    _add_camera(spec, p)
    _add_distance_sensors(spec, p, base)


def _apply_base(spec: mujoco.MjSpec, p: RobotParams) -> mujoco.MjsBody:
    """The base body from ``p``: at the axle height, its mass, inertia and centre of mass."""
    base = spec.body("base")
    if base is None:
        raise ConfigError("scene has no body named 'base' (the robot)")
    base.pos = [0.0, 0.0, float(np.max(p.wheel_radii))]
    base.mass = p.base_mass
    base.inertia = list(p.base_inertia)
    base.ipos = [p.com_offset[0], p.com_offset[1], p.base_com_height - p.wheel_radius]
    base.explicitinertial = True
    return base


def _apply_body_geoms(spec: mujoco.MjSpec, p: RobotParams) -> None:
    """The chassis from the bumper's top to `RobotParams.body_height`, the bumper strip and its touch
    site around the foot, their contact parameters with the world, and the decorations on top."""
    r0 = p.wheel_radius
    lo, hi = p.bumper_span
    for name, radius, z0, z1 in (
        ("chassis", p.body_radius, hi, p.body_height),
        ("chassis_visual", p.body_radius, hi, p.body_height),
        ("bumper", p.bumper_radius, lo, hi),
        ("bumper_visual", p.bumper_radius, lo, hi),
    ):
        g = spec.geom(name)
        g.size = [radius, (z1 - z0) / 2, 0.0]
        g.pos = [0.0, 0.0, (z0 + z1) / 2 - r0]
    for name in ("chassis", "bumper"):  # their contacts with the world take these parameters whole
        g = spec.geom(name)
        g.solref = list(p.body_contact_solref)
        g.solimp = [*p.body_contact_solimp, 0.5, 2.0]  # MuJoCo's default midpoint and power
        g.priority = _BODY_PRIORITY
    site = spec.site("bumper")
    site.size = [p.bumper_radius + _TOUCH_MARGIN[0], (hi - lo) / 2 + _TOUCH_MARGIN[1], 0.0]
    site.pos = [0.0, 0.0, (lo + hi) / 2 - r0]
    for name in ("top_visual", "front_visual"):  # drawn just on top of the chassis
        g = spec.geom(name)
        half = g.size[1] if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER else g.size[2]
        g.pos = [g.pos[0], g.pos[1], p.body_height - r0 + half]


def _apply_wheel_hub(spec: mujoco.MjSpec, p: RobotParams, i: int) -> mujoco.MjsBody:
    """Wheel ``i``'s hub body at L (cos a, sin a) with its inertia and hinge armature (its placeholder
    rollers are gone: `parsed_scene`). Local x points up, y along the driving direction, z along the
    hinge axis inwards."""
    a = p.wheel_angles[i]
    b = spec.body(WHEELS[i])
    b.pos = [p.wheel_distance * math.cos(a), p.wheel_distance * math.sin(a), 0.0]
    axes = np.column_stack(
        [[0.0, 0.0, 1.0], [-math.sin(a), math.cos(a), 0.0], [-math.cos(a), -math.sin(a), 0.0]]
    )
    _set_quat(b, _quat_of_matrix(axes))
    b.mass = p.wheel_hub_mass
    b.inertia = list(p.wheel_hub_inertia)
    b.ipos = [0.0, 0.0, 0.0]
    b.explicitinertial = True
    spec.joint(WHEELS[i]).armature = p.motor_armature
    return b


def _add_rollers(spec: mujoco.MjSpec, p: RobotParams, i: int, hub: mujoco.MjsBody) -> None:
    """Wheel ``i``'s passive rollers on ``hub``: `RobotParams.roller_rows` rows, each turned by a
    fraction of the roller pitch, scaled by the wheel's radius scale, with the wheel's roller friction."""
    n_rows, n_per_row = p.roller_rows, p.rollers_per_row
    rc, rr, h = p.roller_centre_radius, p.roller_radius, p.roller_half_length
    offsets = np.linspace(p.roller_row_offset, -p.roller_row_offset, n_rows) if n_rows > 1 else [0.0]
    roller_class = spec.find_default("roller")
    joint_class = spec.find_default("roller_joint")
    geom_quat = _quat_of_matrix(
        np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    )  # capsule axis: body y
    w = p.wheel(i)
    s = w.radius_scale
    mu = p.roller_friction if w.roller_friction is None else w.roller_friction
    for row, z in enumerate(offsets):
        phase = 2.0 * math.pi * row / (n_rows * n_per_row)
        for k in range(n_per_row):
            ang = phase + 2.0 * math.pi * k / n_per_row
            rb = hub.add_body(
                name=roller_name(i, row, k),
                pos=[s * rc * math.cos(ang), s * rc * math.sin(ang), z],
                quat=_quat_z(ang),
            )
            rb.add_joint(
                name=rb.name.replace("_roller_", "_roll_"),  # as the MJCF's replicate names them
                default=joint_class,
                damping=p.roller_damping,
                armature=p.roller_armature,
            )
            g = rb.add_geom(
                name=rb.name,
                default=roller_class,
                size=[s * rr, s * h, 0.0],
                quat=geom_quat,
                mass=p.roller_mass,
            )
            g.friction = [mu, g.friction[1], g.friction[2]]


def _apply_motor(spec: mujoco.MjSpec, p: RobotParams, i: int) -> None:
    """Wheel ``i``'s motor: gear, speed and torque limits, and its velocity servo with its lag."""
    w = p.wheel(i)
    act = spec.actuator(MOTORS[i])
    act.gear = [p.gear_ratio, 0, 0, 0, 0, 0]
    act.ctrlrange = [-_motor_speed_limit(p), _motor_speed_limit(p)]
    act.forcerange = [-w.torque_limit, w.torque_limit]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    gain = np.zeros(10)
    gain[0] = w.kv * w.loop_gain  # the servo settles at loop_gain × its set point
    bias = np.zeros(10)
    bias[2] = -w.kv
    dyn = np.zeros(10)
    dyn[0] = w.response_time  # the lag behind the controller's ramp (`RobotParams.motor_lag` nominal)
    act.gainprm, act.biasprm, act.dynprm = gain, bias, dyn


def _add_distance_sensors(spec: mujoco.MjSpec, p: RobotParams, base: mujoco.MjsBody) -> None:
    """The IR rangefinders ``ir1``.. on the chassis wall at the wheel-axle height, one per direction of
    `RobotParams.distance_sensor_angles_deg`: a site on ``base`` looking out and its sensor."""
    for n, ang in enumerate(np.deg2rad(p.distance_sensor_angles_deg), start=1):
        c, sn = math.cos(ang), math.sin(ang)
        ray = np.column_stack([[-sn, c, 0.0], [0.0, 0.0, 1.0], [c, sn, 0.0]])  # site z along the ray
        site = base.add_site(
            name=f"ir{n}",
            pos=[p.body_radius * c, p.body_radius * sn, 0.0],
            quat=_quat_of_matrix(ray),
            size=[0.005, 0, 0],
        )
        spec.add_sensor(
            name=f"ir{n}",
            type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=site.name,
            intprm=[1, 0, 0],
        )  # data="dist", what the MJCF parser gives a rangefinder


def _add_camera(spec: mujoco.MjSpec, p: RobotParams) -> None:
    """The robot's camera `CAMERA` on the base, from ``p``'s camera pose and field of view."""
    cam = spec.camera(CAMERA) or spec.body("base").add_camera(name=CAMERA)
    pitch = math.radians(p.camera_pitch_deg)
    ahead = np.array([math.cos(pitch), 0.0, math.sin(pitch)])
    up = np.array([-math.sin(pitch), 0.0, math.cos(pitch)])
    # a MuJoCo camera looks along its -z with y up, x to the right of the image
    cam.quat = _quat_of_matrix(np.column_stack([np.cross(ahead, up), up, -ahead]))
    x, y, z = p.camera_position
    cam.pos = [x, y, z - float(np.max(p.wheel_radii))]  # the base sits at the axle height
    cam.fovy = p.camera_fovy_deg


def world_names(world: World) -> WorldNames:
    """The names `twin.worlds.scene.add_world_to_spec` gives ``world``'s geoms and mocap bodies."""
    from twin.worlds.scene import WorldNames

    return WorldNames(
        tuple(f"world_wall{i}" for i in range(len(world.walls))),
        tuple(f"world_obstacle{i}" for i in range(len(world.obstacles))),
        tuple(f"world_moving{i}" for i in range(len(world.moving))),
        tuple(f"world_robot{i}" for i in range(len(world.robots))),
    )


def _motor_speed_limit(p: RobotParams) -> float:
    """Motor shaft speed limit in [rad/s] (the actuator's ctrl is the motor speed set point)."""
    return p.motor_speed_limit_rpm * 2.0 * math.pi / 60.0


def _mixed_contact(g1: mujoco.MjsGeom, g2: mujoco.MjsGeom) -> dict[str, object]:
    """The contact parameters MuJoCo gives a broad-phase contact between two geoms of equal priority."""
    if g1.priority != g2.priority:
        raise ConfigError("floor contact pairs assume geoms of equal priority")
    # MuJoCo < 4.1 weights the average by each geom's solmix; 4.1 removed it for the global
    # option/solmix, whose default ("average") is the equal weighting both give our geoms (solmix 1).
    m1, m2 = getattr(g1, "solmix", 1.0), getattr(g2, "solmix", 1.0)
    mix = 0.5 if m1 + m2 < mujoco.mjMINVAL else m1 / (m1 + m2)
    f = np.maximum(np.asarray(g1.friction), np.asarray(g2.friction))
    return dict(
        condim=max(g1.condim, g2.condim),
        friction=[f[0], f[0], f[1], f[2], f[2]],
        solref=list(mix * np.asarray(g1.solref) + (1 - mix) * np.asarray(g2.solref)),
        solimp=list(mix * np.asarray(g1.solimp) + (1 - mix) * np.asarray(g2.solimp)),
        margin=max(g1.margin, g2.margin),
        gap=max(g1.gap, g2.gap),
    )


def _add_floor_pairs(spec: mujoco.MjSpec, p: RobotParams, prefix: str = "") -> None:
    """Explicit roller-floor contacts; the rollers leave the floor's broad phase.

    The floor is a plane, so the broad phase paired it with every roller anyway; listing the pairs skips
    that search and gives each wheel its own roller-floor friction. The pair parameters are the ones
    MuJoCo's mixing gives the same geoms, unless `WheelParams.roller_friction` sets a wheel's.
    The chassis and the bumper keep the broad phase for the floor (contype bit 2), which prunes them by
    their bounding boxes: an explicit plane-cylinder pair produced contacts 16-20 cm deep while the chassis
    was 7 cm above the floor (MuJoCo 4.0.1) and launched the robot. Obstacles collide with all robot
    geoms through the broad phase (bit 1).
    """
    floor = spec.geom("floor")
    if floor is None:
        return
    for i in range(3):
        mu = p.wheel(i).roller_friction
        for row in range(p.roller_rows):
            for k in range(p.rollers_per_row):
                g = spec.geom(prefix + roller_name(i, row, k))
                kw = _mixed_contact(g, floor)
                if mu is not None:
                    f = kw["friction"]
                    kw["friction"] = [mu, mu, f[2], f[3], f[4]]
                spec.add_pair(name=f"floor_{g.name}", geomname1="floor", geomname2=g.name, **kw)
    for name in ("chassis", "bumper"):
        spec.geom(prefix + name).contype |= _FLOOR_BIT
    floor.contype = 0
    floor.conaffinity = _FLOOR_BIT


_SCENES_KEPT = 4
_scenes: dict[tuple, mujoco.MjSpec] = {}
_scenes_lock = threading.Lock()  # servers build twins on several threads; one copies a spec at a time


def parsed_scene(path: str | Path) -> mujoco.MjSpec:
    """The MJCF file ``path`` parsed, without the placeholder rollers `_apply_params` replaces. For the
    package's own scene files, a copy of the spec parsed earlier (files unchanged): parsing and deleting
    the 72 rollers one by one took 50 ms of a 95-ms model build, and a copy compiles to the same model
    byte for byte. Another scene may include files of its own, so it is parsed each time."""
    path = Path(path)
    key = None
    try:  # what the parse reads (the package's scenes include only robotino4.xml); a change is a new parse
        if path.resolve().parent == ASSETS.resolve():
            key = tuple((str(f.resolve()), f.stat().st_mtime_ns) for f in (path, ROBOT_XML))
    except OSError:
        pass
    if key is None:
        return _parse_without_rollers(path)
    with _scenes_lock:
        spec = _scenes.get(key)
        if spec is None:
            if len(_scenes) >= _SCENES_KEPT:  # only after the package's files changed on disk
                _scenes.clear()
            spec = _scenes[key] = _parse_without_rollers(path)
        return spec.copy()


def _parse_without_rollers(path: Path) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(path))
    for hub in filter(None, map(spec.body, WHEELS)):
        for child in [c for c in hub.bodies if "_roller_" in c.name]:
            spec.delete(child)
    return spec


def load_spec(
    scene: str | Path = SCENE_XML,
    params: RobotParams = ROBOTINO4,
    perturbation: Perturbation | None = None,
    obstacles: tuple[Obstacle, ...] = (),
    *,
    contact_pairs: bool = True,
    world: World | None = None,
) -> mujoco.MjSpec:
    """The scene as an editable MjSpec with the robot built from ``params``.

    Args:
        scene: MJCF scene that includes the robot (bodies base, wheel1..3; geoms chassis, bumper, floor).
        params: The robot's numbers; they replace the MJCF's placeholders.
        perturbation: Floor friction, roller friction and a radius scale on top of ``params``.
        obstacles: Boxes added to the world; they collide with the robot through the broad phase.
        contact_pairs: Roller-floor contacts as explicit pairs (faster, same contact parameters); False
            keeps the broad phase for them too (the reference the benchmark compares with).
        world: A `twin.worlds.World` added to the scene (`twin.worlds.scene.add_world_to_spec`).
    """
    path = Path(scene)
    if not path.is_file():
        raise ConfigError(f"scene file {str(path)!r} does not exist")
    spec = parsed_scene(path)
    pert = perturbation or Perturbation()
    params = pert.apply(params)
    _apply_params(spec, params)
    if pert.floor_friction is not None:
        mu = positive("floor_friction", pert.floor_friction)
        floor = spec.geom("floor")
        if floor is None:
            raise ConfigError(f"scene {str(path)!r} has no geom named 'floor' to set floor_friction on")
        floor.friction = np.array([mu, floor.friction[1], floor.friction[2]])
    for i, ob in enumerate(obstacles):
        hx, hy, hz = (positive(f"obstacles[{i}].half_size", h) for h in ob.half_size)
        spec.worldbody.add_geom(
            name=f"obstacle{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx, hy, hz],
            pos=[ob.x, ob.y, hz],
            quat=[math.cos(ob.yaw / 2), 0.0, 0.0, math.sin(ob.yaw / 2)],
            rgba=[0.8, 0.4, 0.2, 1.0],
            contype=1,
            conaffinity=1,
        )
    if world is not None:
        from twin.worlds.scene import add_world_to_spec

        add_world_to_spec(spec, world)
    if contact_pairs:
        _add_floor_pairs(spec, params)
    return spec


MODEL_CACHE_SIZE = 8
"""Compiled models `reusing_models` keeps (the least recently used goes first)."""
_models: OrderedDict[tuple, mujoco.MjModel] = OrderedDict()
_reuse = False


@contextmanager
def reusing_models() -> Iterator[None]:
    """Inside, a `Twin` built with the same arguments as an earlier one (scene files unchanged) gets a copy
    of that one's compiled model instead of building and compiling the spec again (about 25 ms of a run;
    a copy is the same model, so the same physics bit for bit: `tests/test_sweep.py`). The sweep's runs use
    it; a twin mutates only its own copy."""
    global _reuse
    before, _reuse = _reuse, True
    try:
        yield
    finally:
        _reuse = before


def compiled_model(
    scene: str | Path = SCENE_XML,
    params: RobotParams = ROBOTINO4,
    perturbation: Perturbation | None = None,
    obstacles: tuple[Obstacle, ...] = (),
    *,
    contact_pairs: bool = True,
    world: World | None = None,
) -> mujoco.MjModel:
    """`load_spec` with these arguments, compiled: a fresh model, or within `reusing_models` a copy of the
    one compiled earlier from the same arguments."""

    def build() -> mujoco.MjModel:
        spec = load_spec(scene, params, perturbation, obstacles, contact_pairs=contact_pairs, world=world)
        return spec.compile()

    if not _reuse:
        return build()
    path = Path(scene)
    try:  # everything the compiled model depends on; a change of a scene file is a new model
        files = tuple((str(f.resolve()), f.stat().st_mtime_ns) for f in (path, ROBOT_XML))
        key = (files, params, perturbation, tuple(obstacles), contact_pairs, world)
        hash(key)
    except (OSError, TypeError):
        return build()
    model = _models.get(key)
    if model is None:
        model = build()
        _models[key] = copy.copy(model)  # kept as compiled: the twin changes its own copy at run time
        while len(_models) > MODEL_CACHE_SIZE:
            _models.popitem(last=False)
        return model
    _models.move_to_end(key)
    return copy.copy(model)


@dataclass
class Odometry:
    """The robot's dead reckoning (`twin.params.OdometryParams`): encoder increments through the
    odometry's own radii and L, the rotation from the wheels or from the gyro."""

    j_inv: np.ndarray
    radii: np.ndarray
    gyro: bool = False
    gyro_scale: float = 1.0
    gyro_bias: float = 0.0
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    twist: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_angles: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def of(cls, params: RobotParams) -> Odometry:
        """The odometry ``params`` describe."""
        odo_geometry = replace(params, wheel_distance=params.odometry_wheel_distance)
        o = params.odometry
        return cls(
            kinematics.jacobian_inverse(odo_geometry),
            params.odometry_wheel_radii,
            gyro=o.heading == "gyro",
            gyro_scale=o.gyro_scale,
            gyro_bias=o.gyro_bias,
        )

    def reset(self, pose: np.ndarray, angles: np.ndarray) -> None:
        """Restart at ``pose`` with the encoders at ``angles`` [rad]."""
        self.pose = np.array(pose, dtype=float)
        self.twist = np.zeros(3)
        self.last_angles = np.array(angles, dtype=float)

    def update(self, angles: np.ndarray, dt: float, true_rotation: float) -> None:
        """Advance by the encoders' increments since the last update over ``dt`` [s]; the gyro reads
        ``true_rotation`` [rad] of the body over that time (used with ``heading = "gyro"``)."""
        d = self.j_inv @ ((angles - self.last_angles) * self.radii)
        if self.gyro:
            d[2] = self.gyro_scale * true_rotation + self.gyro_bias * dt
        self.last_angles = angles.copy()
        kinematics.integrate_arc(self.pose, d)
        self.twist = d / dt


def quantise(angles: np.ndarray, counts_per_turn: int | None) -> np.ndarray:
    """Encoder reading of wheel angles [rad]: whole counts of ``2π / counts_per_turn`` (None: unchanged)."""
    if counts_per_turn is None:
        return angles
    step = 2.0 * math.pi / counts_per_turn
    return np.floor(angles / step) * step


_QPOS_SIZE = {0: 7, 1: 4, 2: 1, 3: 1}  # mjtJoint free, ball, slide, hinge
_STALE, _POSITIONS, _FRESH = 0, 1, 2  # what of mjData's derived quantities matches the current state


class WheelState:
    """Per-wheel parameters and faults that change between steps, for the twin and the kinematic plant.

    A subclass keeps ``_wheels`` (three `twin.params.WheelParams`) and ``_faults`` (three
    `twin.types.WheelFaults`) and applies a change to its physics in ``_wheel_changed(i)``.
    """

    _wheels: list[WheelParams]
    _faults: list[WheelFaults]

    def wheel(self, i: int) -> WheelParams:
        """Wheel ``i``'s (0..2) parameters in effect now, faults included (every field resolved)."""
        w, f = self._wheels[wheel_index(i)], self._faults[i]
        return WheelParams(
            radius_scale=w.radius_scale * (1.0 - f.worn),
            roller_friction=w.roller_friction,
            torque_limit=0.0 if f.free else w.torque_limit * f.weak,  # type: ignore[operator]
            kv=w.kv,
            loop_gain=w.loop_gain,
            response_time=w.response_time,
        )

    def set_wheel(
        self,
        i: int,
        *,
        radius_scale: float | None = None,
        roller_friction: float | None = None,
        torque_limit: float | None = None,
        kv: float | None = None,
    ) -> None:
        """Change wheel ``i``'s (0..2) parameters between steps (a None field stays as it is).

        Units and ranges as in `twin.params.WheelParams`. Faults act on top of these values. On the twin a
        new ``radius_scale`` rescales the rollers' geometry in place (sizes, positions, bounding volumes;
        the robot settles on it within a few steps) and ``roller_friction`` needs the floor contact
        pairs; on the kinematic plant only ``radius_scale`` acts.
        """
        w = self._wheels[wheel_index(i)]
        self._check_wheel_change(roller_friction)
        self._wheels[i] = w.changed(
            radius_scale=radius_scale, roller_friction=roller_friction, torque_limit=torque_limit, kv=kv
        )
        self._wheel_changed(i)

    def faults(self) -> tuple[WheelFaults, WheelFaults, WheelFaults]:
        """The faults of wheels 1..3 now."""
        return tuple(self._faults)  # type: ignore[return-value]

    def _check_wheel_change(self, roller_friction: float | None) -> None:
        """Refuse a change this plant cannot make (ConfigError)."""

    def _wheel_changed(self, i: int) -> None:
        """Apply wheel ``i``'s new parameters or faults to the physics."""


class Twin(WheelState):
    """The Robotino 4 twin: owns a MuJoCo model and data and steps them at a control period.

    The model is built from ``params`` (`load_spec`), wheel by wheel (`RobotParams.wheels`). Between steps
    the per-wheel parameters can change (`set_wheel`) and wheel faults come and go (`set_fault`,
    `clear_faults`); both survive `reset`.

    Args:
        params: Robot parameters, including the per-wheel ones and the odometry model.
        control_period: Time between commands in [s]; an integer multiple of the physics timestep.
        scene: MJCF scene file that includes the robot.
        perturbation: Floor friction, roller friction and a radius scale on top of ``params``.
        obstacles: Boxes added to the scene.
        odometry_wheel_radius: Shorthand for ``params.odometry.wheel_radii`` = three times this [m].
        contact_pairs: Explicit floor contact pairs (see `load_spec`); False is the reference model.
        lazy_sensors: Compute MuJoCo's sensors only when one is read (bit-identical physics); False
            computes them in every physics step, as MuJoCo does by default.
        world: A `twin.worlds.World` in the scene (static geoms; moving obstacles and other robots as
            mocap bodies following their paths in simulated time).
        sensor_seed: Seed of the IR and laser noise (`twin.robot.sensors`); None reads them noise-free.
    """

    capabilities = frozenset(
        {"odometry", "wheels", "motor_effort", "gyro", "distances", "bumper", "truth", "scan"}
    )
    """What the twin reports (`twin.types.CAPABILITIES`)."""

    def __init__(
        self,
        params: RobotParams = ROBOTINO4,
        *,
        control_period: float = 0.01,
        scene: str | Path = SCENE_XML,
        perturbation: Perturbation | None = None,
        obstacles: tuple[Obstacle, ...] = (),
        odometry_wheel_radius: float | None = None,
        contact_pairs: bool = True,
        lazy_sensors: bool = True,
        world: World | None = None,
        sensor_seed: int | None = 0,
    ) -> None:
        if odometry_wheel_radius is not None:
            r = positive("odometry_wheel_radius", odometry_wheel_radius)
            params = replace(params, odometry=replace(params.odometry, wheel_radii=(r, r, r)))
        self.perturbation = perturbation or Perturbation()
        self.params = self.perturbation.apply(params)
        self.model = compiled_model(
            scene, params, self.perturbation, tuple(obstacles), contact_pairs=contact_pairs, world=world
        )
        self._bind(
            self.model,
            mujoco.MjData(self.model),
            "",
            control_period=control_period,
            contact_pairs=contact_pairs,
            lazy_sensors=lazy_sensors,
            world=world,
            sensor_seed=sensor_seed,
        )

    @classmethod
    def bound(
        cls,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        prefix: str,
        params: RobotParams,
        *,
        control_period: float,
        world: World | None = None,
        sensor_seed: int | None = 0,
        fleet: object | None = None,
    ) -> Twin:
        """A handle on the robot named ``prefix`` in a model that holds several (`twin.robot.fleet.Fleet`):
        the
        same accessors as a twin of its own, on that robot's joints, actuators, sensors and sites. The
        fleet owns the physics; this handle's `step` stages its set points and the fleet steps them all."""
        self = cls.__new__(cls)
        self.perturbation = Perturbation()
        self.params = params
        self.model = model
        self._bind(
            model,
            data,
            prefix,
            control_period=control_period,
            contact_pairs=True,
            lazy_sensors=bool(model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_SENSOR),
            world=world,
            sensor_seed=sensor_seed,
            fleet=fleet,
        )
        return self

    def _n(self, name: str) -> str:
        """``name`` of this robot's element in the model (its prefix in front)."""
        return self.prefix + name

    def _bind(
        self,
        m: mujoco.MjModel,
        data: mujoco.MjData,
        prefix: str,
        *,
        control_period: float,
        contact_pairs: bool,
        lazy_sensors: bool,
        world: World | None,
        sensor_seed: int | None,
        fleet: object | None = None,
    ) -> None:
        """Index the robot named ``prefix`` in ``m`` (every accessor of the twin reads through these)."""
        self.prefix = prefix
        self.fleet = fleet
        self.contact_pairs = contact_pairs and m.npair > 0
        self.lazy_sensors = lazy_sensors
        if lazy_sensors:
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
        self.data = data
        self.timestep = float(m.opt.timestep)
        positive("control_period", control_period)
        self.n_substeps = multiple_of("control_period", control_period, self.timestep, "timestep")
        self.control_period = self.n_substeps * self.timestep
        self._bind_base(m)
        self._bind_motors(m)
        self._bind_sensors(m)
        self._bind_rollers(m)
        self._init_wheel_state(m)
        self.sensor_seed = sensor_seed
        self._bind_world(m, world, fleet)
        self._bind_body(m, fleet)
        self.reset()

    def _bind_base(self, m: mujoco.MjModel) -> None:
        """The base's free joint, its IMU frame and its height as built."""
        root = m.joint(self._n("root"))
        self._qadr = int(root.qposadr[0])
        self._vadr = int(root.dofadr[0])
        imu_rot = np.zeros(9)
        mujoco.mju_quat2Mat(imu_rot, m.site(self._n("imu")).quat)
        self._imu_rot_t = imu_rot.reshape(3, 3).T.copy()  # base frame -> IMU frame
        self._base_height = float(m.body(self._n("base")).pos[2])

    def _bind_motors(self, m: mujoco.MjModel) -> None:
        """The wheel hinges and their motors, the gear and the wheel speed limit [rad/s]."""
        n = self._n
        self._wheel_qadr = np.array([m.joint(n(w)).qposadr[0] for w in WHEELS])
        self._wheel_vadr = np.array([m.joint(n(w)).dofadr[0] for w in WHEELS])
        self._motor_ids = np.array([m.actuator(n(a)).id for a in MOTORS])
        ids = self._motor_ids.tolist()
        contiguous = ids == list(range(ids[0], ids[0] + len(ids)))
        self._motor_slice = slice(ids[0], ids[-1] + 1) if contiguous else self._motor_ids
        self._gear = float(m.actuator_gear[self._motor_ids[0], 0])
        self._ctrl_limit = float(m.actuator_ctrlrange[self._motor_ids[0], 1])
        self.wheel_speed_limit = self._ctrl_limit / self._gear

    def _bind_sensors(self, m: mujoco.MjModel) -> None:
        """This robot's sensors' data addresses by name, and its IR sensors' names."""
        prefix = self.prefix
        self._sensor_adr = {  # this robot's sensors, by their names without the prefix
            m.sensor(i).name[len(prefix) :]: (int(m.sensor_adr[i]), int(m.sensor_dim[i]))
            for i in range(m.nsensor)
            if m.sensor(i).name.startswith(prefix)
        }
        self.distance_sensors = tuple(
            self._n(f"ir{k + 1}") for k in range(len(self.params.distance_sensor_angles_deg))
        )

    def _bind_rollers(self, m: mujoco.MjModel) -> None:
        """Per wheel: the roller bodies and geoms, their compiled geometry and their floor pairs."""
        n = self._n
        n_rollers = self.params.roller_rows * self.params.rollers_per_row
        self._roller_body = [
            np.array(
                [
                    m.body(n(roller_name(i, r, k))).id
                    for r in range(self.params.roller_rows)
                    for k in range(self.params.rollers_per_row)
                ]
            )
            for i in range(3)
        ]
        self._roller_geom = [
            np.array([int(m.body_geomadr[b]) for b in bodies]) for bodies in self._roller_body
        ]
        assert all(len(b) == n_rollers for b in self._roller_body)
        self._compiled_geometry = [
            (m.body_pos[b].copy(), m.geom_size[g].copy(), m.geom_rbound[g].copy(), m.geom_aabb[g].copy())
            for b, g in zip(self._roller_body, self._roller_geom, strict=True)
        ]
        pair_of = {m.pair(k).name: k for k in range(m.npair)}
        self._roller_pairs = [
            np.array([pair_of[f"floor_{m.geom(g).name}"] for g in geoms], dtype=int)
            if self.contact_pairs
            else np.zeros(0, dtype=int)
            for geoms in self._roller_geom
        ]

    def _init_wheel_state(self, m: mujoco.MjModel) -> None:
        """The wheels as built (parameters, pair friction, hinge damping), no faults, no command, the
        odometry's encoders, nothing travelled."""
        self._counts = self.params.odometry.encoder_counts_per_turn
        self._odometry = Odometry.of(self.params)
        self._built = tuple(self.params.wheel(i) for i in range(3))
        self._pair_friction0 = m.pair_friction.copy()
        self._damping0 = m.dof_damping[self._wheel_vadr].copy()
        self._wheels = list(self._built)
        self._faults = [WheelFaults() for _ in range(3)]
        self._brake_start: list[float | None] = [None, None, None]
        self._applied_scale = [w.radius_scale for w in self._built]
        self._command = np.zeros(3)
        self._distance = 0.0

    def _bind_world(self, m: mujoco.MjModel, world: World | None, fleet: object | None) -> None:
        """``world``'s geoms, and the driver of its moving parts (a fleet has one for all its robots)."""
        self.world = world
        self.world_names: WorldNames | None = None
        self._driver = None
        self._world_geoms = np.zeros(0, dtype=int)
        if world is not None:
            from twin.worlds.scene import WorldDriver

            self.world_names = world_names(world)
            self._world_geoms = np.array([m.geom(g).id for g in self.world_names.geoms], dtype=int)
            if (world.moving or world.robots) and fleet is None:  # a fleet moves them for all its robots
                self._driver = WorldDriver(m, world, self.world_names)
        self._world_geom = np.zeros(m.ngeom, dtype=bool)  # by geom id: what np.isin gave, per step
        self._world_geom[self._world_geoms] = True

    def _bind_body(self, m: mujoco.MjModel, fleet: object | None) -> None:
        """The robot's root body and geoms, its share of a fleet's state, and the sensor shortcuts an
        empty scene allows."""
        root_body = m.body(self._n("base")).id
        self._root_body = root_body
        self._robot_geom = m.body_rootid[m.geom_bodyid] == root_body
        if fleet is not None:  # this robot's state within the data the fleet's robots share
            own_joints = np.flatnonzero(m.body_rootid[m.jnt_bodyid] == root_body)
            adr = m.jnt_qposadr
            self._own_qpos = np.concatenate(
                [np.arange(adr[j], adr[j] + _QPOS_SIZE[m.jnt_type[j]]) for j in own_joints]
            )
            self._own_dof = np.flatnonzero(m.body_rootid[m.dof_bodyid] == root_body)
            act = m.actuator_actadr[self._motor_ids]
            self._own_act = act[act >= 0]
        # nothing but the robot and the floor: the IR beams (horizontal, 6 cm up) can only miss
        others = ~self._robot_geom
        others[m.geom("floor").id] = False
        self._ir_blind = not np.any(others)
        self._floor_cylinders = self._bumper_floor_only(m, root_body) if self._ir_blind else None

    @staticmethod
    def _bumper_floor_only(
        m: mujoco.MjModel, base: int
    ) -> tuple[tuple[float, float, float, float], ...] | None:
        """What `_bumper_clear` needs when the floor is all the base body can touch: per collidable geom of
        the base (all upright cylinders on its axis, else None) its centre height in the base frame,
        half-height, radius and the height the floor plane reaches with the pair's contact margin [m],
        one tuple each. None when the floor is not a horizontal plane."""
        floor = m.geom("floor").id
        flat = np.array_equal(m.geom_quat[floor], [1.0, 0.0, 0.0, 0.0]) and m.geom_bodyid[floor] == 0
        if m.geom_type[floor] != mujoco.mjtGeom.mjGEOM_PLANE or not flat:
            return None
        cylinders = []
        for g in np.flatnonzero((m.geom_bodyid == base) & ((m.geom_contype | m.geom_conaffinity) != 0)):
            upright = np.array_equal(m.geom_quat[g], [1.0, 0.0, 0.0, 0.0]) and not np.any(m.geom_pos[g, :2])
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CYLINDER or not upright:
                return None
            reach = float(m.geom_pos[floor, 2] + max(m.geom_margin[g], m.geom_margin[floor]))
            cylinders.append(
                (float(m.geom_pos[g, 2]), float(m.geom_size[g, 1]), float(m.geom_size[g, 0]), reach)
            )
        return tuple(cylinders) or None

    def _bumper_clear(self) -> bool:
        """True when no contact can press the bumper now: nothing but the floor is in the scene and every
        collidable geom of the base body is more than `FLOOR_CLEARANCE` above it (its lowest point from the
        free joint's pose). The touch sensor sums only contacts on the base body, so it reads exactly 0."""
        if self._floor_cylinders is None:
            return False
        a = self._qadr
        z, _, qx, qy, _ = self.data.qpos[a + 2 : a + 7].tolist()
        rzz = 1.0 - 2.0 * (qx * qx + qy * qy)  # z component of the base's z axis
        tilt = math.sqrt(max(0.0, 1.0 - rzz * rzz))
        for zc, half, radius, reach in self._floor_cylinders:
            if not z + zc * rzz - half * abs(rzz) - radius * tilt > reach + FLOOR_CLEARANCE:
                return False
        return True

    # ----------------------------------------------------------------------------------------- state
    def reset(self, pose: Pose2D | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Put the robot at rest at ``pose`` (x, y [m], theta [rad]); odometry restarts there."""
        p = finite_vector("pose", pose.as_array() if isinstance(pose, Pose2D) else pose, 3)
        if self.fleet is None:
            mujoco.mj_resetData(self.model, self.data)
        else:  # only this robot's state: the others in the same data keep theirs
            d = self.data
            d.qpos[self._own_qpos] = self.model.qpos0[self._own_qpos]
            d.qvel[self._own_dof] = 0.0
            d.qacc_warmstart[self._own_dof] = 0.0
            d.act[self._own_act] = 0.0
        self._angles_now: np.ndarray | None = None
        self._angles_time = math.nan
        for i, f in enumerate(self._faults):  # at rest, a brake holds at once
            self._brake_start[i] = None
            if f.locked:
                self.model.dof_damping[self._wheel_vadr[i]] = LOCK_DAMPING
        q = self.data.qpos
        q[self._qadr : self._qadr + 3] = (p[0], p[1], self._base_height)
        q[self._qadr + 3 : self._qadr + 7] = (math.cos(p[2] / 2), 0.0, 0.0, math.sin(p[2] / 2))
        mujoco.mj_forward(self.model, self.data)
        self._stage = _STALE if self.lazy_sensors else _FRESH
        self._theta = float(p[2])
        self._yaw = yaw_of_quat(q[self._qadr + 3 : self._qadr + 7])
        self._command = np.zeros(3)
        self._target = np.zeros(3)
        self._set_command(self._command)
        self._distance = 0.0
        self._rng = None if self.sensor_seed is None else np.random.default_rng(self.sensor_seed)
        self._ir: np.ndarray | None = None
        self._touching = False
        self.contact_onsets = 0
        """Times the robot body started touching the world since reset (one per contact episode)."""
        self.contact_steps = 0
        """Control periods that ended with the robot body touching the world."""
        if self._driver is not None:
            self._driver.update(self.data, 0.0)
            mujoco.mj_forward(self.model, self.data)
        self._odometry.reset(p, self.wheel_angles())
        if self.fleet is not None:  # the others' sensors see this robot where it now is
            self.fleet.moved(self)

    @property
    def time(self) -> float:
        """Simulated time in [s]."""
        return float(self.data.time)

    @property
    def motor_model(self) -> MotorModel:
        """The motors (`twin.types.MotorModel`): `RobotParams.wheel_acceleration_limit` into each wheel's
        lag (`RobotParams.motor_lag` unless set) and loop gain."""
        return self.params.motor_model()

    def step(self, wheel_speeds: np.ndarray) -> None:
        """Hold wheel speed set points [rad/s] for one control period and advance the physics.

        Set points beyond the motor limit are limited to it, as the robot's motor controller does, and
        the controller ramps towards them (`RobotParams.wheel_acceleration_limit`, `_ramp_command`).
        Raises ConfigError for anything but three finite numbers; MuJoCo never sees a NaN.
        """
        c0, c1, c2 = finite_floats("wheel_speeds", wheel_speeds, 3)
        lim = self.wheel_speed_limit
        # np.clip's values, without numpy's per-call overhead
        self._target = np.array([min(max(c0, -lim), lim), min(max(c1, -lim), lim), min(max(c2, -lim), lim)])
        # the fleet steps every robot's physics together (`twin.robot.fleet.Fleet.step`)
        if self.fleet is not None:
            self.fleet.stage(self)
            return
        q, a = self.data.qpos, self._qadr
        x0, y0 = q[a : a + 2].tolist()
        if self._brake_start != [None, None, None] or self._driver is not None:
            self._step_one_by_one()
        else:
            # the ramp reaches the target within a step or two of most periods (1.4 on average on the
            # paper's lemniscate): those steps one at a time, the rest at the target in one C call
            n = self.n_substeps
            while n and self._ramping():
                self._ramp_command()
                mujoco.mj_step(self.model, self.data)
                n -= 1
            if n:
                self._set_command(self._target)
                mujoco.mj_step(self.model, self.data, nstep=n)
        self._after_physics(x0, y0)

    def _busy(self) -> bool:
        """True while a physics step of this robot needs its own preparation (a ramp or a brake engaging)."""
        return self._brake_start != [None, None, None] or self._ramping()

    def _before_substep(self) -> None:
        """This robot's part of one physics step: the set point's ramp and any engaging brake."""
        if self._ramping():
            self._ramp_command()
        elif self.params.wheel_acceleration_limit is None:
            self._set_command(self._target)
        for i, t0 in enumerate(self._brake_start):
            if t0 is not None:
                frac = min(1.0, (self.time + self.timestep - t0) / LOCK_ENGAGE_TIME)
                d0 = self._damping0[i]
                self.model.dof_damping[self._wheel_vadr[i]] = d0 + frac * (LOCK_DAMPING - d0)
                if frac >= 1.0:
                    self._brake_start[i] = None

    def _after_physics(self, x0: float, y0: float) -> None:
        """Bookkeeping after a control period of physics that started with the base at (x0, y0) [m]."""
        q, a = self.data.qpos, self._qadr
        if self._world_geoms.size:
            touching = bool(self.world_contacts())
            self.contact_onsets += touching and not self._touching
            self.contact_steps += touching
            self._touching = touching
        self._stage = _STALE
        self._ir = None
        x1, y1, _, *quat = q[a : a + 7].tolist()  # plain floats: the same arithmetic, no numpy scalars
        self._distance += math.hypot(x1 - x0, y1 - y0)
        yaw = yaw_of_quat(quat)
        d = yaw - self._yaw
        d -= 2.0 * math.pi * round(d / (2.0 * math.pi))
        self._theta += d
        self._yaw = yaw
        self._angles_now = None
        angles = self.wheel_angles()
        self._angles_now, self._angles_time = angles, self.data.time
        self._odometry.update(angles, self.control_period, d)

    def _set_command(self, cmd: np.ndarray) -> None:
        self._command = cmd
        self.data.ctrl[self._motor_slice] = cmd * self._gear

    def _ramping(self) -> bool:
        """True while the applied set point has not reached the target (the controller is ramping)."""
        if self.params.wheel_acceleration_limit is None:
            return False
        return self._command.tolist() != self._target.tolist()

    def _ramp_command(self) -> None:
        """One physics step of the motor controller's ramp towards the target set point.

        The whole change is scaled so that no wheel's set point moves faster than
        `RobotParams.wheel_acceleration_limit`: the three set points arrive together and the robot keeps
        the commanded direction while it accelerates (ramping each wheel on its own turned the robot
        during a sideways step, 3.7 cm/m of drift against 1.4 without a ramp).
        """
        d = self._target - self._command
        d0, d1, d2 = d.tolist()
        big = max(abs(d0), abs(d1), abs(d2))
        dw = self.params.wheel_acceleration_limit * self.timestep
        self._set_command(self._target if big <= dw else self._command + d * (dw / big))

    def _step_one_by_one(self) -> None:
        """The physics steps of one control period, one at a time: the set point ramps, engaging brakes'
        damping ramps, and what moves is where the world says before every step."""
        m = self.model
        for _ in range(self.n_substeps):
            self._before_substep()
            if self._driver is not None:
                self._driver.update(self.data, self.data.time)
            mujoco.mj_step(m, self.data)

    def step_twist(self, twist: np.ndarray) -> None:
        """One control period with the wheel speeds that J gives for a local twist [m/s, m/s, rad/s].

        A twist beyond the motor limit is scaled down as a whole (direction kept).
        """
        wheels = kinematics.twist_to_wheel_speeds(finite_vector("twist", twist, 3), self.params)
        self.step(kinematics.scale_to_limit(wheels, self.wheel_speed_limit)[0])

    # ---------------------------------------------------------------------------------- ground truth
    def pose(self) -> Pose2D:
        """Ground-truth planar pose of the base; θ is continuous (turns accumulate, like the odometry's)."""
        q = self.data.qpos
        return Pose2D(float(q[self._qadr]), float(q[self._qadr + 1]), self._theta)

    def twist(self) -> np.ndarray:
        """Ground-truth local twist ``(vx, vy, ω)`` in [m/s, m/s, rad/s]."""
        v = self.data.qvel
        a = self._vadr
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        vx, vy = v[a], v[a + 1]
        # free-joint angular velocity is in the body frame; its z is the yaw rate on a flat floor
        return np.array([c * vx + s * vy, -s * vx + c * vy, v[a + 5]])

    def height(self) -> float:
        """Height of the base frame above the floor in [m] (wheel-axle height)."""
        return float(self.data.qpos[self._qadr + 2])

    def distance_travelled(self) -> float:
        """Path length of the base since reset in [m] (sampled every control period)."""
        return self._distance

    def body_frames(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World position [m] and rotation matrix of the base and the wheels, for visualisation."""
        out = {}
        for name in ("base", *WHEELS):
            b = self.data.body(self._n(name))
            out[name] = (b.xpos.copy(), b.xmat.reshape(3, 3).copy())
        return out

    # ------------------------------------------------------------------------------------ robot side
    def wheel_angles(self) -> np.ndarray:
        """Encoder angles of the three wheels in [rad], quantised to the encoder's counts if it has any."""
        # read up to three times per PID period (odometry, PID, sample): the step's own, while nothing
        # has moved since (only `step` and `reset` move the twin)
        if self._angles_now is not None and self._angles_time == self.data.time:
            return self._angles_now.copy()
        return quantise(self.data.qpos[self._wheel_qadr].copy(), self._counts)

    def wheel_speeds(self) -> np.ndarray:
        """Encoder speeds of the three wheels in [rad/s]."""
        return self.data.qvel[self._wheel_vadr].copy()

    def wheel_command(self) -> np.ndarray:
        """The wheel speed set points [rad/s] applied in the last step (after limiting)."""
        return self._command.copy()

    def wheel_normal_forces(self) -> np.ndarray:
        """Floor normal force on each wheel's rollers in [N] (0: the wheel is off the floor), from the
        contacts of the last physics step."""
        out = np.zeros(3)
        if not hasattr(self, "_roller_wheel"):
            self._roller_wheel = {int(g): i for i in range(3) for g in self._roller_geom[i]}
        f6 = np.zeros(6)
        d = self.data
        for k in range(d.ncon):
            c = d.contact[k]
            i = self._roller_wheel.get(int(c.geom1), self._roller_wheel.get(int(c.geom2)))
            if i is not None and c.efc_address >= 0:
                mujoco.mj_contactForce(self.model, d, k, f6)
                out[i] += f6[0]
        return out

    def motor_torques(self) -> np.ndarray:
        """Motor shaft torques [N m] of the three motors."""
        return self.data.actuator_force[self._motor_slice].copy()

    def odometry(self) -> Pose2D:
        """The robot's own dead-reckoned pose (encoders, nominal wheel radius and L)."""
        p = self._odometry.pose
        return Pose2D(float(p[0]), float(p[1]), float(p[2]))

    def odometry_twist(self) -> np.ndarray:
        """The odometry's local twist over the last control period [m/s, m/s, rad/s]."""
        return self._odometry.twist.copy()

    def _sensordata(self) -> np.ndarray:
        # mj_step evaluates sensors before it integrates, so after a step they are one physics step old
        # (and with lazy sensors not computed at all); a forward pass brings them to the current state.
        # It leaves the state and the next step untouched: mj_step recomputes everything from the state.
        if self._stage < _FRESH:
            with self._sensors_on():
                mujoco.mj_forward(self.model, self.data)
            self._stage = _FRESH
        return self.data.sensordata

    def _positions(self) -> np.ndarray:
        # position-stage sensors (the rangefinders) need only the kinematics: no contacts, no solver
        if self._stage < _POSITIONS:
            with self._sensors_on():
                mujoco.mj_kinematics(self.model, self.data)
                mujoco.mj_sensorPos(self.model, self.data)
            self._stage = _POSITIONS
        return self.data.sensordata

    @contextmanager
    def _sensors_on(self) -> Iterator[None]:
        flags = self.model.opt.disableflags
        self.model.opt.disableflags = flags & ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        try:
            yield
        finally:
            self.model.opt.disableflags = flags

    def sensor(self, name: str) -> np.ndarray:
        """MuJoCo reading of the sensor called ``name`` at the current state."""
        if name not in self._sensor_adr:
            raise ConfigError(f"unknown sensor {name!r}; valid names: {', '.join(self._sensor_adr)}")
        adr, dim = self._sensor_adr[name]
        return self._sensordata()[adr : adr + dim].copy()

    def distances(self) -> np.ndarray:
        """The nine IR readings in [m] as the robot's API reports them (`twin.robot.sensors.ir_distances`):
        beam fans, the Sharp response and its noise; 0.04 m at the minimum, 0.41 m with nothing in range.

        One reading per instant: reading again before the next step returns the same values (the sensors
        sample once; every layer that looks at this instant sees the same noise draw)."""
        from twin.robot.sensors import IR, ir_distances, ir_nothing_seen

        if self._ir is None:
            if self._ir_blind:  # an empty floor: the same readings without casting rays (tested)
                self._ir = ir_nothing_seen(len(self.distance_sensors), IR, self._rng)
            else:
                self._positions()
                self._ir = ir_distances(
                    self.model, self.data, self._rng, sites=self.distance_sensors, body=self._n("base")
                )
        return self._ir.copy()

    def scan(self) -> LaserScan:
        """One scan of the optional laser scanner (`twin.robot.sensors.laser_scan`, the paper's URDF
        scanner)."""
        from twin.robot.sensors import laser_scan

        self._positions()
        return laser_scan(self.model, self.data, self._rng, body=self._n("base"))

    def world_contacts(self) -> list[tuple[str, float]]:
        """Contacts of the robot body with the world's geoms now: (geom name, distance [m]); empty
        without a world. Floor contacts do not count."""
        if not self._world_geoms.size or self.data.ncon == 0:
            return []
        g = self.data.contact.geom[: self.data.ncon]
        mine = self._robot_geom[g]
        theirs = self._world_geom[g]
        hit = (mine[:, 0] & theirs[:, 1]) | (mine[:, 1] & theirs[:, 0])
        if not hit.any():
            return []
        dist = self.data.contact.dist[: self.data.ncon]
        return [
            (self.model.geom(int(a if theirs[k, 0] else b)).name, float(dist[k]))
            for k, (a, b) in enumerate(g)
            if hit[k]
        ]

    def gyro(self) -> np.ndarray:
        """Angular velocity in the IMU frame in [rad/s] (z is the yaw rate): what MuJoCo's gyro sensor
        computes, read from the free joint's body-frame angular velocity through the IMU site's fixed
        rotation, so it needs no forward pass (`tests/test_sim.py` checks it against the sensor)."""
        a = self._vadr + 3
        return self._imu_rot_t @ self.data.qvel[a : a + 3]

    def bumper_force(self) -> float:
        """Normal contact force on the bumper strip in [N] (0 without a forward pass when nothing can touch
        it, `_bumper_clear`)."""
        if self._bumper_clear():
            return 0.0
        return float(self.sensor("bumper")[0])

    def bumper(self) -> bool:
        """True while something presses the bumper strip."""
        return self.bumper_force() > BUMPER_THRESHOLD

    def sensors(self) -> SensorReadings:
        """All sensor readings at the current time."""
        force = self.bumper_force()
        return SensorReadings(
            wheel_angles=self.wheel_angles(),
            wheel_speeds=np.concatenate([self.sensor(f"{w}_speed") for w in WHEELS]),
            gyro=self.sensor("gyro"),
            accelerometer=self.sensor("accelerometer"),
            distances=self.distances(),
            bumper=force > BUMPER_THRESHOLD,
            bumper_force=force,
        )

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since reset, by name (empty when all is well)."""
        return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(self.data.warning) if w.number}

    # ------------------------------------------------------------------------------- wheels, faults
    def wheel_radii(self) -> np.ndarray:
        """Envelope radius each wheel rolls on now in [m] (the contact sinks it by about 0.2 mm)."""
        return self.params.wheel_radius * np.array([self.wheel(i).radius_scale for i in range(3)])

    def set_fault(self, i: int, kind: str, value: float | None = None) -> None:
        """Give wheel ``i`` (0..2) a fault from now on (see `twin.types.WHEEL_FAULTS`).

        ``locked``: the wheel brakes (its hinge gets `LOCK_DAMPING`; the motor keeps pushing);
        ``free``: the motor gives no torque and the wheel rolls; ``weak``: torque limit × ``value``
        in (0, 1]; ``worn``: rolling radius − ``value`` × radius, ``value`` in [0, 0.5), applied to the
        rollers' geometry as a step (the robot drops onto the smaller wheel within a few steps).
        """
        i = wheel_index(i)
        self._faults[i] = fault_with(self._faults[i], kind, value)
        self._apply_wheel(i)

    def clear_faults(self, i: int | None = None) -> None:
        """Heal wheel ``i`` (0..2), or all wheels when ``i`` is None."""
        for k in range(3) if i is None else (wheel_index(i),):
            self._faults[k] = WheelFaults()
            self._apply_wheel(k)

    def restore_wheel(self, i: int | None = None) -> None:
        """Undo `set_wheel` on wheel ``i`` (0..2), or on all wheels when ``i`` is None: the parameters the
        twin was built with (faults stay; `clear_faults` heals them)."""
        for k in range(3) if i is None else (wheel_index(i),):
            self._wheels[k] = self._built[k]
            self._apply_wheel(k)

    def _check_wheel_change(self, roller_friction: float | None) -> None:
        if roller_friction is not None and not self.contact_pairs:
            raise ConfigError("roller_friction can change at run time only with contact_pairs=True")

    def _wheel_changed(self, i: int) -> None:
        self._apply_wheel(i)

    def _apply_wheel(self, i: int) -> None:
        m, w, f = self.model, self.wheel(i), self._faults[i]
        a = self._motor_ids[i]
        m.actuator_forcerange[a] = (-w.torque_limit, w.torque_limit)
        m.actuator_gainprm[a, 0] = w.kv * w.loop_gain
        m.actuator_biasprm[a, 2] = -w.kv
        if f.locked and self._brake_start[i] is None and m.dof_damping[self._wheel_vadr[i]] != LOCK_DAMPING:
            self._brake_start[i] = self.time  # engages over LOCK_ENGAGE_TIME (see there), in step()
        elif not f.locked:
            self._brake_start[i] = None
            m.dof_damping[self._wheel_vadr[i]] = self._damping0[i]
        pairs = self._roller_pairs[i]
        if pairs.size:
            mu = w.roller_friction
            m.pair_friction[pairs] = self._pair_friction0[pairs]
            if mu is not None:
                m.pair_friction[pairs, :2] = mu
        if w.radius_scale != self._applied_scale[i]:
            ratio = w.radius_scale / self._built[i].radius_scale
            pos, size, rbound, aabb = self._compiled_geometry[i]
            bodies, geoms = self._roller_body[i], self._roller_geom[i]
            m.body_pos[bodies] = pos * np.array([ratio, ratio, 1.0])
            m.geom_size[geoms] = size * ratio
            m.geom_rbound[geoms] = rbound * ratio
            m.geom_aabb[geoms] = aabb * ratio  # centre 0 and half extents of a capsule scale together
            self._applied_scale[i] = w.radius_scale
        self._stage = _STALE
        self._ir = None


def fault_with(faults: WheelFaults, kind: str, value: float | None = None) -> WheelFaults:
    """``faults`` with one more fault ``kind`` (see `Twin.set_fault` for kinds and values)."""
    choice("fault", kind, WHEEL_FAULTS)
    if kind in ("locked", "free"):
        if value is not None:
            raise ConfigError(f"fault {kind!r} takes no value, got {value!r}")
        return replace(faults, **{kind: True})
    v = finite_float(f"{kind} value", value)
    if kind == "weak":
        if not 0.0 < v <= 1.0:
            raise ConfigError(f"weak value must be in (0, 1], got {v}")
        return replace(faults, weak=v)
    if not 0.0 <= v < 0.5:
        raise ConfigError(f"worn value must be in [0, 0.5), got {v}")
    return replace(faults, worn=v)


def wheel_index(i: int) -> int:
    """``i`` as a wheel index 0..2, or ConfigError."""
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i <= 2:
        raise ConfigError(f"wheel index must be 0, 1 or 2 (wheels 1..3), got {i!r}")
    return int(i)
