"""The study's fit and export without a browser: a Python participant drives the study's env directly."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sb3_adherence import AdherenceDQN, OfflineDataset, learn_offline
from sb3_adherence.contract import parse_step_infos
from sb3_adherence.study.driving import PersonDrivenEnv, situation
from sb3_adherence.study.export import to_offline_dataset
from sb3_adherence.study.fit import fit_compliance, fitted_human_env
from sb3_adherence.study.recommenders import make_advise
from sb3_adherence.study.spec import Advice, StudySpec


def drive(theta, blocks, seed=0):
    """Decisions and episodes tables as the server logs them, of a participant who follows with ``theta(where, u)``
    and otherwise drives as the paper's driver (the env's own baseline)."""
    config = StudySpec.example().env
    env, rng = PersonDrivenEnv(config), np.random.default_rng(seed)
    decisions, episodes, episode = [], [], 0
    for name, advice, seeds in blocks:
        advise = make_advise(advice)
        for episode_seed in seeds:
            observation, _ = env.reset(seed=episode_seed)
            fields = {"session": "s", "participant": "p", "episode": episode, "block": name}
            fields["episode_seed"] = episode_seed
            done, step = False, 0
            while not done:
                recommendation, where = advise(env, observation), situation(env)
                action = int(rng.choice(3, p=env.unwrapped.baseline_probs()))
                if recommendation is not None and rng.random() < theta(where, recommendation):
                    action = recommendation
                next_observation, reward, terminated, truncated, _ = env.step(action)
                decisions.append({**fields, **where, "step": step, "observation": observation.tolist(),
                                  "recommendation": recommendation, "action": action, "reward": reward})
                observation, step, done = next_observation, step + 1, terminated or truncated
            final = {f"final_{key}": value for key, value in situation(env).items()}
            episodes.append({**fields, **final, "status": "complete", "final_observation": observation.tolist(),
                             "outcome": "terminated" if terminated else "truncated"})
            episode += 1
    return pd.DataFrame(decisions), pd.DataFrame(episodes), config


BLOCKS = [
    ("alone", Advice("none"), range(100, 106)),
    ("left", Advice("rule", name="constant_left"), range(200, 204)),
    ("merge", Advice("rule", name="leave_merge_lane_early"), range(300, 304)),
]


@pytest.fixture(scope="module")
def constant_drives():
    return drive(lambda where, u: 0.7, BLOCKS)


def test_the_fit_recovers_a_constant_theta_and_prefers_contextual_when_it_is(constant_drives):
    decisions, _, _ = constant_drives
    fit = fit_compliance(decisions, n_resamples=99)
    assert fit.theta_ci[0] <= 0.7 <= fit.theta_ci[1] and fit.theta_ci[1] - fit.theta_ci[0] < 0.3
    assert not fit.prefers_contextual
    contextual, _, _ = drive(lambda where, u: 0.9 if where["ego_speed_kmh"] < 30 else 0.2, BLOCKS, seed=1)
    fit = fit_compliance(contextual, n_resamples=99)
    assert fit.prefers_contextual
    slow = contextual[contextual["recommendation"].notna()].assign(ego_speed_kmh=10.0)
    fast = slow.assign(ego_speed_kmh=50.0)
    assert fit.contextual_theta(slow).mean() > fit.contextual_theta(fast).mean() + 0.3


def test_a_group_fit_resamples_participants(constant_drives):
    decisions, _, _ = constant_drives
    second = decisions.assign(participant="q", session="t")
    fit = fit_compliance(pd.concat([decisions, second]), unit="participant", n_resamples=20)
    assert fit.n_units == 2 and fit.n_decisions == 2 * (decisions["recommendation"].notna()).sum()
    with pytest.raises(ValueError, match="unit"):
        fit_compliance(decisions, unit="block")


def test_the_fitted_human_meets_the_contract_and_trains_a_recommender(constant_drives):
    decisions, _, config = constant_drives
    fit = fit_compliance(decisions, n_resamples=20)
    for contextual in (False, True):
        env = fitted_human_env(fit, config, contextual=contextual)
        env.reset(seed=5)
        followed = []
        for _ in range(30):
            _, _, terminated, truncated, info = env.step(0)
            steps = parse_step_infos([info], 3)
            followed.append(int(steps.executed_actions[0]) == 0)
            if terminated or truncated:
                env.reset()
        assert 0 < np.mean(followed) < 1  # a human who follows part of the time
    model = AdherenceDQN("MlpPolicy", fitted_human_env(fit, config), learning_starts=20, buffer_size=500, seed=0)
    model.learn(60)


def test_export_of_the_drives_alone_is_an_offline_dataset_learn_offline_reads(constant_drives, tmp_path):
    decisions, episodes, config = constant_drives
    fit = fit_compliance(decisions, n_resamples=20)
    dataset = to_offline_dataset(decisions, episodes, fit.own_policy)
    alone = decisions[decisions["recommendation"].isna()]
    assert len(dataset) == len(alone) and dataset.n_episodes == 6
    np.testing.assert_array_equal(dataset.executed_actions, alone["action"].to_numpy())
    dataset.save(tmp_path / "drives.npz")
    assert len(OfflineDataset.load(tmp_path / "drives.npz")) == len(dataset)
    model = AdherenceDQN("MlpPolicy", PersonDrivenEnv(config), theta=fit.theta, learning_starts=0, seed=0)
    learn_offline(model, dataset, gradient_steps=10)
