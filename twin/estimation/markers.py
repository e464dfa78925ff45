"""Fiducial markers seen by the robot's camera: the marker images, their geoms, detection and pose fixes.

The lab of the paper localises its robots with square markers along the route (§3, Fig. 4). Here they are
OpenCV ArUco markers (`MarkerParams.dictionary`), drawn by OpenCV itself (`marker_image`) onto thin
textured plates in the MuJoCo scene (`add_marker_geoms`), seen by the robot's camera (`CameraModel`: the
pinhole of `RobotParams.camera_*`), found by ``cv2.aruco.ArucoDetector`` with sub-pixel corners, and
turned into a pose fix of the robot (`MarkerLocalizer.fix`) from the known marker map:

1. every detected marker whose id is on the map and whose image side is at least `MarkerParams.min_side`;
2. a first camera pose by PnP (``cv2.solvePnP``: IPPE for one marker, SQPnP for several), keeping of
   IPPE's two solutions the one whose camera stands at the camera's height, level as mounted;
3. the robot's planar pose (x, y, θ) fitted to every corner by Gauss-Newton, the camera rigid on a robot on
   the floor (3 unknowns, not PnP's 6: a single marker fixes the heading to a fraction of a degree);
4. outliers out: the marker that reprojects worst is dropped while its RMS exceeds
   `MarkerParams.reprojection_gate`, and the fit is redone; no marker left, no fix;
5. the covariance σ² (JᵀJ)⁻¹ of the fit, σ the larger of `MarkerParams.corner_sigma` and the residual RMS,
   so a far, small or oblique marker gives a wide fix.

Units: [m], [rad], image coordinates in [px] with (0, 0) the centre of the top-left pixel (OpenCV's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from twin.params import MARKERS, ROBOTINO4, MarkerParams, RobotParams
from twin.worlds.world import PLATE_THICKNESS

PX_PER_CELL = 16
"""Texture pixels per marker cell (a 4 × 4 marker is 6 cells with its black border, 8 with the margin)."""
MARGIN_CELLS = 1
"""White margin around the black square in cells (the detector needs a quiet zone)."""
MARKER_GROUP = 0
"""Geom group of the plates: drawn by the camera like every world geom."""


def _aruco() -> Any:
    import cv2

    return cv2.aruco


@lru_cache(maxsize=4)
def dictionary(name: str = MARKERS.dictionary) -> Any:
    """OpenCV's predefined ArUco dictionary ``name`` (e.g. ``DICT_4X4_50``)."""
    aruco = _aruco()
    return aruco.getPredefinedDictionary(getattr(aruco, name))


def marker_image(marker_id: int, name: str = MARKERS.dictionary) -> np.ndarray:
    """The printed sheet of marker ``marker_id``: OpenCV's marker image (black square, one-cell black
    border included) with a white margin of `MARGIN_CELLS`, grey uint8, side ``(cells + 2 margin) ×
    PX_PER_CELL``."""
    import cv2

    d = dictionary(name)
    cells = d.markerSize + 2
    img = _aruco().generateImageMarker(d, int(marker_id), cells * PX_PER_CELL, borderBits=1)
    m = MARGIN_CELLS * PX_PER_CELL
    return cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


def sheet_scale(name: str = MARKERS.dictionary) -> float:
    """Side of the sheet (with its margin) over the side of the black square [-]."""
    cells = dictionary(name).markerSize + 2
    return (cells + 2 * MARGIN_CELLS) / cells


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def add_marker_texture(spec: Any, marker_id: int) -> str:
    """Texture and material of marker ``marker_id`` in ``spec`` (once); the material's name."""
    import mujoco

    name = f"aruco{marker_id}"
    if spec.material(name) is not None:
        return name
    img = marker_image(marker_id)
    # MuJoCo puts a 2-D texture's first row at the bottom of a box's face and mirrors it left-right on
    # the face looking along the box's -y (the plates' front): flip it so the face reads as printed
    rgb = np.repeat(np.ascontiguousarray(np.fliplr(img))[:, :, None], 3, axis=2)
    h, w = img.shape
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = rgb.tobytes()
    mat = spec.add_material(name=name)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    return name


