"""The benchmarks' runner on the zoo file's ``n_envs``: the native vector env for a fast set, one env for the rest."""

import json
import os
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import pytest

from benchmarks import paper_table
from benchmarks import scenario_selection as selection
from benchmarks.runner.cache import cache_path, inputs_fingerprint
from benchmarks.runner.envs import make_training_env
from benchmarks.runner.models import build_model, run, zoo_file
from benchmarks.runner.paths import ROOT
from benchmarks.runner.specs import METHODS, PAPER_THETA, TINY_OVERRIDES, Budget, RunSpec
from sb3_adherence.envs.lane_change.vector import LaneChangeSB3VecEnv
from sb3_adherence.zoo_config import ZooConfigError, read_zoo_file, read_zoo_n_envs

CACHE_DIR = os.path.join(ROOT, "benchmarks", "results")
FAST_SET = "situations_fast"
#: The zoo sets on the fast path (8 envs): the fast set and the probes built on it.
VECTOR_SETS = (FAST_SET, "situations_long", "situations_norm", "situations_attention", "situations_relative")
ZOO_SETS = sorted(path.name for path in Path(ROOT, "zoo_configs").iterdir() if path.is_dir())


def test_the_committed_runs_keep_their_fingerprints() -> None:
    # Reading n_envs adds nothing to a spec: every committed run of these presets is still found under its key.
    specs = [
        *paper_table.paper_table_specs("quick"),
        *selection.all_specs("scenario_selection", selection.BUDGETS["full"], selection.SEEDS),
    ]
    compared = 0
    for spec in specs:
        path = cache_path(spec, CACHE_DIR)
        if os.path.exists(path):
            with open(path) as file:
                assert json.load(file)["inputs"] == inputs_fingerprint(spec), path
            compared += 1
    assert compared >= 40


@pytest.mark.parametrize("zoo_set", ZOO_SETS)
def test_only_the_fast_path_sets_train_on_several_envs(zoo_set: str) -> None:
    for algo in ("adherence_dqn", "dqn"):
        path = zoo_file(zoo_set, algo)
        for env_id in read_zoo_file(path):
            assert read_zoo_n_envs(path, env_id) == (8 if zoo_set in VECTOR_SETS else 1), (path, env_id)


@pytest.mark.parametrize("n_envs", [0, -2, 2.5, True, "8"])
def test_a_bad_n_envs_is_refused_naming_the_key(tmp_path: Path, n_envs: object) -> None:
    path = tmp_path / "adherence_dqn.yml"
    path.write_text(json.dumps({"LaneChange-v0": {"n_timesteps": 100, "policy": "MlpPolicy", "n_envs": n_envs}}))
    with pytest.raises(ZooConfigError, match="n_envs is .*whole number >= 1"):
        read_zoo_n_envs(str(path), "LaneChange-v0")


def test_several_envs_need_a_native_vector_env_and_a_human_that_does_not_change() -> None:
    with pytest.raises(ValueError, match="CartPole-v1 has no native vector env"):
        make_training_env(0.5, {}, "CartPole-v1", 8, seed=0)
    with pytest.raises(ValueError, match="compliance 'drift'"):
        make_training_env(0.5, {"config": {"compliance": "drift"}}, "LaneChange-v0", 2, seed=0)
    assert isinstance(make_training_env(0.5, {}, "LaneChange-v0", 1, seed=0), gym.Env)


def fast_spec(method: str) -> RunSpec:
    """A tiny run of the fast set: 200 transitions (25 vector steps of 8), learning from transition 50."""
    budget = Budget(FAST_SET, 200, 2, 1, curve_timesteps=(100, 200), overrides=TINY_OVERRIDES,
                    env_id="LaneChangeSituations-v0")  # fmt: skip
    return RunSpec("runner_vector_tiny", method, PAPER_THETA, 3, budget, METHODS[method])


def test_the_fast_set_builds_the_vector_env_with_fused_adam_seeded_per_sub_env() -> None:
    model, env_kwargs, _ = build_model(replace(fast_spec("adherence_dqn"), theta=0.3))
    venv = model.get_env()
    assert venv.num_envs == 8 and isinstance(venv.unwrapped, LaneChangeSB3VecEnv)
    # The situations scenario (its observation has the situation fields) at the spec's theta.
    assert venv.observation_space == gym.make("LaneChangeSituations-v0", **env_kwargs).observation_space
    assert venv.observation_space != gym.make("LaneChange-v0").observation_space
    assert venv.unwrapped.vector_env.config.theta == 0.3
    assert venv.unwrapped._seeds == [3 + i for i in range(8)]
    assert model.gradient_steps == -1 and model.policy.optimizer.defaults["fused"] is True


@pytest.mark.parametrize("method", ["adherence_dqn", "regular_dqn"])
def test_a_tiny_run_of_the_fast_set_trains_one_step_per_transition_and_evaluates(method: str) -> None:
    result = run(fast_spec(method))
    assert result["n_envs"] == 8
    # SB3 trains after each vector step that ends past learning_starts (50): steps 7..25, 8 gradient steps each.
    assert result["n_updates"] == 19 * 8
    # The first point is taken after the vector step that reaches it (13 x 8 = 104), filed under 100.
    assert [(point["timesteps"], point.get("trained_timesteps")) for point in result["curve"]] == [(100, 104),
                                                                                                   (200, None)]
    assert len(result["test"]) == 2 and all(-1e4 < episode["return"] < 1e4 for episode in result["test"])


