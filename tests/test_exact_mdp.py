"""AdherenceDQN against the exact solution of small MDPs."""

import numpy as np
import pytest
import torch as th
from mdps import (
    EXACT_TEST_TRAINING,
    GAMMA,
    SHORTCUT_BASELINE,
    SHORTCUT_REWARDS,
    SHORTCUT_TRANSITIONS,
    agreeing_env,
    shortcut_env,
)

from sb3_adherence import AdherenceDQN, ComplianceEstimator
from sb3_adherence.tabular import solve_adherence_q

TRUE_THETA = 0.5
# Q-gaps in the shortcut MDP are >= 0.165 at theta = 0.5 (0.75 vs 0.585 at the start state), so a learner within
# 0.05 of the optimum picks the optimal action.
VALUE_TOLERANCE = 0.05


def train_on_shortcut(theta: float | None, seed: int) -> AdherenceDQN:
    model = AdherenceDQN(
        "MlpPolicy",
        shortcut_env(TRUE_THETA),
        theta=theta,
        gamma=GAMMA,
        learning_rate=1e-3,
        seed=seed,
        **EXACT_TEST_TRAINING,
    )
    return model.learn(6000)


def greedy_recommendations(model: AdherenceDQN, n_states: int) -> np.ndarray:
    actions, _ = model.predict(np.eye(n_states, dtype=np.float32), deterministic=True)
    return actions


def test_exact_solution_differs_between_full_and_partial_compliance():
    q_full = solve_adherence_q(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS, SHORTCUT_BASELINE, 1.0, GAMMA)
    q_half = solve_adherence_q(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS, SHORTCUT_BASELINE, 0.5, GAMMA)
    assert q_full[0].argmax() == 1  # take the shortcut when the human always complies
    assert q_half[0].argmax() == 0  # the safe road when it complies half the time
    np.testing.assert_allclose(q_half[0], [0.75, 0.585, 0.0])


@pytest.mark.parametrize("seed", [0, 1])
def test_adherence_dqn_recommends_exactly_optimal_actions(seed):
    model = train_on_shortcut(theta=None, seed=seed)
    q_exact = solve_adherence_q(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS, SHORTCUT_BASELINE, TRUE_THETA, GAMMA)
    recommended = greedy_recommendations(model, 3)
    chosen_values = q_exact[np.arange(3), recommended]
    assert np.all(chosen_values >= q_exact.max(axis=1) - VALUE_TOLERANCE), (recommended, q_exact)
    assert recommended[0] == 0
    # The learnt Q approximates the exact one where the policy matters.
    with th.no_grad():
        q_learnt = model.q_net(th.eye(3)).numpy()
    np.testing.assert_allclose(q_learnt[0, :2], q_exact[0, :2], atol=0.1)
    assert abs(model.theta_hat - TRUE_THETA) < 0.05


def test_full_compliance_dqn_learns_the_wrong_recommendation():
    """A DQN that assumes full compliance (theta fixed to 1) takes the shortcut, which is worse at theta = 0.5."""
    model = train_on_shortcut(theta=1.0, seed=0)
    q_exact = solve_adherence_q(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS, SHORTCUT_BASELINE, TRUE_THETA, GAMMA)
    recommended = greedy_recommendations(model, 3)
    assert recommended[0] == 1
    assert q_exact[0, recommended[0]] < q_exact[0].max() - 0.1


def test_theta_estimate_is_unbiased_where_recommendation_and_baseline_coincide():
    true_theta = 0.3
    model = AdherenceDQN(
        "MlpPolicy",
        agreeing_env(true_theta),
        gamma=0.5,
        learning_rate=1e-3,
        learning_starts=100,
        exploration_fraction=0.2,
        exploration_final_eps=0.05,
        target_update_interval=100,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    # Track the paper's estimator on the same steps through the same infos.
    paper = ComplianceEstimator("paper")
    original_update = model.compliance_estimator.update

    def update_both(*steps):
        original_update(*steps)
        paper.update(*steps)

    model.compliance_estimator.update = update_both
    model.learn(5000)
    estimator = model.compliance_estimator
    assert estimator.disagreement_rate < 0.5  # recommendation and baseline coincide on most steps
    # Binomial standard error of the informative estimate: sqrt(0.21 / n) ~ 0.01 here, so 0.05 is ~5 SE.
    assert estimator.n_informative > 1500
    assert abs(model.theta_hat - true_theta) < 0.05
    # The paper's estimator counts coinciding steps as compliance: biased up by (1 - theta) P(coincide) > 0.35.
    assert paper.theta_hat - true_theta > 0.2
