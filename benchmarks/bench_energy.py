"""Tracking error against drive energy per lap across the input weight R (paper §3.2: R from the battery).

One lap of the paper's lemniscate (45 s) on the physical twin per R = r · I, injected error off (and with
the paper's error with ``--noise``): the position MSE (x + y) at the MPC instants and ``energy_j`` (the
drive's electrical energy, `twin.energy`). Prints the table and writes the figure ``fig_mse_energy.png``
(MSE against energy, one point per R) into ``--out`` (default the current folder).

With ``--schedule`` (default ``linear:0,4``: R = 0 full, 4 I empty) the same lap also runs under
``controller.r_schedule`` at the starting charges ``--soc`` (crosses in the figure): one lap draws ~47 J of
the battery's 449 kJ, so each such run is the fixed R of its starting charge.

    python benchmarks/bench_energy.py [--json] [--noise] [--out DIR] [--r 0 0.1 0.5 1 2 5]
        [--schedule linear:0,4] [--soc 1 0.75 0.5 0.25]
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
    ap.add_argument("--schedule", default="linear:0,4", help="controller.r_schedule ('' for none)")
    ap.add_argument("--soc", type=float, nargs="+", default=[1.0, 0.75, 0.5, 0.25])
    args = ap.parse_args(argv)
    rows = []
    for r in args.r:
        over = {"estimator.noise": 1.0 if args.noise else 0.0, "controller.r": (r, r, r)}
        s = run_experiment(ExperimentConfig().with_overrides(over)).summary
        rows.append({"r": r, "energy_j": s["energy_j"], "mse_xy": s["mse"]["x"] + s["mse"]["y"],
                     "mse_theta": s["mse"]["theta"]})
    sched = []
    for soc in args.soc if args.schedule else []:
        over = {"estimator.noise": 1.0 if args.noise else 0.0, "controller.r_schedule": args.schedule,
                "robot.battery_soc": soc}
        s = run_experiment(ExperimentConfig().with_overrides(over)).summary
        sched.append({"soc": soc, "r_end": s["r_end"], "soc_end": s["soc_end"], "energy_j": s["energy_j"],
                      "mse_xy": s["mse"]["x"] + s["mse"]["y"]})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([w["energy_j"] for w in rows], [w["mse_xy"] for w in rows], "o-")
    for w in rows:
        ax.annotate(f"R = {w['r']:g} I", (w["energy_j"], w["mse_xy"]), fontsize=8)
    if sched:
        ax.plot([w["energy_j"] for w in sched], [w["mse_xy"] for w in sched], "x", label=args.schedule)
        ax.legend(fontsize=8)
    ax.set_xlabel("drive energy per lap [J]")
    ax.set_ylabel("position MSE (x + y) [m²]")
    ax.set_yscale("log")
    ax.set_title("paper lemniscate, one lap" + (", paper error" if args.noise else ", error off"))
    fig.tight_layout()
    out = Path(args.out) / "fig_mse_energy.png"
    fig.savefig(out, dpi=120)
    if args.json:
        print(json.dumps({"benchmark": "mse_vs_energy", "rows": rows, "schedule": sched, "figure": str(out)}))
        return 0
    print("R = r·I on the paper's lap (45 s): position MSE and drive energy")
    print(f"{'r':>6} {'energy [J]':>11} {'MSE x+y [m²]':>13} {'MSE θ':>9}")
    for w in rows:
        print(f"{w['r']:6g} {w['energy_j']:11.2f} {w['mse_xy']:13.2e} {w['mse_theta']:9.2e}")
    for w in sched:
        print(f"schedule {args.schedule} from SOC {w['soc']:g}: R = {w['r_end']:.4g} I, "
              f"{w['energy_j']:.2f} J, MSE x+y {w['mse_xy']:.2e}, SOC end {w['soc_end']:.6f}")
    print(f"figure: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
