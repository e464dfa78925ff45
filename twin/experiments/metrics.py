"""Twin-vs-real comparison of two recorded runs: deviations, drift, time lag, and figures.

Both runs are resampled onto one time grid (the overlap of their ``t`` columns, at the finer of their
sample periods) by linear interpolation; θ is unwrapped before and the θ deviation wrapped after.
The compared signal is the ground-truth pose (``x_true``…) when both runs have it, else the robot's
odometry (``x_odom``…): a real robot only reports odometry, unless a motion-capture-like source filled
its truth columns (`twin serve` offers one).

Metrics, of B − A (A = the first run, "twin" in a mirror folder; B = the second, "real"):
- per-axis RMSE and maximum absolute deviation of x, y [m] and θ [rad];
- final pose error (dx, dy, dθ and the position error [m]);
- drift per metre: final position error divided by the distance A travelled [m/m];
- time lag [s] by cross-correlation of the two runs' world velocities (ẋ, ẏ), normalised at each lag over
  the overlapping part (Pearson), searched within ±`MAX_LAG`: positive when B lags A, refined to a fraction
  of a sample by a parabola through the peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin import kinematics
from twin.errors import ConfigError
from twin.runlog import TIMESERIES, RunLog

AXES = ("x", "y", "theta")
SIGNALS = ("auto", "true", "odom")
MAX_LAG = 1.0
"""Largest time lag searched by the cross-correlation in [s]."""
MIN_SAMPLES = 5


@dataclass(frozen=True)
class Comparison:
    """Deviation of run B from run A (see the module docstring for the definitions).

    Attributes:
        names: Names of A and B.
        signal: Which pose was compared: ``true`` or ``odom``.
        samples: Points on the common time grid.
        t_start, t_end: The compared time span in [s].
        rmse: Per-axis RMSE of B − A (x, y in [m], theta in [rad]).
        max_deviation: Per-axis maximum |B − A|.
        final_error: B − A at the end: x, y [m], theta [rad], position [m].
        distance: Path length of A over the span in [m].
        drift_per_metre: Final position error / distance [m/m] (NaN if A did not move).
        time_lag: B's lag behind A in [s].
        lag_correlation: Normalised correlation at the lag (1 = identical shapes).
        figures: Figure files written, by name.
    """

    names: tuple[str, str]
    signal: str
    samples: int
    t_start: float
    t_end: float
    rmse: dict[str, float]
    max_deviation: dict[str, float]
    final_error: dict[str, float]
    distance: float
    drift_per_metre: float
    time_lag: float
    lag_correlation: float
    figures: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "names": list(self.names),
            "signal": self.signal,
            "samples": self.samples,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "rmse": self.rmse,
            "max_deviation": self.max_deviation,
            "final_error": self.final_error,
            "distance": self.distance,
            "drift_per_metre": self.drift_per_metre,
            "time_lag": self.time_lag,
            "lag_correlation": self.lag_correlation,
            "figures": self.figures,
        }


@dataclass(frozen=True)
class Aligned:
    """Both runs' poses on the common grid: ``t`` (N,), ``a`` and ``b`` (N, 3) with θ unwrapped."""

    t: np.ndarray
    a: np.ndarray
    b: np.ndarray


def _finite_share(log: RunLog, prefix: str) -> float:
    xyt = log.xyt(prefix)
    if xyt is None or len(xyt) == 0:
        return 0.0
    return float(np.mean(np.all(np.isfinite(xyt), axis=1)))


def choose_signal(a: RunLog, b: RunLog, signal: str = "auto") -> str:
    """``true`` if both runs have ground truth (for ``auto``), else ``odom``; checks the columns exist."""
    if signal not in SIGNALS:
        raise ConfigError(f"signal must be one of {', '.join(SIGNALS)}; got {signal!r}")
    if signal == "auto":
        signal = "true" if min(_finite_share(a, "true"), _finite_share(b, "true")) > 0.5 else "odom"
    for name, log in (("first", a), ("second", b)):
        if _finite_share(log, signal) == 0.0:
            cols = ", ".join(f"{ax}_{signal}" for ax in AXES)
            raise ConfigError(
                f"the {name} run has no usable {cols} columns (columns: {', '.join(log.columns)})"
            )
    return signal


