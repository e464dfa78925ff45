"""The closed loop (paper Fig. 3) on real MuJoCo and real OSQP: constraints, accuracy, injected error,
fallback, determinism, Ctrl-C, the generic Robot face.

One paper-scenario run on the physical twin (noise off) is shared by several tests (a session fixture in
conftest.py, which test_nmpc.py and test_energy.py share too); it takes ~2-4 s of wall time for 45 s
simulated.
"""

import json
import math

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.estimation.injected import PAPER_ERROR_BOUND
from twin.experiments import ExperimentConfig, build, run_experiment
from twin.experiments.config import PAPER_X0, resolve
from twin.experiments.loop import STATUS_CODES
from twin.experiments.record import PAPER_MSE
from twin.robot import Robot
from twin.robot.plants import KinematicPlant, TwinRobot, make_robot
from twin.runlog import RUN_COLUMNS as COLUMNS
from twin.runlog import RunLog
from twin.types import Pose2D, Readings


def cfg(**dotted):
    """The paper's scenario with dotted-key changes, e.g. ``cfg(**{"estimator.noise": 0.0})``."""
    return ExperimentConfig().with_overrides(dotted)


NOISE_OFF = {"estimator.noise": 0.0}
KINEMATIC = {"robot.plant": "kinematic"}

THRESHOLD = {"x": 1.2e-4, "y": 1.2e-4, "theta": 2.4e-6}  # twice the paper's Table 2


@pytest.fixture(scope="module")
def paper(paper_noise_off):
    """The paper's scenario on the physical twin, injected error off, written to a run folder (conftest.py:
    the session's one run of it)."""
    asked, run = paper_noise_off
    assert asked == cfg(**NOISE_OFF)
    return run


@pytest.fixture(scope="module")
def noisy_kinematic():
    """The paper's scenario with its injected error, on the paper's own (kinematic) plant."""
    return run_experiment(cfg(**KINEMATIC))


def _mpc_rows(log):
    return np.flatnonzero(~np.isnan(log["status"]))


def _check_constraints(res):
    c, log = res.config.controller, res.log
    rows = _mpc_rows(log)
    u = np.column_stack([log["vx_cmd"][rows], log["vy_cmd"][rows], log["omega_cmd"][rows]])
    du = np.diff(np.vstack([np.zeros(3), u]), axis=0)  # the first move is measured from rest
    tol = 1e-9
    assert np.all(u <= np.array(c.u_max) + tol) and np.all(u >= np.array(c.u_min) - tol)
    assert np.all(du <= np.array(c.du_max) + tol) and np.all(du >= np.array(c.du_min) - tol)
    # the command is held between MPC steps: the PID-rate rows repeat it
    assert np.all(np.diff(log["vx_cmd"][rows[0] : rows[1]]) == 0)
    # the true state, at every PID period, inside the position bounds (margin 0: the lemniscate keeps
    # 0.2 m from the walls, more than the tracking error)
    assert np.all(log["x_true"] >= c.x_min[0]) and np.all(log["x_true"] <= c.x_max[0])
    assert np.all(log["y_true"] >= c.x_min[1]) and np.all(log["y_true"] <= c.x_max[1])
    return u, du


