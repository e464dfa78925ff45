"""Follow by marker: the leader's pose relative to the follower from the marker on its back.

`LeaderTracker` sees the leader's marker (a world robot's ``marker``,
`twin.estimation.markers.robot_marker_offset`)
with the follower's camera and fits, as `twin.estimation.markers.MarkerLocalizer` does for the room's map, the
follower's planar pose in the *leader's* frame; inverted, that is the leader's pose (x ahead, y left,
θ) in the follower's frame. `Follower` turns it into a twist: it keeps a point ``gap`` [m] behind the
leader, with the leader's velocity (differenced in the follower's odometry frame, smoothed) fed forward
and the marker kept centred in the image. The camera is its only source about the leader; its own
odometry only carries the leader's track between frames.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twin.params import MARKERS, ROBOTINO4, MarkerParams, RobotParams


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``b`` given in the frame of pose ``a``, in ``a``'s parent frame (x, y, θ)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def invert(a: np.ndarray) -> np.ndarray:
    """The inverse of pose ``a`` (x, y, θ)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2]])


class LeaderTracker:
    """The leader's relative pose from one frame of the follower's camera.

    Args:
        marker_id: The id of the marker on the leader's back.
        leader_radius: The leader's body radius [m] (where its marker sits).
        params: The follower's robot parameters (its camera).
        raise_by: Height of the leader's marker above `twin.estimation.markers.robot_marker_offset`'s [m].
    """

    def __init__(self, marker_id: int, leader_radius: float = ROBOTINO4.body_radius,
                 params: RobotParams = ROBOTINO4, marker_params: MarkerParams = MARKERS,
                 raise_by: float = 0.0) -> None:  # fmt: skip
        from twin.estimation.markers import CameraModel, MarkerLocalizer, robot_marker_offset
        from twin.worlds import Marker

        ox, oy, oz = robot_marker_offset(leader_radius, params)
        face = Marker(int(marker_id), (ox, oy, oz + raise_by), math.pi, marker_params.robot_marker_size)
        self.camera = CameraModel.of(params)
        self.localizer = MarkerLocalizer([face], self.camera, marker_params)

    def relative(self, image: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray | None:
        """The leader's pose in the follower's frame, or None when its marker gives no fix."""
        fix = self.localizer.fix(image, prior=None if prior is None else invert(prior))
        # ``robot_marker_offset`` puts the face 1 cm behind the body; the plate's standoff is in corners()
        return None if fix is None else invert(fix.pose)


class Follower:
    """A twist that keeps ``gap`` [m] behind the leader, from the tracker's relative poses.

    Args:
        gap: Distance to keep from the leader's centre [m].
        gain: Proportional gain on the position error [1/s].
        turn_gain: Gain on the leader's bearing [1/s] (keeps its marker in view).
        smoothing: Time constant of the leader's velocity estimate [s].
    """

    def __init__(self, gap: float = 0.8, gain: float = 1.5, turn_gain: float = 2.0,
                 smoothing: float = 0.3) -> None:  # fmt: skip
        self.gap, self.gain, self.turn_gain, self.smoothing = gap, gain, turn_gain, smoothing
        self.leader: np.ndarray | None = None  # in the odometry frame
        self.velocity = np.zeros(2)  # leader's, odometry frame [m/s]
        self.t: float | None = None

    def update(self, t: float, odometry: np.ndarray, relative: np.ndarray | None) -> None:
        """Take the leader's relative pose seen at ``t`` [s] (None: not seen) with the follower's
        odometry pose then."""
        if relative is None:
            return
        leader = compose(odometry, relative)
        if self.leader is not None and self.t is not None and t > self.t:
            v = (leader[:2] - self.leader[:2]) / (t - self.t)
            a = min(1.0, (t - self.t) / self.smoothing)
            self.velocity = (1 - a) * self.velocity + a * v
        self.leader, self.t = leader, t

    def twist(self, t: float, odometry: np.ndarray) -> np.ndarray:
        """(vx, vy [m/s], ω [rad/s]) in the follower's frame; zero until the leader has been seen."""
        if self.leader is None or self.t is None:
            return np.zeros(3)
        lead = self.leader.copy()
        lead[:2] += self.velocity * (t - self.t)  # where it is now, at its last speed
        target = lead[:2] - self.gap * np.array([math.cos(lead[2]), math.sin(lead[2])])
        v_world = self.velocity + self.gain * (target - odometry[:2])
        c, s = math.cos(odometry[2]), math.sin(odometry[2])
        vx, vy = c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1]
        bearing = math.atan2(lead[1] - odometry[1], lead[0] - odometry[0]) - odometry[2]
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        return np.array([vx, vy, self.turn_gain * bearing])


def follow(
    robot: Any, plant: Any, tracker: LeaderTracker, follower: Follower, duration: float,
    period: float = 0.05, fix_rate: float = MARKERS.fix_rate,
) -> list[tuple[float, float]]:  # fmt: skip
    """Drive ``robot`` (a `twin.robot.plants.TwinRobot` on ``plant``) behind the world robot for ``duration``
    [s]; returns (t, true distance between the two centres [m]) per period."""
    import copy

    from twin.robot.camera import CameraRenderer

    cam = CameraRenderer(copy.copy(plant.model), tracker.camera.size, plain=True)
    driver = plant._driver
    out = []
    next_frame = 0.0
    try:
        t = 0.0
        while t < duration - 1e-9:
            odo = robot.read(("odometry",)).odometry.as_array()
            if t >= next_frame - 1e-9:
                d = plant.data
                follower.update(t, odo, tracker.relative(cam.frame(d.qpos, d.mocap_pos, d.mocap_quat)))
                next_frame += 1.0 / fix_rate
            robot.command(follower.twist(t, odo))
            robot.advance(period)
            t += period
            me = plant.pose()
            lx, ly = driver.poses(plant.time)[-1]
            out.append((t, math.hypot(lx - me.x, ly - me.y)))
    finally:
        cam.close()
        robot.stop()
    return out
