"""Visual logs of runs: a rerun recording (3D world + plots) and the paper's static figures.

`write_run_outputs` is what ``twin run`` calls at the end of every run; `record_runs` logs several runs
(e.g. a twin's and a real robot's) side by side in one recording.
"""

from twin.viz import figures
from twin.viz.outputs import write_run_outputs
from twin.viz.recorder import RRD_NAME, RecordingInfo, read_recording, read_scalars, record_runs

__all__ = [
    "RRD_NAME",
    "RecordingInfo",
    "figures",
    "read_recording",
    "read_scalars",
    "record_runs",
    "write_run_outputs",
]
