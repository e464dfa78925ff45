"""Tracking error against drive energy per lap across the input weight R (paper §3.2: R from the battery).

One lap of the paper's lemniscate (45 s) on the physical twin per R = r · I, injected error off (and with
the paper's error with ``--noise``): the position MSE (x + y) at the MPC instants and ``energy_j`` (the
drive's electrical energy, `twin.energy`). Prints the table and writes the figure ``fig_mse_energy.png``
(MSE against energy, one point per R) into ``--out`` (default the current folder).

    python benchmarks/bench_energy.py [--json] [--noise] [--out DIR] [--r 0 0.1 0.5 1 2 5]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from twin.experiments import ExperimentConfig, run_experiment


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--noise", action="store_true", help="the paper's injected error (default off)")
    ap.add_argument("--out", default=".", help="folder for fig_mse_energy.png")
    ap.add_argument("--r", type=float, nargs="+", default=[0.0, 0.1, 0.3, 1.0, 2.0, 5.0])
    args = ap.parse_args(argv)
    rows = []
    for r in args.r:
        over = {"estimator.noise": 1.0 if args.noise else 0.0, "controller.r": (r, r, r)}
        s = run_experiment(ExperimentConfig().with_overrides(over)).summary
        rows.append({"r": r, "energy_j": s["energy_j"], "mse_xy": s["mse"]["x"] + s["mse"]["y"],
                     "mse_theta": s["mse"]["theta"]})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([w["energy_j"] for w in rows], [w["mse_xy"] for w in rows], "o-")
    for w in rows:
        ax.annotate(f"R = {w['r']:g} I", (w["energy_j"], w["mse_xy"]), fontsize=8)
    ax.set_xlabel("drive energy per lap [J]")
    ax.set_ylabel("position MSE (x + y) [m²]")
    ax.set_yscale("log")
    ax.set_title("paper lemniscate, one lap" + (", paper error" if args.noise else ", error off"))
    fig.tight_layout()
    out = Path(args.out) / "fig_mse_energy.png"
    fig.savefig(out, dpi=120)
    if args.json:
        print(json.dumps({"benchmark": "mse_vs_energy", "rows": rows, "figure": str(out)}))
        return 0
    print("R = r·I on the paper's lap (45 s): position MSE and drive energy")
    print(f"{'r':>6} {'energy [J]':>11} {'MSE x+y [m²]':>13} {'MSE θ':>9}")
    for w in rows:
        print(f"{w['r']:6g} {w['energy_j']:11.2f} {w['mse_xy']:13.2e} {w['mse_theta']:9.2e}")
    print(f"figure: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
