"""The wheel loops' K and τ and the chassis centre-of-mass offset: what they mean on the twin (a step
response, the compiled model's centre of mass), their configuration keys and profiles, and their recovery
by `twin calibrate` from synthetic logs (with what a log cannot tell)."""

from __future__ import annotations

import math
from argparse import Namespace
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from twin import kinematics
from twin.calibration import fit as F
from twin.calibration.logs import excitation
from twin.control.pid import WheelPID
from twin.errors import ConfigError
from twin.experiments import ExperimentConfig
from twin.experiments.profiles import load_profile, profile_of, resolve_with_profile, robot_of, write_profile
from twin.params import ROBOTINO4
from twin.robot.plants import KinematicPlant, TwinRobot
from twin.robot.sim import Twin, load_spec

LOOPS = ((0.9, 0.10), (1.1, 0.03), (None, None))
"""(K, τ [s]) of wheels 1..3 in the step test; None: nominal (K = 1, τ = 0.05 s)."""


def _robot_with_loops():
    p = ROBOTINO4
    for i, (k, tau) in enumerate(LOOPS):
        if k is not None:
            p = p.with_wheel(i, loop_gain=k, response_time=tau)
    return p


def _step(plant, through_pid: bool, w_step: float, pre: int = 10, post: int = 100):
    """Encoder-mean wheel speeds [rad/s] every 10 ms (stamped at the middle of each interval) around a
    step of the three references to ``w_step`` at ``pre`` × 10 ms."""
    robot = TwinRobot(plant, WheelPID(0.05, limit=plant.wheel_speed_limit))
    robot.reset()
    t, speeds, last = [], [], plant.wheel_angles()
    for n in range(pre + post):
        w = np.full(3, w_step if n >= pre else 0.0)
        if through_pid:
            robot.set_wheel_reference(w)
            robot.advance(0.01)
        else:
            plant.step(w)
        a = plant.wheel_angles()
        t.append((n + 0.5) * 0.01 - pre * 0.01)
        speeds.append((a - last) / 0.01)
        last = a
    return np.array(t), np.array(speeds)


