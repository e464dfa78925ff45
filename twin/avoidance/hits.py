"""Sensor readings as obstacle points, in the robot's local frame or the world frame [m]."""

from __future__ import annotations

import numpy as np

from twin.params import ROBOTINO4, RobotParams
from twin.robot.sensors import LaserScan

OBSTACLE_BELOW = 0.35
"""An IR reading below this is an obstacle [m] (the clients' threshold; nothing in range reads 0.41)."""


def ir_points_local(readings: np.ndarray, params: RobotParams = ROBOTINO4,
                    threshold: float = OBSTACLE_BELOW) -> np.ndarray:
    """Points (M, 2) in the robot frame where the IR sensors see something (reading < ``threshold``).

    A reading at the sensor's minimum (4 cm) only says "4 cm or nearer": it is placed on the chassis
    wall, so a stop decision treats it as contact imminent.
    """
    r = np.asarray(readings, dtype=float)
    a = np.deg2rad(np.asarray(params.distance_sensor_angles_deg, dtype=float))
    seen = np.isfinite(r) & (r < threshold)
    near = r[seen] <= params.distance_sensor_range[0] + 1e-9
    rho = params.body_radius + np.where(near, 0.0, r[seen])
    return np.column_stack([rho * np.cos(a[seen]), rho * np.sin(a[seen])])


def to_world(points_local: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Robot-frame points (M, 2) to the world frame at ``pose`` (x, y, θ)."""
    x, y, th = (float(v) for v in pose)
    c, s = np.cos(th), np.sin(th)
    p = np.asarray(points_local, dtype=float).reshape(-1, 2)
    return np.column_stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]])


def to_local(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points (M, 2) to the robot frame at ``pose`` (x, y, θ)."""
    x, y, th = (float(v) for v in pose)
    c, s = np.cos(th), np.sin(th)
    d = np.asarray(points_world, dtype=float).reshape(-1, 2) - (x, y)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def scan_points_local(scan: LaserScan, pose: np.ndarray) -> np.ndarray:
    """The scan's returns (M, 2) in the robot frame at ``pose``."""
    return to_local(scan.points(), pose)


def thin(points: np.ndarray, cell: float = 0.05) -> np.ndarray:
    """One point per ``cell``-sized grid square (the first), to bound the work on dense scans."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return p
    _, idx = np.unique(np.floor(p / cell).astype(np.int64), axis=0, return_index=True)
    return p[np.sort(idx)]
