"""``estimator.source = "markers"``: odometry and the gyro fused with the camera's marker fixes by an EKF.

`PoseEKF` holds the pose (x, y, θ), the odometry's scale error k and the gyro's scale error g, and their
covariance. Between samples it predicts with the robot's odometry (the translation it counted, times
1 + k, turned by the filter's heading) and the gyro's turn (trapezoid of the yaw rate, times 1 + g). The
odometry's error is mostly a scale (wheels rolling on another radius than the odometry assumes: the lab's
5 cm per metre, the gyro's 2° in 10 s of turning), so it is carried as the two states with their measured
drift as prior σ (`MarkerParams.odometry_sigma`, ``heading_sigma``): between fixes the pose's σ grows
linearly with the distance driven and the angle turned, as the error does, and the fixes teach the filter
the scales. White noise on top: per √metre driven (``odometry_walk``) and per √second (``position_walk``,
``heading_walk``), the scale's own drift (``scale_walk``).
A fix (`twin.estimation.markers.Fix`) updates it at the frame's time: the filter keeps its recent states and
replays the odometry since, so a fix that arrives `MarkerParams.latency` late corrects the present as a real
pipeline's would. A fix whose Mahalanobis distance exceeds ``innovation_gate`` is rejected (five in a row
are taken: the filter, not the camera, is then the one that is lost). With no marker in view it runs on
odometry alone and its covariance grows; `MarkerEstimator.report` says how long the longest gap was and how
often the true error was inside the reported 2σ (its consistency).

`MarkerEstimator` renders the robot's camera (`twin.robot.camera.CameraRenderer`, plain) at
`MarkerParams.fix_rate` from the simulated plant's state and hands the MPC the filter's pose.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from typing import Any

import numpy as np

from twin.estimation.injected import Estimate
from twin.kinematics import unwrap_near
from twin.params import MARKERS, MarkerParams

HISTORY = 64
"""Filter states kept for late fixes (64 samples: 3.2 s at the default 0.05-s PID period)."""
FORCED_AFTER = 5
"""Consecutive gated fixes after which the next is taken anyway."""
STATES = 5
"""x, y [m], θ [rad], the odometry's scale error k and the gyro's g [-]."""
H = np.eye(3, STATES)
"""A fix observes the pose."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class PoseEKF:
    """Extended Kalman filter on (x, y [m], θ [rad], k, g [-]) with delayed fixes (see the module
    docstring). ``pose`` and ``covariance`` are the pose's start; k and g start at 0 with their prior σ."""

    def __init__(self, pose: np.ndarray, covariance: np.ndarray, params: MarkerParams = MARKERS) -> None:
        self.params = params
        self.x = np.concatenate([np.asarray(pose, dtype=float), [0.0, 0.0]])
        self.P = np.zeros((STATES, STATES))
        self.P[:3, :3] = np.asarray(covariance, dtype=float)
        self.P[3, 3], self.P[4, 4] = params.odometry_sigma**2, params.heading_sigma**2
        self.t = 0.0
        # (t, x, P, increment that led here: (dx, dy robot frame [m], dθ [rad], dt [s]))
        self.history: deque[tuple[float, np.ndarray, np.ndarray, tuple | None]] = deque(maxlen=HISTORY)
        self.history.append((0.0, self.x.copy(), self.P.copy(), None))
        self.gated = 0
        self.rejected = 0

    @property
    def pose(self) -> np.ndarray:
        """(x, y [m], θ [rad])."""
        return self.x[:3].copy()

    def _predict(self, x: np.ndarray, P: np.ndarray, inc: tuple) -> tuple[np.ndarray, np.ndarray]:
        dx, dy, dth, dt = inc
        p = self.params
        s, gam = 1.0 + x[3], 1.0 + x[4]
        turn = gam * dth
        mid = x[2] + 0.5 * turn
        c, sn = math.cos(mid), math.sin(mid)
        ux, uy = c * dx - sn * dy, sn * dx + c * dy  # the odometry's translation in the world
        wx, wy = s * ux, s * uy
        xn = x.copy()
        xn[0] += wx
        xn[1] += wy
        xn[2] += turn
        F = np.eye(STATES)
        F[0, 2], F[1, 2] = -wy, wx
        F[0, 3], F[1, 3] = ux, uy
        F[0, 4], F[1, 4] = -0.5 * dth * wy, 0.5 * dth * wx
        F[2, 4] = dth
        dist = math.hypot(dx, dy)
        st = p.odometry_walk**2 * dist + p.position_walk**2 * dt
        Q = np.diag([st, st, p.heading_walk**2 * dt, p.scale_walk**2 * dist, 0.0])
        return xn, F @ P @ F.T + Q

    def predict(self, t: float, dx: float, dy: float, dth: float) -> None:
        """Move to time ``t`` [s] by the robot-frame displacement (dx, dy) [m] and turn dθ [rad]."""
        inc = (dx, dy, dth, max(0.0, t - self.t))
        self.x, self.P = self._predict(self.x, self.P, inc)
        self.t = t
        self.history.append((t, self.x.copy(), self.P.copy(), inc))

    def update(self, t: float, z: np.ndarray, R: np.ndarray) -> bool:
        """Apply the fix ``z`` (x, y, θ) with covariance ``R`` taken at ``t`` [s]; False when gated out or
        older than the kept history."""
        hist = list(self.history)
        idx = next((i for i in range(len(hist) - 1, -1, -1) if hist[i][0] <= t + 1e-9), None)
        if idx is None:
            return False
        _, x, P, _ = hist[idx]
        nu = np.asarray(z, dtype=float) - x[:3]
        nu[2] = _wrap(float(nu[2]))
        R = self.params.fix_inflation * np.asarray(R, dtype=float)
        S = P[:3, :3] + R
        d2 = float(nu @ np.linalg.solve(S, nu))
        if d2 > self.params.innovation_gate and self.gated < FORCED_AFTER:
            self.gated += 1
            self.rejected += 1
            return False
        self.gated = 0
        K = P[:, :3] @ np.linalg.inv(S)
        x = x + K @ nu
        ikh = np.eye(STATES) - K @ H
        P = ikh @ P @ ikh.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        replay = [h[3] for h in hist[idx + 1 :]]
        times = [h[0] for h in hist[idx + 1 :]]
        self.history = deque(
            [*hist[:idx], (hist[idx][0], x.copy(), P.copy(), hist[idx][3])], maxlen=HISTORY
        )
        for tt, inc in zip(times, replay, strict=True):
            x, P = self._predict(x, P, inc)
            self.history.append((tt, x.copy(), P.copy(), inc))
        self.x, self.P = x, P
        return True


