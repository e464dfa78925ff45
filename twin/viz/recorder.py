"""Rerun recordings of recorded runs, logged in columns after the fact.

A run's `RunLog` (``timeseries.csv`` + ``plans.npz``) is turned into one ``.rrd`` file with a few
``send_columns`` calls per entity, so the control loop never waits for the logger. Everything is on one
timeline, ``time``, in the run's own seconds (simulated seconds for the twin, robot seconds for a robot).

Entity paths, for a run logged under the name ``NAME`` (a single run leaves ``NAME/`` out):

    /world/floor                          floor slab sized to the paths
    /world/map/static                     the world's walls and obstacles: outlines at floor and top height
    /world/map/moving<i>, robot<i>        moving obstacles and other robots: outline, moved over time
    /world/NAME/robot                     base pose (truth, else estimate, else odometry) at axle height
    /world/NAME/robot/body, top, front    chassis, lid, heading marker (static)
    /world/NAME/robot/bumper              bumper band; red while pressed
    /world/NAME/robot/wheelN/spin         wheel N turning at its measured angle; hub + rollers below it
    /world/NAME/robot/ir                  the nine distance-sensor rays, as long as their readings
    /world/NAME/robot/cmd/linear|angular  applied command arrows (1 s of motion; ω along z)
    /world/NAME/path/<kind>               whole reference / truth / estimate / odometry paths (static)
    /world/NAME/pose/<kind>               heading arrows at the current reference and estimate
    /world/NAME/plan                      the MPC's predicted horizon at each MPC step
    /plots/NAME/{x,y,theta}/<kind>        pose [m, m, rad]; kind: reference, truth, estimate, odometry
    /plots/NAME/error/{x,y,theta}         tracking error actual - reference [m, m, rad] (run log err_*)
    /plots/NAME/wheelN/{reference,measured}  wheel speeds [rad/s]
    /plots/NAME/cmd/{vx,vy,omega}         applied local twist [m/s, m/s, rad/s]
    /plots/NAME/mpc/solve_time, status    MPC solve time [ms] and status code, at MPC steps only
    /plots/NAME/ir/irN, /plots/NAME/bumper   distance readings [m] and bumper state (0/1)
    /plots/difference/{x,y,theta}         a mirror's real − twin pose (``record_runs(difference=...)``)

The same logger streams a running experiment live (`twin.viz.live`), a batch of rows at a time.

Each plot entity holds only the finite samples of its column, so a complete twin run has exactly
``len(log)`` rows on ``/plots/x/truth``. θ series are unwrapped for plotting (same angles, no 2π jumps).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.errors import ConfigError
from twin.kinematics import wrap_angle
from twin.params import ROBOTINO4, RobotParams
from twin.runlog import RunLog

APP_ID = "twin"
TIMELINE = "time"
RRD_NAME = "run.rrd"
DIFFERENCE = "difference"
"""Plot group (and ``/plots/difference/{x,y,theta}``) of a mirror's real − twin pose."""

_MAP_COLORS = {
    "wall": (190, 190, 184, 255),
    "obstacle": (204, 102, 51, 255),
    "moving": (230, 191, 26, 255),
    "robot": (51, 115, 204, 255),
}
"""Colours of the world's parts (as in the MuJoCo scene)."""
POSE_KINDS = {"ref": "reference", "true": "truth", "est": "estimate", "odom": "odometry"}
"""Column suffix -> entity name of the pose sources a log may have."""
ACTUAL_ORDER = ("true", "est", "odom")
"""Which pose stands for 'where the robot was': truth if the log has it, else estimate, else odometry."""

_COLORS = {
    "ref": (90, 90, 90, 255),
    "true": (31, 119, 180, 255),
    "est": (255, 127, 14, 255),
    "odom": (44, 160, 44, 255),
    "meas": (31, 119, 180, 255),
    "cmd": (214, 39, 40, 255),
    "plan": (148, 103, 189, 255),
}
_RUN_TINTS = ((1.0, 1.0, 1.0), (0.55, 0.55, 0.55), (1.0, 0.6, 1.0), (0.6, 1.0, 1.0))
"""Colour multipliers telling runs apart when several share a recording."""

# Visual-only proportions of the chassis (the MJCF's; they play no part in the physics shown here).
_GROUND_CLEARANCE = 0.03
_BUMPER_BAND = 0.04
_HUB_FRACTION = 0.9
"""Hub radius as a fraction of the roller-centre radius."""


@dataclass(frozen=True)
class RecordingInfo:
    """What an ``.rrd`` file holds, read back with rerun's own reader.

    Attributes:
        path: The file.
        entities: Entity paths with data (the recording's properties left out), sorted.
        rows: Rows on the ``time`` timeline per entity (static data not counted).
        samples: Rows of the run's main plot (``/plots/x/truth`` or the first pose series), 0 if none.
        size_bytes: File size in [bytes].
    """

    path: Path
    entities: tuple[str, ...]
    rows: dict[str, int]
    samples: int
    size_bytes: int


