"""``twin sweep``: many seeded experiments over a base configuration and axes, in parallel.

``--set KEY=V1,V2,...`` sweeps a configuration key over values (one value: a fixed setting), ``KEY=LO..HI``
over a range (random sweeps, ``--samples N``); ``--config FILE.toml`` gives the base configuration and
may carry a ``[sweep]`` table (``seeds``, ``samples``, ``sample_seed``, ``[sweep.axes]``), as the sweep
folder's ``sweep.toml`` does. Runs go to ``--workers`` processes (default: the cores), or to Dask
(``--dask``: a local cluster; ``--scheduler tcp://HOST:PORT``: a running one). Results, resuming and the
folder's files: `twin.experiments.sweep`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from twin._validate import timestamped_dir
from twin.cli import Summary
from twin.errors import ConfigError

SWEEPS_DIR = Path("sweeps")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="sweep a configuration key over values (TOML values, e.g. controller.horizon=5,10,20 or "
        "controller.q=[1,1,1],[5,5,1]); one value sets it for every run; KEY=LO..HI: a range for "
        "--samples (repeatable; keys: twin run --keys)",
    )
    p.add_argument("--seeds", metavar="SEEDS", help="run.seed of each run: N, A-B or a list (default 0)")
    p.add_argument("--samples", metavar="N", help="N random combinations of the axes instead of the grid")
    p.add_argument("--sample-seed", metavar="N", help="seed of the random combinations (default 0)")
    p.add_argument("--config", type=Path, metavar="FILE.toml", help="base configuration, may hold [sweep]")
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="every run on the robot of a profile, under --config (a named one such as 'lab', or a TOML "
        "file from twin calibrate)",
    )
    p.add_argument("--workers", metavar="N", help="worker processes (default: the cores)")
    p.add_argument("--dask", action="store_true", help="run on a local Dask cluster of --workers processes")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on the Dask scheduler at this address")
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="sweep folder (default sweeps/<timestamp>); a sweep folder again: resume it",
    )
    p.add_argument(
        "--force", action="store_true", help="write into --out even if it holds files and is no sweep folder"
    )
    p.add_argument("--keep-runs", action="store_true", help="keep each run's folder under DIR/runs/<key>")
    p.add_argument("--format", default="parquet", help="results file: parquet (default) or csv")
    p.add_argument("--metric", default="mse.xy", help="figure of the printed table (default mse.xy [m²])")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs that failed before")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    from twin.live_target import add_live_argument

    add_live_argument(p)


def _int(name: str, text: str | None, lo: int, hi: int) -> int | None:
    if text is None:
        return None
    try:
        v = int(text)
    except ValueError:
        raise ConfigError(f"--{name} must be an integer in [{lo}, {hi}], got {text!r}") from None
    if not lo <= v <= hi:
        raise ConfigError(f"--{name} must be an integer in [{lo}, {hi}], got {v}")
    return v


def _default_out() -> Path:
    return timestamped_dir(SWEEPS_DIR)


def build_sweep(args: argparse.Namespace) -> Any:
    """The `Sweep` the options describe (validated)."""
    from twin.experiments.config import load_toml
    from twin.experiments.sweep import MAX_RUNS, MAX_SEED, Sweep, parse_axis, parse_seeds

    data = load_toml(args.config) if args.config is not None else {}
    if getattr(args, "profile", None) is not None:  # defaults <- profile <- --config <- --set
        from twin.experiments.config import merge
        from twin.experiments.profiles import load_profile

        data = merge(load_profile(args.profile), data)
    axes = [parse_axis(item) for item in args.set]
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    samples = _int("samples", args.samples, 1, MAX_RUNS)
    sample_seed = _int("sample-seed", args.sample_seed, 0, MAX_SEED)
    try:
        return Sweep.from_dict(data, axes, seeds=seeds, samples=samples, sample_seed=sample_seed)
    except ConfigError as e:
        if args.config is not None and "sweep axis" not in str(e) and "--" not in str(e):
            raise ConfigError(f"{args.config.name}: {e}") from None
        raise


def run(args: argparse.Namespace) -> Summary:
    if args.dask and args.scheduler:
        raise ConfigError("give --dask (a local cluster) or --scheduler ADDRESS, not both")
    sweep = build_sweep(args)
    workers = _int("workers", args.workers, 1, 1024)
    out = args.out if args.out is not None else _default_out()
    from twin.experiments.engine import default_workers

    workers = workers or default_workers()
    from twin.live_target import parse_live

    target = parse_live(args.live)
    endpoint = None
    if target is not None:
        if (n := len(sweep.runs())) != 1:  # before a viewer is started for nothing
            raise ConfigError(
                f"--live streams a single run; this sweep has {n} runs (give each axis one value and one "
                "seed, e.g. --seeds 0)"
            )
        from twin.viz.live import announce, start_target

        endpoint = start_target(target)
        announce(endpoint, "twin sweep")
    try:
        res = _run(args, sweep, out, workers, endpoint)
    finally:
        if endpoint is not None:
            endpoint.close()
    return _summary(args, sweep, res, workers)


def _run(args: argparse.Namespace, sweep: Any, out: Path, workers: int, endpoint: Any) -> Any:
    from twin.experiments.sweep import run_sweep

    return run_sweep(
        sweep,
        out,
        workers=workers,
        dask=args.dask,
        scheduler=args.scheduler,
        keep_runs=args.keep_runs,
        fmt=args.format,
        retry_failed=args.retry_failed,
        force=args.force,
        figures=not args.no_figures,
        metrics=(
            args.metric,
            *(
                m
                for m in ("mse.xy", "mse.x", "mse.y", "mse.theta", "constraints.position_violation")
                if m != args.metric
            ),
        ),
        show_progress=True,
        live=None if endpoint is None else endpoint.url,
    )


def _summary(args: argparse.Namespace, sweep: Any, res: Any, workers: int) -> Summary:
    from twin.experiments.sweep import aggregate_text

    engine = (
        f"Dask at {args.scheduler}"
        if args.scheduler
        else f"local Dask cluster of {workers}"
        if args.dask
        else f"{workers} worker process(es)"
    )
    rate = 60.0 * res.ran / res.wall if res.wall > 0 and res.ran else 0.0
    swept = [a.key for a in sweep.axes if a.is_range or len(a.values) > 1]
    lines = [
        f"twin sweep: {res.total} runs ({'random ' + str(sweep.samples) if sweep.samples else 'grid'} over "
        f"{', '.join(swept) or 'no axis'}; {len(sweep.seeds)} seed(s)) on {engine}",
        f"  ran {res.ran} in {res.wall:.1f} s ({rate:.1f} runs/min), {res.skipped} already done, "
        f"{res.failed} failed, {res.retried} retried after a worker died",
        *aggregate_text(res.aggregate, args.metric),
        f"  sweep folder: {res.out} ({', '.join(res.files)})",
    ]
    if "robot.floor_friction" in swept:
        lines.append(
            "  note: MuJoCo gives a contact its pair's larger friction, so robot.floor_friction below the "
            "rollers' does not lower traction; sweep robot.friction (floor and rollers) for that"
        )
    live = next((r for r in res.rows if "live.rows_sent" in r), None)
    if live is not None:
        lines.append(f"  live         {live['live.target']}: {live['live.rows_sent']} samples streamed, "
                     f"{live['live.rows_dropped']} dropped ({live['live.sink']})")  # fmt: skip
    errors = [r for r in res.rows if r.get("error")]
    if errors:
        lines.append(f"  first error (run {errors[0]['run']}): {errors[0]['error']}")
    data = {
        "out": str(res.out),
        "total": res.total,
        "ran": res.ran,
        "skipped": res.skipped,
        "failed": res.failed,
        "retried": res.retried,
        "wall_s": res.wall,
        "runs_per_minute": rate,
        "workers": workers,
        "engine": "scheduler" if args.scheduler else "dask" if args.dask else "processes",
        "axes": {a.key: a.to_toml_value() for a in sweep.axes},
        "seeds": list(sweep.seeds),
        "aggregate": res.aggregate,
        "files": res.files,
    }
    return Summary("\n".join(lines), data, exit_code=0)