def _time_to(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time [s] at which samples ``y`` reach ``level`` (linear between samples)."""
    k = int(np.argmax(y >= level))
    assert k > 0 and y[k] >= level
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def _ramped_lag_t63(ramp: float, tau: float, w_step: float) -> float:
    """When a lag ``tau`` [s] behind a set point ramped at ``ramp`` [rad/s²] to ``w_step`` [rad/s] reaches
    63.2 % of it [s] (closed form: ramp·(t − τ(1 − e^(−t/τ))) while ramping, then first order)."""
    t_ramp = w_step / ramp

    def y(t: float) -> float:
        if t <= t_ramp:
            return ramp * (t - tau * (1.0 - math.exp(-t / tau)))
        return w_step + (y(t_ramp) - w_step) * math.exp(-(t - t_ramp) / tau)

    level, lo, hi = (1.0 - math.exp(-1.0)) * w_step, 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if y(mid) < level else (lo, mid)
    return hi


@pytest.mark.parametrize("through_pid", [True, False], ids=["pid-loop", "motor"])
@pytest.mark.parametrize("plant", ["twin", "kinematic"])
def test_wheel_loop_step_reaches_K_within_tau(plant, through_pid):
    # paper §3.1.2: a 1000 rpm motor step; each wheel's loop settles at K × the step. The kinematic plant
    # answers as K/(τs + 1): 63.2 % at t = τ. On the twin the motor controller ramps the set point
    # (12000 rpm/s: 83 ms to 1000 rpm) into the wheel's lag τ: 63.2 % when that ramped lag gets there
    p = _robot_with_loops()
    w_step = float(kinematics.rpm_to_wheel_speed(1000.0, p.gear_ratio))
    sim = Twin(p, control_period=0.01) if plant == "twin" else KinematicPlant(p, control_period=0.01)
    t, w = _step(sim, through_pid, w_step)
    for i, (k, tau) in enumerate(LOOPS):
        k = 1.0 if k is None else k
        reached = float(np.mean(w[t > 0.7, i])) / w_step  # > 3.5 τ after the step for every wheel
        t63 = _time_to(t, w[:, i], (1.0 - math.exp(-1.0)) * k * w_step)
        if plant == "kinematic":  # exact first-order lag; the encoder mean is exact to 2nd order
            tau = p.motor_response_time if tau is None else tau
            assert reached == pytest.approx(k, rel=2e-3), i
            assert t63 == pytest.approx(tau, abs=1e-3), i
        else:  # the stiff servo behind the lag and the roller contacts add a few ms
            tau = p.motor_lag if tau is None else tau
            expected = _ramped_lag_t63(p.wheel_acceleration_limit, tau, w_step)
            assert reached == pytest.approx(k, rel=0.01), i
            assert expected - 0.001 <= t63 <= expected + 0.007, (i, t63, expected)


def test_com_offset_moves_the_robots_centre_of_mass_by_the_chassis_share():
    offset = np.array([0.03, -0.02])
    models = [
        load_spec(params=replace(ROBOTINO4, com_offset=c)).compile() for c in ((0.0, 0.0), tuple(offset))
    ]
    coms = []
    for m in models:
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        base = m.body("base").id
        assert m.body_subtreemass[base] == pytest.approx(ROBOTINO4.mass, rel=1e-12)
        coms.append(d.subtree_com[base].copy())
    # only the chassis (18.08 of 20.0 kg) moves; the wheels stay where they are
    expected = offset * ROBOTINO4.base_mass / ROBOTINO4.mass
    np.testing.assert_allclose(coms[1][:2] - coms[0][:2], expected, rtol=1e-9, atol=1e-12)
    assert coms[1][2] == pytest.approx(coms[0][2], abs=1e-12)


@pytest.mark.parametrize(
    "key, value, message",
    [
        (
            "robot.com_offset",
            [0.15, 0.0],
            r"robot\.com_offset\[0\] must be a number in \[-0\.1, 0\.1\] m, got 0\.15",
        ),
        ("robot.com_offset", [0.0], r"robot\.com_offset must be a list of 2 numbers"),
        (
            "robot.wheels",
            [{"loop_gain": 2.0}, {}, {}],
            r"robot\.wheels\[0\]\.loop_gain must be a number in \[0\.5, 1\.5\]",
        ),
        (
            "robot.wheels",
            [{}, {"response_time": 0.0}, {}],
            r"robot\.wheels\[1\]\.response_time must be a number in \[0\.001, 1\] s",
        ),
    ],
    ids=["com-range", "com-size", "gain-range", "tau-range"],
)
def test_bad_new_keys_are_one_line_errors_naming_key_and_range(key, value, message):
    with pytest.raises(ConfigError, match=message) as e:
        ExperimentConfig().with_overrides({key: value})
    assert "\n" not in str(e.value)


FITTED = {
    "wheel_gain1": 1.04,
    "response_time2": 0.07,
    "com_offset_x": 0.012,
    "com_offset_y": -0.008,
    "radius_scale3": 0.98,
}


def test_fitted_profile_carries_the_new_parameters_to_run_serve_and_mirror(tmp_path):
    from twin.commands.serve import robot_of_args
    from twin.experiments.mirror import make_twin

    params = F.with_values(ROBOTINO4, FITTED)
    path = write_profile(tmp_path / "robot.toml", profile_of(params, {"robot": {"floor_friction": 1.1}}))
    text = path.read_text()
    assert "loop_gain = 1.04" in text and "response_time = 0.07" in text and "com_offset" in text

    def check(p):
        assert {n: F.get_value(p, n) for n in FITTED} == pytest.approx(FITTED, rel=1e-12)
        assert F.get_value(p, "response_time1") == ROBOTINO4.motor_lag

    back, floor = robot_of(load_profile(path))
    check(back)
    assert floor == 1.1
    cfg = resolve_with_profile(path)  # twin run --profile and twin mirror --profile
    check(cfg.robot.params())
    served, _ = robot_of_args(
        Namespace(profile=str(path), floor_friction=None, roller_friction=None, wheel_radius_scale=1.0)
    )
    check(served)
    # the mirror's in-process twin is built with them: motor 2's lag, motor 1's gain, the chassis COM
    twin = make_twin(cfg).plant
    m = twin.model
    assert m.actuator("motor2").dynprm[0] == pytest.approx(0.07)
    assert m.actuator("motor1").gainprm[0] == pytest.approx(1.04 * ROBOTINO4.motor_kv)
    np.testing.assert_allclose(m.body("base").ipos[:2], [0.012, -0.008])


def _noisy(log, sigma: float, seed: int = 0):
    """``log`` with Gaussian noise of σ [m] on its odometry positions (and σ / 0.2 m on its heading)."""
    rng = np.random.default_rng(seed)
    scale = np.array([sigma, sigma, sigma / F.ROTATION_LENGTH])
    return replace(log, odometry=log.odometry + rng.standard_normal(log.odometry.shape) * scale)


CASES = {
    # step starts and stops (squares) show the wheel loops' gain and lag in every wheel
    "wheel_gain": (
        "squares",
        8.0,
        {"wheel_gain1": 1.06, "wheel_gain2": 0.95},
        ("wheel_gain1", "wheel_gain2", "wheel_gain3"),
    ),
    "response_time": (
        "squares",
        8.0,
        {"response_time1": 0.08, "response_time2": 0.035},
        ("response_time1", "response_time2", "response_time3"),
    ),
    # the COM offset loads the wheels unevenly, so each rolls on a slightly different sunken radius:
    # tracked truth shows it (rolling radii known here)
    "com_offset": (
        "lemniscate",
        10.0,
        {"com_offset_x": 0.03, "com_offset_y": -0.02},
        ("com_offset_x", "com_offset_y"),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fit_recovers_the_new_parameters_from_a_short_log(case):
    kind, duration, true, names = CASES[case]
    robot = F.with_values(ROBOTINO4, true)
    log = F.simulate_log(excitation(kind, duration), robot, name=kind)
    res = F.calibrate([log], ROBOTINO4, names)
    largest = max(abs(v - F.FITTABLE[n].nominal) for n, v in true.items())
    for e in res.estimates:
        want = true.get(e.name, F.FITTABLE[e.name].nominal)
        dev = abs(want - F.FITTABLE[e.name].nominal)
        # within 20 % of the deviation from nominal; an unperturbed one within 20 % of the case's largest
        assert abs(e.value - want) <= 0.2 * (dev or largest), (e.name, e.value, want)
        assert e.identifiable and math.isfinite(e.std), e
    assert res.after[0].position < 0.25 * res.before[0].position


def test_com_offset_from_odometry_alone_is_reported_as_not_identifiable():
    # without tracked truth a gentle drive hides the COM offset: the PID keeps every encoder on its
    # reference whatever the wheel loads, so the odometry moves by 0.2 mm RMS over 10 s for (3, -2) cm,
    # far below 1 mm of noise. The fit must say so instead of reporting a value with a small error bar.
    robot = F.with_values(ROBOTINO4, {"com_offset_x": 0.03, "com_offset_y": -0.02})
    log = F.simulate_log(excitation("lemniscate", 10.0), robot, truth=False)
    res = F.calibrate([_noisy(log, 0.001)], ROBOTINO4, ("com_offset_x", "com_offset_y"))
    for e in res.estimates:
        assert not e.identifiable, e
        assert math.isnan(e.std) or e.std > F.VAGUE * (e.hi - e.lo), e
    assert sum("not identifiable" in n for n in res.notes) == 2


def test_correlation_time_of_white_noise_an_ar1_series_and_a_drift():
    rng = np.random.default_rng(1)
    n = 20000
    assert F.correlation_time(rng.standard_normal(n)) == pytest.approx(1.0, abs=0.1)
    # AR(1) x_k = φ x_(k-1) + e_k: 1 + 2 Σ φ^k = (1 + φ) / (1 - φ) = 9 for φ = 0.8
    e = rng.standard_normal(n)
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = 0.8 * x[k - 1] + e[k]
    assert F.correlation_time(x) == pytest.approx(9.0, rel=0.15)
    # a steady offset is one error however many samples show it
    assert F.correlation_time(np.full(100, 0.003)) == pytest.approx(100.0, rel=0.02)


def test_wheel_gain_against_both_radii_on_step_drives_is_recovered_or_its_sigma_says_not():
    # in steady driving K_1 only scales what wheel 1 rolls (with radius_scale1) and what its odometry
    # counts (with odometry_radius1): only the transients tell K from the two radii. On 8 s of step
    # drives the fit does not settle within its 4 outer iterations; then its σ must cover the error.
    robot = F.with_values(ROBOTINO4, {"wheel_gain1": 1.05})
    log = F.simulate_log(excitation("squares", 8.0), robot)
    res = F.calibrate([log], ROBOTINO4, ("wheel_gain1", "radius_scale1", "odometry_radius1"))
    truth = {"wheel_gain1": 1.05, "radius_scale1": 1.0, "odometry_radius1": ROBOTINO4.odometry_wheel_radius}
    # the deviation a 5 % K error masquerades as in each: 0.05 in K and radius_scale1, 3 mm of odometry radius
    scale = {"wheel_gain1": 0.05, "radius_scale1": 0.05, "odometry_radius1": 0.05 * truth["odometry_radius1"]}
    for e in res.estimates:
        err = abs(e.value - truth[e.name])
        assert err <= 0.2 * scale[e.name] or err <= 2 * e.std, e


def test_fault_diagnosis_takes_a_calibrated_robots_own_wheel_loops():
    # a robot whose wheel loops differ (a profile from twin calibrate) is not a faulty robot: the
    # monitor's wheel model is each wheel's K/(τs + 1) (with the nominal model this run raised a false
    # encoder_noise alarm on wheel 2 within 0.6 s)
    from twin.experiments import build

    wheels = [{"loop_gain": 1.06}, {"response_time": 0.08}, {}]
    cfg = ExperimentConfig().with_overrides({"robot.wheels": wheels, "run.duration": 5.0})
    exp = build(cfg).run()
    assert exp.diagnosis is not None and exp.diagnosis.detections == []
