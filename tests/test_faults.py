"""Fault management on real MuJoCo and real OSQP: injection acts where it should, the monitor detects and
isolates within the issue's delays and stays silent on fault-free runs, the tolerance keeps the robot in
its box and stops it when two wheels fail, bad fault specs are one-line errors.

Runs are short (onset a few seconds in, a fraction of a second after it); the two 45 s lemniscates
(tolerance vs fault-free) and the fault-free minutes are marked slow.
"""

import json
import math

import numpy as np
import pytest

from twin import kinematics
from twin.cli import main
from twin.errors import ConfigError
from twin.experiments import ExperimentConfig, build, run_experiment
from twin.experiments.campaign import Case, _mse_after, case_config, run_case, score
from twin.faults.kinds import parse_fault
from twin.faults.remote import RemoteMonitor
from twin.faults.tolerance import constrained_heading, free_wheel_row, free_wheel_twist
from twin.robot.plants import make_robot
from twin.robot.sim import Twin
from twin.runlog import RESIDUAL_COLUMNS

ONSET = 6.5  # s: every wheel turns at >= 1 rad/s on the lemniscate (wheel 2, the rear one, turns only
# with ω and stays under 1.1 rad/s; a wheel commanded near rest cannot show a lock)


def _run(kind, wheel, value=None, onset=ONSET, after=0.6, seed=None, reference="lemniscate", tol=True):
    c = Case(kind, wheel, value, onset, wheel if seed is None else seed, reference, tol, onset + after)
    return run_case(c)


def _first_on(r, wheel):
    return next((d for d in r["detected"] if d["wheel"] == wheel), None)


