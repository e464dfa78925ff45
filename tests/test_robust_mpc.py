"""The robust MPC (paper §4) on real OSQP: the tightening margins, equivalence to the LPV-MPC at zero
bounds, and the point of it: the true state stays in the position box despite bounded errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from twin.control import LPVMPC, MPCConfig, RobustMPC, make_mpc, tightening_margins
from twin.errors import ConfigError
from twin.estimation.injected import PAPER_ERROR_BOUND
from twin.experiments import ExperimentConfig, build, run_experiment
from twin.experiments.loop import make_controller
from twin.kinematics import rotation
from twin.planning import Lemniscate, Line, horizon_window

PAPER_X0 = np.array([2.4, 1.0, 0.6747])
E0 = np.array(PAPER_ERROR_BOUND)  # the paper's injected error: 0.05 m, 0.05 m, 2°
W = np.array([0.01, 0.01, math.radians(0.5)])  # model error per MPC step [m, m, rad]


# -- the margins -------------------------------------------------------------------------------------------


def test_margins_equal_the_interval_hull_formula() -> None:
    cfg = MPCConfig(
        ts=0.4,
        horizon=4,
        u_min=(-0.5, -0.2, -0.5),
        u_max=(0.3, 0.4, 0.5),
        e0_bound=(0.03, 0.02, 0.01),
        w_bound=(0.004, 0.002, 0.003),
    )
    v_max = math.hypot(0.5, 0.4)  # the largest |vx| and |vy| the box allows
    expected = []
    for i in range(1, 5):
        heading = sum(0.4 * v_max * (0.01 + j * 0.003) for j in range(i))  # |θ error| of step j, times Ts v
        expected.append([0.03 + i * 0.004 + heading, 0.02 + i * 0.002 + heading])
    mpc = RobustMPC(cfg)
    np.testing.assert_allclose(mpc.margins, expected, rtol=1e-12)
    # The paper's settings (Ts 0.5 s, |v| ≤ 0.5 per axis, error 5 cm and 2°, w = 0): golden values.
    paper = RobustMPC(MPCConfig()).margins
    np.testing.assert_allclose(paper[:, 0], paper[:, 1])
    step = 0.5 * math.sqrt(0.5) * math.radians(2.0)  # 12.3 mm of position error per step from 2° of heading
    np.testing.assert_allclose(paper[:, 0], 0.05 + step * np.arange(1, 6), rtol=1e-12)
    assert paper[0, 0] == pytest.approx(0.06234, abs=1e-5) and paper[4, 0] == pytest.approx(0.11171, abs=1e-5)
    # General zonotopes: the interval hull is the absolute row sums (θ rows 0: no heading term).
    g0 = np.array([[0.02, 0.01], [-0.01, 0.03], [0.0, 0.0]])
    gw = np.array([[0.004, -0.002, 0.0], [0.001, 0.0, -0.003], [0.0, 0.0, 0.0]])
    m = tightening_margins(3, 0.5, g0, gw, 0.7)
    np.testing.assert_allclose(m, [[0.03 + i * 0.006, 0.04 + i * 0.004] for i in (1, 2, 3)], rtol=1e-12)
    robust = RobustMPC(MPCConfig(horizon=3), e0_generators=g0, w_generators=gw)
    np.testing.assert_allclose(robust.margins, m)


def test_the_qp_gets_the_tightened_box_and_nothing_else_changes() -> None:
    cfg = MPCConfig(w_bound=tuple(W))
    robust, lpv = RobustMPC(cfg), LPVMPC(cfg)
    x0, u_prev = np.array([1.0, 0.4, 0.3]), np.array([0.1, -0.2, 0.05])
    ref, theta = np.tile(x0, (cfg.horizon, 1)), np.full(cfg.horizon, 0.3)
    for mpc in (robust, lpv):
        mpc.problem.load(x0, ref, u_prev, theta, None, None)
    qp_r, qp_l = robust.problem.qp.qp(), lpv.problem.qp.qp()
    lo, hi, lo_l, hi_l = qp_r.l, qp_r.u, qp_l.l, qp_l.u
    rows = robust.layout.rows("position_box")
    low, high = robust.tightened_bounds
    np.testing.assert_allclose(lo[rows], low.reshape(-1), rtol=1e-15)
    np.testing.assert_allclose(hi[rows], high.reshape(-1), rtol=1e-15)
    np.testing.assert_allclose(low, np.array(cfg.x_min) + robust.margins)
    assert np.all(np.diff(robust.margins, axis=0) > 0)  # the tube widens along the horizon
    others = np.ones(robust.layout.m, dtype=bool)
    others[rows] = False
    np.testing.assert_array_equal(lo[others], lo_l[others])
    np.testing.assert_array_equal(hi[others], hi_l[others])
    np.testing.assert_array_equal(qp_r.P.toarray(), qp_l.P.toarray())
    np.testing.assert_array_equal(qp_r.A.toarray(), qp_l.A.toarray())


def test_margins_bound_the_true_prediction_error() -> None:
    """Every vertex of the error zonotopes (z = ±1), propagated through Eq. 11 with the true heading: the
    true state stays within m_i of the prediction; without heading error the worst vertex reaches m_i."""
    ts, hp = 0.5, 4
    rng = np.random.default_rng(5)
    z = np.array(list(itertools.product((-1.0, 1.0), repeat=3 * (hp + 1)))).reshape(-1, hp + 1, 3)
    for e0, w in ((E0, W), (np.array([0.05, 0.03, 0.0]), np.array([0.01, 0.02, 0.0]))):
        margins = RobustMPC(MPCConfig(horizon=hp, e0_bound=tuple(e0), w_bound=tuple(w))).margins
        worst = np.zeros((hp, 2))
        for _ in range(10):
            u = rng.uniform(-0.5, 0.5, (hp, 3))
            u[:, :2] = np.sign(u[:, :2]) * 0.5  # full speed: the heading term's worst case
            pred = np.array([1.0, 1.0, rng.uniform(-math.pi, math.pi)])
            true = pred - z[:, 0] * e0  # x̂ = x̃ + e, for every vertex at once
            for i in range(hp):
                pred = pred + ts * rotation(pred[2]) @ u[i]
                c, s = np.cos(true[:, 2]), np.sin(true[:, 2])
                step = np.column_stack(
                    [c * u[i, 0] - s * u[i, 1], s * u[i, 0] + c * u[i, 1], np.full(len(z), u[i, 2])]
                )
                true = true + ts * step + z[:, i + 1] * w
                worst[i] = np.maximum(worst[i], np.abs(true - pred)[:, :2].max(axis=0))
        assert np.all(worst <= margins + 1e-12), (worst, margins)
        if e0[2] == 0.0:
            np.testing.assert_allclose(worst, margins, rtol=1e-9)  # the hull's corner is reached
        else:
            assert np.all(worst > 0.8 * margins), worst / margins  # the heading term is not loose


# -- behaviour ---------------------------------------------------------------------------------------------


def _euler_loop(mpc, ref, x0, steps, w_bound, e_bound, seed):
    """Closed loop on the plant x += Ts R(θ) u + w (Eq. 11 with the §4 error), estimate x + e; w and e
    uniform in their bounds, seeded. Returns the true states (steps+1, 3), the commands and the modes."""
    cfg = mpc.config
    rng = np.random.default_rng(seed)
    x, u = np.array(x0, dtype=float), np.zeros(3)
    xs, us, modes = [x.copy()], [], []
    for k in range(steps):
        est = x + rng.uniform(-1.0, 1.0, 3) * e_bound
        res = mpc.solve(est, horizon_window(ref, k * cfg.ts, cfg.ts, cfg.horizon), u)
        u = res.u
        x = x + cfg.ts * rotation(x[2]) @ u + rng.uniform(-1.0, 1.0, 3) * w_bound
        xs.append(x.copy())
        us.append(u)
        modes.append(res.mode)
    return np.array(xs), np.array(us), modes


def test_zero_bounds_give_the_lpv_mpc() -> None:
    cfg = MPCConfig(e0_bound=(0.0, 0.0, 0.0), w_bound=(0.0, 0.0, 0.0))
    assert np.all(RobustMPC(cfg).margins == 0.0)
    edge = Line(start=(0.5, 0.02), end=(4.5, 0.02), speed=0.3)  # presses on y_min: constraints active
    for ref, x0 in ((Lemniscate(), PAPER_X0), (edge, [0.5, 0.3, 0.0])):
        a = _euler_loop(LPVMPC(cfg), ref, x0, 25, W, E0, seed=3)
        b = _euler_loop(make_mpc("robust", cfg), ref, x0, 25, W, E0, seed=3)
        np.testing.assert_allclose(b[1], a[1], atol=1e-9)
        np.testing.assert_allclose(b[0], a[0], atol=1e-9)


EDGES = {
    # name: (reference, start, axis, bound side): lines 2 cm inside a wall of the 5 m × 2 m box
    "y_min": (Line(start=(0.5, 0.02), end=(4.5, 0.02), speed=0.3), [0.5, 0.3, 0.0], 1, "min"),
    "x_max": (Line(start=(4.98, 0.3), end=(4.98, 1.7), speed=0.1), [4.7, 0.3, 1.2], 0, "max"),
}


@pytest.mark.parametrize("edge", list(EDGES))
def test_robust_mpc_keeps_the_true_state_in_the_box(edge: str) -> None:
    """Paper-size estimation error and a bounded model error w: the LPV-MPC, which keeps only its
    *prediction* inside the box, lets the true state out by centimetres; the robust MPC never does."""
    ref, x0, axis, side = EDGES[edge]
    cfg = MPCConfig(w_bound=tuple(W), e0_bound=tuple(E0))
    bound = (cfg.x_min if side == "min" else cfg.x_max)[axis]
    sign = 1.0 if side == "min" else -1.0  # > 0 inside

    def inside(xs: np.ndarray) -> np.ndarray:
        return sign * (xs[:, axis] - bound)

    lpv_worst, robust_worst, solved = [], [], 0
    for seed in range(4):
        a, _, _ = _euler_loop(LPVMPC(cfg), ref, x0, 30, W, E0, seed)
        mpc = RobustMPC(cfg)
        b, us, modes = _euler_loop(mpc, ref, x0, 30, W, E0, seed)
        lpv_worst.append(inside(a).min())
        robust_worst.append(inside(b).min())
        solved += modes.count("solved")
        assert np.all(np.abs(us) <= 0.5 + 1e-12)
        # It does hug the tightened wall, not run away from it: the late error is about the margin.
        assert np.median(inside(b)[15:]) < mpc.margins[0, axis] + 0.05
    assert min(lpv_worst) < -0.02, lpv_worst  # the nominal constraint is violated by > 2 cm
    assert min(robust_worst) >= 0.0, robust_worst
    assert solved >= 0.85 * 4 * 30  # infeasible steps (fresh errors) are rare; the fallback covers them


def test_run_robust_on_the_kinematic_plant() -> None:
    """`twin run --controller robust` end to end (kinematic plant with the motor lag, the paper's injected
    error): the true path, at every PID period, stays in the box where the LPV-MPC's leaves it."""
    common = {
        "robot.plant": "kinematic",
        "reference.kind": "line",
        "reference.params": {"start": [0.5, 0.02], "end": [4.5, 0.02], "speed": 0.3},
        "reference.x0": [0.5, 0.3, 0.0],
        "run.duration": 15.0,
        "controller.w_bound": [0.02, 0.02, 0.0],  # covers the 0.05 s motor lag: β |Δu| ≤ 0.05 s × 0.35 m/s
    }
    base = ExperimentConfig().with_overrides(common)
    lpv = run_experiment(base)
    robust = run_experiment(base.with_overrides({"controller.kind": "robust"}))
    assert robust.summary["controller"] == "robust" and robust.stopped is None
    assert np.nanmin(lpv.log["y_true"]) < -0.01
    y = robust.log["y_true"]
    assert np.all(y >= 0.0) and np.all(robust.log["x_true"] <= 5.0)
    assert np.nanmax(y[len(y) // 2 :]) < 0.3  # it followed the edge


# -- configuration -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"w_bound": (0.0, math.nan, 0.0)}, r"^controller.w_bound\[1\] must be a number in \[0, 10\]"),
        ({"w_bound": (0.0, 0.0, -0.01)}, r"^controller.w_bound\[2\] must be a number in \[0, 10\]"),
        ({"e0_bound": (-0.05, 0.05, 0.0)}, r"^controller.e0_bound\[0\] must be a number in \[0, 10\]"),
        ({"e0_bound": (0.05, 0.05)}, r"^controller.e0_bound must be a list of 3 numbers"),
        ({"w_bound": "big"}, r"^controller.w_bound must be a list of 3 numbers"),
    ],
)
def test_bad_bounds_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        MPCConfig(**kwargs)


