"""Recorded runs: the tabular time series of a run folder, written as it goes and read back.

Format (documented for users in the README): ``timeseries.csv``, comma-separated, one header line of
column names, one row per sample, SI units (m, rad, s, m/s, rad/s). ``t`` [s] is always the first column.
Column names used across the package:

    t                              simulated (or robot) time [s]
    x_ref y_ref theta_ref          reference pose
    x_est y_est theta_est          the estimate the controller saw
    x_true y_true theta_true       ground truth (twin only)
    x_odom y_odom theta_odom       the robot's odometry
    vx_cmd vy_cmd omega_cmd        applied local twist command [m/s, m/s, rad/s]
    w1_ref w2_ref w3_ref           wheel speed references [rad/s]
    w1_meas w2_meas w3_meas        measured wheel speeds [rad/s]
    w1_set w2_set w3_set           the wheel PID's output, the motor set points [rad/s]
    wheel1_angle ..                encoder angles [rad]
    ir1 .. ir9, bumper             IR distances [m], bumper (0/1)
    err_x err_y err_theta          truth - reference (θ wrapped)
    solve_time                     MPC solve time [s] (NaN between MPC steps)
    status, mpc_mode               MPC mode code (0 solved, 1 shifted plan, 2 stopping); NaN between
                                   MPC steps
    r1_pid .. r3_pid               fault diagnosis residuals (`twin.faults.diagnosis`, NaN when the
    r1_model .. r3_model           monitor is off): PID output − measured, measured − motor model,
    r_yaw, r*_twist                gyro − encoder yaw rate, commanded − encoder twist,
    worn1_est .. gyro_bias_est     the yaw regression's estimates, the noise statistics
    noise1_stat .. noise3_stat

Commands may add their own columns. The MPC's predicted horizons go to ``plans.npz`` (arrays ``t`` (M,)
and ``states`` (M, Hp + 1, 3)). Rows are flushed to disk as they are written, so an interrupted run keeps
everything recorded up to the interruption.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import ConfigError

TIMESERIES = "timeseries.csv"
PLANS = "plans.npz"

XYT = ("x", "y", "theta")
WHEELS = (1, 2, 3)


def pose_columns(kind: str) -> list[str]:
    """``x_<kind>, y_<kind>, theta_<kind>``, e.g. ``pose_columns("true")``."""
    return [f"{a}_{kind}" for a in XYT]


def wheel_columns(kind: str) -> list[str]:
    """``w1_<kind>, w2_<kind>, w3_<kind>``, e.g. ``wheel_columns("meas")``."""
    return [f"w{i}_{kind}" for i in WHEELS]


TWIST_COLUMNS = ["vx_cmd", "vy_cmd", "omega_cmd"]
IR_COLUMNS = [f"ir{i}" for i in range(1, 10)]
RESIDUAL_COLUMNS = (
    [f"r{i}_pid" for i in WHEELS]
    + [f"r{i}_model" for i in WHEELS]
    + ["r_yaw", "rvx_twist", "rvy_twist", "romega_twist"]
    + [f"worn{i}_est" for i in WHEELS]
    + ["gyro_bias_est"]
    + [f"noise{i}_stat" for i in WHEELS]
)
"""The fault-diagnosis residual columns (`twin.faults.diagnosis`), appended to `RUN_COLUMNS`."""
RUN_COLUMNS = (
    ["t"]
    + [c for k in ("ref", "est", "true", "odom") for c in pose_columns(k)]
    + TWIST_COLUMNS
    + [c for k in ("ref", "meas", "set") for c in wheel_columns(k)]
    + [f"wheel{i}_angle" for i in WHEELS]
    + IR_COLUMNS
    + ["bumper", "solve_time", "status", "mpc_mode", "err_x", "err_y", "err_theta"]
    + RESIDUAL_COLUMNS
)
"""The columns of a closed-loop run's ``timeseries.csv`` (`twin.experiments`), in order."""


