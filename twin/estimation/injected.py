"""State estimation (the paper's Fig. 3 "State Estimation" block): what the MPC sees of the robot's pose.

The estimate is a *source* plus the paper's injected estimation error (§3.2: "at each iteration, an error
of 0.05 m was added to the x and y positions and 2 degrees to the orientation θ").

Sources:
    truth     the twin's ground truth (default). The paper's MATLAB study fed the plant state plus the
              injected error to the MPC, so this reproduces its scenario; it isolates control from drift.
    odometry  the robot-style dead reckoning (encoders, nominal r = 0.060 m): what a real Robotino
              would report, drift included (the twin's rollers roll on 0.0625 m, so it under-reads
              distance by about 4 %).
    markers   odometry and the gyro fused with the camera's fiducial-marker fixes (`twin.estimation.fusion`);
    its
              error comes out of the rendering, the detection and the filter, none is injected.

Injected error: drawn afresh at every MPC iteration, independently per axis, from a seeded
``numpy.random.Generator``. The paper gives only the size, not the distribution; the default is
*uniform in ±bound* (a bounded error, in line with the paper's §4 zonotope view of estimation errors,
standard deviation bound/√3); ``gaussian`` uses σ = bound instead. ``scale`` multiplies the bounds;
0 turns the error off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin._validate import choice, finite_vector, non_negative
from twin.errors import ConfigError
from twin.kinematics import unwrap_near

SOURCES = ("truth", "odometry", "markers")
DISTRIBUTIONS = ("uniform", "gaussian")
PAPER_ERROR_BOUND = (0.05, 0.05, math.radians(2.0))
"""The paper's injected estimation error on (x [m], y [m], θ [rad])."""


@dataclass(frozen=True)
class Estimate:
    """One estimate handed to the MPC.

    Attributes:
        pose: Estimated (x [m], y [m], θ [rad]), θ on the branch nearest the given heading hint.
        source_pose: The uncorrupted source pose (truth or odometry), same branch.
        error: The injected error (dx, dy [m], dθ [rad]); ``pose = source_pose + error``.
    """

    pose: np.ndarray
    source_pose: np.ndarray
    error: np.ndarray


class StateEstimator:
    """Pose estimate from a source plus the seeded injected error.

    Args:
        source: ``"truth"`` or ``"odometry"``.
        scale: Multiplier on the paper's error bounds [-]; 0 disables the injected error.
        distribution: ``"uniform"`` (in ±bound) or ``"gaussian"`` (σ = bound).
        seed: Seed of the error's random generator.
        bound: Error bounds (x [m], y [m], θ [rad]) at scale 1.
    """

    def __init__(
        self,
        source: str = "truth",
        *,
        scale: float = 1.0,
        distribution: str = "uniform",
        seed: int = 0,
        bound: tuple[float, float, float] = PAPER_ERROR_BOUND,
    ) -> None:
        self.source = choice("estimate", source, SOURCES)
        self.scale = non_negative("noise", scale)
        self.distribution = choice("noise_distribution", distribution, DISTRIBUTIONS)
        b = finite_vector("noise bound", bound, 3)
        if np.any(b < 0):
            raise ConfigError(f"noise bound must be >= 0, got {b.tolist()}")
        self.bound = b * self.scale
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self) -> None:
        """Restart the error sequence from the seed."""
        self._rng = np.random.default_rng(self.seed)

    def draw_error(self) -> np.ndarray:
        """One injected error (dx, dy [m], dθ [rad])."""
        if not np.any(self.bound):
            return np.zeros(3)
        if self.distribution == "uniform":
            return self._rng.uniform(-1.0, 1.0, 3) * self.bound
        return self._rng.standard_normal(3) * self.bound

    def estimate(
        self, truth: np.ndarray | None, odometry: np.ndarray, heading_hint: float | None = None
    ) -> Estimate:
        """The estimate from ground truth and odometry poses (x, y [m], θ [rad]).

        ``heading_hint`` [rad] picks the 2π branch of θ (use the reference heading, which is unwrapped),
        so the MPC never sees a 2π jump.
        """
        if self.source == "truth":
            if truth is None:
                raise ConfigError("estimate 'truth' needs a plant with ground truth; use 'odometry'")
            src = finite_vector("truth pose", truth, 3).copy()
        else:
            src = finite_vector("odometry pose", odometry, 3).copy()
        if heading_hint is not None:
            src[2] = unwrap_near(src[2], heading_hint)
        err = self.draw_error()
        return Estimate(pose=src + err, source_pose=src, error=err)