# ------------------------------------------------------------------------------------------ specs
@pytest.mark.parametrize(
    "spec, message",
    [
        ("jammed:1@3", "unknown fault kind 'jammed'"),
        ("locked:4@3", "locked needs a wheel 1, 2 or 3, got 4"),
        ("locked:1@-2", "onset time must be a finite number >= 0 s, got -2.0"),
        ("weak=1.5:1@3", "weak value must be in (0, 1)"),
        ("worn=0.7:2@3", "worn value must be in (0, 0.5)"),
        ("locked=0.3:2@3", "locked takes no value"),
        ("gyro_bias=0.1:2@3", "gyro_bias concerns no wheel"),
        ("locked:2", "expected KIND[=VALUE]:WHEEL@T"),
    ],
)
def test_bad_fault_specs_are_one_line_errors(tmp_path, capsys, spec, message):
    assert main(["run", "--fault", spec, "--plant", "kinematic", "--no-record", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and message in err and repr(spec) in err


def test_fault_specs_parse_and_reach_the_config():
    assert parse_fault("weak=0.5:1@10") == {"kind": "weak", "wheel": 1, "t": 10.0, "value": 0.5}
    assert parse_fault("gyro_bias=0.05@3") == {"kind": "gyro_bias", "t": 3.0, "value": 0.05}
    cfg = ExperimentConfig().with_overrides({"faults": [parse_fault("locked:2@15")]})
    assert (cfg.faults[0].kind, cfg.faults[0].wheel, cfg.faults[0].t) == ("locked", 2, 15.0)
    with pytest.raises(ConfigError, match=r"faults\[0\]: free needs the twin plant|'free' needs the twin"):
        ExperimentConfig.from_dict(
            {"robot": {"plant": "kinematic"}, "faults": [{"kind": "free", "wheel": 1}]}
        )
    with pytest.raises(ConfigError, match=r"faults\[0\]\.wheel must be an integer in \[1, 3\], got 0"):
        ExperimentConfig.from_dict({"faults": [{"kind": "locked", "wheel": 0}]})


def test_faults_round_trip_through_toml():
    faults = [
        {"kind": "weak", "wheel": 2, "t": 3.5, "value": 0.4},
        {"kind": "gyro_bias", "wheel": None, "t": 1.0, "value": -0.02},
    ]
    cfg = ExperimentConfig().with_overrides({"faults": faults, "diagnosis.speed_threshold": 0.8})
    again = ExperimentConfig.from_dict(__import__("tomllib").loads(cfg.to_toml()))
    assert again == cfg and again.faults[1].wheel is None and again.faults[0].value == 0.4


# ------------------------------------------------------------------------------------ injection
def test_sensor_faults_act_on_what_the_pid_and_the_readings_see():
    robot = make_robot("twin", pid_period=0.05)
    robot.reset((1.0, 1.0, 0.0))
    robot.command(np.array([0.2, 0.0, 0.2]))
    robot.advance(1.0)
    robot.set_sensor_fault("encoder_stuck", 0)
    robot.set_sensor_fault("gyro_bias", None, 0.07)
    robot.set_sensor_fault("ir_dead")
    true0, read0 = robot.plant.wheel_angles()[0], robot.read().wheel_angles[0]
    robot.advance(0.5)
    rd = robot.read()
    assert rd.wheel_angles[0] == read0 and rd.wheel_measured[0] == 0.0  # the encoder is frozen ...
    assert abs(robot.plant.wheel_angles()[0] - true0) > 0.5  # ... while the wheel turns (rad)
    assert abs(robot.measured_wheel_speeds()[0]) == 0.0  # what the PID measured
    assert rd.gyro[2] - robot.plant.gyro()[2] == pytest.approx(0.07, abs=1e-12)
    assert np.all(rd.distances == robot.params.distance_sensor_range[1])
    # encoder noise: the PID's measurement scatters by σ about the true mean speed
    noisy = make_robot("kinematic", pid_period=0.05)
    noisy.reset()
    noisy.command(np.array([0.3, 0.0, 0.0]))
    noisy.advance(1.0)
    noisy.set_sensor_fault("encoder_noise", 1, 0.5, seed=3)
    clean = noisy.plant.wheel_speeds()[1]
    dev = []
    for _ in range(400):
        noisy.advance(0.05)
        dev.append(noisy.measured_wheel_speeds()[1] - clean)
    assert np.std(dev) == pytest.approx(0.5, rel=0.12) and abs(np.mean(dev)) < 0.08


def test_injection_takes_effect_at_the_first_pid_sample_after_its_time():
    cfg = ExperimentConfig.from_dict(
        {
            "robot": {"plant": "kinematic"},
            "run": {"duration": 2.0},
            "faults": [{"kind": "locked", "wheel": 3, "t": 1.23}],
        }
    )
    exp = build(cfg)
    exp.run()
    (inj,) = exp.injector.injected
    assert inj.t == pytest.approx(1.25) and inj.t_config == 1.23  # PID period 0.05 s
    assert exp.robot.plant.faults()[2].locked and abs(exp.robot.plant.wheel_speeds()[2]) == 0.0


# ------------------------------------------------------------------------------------ diagnosis
@pytest.mark.parametrize("kind", ["locked", "free", "encoder_stuck"])
def test_wheel_faults_are_detected_and_isolated_within_0_3_s(kind):
    for wheel in (1, 2, 3):
        r = _run(kind, wheel)
        inj = r["injected"][0]["t"]
        assert all(d["t"] >= inj for d in r["detected"]), r["detected"]  # nothing before the onset
        d = _first_on(r, wheel)
        assert d is not None and d["kind"] == kind, (wheel, r["detected"])
        assert 0.0 < d["t"] - inj <= 0.3 and inj - 0.1 <= d["t_onset"] <= d["t"]
        assert all(x["wheel"] == wheel for x in r["detected"])  # no other wheel blamed


def test_worn_wheel_is_isolated_within_5_s_on_the_lemniscate():
    for wheel in (1, 2, 3):
        r = _run("worn", wheel, 0.1, onset=8.0, after=5.5)
        d = _first_on(r, wheel)
        assert d is not None and d["kind"] == "worn" and d["t"] - r["injected"][0]["t"] <= 5.0, r["detected"]
        assert d["value"] == pytest.approx(0.1, abs=0.05)  # the yaw fit's radius-loss estimate
        assert [x for x in r["detected"] if x["kind"] == "worn"] == [d]


def test_weak_motor_is_detected_within_10_s_on_the_lemniscate():
    for wheel in (1, 2, 3):
        r = _run("weak", wheel, 0.5, onset=5.0, after=10.0)
        d = _first_on(r, wheel)
        assert d is not None and d["t"] - r["injected"][0]["t"] <= 10.0, r["detected"]
        assert d["kind"] == "weak" and d["value"] == pytest.approx(0.5, abs=0.15)


def test_gyro_bias_is_estimated():
    r = _run("gyro_bias", None, 0.05, onset=5.0, after=7.0, seed=1)
    (d,) = r["detected"]
    assert d["kind"] == "gyro_bias" and d["wheel"] is None and d["value"] == pytest.approx(0.05, abs=0.03)


def test_kinematic_plant_locked_wheel_is_detected_without_gyro_or_torque():
    cfg = ExperimentConfig.from_dict(
        {
            "robot": {"plant": "kinematic"},
            "run": {"duration": 5.0},
            "faults": [{"kind": "locked", "wheel": 1, "t": 4.0}],
        }
    )
    exp = build(cfg)
    exp.run()
    (d,) = exp.diagnosis.detections
    assert (d.kind, d.wheel) == ("locked", 1) and d.t - 4.0 <= 0.3


def test_fault_free_runs_raise_no_alarm_and_stay_under_the_thresholds():
    # 2 × 45 s of the twin with the paper's injected error (the campaign covers >= 60 min)
    res = [
        run_case(Case(None, None, None, 0.0, s, ref, True, 45.0))
        for s, ref in ((7, "lemniscate"), (8, "circle"))
    ]
    s = score(res)
    assert s["fault_free"]["false_alarms"] == 0
    from twin.faults import thresholds as th

    peaks = s["fault_free"]["peaks"]
    assert peaks["speed"] < th.SPEED_THRESHOLD / 1.5 and peaks["noise"] < th.NOISE_THRESHOLD / 1.5
    assert peaks["bias"] < th.BIAS_THRESHOLD / 1.5
    assert peaks["speed"] > 0.02  # the statistic is alive: command steps move the wheels off the model


def test_remote_monitor_on_commanded_twist_and_odometry_only():
    """A robot that shows only what the REST API gives (command, odometry twist): locked and free wheels
    found on the right wheel, nothing on a fault-free run."""
    # wheels 1 and 3 turn at >= 1.4 rad/s here; the rear wheel 2 at 1 rad/s (0.066 m/s rim) is at the
    # REST monitor's 0.06 m/s threshold
    for kind, wheel, seed in (("locked", 1, 2), ("free", 3, 1), (None, None, 5)):
        c = Case(
            kind,
            wheel,
            None,
            ONSET if kind else 0.0,
            seed,
            "lemniscate",
            False,
            ONSET + 0.8 if kind else 20.0,
        )
        exp = build(case_config(c))
        mon = RemoteMonitor()

        class Rest:  # what a REST client sees each period
            reads = frozenset({"odometry"})

            def on_sample(self, s, exp=exp, mon=mon):
                mon.update(s.t, s.command, exp.robot.plant.odometry_twist())

            def on_step(self, r):
                pass

            def on_finish(self, e):
                pass

        exp.add_observer(Rest())
        exp.run()
        if kind is None:
            assert mon.detections == []
        else:
            (d,) = mon.detections
            assert (d.kind, d.wheel) == (kind, wheel) and d.t - ONSET <= 0.5


class _LateReadings:
    """What a REST client sees each period over a link that delivers the odometry ``delay`` [s] late,
    fed to a monitor without (``naive``) and with (``aware``) the delay."""

    reads = frozenset({"odometry"})

    def __init__(self, exp, delay, naive, aware):
        self.exp, self.delay, self.naive, self.aware = exp, delay, naive, aware
        self.past = []

    def on_sample(self, s):
        self.past.append((s.t, self.exp.robot.plant.odometry_twist()))
        while self.past[0][0] < s.t - self.delay - 1e-9:
            self.past.pop(0)
        twist = self.past[0][1]
        self.naive.update(s.t, s.command, twist)
        self.aware.update(s.t, s.command, twist, since=s.t - self.delay - 0.01)

    def on_step(self, r):
        pass

    def on_finish(self, e):
        pass


def test_remote_monitor_rides_out_link_delays():
    """Over a slow link the odometry arrives 0.25 s late: measured against the command of the moment,
    a fault-free run alarms; against the commands the reading may reflect (``since``) it does not, and a
    locked wheel is still found, later by at most the delay."""
    delay = 0.25
    for kind, wheel, seed in ((None, None, 5), ("locked", 1, 2)):
        c = Case(kind, wheel, None, ONSET if kind else 0.0, seed, "lemniscate", False, ONSET + 1.0)
        exp = build(case_config(c))
        naive, aware = RemoteMonitor(), RemoteMonitor()

        late = _LateReadings(exp, delay, naive, aware)
        exp.add_observer(late)
        exp.run()
        if kind is None:
            assert naive.detections != []  # the delay alone looks like a wheel off its command
            assert aware.detections == []
        else:
            (d,) = aware.detections
            assert (d.kind, d.wheel) == (kind, wheel) and d.t - ONSET <= 0.5 + delay


# ------------------------------------------------------------------------------------ tolerance
def test_free_wheel_model_against_the_twin():
    """Commands in the model's plane (g_i · u = 0) are realised by the twin with wheel i unpowered; the
    driven wheels realise their rim speeds (the derivation in twin.faults.tolerance)."""
    j = kinematics.jacobian()
    for i in (0, 2):
        tw = Twin(control_period=0.01)
        tw.set_fault(i, "free")
        g = free_wheel_row(i)
        for ang in (0.0, 2.0, 4.0):
            vx, vy = 0.1 * math.cos(ang), 0.1 * math.sin(ang)
            u = np.array([vx, vy, -(g[0] * vx + g[1] * vy) / g[2]])
            assert abs(u[2]) < 0.5
            tw.reset()
            wheels = kinematics.twist_to_wheel_speeds(u)
            real = []
            for k in range(250):
                tw.step(wheels)
                if k >= 150:
                    real.append(tw.twist())
            real = np.mean(real, axis=0)
            others = [k for k in range(3) if k != i]
            np.testing.assert_allclose(j[others] @ real, j[others] @ u, atol=0.006)  # rim speeds [m/s]
            err = np.abs(real - free_wheel_twist(u, i))
            assert err[0] < 0.03 and err[1] < 0.03 and err[2] < 0.1, (i, ang, real, u)  # the fit's accuracy


def test_constrained_heading_keeps_the_locked_row_at_zero():
    row = kinematics.jacobian()[1]
    ts = 0.5
    pos = np.array([[1.0 + 0.1 * k, 1.0 + 0.05 * k * k / 10] for k in range(1, 6)])
    th = constrained_heading(0.3, np.array([1.0, 1.0]), pos, ts, row, substeps=50)
    prev_p, prev_th = np.array([1.0, 1.0]), 0.3
    for p, t in zip(pos, th, strict=True):
        mid = 0.5 * (prev_th + t)
        v = (p - prev_p) / ts
        c, s = math.cos(mid), math.sin(mid)
        u = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], (t - prev_th) / ts])
        assert abs(row @ u) < 2e-3  # m/s: the wheel stays at rest along the reference
        prev_p, prev_th = p, t


