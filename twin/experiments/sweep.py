"""Monte Carlo sweeps: a base configuration plus axes, run as many seeded experiments in parallel.

A sweep is a base `ExperimentConfig`, a list of `Axis` (a dotted config key and its values, or a range
``lo..hi`` sampled uniformly) and a list of seeds. `Sweep.runs` expands it into `RunSpec`s, the full grid
(every combination of axis values × every seed) or, with ``samples``, that many random combinations
(seeded by ``sample_seed``) × every seed. Each run is keyed by a stable hash of its resolved config
(`run_key`), so a rerun into the same folder skips what finished.

A run is ``execute(task) -> row``: a flat dict with the run's key and index, its axis values, its seed,
every figure of its summary flattened (``mse.x``, ``constraints.position_violation``, ...; NaN as None),
``mse.xy`` (= mse.x + mse.y, the position MSE [m²]), ``failed`` (an error, or the MPC's fallback stopped
the robot), ``error`` (one line, None if it ran), and the non-deterministic ``wall_time``, ``cpu_time``
[s], ``host``, ``worker_pid`` (`NON_DETERMINISTIC`; every other column is a function of the config and
the seed).

Engines (`run_sweep`, on `twin.experiments.engine`, which `twin faults` runs on too): worker processes that
import the stack once and run many experiments, each fed one task at a time over its own pipe (a killed
worker's run is retried on a fresh worker, up to `twin.experiments.engine.MAX_ATTEMPTS` times, then
recorded as failed); or a Dask cluster, local (`distributed.LocalCluster`, one single-threaded worker
process per core, on 127.0.0.1) or at a scheduler's address (the workers need ``twin`` importable). The
rows are the same either way.

The sweep folder:

    sweep.toml        the base config with a [sweep] table (``twin sweep --config`` it to rerun or resume)
    rows.jsonl        one JSON line per finished run, appended and flushed as each finishes: the record a
                      rerun resumes from (a partial last line after a kill is ignored)
    results.parquet   one row per run of this sweep, in plan order (or results.csv), rewritten at the end
                      and after an interruption
    aggregate.json    per axis value: runs, failure rate, box-violation rate, mean/p50/p95/max of metrics
    fig_sweep_mse.png, fig_sweep_box.png   MSE distribution and box-violation rate per axis value
    runs/<key>/       each run's folder (config.toml, timeseries.csv, summary.json) when asked
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import socket
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin._validate import output_dir, written_toml
from twin.errors import ConfigError
from twin.experiments.config import ExperimentConfig
from twin.experiments.engine import Batch, OnRow, Outcome, default_workers, one_line, run_journalled
from twin.experiments.engine import Journal as Journal  # the sweep's journal is the engine's
from twin.experiments.engine import load_journal as load_journal

JOURNAL_FILE = "rows.jsonl"
SWEEP_FILE = "sweep.toml"
AGGREGATE_FILE = "aggregate.json"
RESULTS_FILES = {"parquet": "results.parquet", "csv": "results.csv"}
FIGURE_FILES = ("fig_sweep_mse.png", "fig_sweep_box.png")
MAX_RUNS = 1_000_000
"""Most runs in one sweep."""
MAX_SEED = 2**32 - 1
NON_DETERMINISTIC = ("wall_time", "cpu_time", "host", "worker_pid")
"""Row columns that vary between identical runs; so do those starting with `NON_DETERMINISTIC_PREFIXES`."""
NON_DETERMINISTIC_PREFIXES = ("timing.", "solve_time.")
"""Measured wall-clock figures of the summary (loop timing, OSQP solve times)."""
DEFAULT_METRICS = ("mse.xy", "mse.x", "mse.y", "mse.theta", "constraints.position_violation")
_SKIPPED_SUMMARY = ("mse_definition", "paper_mse")  # constant text and constants, not figures
_RANGE_BINS = 5


# -------------------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Axis:
    """One swept configuration key.

    Attributes:
        key: Dotted configuration key, e.g. ``controller.horizon``.
        values: The values of a grid axis (TOML values).
        low, high: Bounds of a range axis (uniform samples, random sweeps only).
    """

    key: str
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None

    @property
    def is_range(self) -> bool:
        return self.low is not None

    def to_toml_value(self) -> Any:
        return {"min": self.low, "max": self.high} if self.is_range else list(self.values)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its place in the plan, its axis values and seed, its resolved config."""

    index: int
    key: str
    axes: Mapping[str, Any]
    seed: int
    config: ExperimentConfig


