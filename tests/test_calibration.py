"""Calibration: the odometry model, logs in and their errors, the fit on synthetic ground truth, profiles,
and the lab profile's drift against the paper's figures."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from twin.calibration import fit as F
from twin.calibration.drift import PAPER_DRIFT, drift_figures
from twin.calibration.logs import DriveLog, excitation, read_csv_log, read_log
from twin.cli import main
from twin.errors import ConfigError
from twin.experiments.profiles import load_profile, resolve_with_profile, robot_of
from twin.params import ROBOTINO4, OdometryParams
from twin.robot.plants import KinematicPlant


# ------------------------------------------------------------------------------- odometry model
def _spin(odometry: OdometryParams, plant=KinematicPlant) -> tuple[float, float]:
    """Turn in place by wheel speeds for 1 s; (true turn, odometry turn) [rad]."""
    p = plant(replace(ROBOTINO4, odometry=odometry), control_period=0.01)
    w = np.full(3, 1.0 * ROBOTINO4.wheel_distance / ROBOTINO4.wheel_radius)  # 1 rad/s
    for _ in range(100):
        p.step(w)
    return p._pose[2], p.odometry().theta


def test_gyro_heading_reads_the_true_turn_times_its_scale_and_ignores_L():
    true, odo = _spin(OdometryParams(heading="gyro", gyro_scale=1.02, wheel_distance=0.15))
    assert odo == pytest.approx(1.02 * true, rel=1e-9)
    true_w, odo_w = _spin(OdometryParams(heading="wheels", wheel_distance=0.15))
    # the wheel heading divides the rim travel it assumes (radius 0.060 m, not 0.0625 m) by the L it assumes
    assert odo_w == pytest.approx(true_w * (0.060 / 0.0625) * (0.1825 / 0.15), rel=1e-9)


def test_gyro_bias_accumulates_with_time():
    p = KinematicPlant(replace(ROBOTINO4, odometry=OdometryParams(heading="gyro", gyro_bias=0.01)))
    for _ in range(200):  # 2 s at rest
        p.step(np.zeros(3))
    assert p.odometry().theta == pytest.approx(0.02, rel=1e-9)


def test_twin_gyro_heading_follows_the_physical_turn():
    from twin.robot.sim import Twin

    twin = Twin(replace(ROBOTINO4, odometry=OdometryParams(heading="gyro", gyro_scale=0.99)))
    for _ in range(100):
        twin.step_twist(np.array([0.0, 0.0, 0.8]))
    assert twin.odometry().theta == pytest.approx(0.99 * twin.pose().theta, rel=1e-6)


# --------------------------------------------------------------------------------------- logs
def _log(tmp_path, n=300, dt=0.05, **edit) -> tuple:
    t = np.arange(n) * dt
    cols = {
        "t": t,
        "vx_cmd": np.full(n, 0.2),
        "vy_cmd": np.zeros(n),
        "omega_cmd": np.zeros(n),
        "x_odom": 0.2 * t,
        "y_odom": np.zeros(n),
        "theta_odom": np.zeros(n),
    }
    for k, v in edit.items():
        cols[k] = v(cols[k].copy())
    path = tmp_path / "drive.csv"
    path.write_text(
        ",".join(cols)
        + "\n"
        + "\n".join(",".join(repr(float(c[i])) for c in cols.values()) for i in range(n))
    )
    return path


@pytest.mark.parametrize(
    "edit, message",
    [
        ({"x_odom": lambda v: np.where(np.arange(len(v)) == 40, np.nan, v)}, "x_odom = nan"),
        ({"t": lambda v: np.where(np.arange(len(v)) == 50, v[49] - 0.01, v)}, "does not increase"),
        ({"t": lambda v: v + (np.arange(len(v)) >= 100) * 3.0}, "gap of 3.05 s"),
        ({"vx_cmd": lambda v: 0 * v, "x_odom": lambda v: 0 * v}, "no motion"),
    ],
    ids=["nan", "unordered", "gap", "no-motion"],
)
def test_bad_logs_are_one_line_errors(tmp_path, edit, message):
    path = _log(tmp_path, **edit)
    with pytest.raises(ConfigError, match=message) as e:
        read_csv_log(path)
    assert "\n" not in str(e.value)


def test_too_short_and_missing_columns(tmp_path):
    with pytest.raises(ConfigError, match="too short"):
        read_csv_log(_log(tmp_path, n=30))
    path = tmp_path / "x.csv"
    path.write_text("t,vx_cmd\n0,1\n")
    with pytest.raises(ConfigError, match="no column vy_cmd"):
        read_csv_log(path)


def test_calibrate_on_a_bad_log_overwrites_nothing(tmp_path, capsys):
    out = tmp_path / "robot.toml"
    out.write_text("# keep me\n")
    bad = _log(tmp_path, t=lambda v: np.where(np.arange(len(v)) == 50, v[49], v))
    assert main(["calibrate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "does not increase" in err and len(err.splitlines()) == 1
    assert out.read_text() == "# keep me\n"


def test_log_csv_round_trip_keeps_every_stream(tmp_path):
    log = F.simulate_log(excitation("squares", 6.0), ROBOTINO4, name="sq")
    back = read_log(log.write_csv(tmp_path / "sq.csv"))
    np.testing.assert_allclose(back.odometry, log.odometry, atol=1e-12)
    np.testing.assert_allclose(back.truth, log.truth, atol=1e-12)
    # commands are held: the one in effect at each odometry sample is the original's
    np.testing.assert_allclose(F.command_at(back, back.odometry_t), F.command_at(log, back.odometry_t))


# ------------------------------------------------------------------------- synthetic ground truth
PERTURBED = {
    "radius_scale1": 1.0,
    "radius_scale2": 0.97,
    "radius_scale3": 1.02,
    "odometry_radius1": 0.0612,
    "odometry_radius2": 0.0592,
    "odometry_radius3": 0.0600,
    "odometry_wheel_distance": 0.176,
}


@pytest.mark.slow
def test_fit_recovers_perturbed_parameters_and_cuts_holdout_error():
    robot = replace(F.with_values(ROBOTINO4, PERTURBED), roller_friction=0.7)  # friction: unknown to the fit
    fit_log = F.simulate_log(excitation("lemniscate", 30.0), robot, name="lemniscate")
    held = F.simulate_log(excitation("circle", 30.0), robot, name="circle", start=(1.0, 0.5, 0.3))
    res = F.calibrate([fit_log], ROBOTINO4, tuple(PERTURBED), holdout=[held])
    for name, true in PERTURBED.items():
        nominal = F.FITTABLE[name].nominal
        dev = abs(true - nominal)
        got = res.values[name]
        # within 20 % of the deviation from nominal (and within 1e-4 relative where there is none)
        assert abs(got - true) <= max(0.2 * dev, 1e-4 * nominal), (name, got, true)
    before = res.holdout_before[0].position
    after = res.holdout_after[0].position
    assert after * 5 <= before, (before, after)
    assert all(e.identifiable and e.std < 0.2 * (e.hi - e.lo) for e in res.estimates)


def test_fit_reports_a_parameter_without_effect_as_not_identifiable():
    # with the gyro heading L never enters the odometry: its column is zero
    p = replace(ROBOTINO4, odometry=OdometryParams(heading="gyro"))
    log = F.simulate_log(excitation("squares", 6.0), p)
    res = F.calibrate([log], p, ("odometry_radius", "odometry_wheel_distance"), max_outer=1)
    est = {e.name: e for e in res.estimates}
    assert est["odometry_radius"].identifiable
    assert not est["odometry_wheel_distance"].identifiable and math.isnan(est["odometry_wheel_distance"].std)


def test_cli_writes_a_profile_the_run_takes(tmp_path):
    robot = F.with_values(ROBOTINO4, {"odometry_radius": 0.0615})
    path = F.simulate_log(excitation("squares", 6.0), robot).write_csv(tmp_path / "a.csv")
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", str(path), "--fit", "odometry_radius", "--out", str(out)]) == 0
    params, _ = robot_of(load_profile(out))
    np.testing.assert_allclose(params.odometry_wheel_radii, 0.0615, rtol=1e-3)
    # profile under --config and options: an option still wins
    cfg = resolve_with_profile(out, None, {"robot.odometry.wheel_distance": 0.17})
    assert cfg.robot.odometry.wheel_distance == 0.17
    assert cfg.robot.params().odometry_wheel_radii == pytest.approx([0.0615] * 3, rel=1e-3)


# ---------------------------------------------------------------------------------- lab profile
def test_lab_profile_reproduces_the_papers_drift_within_20_percent():
    params, floor = robot_of(load_profile("lab"))
    d = drift_figures(params, floor).as_dict()
    for key, paper in PAPER_DRIFT.items():
        assert d[key] == pytest.approx(paper, rel=0.2), (key, d[key])
    nominal = drift_figures().as_dict()
    assert nominal["rotation_deg"] > 2 * PAPER_DRIFT["rotation_deg"]  # what the profile fixes


def test_unknown_profile_names_the_valid_ones():
    with pytest.raises(ConfigError, match=r"named profile \(.*lab"):
        load_profile("nope")


def test_drive_log_start_pose_uses_truth_when_there_is_some():
    log = DriveLog(
        "x",
        np.array([0.0]),
        np.zeros((1, 3)),
        np.array([0.0, 1.0]),
        np.zeros((2, 3)),
        np.array([0.0, 1.0]),
        np.array([[1.0, 2.0, 0.5], [1.0, 2.0, 0.5]]),
    )
    assert log.start_pose().as_array().tolist() == [1.0, 2.0, 0.5]


def test_odometry_vs_truth_residual_cancels_the_command_timing():
    # the robot took every command 20 ms later than its log says (a link delay): replayed with the robot's
    # own parameters, odometry and truth are both off by the same mm; their difference is not, while an
    # odometry radius 3 % off shows in it. This stream is what lets the fit find the odometry's radii
    # and L on real-time logs (tests/test_calibration_mirror.py)
    # (wheel loops at 10 ms as on the served twin: at 50 ms a 20 ms shift would mostly fall in one period)
    log = F.simulate_log(excitation("squares", 8.0), ROBOTINO4, pid_period=0.01)
    early = replace(log, command_t=log.command_t - 0.02)
    same = F.replay(early, ROBOTINO4, pid_period=0.01)
    plain = np.abs(F.residuals(early, same)).max()
    diff = np.abs(F._odometry_vs_truth(early, same)).max()
    off = F.replay(early, F.with_values(ROBOTINO4, {"odometry_radius": 0.0582}), pid_period=0.01)
    diff_off = np.abs(F._odometry_vs_truth(early, off)).max()
    # measured: plain 8.5 mm, diff 1.2 mm (the rest: slip at the steps, which timing moves), radius off 24 mm
    assert plain > 0.003  # the timing alone puts the replay millimetres off the robot
    assert diff < 0.2 * plain
    assert diff_off > 10.0 * diff