def plate_geom(spec: Any, marker_id: int, size: float) -> dict[str, Any]:
    """Keyword arguments of ``add_geom`` for the plate of marker ``marker_id`` (black square ``size``
    [m]): a thin box whose face along its local -y shows the marker upright (`plate_pose` turns it)."""
    import mujoco

    half = 0.5 * size * sheet_scale()
    return {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": [half, 0.5 * PLATE_THICKNESS, half],
            "material": add_marker_texture(spec, marker_id), "rgba": [1.0, 1.0, 1.0, 1.0],
            "contype": 0, "conaffinity": 0, "group": MARKER_GROUP}  # fmt: skip


def plate_pose(position: Any, yaw: float) -> tuple[list[float], list[float]]:
    """Centre and quaternion of a plate stuck on a surface at ``position`` [m], its face looking along
    ``yaw`` [rad]: the box's -y is the face's normal, its x the viewer's right."""
    n = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    centre = np.asarray(position, dtype=float) + 0.5 * PLATE_THICKNESS * n
    return centre.tolist(), _yaw_quat(yaw - 0.5 * math.pi)


def add_marker_geoms(spec: Any, world: Any) -> tuple[str, ...]:
    """The world's wall and post markers as plates in ``spec``'s world body (visual only: they collide
    with nothing and carry no mass); their geom names ``world_marker{id}``."""
    names = []
    for m in world.markers:
        pos, quat = plate_pose(m.position, m.yaw)
        name = f"world_marker{m.id}"
        spec.worldbody.add_geom(name=name, pos=pos, quat=quat, **plate_geom(spec, m.id, m.size))
        names.append(name)
    return tuple(names)


def robot_marker_offset(radius: float, params: RobotParams = ROBOTINO4) -> tuple[float, float, float]:
    """Where the face of a world robot's back marker is, in that robot's frame [m]: just behind its body
    (``radius``), at the camera's height, looking backwards."""
    return (-(radius + 0.01), 0.0, float(params.camera_position[2]))