def run_key(config: ExperimentConfig) -> str:
    """Stable 16-hex-digit hash of a run's config (its TOML text: every value, in declaration order)."""
    return hashlib.sha256(config.to_toml().encode()).hexdigest()[:16]


def parse_seeds(text: str | int | Sequence[int]) -> tuple[int, ...]:
    """Seeds from ``"0-99"``, ``"1,5,9"``, ``"0-4,10"``, one number, or a list; distinct, in order."""
    if isinstance(text, bool):
        raise ConfigError(f"--seeds must be N, A-B or a list like 0-4,10; got {text!r}")
    if isinstance(text, int):
        items: list[Any] = [text]
    elif isinstance(text, str):
        items = [p.strip() for p in text.split(",")]
    else:
        items = list(text)
    seeds: list[int] = []
    for item in items:
        lo = hi = None
        if isinstance(item, int) and not isinstance(item, bool):
            lo = hi = item
        elif isinstance(item, str):
            a, sep, b = item.partition("-")
            try:
                lo = int(a)
                hi = int(b) if sep else lo
            except ValueError:
                lo = None
        if lo is None or hi is None or lo < 0 or hi > MAX_SEED or hi < lo:
            raise ConfigError(
                f"--seeds must be N, A-B (0 <= A <= B <= {MAX_SEED}) or a list like 0-4,10; got {item!r}"
            )
        if hi - lo + len(seeds) >= MAX_RUNS:
            raise ConfigError(f"--seeds gives more than {MAX_RUNS} seeds: {item!r}")
        seeds.extend(range(lo, hi + 1))
    if not seeds:
        raise ConfigError("--seeds lists no seed")
    return tuple(dict.fromkeys(seeds))


def format_seeds(seeds: Sequence[int]) -> str:
    """The shortest ``parse_seeds`` text for ``seeds`` (runs of consecutive seeds as A-B)."""
    parts, i = [], 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        parts.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return ",".join(parts)


