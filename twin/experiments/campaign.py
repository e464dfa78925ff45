"""The fault campaign behind ``twin faults``: a matrix of closed-loop runs (kind × wheel × onset × seed ×
reference, tolerance on and off), run in parallel processes, scored, tabulated and drawn.

Each case is one experiment on the physical twin with the paper's injected error (`case_config`); a run
returns plain data (`run_case`), so it crosses process boundaries. Scores (`score`):

- *detected*: a detection of the injected wheel (or, for gyro_bias, of no wheel) at or after the onset;
  *isolated*: its first such detection has the right wheel and the right kind; *delay*: its confirmation
  time − the onset [s];
- *false alarms*: every detection in a fault-free run, and every detection before the onset; per hour of
  simulated fault-free time;
- *position MSE after the fault*: mean over the MPC instants t_k ≥ onset of (x − x_ref)² + (y − y_ref)² of
  the true pose [m²], with tolerance, without, and in the fault-free run of the same reference and seed;
- the test statistics' peaks (`DiagnosisMonitor.peaks`) on fault-free runs: ``calibrate`` turns them into
  thresholds (`twin.faults.thresholds`).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

CAMPAIGN_KINDS = (
    ("locked", None),
    ("free", None),
    ("encoder_stuck", None),
    ("worn", 0.1),
    ("weak", 0.5),
    ("encoder_noise", 1.0),
    ("gyro_bias", 0.05),
)
"""The faults of the default matrix (kind, value)."""
CAMPAIGN_REFERENCES = ("lemniscate", "circle")
SAFETY = 2.0
"""Calibrated threshold = this × the largest fault-free value, at least."""
DELAY_TARGET = {"locked": 0.3, "free": 0.3, "encoder_stuck": 0.3, "worn": 5.0, "weak": 10.0}
"""The issue's delay targets [s] per kind."""


@dataclass(frozen=True)
class Case:
    """One campaign run (kind None: fault-free)."""

    kind: str | None
    wheel: int | None
    value: float | None
    onset: float
    seed: int
    reference: str = "lemniscate"
    tolerance: bool = True
    duration: float = 45.0
    plant: str = "twin"
    noise: float = 1.0
    profile: str | None = None
    """The robot's profile (`twin.experiments.profiles`: a name or a file), None: the nominal robot."""

    @property
    def label(self) -> str:
        from twin.faults.kinds import fault_text

        f = "fault-free" if self.kind is None else fault_text(self.kind, self.wheel, self.onset, self.value)
        return f"{f} {self.reference} seed {self.seed}{'' if self.tolerance else ' no-tolerance'}"


def case_config(case: Case) -> Any:
    """The experiment of ``case``: the paper's scenario with its injected error on ``case.reference``."""
    from twin.experiments.config import ExperimentConfig

    data: dict[str, Any] = {
        "robot": {"plant": case.plant},
        "reference": {"kind": case.reference},
        "estimator": {"noise": case.noise},
        "run": {"seed": case.seed, "duration": case.duration},
        "tolerance": {"enabled": case.tolerance},
    }
    if case.kind is not None:
        f: dict[str, Any] = {"kind": case.kind, "t": case.onset}
        if case.wheel is not None:
            f["wheel"] = case.wheel
        if case.value is not None:
            f["value"] = case.value
        data["faults"] = [f]
    if case.profile is not None:
        from twin.experiments.config import merge
        from twin.experiments.profiles import load_profile

        data = merge(load_profile(case.profile), data)
    return ExperimentConfig.from_dict(data)


class _Track:
    """Collects the true position error at the MPC instants and the box excursion."""

    reads = frozenset({"truth"})

    def __init__(self, box_lo: np.ndarray, box_hi: np.ndarray) -> None:
        self.t: list[float] = []
        self.e2: list[float] = []
        self.lo, self.hi = box_lo, box_hi
        self.outside = 0.0

    def on_sample(self, s: Any) -> None:
        tr = s.readings.truth
        if tr is None:
            return
        p = np.array([tr.x, tr.y])
        self.outside = max(self.outside, float(np.max(self.lo - p)), float(np.max(p - self.hi)))
        if s.step is not None:
            self.t.append(float(s.t))
            self.e2.append(float((tr.x - s.reference[0]) ** 2 + (tr.y - s.reference[1]) ** 2))

    def on_step(self, record: Any) -> None:
        pass

    def on_finish(self, experiment: Any) -> None:
        pass