@pytest.mark.slow
def test_lemniscate_with_wheel_2_locked_at_15_s_stays_in_the_box():
    base = run_case(Case(None, None, None, 0.0, 0, "lemniscate", True, 45.0))
    tol = run_case(Case("locked", 2, None, 15.0, 0, "lemniscate", True, 45.0))
    assert tol["stopped"] is None and tol["outside_box"] == 0.0
    assert [(d["kind"], d["wheel"]) for d in tol["detected"]] == [("locked", 2)]
    assert tol["reconfigured"][0]["action"].startswith("J_2 u = 0")
    assert _mse_after(tol, 15.0) <= 3.0 * _mse_after(base, 15.0)


def test_two_faulty_wheels_make_a_controlled_stop_and_a_handover(tmp_path):
    cfg = ExperimentConfig.from_dict(
        {
            "run": {"duration": 10.0, "seed": 4},
            "faults": [{"kind": "locked", "wheel": 1, "t": 3.0}, {"kind": "free", "wheel": 3, "t": 4.0}],
        }
    )
    res = run_experiment(cfg, out=tmp_path)
    f = res.summary["faults"]
    assert [(d["kind"], d["wheel"]) for d in f["detected"]][:2] == [("locked", 1), ("free", 3)]
    (ev,) = f["events"]
    assert ev["event"] == "handover" and ev["wheels"] == [1, 3] and 4.0 <= ev["t"] <= 4.3
    assert res.stopped is not None and "handed over" in res.stopped
    u = np.column_stack([res.log[c] for c in ("vx_cmd", "vy_cmd", "omega_cmd")])
    assert np.all(u[-1] == 0.0)
    assert res.summary["constraints"]["du_violation"] <= 1e-9  # the stop respects |Δu| <= 0.25
    assert res.summary["fallback"]["solved"] + res.summary["fallback"]["stopping"] == res.summary["mpc_steps"]
    # the outputs: summary.json's faults block and the residual columns
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [i["t"] for i in data["faults"]["injected"]] == [3.0, 4.0]
    assert {"kind", "wheel", "t", "t_onset"} <= set(data["faults"]["detected"][0])
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert set(RESIDUAL_COLUMNS) <= set(header)
    assert np.nanmax(np.abs(res.log["r1_model"])) > 0.6  # the locked wheel shows in its residual
    # the rerun recording: residuals, thresholds, and the events at their times
    from twin.viz.outputs import write_run_outputs
    from twin.viz.recorder import read_scalars

    write_run_outputs(tmp_path, res.log)
    t, code = read_scalars(tmp_path / "run.rrd", "/plots/faults/events")
    assert t[0] == 3.0 and code[0] == 1 and 4 in code  # injected first, a handover among them
    _, thr = read_scalars(tmp_path / "run.rrd", "/plots/faults/threshold_plus")
    assert np.all(thr == data["faults"]["thresholds"]["speed_threshold"])