def _toml_value(text: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_axis(item: str) -> Axis:
    """``KEY=V1,V2,...`` (TOML values, e.g. ``controller.q=[1,1,1],[2,2,2]``; bare words are strings) or
    ``KEY=LO..HI`` (a range, for random sweeps) as an `Axis` (values not yet checked)."""
    import tomllib

    key, sep, text = item.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key:
        raise ConfigError(f"--set takes KEY=V1,V2,... (e.g. controller.horizon=5,10,20), got {item!r}")
    lo, dots, hi = text.partition("..")
    if dots:
        a, b = _toml_value(lo.strip()), _toml_value(hi.strip())
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b)):
            raise ConfigError(f"sweep axis {key}: a range is LO..HI with two numbers, got {text!r}")
        return Axis(key, low=float(a), high=float(b))
    if not text:
        return Axis(key, ())
    try:
        values = tomllib.loads(f"v = [{text}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [_toml_value(v.strip()) for v in text.split(",")]
    return Axis(key, tuple(values))


def axes_from_table(table: Mapping[str, Any], where: str = "sweep.axes") -> list[Axis]:
    """Axes from a TOML table: ``key = [v1, v2]``, ``key = {min = LO, max = HI}`` or ``key = v``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table of KEY = [values], got {table!r}")
    axes = []
    for key, v in table.items():
        if isinstance(v, Mapping):
            if set(v) != {"min", "max"}:
                raise ConfigError(f"sweep axis {key}: a range table has exactly min and max, got {dict(v)!r}")
            nums = [v["min"], v["max"]]
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in nums):
                raise ConfigError(f"sweep axis {key}: min and max must be numbers, got {dict(v)!r}")
            axes.append(Axis(key, low=float(nums[0]), high=float(nums[1])))
        elif isinstance(v, list):
            axes.append(Axis(key, tuple(v)))
        else:
            axes.append(Axis(key, (v,)))
    return axes


def check_axes(base: ExperimentConfig, axes: Sequence[Axis]) -> None:
    """Every axis value valid on ``base`` (one-line ConfigError naming the key otherwise)."""
    seen = set()
    for ax in axes:
        if ax.key in seen:
            raise ConfigError(f"sweep axis {ax.key} is given twice")
        seen.add(ax.key)
        if ax.key == "run.seed":
            raise ConfigError("sweep axis run.seed: give seeds with --seeds (or seeds = in [sweep])")
        if ax.is_range:
            if not (math.isfinite(ax.low) and math.isfinite(ax.high) and ax.low < ax.high):
                raise ConfigError(f"sweep axis {ax.key}: a range needs LO < HI, got {ax.low!r}..{ax.high!r}")
            values: Iterable[Any] = (ax.low, ax.high)
        elif not ax.values:
            raise ConfigError(f"sweep axis {ax.key} has no values (give KEY=V1,V2,...)")
        else:
            values = ax.values
        for v in values:
            try:
                base.with_overrides({ax.key: v})
            except ConfigError as e:
                msg = str(e)
                raise ConfigError(msg if ax.key in msg else f"sweep axis {ax.key} = {v!r}: {msg}") from None


@dataclass(frozen=True)
class Sweep:
    """A base configuration, the axes and the seeds; ``samples`` random combinations instead of the grid.

    Attributes:
        base: The configuration every run starts from.
        axes: The swept keys.
        seeds: ``run.seed`` of each run (every combination runs with every seed).
        samples: None: the full grid; else that many random combinations (needed for range axes).
        sample_seed: Seed of the random combinations.
    """

    base: ExperimentConfig = field(default_factory=ExperimentConfig)
    axes: tuple[Axis, ...] = ()
    seeds: tuple[int, ...] = (0,)
    samples: int | None = None
    sample_seed: int = 0

    def __post_init__(self) -> None:
        check_axes(self.base, self.axes)
        if self.samples is None and any(a.is_range for a in self.axes):
            key = next(a.key for a in self.axes if a.is_range)
            raise ConfigError(f"sweep axis {key} is a range LO..HI: give --samples N for a random sweep")
        if self.samples is not None and not 1 <= self.samples <= MAX_RUNS:
            raise ConfigError(f"--samples must be an integer in [1, {MAX_RUNS}], got {self.samples}")
        if not self.seeds:
            raise ConfigError("--seeds lists no seed")
        n = (self.samples or math.prod(len(a.values) for a in self.axes)) * len(self.seeds)
        if n > MAX_RUNS:
            raise ConfigError(f"the sweep has {n} runs; at most {MAX_RUNS}")

    def combinations(self) -> list[dict[str, Any]]:
        """The axis values of each point, in plan order."""
        if self.samples is None:
            return [
                dict(zip([a.key for a in self.axes], combo, strict=True))
                for combo in itertools.product(*(a.values for a in self.axes))
            ]
        rng = np.random.default_rng(self.sample_seed)
        out = []
        for _ in range(self.samples):
            point = {}
            for a in self.axes:
                if a.is_range:
                    point[a.key] = float(rng.uniform(a.low, a.high))
                else:
                    point[a.key] = a.values[int(rng.integers(len(a.values)))]
            out.append(point)
        return out

    def runs(self) -> list[RunSpec]:
        """Every run, in plan order (points × seeds); a combination the config rejects is an error."""
        out: list[RunSpec] = []
        for point in self.combinations():
            try:
                cfg = self.base.with_overrides(point)
            except ConfigError as e:
                raise ConfigError(f"sweep point {_point_text(point)}: {e}") from None
            for seed in self.seeds:
                rcfg = cfg.with_overrides({"run.seed": seed})
                out.append(RunSpec(len(out), run_key(rcfg), point, seed, rcfg))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The base config's data with a ``[sweep]`` table (what `from_dict` reads)."""
        sw: dict[str, Any] = {"seeds": format_seeds(self.seeds)}
        if self.samples is not None:
            sw["samples"] = self.samples
            sw["sample_seed"] = self.sample_seed
        sw["axes"] = {a.key: a.to_toml_value() for a in self.axes}
        return {"sweep": sw, **self.base.to_dict()}

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        axes: Sequence[Axis] = (),
        base_overrides: Mapping[str, Any] | None = None,
        seeds: Sequence[int] | None = None,
        samples: int | None = None,
        sample_seed: int | None = None,
    ) -> Sweep:
        """A sweep from a TOML file's data (its ``[sweep]`` table + the base config); ``axes`` add to or
        replace the file's, the other arguments override the file's values when given."""
        data = dict(data)
        table = data.pop("sweep", {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"[sweep] must be a table, got {table!r}")
        unknown = set(table) - {"seeds", "samples", "sample_seed", "axes"}
        if unknown:
            raise ConfigError(
                f"unknown key {', '.join('sweep.' + k for k in sorted(unknown))}; "
                "valid keys in sweep: seeds, samples, sample_seed, axes"
            )
        base = ExperimentConfig.from_dict(data).with_overrides(base_overrides or {})
        by_key = {a.key: a for a in axes_from_table(table.get("axes", {}))}
        for a in axes:
            by_key.pop(a.key, None)
        all_axes = (*by_key.values(), *axes)
        if seeds is None:
            seeds = parse_seeds(table.get("seeds", 0))
        if samples is None:
            samples = table.get("samples")
        if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int)):
            raise ConfigError(f"sweep.samples must be an integer in [1, {MAX_RUNS}], got {samples!r}")
        if sample_seed is None:
            sample_seed = table.get("sample_seed", 0)
        if (
            isinstance(sample_seed, bool)
            or not isinstance(sample_seed, int)
            or not 0 <= sample_seed <= MAX_SEED
        ):
            raise ConfigError(f"sweep.sample_seed must be an integer in [0, {MAX_SEED}], got {sample_seed!r}")
        return cls(base, tuple(all_axes), tuple(seeds), samples, sample_seed)


