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
from twin.params import MARKERS

LAB = {"world": {"load": "lab"}, "reference.kind": "plan", "reference.goal": [3.2, 3.15, 1.5708],
       "estimator.source": "markers"}  # fmt: skip


@pytest.fixture(scope="module")
def lab_run():
    return run_experiment(ExperimentConfig().with_overrides(LAB)).summary


@pytest.mark.slow
def test_lab_task_on_markers(lab_run):
    s = lab_run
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


@pytest.mark.slow
def test_filter_is_consistent_on_the_lab_task(lab_run):
    # the σ the filter reports is the error it has: over the lab task the true position error lies inside
    # the reported 2σ ellipse for at least 80 % of the samples (a consistent filter: 86.5 %, χ²(2) ≤ 4)
    # and not for all of them (≤ 99.5 %: a σ inflated into uselessness would pass the lower bound alone);
    # the mean NEES of the pose against χ²(3)'s mean 3: at most 2× above it (σ under-reading by √2 at
    # most), at least 3/4 (σ over-reading by 2× at most: the fixes' ×4 weighting is conservative by design)
    # (measured: 96.8 %, NEES 1.45)
    est = lab_run["estimation"]
    assert 0.80 <= est["within_2sigma"] <= 0.995, est
    assert 0.75 <= est["nees"] <= 6.0, est
    # it learnt the odometry's scale: the nominal twin's odometry under-reads by 3.9-4.2 % (README)
    assert est["odometry_scale"] == pytest.approx(1.04, abs=0.01), est


def test_process_noise_from_the_measured_drift():
    # the priors are the lab's drift figures (twin.calibration.drift.PAPER_DRIFT): 5 cm per metre, 2° after
    # 10 s at 0.5 rad/s; between fixes the σ then grows linearly with the distance (a scale error), not
    # with its square root (white noise, which under-stated a 3-s gap's 4-cm error as 1 cm)
    from twin.calibration.drift import PAPER_DRIFT

    assert MARKERS.odometry_sigma == pytest.approx(PAPER_DRIFT["x_cm_per_m"] / 100.0)
    assert MARKERS.heading_sigma == pytest.approx(math.radians(PAPER_DRIFT["rotation_deg"]) / (10.0 * 0.5))
    ekf = PoseEKF(np.zeros(3), np.zeros((3, 3)))
    sx = {}
    for k in range(1, 201):  # 2 m straight ahead in 1-cm steps at 0.3 m/s
        ekf.predict(k * 0.01 / 0.3, 0.01, 0.0, 0.0)
        if k in (100, 200):
            sx[k] = math.sqrt(ekf.P[0, 0])
    assert sx[100] == pytest.approx(0.05, rel=0.05)  # 5 cm after 1 m
    assert sx[200] / sx[100] == pytest.approx(2.0, rel=0.05)
    # a quarter turn on the spot: the heading's σ is the gyro's scale σ times the angle, plus its walk
    ekf = PoseEKF(np.zeros(3), np.zeros((3, 3)))
    for k in range(1, 101):
        ekf.predict(0.05 * k, 0.0, 0.0, 0.5 * math.pi / 100)
    expect = math.hypot(MARKERS.heading_sigma * 0.5 * math.pi, MARKERS.heading_walk * math.sqrt(5.0))
    assert math.sqrt(ekf.P[2, 2]) == pytest.approx(expect, rel=1e-6)


@pytest.mark.slow
def test_box_world_lemniscate_on_markers():
    # the paper's scenario in the box world with its four wall markers: every one of them gives fixes
    # during the lemniscate, 0 collisions. Bound on the estimate's RMS, derived: before the first marker
    # (5.7 s, 1.7 m driven) the filter has the odometry alone, whose 4.2 % scale error grows linearly to
    # ≈ 7 cm: 7/√3 cm RMS over 5.7 of 45 s is 1.4 cm; the two later 6-s gaps (2.2 m) with the scale learnt
    # to ~1 % add 2.2/√3 cm over 12 of 45 s, 0.7 cm; the fixes' own ~0.5 cm: √(1.4² + 0.7² + 0.5²) = 1.6 cm,
    # bound 2.5 cm (measured 1.8 cm; with the σ of the earlier white-noise filter 3.1 cm)
    cfg = ExperimentConfig().with_overrides({"world": {"load": "box"}, "estimator.source": "markers"})
    built = []
    s = run_experiment(cfg, on_build=lambda exp, rec: built.append(exp)).summary
    est = s["estimation"]
    seen = {i for f in built[0].estimator.fixes for i in f.ids}
    assert seen == {20, 21, 22, 23}, seen
    assert s["collisions"] == 0 and s["constraints"]["position_violation"] == 0.0
    assert est["rms_position"] <= 0.025, est
    assert est["within_2sigma"] >= 0.7, est  # measured 80.7 %
