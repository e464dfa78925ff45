"""The fault campaign behind ``twin faults``: a matrix of closed-loop runs (kind × wheel × onset × seed ×
reference, tolerance on and off), run in parallel on the engine `twin sweep` runs on
(`twin.experiments.engine`), scored, tabulated and drawn.

Each case is one experiment on the physical twin with the paper's injected error (`case_config`); a run
returns plain data (`run_case`, the engine's task function; `failed_case` when it gives none), so it
crosses process boundaries; `case_key` keys it in the journal. Scores (`score`):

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

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from twin.experiments.engine import Outcome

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


def case_key(case: Case | dict[str, Any]) -> str:
    """Stable 16-hex-digit hash of a case (its fields as sorted JSON): the campaign journal's run key."""
    import hashlib
    import json

    data = asdict(case) if isinstance(case, Case) else case
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def row_key(row: dict[str, Any]) -> str:
    """The `case_key` of a result of `run_case` (or `failed_case`)."""
    return case_key(row["case"])


def failed_case(case: Case, error: str, wall_time: float | None = None) -> dict[str, Any]:
    """The result of a case that gave none (its run raised, its worker died): scored as an error."""
    return {"case": asdict(case), "label": case.label, "error": error, "wall_s": wall_time or 0.0}


def run_matrix(
    cases: list[Case], workers: int | None = None, on_done: Callable[[dict[str, Any]], None] | None = None,
    live: Any = None, *, journal: Any = None, dask: bool = False, scheduler: str | None = None,
    reuse_models: bool = True, progress: str | None = None,
) -> Outcome:  # fmt: skip
    """Run every case on the engine of `twin.experiments.engine`: ``workers`` processes (default: the
    cores, at most the cases; 1 runs in this process), or Dask (``dask``: a local cluster; ``scheduler``:
    at that address). ``on_done`` sees each result as it finishes; ``journal`` (a path): each result is
    appended to it as it finishes and the cases already in it are not run again (errors are). An
    interrupt (Ctrl-C, SIGTERM) ends the campaign with the finished runs kept (`Outcome.interrupted`);
    the workers are killed, not waited for. ``reuse_models``: a worker's runs of the same robot share one
    compiled model (the same results). ``live``: a `twin.viz.live.LiveStream` for a campaign of one case
    (run in this process). `results` puts the outcome's results in the order of ``cases``."""
    import functools
    from pathlib import Path

    from twin.experiments.engine import Batch, default_workers, run_journalled

    workers = min(workers or default_workers(), max(1, len(cases)))
    run = run_case if live is None else functools.partial(run_case, live=live)
    batch = Batch(cases, run, case_key, failed_case, reuse_models)
    opts = dict(progress=progress, on_row=on_done, workers=workers, dask=dask, scheduler=scheduler)
    inline = live is not None or (workers == 1 and not dask and scheduler is None)
    path = Path(journal) if journal is not None else None
    return run_journalled(batch, path, row_key=row_key, redo=_is_error, inline=inline, **opts)


def _is_error(result: dict[str, Any]) -> bool:
    return bool(result.get("error"))


def results(outcome: Outcome, cases: list[Case]) -> list[dict[str, Any]]:
    """The finished results of ``cases`` in their order (a case given twice: its result twice)."""
    return outcome.ordered([case_key(c) for c in cases])


# ------------------------------------------------------------------------------------------ scoring
def _mse_after(r: dict[str, Any], onset: float) -> float:
    t, e2 = np.array(r["mpc_t"]), np.array(r["mpc_e2"])
    m = t >= onset - 1e-9
    return float(np.mean(e2[m])) if m.any() else math.nan


def _new_tally() -> dict[str, Any]:
    return {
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
    }


