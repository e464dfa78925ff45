"""``twin faults``: the fault campaign (kind × wheel × onset × seed × reference, paper noise on) on the
engine `twin sweep` runs on (`twin.experiments.engine`: ``--workers`` processes, or Dask with ``--dask`` /
``--scheduler``); a table, a confusion-matrix figure and ``campaign.json`` (`twin.experiments.campaign`);
each run is journalled to ``runs.jsonl`` as it finishes, a rerun into the same ``--out`` runs only the
cases not in it, and Ctrl-C or SIGTERM scores and writes the runs finished (``interrupted`` in the
summary, exit code 130 / 143).

``--calibrate`` runs only fault-free runs and prints each test statistic's largest value beside the
threshold in use (`twin.faults.thresholds` documents how the defaults were set from it).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from twin._validate import in_range, output_dir, timestamped_dir
from twin.cli import Summary
from twin.errors import ConfigError
from twin.interrupts import exit_code, signal_name

PRESETS: dict[str, dict[str, Any]] = {
    "full": {
        "kinds": None,
        "wheels": "1,2,3",
        "onsets": "10,25",
        "seeds": "0,1",
        "references": "lemniscate,circle",
        "duration": 45.0,
        "free_runs": 80,
    },
    "quick": {
        "kinds": None,
        "wheels": "1,2,3",
        "onsets": "10",
        "seeds": "0",
        "references": "lemniscate",
        "duration": 30.0,
        "free_runs": 10,
    },
}
"""Campaigns by name: ``full`` is the README's (280 runs of 45 s, ~10 min on 2 cores); ``quick`` every
kind on every wheel once, 10 s in, on 30-s lemniscates, beside 10 fault-free runs (35 runs, about a
minute on 2 cores). An option given on the command line wins over its preset."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset",
        default="full",
        metavar="NAME",
        help="full: the README's campaign (280 runs, ~10 min on 2 cores, default); quick: every kind on "
        "every wheel once + 10 fault-free runs, 30 s each (35 runs, about a minute on 2 cores)",
    )
    p.add_argument(
        "--kinds",
        default=None,
        help="comma-separated KIND[=VALUE] (default locked,free,encoder_stuck,worn=0.1,weak=0.5,"
        "encoder_noise=1,gyro_bias=0.05)",
    )
    p.add_argument("--wheels", default=None, help="comma-separated wheels (default 1,2,3)")
    p.add_argument("--onsets", default=None, metavar="S,S", help="fault onsets in [s] (default 10,25)")
    p.add_argument("--seeds", default=None, help="seeds of the fault runs (default 0,1)")
    p.add_argument("--references", default=None, help="references (default lemniscate,circle)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="each run's length [s] (45)")
    p.add_argument(
        "--free-runs", type=int, default=None, metavar="N", help="fault-free runs (default 80, 60 min)"
    )
    p.add_argument("--workers", type=int, default=None, metavar="N", help="processes (default: CPU count)")
    p.add_argument("--dask", action="store_true", help="run on a local Dask cluster of --workers processes")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on the Dask scheduler at this address")
    p.add_argument("--calibrate", action="store_true", help="fault-free runs only: statistics vs thresholds")
    p.add_argument(
        "--profile",
        metavar="NAME|FILE",
        help="run the campaign on the robot of a profile (a named one such as 'lab', or a TOML file from "
        "twin calibrate; default: the nominal robot)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder (default runs/faults-<timestamp>)",
    )
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files")
    from twin.live_target import add_live_argument

    add_live_argument(p)


def apply_preset(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with every campaign option not given taken from ``--preset``."""
    if args.preset not in PRESETS:
        raise ConfigError(f"--preset must be one of {', '.join(PRESETS)}; got {args.preset!r}")
    for key, value in PRESETS[args.preset].items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return args


def _list(name: str, text: str, conv: Any) -> list[Any]:
    try:
        return [conv(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--{name} must be a comma-separated list, got {text!r}") from None


def _kinds(text: str | None) -> list[tuple[str, float | None]]:
    from twin.experiments.campaign import CAMPAIGN_KINDS
    from twin.faults.kinds import FAULT_KINDS

    if text is None:
        return list(CAMPAIGN_KINDS)
    out = []
    for item in text.split(","):
        kind, eq, v = item.strip().partition("=")
        if kind not in FAULT_KINDS:
            raise ConfigError(f"--kinds: unknown fault kind {kind!r}; valid: {', '.join(FAULT_KINDS)}")
        try:
            out.append((kind, float(v) if eq else None))
        except ValueError:
            raise ConfigError(f"--kinds: value {v!r} of {kind} is not a number") from None
    return out


def _fmt(v: Any, spec: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def campaign_cases(args: argparse.Namespace) -> tuple[list[Any], list[str]]:
    """The campaign's runs and references that the options (over ``--preset``) describe, validated."""
    from twin.experiments.campaign import Case, default_cases
    from twin.planning.references import REFERENCES

    apply_preset(args)
    if args.profile is not None:
        from twin.experiments.profiles import load_profile

        load_profile(args.profile)  # a bad profile is a one-line error before anything runs
    refs = _list("references", args.references, str)
    for r in refs:
        if r not in REFERENCES:
            raise ConfigError(f"--references: unknown reference {r!r}; valid: {', '.join(REFERENCES)}")
    wheels = _list("wheels", args.wheels, int)
    if any(w not in (1, 2, 3) for w in wheels):
        raise ConfigError(f"--wheels must be among 1, 2, 3, got {args.wheels!r}")
    from twin.experiments.config import MAX_DURATION

    in_range("--duration", args.duration, MIN_DURATION, MAX_DURATION)
    onsets = _list("onsets", args.onsets, float)
    if any(not (0 <= t < args.duration) for t in onsets):
        raise ConfigError(f"--onsets must be in [0, --duration = {args.duration:g}) s, got {args.onsets!r}")
    seeds = _list("seeds", args.seeds, int)
    check_counts(args.free_runs, args.workers)
    prof = args.profile
    if args.calibrate:
        cases = [
            Case(None, None, None, 0.0, 100 + k, refs[k % len(refs)], True, args.duration, profile=prof)
            for k in range(max(1, args.free_runs))
        ]
    else:
        cases = default_cases(
            _kinds(args.kinds), wheels, onsets, seeds, refs, args.free_runs, args.duration, profile=prof
        )
    if len(cases) > MAX_CASES:
        raise ConfigError(
            f"the campaign has {len(cases)} runs, at most {MAX_CASES} allowed: fewer seeds or onsets"
        )
    return cases, refs


def _check_engine(args: argparse.Namespace, cases: list[Any]) -> Any:
    """The `twin.live_target` of ``--live`` (None without), once it and ``--dask``/``--scheduler`` fit."""
    from twin.live_target import parse_live

    if args.dask and args.scheduler:
        raise ConfigError("give --dask (a local cluster) or --scheduler ADDRESS, not both")
    target = parse_live(getattr(args, "live", None))
    if target is not None and len(cases) != 1:
        raise ConfigError(
            f"--live streams a single run; this campaign has {len(cases)} runs (every fault run comes with "
            "its fault-free run: --calibrate --free-runs 1 is one run; one fault run live: twin run --fault "
            "KIND:WHEEL@T --live)"
        )
    if target is not None and (args.dask or args.scheduler):
        raise ConfigError("--live streams a run in this process: give it without --dask or --scheduler")
    return target


def _start_live(target: Any) -> Any:
    """A `twin.viz.live.LiveStream` to ``target`` (its viewer started and announced), or None."""
    if target is None:
        return None
    from twin.viz.live import LiveStream, announce, start_target

    endpoint = start_target(target)
    announce(endpoint, "twin faults")
    return LiveStream(endpoint)


def _run_campaign(args: argparse.Namespace, cases: list[Any], out: Path, live: Any) -> tuple[Any, Any]:
    """(the engine's `Outcome`, the live stream's statistics or None): every case not yet journalled in
    ``out``; each run journalled as it finishes."""
    from twin.experiments.campaign import run_matrix

    try:
        done = run_matrix(
            cases, args.workers, live=live, journal=out / JOURNAL_FILE, dask=args.dask,
            scheduler=args.scheduler, progress="twin faults",
        )  # fmt: skip
    finally:
        live_stats = live.close() if live is not None else None
    return done, live_stats


def _calibration_lines(ff: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    """The ``--calibrate`` table: each statistic's fault-free peak beside its threshold."""
    from twin.experiments.campaign import calibrate

    cal = calibrate(ff["peaks"])
    lines = ["  statistic   fault-free peak   threshold in use   margin   2 × peak"]
    for k, v in cal.items():
        lines.append(
            f"  {k:<10}  {v['fault_free_peak']:<16.4g}  {v['current']:<17.4g}  {v['margin']:<7.2f}  "
            f"{v['suggested']:.4g}"
        )
    lines.append(f"  false alarms: {ff['false_alarms']}")
    return lines, {"calibration": cal}


def _campaign_lines(s: dict[str, Any], out: Path) -> list[str]:
    """The campaign table per kind, the false alarms, and the confusion figure (written to ``out``)."""
    from twin.experiments.campaign import confusion_figure

    ff = s["fault_free"]
    lines = [
        "  kind            runs  detected  isolated  delay p50 / max [s]   MSE after fault [m²]: "
        "tolerance / none / fault-free"
    ]
    for kind, k in s["kinds"].items():
        lines.append(
            f"  {kind:<15} {k['runs']:>4}  {_fmt(k['detection_rate'], '.0%'):>8}  "
            f"{_fmt(k['isolation_accuracy'], '.0%'):>8}  {_fmt(k['delay_p50_s'], '.2f'):>8} / "
            f"{_fmt(k['delay_max_s'], '.2f'):<8}      {_fmt(k['mse_after_tolerance_m2'])} / "
            f"{_fmt(k['mse_after_no_tolerance_m2'])} / {_fmt(k['mse_after_fault_free_m2'])}"
        )
    lines.append(
        f"  false alarms: {ff['false_alarms']} in {ff['simulated_min']:.0f} simulated min of fault-free "
        f"runs ({_fmt(ff['false_alarms_per_hour'], '.2f')} per hour)"
    )
    fig = out / "confusion.png"
    confusion_figure(s["confusion"], fig)
    lines.append(f"  confusion matrix: {fig}")
    return lines


def _head_lines(args: argparse.Namespace, s: dict[str, Any], refs: list[str], done: Any, total: int,
                results: list[dict[str, Any]], out: Path) -> list[str]:  # fmt: skip
    """The summary's first line, and what an interrupt, resumed runs or failed runs left."""
    ff = s["fault_free"]
    lines = [
        f"twin faults ({args.preset}): {s['runs']} runs ({ff['runs']} fault-free, "
        f"{ff['simulated_min']:.0f} simulated min), paper noise on, references {', '.join(refs)}"
        + (f", profile {args.profile}" if args.profile else ""),
    ]
    if done.interrupted is not None:
        lines.append(
            f"  INTERRUPTED ({signal_name(done.interrupted)}) after {len(results)} of {total} runs: "
            "the figures are theirs"
        )
    if done.skipped:
        lines.append(f"  {done.skipped} run(s) found finished in {out / JOURNAL_FILE}, not run again")
    errors = [r for r in results if r.get("error")]
    if errors:
        first = errors[0]
        lines.append(f"  {len(errors)} run(s) failed, left out; first ({first['label']}): {first['error']}")
    return lines


def run(args: argparse.Namespace) -> Summary:
    from twin.experiments.campaign import results as ordered_results
    from twin.experiments.campaign import score

    cases, refs = campaign_cases(args)
    target = _check_engine(args, cases)
    out = output_dir(
        "--out", args.out or timestamped_dir(Path("runs"), "faults-"), force=args.force,
        resume_marker=JOURNAL_FILE,
    )  # fmt: skip
    done, live_stats = _run_campaign(args, cases, out, _start_live(target))
    results = ordered_results(done, cases)
    if done.interrupted is not None and not results:
        raise done.interrupted
    s = score(results)
    s["interrupted"] = done.interrupted is not None
    lines = _head_lines(args, s, refs, done, len(cases), results, out)
    if args.calibrate:
        more, data = _calibration_lines(s["fault_free"])
        lines.extend(more)
        data.update(s)
    else:
        lines.extend(_campaign_lines(s, out))
        data = dict(s)
    per_run = s["run_wall_s"] / max(1, s["runs"])
    lines.append(
        f"  diagnosis {_fmt(s['diagnosis_per_sample_us'], '.1f')} µs per PID sample "
        f"({_fmt(100 * (s['diagnosis_share_of_loop'] or math.nan), '.2f')} % of the loop); "
        f"{60.0 / per_run:.1f} runs per minute per core"
    )
    if live_stats is not None:
        from dataclasses import asdict

        from twin.viz.live import summary_lines

        lines.extend(summary_lines(live_stats))
        data["live"] = asdict(live_stats)
    (out / "campaign.json").write_text(json.dumps({"summary": data, "runs": results}, indent=1, default=str))
    lines.append(f"  results: {out / 'campaign.json'} (each run as it finished: {out / JOURNAL_FILE})")
    code = 0 if done.interrupted is None else exit_code(done.interrupted)
    return Summary("\n".join(lines), data, exit_code=code)


JOURNAL_FILE = "runs.jsonl"
"""Each finished run of the campaign, one JSON line each, written as it finishes."""
MIN_DURATION = 0.5
"""Shortest ``--duration`` in [s] (one MPC period of the paper's); the longest is a run's,
`twin.experiments.config.MAX_DURATION`."""
MAX_FREE_RUNS = 10_000
"""Most fault-free runs (``--free-runs``): 125 simulated hours at 45 s."""
MAX_WORKERS = 1024
"""Most worker processes (as ``twin sweep --workers``)."""
MAX_CASES = 100_000
"""Most runs in one campaign."""


def check_counts(free_runs: int, workers: int | None) -> None:
    """``--free-runs`` in [0, `MAX_FREE_RUNS`], ``--workers`` in [1, `MAX_WORKERS`] (one-line errors)."""
    if not 0 <= free_runs <= MAX_FREE_RUNS:
        raise ConfigError(f"--free-runs must be an integer in [0, {MAX_FREE_RUNS}], got {free_runs}")
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise ConfigError(f"--workers must be an integer in [1, {MAX_WORKERS}], got {workers}")
