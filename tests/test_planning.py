"""Path planning references: continuity, tangent headings, the lemniscate's box and speed budget."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.kinematics import rotation, wrap_angle
from twin.planning import (
    REFERENCES,
    Circle,
    Lemniscate,
    Line,
    Reference,
    Waypoints,
    horizon_window,
    make_reference,
)

ALL = [
    Lemniscate(),
    Circle(),
    Circle(clockwise=True, phase=1.0),
    Line(),
    Line(start=(4.0, 1.8), end=(0.5, 0.3)),
    Waypoints(),
]


def _local_twist(ref: Reference, t: np.ndarray) -> np.ndarray:
    """Robot-frame twist (vx, vy, ω) needed to follow ``ref`` at times ``t``, by central differences."""
    h = 1e-4
    a, b = ref.sample(t - h), ref.sample(t + h)
    world = (b - a) / (2 * h)
    mid = ref.sample(t)
    return np.array([rotation(th).T @ w for th, w in zip(mid[:, 2], world, strict=True)])


@pytest.mark.parametrize("ref", ALL, ids=lambda r: type(r).__name__)
def test_references_are_continuous(ref: Reference) -> None:
    t = np.linspace(-0.5 * ref.duration, 2.0 * ref.duration, 50001)
    dt = t[1] - t[0]
    p = ref.sample(t)
    assert p.shape == (t.size, 3) and np.all(np.isfinite(p))
    step = np.abs(np.diff(p, axis=0))
    # Path speed <= 0.5 m/s and turn rate <= 0.5 rad/s for every default: no step may exceed that.
    assert step[:, :2].max() <= 0.5 * dt * 1.001
    assert step[:, 2].max() <= 0.5 * dt * 1.001


@pytest.mark.parametrize("ref", ALL, ids=lambda r: type(r).__name__)
def test_batch_and_single_samples_agree(ref: Reference) -> None:
    """θ's 2π branch must not depend on which other times are sampled together."""
    t = np.array([-7.3, 0.0, 3.3, 0.9 * ref.duration, 2.7 * ref.duration + 0.1])
    batch = ref.sample(t)
    single = np.vstack([ref.sample(float(ti)) for ti in t])
    np.testing.assert_allclose(batch, single, atol=1e-12)
    np.testing.assert_allclose(ref.initial_pose, ref.sample(0.0)[0])


@pytest.mark.parametrize(
    "ref",
    [Lemniscate(), Circle(), Circle(clockwise=True), Line()],
    ids=["lemniscate", "circle", "circle_cw", "line"],  # the same names in every xdist worker
)
def test_path_heading_is_the_tangent(ref: Reference) -> None:
    t = np.linspace(0.0, ref.duration, 997)[1:-1]
    h = 1e-5
    d = ref.sample(t + h)[:, :2] - ref.sample(t - h)[:, :2]
    tangent = np.arctan2(d[:, 1], d[:, 0])
    err = wrap_angle(ref.sample(t)[:, 2] - tangent)
    assert np.max(np.abs(err)) < 1e-6


def test_waypoint_heading_follows_segments_and_turns_through_corners() -> None:
    wp = Waypoints(turn_rate=0.4)
    t_nodes = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(wp.points, axis=0).T)) / wp.speed))
    # Passes through every waypoint at its node time, at constant speed between them.
    np.testing.assert_allclose(wp.sample(t_nodes)[:, :2], wp.points, atol=1e-12)
    t = np.linspace(0.0, wp.duration, 40001)
    v = np.diff(wp.sample(t)[:, :2], axis=0) / (t[1] - t[0])
    speed = np.hypot(v[:, 0], v[:, 1])
    spans_node = np.any((t[:-1, None] < t_nodes[None, :]) & (t[1:, None] > t_nodes[None, :]), axis=1)
    np.testing.assert_allclose(speed[~spans_node], wp.speed, rtol=1e-6)
    assert np.all(speed <= wp.speed * (1 + 1e-6))
    # Away from corners (beyond the blend half-window π/2 / 0.4 / 2 s), heading = segment tangent.
    half = 0.5 * (math.pi / 2) / 0.4
    away = np.all(np.abs(t[:, None] - t_nodes[None, 1:-1]) > half + 1e-3, axis=1)
    d = np.gradient(wp.sample(t)[:, :2], axis=0)
    tangent = np.arctan2(d[:, 1], d[:, 0])
    err = wrap_angle(wp.sample(t)[:, 2] - tangent)
    assert np.max(np.abs(err[away][1:-1])) < 1e-6
    # Through the corners, heading turns at exactly turn_rate and never jumps.
    rate = np.abs(np.diff(wp.sample(t)[:, 2])) / (t[1] - t[0])
    assert rate.max() == pytest.approx(0.4, rel=1e-3)
    # Counter-clockwise rectangle: the heading gains +π/2 per corner (3 corners), continuously.
    assert wp.sample(wp.duration)[0, 2] - wp.sample(0.0)[0, 2] == pytest.approx(1.5 * math.pi)
    # Holds the end point afterwards.
    np.testing.assert_allclose(wp.sample(wp.duration + 5.0)[0, :2], wp.points[-1])


def test_lemniscate_defaults_match_the_paper_start() -> None:
    lem = Lemniscate()
    x0 = lem.initial_pose
    np.testing.assert_allclose(x0[:2], [2.4, 1.0])  # the paper's x0 is the curve's start
    assert math.tan(x0[2]) == pytest.approx(0.8, rel=1e-12)
    assert x0[2] == pytest.approx(0.6747, abs=1e-4)  # paper x0 = (2.4, 1, 0.6747)
    assert lem.duration == 45.0


