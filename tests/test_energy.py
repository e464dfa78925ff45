"""The drive's energy model (`twin.energy`): electrical power from the twin's torques and speeds, its sum
in summary.json (``energy_j``), and what the input weight R does to it on the physical twin."""

import itertools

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


def test_raising_r_lowers_the_energy_per_lap(paper_noise_off):
    # one lap of the paper's lemniscate (45 s), injected error off; measured 47.2 J (R = 0, the paper),
    # 45.8 J (R = 0.5 I), 41.8 J (R = 2 I), while the MSE grows (2.6e-5 -> 9.5e-3 on x); not monotonic
    # at small R (0.3 I: 47.1 J, benchmarks/bench_energy.py), hence these steps. R = 0 is the session's
    # run of the paper's scenario (conftest.py)
    asked, paper = paper_noise_off
    e = []
    for r in ((0.0, 0.0, 0.0), (0.5, 0.5, 0.5), (2.0, 2.0, 2.0)):
        cfg = ExperimentConfig().with_overrides({"estimator.noise": 0.0, "controller.r": r})
        s = paper if cfg == asked else run_experiment(cfg)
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


def test_r_schedule_forms_and_bad_input():
    from twin.energy import RSchedule
    from twin.errors import ConfigError

    lin = RSchedule.parse("linear:0.5,4")  # 0.5 when full, 4 when empty, linear between
    assert lin(1.0) == 0.5 and lin(0.0) == 4.0 and lin(0.5) == pytest.approx(2.25, abs=1e-15)
    pts = RSchedule.parse("points:0.2:3,0.6:1,0.9:0")
    assert pts(0.0) == 3.0 and pts(0.4) == pytest.approx(2.0, abs=1e-15) and pts(0.95) == 0.0
    for bad in ("linear:1", "linear:a,b", "points:0.5:1,0.5:2", "points:0.6:1,0.2:2", "points:1.5:1",
                "points:0.5:-1", "table:0:1", "linear:nan,1"):
        with pytest.raises(ConfigError, match=r"controller\.r_schedule must be .* got") as e:
            ExperimentConfig().with_overrides({"controller.r_schedule": bad})
        assert "\n" not in str(e.value)


def _line(**over):
    base = {"estimator.noise": 0.0, "reference.kind": "line", "run.duration": 6.0}
    return ExperimentConfig().with_overrides({**base, **over})


def test_r_follows_the_schedule_as_the_charge_crosses_its_points():
    from twin.energy import RSchedule, drain
    from twin.params import BATTERY

    # R = 0 above SOC 0.50001, rising linearly to 2 I at 0.5; the run starts 0.9 J of charge above the top
    # point and draws a few J, so it crosses it (a 6 s line draws ~4 J, measured)
    top = 0.50001
    soc0 = top + 0.9 / BATTERY.capacity_j
    sched = "points:0.5:2,0.50001:0"
    cfg = _line(**{"controller.r_schedule": sched, "robot.battery_soc": soc0})
    exp = build(cfg)
    rec = RunRecorder(exp)
    exp.run()
    s = rec.close().summary
    ch = exp.battery.changes
    assert ch[0] == (0.0, soc0, 0.0)  # full enough: R = 0 at the start
    assert len(ch) > 2 and all(soc < top for _, soc, _ in ch[1:])  # R moved only once below the point
    assert all(b[2] > a[2] for a, b in itertools.pairwise(ch))  # and rose as the charge fell
    assert s["soc_end"] == pytest.approx(drain(soc0, s["energy_j"]), abs=1e-15)
    assert s["r_end"] == pytest.approx(RSchedule.parse(sched)(exp.battery.soc), abs=1e-12) and s["r_end"] > 0
    # the MPC's cost carries the scheduled R (P's input diagonal is 2 R)
    p = exp.mpc.problem.cost.P.diagonal()[exp.mpc.layout.inputs]
    assert np.all(p == 2.0 * s["r_end"])


def test_no_schedule_is_bit_identical_and_a_flat_zero_schedule_changes_nothing():
    a = run_experiment(_line()).summary
    b = run_experiment(_line(**{"controller.r_schedule": "linear:0,0"})).summary
    assert a["soc_end"] == pytest.approx(1.0 - a["energy_j"] / 449280.0, abs=1e-15)  # 5.2 Ah x 24 V
    assert a["energy_j"] == b["energy_j"] and a["mse"] == b["mse"]


@pytest.mark.slow
def test_a_schedule_raising_r_as_the_battery_drains_saves_energy():
    # one lap at half charge: 'linear:0,4' gives R = 2 I there; R = 0 (the paper) from the same start
    base = {"estimator.noise": 0.0, "robot.battery_soc": 0.5}
    e0 = run_experiment(ExperimentConfig().with_overrides(base)).summary
    sched = {**base, "controller.r_schedule": "linear:0,4"}
    e1 = run_experiment(ExperimentConfig().with_overrides(sched)).summary
    assert e1["energy_j"] < 0.95 * e0["energy_j"] and e1["soc_end"] > e0["soc_end"]


def test_r_schedule_round_trips_through_toml():
    import tomllib

    cfg = ExperimentConfig().with_overrides({"controller.r_schedule": "points:0.2:3,0.9:0",
                                             "robot.battery_soc": 0.4})
    assert ExperimentConfig.from_dict(tomllib.loads(cfg.to_toml())) == cfg


@pytest.mark.parametrize("kind", ["lpv", "nominal", "robust", "nmpc"])
def test_set_input_weight_equals_building_with_that_r(kind):
    from dataclasses import replace

    from twin.control.mpc import MPCConfig, make_mpc
    from twin.errors import ConfigError

    cfg = MPCConfig(horizon=10)
    x0, ref, u = np.zeros(3), np.tile([0.3, 0.2, 0.3], (10, 1)), np.zeros(3)
    changed = make_mpc(kind, cfg)
    changed.solve(x0, ref, u)  # set up and solved once with R = 0, then R changes in place
    changed.reset()
    changed.set_input_weight(2.0)
    built = make_mpc(kind, replace(cfg, r=(2.0, 2.0, 2.0)))
    a, b = changed.solve(x0, ref, u), built.solve(x0, ref, u)
    zero = make_mpc(kind, cfg).solve(x0, ref, u)
    assert a.solved and np.allclose(a.u_plan, b.u_plan, atol=1e-4)
    assert a.cost == pytest.approx(b.cost, rel=1e-5)  # OSQP eps; the warm starts differ
    assert np.abs(a.u_plan - zero.u_plan).max() > 0.05  # R = 2 I plans visibly slower than R = 0
    for bad in (-1.0, float("nan"), (1.0, 2.0), "x"):
        with pytest.raises(ConfigError, match="input weight R must be"):
            changed.set_input_weight(bad)