@dataclass
class RunLog:
    """A recorded run in memory: equal-length float columns, optional MPC plans, metadata."""

    columns: dict[str, np.ndarray]
    plan_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plans: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if "t" not in self.columns:
            raise ConfigError("a run log needs a 't' column")
        n = len(self.columns["t"])
        for k, v in self.columns.items():
            if len(v) != n:
                raise ConfigError(f"column {k!r} has {len(v)} samples, 't' has {n}")

    def __len__(self) -> int:
        return len(self.columns["t"])

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise ConfigError(f"run log has no column {name!r}; columns: {', '.join(self.columns)}")
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def xyt(self, prefix: str) -> np.ndarray | None:
        """``(N, 3)`` array of ``x_<prefix>, y_<prefix>, theta_<prefix>``, or None if absent."""
        names = [f"x_{prefix}", f"y_{prefix}", f"theta_{prefix}"]
        if not all(n in self.columns for n in names):
            return None
        return np.column_stack([self.columns[n] for n in names])

    @classmethod
    def load(cls, run_dir: str | Path) -> RunLog:
        """Read ``timeseries.csv`` (and ``plans.npz`` if present) from a run folder."""
        d = Path(run_dir)
        path = d / TIMESERIES
        if not path.is_file():
            raise ConfigError(f"{str(d)!r} is not a run folder: {TIMESERIES} is missing")
        from twin._validate import read_text

        with io.StringIO(read_text("time series", path), newline="") as f:
            reader = csv.reader(f)
            try:
                header = next(reader)
            except StopIteration:
                raise ConfigError(f"{path} is empty") from None
            rows = []
            for lineno, row in enumerate(reader, start=2):
                if len(row) != len(header):
                    if lineno > 2 and not any(row):
                        continue
                    # a run interrupted mid-write can leave a truncated last line; drop it
                    break
                try:
                    rows.append([float(v) for v in row])
                except ValueError:
                    raise ConfigError(f"{path}:{lineno}: not a number in {row!r}") from None
        data = np.array(rows, dtype=float).reshape(-1, len(header))
        cols = {name: data[:, i].copy() for i, name in enumerate(header)}
        log = cls(cols)
        plans_path = d / PLANS
        if plans_path.is_file():
            with np.load(plans_path) as z:
                log.plan_times = z["t"]
                log.plans = z["states"]
        return log


class RunWriter:
    """Appends rows to ``timeseries.csv`` in a run folder, flushing every ``flush_every`` rows.

    Rows wait in memory as plain float lists and go to the file a block at a time, each value as its
    ``repr`` (the shortest text that reads back as the same float; ``nan``, ``inf``), comma-separated,
    lines ending in CRLF: the bytes the csv module writes for floats (the header goes through it), at
    half its cost (it checks every field for quoting)."""

    def __init__(self, run_dir: str | Path, columns: list[str], flush_every: int = 50) -> None:
        if not columns or columns[0] != "t":
            raise ConfigError("the first column of a run log must be 't'")
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._file = (self.dir / TIMESERIES).open("w", newline="")
        self._buf = io.StringIO()
        self._writer = csv.writer(self._buf)
        self._writer.writerow(self.columns)
        self._rows: list[list[float]] = []
        self._flush_every = flush_every
        self._plan_t: list[float] = []
        self._plans: list[np.ndarray] = []
        self.rows = 0
        self.flush()

    def write(self, row: dict[str, float]) -> None:
        """Append one sample; missing columns are written as NaN."""
        self._append([float(row.get(c, np.nan)) for c in self.columns])

    def write_values(self, values: np.ndarray | list[float]) -> None:
        """Append one sample given as values in column order (a list must hold Python floats)."""
        self._append(values if type(values) is list else np.asarray(values, dtype=float).ravel().tolist())

    def _append(self, row: list[float]) -> None:
        self._rows.append(row)
        self.rows += 1
        if len(self._rows) >= self._flush_every:
            self.flush()

    def write_plan(self, t: float, states: np.ndarray) -> None:
        """Keep the MPC's predicted states ``(Hp + 1, 3)`` made at time ``t`` [s]."""
        self._plan_t.append(float(t))
        self._plans.append(np.asarray(states, dtype=float))

    def flush(self) -> None:
        """Write buffered rows through to the file."""
        if self._rows:
            try:
                text = "".join([",".join(map(float.__repr__, r)) + "\r\n" for r in self._rows])
            except TypeError:  # an int or a bool among the values: the float it stands for
                text = "".join([",".join([repr(float(v)) for v in r]) + "\r\n" for r in self._rows])
            self._buf.write(text)
            self._rows = []
        self._file.write(self._buf.getvalue())
        self._file.flush()
        self._buf.seek(0)
        self._buf.truncate()

    def close(self) -> None:
        """Flush rows and write the plans; safe to call twice."""
        if self._file.closed:
            return
        self.flush()
        self._file.close()
        if self._plans:
            np.savez(self.dir / PLANS, t=np.array(self._plan_t), states=np.stack(self._plans))

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def mpc_instants(t_end: float, ts: float) -> np.ndarray:
    """The MPC instants t_k = k·ts [s], k = 0..round(t_end / ts), rounded to 1 ns (to match rows' ``t``)."""
    return np.round(np.arange(0, round(t_end / ts) + 1) * ts, 9)
