"""State estimation (paper Fig. 1's "estimation" block): where the robot, or the robot it follows, is.

- `injected`: the paper's estimator as its simulation has it, truth or odometry plus an injected error
  (`StateEstimator`).
- `markers`: fiducial markers in the world and their detection in the camera's images (ArUco, PnP).
- `fusion`: odometry and gyro fused with marker fixes (`PoseEKF`, the ``--estimate markers`` estimator).
- `follow`: a leader's pose seen by a follower's camera (`LeaderTracker`) and the reference that keeps
  the follower behind it.
"""
