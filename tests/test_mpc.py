"""The MPC family on real OSQP: the QP itself, closed loops on the kinematic plant, constraints, fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from twin.control import (
    CONTROLLERS,
    LPVMPC,
    MPCConfig,
    MPCProblem,
    MPCResult,
    NominalMPC,
    build_qp,
    make_mpc,
    rollout,
    unwrap_reference,
)
from twin.control.mpc.core import _Solver
from twin.errors import ConfigError
from twin.kinematics import rotation, wrap_angle
from twin.planning import Circle, Lemniscate, Line, Reference, horizon_window

PAPER_X0 = np.array([2.4, 1.0, 0.6747])


def plant_step(x: np.ndarray, u: np.ndarray, ts: float, substeps: int = 20) -> np.ndarray:
    """The pure kinematic plant ẋ = R(θ) u under a twist held for ``ts`` [s], finely integrated."""
    dt = ts / substeps
    for _ in range(substeps):
        x = x + dt * rotation(x[2] + 0.5 * dt * u[2]) @ u
    return x


@dataclass
class Run:
    truth: np.ndarray  # (N+1, 3) plant states at the MPC instants
    ref: np.ndarray  # (N, 3) reference at the MPC instants
    u: np.ndarray  # (N, 3) applied commands
    results: list[MPCResult]

    def mse(self, skip: float = 0.1) -> np.ndarray:
        e = self.truth[:-1] - self.ref
        e[:, 2] = wrap_angle(e[:, 2])
        return (e[int(skip * len(e)) :] ** 2).mean(axis=0)


def closed_loop(
    mpc: NominalMPC | LPVMPC,
    ref: Reference,
    x0: np.ndarray,
    steps: int,
    noise: np.ndarray | None = None,
    seed: int = 0,
    lag: float = 0.0,
    euler: bool = False,
) -> Run:
    """MPC on the kinematic plant; ``noise`` (3,) σ of a Gaussian estimation error; ``lag`` [s] motor τ;
    ``euler``: the plant is Eq. 11 itself, x += Ts R(θ) u, instead of the finely integrated kinematics."""
    cfg = mpc.config
    rng = np.random.default_rng(seed)
    x = np.array(x0, dtype=float)
    u = np.zeros(3)
    v = np.zeros(3)
    truth, refs, us, results = [x.copy()], [], [], []
    for k in range(steps):
        t = k * cfg.ts
        est = x if noise is None else x + noise * rng.standard_normal(3)
        res = mpc.solve(est, horizon_window(ref, t, cfg.ts, cfg.horizon), u)
        u = res.u
        if lag > 0.0:
            dt = 0.002
            for _ in range(round(cfg.ts / dt)):
                v = v + dt / lag * (u - v)
                x = x + dt * rotation(x[2]) @ v
        elif euler:
            x = x + cfg.ts * rotation(x[2]) @ u
        else:
            x = plant_step(x, u, cfg.ts)
        truth.append(x.copy())
        refs.append(ref.sample(t)[0])
        us.append(u)
        results.append(res)
    return Run(np.array(truth), np.array(refs), np.array(us), results)


# -- the QP itself -----------------------------------------------------------------------------------------


def _random_inputs(
    rng: np.random.Generator, hp: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    x0 = np.array([2.0, 1.0, 0.4]) + rng.normal(0, 0.1, 3)
    x_ref = np.array([2.2, 1.1, 0.5]) + rng.normal(0, 0.1, (hp, 3))
    u_prev = rng.uniform(-0.2, 0.2, 3)
    theta = rng.uniform(-math.pi, math.pi, hp)
    return x0, x_ref, u_prev, theta


@pytest.mark.parametrize("hp", [1, 5, 20])
def test_qp_sizes_and_constraint_rows(hp: int) -> None:
    cfg = MPCConfig(horizon=hp)
    x0, x_ref, u_prev, theta = _random_inputs(np.random.default_rng(hp), hp)
    qp = build_qp(cfg, x0, x_ref, u_prev, theta)
    lay = qp.layout
    assert (lay.n, lay.m) == (6 * hp, 11 * hp)
    assert qp.P.shape == (6 * hp, 6 * hp) and qp.A.shape == (11 * hp, 6 * hp)
    assert qp.q.shape == (6 * hp,) and qp.l.shape == qp.u.shape == (11 * hp,)
    # Row blocks: 3 Hp dynamics, 3 Hp input bounds, 3 Hp increments, 2 Hp positions; they tile 0..m.
    blocks = [lay.rows("dynamics"), lay.rows("inputs"), lay.rows("rates"), lay.rows("position_box")]
    assert [b.stop - b.start for b in blocks] == [3 * hp, 3 * hp, 3 * hp, 2 * hp]
    assert [b.start for b in blocks[1:]] == [b.stop for b in blocks[:-1]] and blocks[-1].stop == lay.m
    # Structural entries: x(i+1) - x(i) (3 Hp + 3 (Hp-1)), 5 per B(θ) block, identities, increments.
    assert qp.A.nnz == (3 * hp + 3 * (hp - 1)) + 5 * hp + 3 * hp + (3 * hp + 3 * (hp - 1)) + 2 * hp
    a = qp.A.toarray()
    np.testing.assert_array_equal(a[lay.rows("inputs"), lay.inputs], np.eye(3 * hp))
    np.testing.assert_array_equal(a[lay.rows("inputs"), lay.states], 0.0)
    pos = a[lay.rows("position_box"), lay.states]
    np.testing.assert_array_equal(pos, np.kron(np.eye(hp), np.array([[1.0, 0, 0], [0, 1.0, 0]])))
    inc = a[lay.rows("rates"), lay.inputs]
    np.testing.assert_array_equal(inc, np.eye(3 * hp) - np.eye(3 * hp, k=-3))
    # Bounds: the paper's limits, and the first Δu measured from u_prev.
    np.testing.assert_allclose(qp.l[lay.rows("inputs")], -0.5)
    np.testing.assert_allclose(qp.u[lay.rows("inputs")], 0.5)
    inc_rows = np.arange(lay.m)[lay.rows("rates")]
    np.testing.assert_allclose(qp.l[inc_rows[:3]], -0.25 + u_prev)
    np.testing.assert_allclose(qp.u[inc_rows[:3]], 0.25 + u_prev)
    np.testing.assert_allclose(qp.l[inc_rows[3:]], -0.25)
    np.testing.assert_allclose(qp.l[lay.rows("position_box")], np.tile([0.0, 0.0], hp))
    np.testing.assert_allclose(qp.u[lay.rows("position_box")], np.tile([5.0, 2.0], hp))
    np.testing.assert_allclose(qp.l[lay.rows("dynamics")][:3], x0)
    np.testing.assert_allclose(qp.u[lay.rows("dynamics")], qp.l[lay.rows("dynamics")])


def test_dynamics_rows_are_eq11() -> None:
    """A z = l on the dynamics rows exactly when the states are Eq. 11 rolled out along the inputs."""
    hp = 6
    cfg = MPCConfig(horizon=hp, ts=0.4)
    rng = np.random.default_rng(1)
    x0, x_ref, u_prev, theta = _random_inputs(rng, hp)
    qp = build_qp(cfg, x0, x_ref, u_prev, theta)
    u_plan = rng.uniform(-0.5, 0.5, (hp, 3))
    states = [x0]
    for i in range(hp):
        states.append(states[-1] + cfg.ts * rotation(theta[i]) @ u_plan[i])
    z = np.concatenate([np.concatenate(states[1:]), u_plan.reshape(-1)])
    lay = qp.layout
    np.testing.assert_allclose((qp.A @ z)[lay.rows("dynamics")], qp.l[lay.rows("dynamics")], atol=1e-12)
    z_bad = z.copy()
    z_bad[lay.x(3)][1] += 1e-3
    dyn = lay.rows("dynamics")
    assert np.abs((qp.A @ z_bad)[dyn] - qp.l[dyn]).max() == pytest.approx(1e-3)


def test_cost_matrix_symmetric_psd_and_equal_to_eq12() -> None:
    hp = 5
    for r in [(0.0, 0.0, 0.0), (0.1, 0.2, 0.05)]:
        cfg = MPCConfig(horizon=hp, q=(1.0, 2.0, 0.5), r=r)
        rng = np.random.default_rng(2)
        x0, x_ref, u_prev, theta = _random_inputs(rng, hp)
        qp = build_qp(cfg, x0, x_ref, u_prev, theta)
        p = qp.P.toarray()
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() >= -1e-12
        if r == (0.0, 0.0, 0.0):
            assert np.linalg.eigvalsh(p).min() == 0.0  # R = 0: only semidefinite, no regularisation added
        ref = unwrap_reference(x0[2], x_ref)
        for _ in range(5):
            z = rng.normal(0, 1, qp.layout.n)
            xs = z[qp.layout.states].reshape(hp, 3)
            us = z[qp.layout.inputs].reshape(hp, 3)
            eq12 = np.sum((xs - ref) ** 2 * cfg.q) + np.sum(us**2 * cfg.r)
            const = np.sum(ref**2 * cfg.q)
            assert 0.5 * z @ p @ z + qp.q @ z + const == pytest.approx(eq12, rel=1e-12)


def test_b_entries_stay_structural_at_zero_angle() -> None:
    """θ = 0 makes sin θ = 0; the pattern must keep those entries so update(Ax=…) stays valid."""
    hp = 4
    cfg = MPCConfig(horizon=hp)
    s = MPCProblem(cfg)
    s.dynamics.set_schedule(np.zeros(hp))
    a0 = s.qp.a_matrix()
    s.dynamics.set_schedule(np.full(hp, 0.7))
    a1 = s.qp.a_matrix()
    assert a0.nnz == a1.nnz
    np.testing.assert_array_equal(a0.indices, a1.indices)
    np.testing.assert_array_equal(a0.indptr, a1.indptr)
    assert np.count_nonzero(a0.data == 0.0) == 2 * hp  # the two sin θ entries of each B(0)
    # The reserved entries are exactly -Ts R(θ_i) on the u(i) columns of the dynamics rows.
    lay = s.layout
    dense = a1.toarray()
    for i in range(hp):
        block = dense[lay.rows("dynamics")][3 * i : 3 * i + 3, lay.u(i)]
        np.testing.assert_allclose(block, -cfg.ts * rotation(0.7))


def test_reference_unwrapped_from_estimate() -> None:
    """A reference just across ±π must not make the LPV-MPC turn the long way."""
    th = unwrap_reference(3.1, np.array([[0, 0, -3.1], [0, 0, -3.0], [0, 0, 3.0]]))[:, 2]
    np.testing.assert_allclose(th, [-3.1 + 2 * math.pi, -3.0 + 2 * math.pi, 3.0])
    mpc = LPVMPC(MPCConfig())
    x0 = np.array([2.0, 1.0, 3.1])
    target = np.array([2.0, 1.0, -3.1])  # 0.083 rad counter-clockwise of x0
    res = mpc.solve(x0, np.tile(target, (5, 1)), np.zeros(3))
    assert res.solved
    assert 0.0 < res.u[2] <= 0.25
    assert res.predicted[-1, 2] == pytest.approx(3.1 + (2 * math.pi - 6.2), abs=2e-3)


# -- solving -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CONTROLLERS)
def test_at_reference_and_at_rest_gives_zero_command(name: str) -> None:
    for pose in ([2.5, 1.0, 0.0], [1.0, 0.5, 2.0], [4.0, 1.5, -2.9]):
        mpc = make_mpc(name, MPCConfig())
        x0 = np.array(pose)
        res = mpc.solve(x0, np.tile(x0, (5, 1)), np.zeros(3))
        assert res.solved and res.mode == "solved" and res.status == "solved"
        # Within OSQP's tolerance (eps 1e-5 on residuals that scale with the 5 m bounds).
        np.testing.assert_allclose(res.u_plan, 0.0, atol=1e-3)
        np.testing.assert_allclose(res.predicted, np.tile(x0, (6, 1)), atol=1e-4)
        # Not trivially zero: a small offset must give a small, correctly signed move.
        target = x0 + np.array([0.05, 0.0, 0.0])
        nudged = make_mpc(name, MPCConfig()).solve(x0, np.tile(target, (5, 1)), np.zeros(3))
        assert (rotation(x0[2]) @ nudged.u)[0] > 0.05


def test_controller_solves_the_built_qp() -> None:
    """The controller's first (cold) step equals a fresh OSQP solve of build_qp's matrices."""
    cfg = MPCConfig(eps_abs=1e-8, eps_rel=1e-8, max_iter=100000)
    ref = Lemniscate()
    x_ref = horizon_window(ref, 0.0, cfg.ts, cfg.horizon)
    res = LPVMPC(cfg).solve(PAPER_X0, x_ref, np.zeros(3))
    theta = np.concatenate(([PAPER_X0[2]], unwrap_reference(PAPER_X0[2], x_ref)[:, 2]))
    qp = build_qp(cfg, PAPER_X0, x_ref, np.zeros(3), 0.5 * (theta[:-1] + theta[1:]))
    solver = osqp.OSQP()
    solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, verbose=False, eps_abs=1e-8, eps_rel=1e-8, max_iter=100000)
    sol = solver.solve(raise_error=True)
    np.testing.assert_allclose(res.u_plan.reshape(-1), sol.x[qp.layout.inputs], atol=1e-6)
    np.testing.assert_allclose(res.predicted[1:].reshape(-1), sol.x[qp.layout.states], atol=1e-6)


def test_setup_once_then_updates(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"setup": 0, "update_data_mat": 0}
    real_setup = osqp.OSQP.setup

    def counting_setup(self: osqp.OSQP, *args: object, **kwargs: object) -> None:
        calls["setup"] += 1
        real_setup(self, *args, **kwargs)

    monkeypatch.setattr(osqp.OSQP, "setup", counting_setup)
    mpcs = {name: make_mpc(name, MPCConfig()) for name in CONTROLLERS}
    assert calls["setup"] == len(CONTROLLERS)
    for mpc in mpcs.values():
        closed_loop(mpc, Lemniscate(), PAPER_X0, 10)
    assert calls["setup"] == len(CONTROLLERS)  # ten steps each, no new setup


def test_direct_and_public_osqp_paths_agree() -> None:
    cfg = MPCConfig()
    fast = LPVMPC(cfg)
    slow = LPVMPC(cfg)
    s = slow.problem.qp
    slow._solver = _Solver(s.P, s.a_matrix(), s.lo, s.hi, s.reserved_index, cfg.osqp_settings(), True)
    slow.reset()
    assert fast._solver.direct and not slow._solver.direct
    a = closed_loop(fast, Lemniscate(), PAPER_X0, 12)
    b = closed_loop(slow, Lemniscate(), PAPER_X0, 12)
    np.testing.assert_allclose(a.u, b.u, atol=1e-12)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_closed_loop_converges_to_a_fixed_target(name: str) -> None:
    mpc = make_mpc(name, MPCConfig())
    target = np.array([3.5, 1.6, 1.2])

    class Fixed:
        duration = 1.0
        initial_pose = target

        def sample(self, t: np.ndarray | float) -> np.ndarray:
            return np.tile(target, (np.atleast_1d(t).size, 1))

    run = closed_loop(mpc, Fixed(), np.array([1.0, 0.5, -0.5]), 30)
    assert all(r.solved for r in run.results)
    final = run.truth[-1]
    np.testing.assert_allclose(final[:2], target[:2], atol=2e-3)
    np.testing.assert_allclose(run.u[-1], 0.0, atol=2e-3)
    if name != "nominal":  # the LPV-MPC and the robust MPC built on it track θ
        assert final[2] == pytest.approx(target[2], abs=2e-3)
    else:
        assert final[2] == pytest.approx(-0.5, abs=1e-12)  # the nominal MPC never turns


def test_lpv_tracks_the_lemniscate() -> None:
    # centred 0.1 m ahead of x0 (as the reference notes have it), so the MPC has a gap to close
    run = closed_loop(LPVMPC(MPCConfig()), Lemniscate(center=(2.5, 1.0)), PAPER_X0, 90)
    assert all(r.solved for r in run.results)
    mse = run.mse()
    # Kinematic plant, exact estimate: far below the paper's Table 2 (6e-5, 5.5e-5, 1.2e-6).
    assert mse[0] < 1e-6 and mse[1] < 1e-6 and mse[2] < 1e-6, mse
    # Starting 0.1 m off the reference, it has closed the gap within the first 10 % of the lap.
    assert abs(run.truth[0, 0] - run.ref[0, 0]) == pytest.approx(0.1)
    assert np.abs(run.truth[9:-1, :2] - run.ref[9:, :2]).max() < 1e-3


def test_lpv_is_exact_on_the_euler_plant() -> None:
    """On the plant x += Ts R(θ) u (Eq. 11 itself), B at each step's start is the exact model: the
    LPV-MPC's prediction then matches the plant, and the lemniscate is tracked to solver precision."""
    run = closed_loop(LPVMPC(MPCConfig(lpv_schedule="start")), Lemniscate(), PAPER_X0, 90, euler=True)
    assert run.mse().max() < 1e-10
    for k in (20, 50):
        np.testing.assert_allclose(run.results[k].predicted[1], run.truth[k + 1], atol=1e-6)