# --------------------------------------------------------------------------------------------- helpers
def _tint(color: tuple[int, int, int, int], run_index: int) -> tuple[int, int, int, int]:
    k = _RUN_TINTS[run_index % len(_RUN_TINTS)]
    return (*(min(255, round(c * f)) for c, f in zip(color[:3], k, strict=True)), color[3])


def _column(log: RunLog, name: str) -> np.ndarray | None:
    """The column as float array, or None if absent or without a single finite value."""
    if name not in log:
        return None
    v = np.asarray(log[name], dtype=float)
    return v if np.isfinite(v).any() else None


def _pose(log: RunLog, kind: str) -> np.ndarray | None:
    xyt = log.xyt(kind)
    if xyt is None or not np.isfinite(xyt).all(axis=1).any():
        return None
    return np.asarray(xyt, dtype=float)


def _unwrap(theta: np.ndarray) -> np.ndarray:
    """Unwrap the finite part of an angle series, leaving NaN where it was."""
    out = theta.copy()
    ok = np.isfinite(theta)
    out[ok] = np.unwrap(theta[ok])
    return out


def _yaw_quaternions(angle: np.ndarray) -> np.ndarray:
    """``(N, 4)`` quaternions ``(x, y, z, w)`` of rotations by ``angle`` [rad] about +z."""
    h = 0.5 * np.asarray(angle, dtype=float)
    z = np.zeros_like(h)
    return np.column_stack([z, z, np.sin(h), np.cos(h)])


def _quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` of a proper rotation matrix (Shepperd's method)."""
    tr = np.trace(m)
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` turning +z onto the unit vector ``direction``."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -1.0 + 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([*axis, 1.0 + c])
    return q / np.linalg.norm(q)