def test_tightening_that_empties_the_box_is_an_error() -> None:
    wide = MPCConfig(e0_bound=(0.05, 1.0, 0.0))  # 2 × 1 m ≥ the 2 m y range already at step 1
    LPVMPC(wide)  # the other variants ignore the robust bounds
    with pytest.raises(ConfigError, match=r"e0_bound / w_bound .* margin 1 m on y at step 1 empties"):
        make_mpc("robust", wide)
    # w accumulates: 0.2 m per step on x fills 5 m at step 13 (0.05 + 12 × 0.2 = 2.45 < 2.5 ≤ 2.65)
    long = MPCConfig(horizon=20, e0_bound=(0.05, 0.0, 0.0), w_bound=(0.2, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"on x at step 13 empties the position box \[0.0, 5.0\]"):
        RobustMPC(long)
    with pytest.raises(ConfigError, match=r"w_generators must be a 3 × m matrix"):
        RobustMPC(MPCConfig(), w_generators=np.zeros((2, 2)))
    with pytest.raises(ConfigError, match=r"e0_generators must be finite"):
        RobustMPC(MPCConfig(), e0_generators=[[math.inf], [0.0], [0.0]])
    with pytest.raises(ConfigError, match=r"^controller.w_bound\[1\] must be a number in \[0, 10\]"):
        ExperimentConfig().with_overrides({"controller.w_bound": [0.0, -0.1, 0.0]})
    # From a run: 40 × the paper's error (2 m) cannot fit the 2 m y range.
    with pytest.raises(ConfigError, match=r"e0_bound / w_bound"):
        build(
            ExperimentConfig().with_overrides(
                {
                    "controller.kind": "robust",
                    "robot.plant": "kinematic",
                    "estimator.noise": 40.0,
                    "run.duration": 1.0,
                }
            )
        )


def test_config_round_trip_keeps_the_bounds() -> None:
    cfg = MPCConfig(w_bound=(0.01, 0.02, 0.003), e0_bound=(0.0, 0.1, 0.0))
    assert MPCConfig.from_dict(cfg.to_dict()) == cfg
    assert MPCConfig().e0_bound == PAPER_ERROR_BOUND
    # the robust MPC's estimation-error bound defaults to the injected error's
    half = ExperimentConfig().with_overrides({"estimator.noise": 0.5, "controller.kind": "robust"})
    assert make_controller(half).config.e0_bound == pytest.approx(tuple(0.5 * E0))
