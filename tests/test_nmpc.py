"""The nonlinear MPC (RTI-SQP on OSQP, `twin.control.mpc.nonlinear`) on the controller contract: its model
and linearisation, every constraint family on the returned plan, the fallback, the paper's scenario
against the LPV-MPC on real MuJoCo, fault tolerance and MPC avoidance with it, and the converged
reference (CasADi + IPOPT, where installed)."""

import math

import numpy as np
import pytest

from twin.control import MPCConfig, make_mpc
from twin.control.mpc import Controller
from twin.control.mpc.problem import unwrap_reference
from twin.control.qp import arc_rollout, arc_step
from twin.errors import ConfigError
from twin.experiments import ExperimentConfig, run_experiment
from twin.kinematics import jacobian, rotation
from twin.planning import Lemniscate, horizon_window

NOISE_OFF = {"estimator.noise": 0.0}


def test_every_controller_implements_the_contract():
    for name in ("lpv", "nominal", "robust", "nmpc"):
        # (wheel rows present: the protocol check reads every property, wheel_limits too)
        assert isinstance(make_mpc(name, MPCConfig(wheel_speed_limit=math.inf)), Controller), name


def test_arc_step_is_the_integral_of_eq11_with_the_twist_held():
    # ṗ = R(θ) v, θ̇ = ω integrated by 20000 midpoint steps (error ~1e-10) against the closed form
    x0, u, ts = np.array([1.0, -0.5, 2.9]), np.array([0.4, -0.3, 0.9]), 0.5
    x = x0.copy()
    n = 20000
    h = ts / n
    for _ in range(n):
        x = x + h * rotation(x[2] + 0.5 * h * u[2]) @ u
    np.testing.assert_allclose(arc_step(x0, u, ts), x, atol=1e-9)
    # ω = 0 is a straight line (the series branch of sinc)
    np.testing.assert_allclose(arc_step(x0, [0.4, 0.0, 0.0], ts)[:2], x0[:2] + ts * 0.4 * np.array(
        [math.cos(2.9), math.sin(2.9)]), atol=1e-15)


@pytest.mark.parametrize(
    ("ts", "omega"),
    [
        (0.5, None),  # random twists
        # ω at rest: 0 and subnormal (sinc's series branch; at Ts = 0.05, (Ts/2) ω and (Ts ω)/2 round apart,
        # so linearise computes its point's numbers itself instead of reusing the rollout's)
        (0.05, (0.0, 5e-310, -3.3e-309, 0.3)),
    ],
)
def test_linearised_rows_are_the_exact_models_first_order_expansion(ts, omega):
    mpc = make_mpc("nmpc", MPCConfig(ts=ts, horizon=4))
    rng = np.random.default_rng(1)
    x0, u_bar = np.array([1.0, 0.5, 0.3]), rng.uniform(-0.4, 0.4, (4, 3))
    if omega is not None:
        u_bar[:, 2] = omega
        assert (0.5 * ts * u_bar[:, 2]).tobytes() != (0.5 * (ts * u_bar[:, 2])).tobytes()
    x_bar = mpc.problem.dynamics.linearise(x0, u_bar)
    qp = mpc.problem.qp.qp()
    rows = qp.layout.rows("dynamics")
    a = qp.A.toarray()[rows]
    ax, au = a[:, :12], a[:, 12:]
    # the point itself satisfies the rows exactly
    z = np.concatenate([x_bar[1:].ravel(), u_bar.ravel()])
    np.testing.assert_allclose(a @ z, qp.l[rows], atol=1e-14)
    # a perturbation δu: the rows' states match the exact model to second order (|δu|² ~ 1e-8)
    du = 1e-4 * rng.standard_normal((4, 3))
    lin = np.linalg.solve(ax, qp.l[rows] - au @ (u_bar + du).ravel())
    exact = arc_rollout(x0, u_bar + du, ts)[1:].ravel()
    err = np.abs(lin - exact).max()
    assert err < 1e-8 and err < 1e-3 * np.abs(exact - x_bar[1:].ravel()).max()


def _plant(x: np.ndarray, u: np.ndarray, ts: float) -> np.ndarray:
    return arc_step(x, u, ts)


