"""The ``faults`` block of a run's summary, from its injector, diagnosis monitor and tolerance layer."""

from __future__ import annotations

from typing import Any


def fault_report(exp: Any) -> dict[str, Any]:
    """The ``faults`` block of `twin.experiments.loop.Experiment` ``exp``: injected, detected (with
    ``t_onset``), reconfigured, events, monitor cost.

    ``injected``: ``{kind, wheel (1-3 or null), t [s], value, t_config}``; ``detected``: ``{kind, wheel,
    t (confirmed) [s], t_onset [s], value (estimate), evidence}``; ``reconfigured``: ``{kind, wheel, t,
    action}``; ``events``: e.g. ``{event: "handover", t, wheels}``; ``diagnosis``: whether the monitor and
    the tolerance ran (the monitor's wall time is ``timing.diagnosis_s``)."""
    inj, mon, tol = exp.injector, exp.diagnosis, exp.tolerance
    return {
        "injected": [f.as_dict() for f in inj.injected] if inj is not None else [],
        "pending": [{"kind": f.kind, "wheel": f.wheel, "t": f.t} for f in inj.pending]
        if inj is not None
        else [],
        "detected": [d.as_dict() for d in mon.detections] if mon is not None else [],
        "reconfigured": [r.as_dict() for r in tol.reconfigured] if tol is not None else [],
        "events": list(tol.events) if tol is not None else [],
        "thresholds": dict(vars(mon.th)) if mon is not None else None,
        "diagnosis": {"enabled": mon is not None, "tolerance": tol is not None},
    }