def wheel_frame(params: RobotParams, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and rotation matrix of wheel ``n`` (1..3) in the base frame, at wheel angle 0.

    As in the MJCF: local x up, y the wheel's driving direction, z the hinge axis pointing inwards, so a
    positive wheel angle turns the wheel about its local +z (the recorder's ``wheelN/spin``).
    """
    a = float(params.wheel_angles[n - 1])
    ca, sa = math.cos(a), math.sin(a)
    rotation = np.column_stack([[0.0, 0.0, 1.0], [-sa, ca, 0.0], [-ca, -sa, 0.0]])
    return np.array([params.wheel_distance * ca, params.wheel_distance * sa, 0.0]), rotation


def _times(log: RunLog, offset: float) -> np.ndarray:
    t = np.asarray(log["t"], dtype=float)
    if len(t) and not np.isfinite(t).all():
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ConfigError(f"run log column 't' has a non-finite time at row {bad}; times must be finite [s]")
    return t - offset


# ------------------------------------------------------------------------------------------ the logger
class _RunLogger:
    """Logs one RunLog into a recording under ``/world/<name>`` and ``/plots/<name>``."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        log: RunLog,
        name: str,
        run_index: int,
        offset: float,
        params: RobotParams,
        base: tuple[int, int, int, int] | None = None,
    ) -> None:
        self.rec = rec
        self.base = base
        self.log = log
        self.name = name
        self.world = f"/world/{name}" if name else "/world"
        self.plots = f"/plots/{name}" if name else "/plots"
        self.label = f"{name} " if name else ""
        self.i = run_index
        self.offset = offset
        self.t = _times(log, offset)
        self.p = params
        self.poses = {k: p for k in POSE_KINDS if (p := _pose(log, k)) is not None}
        self.plot_entities: dict[str, list[str]] = {}
        """Plot group -> entity paths, for the blueprint."""

    def color(self, kind: str) -> tuple[int, int, int, int]:
        if self.base is not None:  # one colour per robot: its reference and plans paler
            if kind in ("ref", "plan"):
                return (*(round(c + 0.5 * (255 - c)) for c in self.base[:3]), self.base[3])
            return self.base
        return _tint(_COLORS[kind], self.i)

    def send(self, path: str, mask: np.ndarray | None, columns: rr.ComponentColumnList | list) -> int:
        """send_columns for the rows in ``mask`` (all if None); returns the number of rows sent."""
        t = self.t if mask is None else self.t[mask]
        if len(t) == 0:
            return 0
        self.rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=columns)
        return len(t)

    def scalar(
        self, group: str, path: str, values: np.ndarray, series: str, color: tuple, *, points: bool = False
    ) -> None:
        """One plotted series: its finite samples on the timeline, its name and colour as static style."""
        ok = np.isfinite(values)
        if not ok.any():
            return
        style = rr.SeriesPoints if points else rr.SeriesLines
        self.rec.log(path, style(names=[f"{self.label}{series}"], colors=[color]), static=True)
        self.send(path, ok, rr.Scalars.columns(scalars=values[ok]))
        self.plot_entities.setdefault(group, []).append(path)

    # ------------------------------------------------------------------------------------------- plots
    def log_plots(self) -> None:
        log, P = self.log, self.plots
        for axis_i, axis in enumerate(("x", "y", "theta")):
            for kind, pose in self.poses.items():
                v = pose[:, axis_i]
                if axis == "theta":
                    v = _unwrap(v)
                self.scalar(axis, f"{P}/{axis}/{POSE_KINDS[kind]}", v, POSE_KINDS[kind], self.color(kind))
        actual = next((k for k in ACTUAL_ORDER if k in self.poses), None)
        if "ref" in self.poses and actual is not None:
            e = self.poses[actual] - self.poses["ref"]
            e[:, 2] = wrap_angle(e[:, 2])
            for axis_i, axis in enumerate(("x", "y", "theta")):
                self.scalar(
                    "error",
                    f"{P}/error/{axis}",
                    e[:, axis_i],
                    f"e_{axis} ({POSE_KINDS[actual]})",
                    self.color(actual),
                )
        for n in (1, 2, 3):
            for col, series, kind in ((f"w{n}_ref", "reference", "ref"), (f"w{n}_meas", "measured", "meas")):
                if (v := _column(log, col)) is not None:
                    self.scalar(
                        f"wheel{n}", f"{P}/wheel{n}/{series}", v, f"wheel {n} {series}", self.color(kind)
                    )
        for col, series in (("vx_cmd", "vx"), ("vy_cmd", "vy"), ("omega_cmd", "omega")):
            if (v := _column(log, col)) is not None:
                self.scalar("cmd", f"{P}/cmd/{series}", v, series, self.color("cmd"))
        if (v := _column(log, "solve_time")) is not None:
            self.scalar("solve_time", f"{P}/mpc/solve_time", v * 1e3, "solve time [ms]", self.color("plan"))
        if (v := _column(log, "status")) is not None:
            self.scalar("status", f"{P}/mpc/status", v, "status", self.color("plan"), points=True)
        for n in range(1, len(self.p.distance_sensor_angles_deg) + 1):
            if (v := _column(log, f"ir{n}")) is not None:
                self.scalar(
                    "ir", f"{P}/ir/ir{n}", v, f"ir{n}", _tint((30 * n, 120, 255 - 25 * n, 255), self.i)
                )
        if (v := _column(log, "bumper")) is not None:
            self.scalar("bumper", f"{P}/bumper", v, "bumper", self.color("cmd"))
        self.log_faults()

    def log_faults(self) -> None:
        """Diagnosis residuals (`twin.faults.diagnosis`), their thresholds and the fault events
        (``log.meta["faults"]``: the summary's faults block, when the run folder has one)."""
        log, P = self.log, self.plots
        tints = ((230, 80, 60, 255), (60, 170, 80, 255), (70, 110, 230, 255))
        for n in (1, 2, 3):
            if (v := _column(log, f"r{n}_model")) is not None:
                self.scalar(
                    "fault_model", f"{P}/faults/r{n}_model", v, f"wheel {n}", _tint(tints[n - 1], self.i)
                )
            if (v := _column(log, f"worn{n}_est")) is not None:
                self.scalar(
                    "fault_yaw", f"{P}/faults/worn{n}_est", v, f"worn {n}", _tint(tints[n - 1], self.i)
                )
        if (v := _column(log, "r_yaw")) is not None:
            self.scalar("fault_yaw", f"{P}/faults/r_yaw", v, "r_yaw", self.color("cmd"))
        faults = self.log.meta.get("faults") or {}
        thr = (faults.get("thresholds") or {}).get("speed_threshold")
        if thr is not None and "fault_model" in self.plot_entities:
            for sign, name in ((1.0, "plus"), (-1.0, "minus")):
                self.scalar(
                    "fault_model",
                    f"{P}/faults/threshold_{name}",
                    np.full(len(self.t), sign * float(thr)),
                    "threshold",
                    (120, 120, 120, 255),
                )
        events = [
            (float(e["t"]), code, f"{label} {e.get('kind', '')} wheel {e.get('wheel')}")
            for code, label, key in (
                (1, "injected", "injected"),
                (2, "detected", "detected"),
                (3, "reconfigured", "reconfigured"),
            )
            for e in faults.get(key, [])
        ] + [(float(e["t"]), 4, f"{e['event']} wheels {e.get('wheels')}") for e in faults.get("events", [])]
        if events:
            events.sort()
            path = f"{P}/faults/events"
            t = np.array([e[0] for e in events]) - self.offset
            self.rec.log(
                path,
                rr.SeriesPoints(names=[f"{self.label}fault events"], colors=[(200, 40, 40, 255)]),
                static=True,
            )
            self.rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                columns=rr.Scalars.columns(scalars=np.array([float(e[1]) for e in events])),
            )
            self.plot_entities.setdefault("fault_events", []).append(path)
            for tt, _, text in events:
                self.rec.set_time(TIMELINE, duration=tt - self.offset)
                self.rec.log(f"{P}/faults/log", rr.TextLog(text, level="WARN"))

    # ------------------------------------------------------------------------------------------- world
    def log_world(self) -> None:
        W = self.world
        self.log_paths()
        for kind in ("ref", "est"):
            if kind in self.poses and (kind != "est" or "true" in self.poses):
                self.heading_arrows(f"{W}/pose/{POSE_KINDS[kind]}", self.poses[kind], self.color(kind))
        actual = next((k for k in ACTUAL_ORDER if k in self.poses), None)
        if actual is None:
            return
        self.log_robot(f"{W}/robot", self.poses[actual])
        self.log_plans(f"{W}/plan")

    def log_paths(self) -> None:
        """The whole paths so far, one static line strip per pose kind."""
        for kind, pose in self.poses.items():
            ok = np.isfinite(pose).all(axis=1)
            strip = np.column_stack([pose[ok, :2], np.full(ok.sum(), 0.002 + 0.001 * len(kind))])
            self.rec.log(
                f"{self.world}/path/{POSE_KINDS[kind]}",
                rr.LineStrips3D([strip], colors=[self.color(kind)], radii=[0.004]),
                static=True,
            )

    def heading_arrows(self, path: str, pose: np.ndarray, color: tuple) -> None:
        ok = np.isfinite(pose).all(axis=1)
        n = int(ok.sum())
        length = self.p.body_radius
        origins = np.column_stack([pose[ok, :2], np.full(n, 0.01)])
        vectors = np.column_stack([length * np.cos(pose[ok, 2]), length * np.sin(pose[ok, 2]), np.zeros(n)])
        self.rec.log(path, rr.Arrows3D.from_fields(colors=[color], radii=[0.008]), static=True)
        self.send(path, ok, rr.Arrows3D.columns(origins=origins, vectors=vectors))

    def log_robot(self, R: str, pose: np.ndarray) -> None:
        p, log = self.p, self.log
        ok = np.isfinite(pose).all(axis=1)
        n = int(ok.sum())
        # The base frame sits at wheel-axle height, as the twin's base body does.
        translation = np.column_stack([pose[ok, :2], np.full(n, p.wheel_radius)])
        self.send(
            R, ok, rr.Transform3D.columns(translation=translation, quaternion=_yaw_quaternions(pose[ok, 2]))
        )
        z_floor = -p.wheel_radius
        z_top = p.body_height - p.wheel_radius
        z_bumper = z_floor + _GROUND_CLEARANCE + _BUMPER_BAND
        body_len = z_top - z_bumper
        self.rec.log(
            f"{R}/body",
            rr.Cylinders3D(
                lengths=[body_len],
                radii=[p.body_radius],
                centers=[[0, 0, z_bumper + body_len / 2]],
                colors=[_tint((199, 204, 209, 90), self.i)],
                fill_mode="solid",
            ),
            static=True,
        )
        self.rec.log(
            f"{R}/front",
            rr.Boxes3D(
                half_sizes=[[0.1 * p.body_radius, 0.05 * p.body_radius, 0.005]],
                centers=[[0.75 * p.body_radius, 0, z_top + 0.005]],
                colors=[(230, 77, 26, 255)],
                fill_mode="solid",
            ),
            static=True,
        )
        bumper_args = dict(
            lengths=[_BUMPER_BAND],
            radii=[p.body_radius + 0.0035],
            centers=[[0, 0, z_floor + _GROUND_CLEARANCE + _BUMPER_BAND / 2]],
            fill_mode="solid",
        )
        free, pressed = (26, 26, 26, 170), (230, 30, 30, 230)
        b = _column(log, "bumper")
        if b is None:
            bumper_args["colors"] = [free]
        self.rec.log(f"{R}/bumper", rr.Cylinders3D(**bumper_args), static=True)
        if b is not None:
            bok = ok & np.isfinite(b)
            state = b > 0.5
            idx = np.flatnonzero(bok)
            keep = np.ones(len(idx), dtype=bool)
            keep[1:] = state[idx[1:]] != state[idx[:-1]]
            mask = np.zeros_like(bok)
            mask[idx[keep]] = True
            colors = np.where(state[mask][:, None], np.array(pressed), np.array(free)).astype(np.uint8)
            self.send(f"{R}/bumper", mask, rr.Cylinders3D.columns(colors=colors))
        self.log_wheels(R, ok)
        self.log_rays(R, ok)
        self.log_command(R, ok)

    def wheel_angles(self) -> np.ndarray | None:
        """``(N, 3)`` wheel angles [rad]: the encoders if logged, else the integral of the measured speeds."""
        cols = [_column(self.log, f"wheel{n}_angle") for n in (1, 2, 3)]
        if all(c is not None for c in cols):
            return np.column_stack(cols)
        speeds = [_column(self.log, f"w{n}_meas") for n in (1, 2, 3)]
        if any(s is None for s in speeds) or len(self.t) < 2:
            return None
        w = np.nan_to_num(np.column_stack(speeds))
        dt = np.diff(self.t)[:, None]
        return np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (w[1:] + w[:-1]) * dt, axis=0)])

    def log_wheels(self, R: str, ok: np.ndarray) -> None:
        p = self.p
        angles = self.wheel_angles()
        rc = p.roller_centre_radius
        n_rollers = p.rollers_per_row
        row_step = 2 * math.pi / n_rollers
        centres, quats = [], []
        for row in range(p.roller_rows):
            # rows staggered by half a roller pitch and one roller radius either side of the wheel plane
            phase = row * row_step / p.roller_rows
            offset = p.roller_radius * (1 if row % 2 == 0 else -1) if p.roller_rows > 1 else 0.0
            for k in range(n_rollers):
                phi = phase + k * row_step
                tangent = np.array([-math.sin(phi), math.cos(phi), 0.0])
                centre = np.array([rc * math.cos(phi), rc * math.sin(phi), offset])
                centres.append(centre - tangent * p.roller_half_length)
                quats.append(_quat_z_to(tangent))
        roller_color = _tint((38, 38, 38, 255), self.i)
        for n in (1, 2, 3):
            W = f"{R}/wheel{n}"
            translation, rotation = wheel_frame(p, n)
            self.rec.log(
                W,
                rr.Transform3D(translation=translation, quaternion=_quat_from_matrix(rotation)),
                static=True,
            )
            self.rec.log(
                f"{W}/spin/hub",
                rr.Cylinders3D(
                    lengths=[2.2 * p.roller_radius],
                    radii=[_HUB_FRACTION * rc],
                    colors=[_tint((140, 145, 153, 255), self.i)],
                    fill_mode="solid",
                ),
                static=True,
            )
            self.rec.log(
                f"{W}/spin/spoke",
                rr.LineStrips3D(
                    [[[0, 0, 1.15 * p.roller_radius], [rc, 0, 1.15 * p.roller_radius]]],
                    colors=[(230, 77, 26, 255)],
                    radii=[0.003],
                ),
                static=True,
            )
            self.rec.log(
                f"{W}/spin/rollers",
                rr.Capsules3D(
                    lengths=[2 * p.roller_half_length],
                    radii=[p.roller_radius],
                    translations=centres,
                    quaternions=quats,
                    colors=[roller_color],
                    fill_mode="solid",
                ),
                static=True,
            )
            if angles is not None:
                a = angles[:, n - 1]
                aok = ok & np.isfinite(a)
                self.send(f"{W}/spin", aok, rr.Transform3D.columns(quaternion=_yaw_quaternions(a[aok])))

    def log_rays(self, R: str, ok: np.ndarray) -> None:
        cols = [_column(self.log, f"ir{n}") for n in range(1, len(self.p.distance_sensor_angles_deg) + 1)]
        if any(c is None for c in cols):
            return
        d = np.column_stack(cols)
        rok = ok & np.isfinite(d).all(axis=1)
        n = int(rok.sum())
        if n == 0:
            return
        ang = np.deg2rad(np.asarray(self.p.distance_sensor_angles_deg))
        k = len(ang)
        u = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(k)])
        dist = d[rok]
        hit = dist < self.p.distance_sensor_range[1] - 1e-9
        seen, free = np.array([255, 60, 30, 255], np.uint8), np.array([120, 200, 120, 160], np.uint8)
        # origins never change and colours only when a ray starts or stops seeing something: log those
        # once / at the changes; the viewer combines them with the latest ray lengths
        self.rec.log(
            f"{R}/ir",
            rr.Arrows3D.from_fields(origins=u * self.p.body_radius, radii=[0.004]),
            static=True,
        )
        vectors = (dist[:, :, None] * u[None, :, :]).reshape(-1, 3)
        self.send(f"{R}/ir", rok, rr.Arrows3D.columns(vectors=vectors).partition([k] * n))
        change = np.ones(n, dtype=bool)
        change[1:] = (hit[1:] != hit[:-1]).any(axis=1)
        rows = np.flatnonzero(rok)[change]
        colors = np.where(hit[change][:, :, None], seen, free).reshape(-1, 4)
        mask = np.zeros_like(rok)
        mask[rows] = True
        self.send(f"{R}/ir", mask, rr.Arrows3D.columns(colors=colors).partition([k] * len(rows)))

    def log_command(self, R: str, ok: np.ndarray) -> None:
        vx, vy, w = (_column(self.log, c) for c in ("vx_cmd", "vy_cmd", "omega_cmd"))
        z = self.p.body_height - self.p.wheel_radius + 0.02
        if vx is not None and vy is not None:
            cok = ok & np.isfinite(vx) & np.isfinite(vy)
            vec = np.column_stack([vx[cok], vy[cok], np.zeros(int(cok.sum()))])
            self.rec.log(
                f"{R}/cmd/linear",
                rr.Arrows3D.from_fields(origins=[[0, 0, z]], colors=[self.color("cmd")], radii=[0.01]),
                static=True,
            )
            self.send(f"{R}/cmd/linear", cok, rr.Arrows3D.columns(vectors=vec))
        if w is not None:
            wok = ok & np.isfinite(w)
            vec = np.column_stack([np.zeros((int(wok.sum()), 2)), w[wok] * self.p.body_radius])
            self.rec.log(
                f"{R}/cmd/angular",
                rr.Arrows3D.from_fields(origins=[[0, 0, z]], colors=[(255, 190, 0, 255)], radii=[0.01]),
                static=True,
            )
            self.send(f"{R}/cmd/angular", wok, rr.Arrows3D.columns(vectors=vec))

    def log_plans(self, path: str) -> None:
        log = self.log
        if log.plans.ndim != 3 or len(log.plans) == 0 or len(log.plan_times) != len(log.plans):
            return
        t = np.asarray(log.plan_times, dtype=float) - self.offset
        plans = np.asarray(log.plans, dtype=float)
        ok = np.isfinite(t) & np.isfinite(plans).all(axis=(1, 2))
        if not ok.any():
            return
        plans, t = plans[ok], t[ok]
        m, h = plans.shape[:2]
        pts = np.concatenate([plans[:, :, :2], np.full((m, h, 1), 0.02)], axis=2)
        self.rec.log(
            path, rr.LineStrips3D.from_fields(colors=[self.color("plan")], radii=[0.006]), static=True
        )
        self.rec.send_columns(
            path,
            indexes=[rr.TimeColumn(TIMELINE, duration=t)],
            columns=rr.LineStrips3D.columns(strips=list(pts)),
        )
        self.rec.log(
            f"{path}/states",
            rr.Points3D.from_fields(colors=[self.color("plan")], radii=[0.015]),
            static=True,
        )
        self.rec.send_columns(
            f"{path}/states",
            indexes=[rr.TimeColumn(TIMELINE, duration=t)],
            columns=rr.Points3D.columns(positions=pts.reshape(-1, 3)).partition([h] * m),
        )


