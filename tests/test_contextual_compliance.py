"""Compliance that depends on the situation: the exact solution and ContextualAdherenceDQN."""

import glob

import numpy as np
import pytest
import torch as th
from mdps import (
    EXACT_TEST_TRAINING,
    LANE_BASELINE,
    LANE_GAMMA,
    LANE_REWARDS,
    LANE_START,
    LANE_THETA,
    LANE_TRANSITIONS,
    lane_env,
    shortcut_env,
)

from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN
from sb3_adherence.adherence_dqn.targets import recommendation_values
from sb3_adherence.tabular import best_recommendations, reachable_states, recommendation_policy_value, solve_adherence_q

CONGESTED, LEFT, RIGHT = 1, 0, 2
# Constant compliance levels to compare with (theta = 0 makes every recommendation equally useless).
CONSTANT_THETAS = np.linspace(0.05, 1.0, 20)
# At the start state the best recommendation ("left", 2.231) beats "right" (1.844) by 0.39 in value, so a learner
# whose recommendation is within 0.1 of the optimum has found it.
VALUE_TOLERANCE = 0.1
SMALL = {"learning_starts": 50, "train_freq": 1, "target_update_interval": 50, "policy_kwargs": {"net_arch": [16]}}


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    # Networks of 32 units: a second intra-op thread only adds synchronization (much of it on a loaded machine).
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def exact_recommendation_values():
    q_values = solve_adherence_q(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, LANE_THETA, LANE_GAMMA)
    return recommendation_values(q_values, LANE_THETA, LANE_BASELINE)


def lane_value(recommendations):
    """Expected discounted return from each state under the true, contextual compliance."""
    return recommendation_policy_value(
        LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, LANE_THETA, LANE_GAMMA, recommendations
    )


def test_contextual_optimum_differs_from_every_constant_theta_optimum():
    optimum = best_recommendations(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, LANE_THETA, LANE_GAMMA)
    assert optimum[CONGESTED] == LEFT  # the change the driver follows
    optimal_value = lane_value(optimum)
    regrets = []
    for theta in CONSTANT_THETAS:
        recommendations = best_recommendations(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, theta, LANE_GAMMA)
        assert recommendations[CONGESTED] == RIGHT, theta  # executed, "right" is best: every constant theta says so
        regrets.append(optimal_value[LANE_START] - lane_value(recommendations)[LANE_START])
    # Regret per episode (discounted return from the start) of the constant-theta optimum: 0.866 for theta <= 0.8
    # (recommend "right" in the jam), 1.269 above (also "right" from the left lane, through the jam).
    np.testing.assert_allclose(min(regrets), 0.866, atol=1e-3)
    np.testing.assert_allclose(max(regrets), 1.269, atol=1e-3)
    np.testing.assert_allclose(optimal_value[LANE_START], 2.231, atol=1e-3)


def test_constant_theta_table_is_the_scalar_solution():
    scalar = solve_adherence_q(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, 0.4, LANE_GAMMA)
    table = solve_adherence_q(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, np.full((3, 3), 0.4), LANE_GAMMA)
    np.testing.assert_allclose(table, scalar, rtol=1e-12)


def test_bad_theta_table_is_rejected():
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        solve_adherence_q(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, np.full(3, 0.4), LANE_GAMMA)
    with pytest.raises(ValueError, match=r"in \[0, 1\] everywhere"):
        solve_adherence_q(LANE_TRANSITIONS, LANE_REWARDS, LANE_BASELINE, LANE_THETA * 2, LANE_GAMMA)


def train_on_lanes(algorithm, tensorboard_log=None, **kwargs):
    model = algorithm(
        "MlpPolicy",
        lane_env(),
        gamma=LANE_GAMMA,
        learning_rate=2e-3,
        tensorboard_log=tensorboard_log,
        seed=0,
        **EXACT_TEST_TRAINING,
        **kwargs,
    )
    return model.learn(3000, log_interval=20)


@pytest.fixture(scope="module")
def contextual_model(tmp_path_factory):
    tensorboard_log = str(tmp_path_factory.mktemp("tensorboard"))
    return train_on_lanes(ContextualAdherenceDQN, tensorboard_log, compliance_net_kwargs={"net_arch": [32]})


