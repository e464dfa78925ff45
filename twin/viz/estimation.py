"""The marker estimator's figure: estimate vs truth with the fixes marked, and its error's histogram beside
the paper's injected uniform ±5 cm (``fig_estimation.png`` in a ``--estimate markers`` run folder)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from twin.estimation.injected import PAPER_ERROR_BOUND
from twin.kinematics import wrap_angle

FIG_ESTIMATION = "fig_estimation.png"


def estimation_figure(estimator: Any, world: Any = None) -> Figure | None:
    """The figure of a `twin.estimation.fusion.MarkerEstimator` after its run (None before any sample)."""
    if not estimator.track:
        return None
    tr = np.array(estimator.track)
    t, est, truth = tr[:, 0], tr[:, 1:4], tr[:, 4:7]
    err = est[:, :2] - truth[:, :2]
    fixes = np.array([[f.t, *f.pose] for f in estimator.fixes]).reshape(-1, 4)
    fig = Figure(figsize=(12, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.1, 1.3, 1.0]})
    if world is not None:
        from twin.worlds import outlines

        for o in outlines(world):
            ax1.fill(o[:, 0], o[:, 1], color="0.85", lw=0)
        for m in world.markers:
            ax1.plot(m.position[0], m.position[1], "ks", ms=4)
    ax1.plot(truth[:, 0], truth[:, 1], color="tab:blue", lw=1.4, label="truth")
    ax1.plot(est[:, 0], est[:, 1], color="tab:orange", lw=1.0, label="estimate (EKF)")
    ax1.plot(fixes[:, 1], fixes[:, 2], ".", color="tab:red", ms=3, label=f"fixes ({len(fixes)})")
    ax1.set_aspect("equal")
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.legend(fontsize=7, loc="best")
    ax1.set_title("path; ■ markers", fontsize=9)
    e = np.hypot(err[:, 0], err[:, 1])
    sig = np.array(estimator.trace)
    ax2.plot(t, 100 * e, color="tab:orange", lw=1.0, label="|position error|")
    ax2.plot(sig[:, 0], 100 * np.hypot(sig[:, 1], sig[:, 2]), color="0.4", lw=0.8, ls="--",
             label="filter's σ (x, y combined)")  # fmt: skip
    if len(fixes):
        ax2.plot(fixes[:, 0], np.zeros(len(fixes)), "|", color="tab:red", ms=6, label="fix (frame time)")
    eth = np.degrees(wrap_angle(est[:, 2] - truth[:, 2]))
    ax2.plot(t, eth, color="tab:green", lw=0.8, label="heading error [°]")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("error [cm]")
    ax2.legend(fontsize=7, loc="upper left")
    ax2.set_title("estimate − truth", fontsize=9)
    b = 100 * PAPER_ERROR_BOUND[0]
    comp = 100 * err.ravel()
    lim = max(b * 1.2, float(np.max(np.abs(comp))) * 1.05)
    ax3.hist(comp, bins=np.linspace(-lim, lim, 41), density=True, color="tab:orange", alpha=0.8,
             label=f"markers: x and y errors, RMS {np.sqrt(np.mean(comp**2)):.2f} cm")  # fmt: skip
    ax3.plot([-b, -b, b, b], [0, 1 / (2 * b), 1 / (2 * b), 0], color="k", lw=1.2,
             label=f"paper: uniform ±{b:.0f} cm, RMS {b / np.sqrt(3):.2f} cm")  # fmt: skip
    ax3.set_xlabel("error per axis [cm]")
    ax3.set_ylabel("density [1/cm]")
    ax3.legend(fontsize=7, loc="upper right")
    ax3.set_title("distribution", fontsize=9)
    fig.tight_layout()
    return fig


def write_estimation_figure(run_dir: Path, estimator: Any, world: Any = None) -> Path | None:
    fig = estimation_figure(estimator, world)
    if fig is None:
        return None
    path = Path(run_dir) / FIG_ESTIMATION
    fig.savefig(path)
    return path