# ----------------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class CameraModel:
    """The robot's camera as a pinhole (`RobotParams.camera_position`, ``camera_pitch_deg``,
    ``camera_fovy_deg``, ``camera_resolution``): what `twin.robot.sim` builds into the MuJoCo model.

    Attributes:
        size: Image width and height [px].
        focal: Focal length [px] (square pixels).
        position: Optical centre in the robot frame (x ahead, y left, z up from the floor) [m].
        axes: (3, 3) the camera's OpenCV axes (x right, y down, z along the optical axis) as columns in
            the robot frame.
    """

    size: tuple[int, int]
    focal: float
    position: np.ndarray
    axes: np.ndarray

    @classmethod
    def of(cls, params: RobotParams = ROBOTINO4, size: tuple[int, int] | None = None) -> CameraModel:
        w, h = size if size is not None else params.camera_resolution
        f = (h / 2) / math.tan(math.radians(params.camera_fovy_deg) / 2)
        p = math.radians(params.camera_pitch_deg)
        ahead = np.array([math.cos(p), 0.0, math.sin(p)])
        right = np.array([0.0, -1.0, 0.0])
        down = np.cross(ahead, right)
        return cls((int(w), int(h)), f, np.array(params.camera_position, dtype=float),
                   np.column_stack([right, down, ahead]))  # fmt: skip

    @property
    def matrix(self) -> np.ndarray:
        """OpenCV's intrinsic matrix K (3, 3)."""
        w, h = self.size
        # MuJoCo's image plane spans the pixels' outer edges: its centre is between the middle pixels
        return np.array([[self.focal, 0.0, 0.5 * w - 0.5], [0.0, self.focal, 0.5 * h - 0.5], [0.0, 0.0, 1.0]])

    def to_camera(self, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) [m] in the camera frame of a robot at ``pose`` (x, y, θ)."""
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        d = np.asarray(points, dtype=float) - np.array([x, y, 0.0])
        robot = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
        return (robot - self.position) @ self.axes

    def project(self, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points (N, 3) [m] seen by the camera of a robot at ``pose``."""
        pc = self.to_camera(pose, points)
        k = self.matrix
        return np.column_stack(
            [k[0, 0] * pc[:, 0] / pc[:, 2] + k[0, 2], k[1, 1] * pc[:, 1] / pc[:, 2] + k[1, 2]]
        )

    def robot_pose(self, rvec: np.ndarray, tvec: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The robot's pose (x, y, θ) from a PnP camera pose (world → camera ``rvec``, ``tvec``), with the
        camera's height off the mount [m] and its tilt off the mount [rad] (how far PnP's 6 degrees of
        freedom are from a robot on the floor)."""
        import cv2

        r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float))
        centre = -r.T @ np.asarray(tvec, dtype=float).reshape(3)
        cam_axes = r.T  # camera axes as columns in the world
        # robot axes in the world: world_from_robot = cam_axes @ axes.T
        wr = cam_axes @ self.axes.T
        th = math.atan2(wr[1, 0], wr[0, 0])
        tilt = math.acos(max(-1.0, min(1.0, float(wr[2, 2]))))
        c, s = math.cos(th), math.sin(th)
        px, py, pz = self.position
        x = centre[0] - (c * px - s * py)
        y = centre[1] - (s * px + c * py)
        return np.array([x, y, th]), float(centre[2] - pz), tilt


# --------------------------------------------------------------------------------------- detection
@dataclass(frozen=True)
class Detection:
    """One detected marker: its ``id`` and its corners (4, 2) [px] in the detector's order."""

    id: int
    corners: np.ndarray

    @property
    def side(self) -> float:
        """Shortest side of the detected quadrilateral [px]."""
        c = self.corners
        return float(min(np.linalg.norm(c[i] - c[(i + 1) % 4]) for i in range(4)))


@dataclass(frozen=True)
class Fix:
    """A pose fix of the robot from one frame.

    Attributes:
        t: Time the frame was taken [s].
        pose: (x, y [m], θ [rad]).
        covariance: (3, 3) of the pose [m², m rad, rad²].
        ids: The markers it rests on.
        rejected: The detected markers left out (off the map, too small, or outliers).
        residual: RMS reprojection residual of the fit [px].
    """

    t: float
    pose: np.ndarray
    covariance: np.ndarray
    ids: tuple[int, ...]
    rejected: tuple[int, ...]
    residual: float


def make_detector(name: str = MARKERS.dictionary) -> Any:
    """An ``ArucoDetector`` for the dictionary with sub-pixel corner refinement."""
    aruco = _aruco()
    p = aruco.DetectorParameters()
    p.cornerRefinementMethod = aruco.CORNER_REFINE_SUBPIX
    return aruco.ArucoDetector(dictionary(name), p)


def detect(detector: Any, image: np.ndarray) -> list[Detection]:
    """The markers in ``image`` (RGB (H, W, 3) or grey (H, W) uint8)."""
    import cv2

    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    corners, ids, _ = detector.detectMarkers(grey)
    if ids is None:
        return []
    pairs = zip(ids.ravel(), corners, strict=True)
    return [Detection(int(i), np.asarray(c, dtype=float).reshape(4, 2)) for i, c in pairs]