def test_cli_prints_detections_beside_injected_faults(tmp_path, capsys):
    args = ["run", "--plant", "kinematic", "--duration", "6", "--fault", "locked:2@4", "--no-record"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.strip().startswith("locked:2@4"))
    assert "locked:2 @ 4.1" in line and "J_2 u = 0" in line


def test_served_twin_takes_faults_over_http():
    """POST /twin/fault on a served twin (real HTTP on 127.0.0.1): the physics gets the wheel fault, the
    drive the sensor fault, bad bodies are 400 with a one-line error, clear heals."""
    import requests

    from twin.hardware.faults import wheel_fault_hook as fault_hook
    from twin.hardware.server import TwinServer

    with TwinServer("127.0.0.1", 0, fault_hook=fault_hook, camera=False) as srv:
        srv.start()
        u = srv.url + "/twin/fault"
        r = requests.post(u, json={"kind": "locked", "wheel": 2}, timeout=5)
        assert r.status_code == 200 and r.json()["kind"] == "locked"
        assert srv.twin.faults()[1].locked and not srv.twin.faults()[0].locked
        assert requests.post(u, json={"kind": "gyro_bias", "value": 0.1}, timeout=5).status_code == 200
        # two reads with physics steps between them: the bias shows to well within 1e-4 rad/s
        assert srv.drive.read().gyro[2] - srv.twin.gyro()[2] == pytest.approx(0.1, abs=1e-4)
        bad = requests.post(u, json={"kind": "weak", "wheel": 4, "value": 0.5}, timeout=5)
        assert bad.status_code == 400 and "wheel 1, 2 or 3, got 4" in bad.json()["error"]
        assert requests.post(u, json={"kind": "clear"}, timeout=5).status_code == 200
        assert srv.twin.faults()[1].healthy


