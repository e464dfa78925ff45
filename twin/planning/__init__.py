"""Path planning layer (paper Fig. 3): time-parameterised references x_ref(t) = (x, y, θ) for the MPC."""

from twin.planning.references import (
    HEADINGS,
    REFERENCES,
    Circle,
    Lemniscate,
    Line,
    Reference,
    Waypoints,
    horizon_window,
    make_reference,
)

__all__ = [
    "HEADINGS",
    "REFERENCES",
    "Circle",
    "Lemniscate",
    "Line",
    "Reference",
    "Waypoints",
    "horizon_window",
    "make_reference",
]
