"""The drive's energy model (`twin.energy`): electrical power from the twin's torques and speeds, its sum
in summary.json (``energy_j``), and what the input weight R does to it on the physical twin."""

import numpy as np
import pytest

from twin.energy import electrical_power
from twin.experiments import ExperimentConfig, build, run_experiment
from twin.experiments.record import RunRecorder
from twin.params import MOTOR_ELECTRICS, ROBOTINO4

KT, RES, GEAR = MOTOR_ELECTRICS.torque_constant, MOTOR_ELECTRICS.resistance, ROBOTINO4.gear_ratio


def test_power_by_hand():
    # k_t = 24 V / 314.16 rad/s = 0.07639 N m/A; wheel 10 rad/s -> shaft 320 rad/s
    assert KT == pytest.approx(0.0763944, rel=1e-6)
    p = electrical_power([0.1, -0.05, 0.0], [10.0, 10.0, 0.0])
    mech = 0.1 * 320.0  # the braking motor's -16 W is not recovered
    copper = RES * ((0.1 / KT) ** 2 + (0.05 / KT) ** 2)
    assert p == pytest.approx(mech + copper, rel=1e-12)
    assert electrical_power(np.zeros(3), [5.0, -3.0, 1.0]) == 0.0


class _Collect:
    reads = frozenset({"motor_effort", "wheel_measured"})

    def __init__(self):
        self.tau, self.w = [], []

    def on_sample(self, s):
        self.tau.append(s.readings.motor_effort)
        self.w.append(s.readings.wheel_measured)

    def on_step(self, record):
        pass

    def on_finish(self, experiment):
        pass


def test_energy_is_the_integral_of_the_modelled_power_on_a_constant_speed_drive():
    # a straight line at 0.2 m/s on the physical twin: after the start the wheels turn at constant speed
    # against rolling resistance; the energy in the summary is Σ (τ ω + R (τ / k_t)²) Δt over the samples,
    # computed here by hand from the torques and speeds the robot reported
    cfg = ExperimentConfig().with_overrides({"estimator.noise": 0.0, "reference.kind": "line",
                                             "run.duration": 10.0})
    exp = build(cfg)
    seen = _Collect()
    exp.add_observer(seen)
    rec = RunRecorder(exp)
    exp.run()
    summary = rec.close().summary
    tau = np.array(seen.tau)
    omega = GEAR * np.array(seen.w)
    power = np.maximum(tau * omega, 0.0).sum(axis=1) + RES * ((tau / KT) ** 2).sum(axis=1)
    assert summary["energy_j"] == pytest.approx(power.sum() * exp.pid_period, rel=1e-9)
    # cruise (t > 3 s): the drive's power is steady, so energy grows linearly with time
    cruise = power[int(3.0 / exp.pid_period) :]
    assert cruise.mean() > 0.0 and cruise.std() < 0.5 * cruise.mean()


def test_raising_r_lowers_the_energy_per_lap():
    # one lap of the paper's lemniscate (45 s), injected error off; measured 47.2 J (R = 0, the paper),
    # 45.8 J (R = 0.5 I), 41.8 J (R = 2 I), while the MSE grows (2.6e-5 -> 9.5e-3 on x); not monotonic
    # at small R (0.3 I: 47.1 J, benchmarks/bench_energy.py), hence these steps
    e = []
    for r in ((0.0, 0.0, 0.0), (0.5, 0.5, 0.5), (2.0, 2.0, 2.0)):
        s = run_experiment(ExperimentConfig().with_overrides({"estimator.noise": 0.0, "controller.r": r}))
        e.append(s.summary["energy_j"])
    assert e[0] > e[1] > e[2] > 0.0


def test_served_battery_drains_by_the_energy_model():
    """Over a constant drive the served battery's charge falls by (modelled drive energy + idle draw) /
    capacity (twin.params.BatteryParams), within 1 %; the old |τω|/0.7 drain would differ by far more."""
    from twin.hardware.server import TwinServer
    from twin.params import BATTERY

    srv = TwinServer("127.0.0.1", 0, camera=False).start()
    try:
        srv.pause(True)
        srv.set_twist(np.array([0.3, 0.0, 0.4]))
        srv.step(25)  # spin up
        c0 = srv.battery.charge
        n, energy, dt = 200, 0.0, srv.dt
        for _ in range(n):
            srv.set_twist(np.array([0.3, 0.0, 0.4]))  # keep the watchdog quiet
            srv.step(1)
            energy += electrical_power(srv.twin.motor_torques(), srv.twin.wheel_speeds()) * dt
        drop = c0 - srv.battery.charge
    finally:
        srv.stop()
    idle = BATTERY.idle_power * n * dt
    assert energy > 0.05 * idle  # the drive's share is large enough for 1 % to tell the models apart
    assert drop == pytest.approx((energy + idle) / BATTERY.capacity_j, rel=0.01)
    # the drive's part alone: what the drain adds over the idle draw is the modelled energy
    assert (drop * BATTERY.capacity_j - idle) == pytest.approx(energy, rel=1e-6)