def _point_text(point: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in point.items()) or "(base)"


# ------------------------------------------------------------------------------------- one run
def _task(spec: RunSpec, out: Path | None, keep_runs: bool, live: str | None = None) -> dict[str, Any]:
    run_dir = str(out / "runs" / spec.key) if keep_runs and out is not None else None
    return {
        "live": live,
        "index": spec.index,
        "key": spec.key,
        "axes": dict(spec.axes),
        "seed": spec.seed,
        "config": spec.config.to_dict(),
        "run_dir": run_dir,
    }


def task_key(task: Mapping[str, Any]) -> str:
    """A sweep task's run key (`run_key` of its config)."""
    return task["key"]


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys, lists of numbers as ``key[i]``, other values as JSON text."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)) and all(_is_scalar(x) for x in v):
            for i, x in enumerate(v):
                out[f"{name}[{i}]"] = _plain(x)
        elif _is_scalar(v):
            out[name] = _plain(v)
        else:
            out[name] = json.dumps(_jsonable(v))
    return out


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str, np.generic))


def _plain(v: Any) -> Any:
    """A plain Python scalar; NaN and infinities become None (missing), as in the JSON summaries."""
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _jsonable(v: Any) -> Any:
    from twin.serialize import jsonable

    return jsonable(v)


def _axis_cell(v: Any) -> Any:
    """An axis value as a table cell (vectors and tables as their JSON text)."""
    return v if _is_scalar(v) else json.dumps(v)