def test_run_folder_and_summary(paper):
    d = paper.run_dir
    assert {p.name for p in d.iterdir()} >= {"config.toml", "timeseries.csv", "plans.npz", "summary.json"}
    log = RunLog.load(d)
    assert list(log.columns) == list(COLUMNS)
    # rows at the PID rate, 45 s lemniscate period + the final state
    assert len(log) == 45 * 20 + 1 and np.allclose(np.diff(log["t"]), 0.05)
    rows = _mpc_rows(log)
    assert len(rows) == 90 and np.all(log["status"][rows] == STATUS_CODES["solved"])
    assert np.all(np.isnan(log["solve_time"][rows[0] + 1 : rows[1]]))
    assert log.plans.shape == (90, 6, 3)
    s = json.loads((d / "summary.json").read_text())
    assert s["mse"]["x"] == pytest.approx(paper.summary["mse"]["x"])
    assert s["fallback"] == {
        "solved": 90,
        "shifted": 0,
        "stopping": 0,
        "first_failure_t": None,
        "statuses": {"solved": 90},
    }
    # the resolved config runs again as it is
    again = resolve(d / "config.toml")
    assert again.reference.x0 == PAPER_X0 and again.run.duration == 45.0 and again.estimator.noise == 0.0
    assert again == paper.config
    assert log["x_true"][0] == pytest.approx(2.4, abs=1e-3) and log["y_true"][0] == pytest.approx(
        1.0, abs=1e-3
    )


def test_constraints_hold_in_every_applied_command(paper, noisy_kinematic):
    _, du = _check_constraints(paper)
    assert np.max(np.abs(du)) == pytest.approx(0.25, abs=1e-6)  # the Δu limit is active: a real check
    _check_constraints(noisy_kinematic)
    assert paper.summary["constraints"]["u_violation"] == 0.0
    assert paper.summary["constraints"]["du_violation"] <= 1e-9


def test_twin_tracks_after_the_start(paper):
    # after the start from rest (first 5 s), x and y track ten times better than the Table-2 bound
    a = paper.summary["mse_after_start"]
    assert a["x"] < THRESHOLD["x"] / 10 and a["y"] < THRESHOLD["y"] / 10


def test_paper_scenario_meets_twice_table_2(paper):
    # injected error off, MSE at the 91 MPC instants including x0, lemniscate centred on x0
    m = paper.summary["mse"]
    assert m["x"] <= THRESHOLD["x"] and m["y"] <= THRESHOLD["y"] and m["theta"] <= THRESHOLD["theta"]


def test_injected_error_passes_through_the_deadbeat_mpc(noisy_kinematic):
    # Q = I, R = 0 and loose limits make the MPC deadbeat: the estimate's error at step k shows up one to one
    # in the true state at k + 1, so the MSE is the error's variance, b²/3 for uniform ±b; on the paper's own
    # plant that is 14× Table 2 (which a per-iteration 0.05 m error cannot give)
    var = np.array(PAPER_ERROR_BOUND) ** 2 / 3
    a = noisy_kinematic.summary["mse_after_start"]
    ratios = np.array([a["x"], a["y"], a["theta"]]) / var
    assert np.all((ratios > 0.75) & (ratios < 1.15)), ratios


def test_the_papers_own_plant_reproduces_table_2():
    # the reconstruction check: the paper's MATLAB plant (kinematics + K/(τs+1) motors), the paper's settings
    # and the lemniscate centred on x0 land within a factor 2 of each Table 2 entry (45 s period)
    m = run_experiment(cfg(**NOISE_OFF, **KINEMATIC)).summary["mse"]
    for k in ("x", "y", "theta"):
        assert 0.25 < m[k] / PAPER_MSE[k] < 2.0, (k, m[k])


def test_determinism_same_seed_same_series():
    c5 = cfg(**{"run.duration": 4.0, "run.seed": 5})
    a, b = run_experiment(c5).log, run_experiment(c5).log
    c = run_experiment(c5.with_overrides({"run.seed": 6})).log
    for k in COLUMNS:
        if k != "solve_time":  # wall-clock time, not a simulation result
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(a.plans, b.plans)
    assert not np.array_equal(a["x_est"], c["x_est"])


