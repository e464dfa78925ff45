"""Speed of the physical twin stepped from Python vs the raw C speed of the same model over the same steps.

Three ways over one command sequence (a lemniscate-like drive, commands every control period):
  twin     Twin.step per control period (validation, limiting, odometry, one mj_step(nstep=n) call)
  rollout  mujoco.rollout over the same per-physics-step controls (C loop, one thread)
  mj_step  a Python loop calling mujoco.mj_step once per physics step (for reference)
They run interleaved, `--repeat` times each; the best time of each is reported, and the ratio twin/rollout
is the Python overhead. The final states are compared to show that all three computed the same physics.

    python benchmarks/bench_sim.py [--seconds 20] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import mujoco
import numpy as np
from mujoco import rollout

from twin import kinematics
from twin.sim import Twin


def commands(twin: Twin, seconds: float) -> np.ndarray:
    n = round(seconds / twin.control_period)
    t = np.arange(n) * twin.control_period
    w = 2 * math.pi / 20.0
    twists = np.column_stack([0.4 * np.cos(w * t), 0.3 * np.cos(2 * w * t), 0.3 * np.sin(w * t)])
    return np.array([kinematics.twist_to_wheel_speeds(tw) for tw in twists])


def run_twin(twin: Twin, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    twin.reset()
    t0 = time.perf_counter()
    for c in cmds:
        twin.step(c)
    return time.perf_counter() - t0, twin.data.qpos.copy()


def run_rollout(twin: Twin, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    m = twin.model
    twin.reset()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, twin.data, state0, spec)
    ctrl = np.repeat(cmds * m.actuator_gear[:, 0], twin.n_substeps, axis=0)[None]
    data = mujoco.MjData(m)
    t0 = time.perf_counter()
    state, _ = rollout.rollout(m, data, state0[None], ctrl)
    elapsed = time.perf_counter() - t0
    nq = m.nq
    return elapsed, state[0, -1, 1 : 1 + nq].copy()  # FULLPHYSICS starts with time, then qpos


def run_mj_step(twin: Twin, cmds: np.ndarray) -> tuple[float, np.ndarray]:
    m, d = twin.model, twin.data
    twin.reset()
    ctrl = cmds * m.actuator_gear[:, 0]
    t0 = time.perf_counter()
    for c in ctrl:
        d.ctrl[:] = c
        for _ in range(twin.n_substeps):
            mujoco.mj_step(m, d)
    return time.perf_counter() - t0, d.qpos.copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--control-period", type=float, default=0.01, help="in [s]")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    twin = Twin(control_period=args.control_period)
    cmds = commands(twin, args.seconds)
    nsteps = len(cmds) * twin.n_substeps
    sim_s = nsteps * twin.timestep
    best = {"twin": math.inf, "rollout": math.inf, "mj_step": math.inf}
    final = {}
    fns = {"twin": run_twin, "rollout": run_rollout, "mj_step": run_mj_step}
    for _ in range(args.repeat):
        for name, fn in fns.items():
            el, q = fn(twin, cmds)
            best[name] = min(best[name], el)
            final[name] = q
    agree = {k: float(np.max(np.abs(final[k] - final["rollout"]))) for k in ("twin", "mj_step")}
    res = {
        "model": {
            "nq": twin.model.nq,
            "nv": twin.model.nv,
            "nbody": twin.model.nbody,
            "ngeom": twin.model.ngeom,
        },
        "timestep_s": twin.timestep,
        "control_period_s": twin.control_period,
        "physics_steps": nsteps,
        "simulated_s": sim_s,
        "steps_per_s": {k: nsteps / v for k, v in best.items()},
        "us_per_step": {k: 1e6 * v / nsteps for k, v in best.items()},
        "real_time_factor": {k: sim_s / v for k, v in best.items()},
        "python_overhead_twin_vs_rollout": best["twin"] / best["rollout"] - 1.0,
        "python_overhead_mj_step_vs_rollout": best["mj_step"] / best["rollout"] - 1.0,
        "max_abs_qpos_difference_vs_rollout": agree,
    }
    if args.json:
        print(json.dumps(res))
        return
    print(
        f"model: nq {twin.model.nq}, nv {twin.model.nv}, {twin.model.nbody} bodies; timestep "
        f"{twin.timestep * 1e3:g} ms, control period {twin.control_period * 1e3:g} ms; "
        f"{nsteps} physics steps = {sim_s:g} s simulated, best of {args.repeat}"
    )
    print(f"{'':10s} {'steps/s':>10s} {'us/step':>9s} {'x real time':>12s}")
    for k in best:
        print(
            f"{k:10s} {res['steps_per_s'][k]:10.0f} {res['us_per_step'][k]:9.1f} "
            f"{res['real_time_factor'][k]:12.1f}"
        )
    print(
        "Python overhead of Twin.step over raw C (rollout): "
        f"{100 * res['python_overhead_twin_vs_rollout']:.1f} %"
    )
    print(f"  (a bare Python mj_step loop: {100 * res['python_overhead_mj_step_vs_rollout']:.1f} %)")
    print(f"final qpos vs rollout, max |diff|: twin {agree['twin']:.2e}, mj_step {agree['mj_step']:.2e}")


if __name__ == "__main__":
    main()