def test_lemniscate_fits_the_box() -> None:
    p = Lemniscate().sample(np.linspace(0.0, 45.0, 100001))
    assert p[:, 0].min() == pytest.approx(0.4, abs=1e-6) and p[:, 0].max() == pytest.approx(4.4, abs=1e-6)
    assert p[:, 1].min() == pytest.approx(0.2, abs=1e-6) and p[:, 1].max() == pytest.approx(1.8, abs=1e-6)
    # Inside the paper's position bounds 0 <= x <= 5, 0 <= y <= 2 with 0.19 m to spare.
    margin = 0.19
    assert p[:, 0].min() >= margin and p[:, 0].max() <= 5.0 - margin
    assert p[:, 1].min() >= margin and p[:, 1].max() <= 2.0 - margin


def test_lemniscate_required_twist_within_limits_at_default_period() -> None:
    lem = Lemniscate()
    twist = _local_twist(lem, np.linspace(0.0, lem.duration, 9001))
    peak = np.abs(twist).max(axis=0)
    # Heading along the path: pure forward motion.
    assert peak[1] < 1e-6
    # The documented budget: 0.358 m/s and 0.376 rad/s against the limits 0.5 and 0.5.
    assert peak[0] == pytest.approx(2 * math.pi / 45 * math.hypot(2.0, 1.6), rel=1e-4)
    assert peak[0] == pytest.approx(0.358, abs=1e-3) and peak[0] <= 0.5
    assert peak[2] == pytest.approx(0.376, abs=1e-3) and peak[2] <= 0.5
    # Change per 0.5 s MPC step well inside Δu = 0.25.
    dt = 0.5
    t = np.arange(0.0, lem.duration, dt)
    assert np.abs(np.diff(_local_twist(lem, t), axis=0)).max() < 0.05
    # A shorter period breaks the turn-rate limit first (period >= 33.8 s needed).
    fast = _local_twist(Lemniscate(period=33.0), np.linspace(0.0, 33.0, 9001))
    assert np.abs(fast[:, 2]).max() > 0.5 and np.abs(fast[:, 0]).max() < 0.5


def test_periodicity_and_winding() -> None:
    lem = Lemniscate()
    t = np.linspace(0.0, 45.0, 101)
    # A figure eight turns as much clockwise as counter-clockwise: θ itself is periodic.
    np.testing.assert_allclose(lem.sample(t + 45.0), lem.sample(t), atol=1e-9)
    np.testing.assert_allclose(lem.sample(t - 90.0), lem.sample(t), atol=1e-9)
    circ = Circle()
    d = circ.sample(t + circ.duration) - circ.sample(t)
    np.testing.assert_allclose(d[:, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(d[:, 2], 2 * math.pi, atol=1e-12)
    cw = Circle(clockwise=True)
    assert cw.sample(cw.duration)[0, 2] - cw.sample(0.0)[0, 2] == pytest.approx(-2 * math.pi)


@pytest.mark.parametrize("name", REFERENCES)
def test_constant_heading(name: str) -> None:
    ref = make_reference(name, heading="constant", theta=0.3)
    p = ref.sample(np.linspace(0.0, ref.duration, 101))
    assert np.all(p[:, 2] == 0.3)
    # Same positions as with the path heading.
    np.testing.assert_allclose(
        p[:, :2], make_reference(name).sample(np.linspace(0.0, ref.duration, 101))[:, :2]
    )


def test_horizon_window() -> None:
    lem = Lemniscate()
    w = horizon_window(lem, 10.0, 0.5, 5)
    np.testing.assert_allclose(w, lem.sample(10.0 + 0.5 * np.arange(1, 6)))
    assert w.shape == (5, 3)


def test_make_reference_names_and_errors() -> None:
    for name in REFERENCES:
        assert isinstance(make_reference(name), Reference)
    with pytest.raises(ConfigError, match="lemniscate, circle, line, waypoints"):
        make_reference("spiral")
    with pytest.raises(ConfigError, match=r"unknown option.*radius.*valid"):
        make_reference("lemniscate", radius=2.0)
    bad = [
        ("lemniscate", {"period": 0.0}, "period"),
        ("lemniscate", {"period": float("nan")}, "period"),
        ("lemniscate", {"center": (1.0, float("nan"))}, "center"),
        ("lemniscate", {"amplitude": (2.0, -1.0)}, "amplitude"),
        ("circle", {"radius": -1.0}, "radius"),
        ("circle", {"heading": "sideways"}, "heading"),
        ("line", {"start": (1.0, 1.0), "end": (1.0, 1.0)}, "end"),
        ("line", {"speed": 0.0}, "speed"),
        ("waypoints", {"points": [(1.0, 1.0)]}, "points"),
        ("waypoints", {"points": [(1.0, 1.0), (1.0, 1.0), (2.0, 1.0)]}, "points"),
        ("waypoints", {"turn_rate": -0.1}, "turn_rate"),
        ("waypoints", {"theta": float("inf"), "heading": "constant"}, "theta"),
    ]
    for name, kw, field in bad:
        with pytest.raises(ConfigError, match=field):
            make_reference(name, **kw)
    with pytest.raises(ConfigError, match="finite"):
        Lemniscate().sample([0.0, float("nan")])