def test_midpoint_schedule_beats_start_schedule() -> None:
    """B(θ) at each step's mid-orientation removes most of Eq. 11's Euler error on a turning path."""
    mid = closed_loop(LPVMPC(MPCConfig()), Lemniscate(), PAPER_X0, 90).mse()
    start = closed_loop(LPVMPC(MPCConfig(lpv_schedule="start")), Lemniscate(), PAPER_X0, 90).mse()
    assert mid[0] + mid[1] < 0.1 * (start[0] + start[1]), (mid, start)
    assert start[0] + start[1] < 2e-4  # still a working controller


def test_lpv_tracks_heading_nominal_cannot() -> None:
    lpv = closed_loop(LPVMPC(MPCConfig()), Lemniscate(), PAPER_X0, 90)
    nominal = closed_loop(NominalMPC(MPCConfig()), Lemniscate(), PAPER_X0, 90)
    lpv_mse, nom_mse = lpv.mse(), nominal.mse()
    # Both follow the path in x, y ...
    assert max(lpv_mse[:2].max(), nom_mse[:2].max()) < 1e-5
    # ... but only the LPV-MPC follows the heading, which swings over 4.5 rad on the figure eight.
    assert lpv_mse[2] < 1e-5
    assert nom_mse[2] > 1.0
    assert nom_mse[2] > 1e5 * lpv_mse[2]
    np.testing.assert_allclose(nominal.truth[:, 2], PAPER_X0[2], atol=1e-12)
    assert np.all(nominal.u[:, 2] == 0.0)