def run_case(case: Case, live: Any = None) -> dict[str, Any]:
    """Run ``case`` and return plain data (picklable): detections, injected faults, errors, peaks, costs.
    ``live``: a `twin.viz.live.LiveStream` (not yet begun) the run streams to."""
    from twin.experiments.loop import build

    cfg = case_config(case)
    wall0 = time.perf_counter()
    exp = build(cfg)
    c = cfg.controller
    track = _Track(np.array(c.x_min), np.array(c.x_max))
    exp.add_observer(track)
    if live is not None:  # the stream takes the recorder's rows (kept in memory: one run)
        from twin.experiments.record import RunRecorder
        from twin.viz.live import attach

        attach(live)(exp, RunRecorder(exp))
    exp.run()
    wall = time.perf_counter() - wall0
    mon = exp.diagnosis
    return {
        "case": asdict(case),
        "label": case.label,
        "injected": [f.as_dict() for f in exp.injector.injected] if exp.injector else [],
        "detected": [d.as_dict() for d in mon.detections] if mon else [],
        "reconfigured": [r.as_dict() for r in exp.tolerance.reconfigured] if exp.tolerance else [],
        "events": list(exp.tolerance.events) if exp.tolerance else [],
        "stopped": exp.stopped,
        "t_end": exp.t,
        "mpc_t": track.t,
        "mpc_e2": track.e2,
        "outside_box": track.outside,
        "peaks": dict(mon.peaks) if mon else {},
        "diagnosis_s": mon.cost if mon else 0.0,
        "samples": mon.samples if mon else 0,
        "wall_s": wall,
    }


def default_cases(
    kinds: Iterable[tuple[str, float | None]] = CAMPAIGN_KINDS,
    wheels: Iterable[int] = (1, 2, 3),
    onsets: Iterable[float] = (10.0, 25.0),
    seeds: Iterable[int] = (0, 1),
    references: Iterable[str] = CAMPAIGN_REFERENCES,
    free_runs: int = 80,
    duration: float = 45.0,
    no_tolerance: Iterable[str] = ("locked", "free"),
    profile: str | None = None,
) -> list[Case]:
    """The matrix: every kind × wheel × onset × seed × reference with tolerance, the kinds in
    ``no_tolerance`` also without, and ``free_runs`` fault-free runs (seeds 100.., alternating
    references) for the false-alarm rate and the MSE baseline (each fault seed also runs fault-free);
    every run on the robot of ``profile`` (None: nominal)."""
    kinds, wheels, onsets = list(kinds), list(wheels), list(onsets)
    seeds, references, no_tol = list(seeds), list(references), set(no_tolerance)
    cases: list[Case] = []
    for kind, value in kinds:
        for w in [None] if kind in ("gyro_bias", "ir_dead") else wheels:
            for onset in onsets:
                for seed in seeds:
                    for ref in references:
                        cases.append(Case(kind, w, value, onset, seed, ref, True, duration, profile=profile))
                        if kind in no_tol:
                            cases.append(
                                Case(kind, w, value, onset, seed, ref, False, duration, profile=profile)
                            )
    base = [
        Case(None, None, None, 0.0, s, r, True, duration, profile=profile) for s in seeds for r in references
    ]
    extra = [
        Case(None, None, None, 0.0, 100 + k, references[k % len(references)], True, duration, profile=profile)
        for k in range(max(0, free_runs - len(base)))
    ]
    return cases + base + extra