def test_the_plan_respects_every_constraint_family():
    cfg = MPCConfig(horizon=10, wheel_speed_limit=0.3, half_plane_slots=2, x_min=(0.0, 0.0),
                    x_max=(5.0, 2.0))
    mpc = make_mpc("nmpc", cfg)
    j = jacobian()
    n = np.array([[0.0, 1.0]])  # keep y <= 1.3 (the lemniscate's top goes above it)
    mpc.set_half_planes(n, [1.3])
    ref = Lemniscate(period=25.0)  # fast: the input, rate and wheel limits bind
    x, u = np.array([2.4, 1.0, 0.6747]), np.zeros(3)
    tol = 1e-3  # OSQP's eps 1e-5 on rows of order 1, relative
    bound = {"wheel": 0, "rate": 0, "half": 0}
    for k in range(80):
        res = mpc.solve(x, horizon_window(ref, 0.5 * k, 0.5, 10), u)
        assert res.solved, res.status
        plan, pred = res.u_plan, res.predicted
        assert np.all(plan >= np.array(cfg.u_min) - 1e-12) and np.all(plan <= np.array(cfg.u_max) + 1e-12)
        du = np.diff(np.vstack([u, plan]), axis=0)
        assert np.all(du >= np.array(cfg.du_min) - tol) and np.all(du <= np.array(cfg.du_max) + tol)
        assert np.all(np.abs(plan @ j.T) <= 0.3 + tol)
        assert np.all(pred[1:, :2] >= np.array(cfg.x_min) - tol) and np.all(pred[1:, :2] <= 5.0 + tol)
        assert np.all(pred[1:, 1] <= 1.3 + tol)
        # the plan the QP constrained is the exact model's to the linearisation error: large only on the
        # first step, linearised about the reference's (infeasible) twists (measured 0.12 m, then <= 0.01)
        assert res.defect < (0.2 if k == 0 else 0.02)
        bound["wheel"] += np.abs(plan @ j.T).max() > 0.3 - tol
        bound["rate"] += np.abs(du).max() > 0.25 - tol
        bound["half"] += pred[1:, 1].max() > 1.3 - tol
        u = res.u
        x = _plant(x, u, 0.5)
    assert min(bound.values()) > 0, bound  # each family was active somewhere, so each was tested


def test_infeasible_falls_back_and_the_unsolved_plan_is_never_applied():
    cfg = MPCConfig(horizon=5, half_plane_slots=1)
    mpc = make_mpc("nmpc", cfg)
    ref = Lemniscate()
    x, u = np.array([2.4, 1.0, 0.6747]), np.zeros(3)
    for k in range(6):
        res = mpc.solve(x, horizon_window(ref, 0.5 * k, 0.5, 5), u)
        assert res.solved
        u, x = res.u, _plant(x, res.u, 0.5)
    plan = res.u_plan
    # a half-plane 1 m behind the robot's side it cannot reach within one step: infeasible
    mpc.set_half_planes([[1.0, 0.0]], [x[0] - 1.0])
    bad = mpc.solve(x, horizon_window(ref, 3.0, 0.5, 5), u)
    assert not bad.solved and bad.mode == "shifted"
    np.testing.assert_allclose(bad.u, np.clip(plan[1], u + cfg.du_min, u + cfg.du_max))
    # from the start outside the box: no plan to shift, a controlled stop within Δu
    mpc2 = make_mpc("nmpc", cfg)
    u0 = np.array([0.3, -0.2, 0.4])
    stop = mpc2.solve(np.array([-1.0, 1.0, 0.0]), horizon_window(ref, 0.0, 0.5, 5), u0)
    assert not stop.solved and stop.mode == "stopping" and math.isnan(stop.cost)
    np.testing.assert_allclose(stop.u, [0.05, 0.0, 0.15])


def test_nmpc_refuses_a_lag_model():
    with pytest.raises(ConfigError, match="actuator_tau"):
        make_mpc("nmpc", MPCConfig(actuator_tau=0.05))


def _config(kind: str, period: float | None) -> ExperimentConfig:
    over = NOISE_OFF | {"controller.kind": kind}
    if period is not None:
        over["reference.params"] = {"period": period}
    return ExperimentConfig().with_overrides(over)


def _mse(kind: str, period: float | None, run=None) -> dict:
    s = (run or run_experiment(_config(kind, period))).summary
    assert s["fallback"]["solved"] == s["mpc_steps"]
    return s["mse"]