def test_lag_model_reduces_tracking_error_under_motor_lag() -> None:
    """With the identified motor lag τ = 0.05 s in the plant, predicting it shrinks the θ error."""
    plain = closed_loop(LPVMPC(MPCConfig()), Lemniscate(), PAPER_X0, 90, lag=0.05).mse()
    aware = closed_loop(LPVMPC(MPCConfig(actuator_tau=0.05)), Lemniscate(), PAPER_X0, 90, lag=0.05).mse()
    assert aware[2] < 0.1 * plain[2], (aware, plain)
    assert aware[0] + aware[1] < 2e-6


def test_lag_model_dynamics_rows() -> None:
    hp, tau = 4, 0.05
    cfg = MPCConfig(horizon=hp, actuator_tau=tau)
    rng = np.random.default_rng(3)
    x0, x_ref, u_prev, theta = _random_inputs(rng, hp)
    qp = build_qp(cfg, x0, x_ref, u_prev, theta)
    beta = tau * (1 - math.exp(-cfg.ts / tau))
    u_plan = rng.uniform(-0.5, 0.5, (hp, 3))
    states, last = [x0], u_prev
    for i in range(hp):
        lagged = x0[2] if i == 0 else theta[i]
        step = (cfg.ts - beta) * rotation(theta[i]) @ u_plan[i] + beta * rotation(lagged) @ last
        states.append(states[-1] + step)
        last = u_plan[i]
    z = np.concatenate([np.concatenate(states[1:]), u_plan.reshape(-1)])
    rows = qp.layout.rows("dynamics")
    np.testing.assert_allclose((qp.A @ z)[rows], qp.l[rows], atol=1e-12)