def test_remote_monitor_takes_a_command_anywhere_in_its_round_trip():
    """A 0.25 m/s step whose command reached the robot only at its acknowledgement (60 ms after sending, a
    loaded host): judged against the command from half its round trip on, the robot's ramp looks 30-50 ms
    late on wheels 1 and 3 and alarms; judged against the band between arrival at the send time and at the
    acknowledgement it does not, and a wheel locked later is still named within 0.5 s."""
    from twin.faults.remote import _WheelResponse

    j = kinematics.jacobian()
    step, t_send, rtt, locked_at = np.array([0.25, 0.0, 0.0]), 0.105, 0.06, 1.0
    for lock in (False, True):
        naive, aware = RemoteMonitor(tau=0.03), RemoteMonitor(tau=0.03)
        robot = _WheelResponse()  # the robot: the monitor's own wheel model, driven from the arrival
        robot.pending.append((t_send + rtt, j @ step))
        aware.command(t_send, t_send + rtt, step)
        for k in range(75):  # readings at 50 Hz
            t = 0.02 * k
            rim = robot.run_to(t, aware).copy()
            if lock and t >= locked_at:
                rim[0] = 0.0
            odo = np.linalg.solve(j, rim / aware._scale)
            naive.update(t, step if t >= t_send + 0.5 * rtt else np.zeros(3), odo)
            aware.update(t, None, odo, since=t - 0.02)
        if not lock:
            assert {d.wheel for d in naive.detections} >= {1, 3}  # the late ramp alone
            assert aware.detections == [] and aware.peak < 0.5 * aware.threshold
        else:
            (d,) = aware.detections
            assert d.wheel == 1 and d.t - locked_at <= 0.5