def pose_difference(real: RunLog, twin: RunLog) -> tuple[np.ndarray, np.ndarray, str] | None:
    """Real − twin pose at the real run's times (the twin interpolated, θ wrapped): times [s], ``(N, 3)``
    [m, m, rad] and the pose kind compared (truth when both have it, else odometry); None if neither."""
    for kind in ("true", "odom"):
        a, b = _pose(real, kind), _pose(twin, kind)
        if a is None or b is None:
            continue
        ok_a, ok_b = np.isfinite(a).all(axis=1), np.isfinite(b).all(axis=1)
        ta, tb = np.asarray(real["t"], dtype=float)[ok_a], np.asarray(twin["t"], dtype=float)[ok_b]
        if len(tb) < 2:
            continue
        inside = (ta >= tb[0]) & (ta <= tb[-1])
        if not inside.any():
            continue
        bb = b[ok_b]
        at = np.column_stack([np.interp(ta[inside], tb, bb[:, i]) for i in range(3)])
        d = a[ok_a][inside] - at
        d[:, 2] = wrap_angle(d[:, 2])
        return ta[inside], d, kind
    return None


def log_difference(rec: rr.RecordingStream, t: np.ndarray, d: np.ndarray, kind: str) -> list[str]:
    """Log a `pose_difference` under ``/plots/difference/{x,y,theta}``; returns the entity paths."""
    paths = []
    for i, axis in enumerate(("x", "y", "theta")):
        path = f"/plots/{DIFFERENCE}/{axis}"
        rec.log(
            path,
            rr.SeriesLines(names=[f"{axis} real − twin ({POSE_KINDS[kind]})"], colors=[_TINTS_XYT[i]]),
            static=True,
        )
        rec.send_columns(
            path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Scalars.columns(scalars=d[:, i])
        )
        paths.append(path)
    return paths