class MarkerEstimator:
    """The ``markers`` estimation source: an observer of every sample that renders, detects and fuses.

    Args:
        plant: The simulated robot (`twin.robot.sim.Twin`) whose camera is rendered.
        world: The world with the marker map (`twin.worlds.World`), or None (odometry alone).
        x0: Start pose (x, y, θ) [m, m, rad]; the filter starts there with a 1 cm, 1° σ.
        params: The pipeline's settings.
    """

    reads = frozenset({"odometry", "gyro"})

    def __init__(self, plant: Any, world: Any, x0: np.ndarray, params: MarkerParams = MARKERS) -> None:
        from twin.estimation.markers import CameraModel, MarkerLocalizer
        from twin.robot.camera import CameraRenderer

        self.plant = plant
        self.params = params
        markers = tuple(world.markers) if world is not None else ()
        self.camera = CameraModel.of(plant.params)
        self.localizer = MarkerLocalizer(markers, self.camera, params)
        self.renderer = (
            CameraRenderer(copy.copy(plant.model), self.camera.size, plain=True) if markers else None
        )
        if self.renderer is not None:  # a machine that cannot render says so before the run, in one line
            from twin.errors import ConfigError
            from twin.robot.camera import RenderError

            try:
                self.renderer.frame(plant.data.qpos)
            except RenderError as e:
                raise ConfigError(f"estimator.source = 'markers' renders the camera: {e}") from None
        self.ekf = PoseEKF(
            np.asarray(x0, dtype=float), np.diag([0.01**2, 0.01**2, math.radians(1.0) ** 2]), params
        )
        self.period = 1.0 / params.fix_rate
        self.next_frame = 0.0
        self.pending: list[Any] = []
        self.fixes: list[Any] = []
        self.applied = 0
        self.frames = 0
        self.render_time = 0.0
        self.trace: list[tuple[float, float, float, float]] = []  # (t, σx, σy, σθ)
        self.track: list[np.ndarray] = []  # (t, filter x, y, θ, true x, y, θ): for the figure, never fed back
        self.consistency: list[tuple[float, float]] = []  # (position, pose) NEES per sample, never fed back
        self._last: tuple[float, np.ndarray, float] | None = None  # (t, odometry pose, gyro z)

    # ------------------------------------------------------------------------------------- observer
    def on_sample(self, sample: Any) -> None:
        self.observe(sample.t, sample.readings)

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        if self.renderer is not None:
            self.renderer.close()

    def observe(self, t: float, readings: Any) -> None:
        """Advance the filter to ``t`` [s] with the readings there; take a frame when one is due and apply
        the fixes whose latency has passed."""
        import time

        if self._last is not None and t <= self._last[0] + 1e-9:
            return
        odo = readings.odometry.as_array()
        gz = float(readings.gyro[2]) if readings.gyro is not None else None
        if self._last is None:
            self._last = (t, odo, gz if gz is not None else 0.0)
            self.ekf.t = t
        else:
            t0, o0, g0 = self._last
            d = odo[:2] - o0[:2]
            dth_odo = _wrap(float(odo[2] - o0[2]))
            mid = o0[2] + 0.5 * dth_odo
            c, s = math.cos(mid), math.sin(mid)
            dx, dy = c * d[0] + s * d[1], -s * d[0] + c * d[1]
            dth = 0.5 * (g0 + gz) * (t - t0) if gz is not None else dth_odo
            self.ekf.predict(t, dx, dy, dth)
            self._last = (t, odo, gz if gz is not None else 0.0)
        if self.renderer is not None and t >= self.next_frame - 1e-9:
            w0 = time.perf_counter()
            d = self.plant.data
            img = self.renderer.frame(d.qpos, d.mocap_pos, d.mocap_quat)
            fix = self.localizer.fix(img, t, prior=self.ekf.pose)
            self.render_time += time.perf_counter() - w0
            self.frames += 1
            if fix is not None:
                self.pending.append(fix)
            self.next_frame += self.period * max(1, math.floor((t - self.next_frame) / self.period) + 1)
        while self.pending and self.pending[0].t + self.params.latency <= t + 1e-9:
            fix = self.pending.pop(0)
            z = fix.pose.copy()
            z[2] = unwrap_near(float(z[2]), float(self.ekf.x[2]))
            if self.ekf.update(fix.t, z, fix.covariance):
                self.applied += 1
                self.fixes.append(fix)
        P = self.ekf.P
        sd = np.sqrt(np.diag(P))
        self.trace.append((t, float(sd[0]), float(sd[1]), float(sd[2])))
        truth = self.plant.pose()
        pose = self.ekf.pose
        self.track.append(np.array([t, *pose, truth.x, truth.y, truth.theta]))
        e = pose - np.array([truth.x, truth.y, truth.theta])
        e[2] = _wrap(float(e[2]))
        self.consistency.append(
            (float(e[:2] @ np.linalg.solve(P[:2, :2], e[:2])), float(e @ np.linalg.solve(P[:3, :3], e)))
        )

    # ------------------------------------------------------------------------------------ estimate
    def reset(self) -> None:
        pass

    def estimate(self, truth: Any, odometry: np.ndarray, heading_hint: float | None = None) -> Estimate:
        """The filter's pose (x, y, θ), θ on the branch nearest ``heading_hint``; no injected error."""
        pose = self.ekf.pose
        if heading_hint is not None:
            pose[2] = unwrap_near(float(pose[2]), heading_hint)
        return Estimate(pose=pose, source_pose=pose.copy(), error=np.zeros(3))

    def report(self) -> dict[str, Any]:
        """Fix count, the longest time without one [s], frames rendered, their cost, the final σ, the
        scales learnt, and the filter's consistency against the truth: ``within_2sigma`` the fraction of
        samples whose true position error is inside the reported 2σ ellipse (86.5 % for a consistent
        filter: χ²(2) ≤ 4), ``nees`` the mean normalised pose error squared (3 for a consistent one)."""
        times = [0.0] + [f.t for f in self.fixes] + ([self.trace[-1][0]] if self.trace else [])
        gap = float(np.max(np.diff(times))) if len(times) > 1 else 0.0
        sd = np.sqrt(np.diag(self.ekf.P))
        nees = np.array(self.consistency).reshape(-1, 2)
        return {
            "fixes": self.applied,
            "fixes_rejected": self.ekf.rejected,
            "max_gap": gap,
            "frames": self.frames,
            "render_detect_s": self.render_time,
            "sigma_final": [float(v) for v in sd[:3]],
            "sigma_max": [float(max(r[i] for r in self.trace)) for i in (1, 2, 3)] if self.trace else None,
            "odometry_scale": float(1.0 + self.ekf.x[3]),
            "gyro_scale": float(1.0 + self.ekf.x[4]),
            "within_2sigma": float(np.mean(nees[:, 0] <= 4.0)) if len(nees) else None,
            "nees": float(np.mean(nees[:, 1])) if len(nees) else None,
        }
