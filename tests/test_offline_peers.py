"""d3rlpy's offline learners on a Minari dataset of LaneChange-v0 drives, and their kind of benchmark run."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from sb3_adherence import record_driver_drives

pytest.importorskip("d3rlpy")
minari = pytest.importorskip("minari")

from benchmarks.offline_peers import PRESETS, chosen_weights, specs  # noqa: E402
from benchmarks.runner.d3rlpy_peers import D3rlpyPeerSpec, mdp_dataset  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(autouse=True)
def minari_datasets(tmp_path, monkeypatch):
    """Every dataset of these tests under a tmp folder, never the user's ~/.minari."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def test_d3rlpy_gets_every_transition_with_its_own_next_observation():
    env = gym.make("LaneChange-v0", theta=0.0)
    drives = record_driver_drives(env, n_episodes=2, seed=3)
    # The second drive cut by a time limit at its third step: d3rlpy must bootstrap its last step from its own
    # next observation.
    first = int((drives.episode_ids == 0).sum())
    keep = np.arange(len(drives)) < first + 3
    cut = {name: getattr(drives, name)[keep] for name in drives.field_names()}
    cut["terminated"][-1], cut["truncated"][-1] = False, True
    cut = dataclasses.replace(drives, **cut)
    replay = mdp_dataset(cut.to_minari("lane-change/cut-v0", env, author="t", author_email="t", code_permalink="t"))
    assert replay.transition_count == len(cut)
    episodes = replay.episodes
    assert [episode.terminated for episode in episodes] == [True, False]
    np.testing.assert_array_equal(episodes[1].observations[-1], cut.next_observations[-1])
    np.testing.assert_array_equal(episodes[0].observations, cut.observations[:first])
    np.testing.assert_array_equal(episodes[0].actions[:, 0], cut.executed_actions[:first])


@pytest.mark.parametrize("method", ["d3rlpy_discrete_cql", "d3rlpy_dqn", "d3rlpy_discrete_bc"])
def test_each_d3rlpy_learner_trains_on_the_minari_drives_and_meets_each_driver(method):
    preset = PRESETS["tiny"]
    spec = next(run for run in specs(preset, "tests", preset.thetas) if run.method == method and run.seed == 0)
    assert isinstance(spec, D3rlpyPeerSpec)
    spec = dataclasses.replace(spec, gradient_steps=20)
    result = spec.execute()
    assert [stage["spec"]["theta"] for stage in result["stages"]] == list(preset.thetas)
    assert result["n_transitions"] > 0 and result["driver_value"] < 0
    for stage in result["stages"]:
        assert len(stage["test"]) == preset.budget.n_test_episodes
        assert all(np.isfinite(episode["return"]) for episode in stage["test"])
        assert 0.0 <= stage["test"][0]["unsupported_recommendations"] <= 1.0
        assert np.isfinite(stage["q_max"]) == (method != "d3rlpy_discrete_bc")


def test_the_weight_is_chosen_on_validation_returns_per_learner():
    import pandas as pd

    rows = [{"method": method, "theta": 0.5, "split": split, "seed": seed, "conservative_weight": weight,
             "return": (value if split == "validation" else -value)}
            for method, weights in (("adherence_dqn_offline", {0.0: -30.0, 0.1: -20.0}), ("d3rlpy_dqn", {0.0: -25.0}))
            for weight, value in weights.items() for split in ("validation", "test") for seed in range(3)]  # fmt: skip
    assert chosen_weights(pd.DataFrame(rows), 0.5) == {"adherence_dqn_offline": 0.1, "d3rlpy_dqn": 0.0}