# -- constraints -------------------------------------------------------------------------------------------


def _check_applied(run: Run, cfg: MPCConfig) -> None:
    u = run.u
    prev = np.vstack([np.zeros(3), u[:-1]])
    assert np.all(u <= np.array(cfg.u_max) + 1e-12) and np.all(u >= np.array(cfg.u_min) - 1e-12)
    du = u - prev
    assert np.all(du <= np.array(cfg.du_max) + 1e-12) and np.all(du >= np.array(cfg.du_min) - 1e-12)


def test_constraints_hold_on_an_aggressive_reference() -> None:
    """A circle that leaves the box and is faster than the limits: the MPC must saturate, not violate."""
    cfg = MPCConfig()
    ref = Circle(center=(2.5, 1.0), radius=1.3, period=12.0)  # 0.68 m/s, 0.52 rad/s; y from -0.3 to 2.3
    run = closed_loop(LPVMPC(cfg), ref, np.array([3.8, 1.0, 1.57]), 60)
    assert all(r.solved for r in run.results)
    _check_applied(run, cfg)
    # Saturation really happened, so the check above was not vacuous.
    assert np.abs(run.u[:, :2]).max() == pytest.approx(0.5, abs=1e-6)
    # True positions stay in bounds up to 5 mm: OSQP's 1e-4 tolerance plus the prediction's residual
    # model error (B at mid-orientation vs the exact arc: ≈ (ω Ts)² / 24 · v Ts ≈ 1e-4 m per step).
    margin = 0.005
    assert run.truth[:, 1].min() >= -margin and run.truth[:, 1].max() <= 2.0 + margin
    assert run.truth[:, 1].min() < 0.02 and run.truth[:, 1].max() > 1.98  # it did press on both bounds
    # And a line that runs past x_max stops at the wall.
    line = Line(start=(3.0, 1.0), end=(6.0, 1.0), speed=0.4)
    run2 = closed_loop(NominalMPC(cfg), line, np.array([3.0, 1.0, 0.0]), 30)
    _check_applied(run2, cfg)
    assert run2.truth[:, 0].max() <= 5.0 + margin and run2.truth[-1, 0] == pytest.approx(5.0, abs=margin)