def test_start_outside_the_bounds_engages_the_fallback_and_stops(tmp_path):
    res = run_experiment(
        cfg(**{"reference.x0": [-0.6, 1.0, 0.0], "run.duration": 20.0}, **NOISE_OFF), out=tmp_path
    )
    assert res.stopped is not None and "no solution" in res.stopped and "controlled stop" in res.stopped
    assert "infeasible" in res.stopped
    fb = res.summary["fallback"]
    assert fb["solved"] == 0 and fb["stopping"] >= 1 and fb["first_failure_t"] == 0.0
    log = RunLog.load(tmp_path)
    assert log["t"][-1] < 20.0  # ended early
    assert np.all(log["vx_cmd"] == 0) and np.all(log["omega_cmd"] == 0)  # nothing unsolved was applied
    assert np.hypot(log["x_true"][-1] + 0.6, log["y_true"][-1] - 1.0) < 1e-3  # still where it started
    assert json.loads((tmp_path / "summary.json").read_text())["stopped"] == res.stopped


class _Interrupting(TwinRobot):
    def __init__(self, after: int):
        super().__init__(KinematicPlant(control_period=0.05))
        self.left = after
        self.stopped = False

    def advance(self, duration):
        self.left -= 1
        if self.left == 0:
            raise KeyboardInterrupt
        super().advance(duration)

    def stop(self):
        self.stopped = True
        super().stop()


def test_ctrl_c_keeps_the_data_and_marks_the_summary(tmp_path):
    robot = _Interrupting(after=37)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg(**KINEMATIC), robot=robot, out=tmp_path)
    assert robot.stopped
    log = RunLog.load(tmp_path)
    assert len(log) == 37 and log["t"][-1] == pytest.approx(36 * 0.05)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] is True and s["mpc_steps"] == 4
    assert (tmp_path / "plans.npz").is_file()


class _OdometryOnly:
    """Only the Robot face with odometry (as a real robot offers): no truth, no wheel telemetry."""

    capabilities = frozenset({"odometry"})

    def __init__(self):
        self._r = make_robot("kinematic")

    def read(self, what=None) -> Readings:
        return Readings(t=self._r.time(), odometry=self._r.odometry())

    def command(self, twist):
        self._r.command(twist)

    def advance(self, duration):
        self._r.advance(duration)

    def odometry(self) -> Pose2D:
        return self._r.odometry()

    def time(self):
        return self._r.time()

    def stop(self):
        self._r.stop()

    def reset(self, pose):
        self._r.reset(pose)


def test_any_robot_face_with_odometry_feedback():
    robot = _OdometryOnly()
    assert isinstance(robot, Robot) and isinstance(make_robot("twin"), Robot)
    with pytest.raises(ConfigError, match="needs a simulated robot with ground truth"):
        build(cfg(**{"run.duration": 1.0}), robot=robot)
    res = run_experiment(
        cfg(**{"run.duration": 10.0, "estimator.source": "odometry"}, **NOISE_OFF), robot=robot
    )
    log = res.log
    assert np.all(np.isnan(log["x_true"])) and res.summary["mse"] is None
    # the loop closes on the odometry: it follows the reference closely in its own belief
    assert res.summary["mse_odometry"]["x"] < 5e-3


def test_kinematic_plant_motor_and_arc_are_exact():
    # vx = 0.3 m/s from rest through K/(τs+1): x(T) = 0.3 (T - τ (1 - e^{-T/τ})); J and PID transparent
    r = make_robot("kinematic")
    r.reset((1.0, 1.0, 0.0))
    r.command((0.3, 0.0, 0.0))
    r.advance(2.0)
    tau = 0.05
    assert r.truth().x == pytest.approx(1.0 + 0.3 * (2.0 - tau * (1 - math.exp(-2.0 / tau))), abs=1e-9)
    # rotation + translation: the exact arc of a constant twist after the motors settle
    r.reset((0.0, 0.0, 0.0))
    r.command((0.2, 0.0, 0.4))
    r.advance(1.0)
    p0 = r.truth().as_array()
    r.advance(2.0)
    p1 = r.truth().as_array()
    dth = p1[2] - p0[2]
    assert dth == pytest.approx(0.8, abs=1e-6)
    chord = 2 * (0.2 / 0.4) * math.sin(dth / 2)
    assert math.hypot(*(p1[:2] - p0[:2])) == pytest.approx(chord, abs=1e-6)
    # its odometry assumes r = 0.060 m while the wheels roll on 0.0625 m: it under-reads by 0.96
    assert r.odometry().theta - 0.0 == pytest.approx(r.truth().theta * 0.06 / 0.0625, rel=1e-3)