def _base_row(task: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run": task["key"], "index": task["index"]}
    row.update({k: _axis_cell(v) for k, v in task["axes"].items()})
    row["seed"] = task["seed"]
    return row


def failed_row(task: Mapping[str, Any], error: str, wall_time: float | None = None) -> dict[str, Any]:
    """The row of a run that did not produce a summary."""
    row = _base_row(task)
    row.update(failed=True, error=error, wall_time=wall_time, host=socket.gethostname(), worker_pid=None)
    return row


def execute(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one task (see `Sweep`/`_task`) and return its row; an exception in the run becomes its error.
    The engine (`twin.experiments.engine`) runs it within `twin.robot.sim.reusing_models` unless asked
    not to."""
    from twin.experiments.record import run_experiment

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        cfg = ExperimentConfig.from_dict(task["config"])
        live = None
        if task.get("live"):  # a single run streamed to a viewer (`twin.viz.live`)
            from twin.viz.live import Endpoint, LiveStream, attach

            live = LiveStream(Endpoint(task["live"]))
        try:
            result = run_experiment(cfg, out=task.get("run_dir"), on_build=attach(live) if live else None)
        finally:
            if live is not None:
                from dataclasses import asdict

                stats = asdict(live.close())
        if live is not None:
            result.summary["live"] = stats
    except Exception as e:  # a failing run is recorded, never stops the sweep
        return failed_row(task, one_line(e), time.perf_counter() - t0) | {"worker_pid": os.getpid()}
    summary = {k: v for k, v in result.summary.items() if k not in _SKIPPED_SUMMARY}
    row = _base_row(task)
    row.update(flatten(summary))
    mx, my = row.get("mse.x"), row.get("mse.y")
    row["mse.xy"] = mx + my if isinstance(mx, float) and isinstance(my, float) else None
    row["failed"] = bool(result.stopped)
    row["error"] = None
    row["wall_time"] = time.perf_counter() - t0
    row["cpu_time"] = time.process_time() - c0
    row["host"] = socket.gethostname()
    row["worker_pid"] = os.getpid()
    return row


def deterministic(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` without the columns that vary between identical runs (`NON_DETERMINISTIC`)."""
    return {
        k: v
        for k, v in row.items()
        if k not in NON_DETERMINISTIC and not k.startswith(NON_DETERMINISTIC_PREFIXES)
    }


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r))


