"""The value of following a reference rule: the env's next_reference_action, the buffer, the variant's target."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import sb3_adherence  # noqa: F401  (registers the envs)
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.models import build_model
from benchmarks.runner.specs import METHODS
from benchmarks.scenario_selection import BUDGETS, candidate_specs
from benchmarks.variants import AdherenceDQNVariant
from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBuffer
from sb3_adherence.contract import NEXT_REFERENCE_ACTION, AdherenceInfoError
from sb3_adherence.envs.lane_change.recommenders import RULES
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env

RULE = "destination_outer_lane_ttc"
CONFIG = {"reference_recommender": RULE}


def test_each_step_reports_the_rules_advice_at_the_returned_observation_also_the_last():
    env = gym.make("LaneChangeSituations-v0", theta=0.5, config=CONFIG)
    lane_change, rng = env.unwrapped, np.random.default_rng(0)
    advice, ends = [], 0
    env.reset(seed=5)
    while ends < 3:
        *_, terminated, truncated, info = env.step(int(rng.integers(3)))
        expected = RULES[RULE](lane_change.snapshot(), lane_change.layout)  # before any reset: the terminal state
        assert info[NEXT_REFERENCE_ACTION] == expected
        advice.append(expected)
        if terminated or truncated:
            ends += 1
            env.reset(seed=5 + ends)
    assert len(set(advice)) > 1  # the rule's advice changes with the traffic: the check could fail
    plain = gym.make("LaneChangeSituations-v0", theta=0.5)
    plain.reset(seed=5)
    assert NEXT_REFERENCE_ACTION not in plain.step(1)[-1]


def test_the_vector_env_reports_what_the_single_env_reports():
    venv = make_sb3_vec_env(3, seed=20, scenario="situations", config=CONFIG)
    venv.reset()
    singles = [gym.make("LaneChangeSituations-v0", config=CONFIG) for _ in range(3)]
    for index, single in enumerate(singles):
        single.reset(seed=20 + index)
    for _ in range(15):  # no episode ends this early
        _, _, dones, infos = venv.step(np.array([0, 1, 2]))
        assert not dones.any()
        for index, single in enumerate(singles):
            assert single.step(index)[-1][NEXT_REFERENCE_ACTION] == infos[index][NEXT_REFERENCE_ACTION]


def test_an_unknown_rule_is_refused_with_the_names_to_use():
    with pytest.raises(ValueError, match="reference_recommender.*destination_outer_lane_ttc"):
        gym.make("LaneChangeSituations-v0", config={"reference_recommender": "always_left"})


def test_a_buffer_that_keeps_the_advice_raises_where_a_step_lacks_it():
    venv = make_sb3_vec_env(2, seed=0, scenario="situations")
    buffer = AdherenceReplayBuffer(10, venv.observation_space, venv.action_space, n_envs=2,
                                   require_reference_actions=True)  # fmt: skip
    obs = venv.reset()
    next_obs, rewards, dones, infos = venv.step(np.array([1, 1]))
    with pytest.raises(AdherenceInfoError, match="lacks 'next_reference_action'.*reference_recommender"):
        buffer.add(obs, next_obs, np.array([1, 1]), rewards, dones, infos)


@pytest.mark.filterwarnings("ignore:learn\\(\\) ends")
def test_the_target_values_the_rules_next_recommendation_not_the_greedy_one():
    venv = make_sb3_vec_env(4, seed=1, scenario="situations", config=CONFIG)
    model = AdherenceDQNVariant("MlpPolicy", venv, next_recommendation="reference", learning_starts=10_000, seed=0,
                                theta=0.5, baseline_target="expected")  # fmt: skip
    model.learn(400)  # no gradient step: a random Q-network, a buffer of the rule's advice
    buffer = model.replay_buffer
    stored = buffer.next_reference_actions[: buffer.pos]
    assert set(np.unique(stored)) > {1}  # not all keep
    batch = buffer.sample(256)
    with th.no_grad():
        next_q = model.q_net_target(batch.next_observations)
    rule_value = th.gather(next_q, 1, batch.next_reference_actions)
    expected = batch.rewards + (1 - batch.dones) * model.gamma * (
        0.5 * rule_value + 0.5 * (next_q * batch.next_baseline_probs).sum(1, keepdim=True)
    )
    th.testing.assert_close(model.target_q_values(batch), expected)
    greedy = AdherenceDQNVariant("MlpPolicy", venv, learning_starts=10_000, seed=0, theta=0.5)
    greedy.q_net_target.load_state_dict(model.q_net_target.state_dict())
    assert not th.allclose(greedy.target_q_values(batch), expected)  # differs where the rule is not greedy


def test_double_q_and_the_reference_target_are_refused_together():
    with pytest.raises(ValueError, match="choose one"):
        AdherenceDQNVariant("MlpPolicy", make_sb3_vec_env(1, scenario="situations", config=CONFIG), double_q=True,
                            next_recommendation="reference")  # fmt: skip


def test_the_method_trains_in_the_env_with_the_rule_and_keys_its_cache_apart():
    learned = ("adherence_dqn", "adherence_dqn_ttc_target")
    specs = candidate_specs("tiny", BUDGETS["tiny"], "situations_crash", (700,), learned)
    (spec,) = [s for s in specs if s.method == "adherence_dqn_ttc_target"]
    assert dict(METHODS["adherence_dqn_ttc_target"].env_config) == CONFIG
    model = build_model(spec)[0]
    assert type(model) is AdherenceDQNVariant and model.next_recommendation == "reference"
    assert model.replay_buffer.next_reference_actions is not None
    (plain,) = [s for s in specs if s.method == "adherence_dqn"]
    assert inputs_fingerprint(spec) != inputs_fingerprint(plain)


class RecordAdvice(BaseCallback):
    """At every training step: the recommendation and the rule's advice at its observation (None at an episode's
    first step, where no step info has told it yet)."""

    def _on_training_start(self) -> None:
        self.steps: list[tuple[int, int | None]] = []
        self.advice: int | None = None

    def _on_step(self) -> bool:
        info, done = self.locals["infos"][0], bool(self.locals["dones"][0])
        self.steps.append((info["recommended_action"], self.advice))
        self.advice = None if done else info[NEXT_REFERENCE_ACTION]
        return True


@pytest.mark.filterwarnings("ignore:learn\\(\\) ends")
@pytest.mark.parametrize("epsilon", [0.0, 1.0])
def test_exploration_around_the_rule_recommends_its_advice_unless_it_draws_a_random_one(epsilon):
    venv = make_sb3_vec_env(1, seed=3, scenario="situations", config=CONFIG)
    model = AdherenceDQNVariant("MlpPolicy", venv, exploration="reference", learning_starts=0, seed=0, theta=0.5,
                                exploration_initial_eps=epsilon, exploration_final_eps=epsilon)  # fmt: skip
    recorder = RecordAdvice()
    model.learn(300, callback=recorder)
    known = [(recommended, advice) for recommended, advice in recorder.steps if advice is not None]
    agree = np.mean([recommended == advice for recommended, advice in known])
    assert len(known) > 250 and len({advice for _, advice in known}) > 1  # the rule's advice varies
    # Without random draws the recommendation is the rule's; with only random ones it matches a third of the time
    # (binomial over ~290 steps: standard error 0.03).
    assert (agree == 1.0) if epsilon == 0.0 else (abs(agree - 1 / 3) < 0.15)


def test_exploration_around_the_rule_needs_its_advice_in_the_step_infos():
    model = AdherenceDQNVariant("MlpPolicy", make_sb3_vec_env(1, scenario="situations"), exploration="reference",
                                learning_starts=0, seed=0)  # fmt: skip
    with pytest.raises(AdherenceInfoError, match="lacks 'next_reference_action'.*reference_recommender"):
        model.learn(5)