def run_matrix(
    cases: list[Case], workers: int | None = None, on_done: Callable[[dict[str, Any]], None] | None = None,
    live: Any = None,
) -> list[dict[str, Any]]:
    """Run every case in ``workers`` processes (default: the CPU count, at most the cases; 1 runs in
    this process). ``on_done`` sees each result as it finishes, so an interrupt (Ctrl-C, SIGTERM) that
    stops the campaign leaves the caller the finished runs; the workers are killed, not waited for.
    ``live``: a `twin.viz.live.LiveStream` for a campaign of one case (run in this process)."""
    workers = 1 if live is not None else min(workers or os.cpu_count() or 1, max(1, len(cases)))
    results: list[dict[str, Any]] = []
    if workers == 1:
        for c in cases:
            results.append(run_case(c, live))
            if on_done:
                on_done(results[-1])
        return results
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
    try:
        futures = [pool.submit(run_case, c) for c in cases]
        for fut in as_completed(futures):
            results.append(fut.result())
            if on_done:
                on_done(results[-1])
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # a run in progress is lost either way: do not wait for it
            with contextlib.suppress(Exception):
                p.kill()
        raise
    pool.shutdown()
    order = {c: i for i, c in enumerate(cases)}
    results.sort(key=lambda r: order[Case(**r["case"])])
    return results


def _worker_init() -> None:
    """A campaign worker leaves Ctrl-C and SIGTERM to the parent (which kills it when it stops)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


# ------------------------------------------------------------------------------------------ scoring
def _mse_after(r: dict[str, Any], onset: float) -> float:
    t, e2 = np.array(r["mpc_t"]), np.array(r["mpc_e2"])
    m = t >= onset - 1e-9
    return float(np.mean(e2[m])) if m.any() else math.nan


def score(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Detection rate, isolation accuracy, delays, false alarms per hour, MSE after the fault (module
    docstring), per kind, plus the confusion counts (injected kind → first detected kind or "none")."""
    free = [r for r in results if r["case"]["kind"] is None]
    faulty = [r for r in results if r["case"]["kind"] is not None]
    baseline = {(r["case"]["reference"], r["case"]["seed"]): r for r in free}
    free_hours = sum(r["t_end"] for r in free) / 3600.0
    false_alarms = sum(len(r["detected"]) for r in free)
    per_kind: dict[str, dict[str, Any]] = {}
    confusion: dict[str, dict[str, int]] = {}
    wrong_wheel = 0
    for r in faulty:
        c = r["case"]
        kind = c["kind"]
        pk = per_kind.setdefault(
            kind,
            {
                "runs": 0,
                "detected": 0,
                "isolated": 0,
                "delays": [],
                "mse_tol": [],
                "mse_no_tol": [],
                "mse_free": [],
                "outside_tol": [],
                "outside_no_tol": [],
                "early": 0,
                "stopped": 0,
            },
        )
        inj = r["injected"][0] if r["injected"] else None
        if inj is None:
            continue
        t0 = inj["t"]
        early = [d for d in r["detected"] if d["t"] < t0 - 1e-9]
        pk["early"] += len(early)
        mse = _mse_after(r, t0)
        if c["tolerance"]:
            pk["runs"] += 1
            pk["stopped"] += r["stopped"] is not None
            later = [d for d in r["detected"] if d["t"] >= t0 - 1e-9]
            mine = [d for d in later if d["wheel"] == c["wheel"]]
            first = mine[0] if mine else None
            row = confusion.setdefault(kind, {})
            got = first["kind"] if first else "none"
            row[got] = row.get(got, 0) + 1
            if first is not None:
                pk["detected"] += 1
                pk["delays"].append(first["t"] - t0)
                pk["isolated"] += first["kind"] == kind
            wrong_wheel += sum(1 for d in later if d["wheel"] != c["wheel"] and c["wheel"] is not None)
            pk["mse_tol"].append(mse)
            pk["outside_tol"].append(r["outside_box"])
            b = baseline.get((c["reference"], c["seed"]))
            if b is not None:
                pk["mse_free"].append(_mse_after(b, t0))
        else:
            pk["mse_no_tol"].append(mse)
            pk["outside_no_tol"].append(r["outside_box"])
    table = {}
    for kind, pk in per_kind.items():
        d = np.array(pk["delays"])
        n = pk["runs"]

        def med(v: list[float]) -> float | None:
            v = [x for x in v if math.isfinite(x)]
            return float(np.median(v)) if v else None

        table[kind] = {
            "runs": n,
            "detection_rate": pk["detected"] / n if n else None,
            "isolation_accuracy": pk["isolated"] / n if n else None,
            "delay_p50_s": float(np.median(d)) if d.size else None,
            "delay_max_s": float(d.max()) if d.size else None,
            "detections_before_onset": pk["early"],
            "stopped_runs": pk["stopped"],
            "mse_after_tolerance_m2": med(pk["mse_tol"]),
            "mse_after_no_tolerance_m2": med(pk["mse_no_tol"]),
            "mse_after_fault_free_m2": med(pk["mse_free"]),
            "outside_box_tolerance_m": max(pk["outside_tol"]) if pk["outside_tol"] else None,
            "outside_box_no_tolerance_m": max(pk["outside_no_tol"]) if pk["outside_no_tol"] else None,
        }
    diag = sum(r["diagnosis_s"] for r in results)
    samples = sum(r["samples"] for r in results)
    wall = sum(r["wall_s"] for r in results)
    return {
        "kinds": table,
        "confusion": confusion,
        "detections_on_other_wheels": wrong_wheel,
        "fault_free": {
            "runs": len(free),
            "simulated_min": free_hours * 60.0,
            "false_alarms": false_alarms,
            "false_alarms_per_hour": false_alarms / free_hours if free_hours > 0 else None,
            "peaks": {
                **{
                    k: max((r["peaks"].get(k, 0.0) for r in free), default=0.0)
                    for k in ("speed", "worn", "bias", "noise")
                },
                "fit_ratio": min((r["peaks"].get("fit_ratio", 1.0) for r in free), default=1.0),
            },
        },
        "diagnosis_per_sample_us": 1e6 * diag / samples if samples else None,
        "diagnosis_share_of_loop": diag / wall if wall > 0 else None,
        "runs": len(results),
        "run_wall_s": wall,
    }


