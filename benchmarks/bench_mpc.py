"""MPC solve time on a realistic closed loop: the lemniscate on the kinematic plant.

LPV-MPC, the nominal MPC and the RTI nonlinear MPC (``nmpc``) at Hp = 5, 10, 20 with the paper's Ts = 0.5 s,
plus the fast configuration Ts = 0.05 s, Hp = 20, and the robust MPC (the LPV-MPC with position bounds
tightened by the paper's 5 cm / 2° error bound, `twin.control.mpc.robust`) at Hp = 5 and 20. Every controller
is warm-started (OSQP set up once, then updated). All loops advance round-robin, one MPC step each in turn, so
a load spike on this shared machine hits every configuration alike (``--alone``: each loop on its own for 100
steps per turn, as one controller runs in ``twin run``; ``--only lpv,nmpc``: only those controllers). The
first (cold) solve of each loop is left out of the percentiles.

Figures per configuration: wall time of ``solve()`` (building the vectors, OSQP update incl. the LPV's
refactorisation, solve, fallback logic) p50 / p99 / max, OSQP's own update + solve time p50 / p99
(``info.update_time + info.solve_time``), the overhead = wall − OSQP's own (the Python around OSQP: checks,
reference window, matrix values, the update calls, reading the solution, building the Plan) p50 / p99, the
iterations, setup time, fallbacks and the tracking MSE; then, per horizon, LPV and NMPC as wall = OSQP +
overhead. The CPU time of ``solve()`` (this thread's) is printed beside the wall time: on a loaded machine a
wall-time p99 can be a scheduler time slice (≈ 4 ms) rather than the MPC. Targets (issue 19): LPV p99 <
0.3 ms at Hp = 20, overhead p50 ≤ 30 µs.

The constraint families' cost: the LPV-MPC at Hp = 20 with the wheel-speed rows (|J_w u| <= 0.6 m/s) and
with four unused half-plane slots per step. ``--baseline REV`` also runs every default configuration on
the ``twin/control`` package of git revision REV (loaded beside this tree's under another name), in the
same round robin, and prints this tree's time over REV's and the largest difference of the commands.

The linear vs nonlinear comparison (``--compare``, paper §2.3.1's question): LPV-MPC, the RTI nonlinear
MPC (``nmpc``) and, with casadi installed, the converged IPOPT reference on the exact kinematic plant (the
arc, `twin.control.qp.arc_step`), one lap each of the paper's lemniscate (45 s), the faster one (22.5 s)
and a zig-zag waypoint path with sharp turns, at Hp = 5, 10, 20, with the estimate exact and with the
paper's injected error (uniform ±(5 cm, 5 cm, 2°), seed 0): MSE of the true pose, solve time p50/p99 and
constraint violations (MPC steps where the applied command or the true position leaves a bound by > 1e-6).

    python benchmarks/bench_mpc.py [--json] [--solves N] [--noise] [--baseline REV] [--only CTLS] [--alone]
    python benchmarks/bench_mpc.py --compare [--json]
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import osqp

from twin.control import MPCConfig, make_mpc
from twin.control.qp import arc_step
from twin.estimation.injected import PAPER_ERROR_BOUND
from twin.kinematics import rotation, wrap_angle
from twin.planning import Lemniscate, Waypoints, horizon_window

PAPER_X0 = np.array([2.4, 1.0, 0.6747])
NOISE = np.array([0.05, 0.05, math.radians(2.0)])  # σ of the injected estimation error [m, m, rad]
PAPER_BOUND = np.array(PAPER_ERROR_BOUND)  # the paper's injected error, uniform within ± this
ZIGZAG = ((0.5, 0.4), (1.7, 1.6), (2.9, 0.4), (4.1, 1.6), (4.6, 0.6))
"""Waypoints [m] of the sharp-turn path (turns of 90° and more inside the paper's 5 m × 2 m box)."""
ALONE_BLOCK = 100  # MPC steps a loop runs on its own per turn with --alone
ZIGZAG_LENGTH = float(sum(math.dist(a, b) for a, b in itertools.pairwise(ZIGZAG)))


@dataclass
class Loop:
    """One closed loop: a controller on the kinematic plant following the lemniscate."""

    name: str
    controller: str
    ts: float
    horizon: int
    noise: bool
    seed: int = 0
    impl: ModuleType | None = None  # a package with make_mpc and MPCConfig (default: this tree's)
    extra: dict[str, Any] = field(default_factory=dict)  # further MPCConfig settings
    setup_time: float = 0.0
    wall: list[float] = field(default_factory=list)
    osqp_time: list[float] = field(default_factory=list)
    overhead: list[float] = field(default_factory=list)  # solve()'s wall time - OSQP's own update + solve
    cpu: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)
    fallbacks: int = 0
    commands: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        mk, cfg = (make_mpc, MPCConfig) if self.impl is None else (self.impl.make_mpc, self.impl.MPCConfig)
        t0 = time.perf_counter()
        self.mpc = mk(self.controller, cfg(ts=self.ts, horizon=self.horizon, **self.extra))
        self.setup_time = time.perf_counter() - t0
        self.ref = Lemniscate()
        self.rng = np.random.default_rng(self.seed)
        self.x = PAPER_X0.copy()
        self.u = np.zeros(3)
        self.k = 0

    def step(self) -> None:
        t = self.k * self.ts
        est = self.x + (NOISE * self.rng.standard_normal(3) if self.noise else 0.0)
        x_ref = horizon_window(self.ref, t, self.ts, self.horizon)
        c0 = time.thread_time()
        res = self.mpc.solve(est, x_ref, self.u)
        cpu = time.thread_time() - c0
        if self.k > 0:  # the first solve is cold
            self.wall.append(res.solve_time)
            self.cpu.append(cpu)
            self.iterations.append(res.iterations)
            if getattr(res, "solver_time", 0.0):  # OSQP's own update + solve (a baseline may lack it)
                self.osqp_time.append(res.solver_time)
                self.overhead.append(res.solve_time - res.solver_time)
        self.fallbacks += not res.solved
        e = self.x - self.ref.sample(t)[0]
        e[2] = wrap_angle(e[2])
        self.errors.append(e)
        self.u = res.u
        self.commands.append(res.u)
        sub = 10
        dt = self.ts / sub
        for _ in range(sub):
            self.x = self.x + dt * rotation(self.x[2] + 0.5 * dt * self.u[2]) @ self.u
        self.k += 1

    def figures(self) -> dict[str, float]:
        wall = np.array(self.wall) * 1e6
        cpu = np.array(self.cpu) * 1e6
        out = {
            "solves": len(wall),
            "wall_p50_us": float(np.percentile(wall, 50)),
            "wall_p99_us": float(np.percentile(wall, 99)),
            "wall_max_us": float(wall.max()),
            "cpu_p50_us": float(np.percentile(cpu, 50)),
            "cpu_p99_us": float(np.percentile(cpu, 99)),
            "preempted": int(np.sum(wall - cpu > 1000.0)),
            "iter_mean": float(np.mean(self.iterations)),
            "iter_p99": float(np.percentile(self.iterations, 99)),
            "setup_ms": self.setup_time * 1e3,
            "fallbacks": self.fallbacks,
        }
        if self.osqp_time:
            o = np.array(self.osqp_time) * 1e6
            out["osqp_p50_us"] = float(np.percentile(o, 50))
            out["osqp_p99_us"] = float(np.percentile(o, 99))
            h = np.array(self.overhead) * 1e6
            out["overhead_p50_us"] = float(np.percentile(h, 50))
            out["overhead_p99_us"] = float(np.percentile(h, 99))
        e = np.array(self.errors)
        e = e[int(0.1 * len(e)) :]
        mse = (e**2).mean(axis=0)
        out.update(mse_x=float(mse[0]), mse_y=float(mse[1]), mse_theta=float(mse[2]))
        return out