_TINTS_XYT = ((214, 39, 40, 255), (44, 160, 44, 255), (31, 119, 180, 255))


# -------------------------------------------------------------------------------------- the blueprint
_PLOT_TABS = (
    ("pose", ("x", "y", "theta")),
    ("errors", ("error",)),
    ("wheels", ("wheel1", "wheel2", "wheel3")),
    ("command & MPC", ("cmd", "solve_time", "status")),
    ("sensors", ("ir", "bumper")),
    ("faults", ("fault_model", "fault_yaw", "fault_events")),
    ("real − twin", (DIFFERENCE,)),
)
_PLOT_TITLES = {
    "x": "x [m]",
    "y": "y [m]",
    "theta": "θ [rad]",
    "error": "tracking error [m, rad]",
    "wheel1": "wheel 1 speed [rad/s]",
    "wheel2": "wheel 2 speed [rad/s]",
    "wheel3": "wheel 3 speed [rad/s]",
    "cmd": "command vx, vy [m/s], ω [rad/s]",
    "solve_time": "MPC solve time [ms]",
    "status": "MPC status",
    "ir": "distance sensors [m]",
    "bumper": "bumper (1 = pressed)",
    "fault_model": "wheel-model residuals and ± threshold [rad/s]",
    "fault_yaw": "gyro − encoder yaw rate [rad/s]; worn estimates [-]",
    "fault_events": "fault events (1 = injected, 2 = detected, 3 = reconfigured, 4 = handover)",
    DIFFERENCE: "real − twin: x, y [m], θ [rad]",
}