def calibrate(peaks: dict[str, float]) -> dict[str, dict[str, float]]:
    """Thresholds from fault-free peaks: `SAFETY` × the peak, beside the current defaults."""
    from twin.faults import thresholds as th

    current = {
        "speed": th.SPEED_THRESHOLD,
        "worn": th.WORN_THRESHOLD,
        "bias": th.BIAS_THRESHOLD,
        "noise": th.NOISE_THRESHOLD,
    }
    return {
        k: {
            "fault_free_peak": peaks.get(k, 0.0),
            "suggested": SAFETY * peaks.get(k, 0.0),
            "current": v,
            "margin": v / peaks[k] if peaks.get(k) else math.inf,
        }
        for k, v in current.items()
    }


def confusion_figure(confusion: dict[str, dict[str, int]], path: Any) -> None:
    """Injected kind (rows) × first detected kind on that wheel (columns), counts; PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.faults.kinds import FAULT_KINDS

    rows = [k for k in FAULT_KINDS if k in confusion]
    cols = [k for k in FAULT_KINDS if any(k in confusion[r] for r in rows)] + ["none"]
    m = np.array([[confusion[r].get(c, 0) for c in cols] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(1.1 * len(cols) + 2.5, 0.6 * len(rows) + 2.0))
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(rows)):
        for j in range(len(cols)):
            if m[i, j]:
                ax.text(
                    j,
                    i,
                    f"{int(m[i, j])}",
                    ha="center",
                    va="center",
                    color="white" if share[i, j] > 0.6 else "black",
                )
    ax.set_xticks(range(len(cols)), cols, rotation=35, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("first detection on the faulty wheel")
    ax.set_ylabel("injected fault")
    ax.set_title("twin faults: isolation (runs with tolerance)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