def test_twin_robot_scales_a_too_fast_command_uniformly():
    r = make_robot("kinematic")
    r.command((0.5, 0.5, 0.5))  # wheel 1 would need 12.3 rad/s > 9.82
    w = r.wheel_reference()
    assert np.max(np.abs(w)) == pytest.approx(r.plant.wheel_speed_limit)
    from twin import kinematics

    full = kinematics.twist_to_wheel_speeds(np.array([0.5, 0.5, 0.5]))
    np.testing.assert_allclose(w / np.linalg.norm(w), full / np.linalg.norm(full))
    assert r.limited_commands == 1


def test_any_failure_mid_run_stops_the_robot_first():
    # fail safe: an exception from the robot (or anywhere in the loop) commands zero before it propagates
    class FailingRobot(TwinRobot):
        stops = 0

        def advance(self, duration):
            if self.time() >= 1.0:
                raise RuntimeError("link lost")
            super().advance(duration)

        def stop(self):
            FailingRobot.stops += 1
            super().stop()

    base = make_robot("kinematic")
    robot = FailingRobot(base.plant, base.pid)
    with pytest.raises(RuntimeError, match="link lost"):
        run_experiment(cfg(**KINEMATIC, **NOISE_OFF, **{"run.duration": 5.0}), robot=robot)
    assert FailingRobot.stops == 1
    assert np.array_equal(robot.wheel_reference(), np.zeros(3))


def test_step_wise_experiment_equals_a_whole_run():
    # build once, then step: driving the experiment one MPC period at a time (as a sweep, the served twin or
    # a fault monitor does) gives the same trajectory as run(), and exposes its state between steps
    c = cfg(**KINEMATIC, **{"run.duration": 3.0, "run.seed": 2})
    whole = run_experiment(c).log
    exp = build(c)
    seen = []
    while not exp.done:
        rec = exp.step()
        assert rec.k == exp.k - 1 and exp.t == pytest.approx(exp.k * 0.5)
        np.testing.assert_array_equal(exp.u, rec.result.u)
        seen.append(exp.robot.read().truth.as_array())
    assert exp.k == exp.n_steps == 6
    # the truth after each step is the whole run's truth at the next MPC instant
    rows = np.flatnonzero(~np.isnan(whole["status"]))[1:]
    expected = np.column_stack([whole["x_true"], whole["y_true"], whole["theta_true"]])[
        np.concatenate([rows, [len(whole) - 1]])
    ]
    np.testing.assert_array_equal(np.array(seen), expected)
    with pytest.raises(ConfigError, match="the experiment has ended"):
        exp.step()


def test_default_run_matches_the_golden_mse(paper):
    # golden values: `twin run --noise off --json` with the motor controller's ramp and the PID's reference
    # model following it (x 2.6373e-5, y 1.6733e-5, θ 1.0584e-6; before the ramp, on commit ec3c1a5:
    # 2.6754e-5, 1.6939e-5, 1.2006e-6, the wheel PID winding up against the first-order model's lag);
    # physics speed-ups may move them by 2 %
    m = paper.summary["mse"]
    for k, v in {"x": 2.6372516e-05, "y": 1.6732605e-05, "theta": 1.0584110e-06}.items():
        assert m[k] == pytest.approx(v, rel=0.02), k