def _blueprint(groups: dict[str, list[str]], floor: tuple[np.ndarray, np.ndarray]) -> rrb.Blueprint:
    tabs = []
    for tab, names in _PLOT_TABS:
        views = []
        for g in names:
            if g == "error":
                for ax, unit in (("x", "m"), ("y", "m"), ("theta", "rad")):
                    paths = [p for p in groups.get("error", []) if p.endswith(f"/error/{ax}")]
                    if paths:
                        views.append(
                            rrb.TimeSeriesView(name=f"error {ax} [{unit}]", origin="/plots", contents=paths)
                        )
            elif groups.get(g):
                views.append(rrb.TimeSeriesView(name=_PLOT_TITLES[g], origin="/plots", contents=groups[g]))
        if views:
            tabs.append(rrb.Vertical(*views, name=tab))
    lo, hi = floor
    (cx, cy), (w, h) = (lo + hi) / 2, hi - lo
    # an oblique look over the whole floor from its -y side, far enough back for its width
    dist = 0.75 * max(w, h) + 0.5
    eye = rrb.EyeControls3D(position=[cx, cy - 0.75 * dist, 0.65 * dist], look_target=[cx, cy, 0.0])
    world = rrb.Spatial3DView(
        name="world", origin="/world", line_grid=rrb.LineGrid3D(visible=True, spacing=0.5), eye_controls=eye
    )
    right = rrb.Tabs(*tabs) if tabs else rrb.TextDocumentView(name="no plots")
    return rrb.Blueprint(rrb.Horizontal(world, right, column_shares=[3, 2]), collapse_panels=True)


