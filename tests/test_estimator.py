"""Properties of the online theta estimator."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_adherence import ComplianceEstimator

actions = st.integers(min_value=0, max_value=2)
steps = st.lists(st.tuples(actions, actions, actions), min_size=1, max_size=60)
forgetting = st.floats(min_value=0.5, max_value=1.0)
#: No per-example deadline: a loaded CI machine stalls now and then.
untimed = settings(deadline=None)


def feed(estimator, sequence):
    for recommended, baseline, executed in sequence:
        estimator.update([recommended], [baseline], [executed])


@untimed
@given(steps, forgetting, st.sampled_from(["informative", "paper"]))
def test_estimate_is_a_probability(sequence, factor, mode):
    estimator = ComplianceEstimator(mode, factor)
    feed(estimator, sequence)
    assert 0.0 <= estimator.theta_hat <= 1.0


@untimed
@given(steps)
def test_informative_estimate_is_the_mean_over_informative_steps(sequence):
    estimator = ComplianceEstimator("informative")
    feed(estimator, sequence)
    followed = [e == r for r, b, e in sequence if r != b]
    expected = np.mean(followed) if followed else estimator.initial_theta
    assert estimator.theta_hat == pytest.approx(expected)


@untimed
@given(steps)
def test_paper_estimate_is_the_mean_over_all_steps(sequence):
    estimator = ComplianceEstimator("paper")
    feed(estimator, sequence)
    assert estimator.theta_hat == pytest.approx(np.mean([e == r for r, b, e in sequence]))


@untimed
@given(steps, actions, actions)
def test_steps_where_recommendation_equals_baseline_do_not_move_the_estimate(sequence, action, executed):
    estimator = ComplianceEstimator("informative", 0.9)
    feed(estimator, sequence)
    before = estimator.theta_hat
    estimator.update([action], [action], [executed])
    assert estimator.theta_hat == before


@untimed
@given(steps, forgetting)
def test_forgetting_weights_counted_steps_geometrically(sequence, factor):
    estimator = ComplianceEstimator("informative", factor)
    feed(estimator, sequence)
    followed = [e == r for r, b, e in sequence if r != b]
    if followed:
        weights = factor ** np.arange(len(followed))[::-1]
        assert estimator.theta_hat == pytest.approx(np.dot(weights, followed) / weights.sum())


@untimed
@given(steps)
def test_a_batch_update_equals_sequential_updates(sequence):
    batched, sequential = ComplianceEstimator("informative", 0.95), ComplianceEstimator("informative", 0.95)
    feed(sequential, sequence)
    batched.update(*(np.array(column) for column in zip(*sequence, strict=True)))
    assert batched.__dict__ == pytest.approx(sequential.__dict__)


@settings(deadline=None, max_examples=20, derandomize=True)  # statistical: the same draws every run
@given(st.floats(0.05, 0.95), st.floats(0.0, 0.9), st.integers(0, 2**32 - 1))
def test_informative_estimate_is_within_binomial_error(theta, p_agree, seed):
    """Simulate the human; the unbiased estimate stays within 5 standard errors whatever the agreement rate."""
    rng = np.random.default_rng(seed)
    n = 4000
    baseline = rng.integers(0, 3, n)
    agree = rng.random(n) < p_agree
    recommended = np.where(agree, baseline, (baseline + rng.integers(1, 3, n)) % 3)
    executed = np.where(rng.random(n) < theta, recommended, baseline)
    estimator = ComplianceEstimator("informative")
    estimator.update(recommended, baseline, executed)
    n_counted = estimator.n_informative
    assert abs(estimator.theta_hat - theta) <= 5 * np.sqrt(theta * (1 - theta) / n_counted)


def test_forgetting_tracks_a_drifting_compliance_level():
    rng = np.random.default_rng(0)
    plain, forgetful = ComplianceEstimator(), ComplianceEstimator(forgetting=0.99)
    for theta in (0.9, 0.2):  # the human stops listening half-way
        recommended = np.zeros(3000, dtype=int)
        baseline = np.ones(3000, dtype=int)
        executed = np.where(rng.random(3000) < theta, recommended, baseline)
        plain.update(recommended, baseline, executed)
        forgetful.update(recommended, baseline, executed)
    # Window ~100 steps: standard error ~0.04, tolerance 0.15 is > 3.5 SE; the plain mean sits near 0.55.
    assert abs(forgetful.theta_hat - 0.2) < 0.15
    assert abs(plain.theta_hat - 0.55) < 0.05


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="theta_estimator"):
        ComplianceEstimator("naive")
    with pytest.raises(ValueError, match="theta_forgetting"):
        ComplianceEstimator(forgetting=1.5)
    with pytest.raises(ValueError, match="initial_theta"):
        ComplianceEstimator(initial_theta=2.0)
