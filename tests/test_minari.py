"""Recorded drives as Minari datasets: the round trip is exact field by field, and the env comes back."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from sb3_adherence import OfflineDataset, OfflineDatasetError, record_driver_drives

minari = pytest.importorskip("minari")


@pytest.fixture(autouse=True)
def minari_datasets(tmp_path, monkeypatch):
    """Every dataset of these tests under a tmp folder, never the user's ~/.minari."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture(scope="module")
def recording_env() -> gym.Env:
    return gym.make("LaneChange-v0", theta=0.0)


@pytest.fixture(scope="module")
def drives(recording_env) -> OfflineDataset:
    return record_driver_drives(recording_env, n_episodes=3, seed=11)


def write(drives: OfflineDataset, env, dataset_id: str = "lane-change/driver-alone-v0"):
    return drives.to_minari(dataset_id, env, author="tests", author_email="none", code_permalink="tests")


def assert_same(expected: OfflineDataset, found: OfflineDataset) -> None:
    for name in OfflineDataset.field_names():
        want, got = getattr(expected, name), getattr(found, name)
        assert got.dtype == want.dtype, name
        assert got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_drives_round_trip_through_minari_exactly_and_the_env_comes_back(drives, recording_env):
    write(drives, recording_env)
    loaded = minari.load_dataset("lane-change/driver-alone-v0")
    assert loaded.total_episodes == drives.n_episodes and loaded.total_steps == len(drives)
    assert_same(drives, OfflineDataset.from_minari(loaded))
    assert_same(drives, OfflineDataset.from_minari("lane-change/driver-alone-v0"))
    episode = loaded[0]
    n_steps = len(episode)
    assert episode.observations.shape[0] == n_steps + 1
    np.testing.assert_array_equal(episode.actions, drives.executed_actions[:n_steps])
    np.testing.assert_array_equal(episode.infos["baseline_action"][:n_steps], drives.baseline_actions[:n_steps])
    env = loaded.recover_environment()
    assert env.spec.id == "LaneChange-v0" and env.spec.kwargs["theta"] == 0.0
    observation, _ = env.reset(seed=11)
    np.testing.assert_array_equal(observation, drives.observations[0])  # the same env: the first drive's start


def test_episode_ids_that_are_not_0_to_n_round_trip(drives, recording_env):
    renumbered = dataclasses.replace(drives, episode_ids=drives.episode_ids * 7 + 5)
    assert_same(renumbered, OfflineDataset.from_minari(write(renumbered, recording_env, "lane-change/renumbered-v0")))


def test_drives_that_are_not_chained_are_refused_naming_the_field(drives, recording_env):
    next_observations = drives.next_observations.copy()
    next_observations[0] += 1.0
    broken = dataclasses.replace(drives, next_observations=next_observations)
    with pytest.raises(OfflineDatasetError, match=r"next_observations differs from the next row's observations.*\[0\]"):
        write(broken, recording_env)


def test_an_env_that_does_not_fit_the_drives_is_refused(drives):
    with pytest.raises(ValueError, match="action space"):
        write(drives, gym.make("CartPole-v1"))


def test_a_minari_dataset_without_the_adherence_infos_is_refused_naming_the_key(drives, recording_env):
    from minari.data_collector import EpisodeBuffer

    n_steps = int((drives.episode_ids == 0).sum())
    buffer = EpisodeBuffer(
        observations=np.concatenate([drives.observations[:n_steps], drives.next_observations[n_steps - 1:n_steps]]),
        actions=drives.executed_actions[:n_steps], rewards=drives.rewards[:n_steps],
        terminations=drives.terminated[:n_steps], truncations=drives.truncated[:n_steps],
    )  # fmt: skip
    plain = minari.create_dataset_from_buffers("lane-change/plain-v0", [buffer], env=recording_env.spec,
                                               author="tests", author_email="none", code_permalink="tests",
                                               algorithm_name="tests", description="no infos")  # fmt: skip
    with pytest.raises(OfflineDatasetError, match=r"Episode 0 of Minari dataset lane-change/plain-v0 has no infos"):
        OfflineDataset.from_minari(plain)