def test_constraints_hold_with_injected_estimation_error() -> None:
    """Paper-style estimation error (σ 5 cm, 2°, seeded): every applied command respects u and Δu."""
    cfg = MPCConfig()
    noise = np.array([0.05, 0.05, math.radians(2.0)])
    for name in CONTROLLERS:
        run = closed_loop(make_mpc(name, cfg), Lemniscate(), PAPER_X0, 90, noise=noise, seed=7)
        _check_applied(run, cfg)
        assert np.abs(np.diff(run.u, axis=0)).max() > 0.05  # the noise did excite the Δu limits' scale


# -- fallback ----------------------------------------------------------------------------------------------


def test_infeasible_start_stops_within_du_limits() -> None:
    cfg = MPCConfig()
    mpc = LPVMPC(cfg)
    x0 = np.array([-1.0, 1.0, 0.0])  # 1 m outside x_min: unreachable in one 0.5 s step at 0.5 m/s
    u = np.array([0.4, -0.3, 0.45])
    seen = []
    for _ in range(4):
        res = mpc.solve(x0, np.tile([1.0, 1.0, 0.0], (5, 1)), u)
        assert not res.solved and res.mode == "stopping"
        assert "infeasible" in res.status
        assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= np.abs(u) + 1e-15)
        assert np.all(np.abs(res.u - u) <= 0.25 + 1e-12)
        assert np.all(np.isfinite(res.predicted))
        u = res.u
        seen.append(u)
    np.testing.assert_allclose(seen[0], [0.15, -0.05, 0.2])
    np.testing.assert_array_equal(seen[1], 0.0)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_fallback_shifts_then_stops_then_recovers(name: str) -> None:
    cfg = MPCConfig(fallback_steps=3)
    mpc = make_mpc(name, cfg)
    ref = Lemniscate()
    x = PAPER_X0.copy()
    u = np.zeros(3)
    for k in range(6):
        res = mpc.solve(x, horizon_window(ref, k * cfg.ts, cfg.ts, cfg.horizon), u)
        assert res.solved
        u = res.u
        x = plant_step(x, u, cfg.ts)
    plan = res.u_plan
    modes, applied = [], []
    for k in range(6, 12):
        res = mpc.solve(np.array([-1.0, 1.0, 0.0]), horizon_window(ref, k * cfg.ts, cfg.ts, cfg.horizon), u)
        assert not res.solved
        assert np.all(np.abs(res.u - u) <= 0.25 + 1e-12)
        modes.append(res.mode)
        u = res.u
        applied.append(u)
    assert modes == ["shifted"] * 3 + ["stopping"] * 3
    np.testing.assert_allclose(applied[:3], plan[1:4], atol=1e-4)  # the previous plan, one step further
    np.testing.assert_array_equal(applied[-1], 0.0)
    # A good estimate again: normal operation resumes.
    res = mpc.solve(x, horizon_window(ref, 6.0, cfg.ts, cfg.horizon), u)
    assert res.solved and res.mode == "solved"


