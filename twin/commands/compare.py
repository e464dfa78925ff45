"""``twin compare``: twin-vs-real metrics of a mirror run folder, or of any two run folders.

With one RUN (a ``twin mirror`` folder) it compares ``RUN/real`` against ``RUN/twin``; with two it compares
OTHER_RUN against RUN. See `twin.experiments.metrics` for the metrics. Writes ``compare.json`` and two PNG
figures (paths, deviation over time) next to the data: into RUN for a mirror folder, into
``RUN/compare-<OTHER>`` for two runs (or ``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

from twin._validate import output_dir
from twin.cli import Summary
from twin.experiments.metrics import SIGNALS, compare_logs, load_pair, write_figures
from twin.serialize import jsonable

REPORT = "compare.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "run", type=Path, metavar="RUN", help="a mirror folder (twin/ + real/), or a first run folder"
    )
    p.add_argument(
        "other", type=Path, nargs="?", default=None, metavar="OTHER_RUN", help="a second run folder"
    )
    p.add_argument(
        "--signal",
        choices=SIGNALS,
        default="auto",
        help="pose to compare: ground truth, odometry, or auto (truth if both have it)",
    )
    p.add_argument("--out", type=Path, default=None, help="folder for compare.json and the figures")
    p.add_argument(
        "--force", action="store_true", help="write into --out even if it holds files of something else"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _cm(v: float) -> str:
    return f"{v * 100:.2f} cm"


def run(args: argparse.Namespace) -> Summary:
    a, b, names, out = load_pair(args.run, args.other)
    if args.out is not None:
        # a folder of an earlier compare (it holds compare.json) is written over; anything else needs --force
        out = output_dir("--out", args.out, force=args.force, resume_marker=REPORT)
    comp, aligned = compare_logs(a, b, names=names, signal=args.signal)
    figures = {} if args.no_figures else write_figures(comp, aligned, out)
    comp = dataclasses.replace(comp, figures=figures)
    data = comp.as_dict()
    out.mkdir(parents=True, exist_ok=True)
    (out / REPORT).write_text(json.dumps(jsonable(data), indent=2) + "\n")
    data["report"] = str(out / REPORT)
    na, nb = names
    r, m, f = comp.rmse, comp.max_deviation, comp.final_error
    lines = [
        f"{nb} vs {na} ({comp.signal} pose), {comp.t_end - comp.t_start:.2f} s, {comp.samples} samples",
        f"  RMSE        x {_cm(r['x'])}, y {_cm(r['y'])}, θ {math.degrees(r['theta']):.2f}°",
        f"  max dev.    x {_cm(m['x'])}, y {_cm(m['y'])}, θ {math.degrees(m['theta']):.2f}°",
        f"  final       x {_cm(f['x'])}, y {_cm(f['y'])}, θ {math.degrees(f['theta']):.2f}°, "
        f"position {_cm(f['position'])}",
        f"  drift       {comp.drift_per_metre * 100:.2f} cm per metre over {comp.distance:.2f} m",
        f"  time lag    {comp.time_lag * 1e3:.1f} ms ({nb} behind {na}; "
        f"correlation {comp.lag_correlation:.3f})",
        f"  report      {out / REPORT}" + (f"; figures {', '.join(figures.values())}" if figures else ""),
    ]
    return Summary("\n".join(lines), data)