def test_normalize_trains_on_rewards_scaled_by_the_return_and_is_scored_on_raw_returns() -> None:
    import numpy as np
    from stable_baselines3.common.vec_env import VecNormalize

    fast = fast_spec("adherence_dqn")
    spec = replace(fast, budget=replace(fast.budget, zoo_set="situations_norm"))
    model, _, _ = build_model(spec)
    venv = model.get_env()
    assert isinstance(venv, VecNormalize) and venv.norm_reward and not venv.norm_obs and venv.gamma == model.gamma
    # A budget's gamma (the file's is 0.95) discounts the normalizing return too, as rl-zoo's hyperparameters do.
    overridden = replace(spec, budget=replace(spec.budget, overrides=(*spec.budget.overrides, ("gamma", 0.99))))
    assert build_model(overridden)[0].get_env().gamma == 0.99
    model.learn(200)
    np.random.seed(0)
    normalized = model.replay_buffer.sample(64, env=model._vec_normalize_env).rewards.numpy()
    np.random.seed(0)
    raw = model.replay_buffer.sample(64).rewards.numpy()  # the buffer keeps the env's own rewards
    np.testing.assert_allclose(normalized, venv.normalize_reward(raw), rtol=1e-6)
    assert np.abs(normalized).max() < np.abs(raw).max()
    result = run(spec)  # the test episodes' returns are raw: those of the driver's own scale
    assert all(-1e4 < episode["return"] < 1e4 for episode in result["test"])


def test_normalize_is_read_as_rl_zoo_reads_it_and_nonsense_is_refused(tmp_path: Path) -> None:
    from benchmarks.runner.envs import normalized_training_env
    from sb3_adherence.zoo_config import read_zoo_normalize

    path = tmp_path / "adherence_dqn.yml"
    for written, expected in [(None, None), (True, {"gamma": 0.9}), (False, None),
                              ("dict(norm_obs=False, norm_reward=True)", {"norm_obs": False, "norm_reward": True,
                                                                          "gamma": 0.9})]:  # fmt: skip
        entry = {"n_timesteps": 100, "policy": "MlpPolicy", "gamma": 0.9}
        if written is not None:
            entry["normalize"] = written
        path.write_text(json.dumps({"LaneChange-v0": entry}))
        assert read_zoo_normalize(str(path), "LaneChange-v0") == expected
    bad = {"n_timesteps": 100, "policy": "MlpPolicy", "normalize": "dict(x=1)"}
    path.write_text(json.dumps({"LaneChange-v0": bad}))
    with pytest.raises(ZooConfigError, match="normalize is {'x': 1}: write true, false or a dict of VecNormalize's"):
        read_zoo_normalize(str(path), "LaneChange-v0")
    with pytest.raises(ValueError, match="only rewards can be normalized"):
        normalized_training_env(gym.make("LaneChange-v0"), {"norm_reward": True})


def test_keep_best_ends_with_the_weights_of_the_best_curve_point() -> None:
    import numpy as np

    from benchmarks.runner.envs import make_env
    from benchmarks.runner.models import greedy_episodes, learn_with_curve

    fast = fast_spec("adherence_dqn")
    budget = replace(fast.budget, n_timesteps=600, n_validation_episodes=3, keep_best=True,
                     curve_timesteps=(200, 400, 600), overrides=(*TINY_OVERRIDES, ("learning_rate", 1e-2)))
    spec = replace(fast, budget=budget)
    assert inputs_fingerprint(spec) != inputs_fingerprint(replace(spec, budget=replace(budget, keep_best=False)))
    model, env_kwargs, n_timesteps = build_model(spec)
    env = make_env(spec.theta, env_kwargs, budget.env_id)
    curve, _, _ = learn_with_curve(model, n_timesteps, budget.curve(n_timesteps), env, budget.validation_seeds,
                                   keep_best=True)  # fmt: skip
    means = [np.mean([episode["return"] for episode in point["episodes"]]) for point in curve]
    (kept,) = [index for index, point in enumerate(curve) if point.get("kept")]
    assert kept == int(np.argmax(means)) and kept < len(curve) - 1  # the fixture's best point is not the last
    assert greedy_episodes(model, env, budget.validation_seeds) == curve[kept]["episodes"]


def test_the_long_data_preset_takes_long_norm_best_s_gradient_steps_on_four_times_the_transitions() -> None:
    budget, reference = selection.BUDGETS["long_data"], selection.BUDGETS["long_norm_best"]
    (spec, *_) = (spec for spec in selection.all_specs("long_data", budget, (700,), ["situations"])
                  if spec.definition.algo)  # fmt: skip
    model, _, n_timesteps = build_model(spec)
    assert n_timesteps == 4 * reference.n_timesteps and budget.keep_best and budget.zoo_set == reference.zoo_set
    # Two gradient steps per vector step of 8 transitions (a quarter per transition, long_norm_best's one).
    assert model.n_envs == 8 and model.train_freq.frequency == 1 and model.gradient_steps == 2
    assert model.replay_buffer.buffer_size * model.n_envs == 200_000  # SB3 splits the buffer over the envs
    assert len(budget.curve(n_timesteps)) == len(reference.curve(reference.n_timesteps)) == 10


def test_the_long_data_horizon_preset_is_long_data_with_gamma_0_99() -> None:
    budget, reference = selection.BUDGETS["long_data_horizon"], selection.BUDGETS["long_data"]
    assert replace(budget, overrides=reference.overrides) == reference
    assert dict(budget.overrides) == {**dict(reference.overrides), "gamma": 0.99}
    (spec, *_) = (spec for spec in selection.all_specs("long_data_horizon", budget, (700,), ["situations"])
                  if spec.definition.algo)  # fmt: skip
    model, _, _ = build_model(spec)
    assert model.gamma == 0.99 and model.gradient_steps == 2