def test_non_finite_estimate_and_iteration_limit_fall_back() -> None:
    mpc = LPVMPC(MPCConfig(fallback_steps=1))
    ref = Lemniscate()
    first = mpc.solve(PAPER_X0, horizon_window(ref, 0.0, 0.5, 5), np.zeros(3))
    res = mpc.solve(np.array([np.nan, 1.0, 0.6]), horizon_window(ref, 0.5, 0.5, 5), first.u)
    assert res.mode == "shifted" and not res.solved and "non-finite" in res.status
    # The previous plan's next step, up to the Δu clip of OSQP's tolerance (eps 1e-5).
    np.testing.assert_allclose(res.u, first.u_plan[1], atol=1e-4)
    res = mpc.solve(PAPER_X0, np.full((5, 3), np.inf), res.u)
    assert res.mode == "stopping" and np.all(np.isfinite(res.u))
    # An iteration limit is a failure too: its iterate is never applied.
    starved = LPVMPC(MPCConfig(max_iter=1, check_termination=1))
    res = starved.solve(PAPER_X0, horizon_window(ref, 0.0, 0.5, 5), np.array([0.1, 0.0, 0.0]))
    assert not res.solved and res.mode == "stopping" and "maximum iterations" in res.status
    np.testing.assert_array_equal(res.u, 0.0)