# ------------------------------------------------------------------------------------ the campaign engine
TIMING = ("wall_s", "diagnosis_s")  # measured wall-clock figures of a campaign run


def _same(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_campaign_rows_are_the_same_here_on_workers_on_dask_and_with_models_rebuilt():
    """The campaign runs on the sweep's engine (`twin.experiments.engine`): in this process, on 2 worker
    processes and on a real `distributed.LocalCluster` of 2, with compiled models reused across a worker's
    runs (three runs of one robot) and rebuilt for each, every figure of every run is the same."""
    from dataclasses import asdict

    from twin.experiments.campaign import results, run_matrix

    cases = [
        Case("locked", 1, None, 1.0, 0, "circle", True, 2.5),
        Case(None, None, None, 0.0, 0, "circle", True, 2.5),
        Case("free", 3, None, 1.0, 1, "circle", True, 2.5),
    ]
    here = results(run_matrix(cases, workers=1), cases)
    rebuilt = results(run_matrix(cases, workers=1, reuse_models=False), cases)
    procs = results(run_matrix(cases, workers=2), cases)
    dask = results(run_matrix(cases, workers=2, dask=True), cases)
    assert [r["case"] for r in here] == [asdict(c) for c in cases]
    assert _same(here) == _same(rebuilt) == _same(procs) == _same(dask)
    # the comparison has teeth: the cases differ in what was found and in the tracking error
    found = [[(d["kind"], d["wheel"]) for d in r["detected"]] for r in here]
    assert found == [[("locked", 1)], [], [("free", 3)]]
    assert len({r["mpc_e2"][-1] for r in here}) == 3


def test_a_failing_case_is_recorded_and_the_campaign_goes_on():
    from twin.experiments.campaign import results, run_matrix

    good = Case(None, None, None, 0.0, 0, "circle", True, 1.0)
    bad = Case(None, None, None, 0.0, 0, "no_such_reference", True, 1.0)
    for workers in (1, 2):  # in this process and on worker processes
        done = run_matrix([bad, good], workers=workers)
        assert done.interrupted is None
        r_bad, r_good = results(done, [bad, good])
        assert "no_such_reference" in r_bad["error"] and "\n" not in r_bad["error"]
        assert "error" not in r_good and r_good["t_end"] == pytest.approx(1.0)
        s = score([r_bad, r_good])
        assert (s["runs"], s["errors"], s["fault_free"]["runs"]) == (1, 1, 1)


def test_twin_faults_resumes_its_own_folder_running_only_the_missing_cases(tmp_path, capsys):
    out = tmp_path / "f"
    argv = ["faults", "--kinds", "locked", "--onsets", "1", "--seeds", "0", "--references", "circle"]
    argv += ["--duration", "2", "--free-runs", "0", "--workers", "1", "--out", str(out), "--json"]
    assert main([*argv, "--wheels", "1"]) == 0
    first = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert len(first) == 3  # locked on wheel 1 with and without tolerance, and its fault-free run
    capsys.readouterr()
    assert main([*argv, "--wheels", "1,3"]) == 0  # no --force: the folder holds its journal
    s = json.loads(capsys.readouterr().out)
    again = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert len(again) == 5 and again[:3] == first  # the two wheel-3 runs added, nothing run twice
    campaign = json.loads((out / "campaign.json").read_text())
    assert len(campaign["runs"]) == s["runs"] == 5 and s["kinds"]["locked"]["runs"] == 2
