"""``twin faults``: the fault campaign (kind × wheel × onset × seed × reference, paper noise on) in parallel
processes; a table, a confusion-matrix figure and ``campaign.json`` (`twin.experiments.campaign`); each run is
journalled to ``runs.jsonl`` as it finishes, and Ctrl-C or SIGTERM scores and writes the runs finished
(``interrupted`` in the summary, exit code 130 / 143).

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


def run(args: argparse.Namespace) -> Summary:
    from twin.experiments.campaign import calibrate, confusion_figure, run_matrix, score
    from twin.progress import progress

    cases, refs = campaign_cases(args)
    from twin.live_target import parse_live

    target = parse_live(getattr(args, "live", None))
    if target is not None and len(cases) != 1:
        raise ConfigError(
            f"--live streams a single run; this campaign has {len(cases)} runs (every fault run comes with "
            "its fault-free run: --calibrate --free-runs 1 is one run; one fault run live: twin run --fault "
            "KIND:WHEEL@T --live)"
        )
    out = output_dir("--out", args.out or timestamped_dir(Path("runs"), "faults-"), force=args.force)
    live = None
    if target is not None:
        from twin.viz.live import LiveStream, announce, start_target

        endpoint = start_target(target)
        live = LiveStream(endpoint)
        announce(endpoint, "twin faults")
    bar = progress(len(cases), "twin faults", unit="run")
    results: list[dict[str, Any]] = []
    journal = (out / JOURNAL_FILE).open("w", buffering=1)  # one line per finished run, as it finishes

    def done(r: dict[str, Any]) -> None:
        results.append(r)
        journal.write(json.dumps(r, default=str) + "\n")
        bar.update(1)

    stop: KeyboardInterrupt | None = None
    try:
        results = run_matrix(cases, args.workers, on_done=done, live=live)
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: score and write the runs that finished
        if not results:
            raise
        stop = e
    finally:
        bar.close()
        journal.close()
        live_stats = live.close() if live is not None else None
    s = score(results)
    s["interrupted"] = stop is not None
    ff = s["fault_free"]
    lines = [
        f"twin faults ({args.preset}): {s['runs']} runs ({ff['runs']} fault-free, "
        f"{ff['simulated_min']:.0f} simulated min), paper noise on, references {', '.join(refs)}"
        + (f", profile {args.profile}" if args.profile else ""),
    ]
    if stop is not None:
        lines.append(
            f"  INTERRUPTED ({signal_name(stop)}) after {len(results)} of {len(cases)} runs: "
            "the figures are theirs"
        )
    if args.calibrate:
        cal = calibrate(ff["peaks"])
        lines.append("  statistic   fault-free peak   threshold in use   margin   2 × peak")
        for k, v in cal.items():
            lines.append(
                f"  {k:<10}  {v['fault_free_peak']:<16.4g}  {v['current']:<17.4g}  {v['margin']:<7.2f}  "
                f"{v['suggested']:.4g}"
            )
        lines.append(f"  false alarms: {ff['false_alarms']}")
        data = {"calibration": cal, **s}
    else:
        lines.append(
            "  kind            runs  detected  isolated  delay p50 / max [s]   MSE after fault [m²]: "
            "tolerance / none / fault-free"
        )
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
    return Summary("\n".join(lines), data, exit_code=0 if stop is None else exit_code(stop))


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