def test_no_shift_when_fallback_steps_is_zero() -> None:
    mpc = LPVMPC(MPCConfig(fallback_steps=0))
    r = mpc.solve(PAPER_X0, horizon_window(Lemniscate(), 0.0, 0.5, 5), np.zeros(3))
    assert mpc.solve(np.array([-1.0, 1.0, 0.0]), np.zeros((5, 3)), r.u).mode == "stopping"


def test_rollout_matches_eq11() -> None:
    u = np.array([[0.3, 0.1, 0.4], [0.2, 0.0, -0.2]])
    x = rollout(np.array([1.0, 1.0, 0.2]), u, 0.5, midpoint=False)
    np.testing.assert_allclose(x[1], [1.0, 1.0, 0.2] + 0.5 * rotation(0.2) @ u[0])
    np.testing.assert_allclose(x[2], x[1] + 0.5 * rotation(x[1, 2]) @ u[1])


# -- configuration -----------------------------------------------------------------------------------------

NAN = float("nan")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"horizon": 0}, "horizon"),
        ({"horizon": 2.5}, "horizon"),
        ({"ts": 0.0}, "ts"),
        ({"ts": NAN}, "ts"),
        ({"u_max": (0.5, 0.0, 0.5)}, r"u_max\[1\]"),
        ({"u_max": (0.5, 0.5)}, "u_max"),
        ({"u_min": (0.1, -0.5, -0.5)}, r"u_min\[0\]"),
        ({"du_max": (0.25, 0.25, 0.0)}, r"du_max\[2\]"),
        ({"du_min": (0.0, -0.25, -0.25)}, r"du_min\[0\]"),
        ({"x_min": (5.0, 0.0)}, r"x_min\[0\]"),
        ({"x_max": (5.0, NAN)}, r"x_max\[1\]"),
        ({"q": (1.0, NAN, 1.0)}, r"q\[1\]"),
        ({"r": (0.0, 0.0, -1.0)}, r"r\[2\]"),
        ({"fallback_steps": -1}, "fallback_steps"),
        ({"lpv_schedule": "end"}, "lpv_schedule"),
        ({"eps_abs": 0.0}, "eps_abs"),
        ({"max_iter": 0}, "max_iter"),
        ({"actuator_tau": -0.1}, "actuator_tau"),
        ({"time_limit": NAN}, "time_limit"),
    ],
)
def test_bad_config_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        MPCConfig(**kwargs)