def load_baseline(rev: str) -> ModuleType:
    """``twin/control`` of git revision ``rev`` as the package ``_baseline_control`` (imports rewritten)."""
    root = Path(__file__).resolve().parents[1]
    git = ["git", "-C", str(root)]
    files = subprocess.run(
        [*git, "ls-tree", "-r", "--name-only", rev, "twin/control"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    tmp = Path(tempfile.mkdtemp(prefix="bench_mpc_baseline_"))
    for f in files:
        if not f.endswith(".py"):
            continue
        text = subprocess.run([*git, "show", f"{rev}:{f}"], check=True, capture_output=True, text=True).stdout
        out = tmp / "_baseline_control" / Path(f).relative_to("twin/control")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text.replace("twin.control", "_baseline_control"))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("_baseline_control")


PATHS = {
    "lemniscate 45 s": (lambda: Lemniscate(), 45.0, PAPER_X0),
    "lemniscate 22.5 s": (lambda: Lemniscate(period=22.5), 22.5, PAPER_X0),
    "zig-zag waypoints": (
        lambda: Waypoints(ZIGZAG, speed=0.3, turn_rate=1.5),
        None,
        np.array([*ZIGZAG[0], math.atan2(ZIGZAG[1][1] - ZIGZAG[0][1], ZIGZAG[1][0] - ZIGZAG[0][0])]),
    ),
}


def _lap(controller: str, path: str, hp: int, noisy: bool) -> dict[str, float]:
    """One lap of ``path`` on the exact kinematic plant with ``controller`` (lpv, nmpc or ipopt)."""
    make_ref, period, x0 = PATHS[path]
    ref = make_ref()
    ts = 0.5
    cfg = MPCConfig(ts=ts, horizon=hp)
    if controller == "ipopt":
        from twin.control.mpc.reference import IpoptMPC

        mpc: Any = IpoptMPC(cfg)
    else:
        mpc = make_mpc(controller, cfg)
    if period is None:
        period = ZIGZAG_LENGTH / 0.3 + 10.0
    steps = round(period / ts)
    rng = np.random.default_rng(0)
    x, u = x0.copy(), np.zeros(3)
    errors, times, viol = [], [], 0
    lo, hi = np.array(cfg.x_min), np.array(cfg.x_max)
    for k in range(steps):
        t = k * ts
        est = x + (rng.uniform(-1.0, 1.0, 3) * PAPER_BOUND if noisy else 0.0)
        res = mpc.solve(est, horizon_window(ref, t, ts, hp), u)
        if k > 0:
            times.append(res.solve_time)
        du = res.u - u
        bad = (
            np.any(res.u > np.array(cfg.u_max) + 1e-6)
            or np.any(res.u < np.array(cfg.u_min) - 1e-6)
            or np.any(du > np.array(cfg.du_max) + 1e-6)
            or np.any(du < np.array(cfg.du_min) - 1e-6)
        )
        u = res.u
        x = arc_step(x, u, ts)
        bad = bad or np.any(x[:2] < lo - 1e-6) or np.any(x[:2] > hi + 1e-6)
        viol += bool(bad)
        e = x - ref.sample(t + ts)[0]
        e[2] = wrap_angle(e[2])
        errors.append(e)
    e = np.array(errors)[int(0.1 * steps) :]
    mse = (e**2).mean(axis=0)
    w = np.array(times) * 1e6
    return {
        "mse_x": float(mse[0]),
        "mse_y": float(mse[1]),
        "mse_theta": float(mse[2]),
        "p50_us": float(np.percentile(w, 50)),
        "p99_us": float(np.percentile(w, 99)),
        "violations": viol,
        "steps": steps,
    }


def compare(as_json: bool) -> int:
    """The LPV vs NMPC (vs IPOPT) table (module docstring)."""
    try:
        import casadi  # noqa: F401

        controllers = ("lpv", "nmpc", "ipopt")
    except ImportError:
        controllers = ("lpv", "nmpc")
    rows = []
    for path in PATHS:
        for hp in (5, 10, 20):
            for ctl in controllers:
                clean, noisy = _lap(ctl, path, hp, False), _lap(ctl, path, hp, True)
                rows.append(
                    {"path": path, "horizon": hp, "controller": ctl, "noise_off": clean, "paper_noise": noisy}
                )
    if as_json:
        print(json.dumps({"benchmark": "mpc_compare", "load_average": os.getloadavg()[0], "rows": rows}))
        return 0
    print(
        "LPV vs NMPC (RTI) vs IPOPT, exact kinematic plant, one lap, Ts = 0.5 s; MSE of the true pose "
        "[m², m², rad²], solve time of the noise-off lap, violations (noise off / paper noise)"
    )
    print(
        f"{'path':<18} {'Hp':>2} {'MPC':<6} {'MSE x':>8} {'MSE y':>8} {'MSE θ':>8} | {'noisy x':>8} "
        f"{'noisy y':>8} {'noisy θ':>8} | {'p50 µs':>7} {'p99 µs':>7} | viol"
    )
    for r in rows:
        a, b = r["noise_off"], r["paper_noise"]
        print(
            f"{r['path']:<18} {r['horizon']:>2} {r['controller']:<6} {a['mse_x']:8.1e} {a['mse_y']:8.1e} "
            f"{a['mse_theta']:8.1e} | {b['mse_x']:8.1e} {b['mse_y']:8.1e} {b['mse_theta']:8.1e} | "
            f"{a['p50_us']:7.0f} {a['p99_us']:7.0f} | {a['violations']}/{b['violations']}"
        )
    print(f"(load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--solves", type=int, default=1500, help="MPC steps per configuration (default 1500)")
    ap.add_argument("--noise", action="store_true", help="inject estimation error (σ 5 cm, 2°)")
    ap.add_argument("--baseline", metavar="REV", help="also run the default configs on git revision REV")
    ap.add_argument("--compare", action="store_true", help="LPV vs NMPC vs IPOPT table (module docstring)")
    ap.add_argument(
        "--alone",
        action="store_true",
        help=f"each configuration's loop on its own for {ALONE_BLOCK} steps in turn (default: one step each)",
    )
    ap.add_argument(
        "--only",
        metavar="NAMES",
        help="comma-separated controllers (lpv, nominal, robust, nmpc): run only their configurations",
    )
    args = ap.parse_args(argv)
    if args.compare:
        return compare(args.json)
    if args.solves < 10:
        print("--solves must be >= 10", file=sys.stderr)
        return 2

    only = None if args.only is None else {c.strip() for c in args.only.split(",")}
    known = {"lpv", "nominal", "robust", "nmpc"}
    if only is not None and (not only or not only <= known):
        print(
            f"--only: controllers must be among {', '.join(sorted(known))}, got {args.only!r}",
            file=sys.stderr,
        )
        return 2
    specs: list[tuple[str, str, float, int, dict[str, Any]]] = []
    for hp in (5, 10, 20):
        for ctl in ("lpv", "nominal", "nmpc"):
            specs.append((f"{ctl} Ts=0.5 Hp={hp}", ctl, 0.5, hp, {}))
    specs.append(("lpv Ts=0.05 Hp=20", "lpv", 0.05, 20, {}))
    specs.append(("nominal Ts=0.05 Hp=20", "nominal", 0.05, 20, {}))
    for hp in (5, 20):
        specs.append((f"robust Ts=0.5 Hp={hp}", "robust", 0.5, hp, {}))
    n_defaults = len(specs)
    specs.append(("lpv Hp=20 +wheel rows", "lpv", 0.5, 20, {"wheel_speed_limit": 0.6}))
    specs.append(("lpv Hp=20 +4 slots", "lpv", 0.5, 20, {"half_plane_slots": 4}))
    loops = [
        Loop(name, ctl, ts, hp, args.noise, extra=extra)
        for i, (name, ctl, ts, hp, extra) in enumerate(specs)
        if only is None or (ctl in only and (i < n_defaults or only != {"nmpc"}))
    ]
    defaults = [lp for lp in loops if not lp.extra]
    base = {}
    if args.baseline:
        impl = load_baseline(args.baseline)
        for lp in defaults:
            if lp.controller in impl.CONTROLLERS:  # an older tree may lack a controller
                base[lp.name] = Loop(lp.name, lp.controller, lp.ts, lp.horizon, args.noise, impl=impl)
        loops += list(base.values())
    t0 = time.perf_counter()
    if args.alone:
        # blocks of ALONE_BLOCK steps per loop in turn: within a block one controller runs on its own (its
        # data stays in the caches, as in `twin run`); the turns spread a load drift over every loop alike
        for start in range(0, args.solves + 1, ALONE_BLOCK):
            for loop in loops:
                for _ in range(min(ALONE_BLOCK, args.solves + 1 - start)):
                    loop.step()
    else:
        for _ in range(args.solves + 1):
            for loop in loops:
                loop.step()
    elapsed = time.perf_counter() - t0

    results = {loop.name: loop.figures() for loop in loops if loop.impl is None}
    baseline = {}
    for lp in defaults:
        if lp.name in base:
            b = base[lp.name]
            f = b.figures()
            baseline[lp.name] = {
                "wall_p50_us": f["wall_p50_us"],
                "wall_p99_us": f["wall_p99_us"],
                "cpu_p50_us": f["cpu_p50_us"],
                "overhead_p50_us": f.get("overhead_p50_us", math.nan),
                "overhead_p99_us": f.get("overhead_p99_us", math.nan),
                "osqp_p50_us": f.get("osqp_p50_us", math.nan),
                "osqp_p99_us": f.get("osqp_p99_us", math.nan),
                "p50_ratio": results[lp.name]["wall_p50_us"] / f["wall_p50_us"],
                "p99_ratio": results[lp.name]["wall_p99_us"] / f["wall_p99_us"],
                "cpu_p50_ratio": results[lp.name]["cpu_p50_us"] / f["cpu_p50_us"],
                "max_command_difference": float(np.abs(np.array(lp.commands) - np.array(b.commands)).max()),
            }
    lpv = results.get("lpv Ts=0.5 Hp=20", {})
    lpv20 = lpv.get("wall_p99_us", math.nan)
    over = [
        f["overhead_p50_us"]
        for n, f in results.items()
        if n.startswith("lpv Ts=0.5") and "overhead_p50_us" in f
    ]
    summary = {
        "benchmark": "mpc_solve_time",
        "python": platform.python_version(),
        "osqp": osqp.__version__,
        "machine": platform.machine(),
        "noise": args.noise,
        "solves_per_config": args.solves,
        "elapsed_s": elapsed,
        "target": "issue 19: LPV p99 < 300 us at Hp = 20, <= 30 us around OSQP (overhead p50)",
        "lpv_hp20_p99_us": lpv20,
        "lpv_hp20_cpu_p99_us": lpv.get("cpu_p99_us", math.nan),
        "lpv_overhead_p50_us_max": max(over) if over else math.nan,
        "load_average": os.getloadavg()[0],
        "target_met": bool(lpv20 < 300.0 and over and max(over) <= 30.0),
        "configs": results,
        "baseline": {"revision": args.baseline, "configs": baseline} if args.baseline else None,
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"MPC solve time, lemniscate on the kinematic plant, {args.solves} warm-started solves per config"
        f"{', injected error on' if args.noise else ''} (osqp {osqp.__version__}, Python "
        f"{platform.python_version()})"
    )
    head = (
        f"{'config':<22} {'wall p50':>9} {'p99':>6} {'max':>6} {'cpu p50':>8} {'p99':>5} {'osqp p50':>9} "
        f"{'p99':>5} {'over p50':>9} {'p99':>5} {'pre':>4} {'iters':>6} {'setup':>6} {'fb':>3} {'MSE x':>8} "
        f"{'MSE y':>8} {'MSE θ':>8}"
    )
    print(head)
    units = " ".join(f"{'[µs]':>{w}}" for w in (9, 6, 6, 8, 5, 9, 5, 9, 5))
    print(f"{'':<22} {units} {'':>4} {'mean':>6} {'[ms]':>6}")
    for name, f in results.items():
        print(
            f"{name:<22} {f['wall_p50_us']:9.0f} {f['wall_p99_us']:6.0f} {f['wall_max_us']:6.0f} "
            f"{f['cpu_p50_us']:8.0f} {f['cpu_p99_us']:5.0f} "
            f"{f.get('osqp_p50_us', math.nan):9.0f} {f.get('osqp_p99_us', math.nan):5.0f} "
            f"{f.get('overhead_p50_us', math.nan):9.1f} {f.get('overhead_p99_us', math.nan):5.0f} "
            f"{f['preempted']:4d} "
            f"{f['iter_mean']:6.1f} {f['setup_ms']:6.2f} {f['fallbacks']:3d} "
            f"{f['mse_x']:8.1e} {f['mse_y']:8.1e} {f['mse_theta']:8.1e}"
        )

    def ratio(a: str, b: str, what: str) -> None:
        if a in results and b in results:
            fa, fb = results[a], results[b]
            print(
                f"{what}: p50 ×{fa['wall_p50_us'] / fb['wall_p50_us']:.2f}, "
                f"p99 ×{fa['wall_p99_us'] / fb['wall_p99_us']:.2f}"
            )

    for hp in (5, 10, 20):
        ratio(f"lpv Ts=0.5 Hp={hp}", f"nominal Ts=0.5 Hp={hp}", f"LPV / nominal at Hp = {hp:2d}")
    for hp in (5, 10, 20):
        ratio(f"nmpc Ts=0.5 Hp={hp}", f"lpv Ts=0.5 Hp={hp}", f"NMPC / LPV at Hp = {hp:2d}")
    for hp in (5, 20):
        ratio(f"robust Ts=0.5 Hp={hp}", f"lpv Ts=0.5 Hp={hp}", f"robust / LPV at Hp = {hp:2d}")
    ratio("lpv Hp=20 +wheel rows", "lpv Ts=0.5 Hp=20", "families at Hp = 20: +wheel rows")
    ratio("lpv Hp=20 +4 slots", "lpv Ts=0.5 Hp=20", "families at Hp = 20: +4 unused half-plane slots")
    print(
        "where the time goes (µs, p50 / p99): step wall = OSQP's own update + solve + overhead (the Python)"
    )
    for ctl in ("lpv", "nmpc"):
        for hp in (5, 10, 20):
            name = f"{ctl} Ts=0.5 Hp={hp}"
            if name not in results or "overhead_p50_us" not in results[name]:
                continue
            f = results[name]
            line = (
                f"  {name:<18} wall {f['wall_p50_us']:4.0f} / {f['wall_p99_us']:4.0f} = OSQP "
                f"{f['osqp_p50_us']:4.0f} / {f['osqp_p99_us']:4.0f} + overhead {f['overhead_p50_us']:5.1f} / "
                f"{f['overhead_p99_us']:5.1f}"
            )
            if name in baseline and not math.isnan(baseline[name]["overhead_p50_us"]):
                g = baseline[name]
                line += (
                    f"   (baseline {g['wall_p50_us']:4.0f} / {g['wall_p99_us']:4.0f} = "
                    f"{g['osqp_p50_us']:4.0f} / "
                    f"{g['osqp_p99_us']:4.0f} + {g['overhead_p50_us']:5.1f} / {g['overhead_p99_us']:5.1f})"
                )
            print(line)
    if baseline:
        how = f"each loop on its own for {ALONE_BLOCK} steps in turn" if args.alone else "same round robin"
        print(f"this tree / baseline {args.baseline} ({how}): wall p50, p99, CPU p50, max |Δu|")
        for name, f in baseline.items():
            print(
                f"  {name:<22} ×{f['p50_ratio']:.2f}  ×{f['p99_ratio']:.2f}  ×{f['cpu_p50_ratio']:.2f}  "
                f"{f['max_command_difference']:.1e}"
            )
    if lpv:
        print(
            f"target (issue 19) LPV p99 < 300 µs at Hp = 20: wall {lpv20:.0f} µs -> "
            f"{'met' if lpv20 < 300 else 'NOT met'}; ≤ 30 µs around OSQP (overhead p50, Hp 5-20): "
            f"{max(over):.1f} µs -> {'met' if max(over) <= 30 else 'NOT met'} (CPU time p99 "
            f"{lpv['cpu_p99_us']:.0f} µs; 'pre' = solves preempted > 1 ms by other processes, load "
            f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
