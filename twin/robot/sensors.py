"""The robot's range sensors as the real ones behave: nine Sharp IR sensors and an optional laser scanner.

Both are functions of ``(model, data, ..., rng)`` that cast rays with ``mujoco.mj_multiRay`` against any
compiled model (the robot's own body excluded), so they work with or without a world and with whatever
the loop steps. ``rng=None`` gives the noise-free reading.

**IR distance sensors** (:func:`ir_distances`). The Robotino's nine IR sensors (40° apart, 4–30 cm) are
Sharp triangulation sensors of the GP2D120 / GP2Y0A41SK0F kind (Webots' Robotino model uses these two).
Their analog output falls with distance; the fit ``V = 0.5131 d^-0.5735 - 0.6143`` [V, d in m] of the
GP2D120 datasheet curve is the one in Webots' sensor guide (``docs/guide/distancesensor-sensors.md``,
cyberbotics/webots). This module models:

- a beam with width: a horizontal fan of ``rays`` rays over ±``half_angle`` (default 7 rays over ±6°, so
  rays are ≤ 1.05 cm apart at 30 cm and a 2 cm pole anywhere in the beam is hit); the position-sensitive
  detector sees the centroid of the returned light, so the output voltage is the mean of the rays' voltages
  weighted by a Gaussian beam profile and the 1/d² return of each ray that hits;
- the voltage noise (σ = 10 mV, about 1 mm at 10 cm and 5 mm at 30 cm through the curve's slope);
- the conversion back to metres that the robot's firmware does (the REST API ``/data/distancesensorarray``
  serves metres), here the exact inverse of the same curve;
- what the API reports with nothing in range: not 0.30. With no return the sensor's output sits at its
  floor voltage, about 0.25–0.3 V for the GP2D120 (its datasheet curve flattens there beyond 30–40 cm), and
  the voltage → metre conversion maps the floor to about 0.41 m (Webots' inverse fit
  ``d = 0.1594 V^-0.8533 - 0.02916`` gives 0.416 m at 0.3 V). Client programs for the robot reportedly
  test ``reading < 0.35`` for an obstacle, which only works if an empty field reads above 0.35; a ROS 2
  Robotino node derived from REC's (``DistanceSensorArrayROS.cpp``) publishes only readings within
  [0.04, 0.30] as valid ranges. No Festo document found states the idle value; ``out_of_range = 0.41``
  m is this inference, one parameter to change if a real robot says otherwise. Objects between 0.30 and
  0.41 m read their distance with growing noise, as the real output keeps falling there; below 4 cm the
  reading is clamped at 0.04 (a real Sharp folds back below about 3 cm; the bumper covers that range).

Limits worth knowing: the beams are 40° apart, so a thin pole *between two sensors* (20° off each axis)
is outside every beam at any distance; only wide obstacles are seen there.

**Laser scanner** (:func:`laser_scan`). The paper's URDF carries a scanner of about 683 beams, 0.1–4 m: a
Hokuyo URG-04LX (datasheet: 240° field, 0.36° = 360°/1024 step, 683 steps, 20–4095 mm, accuracy ±10 mm
up to 1 m and ±1 % of the range beyond, taken here as the noise σ; 100 ms per scan). Ranges are in
[m]; a beam with no return within ``range_max`` reads +inf and one closer than ``range_min`` reads -inf
(the ROS REP 117 convention).
:func:`scan0_json` gives the REST API's ``/data/scan0`` object (fields of the openrobotino.org REST API page:
seq, stamp, angle_min, angle_max, angle_increment, time_increment, scan_time, range_min, range_max,
ranges, intensities); JSON has no infinities, so a missing return is 0.0 there (below range_min, which
clients discard, as the Hokuyo's own error codes 0–19 mm are).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.errors import ConfigError
from twin.params import ROBOTINO4

IR_SITES = tuple(f"ir{n}" for n in range(1, 10))
ROBOT_BODY = "base"


@dataclass(frozen=True)
class SharpIR:
    """A Sharp-type IR distance sensor (see the module doc for the sources of each number).

    Attributes:
        range: Specified range (min, max) [m].
        out_of_range: What the API reports with nothing seen [m] (the floor voltage's distance).
        half_angle: Half width of the beam [rad].
        rays: Rays across the beam (odd, so one is on the axis).
        voltage_noise: σ of the output voltage [V].
        a, b, c: The response ``V = a d^-b - c`` [V, d in m].
    """

    range: tuple[float, float] = ROBOTINO4.distance_sensor_range
    out_of_range: float = 0.41
    half_angle: float = math.radians(6.0)
    rays: int = 7
    voltage_noise: float = 0.01
    a: float = 0.5131
    b: float = 0.5735
    c: float = 0.6143

    @functools.cached_property
    def floor_voltage(self) -> float:
        """The output voltage [V] with nothing in range (`voltage` at ``out_of_range``)."""
        return float(self.voltage(self.out_of_range))

    def voltage(self, d: np.ndarray | float) -> np.ndarray:
        """Output voltage [V] for an object at ``d`` [m] (floor voltage beyond ``out_of_range``)."""
        dd = np.clip(np.asarray(d, dtype=float), 1e-3, self.out_of_range)
        return self.a * dd ** (-self.b) - self.c

    def distance(self, v: np.ndarray | float) -> np.ndarray:
        """The firmware's conversion of a voltage [V] to metres, clamped to [range[0], out_of_range]."""
        vv = np.maximum(np.asarray(v, dtype=float), self.floor_voltage)
        d = ((vv + self.c) / self.a) ** (-1.0 / self.b)
        # np.clip's values without its Python wrapper (a few µs on nine readings, every PID period)
        return np.minimum(np.maximum(d, self.range[0]), self.out_of_range)

    def ray_angles(self) -> np.ndarray:
        return np.linspace(-self.half_angle, self.half_angle, self.rays) if self.rays > 1 else np.zeros(1)


IR = SharpIR()


@dataclass(frozen=True)
class LaserSpec:
    """A planar laser scanner (defaults: Hokuyo URG-04LX with the paper's URDF range 0.1–4 m).

    Attributes:
        beams: Number of beams.
        angle_increment: Angle between beams [rad].
        range_min, range_max: Valid range [m].
        sigma_near: Range noise σ up to 1 m [m]; beyond, ``sigma_rel`` × range.
        sigma_rel: Relative range noise beyond 1 m.
        scan_time: Time of one scan [s].
        mount: Scanner origin in the robot body frame [m] (on the top plate, 0.31 m above the floor).
    """

    beams: int = 683
    angle_increment: float = 2.0 * math.pi / 1024
    range_min: float = 0.1
    range_max: float = 4.0
    sigma_near: float = 0.01
    sigma_rel: float = 0.01
    scan_time: float = 0.1
    mount: tuple[float, float, float] = (0.10, 0.0, 0.2475)

    def angles(self) -> np.ndarray:
        """Beam angles [rad] in the scanner frame (x forward, counter-clockwise), symmetric about 0."""
        return (np.arange(self.beams) - 0.5 * (self.beams - 1)) * self.angle_increment


URG04LX = LaserSpec()


@dataclass(frozen=True)
class LaserScan:
    """One scan: ``ranges`` (N,) [m] (±inf: no valid return), ``angles`` (N,) [rad] in the scanner frame,
    the scanner's world ``origin`` (x, y) [m] and ``heading`` [rad], the time ``stamp`` [s]."""

    ranges: np.ndarray
    angles: np.ndarray
    origin: np.ndarray
    heading: float
    stamp: float
    spec: LaserSpec

    def points(self) -> np.ndarray:
        """World (x, y) [m] of the valid returns, (M, 2)."""
        ok = np.isfinite(self.ranges)
        a = self.heading + self.angles[ok]
        r = self.ranges[ok]
        return self.origin + np.column_stack([r * np.cos(a), r * np.sin(a)])


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ConfigError(f"model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return i


def _fan(model, data, origin, directions, body, cutoff) -> np.ndarray:
    n = len(directions)
    geomid = np.zeros(n, dtype=np.int32)
    dist = np.zeros(n)
    mujoco.mj_multiRay(model, data, np.asarray(origin, float), np.ascontiguousarray(directions).ravel(),
                       None, True, body, geomid, dist, None, n, cutoff)
    return np.where(geomid >= 0, dist, np.inf)


def ir_rays(model: mujoco.MjModel, data: mujoco.MjData, sites=IR_SITES, body: str = ROBOT_BODY,
            sensor: SharpIR = IR) -> np.ndarray:
    """Geometric distance [m] along each ray of each IR beam, (len(sites), rays); inf = no hit."""
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    a = sensor.ray_angles()
    c, s = np.cos(a), np.sin(a)
    out = np.empty((len(sites), len(a)))
    for k, name in enumerate(sites):
        sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        z = data.site_xmat[sid].reshape(3, 3)[:, 2]
        # rotate the axis about the world vertical: the fan is horizontal, clear of the floor
        dirs = np.column_stack([c * z[0] - s * z[1], s * z[0] + c * z[1], np.full_like(a, z[2])])
        out[k] = _fan(model, data, data.site_xpos[sid], dirs, bid, sensor.out_of_range)
    return out


def ir_from_rays(
    rays: np.ndarray, sensor: SharpIR = IR, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Readings [m] of IR sensors from their per-ray distances (see the module doc for the model)."""
    a = sensor.ray_angles()
    width = max(0.5 * sensor.half_angle, 1e-9)
    profile = np.exp(-0.5 * (a / width) ** 2)  # Gaussian beam, σ = half the half-width
    hit = np.isfinite(rays) & (rays <= sensor.out_of_range)
    d = np.where(hit, rays, sensor.out_of_range)
    w = np.where(hit, profile / np.maximum(d, 1e-3) ** 2, 0.0)
    floor = float(sensor.voltage(sensor.out_of_range))
    wsum = w.sum(axis=1)
    v = np.where(wsum > 0, (w * sensor.voltage(d)).sum(axis=1) / np.where(wsum > 0, wsum, 1.0), floor)
    if rng is not None:
        v = v + rng.normal(0.0, sensor.voltage_noise, size=v.shape)
    return sensor.distance(v)


def ir_nothing_seen(n: int, sensor: SharpIR = IR, rng: np.random.Generator | None = None) -> np.ndarray:
    """Readings [m] of ``n`` IR sensors none of whose rays hits anything: `ir_from_rays` of all-inf rays,
    bit for bit and with the same noise draws, without the beam arithmetic."""
    if rng is None:
        return sensor.distance(np.full(n, sensor.floor_voltage))
    return sensor.distance(sensor.floor_voltage + rng.normal(0.0, sensor.voltage_noise, size=n))


def ir_distances(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator | None = None,
                 sites=IR_SITES, body: str = ROBOT_BODY, sensor: SharpIR = IR) -> np.ndarray:
    """The nine IR readings [m] as the robot's API reports them (needs kinematics current in ``data``)."""
    return ir_from_rays(ir_rays(model, data, sites, body, sensor), sensor, rng)


def laser_scan(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator | None = None,
               body: str = ROBOT_BODY, spec: LaserSpec = URG04LX) -> LaserScan:
    """One laser scan from the scanner on ``body`` at ``spec.mount`` (kinematics current in ``data``)."""
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    rot = data.xmat[bid].reshape(3, 3)
    origin = data.xpos[bid] + rot @ np.asarray(spec.mount)
    ang = spec.angles()
    dirs = (rot @ np.vstack([np.cos(ang), np.sin(ang), np.zeros_like(ang)])).T
    r = _fan(model, data, origin, dirs, bid, spec.range_max)
    if rng is not None:
        sigma = np.where(r <= 1.0, spec.sigma_near, spec.sigma_rel * np.where(np.isfinite(r), r, 0.0))
        r = r + np.where(np.isfinite(r), rng.normal(0.0, 1.0, size=r.shape) * sigma, 0.0)
    r = np.where(r > spec.range_max, np.inf, r)
    r = np.where(r < spec.range_min, -np.inf, r)
    heading = math.atan2(rot[1, 0], rot[0, 0])
    return LaserScan(r, ang, origin[:2].copy(), heading, float(data.time), spec)


def scan0_json(scan: LaserScan, seq: int = 0) -> dict:
    """The REST API's ``/data/scan0`` object for ``scan`` (angles [rad], ranges [m], stamp [ms])."""
    sp = scan.spec
    ranges = np.where(np.isfinite(scan.ranges), scan.ranges, 0.0)
    return {
        "seq": int(seq),
        "stamp": round(scan.stamp * 1000.0),
        "angle_min": float(scan.angles[0]),
        "angle_max": float(scan.angles[-1]),
        "angle_increment": float(sp.angle_increment),
        "time_increment": sp.scan_time / 1024,
        "scan_time": sp.scan_time,
        "range_min": sp.range_min,
        "range_max": sp.range_max,
        "ranges": [round(float(v), 4) for v in ranges],
        "intensities": [],
    }