def test_config_from_dict_and_unknown_names() -> None:
    cfg = MPCConfig.from_dict({"ts": 0.05, "horizon": 20, "q": [1, 1, 2]})
    assert cfg.horizon == 20 and cfg.q == (1.0, 1.0, 2.0)
    assert MPCConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(
        ConfigError, match=r"^unknown key controller.horizn \(did you mean controller.horizon\?\); valid keys"
    ):
        MPCConfig.from_dict({"horizn": 5})
    with pytest.raises(ConfigError, match="lpv, nominal"):
        make_mpc("mpc", MPCConfig())
    assert isinstance(make_mpc("lpv", MPCConfig()), LPVMPC)
    assert isinstance(make_mpc("nominal", MPCConfig()), NominalMPC)


def test_solve_rejects_bad_shapes() -> None:
    mpc = LPVMPC(MPCConfig())
    with pytest.raises(ConfigError, match="x_ref"):
        mpc.solve(PAPER_X0, np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(ConfigError, match="x0"):
        mpc.solve(np.zeros(2), np.zeros((5, 3)), np.zeros(3))
    with pytest.raises(ConfigError, match="u_prev"):
        mpc.solve(PAPER_X0, np.zeros((5, 3)), np.array([0.0, NAN, 0.0]))


def test_p_is_sparse_diagonal_csc() -> None:
    s = MPCProblem(MPCConfig(horizon=3))
    assert isinstance(s.qp.P, sp.csc_matrix) and s.qp.P.nnz == s.layout.n