def _tally_fault_run(
    r: dict[str, Any], pk: dict[str, Any], confusion: dict[str, dict[str, int]],
    baseline: dict[tuple[str, int], dict[str, Any]],
) -> int:  # fmt: skip
    """Add one fault run to its kind's tally ``pk`` and the confusion counts; returns its detections on
    other wheels than the faulty one (runs with tolerance)."""
    c = r["case"]
    inj = r["injected"][0] if r["injected"] else None
    if inj is None:
        return 0
    t0 = inj["t"]
    pk["early"] += sum(1 for d in r["detected"] if d["t"] < t0 - 1e-9)
    mse = _mse_after(r, t0)
    if not c["tolerance"]:
        pk["mse_no_tol"].append(mse)
        pk["outside_no_tol"].append(r["outside_box"])
        return 0
    pk["runs"] += 1
    pk["stopped"] += r["stopped"] is not None
    later = [d for d in r["detected"] if d["t"] >= t0 - 1e-9]
    mine = [d for d in later if d["wheel"] == c["wheel"]]
    first = mine[0] if mine else None
    row = confusion.setdefault(c["kind"], {})
    got = first["kind"] if first else "none"
    row[got] = row.get(got, 0) + 1
    if first is not None:
        pk["detected"] += 1
        pk["delays"].append(first["t"] - t0)
        pk["isolated"] += first["kind"] == c["kind"]
    pk["mse_tol"].append(mse)
    pk["outside_tol"].append(r["outside_box"])
    b = baseline.get((c["reference"], c["seed"]))
    if b is not None:
        pk["mse_free"].append(_mse_after(b, t0))
    return sum(1 for d in later if d["wheel"] != c["wheel"] and c["wheel"] is not None)


def _median(v: list[float]) -> float | None:
    v = [x for x in v if math.isfinite(x)]
    return float(np.median(v)) if v else None


def _kind_figures(pk: dict[str, Any]) -> dict[str, Any]:
    """One kind's line of the table from its tally."""
    d = np.array(pk["delays"])
    n = pk["runs"]
    return {
        "runs": n,
        "detection_rate": pk["detected"] / n if n else None,
        "isolation_accuracy": pk["isolated"] / n if n else None,
        "delay_p50_s": float(np.median(d)) if d.size else None,
        "delay_max_s": float(d.max()) if d.size else None,
        "detections_before_onset": pk["early"],
        "stopped_runs": pk["stopped"],
        "mse_after_tolerance_m2": _median(pk["mse_tol"]),
        "mse_after_no_tolerance_m2": _median(pk["mse_no_tol"]),
        "mse_after_fault_free_m2": _median(pk["mse_free"]),
        "outside_box_tolerance_m": max(pk["outside_tol"]) if pk["outside_tol"] else None,
        "outside_box_no_tolerance_m": max(pk["outside_no_tol"]) if pk["outside_no_tol"] else None,
    }


def _fault_free_figures(free: list[dict[str, Any]]) -> dict[str, Any]:
    """Fault-free runs, simulated minutes, false alarms (per hour) and the statistics' peaks."""
    free_hours = sum(r["t_end"] for r in free) / 3600.0
    false_alarms = sum(len(r["detected"]) for r in free)
    return {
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
    }


def score(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Detection rate, isolation accuracy, delays, false alarms per hour, MSE after the fault (module
    docstring), per kind, plus the confusion counts (injected kind → first detected kind or "none").
    A case whose run gave no result (`failed_case`) is left out and counted in ``errors``."""
    errors = [r for r in results if r.get("error")]
    results = [r for r in results if not r.get("error")]
    free = [r for r in results if r["case"]["kind"] is None]
    baseline = {(r["case"]["reference"], r["case"]["seed"]): r for r in free}
    per_kind: dict[str, dict[str, Any]] = {}
    confusion: dict[str, dict[str, int]] = {}
    wrong_wheel = 0
    for r in results:
        if r["case"]["kind"] is not None:
            pk = per_kind.setdefault(r["case"]["kind"], _new_tally())
            wrong_wheel += _tally_fault_run(r, pk, confusion, baseline)
    diag = sum(r["diagnosis_s"] for r in results)
    samples = sum(r["samples"] for r in results)
    wall = sum(r["wall_s"] for r in results)
    return {
        "kinds": {kind: _kind_figures(pk) for kind, pk in per_kind.items()},
        "confusion": confusion,
        "detections_on_other_wheels": wrong_wheel,
        "fault_free": _fault_free_figures(free),
        "diagnosis_per_sample_us": 1e6 * diag / samples if samples else None,
        "diagnosis_share_of_loop": diag / wall if wall > 0 else None,
        "runs": len(results),
        "errors": len(errors),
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
