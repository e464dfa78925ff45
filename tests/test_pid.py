"""The wheel-speed PID (paper Fig. 3 low level) and the identification of the wheel loop (§3.1.2).

Physical checks: on the paper's identified motor the model-following PID is transparent (the closed loop *is*
K/(τs+1)); the integral removes the steady-state error of a weak motor; anti-windup at the wheel speed limit;
the wheel loop identified on the physical twin is first order with K ≈ 1, τ ≈ 0.05 s.
"""

import math

import numpy as np
import pytest

from twin.calibration.identification import first_order_step, fit_first_order, identify_motor
from twin.control.pid import PIDGains, WheelPID, check_rates
from twin.errors import ConfigError
from twin.params import ROBOTINO4 as P
from twin.robot.plants import KinematicPlant, TwinRobot

H = 0.05  # PID period [s]


def _step(robot, ref, seconds, sample=H):
    robot.set_wheel_reference(np.full(3, ref))
    out = []
    for _ in range(round(seconds / sample)):
        robot.advance(sample)
        out.append(robot.plant.wheel_speeds()[0])
    return np.array(out)


def test_transparent_on_the_identified_motor():
    # K = 1, τ = 0.05 s motors: the model-following error is zero, the loop is exactly K/(τs + 1)
    robot = TwinRobot(KinematicPlant(control_period=0.01), WheelPID(H))
    y = _step(robot, 3.0, 0.5, sample=0.01)
    t = 0.01 * np.arange(1, len(y) + 1)
    np.testing.assert_allclose(y, first_order_step(t, 3.0, 1.0, 0.05), atol=1e-9)
    np.testing.assert_allclose(robot.pid.integral, 0.0, atol=1e-12)


def test_integral_removes_the_steady_state_error_of_a_weak_motor():
    weak = KinematicPlant(control_period=H, motor_gain=0.8)  # 20 % short, e.g. load or a worn motor
    y = _step(TwinRobot(weak, WheelPID(H)), 3.0, 1.5)
    assert y[-1] == pytest.approx(3.0, rel=2e-3)
    # without PI action the same motor stays 20 % short: the test above can fail
    y0 = _step(
        TwinRobot(KinematicPlant(control_period=H, motor_gain=0.8), WheelPID(H, PIDGains(0, 0))), 3.0, 1.5
    )
    assert y0[-1] == pytest.approx(2.4, rel=1e-3)


def test_output_limit_and_anti_windup():
    lim = P.wheel_speed_limit
    pid = WheelPID(H, limit=lim)
    weak = 0.5  # the motor gives half of its set point: the error persists while the output is limited
    y = np.zeros(3)
    for _ in range(100):
        u = pid.update(np.full(3, 0.9 * lim), y)
        assert np.all(np.abs(u) <= lim)
        y = weak * u
    assert np.all(u == lim)
    held = pid.integral.copy()
    for _ in range(20):  # still limited: the integrator does not wind up further
        y = weak * pid.update(np.full(3, 0.9 * lim), y)
    np.testing.assert_array_equal(pid.integral, held)
    # a small reference afterwards: the output leaves the limit at once (no wound-up integral to unwind)
    u = pid.update(np.full(3, 0.1 * lim), y)
    assert np.all(u < 0.5 * lim)


def test_reset_and_bad_input():
    pid = WheelPID(H)
    pid.update(np.ones(3), np.zeros(3))
    pid.reset()
    np.testing.assert_array_equal(pid.integral, 0.0)
    with pytest.raises(ConfigError, match="measured wheel speeds"):
        pid.update(np.ones(3), [0.0, math.nan, 0.0])
    with pytest.raises(ConfigError, match="pid_period"):
        WheelPID(0.0)
    with pytest.raises(ConfigError, match=r"pid\.ki"):
        PIDGains(ki=-1.0)


def test_rate_hierarchy():
    assert check_rates(0.5, 0.05) == (10, 25)
    with pytest.raises(ConfigError, match=r"^ts = 0.52 s must be an integer multiple .* pid_period = 0.05 s"):
        check_rates(0.52, 0.05)
    with pytest.raises(ConfigError, match=r"^pid_period = 0.051 s .* physics timestep = 0.002 s"):
        check_rates(0.51, 0.051)


def test_fit_recovers_known_first_order():
    t = np.arange(0, 1.0, 0.01)
    rng = np.random.default_rng(1)
    y = first_order_step(t, 1000.0, 0.97, 0.062, t0=0.1) + rng.normal(0, 5.0, t.size)
    fit = fit_first_order(t, y, 1000.0, t0=0.1)
    assert fit.gain == pytest.approx(0.97, abs=0.005)
    assert fit.tau == pytest.approx(0.062, abs=0.002)


@pytest.fixture(scope="module")
def identified():
    return identify_motor(plant="twin", loop="pid")


def test_wheel_loop_identified_on_the_twin(identified):
    # paper §3.1.2: 1000 rpm step, 10 ms samples, K = 1, τ = 0.05 s
    r = identified
    assert len(r.t) == 111 and r.step_rpm == 1000.0
    assert 0.95 <= r.gain <= 1.05
    assert 0.04 <= r.tau <= 0.06
    for f in r.fits:
        assert 0.95 <= f.gain <= 1.05 and 0.04 <= f.tau <= 0.06
        # first order describes it to 6 % of the step: the controller ramps a 1000 rpm step over 83 ms
        # (12000 rpm/s) into a 5 ms lag, a ramp that an exponential fits to 5.4 % (5 % before the ramp)
        assert f.rms < 0.06
    # the robot spun in place: the fitted curve ends at the set point
    assert r.measured[-10:].mean() == pytest.approx(1000.0, rel=0.02)
