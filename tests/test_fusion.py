"""The ``markers`` estimator in the closed loop: the lab task, and what happens without markers.

Renders in this process through Mesa's EGL (tests/conftest.py). Tolerances: the issue's (lab task: estimate
RMS ≤ 3 cm at the MPC instants, final true pose within 3 cm of the goal, no collision).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.estimation.fusion import PoseEKF
from twin.experiments import ExperimentConfig, run_experiment

LAB = {"world": {"load": "lab"}, "reference.kind": "plan", "reference.goal": [3.2, 3.15, 1.5708],
       "estimator.source": "markers"}  # fmt: skip


@pytest.mark.slow
def test_lab_task_on_markers():
    res = run_experiment(ExperimentConfig().with_overrides(LAB))
    s = res.summary
    est = s["estimation"]
    assert s["collisions"] == 0 and s["reached_goal"]
    assert est["rms_position"] <= 0.03, est
    assert est["fixes"] > 50 and est["max_gap"] < 5.0, est
    final = np.array(s["final_pose"])
    assert math.hypot(final[0] - 3.2, final[1] - 3.15) <= 0.03, final


def test_no_markers_runs_on_odometry():
    # a world without markers: the filter is odometry alone, its σ grows with the distance driven
    cfg = ExperimentConfig().with_overrides({
        "world": {"bounds": [0.0, 0.0, 5.0, 2.0], "start": [2.4, 1.0, 0.6747]},
        "estimator.source": "markers", "run.duration": 10.0})  # fmt: skip
    est = run_experiment(cfg).summary["estimation"]
    assert est["fixes"] == 0 and est["frames"] == 0
    assert est["sigma_final"][0] > 1.2 * 0.01  # it starts at 1 cm and only grows


def test_ekf_late_fix_replays_odometry():
    # a fix taken at t = 0.1 s arriving after two more predictions corrects the present by the same amount
    # as it corrected the past (the motion since is replayed), and the covariance shrinks
    ekf = PoseEKF(np.zeros(3), np.diag([0.05**2, 0.05**2, 0.01**2]))
    for k in range(1, 4):
        ekf.predict(0.1 * k, 0.1, 0.0, 0.0)
    before = ekf.P.copy()
    assert ekf.update(0.1, np.array([0.12, 0.0, 0.0]), np.diag([1e-6, 1e-6, 1e-6]))
    assert ekf.x[0] == pytest.approx(0.32, abs=2e-3) and np.trace(ekf.P) < np.trace(before)
    # a fix 1 m off is an outlier: gated out, state unchanged
    x = ekf.x.copy()
    assert not ekf.update(0.3, np.array([1.3, 0.0, 0.0]), np.diag([1e-6, 1e-6, 1e-6]))
    np.testing.assert_array_equal(ekf.x, x)


def test_covered_marker_drops_fixes_and_sigma_grows():
    # the robot drives slowly toward a marker; from t = 6 s a box stands between them: the fixes stop,
    # the filter runs on odometry, and its σ grows from what the fixes had held it to
    from twin.experiments import build

    world = {
        "bounds": [-4.0, -3.0, 0.0, 3.0], "start": [-2.5, 0.0, 0.0],
        "walls": [{"start": [0.025, -3.0], "end": [0.025, 3.0], "height": 1.0}],
        "markers": [{"id": 3, "position": [0.0, 0.0, 0.35], "yaw": math.pi},
                    {"id": 4, "position": [0.0, 0.6, 0.35], "yaw": math.pi}],
        "moving": [{"shape": "box", "half_size": [0.1, 0.5], "height": 1.0,
                    "path": [[-1.0, -2.5], [-1.0, 0.3]], "speed": 1.4, "start_time": 4.0}],
    }  # fmt: skip
    cfg = ExperimentConfig().with_overrides({
        "world": world, "estimator.source": "markers", "run.duration": 10.0, "reference.kind": "line",
        "reference.params": {"start": [-2.5, 0.0], "end": [-1.6, 0.0], "speed": 0.09, "heading": "constant"},
        "reference.x0": [-2.5, 0.0, 0.0]})  # fmt: skip
    exp = build(cfg).run()
    est = exp.estimator
    t_fix = np.array([f.t for f in est.fixes])
    trace = np.array(est.trace)  # (t, σx, σy, σθ)
    assert np.sum(t_fix < 4.0) > 20  # 10 Hz while the view is clear
    assert np.all(t_fix < 6.0), t_fix[t_fix >= 6.0]  # none once the box covers both markers
    sx = lambda t: trace[np.argmin(np.abs(trace[:, 0] - t)), 1]  # noqa: E731
    assert sx(9.9) > 1.5 * sx(5.0), (sx(5.0), sx(9.9))
