"""State estimation: source (truth / odometry) + the paper's injected error, seeded."""

import math

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.estimation.injected import PAPER_ERROR_BOUND, StateEstimator

TRUTH = np.array([2.0, 1.0, 0.5])
ODOM = np.array([2.1, 0.9, 0.45])
BOUND = np.array(PAPER_ERROR_BOUND)


def _errors(est, n=20000):
    return np.array([est.estimate(TRUTH, ODOM).error for _ in range(n)])


def test_noise_off_gives_the_source_exactly():
    assert np.array_equal(StateEstimator("truth", scale=0).estimate(TRUTH, ODOM).pose, TRUTH)
    assert np.array_equal(StateEstimator("odometry", scale=0).estimate(TRUTH, ODOM).pose, ODOM)


def test_uniform_error_is_bounded_with_the_paper_sizes():
    e = _errors(StateEstimator(seed=1))
    assert np.all(np.abs(e) <= BOUND)
    # uniform in ±b: the extremes are reached, mean 0, standard deviation b/√3
    np.testing.assert_allclose(np.abs(e).max(axis=0), BOUND, rtol=1e-2)
    np.testing.assert_allclose(e.mean(axis=0), 0.0, atol=0.02 * BOUND.max())
    np.testing.assert_allclose(e.std(axis=0), BOUND / math.sqrt(3), rtol=0.03)
    assert BOUND[2] == pytest.approx(math.radians(2.0))


def test_gaussian_error_and_scale():
    e = _errors(StateEstimator(distribution="gaussian", scale=0.5, seed=2))
    np.testing.assert_allclose(e.std(axis=0), 0.5 * BOUND, rtol=0.03)


def test_seeded_sequences():
    a, b, c = (_errors(StateEstimator(seed=s), 50) for s in (7, 7, 8))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    est = StateEstimator(seed=7)
    first = _errors(est, 5)
    est.reset()
    assert np.array_equal(_errors(est, 5), first)


def test_heading_on_the_branch_of_the_reference():
    # the twin reports θ wrapped to (-π, π]; the reference is unwrapped: the MPC must not see a 2π jump
    est = StateEstimator(scale=0).estimate(np.array([1.0, 1.0, -3.1]), ODOM, heading_hint=3.1 + 4 * math.pi)
    assert est.pose[2] == pytest.approx(2 * math.pi - 3.1 + 4 * math.pi)


def test_bad_input():
    with pytest.raises(ConfigError, match="estimate must be one of truth, odometry"):
        StateEstimator("gps")
    with pytest.raises(ConfigError, match="noise must be >= 0"):
        StateEstimator(scale=-1)
    with pytest.raises(ConfigError, match="noise_distribution"):
        StateEstimator(distribution="cauchy")
    with pytest.raises(ConfigError, match="needs a plant with ground truth"):
        StateEstimator("truth").estimate(None, ODOM)