def write_table(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """``rows`` as Parquet (``.parquet``, pyarrow) or CSV, written to a temporary file then renamed."""
    cols = _columns(rows)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        arrays = {c: _arrow_column([r.get(c) for r in rows], pa) for c in cols}
        pq.write_table(pa.table(arrays), tmp)
    else:
        import csv

        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    os.replace(tmp, path)
    return path


def _arrow_column(values: list[Any], pa: Any) -> Any:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else v if isinstance(v, str) else json.dumps(v) for v in values])


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results file written by `write_table` (Parquet; CSV cells come back as text)."""
    p = Path(path)
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(p).to_pylist()
    import csv

    with p.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------ aggregates
def _stats(values: Sequence[float]) -> dict[str, float | None]:
    v = np.array([x for x in values if isinstance(x, (int, float)) and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "p50": None, "p95": None, "max": None}
    return {
        "mean": float(v.mean()),
        "p50": float(np.percentile(v, 50)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def _groups(rows: Sequence[Mapping[str, Any]], axis: Axis) -> list[tuple[Any, list[Mapping[str, Any]]]]:
    """Rows per axis value (a range axis: per one of `_RANGE_BINS` equal bins, labelled ``[lo, hi)``)."""
    if axis.is_range:
        edges = np.linspace(axis.low, axis.high, _RANGE_BINS + 1)
        groups: list[tuple[Any, list[Mapping[str, Any]]]] = []
        for i in range(_RANGE_BINS):
            lo, hi = edges[i], edges[i + 1]
            last = i == _RANGE_BINS - 1
            members = [r for r in rows if lo <= r[axis.key] < hi or (last and r[axis.key] == hi)]
            groups.append((f"[{lo:.4g}, {hi:.4g}{']' if last else ')'}", members))
        return groups
    return [(_axis_cell(v), [r for r in rows if r.get(axis.key) == _axis_cell(v)]) for v in axis.values]


def _group_stats(members: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> dict[str, Any]:
    n = len(members)
    failed = sum(1 for r in members if r.get("failed"))
    errors = sum(1 for r in members if r.get("error"))
    ok = [r for r in members if not r.get("error")]
    viol = [r.get("constraints.position_violation") for r in ok]
    viol = [v for v in viol if isinstance(v, (int, float))]
    return {
        "runs": n,
        "failed": failed,
        "errors": errors,
        "failure_rate": failed / n if n else None,
        "box_violation_rate": sum(1 for v in viol if v > 0) / len(viol) if viol else None,
        **{m: _stats([r.get(m) for r in ok]) for m in metrics},
    }


def aggregate(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[Axis], metrics: Sequence[str] = DEFAULT_METRICS
) -> dict[str, Any]:
    """``{"all": stats, "axes": {key: [{"value": v, **stats}, ...]}}`` for axes with more than one value;
    stats: runs, failed, errors, failure_rate, box_violation_rate (share of runs whose true path left the
    position box), and mean/p50/p95/max of each metric over the runs without error."""
    out: dict[str, Any] = {"all": _group_stats(rows, metrics), "axes": {}}
    for ax in axes:
        if ax.is_range or len(ax.values) > 1:
            out["axes"][ax.key] = [{"value": v, **_group_stats(m, metrics)} for v, m in _groups(rows, ax)]
    return out


def aggregate_text(agg: Mapping[str, Any], metric: str) -> list[str]:
    """The aggregate as table lines for one metric."""
    head = f"  {'':<34} {'runs':>5} {'failed':>7} {'mean':>10} {'p50':>10} {'p95':>10} {'max':>10} {'box':>6}"
    lines = [f"  {metric} per axis value (box: share of runs leaving the position box)", head]

    def fmt(label: str, g: Mapping[str, Any]) -> str:
        s = g.get(metric) or {}
        nums = " ".join(
            f"{s.get(k):>10.3e}" if s.get(k) is not None else f"{'-':>10}"
            for k in ("mean", "p50", "p95", "max")
        )
        fr = g["failure_rate"]
        box = g["box_violation_rate"]
        return (
            f"  {label[:34]:<34} {g['runs']:>5} {'-' if fr is None else f'{100 * fr:.0f} %':>7} {nums} "
            f"{'-' if box is None else f'{100 * box:.0f} %':>6}"
        )

    for key, groups in agg["axes"].items():
        for g in groups:
            lines.append(fmt(f"{key} = {g['value']}", g))
    lines.append(fmt("all", agg["all"]))
    return lines


METRIC_TEXT = {
    "mse.xy": (
        "mse.xy = mse.x + mse.y [m²]",
        "mse.xy: position MSE, the mean over the MPC instants of (truth − reference)² in x plus that in y",
    ),
    "mse.x": ("mse.x [m²]", "mse.x: mean over the MPC instants of (x_true − x_ref)²"),
    "mse.y": ("mse.y [m²]", "mse.y: mean over the MPC instants of (y_true − y_ref)²"),
    "mse.theta": (
        "mse.theta [rad²]",
        "mse.theta: mean over the MPC instants of the wrapped (θ_true − θ_ref)²",
    ),
}
"""Axis label and caption of a figure's metric (others are labelled by their key)."""


def _box_counts(members: Sequence[Mapping[str, Any]]) -> tuple[int, int]:
    """(runs whose true path left the position box, runs with a position check), runs without error."""
    viol = [r.get("constraints.position_violation") for r in members if not r.get("error")]
    viol = [v for v in viol if isinstance(v, (int, float))]
    return sum(1 for v in viol if v > 0), len(viol)