def _floor(rec: rr.RecordingStream, logs: list[RunLog]) -> tuple[np.ndarray, np.ndarray]:
    """Log a floor slab under all paths (0.5 m margin, on a 0.5 m grid); returns its (x, y) corners [m]."""
    xs, ys = [], []
    for log in logs:
        for k in POSE_KINDS:
            if (p := _pose(log, k)) is not None:
                ok = np.isfinite(p).all(axis=1)
                xs.extend([p[ok, 0].min(), p[ok, 0].max()])
                ys.extend([p[ok, 1].min(), p[ok, 1].max()])
    margin = 0.5
    lo = np.floor(np.array([min(xs, default=0.0), min(ys, default=0.0)]) / margin) * margin - margin
    hi = np.ceil(np.array([max(xs, default=0.0), max(ys, default=0.0)]) / margin) * margin + margin
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "/world/floor",
        rr.Boxes3D(
            half_sizes=[[*(hi - lo) / 2, 0.002]],
            centers=[[*(hi + lo) / 2, -0.002]],
            colors=[(60, 80, 100, 255)],
            fill_mode="solid",
        ),
        static=True,
    )
    return lo, hi


def _folder_world(run_dir: Path) -> object | None:
    """The world of a run folder's ``config.toml`` (None without one, or when it cannot be read)."""
    import tomllib

    from twin.worlds import load_config_world

    path = run_dir / "config.toml"
    if not path.is_file():
        return None
    try:
        table = tomllib.loads(path.read_text()).get("world", {})
        return load_config_world(table) if isinstance(table, dict) else None
    except (ConfigError, tomllib.TOMLDecodeError, OSError):
        return None  # a drawing extra: never cost the recording


def _ring(xy: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([xy, np.full(len(xy), z)])


def _log_world_map(rec: rr.RecordingStream, world, times: np.ndarray) -> None:
    """The world's outlines (static) and its moving obstacles and other robots at ``times`` [s]."""
    from twin.worlds.world import Cylinder

    strips, colors = [], []
    parts = [(w.footprint(), w.height, _MAP_COLORS["wall"]) for w in world.walls]
    parts += [(o.footprint(), o.height, _MAP_COLORS["obstacle"]) for o in world.obstacles]
    for g, h, c in parts:
        xy = np.asarray(g.exterior.coords)
        strips += [_ring(xy, 0.002), _ring(xy, h)]
        colors += [c, c]
    if strips:
        rec.log("/world/map/static", rr.LineStrips3D(strips, colors=colors, radii=[0.006]), static=True)
    movers = [(f"moving{i}", m.shape.footprint(center=(0.0, 0.0)), m.shape.height, m.position,
               _MAP_COLORS["moving"]) for i, m in enumerate(world.moving)]
    for i, r in enumerate(world.robots):
        ref = r.reference()
        movers.append((f"robot{i}", Cylinder((0.0, 0.0), r.radius).footprint(), r.height,
                       lambda t, ref=ref: ref.sample(t)[0, :2], _MAP_COLORS["robot"]))
    if not len(times):
        return
    for name, g, h, where, c in movers:
        xy = np.asarray(g.exterior.coords)
        path = f"/world/map/{name}"
        rec.log(path, rr.LineStrips3D([_ring(xy, 0.002), _ring(xy, h)], colors=[c, c], radii=[0.008]),
                static=True)
        pos = np.array([where(float(t)) for t in times])
        moved = rr.Transform3D.columns(translation=np.column_stack([pos, np.zeros(len(pos))]))
        rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)], columns=moved)


# --------------------------------------------------------------------------------------- public entry
_deferring = threading.local()


@contextlib.contextmanager
def defer_sigint() -> Iterator[None]:
    """Hold off Ctrl-C while files are written, then deliver it: a second Ctrl-C must not cut a file short."""
    if threading.current_thread() is not threading.main_thread() or getattr(_deferring, "on", False):
        yield
        return
    pending: list[object] = []
    previous = signal.signal(signal.SIGINT, lambda *a: pending.append(a))
    _deferring.on = True
    try:
        yield
    finally:
        _deferring.on = False
        signal.signal(signal.SIGINT, previous)
        if pending:
            raise KeyboardInterrupt


def _safe_name(name: str) -> str:
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise ConfigError(
            f"run name {name!r} must be non-empty letters, digits, '_' or '-' (it becomes an entity path)"
        )
    return name