def test_contextual_adherence_dqn_recommends_the_exact_optimum_in_every_reachable_state(contextual_model):
    exact = exact_recommendation_values()
    optimum = exact.argmax(axis=1)
    states = reachable_states(LANE_TRANSITIONS, LANE_BASELINE, LANE_THETA, optimum, LANE_START)
    np.testing.assert_array_equal(states, [0, 1, 2])
    recommended, _ = contextual_model.predict(np.eye(3, dtype=np.float32), deterministic=True)
    chosen = exact[states, recommended[states]]
    assert np.all(chosen >= exact[states].max(axis=1) - VALUE_TOLERANCE), (recommended, exact)
    assert recommended[CONGESTED] == LEFT
    # What it learnt about the human: theta_hat(x, u) and p_hat(b | x) near the truth where it matters.
    theta_hat = contextual_model.predict_compliance(np.eye(3, dtype=np.float32))
    assert abs(theta_hat[CONGESTED, RIGHT] - 0.15) < 0.1 and abs(theta_hat[CONGESTED, LEFT] - 0.9) < 0.1
    np.testing.assert_allclose(contextual_model.predict_baseline(np.eye(3, dtype=np.float32)), LANE_BASELINE, atol=0.05)


def test_constant_adherence_dqn_recommends_right_in_the_jam():
    model = train_on_lanes(AdherenceDQN)
    exact = exact_recommendation_values()
    recommended, _ = model.predict(np.eye(3, dtype=np.float32), deterministic=True)
    assert recommended[CONGESTED] == RIGHT
    assert exact[CONGESTED, recommended[CONGESTED]] < exact[CONGESTED].max() - 0.3


def test_deep_target_is_the_tabular_bellman_equation(contextual_model):
    """r + gamma max_u [theta_hat Q'(x', u) + (1 - theta_hat) B(x')], the tabular V with the network's own parts."""
    np.random.seed(0)
    batch = contextual_model.replay_buffer.sample(256)
    target = contextual_model.target_q_values(batch).numpy().reshape(-1)
    eye = np.eye(3, dtype=np.float32)
    with th.no_grad():
        q_target = contextual_model.q_net_target(th.as_tensor(eye)).numpy()
    theta_hat = contextual_model.predict_compliance(eye)
    # The lane env gives the exact baseline probabilities, so B(x') is the exact expectation.
    state_values = recommendation_values(q_target, theta_hat, LANE_BASELINE).max(axis=1)
    next_states = batch.next_observations.numpy().argmax(axis=1)
    expected = batch.rewards.numpy().reshape(-1) + LANE_GAMMA * state_values[next_states]  # no terminal states
    np.testing.assert_allclose(target, expected, atol=1e-4)


def test_calibration_is_logged_to_tensorboard(contextual_model):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(glob.glob(f"{contextual_model.tensorboard_log}/AdherenceDQN_1/events.*")[0])
    events.Reload()
    for tag in ("train/compliance_log_loss", "train/compliance_brier", "train/baseline_log_loss"):
        values = [event.value for event in events.Scalars(tag)]
        assert values and all(np.isfinite(values)), tag
    # Better than a coin: the Brier score of always saying 0.5 is 0.25.
    assert events.Scalars("train/compliance_brier")[-1].value < 0.2


def test_save_load_keeps_the_compliance_model(tmp_path):
    model = ContextualAdherenceDQN("MlpPolicy", lane_env(), seed=0, **SMALL).learn(200)
    model.save(tmp_path / "model.zip")
    loaded = ContextualAdherenceDQN.load(tmp_path / "model.zip", env=lane_env())
    observations = np.eye(3, dtype=np.float32)
    np.testing.assert_array_equal(loaded.predict_compliance(observations), model.predict_compliance(observations))
    np.testing.assert_array_equal(loaded.predict_baseline(observations), model.predict_baseline(observations))
    np.testing.assert_array_equal(
        loaded.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )
    optimizer_state = loaded.compliance_net.optimizer.state_dict()["state"]
    assert optimizer_state and all(state["step"] > 0 for state in optimizer_state.values())
    loaded.learn(100)  # and it trains on


def test_predict_handles_single_observations_and_exploration():
    model = ContextualAdherenceDQN("MlpPolicy", lane_env(), seed=0, **SMALL)
    action, _ = model.predict(np.eye(3, dtype=np.float32)[1], deterministic=True)
    assert action.shape == () and 0 <= action < 3
    model.exploration_rate = 1.0
    actions, _ = model.predict(np.tile(np.eye(3, dtype=np.float32), (100, 1)))
    assert actions.shape == (300,) and set(actions.tolist()) == {0, 1, 2}


def test_constant_model_reports_its_one_theta_and_has_no_baseline_model():
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), theta=0.3, **SMALL)
    np.testing.assert_array_equal(model.predict_compliance(np.eye(3, dtype=np.float32)), np.full((3, 3), 0.3))
    assert not hasattr(model, "predict_baseline") and not hasattr(model, "compliance_net")
    assert "compliance_net" not in model._get_torch_save_params()[0]


def test_a_contextual_model_takes_no_fixed_theta():
    with pytest.raises(ValueError, match="pass theta=None"):
        ContextualAdherenceDQN("MlpPolicy", shortcut_env(0.5), theta=0.5)