def sweep_figures(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[Axis], metric: str = "mse.xy"
) -> dict[str, Any]:
    """``{file name: matplotlib Figure}``: the metric's distribution (box plots) and the share of runs
    leaving the position box, per value of each swept axis; empty without a run that ran."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    swept = [a for a in axes if a.is_range or len(a.values) > 1]
    ok = [r for r in rows if not r.get("error")]
    if not ok:
        return {}
    panels = swept or [None]
    errors = len(rows) - len(ok)
    ran = f"{len(ok)} run{'s' if len(ok) != 1 else ''}" + (
        f" ({errors} with an error left out)" if errors else ""
    )
    label, caption = METRIC_TEXT.get(metric, (metric, ""))
    figs: dict[str, Any] = {}
    for name, kind in zip(FIGURE_FILES, ("dist", "box"), strict=True):
        fig = Figure(figsize=(max(6.0, 4.5 * len(panels)), 4.2), layout="constrained")
        FigureCanvasAgg(fig)
        if kind == "dist":
            fig.suptitle(f"Sweep: {metric} per axis value, {ran}", fontsize=11)
            if caption:
                fig.supxlabel(caption, fontsize=8, color="0.3")
        else:
            fig.suptitle(f"Sweep: runs whose true path left the position box, {ran}", fontsize=11)
        left, checked = _box_counts(ok)
        for i, ax in enumerate(panels):
            plot = fig.add_subplot(1, len(panels), i + 1)
            groups = _groups(ok, ax) if ax is not None else [("all", ok)]
            labels = [f"{v}\n(n = {len(m)})" for v, m in groups]
            if kind == "dist":
                data = [[r[metric] for r in m if isinstance(r.get(metric), (int, float))] for _, m in groups]
                plot.boxplot([d if d else [math.nan] for d in data], tick_labels=labels)
                if all(x > 0 for d in data for x in d) and any(data):
                    plot.set_yscale("log")
                plot.set_ylabel(label)
            elif left == 0:
                plot.set_axis_off()
                plot.text(
                    0.5,
                    0.5,
                    f"no run left the position box\n(0 of {checked} runs)",
                    ha="center",
                    va="center",
                    fontsize=13,
                    transform=plot.transAxes,
                )
            else:
                counts = [_box_counts(m) for _, m in groups]
                rates = [100 * k / n if n else 0.0 for k, n in counts]
                bars = plot.bar(labels, rates)
                plot.bar_label(bars, labels=[f"{k} of {n}" for k, n in counts], fontsize=8)
                plot.set_ylim(0, 110)
                plot.set_ylabel("runs leaving the position box [%]")
            if kind == "dist" or left:
                plot.set_xlabel(ax.key if ax is not None else "all runs")
                plot.grid(True, axis="y", alpha=0.3)
        figs[name] = fig
    return figs


def write_figures(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[Axis], out: Path, metric: str = "mse.xy"
) -> list[str]:
    """`sweep_figures` saved as PNGs in ``out``; the file names."""
    names = []
    for name, fig in sweep_figures(rows, axes, metric).items():
        fig.savefig(out / name, dpi=100)
        names.append(name)
    return names


# ------------------------------------------------------------------------------------ the sweep
@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        out: The sweep folder.
        rows: One row per run of the plan that has finished (now or before), in plan order.
        total: Runs in the plan.
        ran: Runs finished by this call.
        skipped: Runs found finished in the folder and not run again.
        failed: Rows with ``failed`` set (an error, or the MPC stopped the robot).
        retried: Runs started again after their worker died (local workers).
        wall: Wall time of this call [s].
        aggregate: See `aggregate`.
        files: Files written in ``out``.
        interrupted: True if Ctrl-C stopped the sweep (the finished rows are kept).
    """

    out: Path
    rows: list[dict[str, Any]]
    total: int
    ran: int
    skipped: int
    failed: int
    retried: int
    wall: float
    aggregate: dict[str, Any]
    files: list[str]
    interrupted: bool = False