def _series(log: RunLog, signal: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(log["t"], dtype=float)
    xyt = log.xyt(signal)
    ok = np.isfinite(t) & np.all(np.isfinite(xyt), axis=1)
    t, xyt = t[ok], xyt[ok].copy()
    order = np.argsort(t, kind="stable")
    t, xyt = t[order], xyt[order]
    keep = np.concatenate([[True], np.diff(t) > 0])  # interpolation needs strictly increasing times
    t, xyt = t[keep], xyt[keep]
    xyt[:, 2] = np.unwrap(xyt[:, 2])
    return t, xyt


def align(a: RunLog, b: RunLog, signal: str) -> Aligned:
    """Resample both runs' ``signal`` poses onto the grid of their common time span."""
    ta, pa = _series(a, signal)
    tb, pb = _series(b, signal)
    for name, t in (("first", ta), ("second", tb)):
        if len(t) < MIN_SAMPLES:
            raise ConfigError(f"the {name} run has {len(t)} valid samples; at least {MIN_SAMPLES} are needed")
    t0, t1 = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if t1 <= t0:
        raise ConfigError(
            f"the runs do not overlap in time: [{ta[0]:.3f}, {ta[-1]:.3f}] s "
            f"and [{tb[0]:.3f}, {tb[-1]:.3f}] s"
        )
    dt = min(float(np.median(np.diff(ta))), float(np.median(np.diff(tb))))
    n = math.floor((t1 - t0) / dt + 1e-9) + 1
    if n < MIN_SAMPLES:
        raise ConfigError(
            f"the runs overlap for {t1 - t0:.3f} s only; at least {MIN_SAMPLES} samples are needed"
        )
    t = t0 + dt * np.arange(n)
    ra = np.column_stack([np.interp(t, ta, pa[:, i]) for i in range(3)])
    rb = np.column_stack([np.interp(t, tb, pb[:, i]) for i in range(3)])
    # the same heading branch on both sides
    rb[:, 2] -= 2 * math.pi * round((rb[0, 2] - ra[0, 2]) / (2 * math.pi))
    return Aligned(t, ra, rb)


def time_lag(t: np.ndarray, a: np.ndarray, b: np.ndarray, max_lag: float = MAX_LAG) -> tuple[float, float]:
    """Lag of ``b`` behind ``a`` in [s] and the normalised correlation there, from the cross-correlation
    of their world velocities. ``a``, ``b`` (N, 3) poses on the uniform grid ``t``."""
    dt = float(t[1] - t[0])
    va = np.diff(a[:, :2], axis=0) / dt
    vb = np.diff(b[:, :2], axis=0) / dt
    n = len(va)
    max_k = min(round(max_lag / dt), n - 2)
    if max_k < 1:
        return math.nan, math.nan
    if float(np.ptp(va)) == 0.0 or float(np.ptp(vb)) == 0.0:
        return math.nan, math.nan
    lags = np.arange(-max_k, max_k + 1)
    corr = np.empty(len(lags))
    for i, k in enumerate(lags):
        # b(t) ≈ a(t - k dt): pair a[j] with b[j + k]; normalised over the overlap, so that shorter
        # overlaps at large |k| are not penalised
        sa, sb = (va[: n - k], vb[k:]) if k >= 0 else (va[-k:], vb[: n + k])
        sa, sb = sa - sa.mean(axis=0), sb - sb.mean(axis=0)
        den = math.sqrt(float(np.sum(sa**2)) * float(np.sum(sb**2)))
        corr[i] = float(np.sum(sa * sb)) / den if den > 0 else -math.inf
    i = int(np.argmax(corr))
    frac = 0.0
    if 0 < i < len(corr) - 1:
        c0, c1, c2 = corr[i - 1], corr[i], corr[i + 1]
        den = c0 - 2 * c1 + c2
        # a neighbour without a correlation (-inf: no variation in its overlap) gives no parabola, not a NaN
        if math.isfinite(c0) and math.isfinite(c2) and den < 0:
            frac = 0.5 * (c0 - c2) / den
    return float((lags[i] + frac) * dt), float(corr[i])


def compare_logs(
    a: RunLog, b: RunLog, *, names: tuple[str, str] = ("twin", "real"), signal: str = "auto"
) -> tuple[Comparison, Aligned]:
    """The metrics of B − A and the aligned series they were computed on."""
    sig = choose_signal(a, b, signal)
    al = align(a, b, sig)
    d = deviation(al)
    rmse = {ax: float(np.sqrt(np.mean(d[:, i] ** 2))) for i, ax in enumerate(AXES)}
    maxd = {ax: float(np.max(np.abs(d[:, i]))) for i, ax in enumerate(AXES)}
    final = {ax: float(d[-1, i]) for i, ax in enumerate(AXES)}
    final["position"] = float(math.hypot(d[-1, 0], d[-1, 1]))
    dist = float(np.sum(np.hypot(np.diff(al.a[:, 0]), np.diff(al.a[:, 1]))))
    drift = final["position"] / dist if dist > 1e-6 else math.nan
    lag, corr = time_lag(al.t, al.a, al.b)
    comp = Comparison(
        names=names,
        signal=sig,
        samples=len(al.t),
        t_start=float(al.t[0]),
        t_end=float(al.t[-1]),
        rmse=rmse,
        max_deviation=maxd,
        final_error=final,
        distance=dist,
        drift_per_metre=drift,
        time_lag=lag,
        lag_correlation=corr,
    )
    return comp, al


def deviation(al: Aligned) -> np.ndarray:
    """B − A on the common grid, (N, 3): x, y [m] and θ [rad] wrapped to (-π, π] (`kinematics.wrap_angle`)."""
    d = al.b - al.a
    d[:, 2] = kinematics.wrap_angle(d[:, 2])
    return d


def compare_figures(comp: Comparison, al: Aligned) -> dict[str, Any]:
    """``{"path": both paths in the plane, "error": B − A over time}`` as matplotlib Figures (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    na, nb = comp.names
    fig = Figure(figsize=(7.2, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(al.a[:, 0], al.a[:, 1], color="tab:blue", label=f"{na} ({comp.signal})")
    ax.plot(al.b[:, 0], al.b[:, 1], "--", color="tab:orange", label=f"{nb} ({comp.signal})")
    ax.plot(*al.a[0, :2], "o", color="k", ms=5, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(
        f"{nb} vs {na}, {comp.t_end - comp.t_start:.1f} s: final position error "
        f"{comp.final_error['position'] * 100:.1f} cm",
        fontsize=10,
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=9)
    ax.grid(True, alpha=0.3)
    figs = {"path": fig}

    d = deviation(al)
    fig = Figure(figsize=(7.2, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, 1, sharex=True)
    rows = (
        ("x", "cm", 100.0, f"RMSE {comp.rmse['x'] * 100:.2f} cm, max {comp.max_deviation['x'] * 100:.2f} cm"),
        ("y", "cm", 100.0, f"RMSE {comp.rmse['y'] * 100:.2f} cm, max {comp.max_deviation['y'] * 100:.2f} cm"),
        (
            "θ",
            "deg",
            180 / math.pi,
            f"RMSE {math.degrees(comp.rmse['theta']):.2f}°, "
            f"max {math.degrees(comp.max_deviation['theta']):.2f}° (wrapped to ±180°)",
        ),
    )
    for ax, i, (axis, unit, k, text) in zip(axs, range(3), rows, strict=True):
        ax.plot(al.t, d[:, i] * k, lw=1.0)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"Δ{axis} [{unit}]")
        ax.set_title(text, loc="right", fontsize=9)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time [s]")
    lag = f"{comp.time_lag * 1e3:.0f} ms" if math.isfinite(comp.time_lag) else "undefined"
    fig.suptitle(f"{nb} − {na} ({comp.signal} pose); {nb} lags {na} by {lag}", fontsize=10)
    figs["error"] = fig
    return figs


def write_figures(comp: Comparison, al: Aligned, out: Path) -> dict[str, str]:
    """``compare_path.png`` (both paths) and ``compare_error.png`` (B − A over time) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, fig in compare_figures(comp, al).items():
        p = out / f"compare_{name}.png"
        fig.savefig(p, dpi=110)
        files[name] = str(p)
    return files


def load_pair(run: str | Path, other: str | Path | None) -> tuple[RunLog, RunLog, tuple[str, str], Path]:
    """The two logs to compare, their names, and the folder to write into.

    One folder: a mirror folder with ``twin/`` and ``real/`` run folders. Two: any two run folders.
    """
    d = Path(run)
    if not d.is_dir():
        raise ConfigError(f"run folder {str(d)!r} does not exist")
    if other is None:
        twin_dir, real_dir = d / "twin", d / "real"
        if not (twin_dir / TIMESERIES).is_file() or not (real_dir / TIMESERIES).is_file():
            hint = (
                "; it is a single run: give a second run folder to compare it with"
                if (d / TIMESERIES).is_file()
                else ""
            )
            raise ConfigError(
                f"{str(d)!r} is not a mirror folder: it needs twin/{TIMESERIES} and real/{TIMESERIES}{hint}"
            )
        return RunLog.load(twin_dir), RunLog.load(real_dir), ("twin", "real"), d
    o = Path(other)
    if not o.is_dir():
        raise ConfigError(f"run folder {str(o)!r} does not exist")
    return RunLog.load(d), RunLog.load(o), (d.name or "A", o.name or "B"), d / f"compare-{o.name or 'B'}"