@pytest.mark.slow
def test_nmpc_tracks_at_least_as_well_as_the_lpv_on_the_paper_scenario_and_better_when_faster(
    paper_noise_off,
):
    # the physical twin (MuJoCo), injected error off; measured: paper lemniscate LPV (2.6373e-5,
    # 1.6733e-5, 1.0584e-6) vs NMPC (2.6372e-5, 1.6728e-5, 1.0538e-6); half period (22.5 s), where the
    # input limits bind and the heading turns fast: LPV (0.0221, 0.0204, 0.0159) vs NMPC (0.0207,
    # 0.0183, 0.0116). The paper lemniscate's LPV run is the session's (conftest.py)
    asked, paper = paper_noise_off
    assert asked == _config("lpv", None)
    lpv, nmpc = _mse("lpv", None, paper), _mse("nmpc", None)
    for k in ("x", "y", "theta"):
        assert nmpc[k] <= lpv[k], k
    lpv, nmpc = _mse("lpv", 22.5), _mse("nmpc", 22.5)
    for k in ("x", "y", "theta"):
        assert nmpc[k] < 0.97 * lpv[k], k


@pytest.mark.slow
def test_locked_wheel_with_nmpc_stays_in_the_box_as_with_the_lpv():
    # the acceptance of tests/test_faults.py's locked-wheel run, with --controller nmpc
    from twin.experiments.campaign import Case, _mse_after, _Track, case_config
    from twin.experiments.loop import build

    def run(kind, onset):
        case = Case(kind, 2 if kind else None, None, onset, 0, "lemniscate", True, 45.0)
        cfg = case_config(case).with_overrides({"controller.kind": "nmpc"})
        exp = build(cfg)
        c = cfg.controller
        track = _Track(np.array(c.x_min), np.array(c.x_max))
        exp.add_observer(track)
        exp.run()
        return exp, {"mpc_t": track.t, "mpc_e2": track.e2, "outside": track.outside}

    _, base = run(None, 0.0)
    exp, tol = run("locked", 15.0)
    assert exp.stopped is None and tol["outside"] == 0.0
    assert [(d.kind, d.wheel) for d in exp.diagnosis.detections] == [("locked", 2)]
    assert exp.tolerance.reconfigured[0].action.startswith("J_2 u = 0")
    assert _mse_after(tol, 15.0) <= 3.0 * _mse_after(base, 15.0)


@pytest.mark.slow
def test_mpc_avoidance_with_nmpc_passes_the_box_without_stopping():
    box = (3.08, 0.49)
    w = {"name": "paper", "bounds": [0, 0, 5, 2], "start": [2.4, 1.0, 0.6747],
         "obstacles": [{"shape": "box", "center": list(box), "half_size": [0.1, 0.1], "height": 0.4}]}
    cfg = ExperimentConfig().with_overrides({"estimator.noise": 0.0, "run.seed": 0, "world": w,
                                             "avoidance.mode": "mpc", "controller.kind": "nmpc"})
    s = run_experiment(cfg).summary
    assert s["stops"] == 0 and s["avoidance"]["stopped_time"] == 0.0
    assert s["collisions"] == 0 and s["min_clearance"] >= 0.05
    assert s["fallback"]["solved"] == s["mpc_steps"]
    assert s["reached_goal"]


def test_rti_cost_is_within_5_percent_of_the_converged_ipopt_solution():
    pytest.importorskip("casadi")
    from twin.control.mpc.reference import IpoptMPC

    cfg = MPCConfig(horizon=10)
    rti, ref_mpc = make_mpc("nmpc", cfg), IpoptMPC(cfg)
    path = Lemniscate()
    x, u = np.array([2.4, 1.0, 0.6747]), np.zeros(3)
    q = np.array(cfg.q)
    rti_cost = ipopt_cost = 0.0
    for k in range(40):
        x_ref = horizon_window(path, 0.5 * k, 0.5, 10)
        a, b = rti.solve(x, x_ref, u), ref_mpc.solve(x, x_ref, u)
        assert a.solved and b.solved
        # the RTI's plan costed on the exact model (its own cost is the linearised prediction's)
        e = arc_rollout(x, a.u_plan, 0.5)[1:] - unwrap_reference(float(x[2]), x_ref)
        rti_cost += float((q * e**2).sum())
        ipopt_cost += b.cost
        u = a.u
        x = _plant(x, u, 0.5)
    # measured: 1.0001 × IPOPT's over the first 40 steps (the start-up transient dominates both sums)
    assert ipopt_cost * (1 - 1e-6) <= rti_cost <= 1.05 * ipopt_cost