def _check_run_options(fmt: str, workers: int | None) -> int:
    """``--format`` and ``--workers`` valid (one-line ConfigError otherwise); the workers to use."""
    if fmt not in RESULTS_FILES:
        raise ConfigError(f"--format must be one of {', '.join(RESULTS_FILES)}; got {fmt!r}")
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise ConfigError(f"--workers must be an integer in [1, 1024], got {workers!r}")
    return workers


def _check_live(live: str | None, specs: Sequence[RunSpec]) -> None:
    if live is not None and len(specs) != 1:
        raise ConfigError(
            f"--live streams a single run; this sweep has {len(specs)} runs (give each axis one value "
            "and one seed, e.g. --seeds 0)"
        )


def _write_outputs(
    sweep: Sweep, specs: Sequence[RunSpec], out: Path, done: Outcome, fmt: str, figures: bool,
    metrics: Sequence[str],
) -> SweepResult:  # fmt: skip
    """The table, the aggregates and (unless interrupted) the figures of the finished runs in ``out``."""
    rows = done.ordered(list(dict.fromkeys(s.key for s in specs)))
    files = [SWEEP_FILE, JOURNAL_FILE]
    if rows:
        write_table(rows, out / RESULTS_FILES[fmt])
        files.append(RESULTS_FILES[fmt])
    agg = aggregate(rows, sweep.axes, metrics)
    (out / AGGREGATE_FILE).write_text(json.dumps(_jsonable(agg), indent=2) + "\n")
    files.append(AGGREGATE_FILE)
    interrupted = done.interrupted is not None
    if figures and not interrupted and rows:
        files.extend(write_figures(rows, sweep.axes, out, metrics[0]))
    failed = sum(1 for r in rows if r.get("failed"))
    return SweepResult(
        out, rows, len(specs), done.ran, done.skipped, failed, done.retried, done.wall, agg, files,
        interrupted,
    )  # fmt: skip


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    workers: int | None = None,
    dask: bool = False,
    scheduler: str | None = None,
    keep_runs: bool = False,
    fmt: str = "parquet",
    retry_failed: bool = False,
    figures: bool = True,
    metrics: Sequence[str] = DEFAULT_METRICS,
    show_progress: bool = False,
    on_row: OnRow | None = None,
    reuse_models: bool = True,
    force: bool = False,
    live: str | None = None,
) -> SweepResult:
    """Run every run of ``sweep`` not yet in ``out`` (see the module docstring) on the engine of
    `twin.experiments.engine`; Ctrl-C keeps what finished, writes the table and re-raises. ``on_row`` sees
    each row as it is recorded. An existing folder that is not a sweep folder (no journal) and holds files
    is refused unless ``force``. ``reuse_models``: a worker copies the compiled model of an earlier run of
    the same robot instead of building it again (identical rows; False builds every run's model, e.g. to
    measure the difference). ``live``: a rerun gRPC URL the run streams to (`twin.viz.live`; only for a
    sweep of one run)."""
    workers = _check_run_options(fmt, workers)
    out = output_dir("--out", out, force=force, resume_marker=JOURNAL_FILE)
    specs = sweep.runs()
    _check_live(live, specs)
    (out / SWEEP_FILE).write_text(
        written_toml("# twin sweep plan: twin sweep --config FILE", sweep.to_toml())
    )
    tasks = [_task(s, out, keep_runs, live) for s in specs]
    batch = Batch(tasks, execute, task_key, failed_row, reuse_models)
    done = run_journalled(
        batch,
        out / JOURNAL_FILE,
        redo=(lambda r: bool(r.get("error"))) if retry_failed else None,
        progress="twin sweep" if show_progress else None,
        on_row=on_row,
        workers=workers,
        dask=dask,
        scheduler=scheduler,
    )
    result = _write_outputs(sweep, specs, out, done, fmt, figures, metrics)
    if done.interrupted is not None:
        raise done.interrupted
    return result