class MarkerLocalizer:
    """Pose fixes from detected markers of a known map (see the module docstring).

    Args:
        markers: The map: `twin.worlds.Marker` values (id, face centre, facing, size).
        camera: The camera's pinhole model.
        params: The pipeline's settings.
    """

    HEIGHT_TOLERANCE = 0.15
    """PnP's camera height may be this far off the mount [m] for its solution to seed the fit."""

    def __init__(self, markers: Any, camera: CameraModel, params: MarkerParams = MARKERS) -> None:
        self.map = {int(m.id): m.corners() for m in markers}
        self.camera = camera
        self.params = params
        self.detector = make_detector(params.dictionary)

    def detect(self, image: np.ndarray) -> list[Detection]:
        return detect(self.detector, image)

    def fix(self, image: np.ndarray, t: float = 0.0, prior: np.ndarray | None = None) -> Fix | None:
        """The fix from one camera frame taken at ``t`` [s], or None when no usable marker is in it.
        ``prior`` (x, y, θ): a pose to start the fit from when PnP gives none."""
        return self.fix_from(self.detect(image), t, prior)

    def fix_from(
        self, detections: list[Detection], t: float = 0.0, prior: np.ndarray | None = None
    ) -> Fix | None:
        """`fix` from detections."""
        used = [d for d in detections if d.id in self.map and d.side >= self.params.min_side]
        rejected = [d.id for d in detections if d not in used]
        while used:
            pose = self._initial(used, prior)
            if pose is None:
                rejected += [d.id for d in used]
                return None
            pose, cov, per_marker, rms = self._fit(used, pose)
            worst = int(np.argmax(per_marker))
            if per_marker[worst] <= self.params.reprojection_gate:
                return Fix(t, pose, cov, tuple(d.id for d in used), tuple(rejected), rms)
            rejected.append(used.pop(worst).id)
            prior = pose  # the rest start from where all of them put the robot
        return None

    def _initial(self, used: list[Detection], prior: np.ndarray | None) -> np.ndarray | None:
        """A start for the fit: PnP on all markers, else on each alone (an outlier among them can spoil
        the joint PnP), the first solution that stands where the camera is mounted; else ``prior``."""
        for group in [used] + ([[d] for d in used] if len(used) > 1 else []):
            pose = self._pnp(group)
            if pose is not None:
                return pose
        return None if prior is None else np.asarray(prior, dtype=float).copy()

    def _pnp(self, used: list[Detection]) -> np.ndarray | None:
        import cv2

        obj = np.concatenate([self.map[d.id] for d in used])
        img = np.concatenate([d.corners for d in used])
        flag = cv2.SOLVEPNP_IPPE if len(used) == 1 else cv2.SOLVEPNP_SQPNP
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, self.camera.matrix, None, flags=flag)
        except cv2.error:
            return None
        best = None
        for i in range(n):
            pose, dz, tilt = self.camera.robot_pose(rvecs[i], tvecs[i])
            score = abs(dz) + 0.3 * tilt  # [m]; 0.3 m/rad: 1 cm of height weighs as 2° of tilt
            mounted = abs(dz) <= self.HEIGHT_TOLERANCE and tilt <= math.radians(15)
            if mounted and (best is None or score < best[0]):
                best = (score, pose)
        return None if best is None else best[1]

    def _fit(
        self, used: list[Detection], pose: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        obj = np.concatenate([self.map[d.id] for d in used])
        img = np.concatenate([d.corners for d in used]).ravel()
        x = pose.astype(float).copy()
        eps = np.array([1e-6, 1e-6, 1e-7])

        def resid(p: np.ndarray) -> np.ndarray:
            return self.camera.project(p, obj).ravel() - img

        for _ in range(20):
            r = resid(x)
            jac = np.column_stack([(resid(x + e) - r) / e[i] for i, e in enumerate(np.diag(eps))])
            step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
            x += step
            if np.all(np.abs(step) < [1e-7, 1e-7, 1e-8]):
                break
        r = resid(x)
        jac = np.column_stack([(resid(x + e) - r) / e[i] for i, e in enumerate(np.diag(eps))])
        per_corner = np.hypot(r[0::2], r[1::2])
        per_marker = np.sqrt(np.mean(per_corner.reshape(-1, 4) ** 2, axis=1))
        rms = float(np.sqrt(np.mean(per_corner**2)))
        dof = max(1, r.size - 3)
        sigma = max(self.params.corner_sigma, math.sqrt(float(r @ r) / dof))
        cov = sigma**2 * np.linalg.inv(jac.T @ jac)
        return x, cov, per_marker, rms
