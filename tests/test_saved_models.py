"""A trained run keeps its model next to its cached result: SB3's zip, which plays the run's test episodes again."""

import hashlib
import json
import os
from dataclasses import replace

import pandas as pd
import pytest
from stable_baselines3 import DQN

from benchmarks.runner.cache import cache_path, model_path, store
from benchmarks.runner.models import run
from benchmarks.runner.saved_models import load_trained_model, rescored_episodes
from benchmarks.runner.specs import METHODS, PAPER_THETA, TINY_BUDGET, TINY_OVERRIDES, Budget, RunSpec, make_specs
from benchmarks.structural_edge.stages import TransferSpec
from sb3_adherence import AdherenceDQN

PROVENANCE = {"commit": "abc1234", "command": "pytest", "machine": "test", "date": "today"}


def fast_spec(method: str) -> RunSpec:
    """A tiny run of the fast set: 8 envs of the situations scenario, the test episodes on a fresh env."""
    budget = Budget("situations_fast", 200, 2, 3, curve_timesteps=(100, 200), overrides=TINY_OVERRIDES,
                    env_id="LaneChangeSituations-v0")  # fmt: skip
    return RunSpec("saved_models_tiny", method, PAPER_THETA, 3, budget, METHODS[method])


@pytest.mark.parametrize(
    ("spec", "algorithm"),
    [
        (fast_spec("adherence_dqn"), AdherenceDQN),
        (fast_spec("regular_dqn"), DQN),
        (make_specs("saved_models_tiny", TINY_BUDGET, "adherence_dqn", [PAPER_THETA], [0])[0], AdherenceDQN),
    ],
    ids=["adherence_dqn, 8 envs", "regular_dqn, 8 envs", "adherence_dqn, one env"],
)
def test_the_saved_model_plays_the_run_s_test_episodes_again(tmp_path, spec, algorithm):
    result = run(spec)
    cached = store(spec, result, str(tmp_path), PROVENANCE)
    assert "model_zip" not in cached
    with open(cache_path(spec, str(tmp_path))) as file:
        assert "model_zip" not in json.load(file)
    assert not [name for name in os.listdir(os.path.dirname(model_path(spec, str(tmp_path)))) if name.endswith(".tmp")]

    model = load_trained_model(spec, str(tmp_path))
    assert type(model) is algorithm and model.num_timesteps == result["n_timesteps"]
    if algorithm is AdherenceDQN:
        assert model.theta_hat == result["theta_hat"]
    assert_same_episodes(rescored_episodes(spec, str(tmp_path), spec.budget.test_seeds), result["test"])
    # More episodes than the run played: the first ones are the run's.
    more = rescored_episodes(spec, str(tmp_path), range(spec.budget.test_seeds[0], spec.budget.test_seeds[0] + 5))
    assert len(more) == 5
    assert_same_episodes(more[: len(result["test"])], result["test"])


def assert_same_episodes(episodes, expected):
    """Equal to the bit, a crashed episode's NaN travel time equal to NaN."""
    pd.testing.assert_frame_equal(pd.DataFrame(episodes), pd.DataFrame(expected), check_exact=True)


def test_a_model_is_found_only_beside_its_own_result(tmp_path):
    spec = fast_spec("adherence_dqn")
    with pytest.raises(FileNotFoundError, match="No result of adherence_dqn.* with its current inputs"):
        load_trained_model(spec, str(tmp_path))
    result = run(spec)
    without_model = {key: value for key, value in result.items() if key != "model_zip"}
    store(spec, without_model, str(tmp_path), PROVENANCE)
    with pytest.raises(FileNotFoundError, match="keeps no model .made before runs saved theirs.: delete it and run"):
        load_trained_model(spec, str(tmp_path))
    cached = store(spec, result, str(tmp_path), PROVENANCE)
    assert cached["model_sha256"] == hashlib.sha256(result["model_zip"]).hexdigest()
    other_inputs = replace(spec, budget=replace(spec.budget, n_timesteps=300))  # its result would be redone
    with pytest.raises(FileNotFoundError, match="with its current inputs"):
        load_trained_model(other_inputs, str(tmp_path))
    assert isinstance(load_trained_model(spec, str(tmp_path)), AdherenceDQN)

    # Another run's model beside the result (a result restored from git, a copied folder) is refused.
    other = run(replace(spec, seed=4))
    with open(model_path(spec, str(tmp_path)), "wb") as file:
        file.write(other["model_zip"])
    with pytest.raises(ValueError, match="is not the model of .*seed3.json .another sha256.: restore it"):
        load_trained_model(spec, str(tmp_path))
    os.remove(model_path(spec, str(tmp_path)))
    with pytest.raises(FileNotFoundError, match="seed3.zip is missing: restore it"):
        load_trained_model(spec, str(tmp_path))

    # A result stored again without a model leaves no older model beside it.
    store(spec, result, str(tmp_path), PROVENANCE)
    store(spec, without_model, str(tmp_path), PROVENANCE)
    assert not os.path.exists(model_path(spec, str(tmp_path)))


def test_a_method_without_training_or_a_run_with_its_own_stages_has_no_model():
    (spec,) = make_specs("saved_models_tiny", TINY_BUDGET, "constant_left", [PAPER_THETA], [0])
    with pytest.raises(ValueError, match="seed0: constant_left is a method without training, so it has no model"):
        load_trained_model(spec, "unused")
    transfer = TransferSpec("saved_models_tiny", "adherence_dqn", PAPER_THETA, 0, TINY_BUDGET,
                            METHODS["adherence_dqn"], new_thetas=(0.2,))  # fmt: skip
    with pytest.raises(ValueError, match="is a TransferSpec, whose runs keep no model"):
        load_trained_model(transfer, "unused")


def test_a_human_that_changes_during_training_is_not_played_again_on_a_fresh_env(tmp_path):
    (spec,) = make_specs("saved_models_tiny", TINY_BUDGET, "adherence_dqn", [PAPER_THETA], [0],
                         env_config=(("compliance", "drift"),))  # fmt: skip
    with pytest.raises(ValueError, match="compliance 'drift': its test episodes met that human where training left"):
        rescored_episodes(spec, str(tmp_path), spec.budget.test_seeds)