def record_runs(
    rrd_path: Path,
    logs: dict[str, RunLog],
    *,
    spawn: bool = False,
    align_start: bool = False,
    params: RobotParams | Mapping[str, RobotParams] = ROBOTINO4,
    world: object | None = None,
    difference: tuple[str, str] | None = None,
    colors: Mapping[str, tuple[int, int, int, int]] | None = None,
) -> Path:
    """Write several runs side by side into one ``.rrd``: ``/world/<name>/…`` and ``/plots/<name>/…``.

    Args:
        rrd_path: File to write (replaced atomically: a reader never sees half a file).
        logs: Runs by name; a single run under the name ``""`` is logged without the name level.
        spawn: Open the file in a rerun viewer afterwards (prints how to open it if there is no display).
        align_start: Shift each run's times so that it starts at 0 [s] (e.g. robot clock vs simulated time).
        params: Robot geometry to draw: one for every run, or one per run by its name in ``logs``
            (nominal for a name it lacks).
        world: The `twin.worlds.World` to draw; None: the ``[world]`` of the run folder's
            ``config.toml`` beside ``rrd_path``, if any.
        difference: ``(real, twin)`` run names: also plot real − twin (`pose_difference`).
        colors: RGBA per run name: that run drawn in its one colour (its reference and plans paler),
            e.g. the robots of a team; None: each kind its colour, tinted per run.

    Returns:
        The path written.
    """
    if not logs:
        raise ConfigError("record_runs needs at least one run log")
    names = list(logs)
    if len(names) > 1 or names[0] != "":
        names = [_safe_name(n) for n in names]
    rrd_path = Path(rrd_path)
    rrd_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = rrd_path.with_name(rrd_path.name + ".part")
    with defer_sigint():
        rec = rr.RecordingStream(
            APP_ID, recording_id=f"{rrd_path.parent.name}/{rrd_path.stem}", send_properties=False
        )
        loggers = []
        keys = list(logs)
        for i, name in enumerate(names):
            log = logs[keys[i]]
            own = params.get(keys[i], ROBOTINO4) if isinstance(params, Mapping) else params
            offset = float(log["t"][0]) if (align_start and len(log)) else 0.0
            base = None if colors is None else colors.get(name)
            loggers.append(_RunLogger(rec, log, name, i, offset, own, base))
        groups: dict[str, list[str]] = {}
        try:
            rec.save(tmp, default_blueprint=None)
            floor = _floor(rec, [lg.log for lg in loggers])
            w = world if world is not None else _folder_world(rrd_path.parent)
            if w is not None:
                _log_world_map(rec, w, np.unique(np.concatenate([lg.t for lg in loggers])))
            for lg in loggers:
                lg.log_world()
                lg.log_plots()
                for g, paths in lg.plot_entities.items():
                    groups.setdefault(g, []).extend(paths)
            if difference is not None and (d := pose_difference(*(logs[n] for n in difference))):
                groups[DIFFERENCE] = log_difference(rec, *d)
            rec.send_blueprint(_blueprint(groups, floor), make_active=True, make_default=True)
            rec.flush()
        finally:
            rec.disconnect()
        os.replace(tmp, rrd_path)
    if spawn:
        from twin.viz.viewer import ViewerUnavailable, open_viewer

        try:
            open_viewer(rrd_path)
        except ViewerUnavailable as e:
            print(f"twin: {e}", file=sys.stderr)
    return rrd_path


def read_recording(path: str | Path) -> RecordingInfo:
    """Read an ``.rrd`` back with rerun's reader: entity paths, rows on the ``time`` timeline, samples."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"recording {str(p)!r} does not exist")
    try:
        chunks = list(RrdReader(p).stream())
    except Exception as e:  # rerun raises its own types for corrupt files
        raise ConfigError(f"{str(p)!r} is not a readable rerun recording: {e}") from None
    rows: dict[str, int] = {}
    entities: set[str] = set()
    for c in chunks:
        if c.entity_path.startswith("/__"):
            continue
        entities.add(c.entity_path)
        if not c.is_static and TIMELINE in c.timeline_names:
            rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    samples = 0
    for kind in ("truth", "estimate", "odometry", "reference"):
        hits = [n for e, n in rows.items() if e.startswith("/plots/") and e.endswith(f"/x/{kind}")]
        if hits:
            samples = max(hits)
            break
    return RecordingInfo(p, tuple(sorted(entities)), rows, samples, p.stat().st_size)


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and values of a scalar entity of an ``.rrd`` file, in time order."""
    from rerun.chunk import RrdReader

    ts, vs = [], []
    for c in RrdReader(Path(path)).stream():
        if c.entity_path != entity or c.is_static:
            continue
        rb = c.to_record_batch()
        names = rb.schema.names
        if "Scalars:scalars" not in names:
            continue
        ts.append(rb.column(names.index(TIMELINE)).cast("int64").to_numpy() * 1e-9)
        vs.append(rb.column(names.index("Scalars:scalars")).flatten().to_numpy())
    if not ts:
        raise ConfigError(f"recording {str(path)!r} has no scalars at {entity!r}")
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]