def test_per_wheel_parameters_from_the_config_reach_the_physics():
    # robot.wheels[0].radius_scale = 0.9: wheel 1 rolls 10 % short, so a straight command turns the robot;
    # the rim speeds with the true radii through J⁻¹ predict the yaw rate (the twin's contact radius is
    # ~0.3 % below the envelope, hence the 10 % tolerance)
    from twin import kinematics
    from twin.params import ROBOTINO4

    c = cfg(**{"robot.wheels": [{"radius_scale": 0.9}, {}, {}], "run.duration": 2.0})
    robot = build(c).robot
    robot.command(np.array([0.3, 0.0, 0.0]))
    robot.advance(1.0)
    th0 = robot.read().truth.theta
    robot.advance(1.0)
    omega = robot.read().truth.theta - th0
    w = kinematics.twist_to_wheel_speeds(np.array([0.3, 0.0, 0.0]))
    rim = w * ROBOTINO4.wheel_radius * np.array([0.9, 1.0, 1.0])
    expected = (kinematics.jacobian_inverse() @ rim)[2]
    assert abs(expected) > 0.03  # a real turn, not noise
    assert omega == pytest.approx(expected, rel=0.10)
    # the odometry model from the config: it assumes 0.062 m on every wheel
    odo = cfg(**{"robot.odometry.wheel_radii": [0.062, 0.062, 0.062], "robot.plant": "kinematic"})
    assert build(odo).robot.plant.params.odometry_wheel_radii.tolist() == [0.062] * 3


def test_the_robot_is_stopped_when_the_run_ends_before_anything_is_written():
    # a real robot must not drive on at the last set point while the recorder writes its files
    seen = []

    class Watch:
        reads = frozenset({"wheels"})

        def on_sample(self, s):
            pass

        def on_step(self, r):
            pass

        def on_finish(self, e):
            seen.append(e.robot.read({"wheels"}).wheel_reference.copy())

    exp = build(resolve(None, {"robot.plant": "kinematic", "run.duration": 3.0}))
    exp.add_observer(Watch())
    exp.step()
    assert np.any(exp.robot.read({"wheels"}).wheel_reference != 0.0)  # moving mid-run
    exp.run()
    assert len(seen) == 1 and np.all(seen[0] == 0.0)


def test_time_series_text_reads_back_as_the_recorded_floats(paper):
    # the CSV is written as repr joins (twin.runlog.RunWriter): every value must read back bit for bit as
    # the float the recorder held, NaN where it held NaN, and the bytes must be what the csv module
    # writes for those rows (the format of every run folder before)
    import csv
    import io

    disk, mem = RunLog.load(paper.run_dir), paper.log
    assert len(disk) == len(mem) == 45 * 20 + 1
    for k in COLUMNS:
        a, b = disk[k], mem[k]
        assert np.array_equal(np.isnan(a), np.isnan(b)), k
        assert np.array_equal(a.view(np.int64)[~np.isnan(a)], b.view(np.int64)[~np.isnan(b)]), k
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    w.writerows(np.column_stack([mem[k] for k in COLUMNS]).tolist())
    assert (paper.run_dir / "timeseries.csv").read_bytes() == buf.getvalue().encode()


def test_run_writer_takes_ints_and_numpy_values_as_the_floats_they_stand_for(tmp_path):
    from twin.runlog import RunWriter

    with RunWriter(tmp_path, ["t", "a", "b"], flush_every=2) as w:
        w.write_values([0.1, 2, True])  # ints and bools in a list: their float's repr, not "2"/"True"
        w.write_values(np.array([0.2, np.nan, -np.inf]))
        w.write({"t": 0.30000000000000004, "b": 7})
        # a block is on disk as soon as it is full, before close (an interrupted run keeps it)
        assert (tmp_path / "timeseries.csv").read_text().count("\n") == 3
    text = (tmp_path / "timeseries.csv").read_text().splitlines()
    assert text == ["t,a,b", "0.1,2.0,1.0", "0.2,nan,-inf", "0.30000000000000004,nan,7.0"]
    log = RunLog.load(tmp_path)
    assert log["t"].tolist() == [0.1, 0.2, 0.30000000000000004] and log["b"][2] == 7.0
