"""Everything a run leaves to look at: ``run.rrd`` and the PNG figures, written at the end of a run."""

from __future__ import annotations

import sys
from pathlib import Path

from twin.params import ROBOTINO4, RobotParams
from twin.runlog import RunLog
from twin.viz import figures
from twin.viz.recorder import RRD_NAME, defer_sigint, record_runs


def write_run_outputs(
    run_dir: Path, log: RunLog, *, spawn: bool = False, params: RobotParams | None = None
) -> dict[str, Path]:
    """Write ``run_dir/run.rrd`` (the robot drawn with ``params``, nominal if None) and Figs. 9–12 (as the
    log's columns allow); returns ``{file name: path}``.

    Safe to call from a ``finally`` after Ctrl-C: a further Ctrl-C waits until the files are written and is
    then raised. A figure that fails is reported on stderr and left out, so it never costs the recording.
    """
    d = Path(run_dir)
    out: dict[str, Path] = {}
    summary = d / "summary.json"
    if "faults" not in log.meta and summary.is_file():
        import json

        try:
            log.meta["faults"] = json.loads(summary.read_text()).get("faults")
        except (OSError, ValueError):
            pass  # the recording goes on without the fault events
    with defer_sigint():
        out[RRD_NAME] = record_runs(d / RRD_NAME, {"": log}, params=params or ROBOTINO4)
        try:
            out.update(figures.write_figures(d, log))
        except Exception as e:  # a plotting problem must not lose the run's other outputs
            print(f"twin: figures not written: {type(e).__name__}: {e}", file=sys.stderr)
    if spawn:
        from twin.viz.viewer import ViewerUnavailable, open_viewer

        try:
            open_viewer(out[RRD_NAME])
        except ViewerUnavailable as e:
            print(f"twin: {e}", file=sys.stderr)
    return out
