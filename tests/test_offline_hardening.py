"""Bad input to offline learning gets a clear error before anything changes (issue 20): the arguments of
learn_offline, the numbers and files of OfflineDataset, the recorder's human; with property-based checks."""

import math
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mdps import shortcut_env

from sb3_adherence import AdherenceDQN, OfflineDataset, OfflineDatasetError, learn_offline, record_driver_drives

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FAST = settings(max_examples=40, deadline=None)


@pytest.fixture(scope="module")
def drives() -> OfflineDataset:
    return record_driver_drives(shortcut_env(0.0), n_episodes=20, seed=0)


def fresh_model(drives: OfflineDataset) -> AdherenceDQN:
    return AdherenceDQN("MlpPolicy", shortcut_env(0.5), buffer_size=len(drives) + 10, batch_size=8,
                        policy_kwargs={"net_arch": [8]}, seed=0)  # fmt: skip


def assert_untouched(model: AdherenceDQN) -> None:
    assert model.replay_buffer.size() == 0 and model.replay_buffer.pos == 0 and model._n_updates == 0


def with_field(drives: OfflineDataset, name: str, value: np.ndarray) -> dict:
    return {**{field: getattr(drives, field) for field in OfflineDataset.field_names()}, name: value}


@pytest.mark.parametrize(
    ("kwargs", "exception", "message"),
    [
        ({"gradient_steps": math.nan}, TypeError, "gradient_steps must be a positive integer"),
        ({"gradient_steps": 2.5}, TypeError, "gradient_steps must be a positive integer"),
        ({"gradient_steps": "5"}, TypeError, "gradient_steps must be a positive integer"),
        ({"gradient_steps": True}, TypeError, "gradient_steps must be a positive integer"),
        ({"gradient_steps": 0}, ValueError, "gradient_steps must be at least 1"),
        ({"batch_size": 0}, ValueError, "batch_size must be at least 1"),
        ({"batch_size": -4}, ValueError, "batch_size must be at least 1"),
        ({"conservative_weight": math.nan}, ValueError, "conservative_weight must be finite and >= 0"),
        ({"conservative_weight": math.inf}, ValueError, "conservative_weight must be finite and >= 0"),
        ({"conservative_weight": -0.1}, ValueError, "conservative_weight must be finite and >= 0"),
        ({"conservative_weight": "0.1"}, TypeError, "conservative_weight must be a number"),
        ({"log_interval": math.nan}, TypeError, "log_interval must be a positive integer"),
        ({"log_interval": 0}, ValueError, "log_interval must be at least 1"),
        ({"add_dataset": "no"}, TypeError, "add_dataset must be True or False"),
        ({"theta": math.nan}, ValueError, r"theta must be in \[0, 1\]"),
    ],
)
def test_a_bad_learn_offline_argument_is_an_error_naming_it_before_the_buffer_changes(drives, kwargs, exception,
                                                                                      message):  # fmt: skip
    model = fresh_model(drives)
    arguments = {"gradient_steps": 2, "theta": 0.5, **kwargs}
    with pytest.raises(exception, match=message):
        learn_offline(model, drives, **arguments)
    assert_untouched(model)


@pytest.mark.parametrize("dataset", [{"rewards": [0.0]}, "drives.npz"])
def test_a_dataset_that_is_not_an_offline_dataset_says_how_to_make_one(drives, dataset):
    model = fresh_model(drives)
    with pytest.raises(TypeError, match=r"dataset must be an OfflineDataset.*OfflineDataset\.load"):
        learn_offline(model, dataset, 2, theta=0.5)
    assert_untouched(model)


@pytest.mark.parametrize(("value", "message"), [(5.0, "outside the model's observation space"),
                                                (1e39, "not finite as float32")])  # fmt: skip
def test_observations_the_model_cannot_store_are_refused_before_the_buffer_changes(drives, value, message):
    observations = drives.observations.astype(np.float64)
    observations[3, 1] = value
    dataset = OfflineDataset(**with_field(drives, "observations", observations))
    model = fresh_model(drives)
    with pytest.raises(ValueError, match=rf"observations.*{message}.*rows \[3\]"):
        learn_offline(model, dataset, 2, theta=0.5)
    assert_untouched(model)


@pytest.mark.parametrize("name", ["rewards", "baseline_probs"])
def test_numbers_are_checked_in_the_float32_they_are_stored_in(drives, name):
    values = getattr(drives, name).astype(np.float64)
    values[2] = 1e39
    with pytest.raises(OfflineDatasetError, match=rf"{name} has non-finite values .* at rows \[2\]"):
        OfflineDataset(**with_field(drives, name, values))


def test_the_float32_fields_are_stored_as_float32(drives):
    dataset = OfflineDataset(**with_field(drives, "rewards", drives.rewards.astype(np.float64)))
    assert dataset.rewards.dtype == np.float32


def test_files_that_are_not_datasets_are_offline_dataset_errors_naming_the_file(drives, tmp_path):
    np.save(tmp_path / "array.npy", drives.rewards)
    with pytest.raises(OfflineDatasetError, match=r"array\.npy holds one array"):
        OfflineDataset.load(tmp_path / "array.npy")
    (tmp_path / "notes.txt").write_text("not numbers\n")
    with pytest.raises(OfflineDatasetError, match=r"notes\.txt is not a readable \.npz file"):
        OfflineDataset.load(tmp_path / "notes.txt")
    drives.save(tmp_path / "whole.npz")
    (tmp_path / "cut.npz").write_bytes((tmp_path / "whole.npz").read_bytes()[:300])
    with pytest.raises(OfflineDatasetError, match=r"cut\.npz is not a readable \.npz file"):
        OfflineDataset.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "objects.npz", **with_field(drives, "rewards", np.array([None] * len(drives))))
    with pytest.raises(OfflineDatasetError, match=r"objects\.npz is not a readable \.npz file"):
        OfflineDataset.load(tmp_path / "objects.npz")


def test_load_finds_the_file_save_wrote_and_names_a_missing_one(drives, tmp_path):
    drives.save(tmp_path / "drives")  # numpy writes drives.npz
    assert len(OfflineDataset.load(tmp_path / "drives")) == len(drives)
    assert len(OfflineDataset.load(str(tmp_path / "drives"))) == len(drives)
    with pytest.raises(FileNotFoundError, match=r"missing\.npz"):
        OfflineDataset.load(tmp_path / "missing")


@pytest.mark.parametrize(("n_episodes", "exception"), [(2.5, TypeError), ("2", TypeError), (0, ValueError)])
def test_the_recorders_episode_count_is_a_positive_integer(n_episodes, exception):
    with pytest.raises(exception, match="n_episodes must"):
        record_driver_drives(shortcut_env(0.0), n_episodes=n_episodes)


def test_a_trust_human_at_theta_0_is_refused_with_the_reason():
    """theta=0 is clamped to TrustCompliance's floor (0.05), so such a human follows some recommendations."""
    env = gym.make("LaneChange-v0", config={"compliance": "trust"}, theta=0.0)
    with pytest.raises(ValueError, match=r"compliance probability there: 0\.05\).*floor.*compliance='constant'"):
        record_driver_drives(env, n_episodes=3, seed=0)


# --- property-based ------------------------------------------------------------------------------------------------


@st.composite
def valid_datasets(draw) -> OfflineDataset:
    """A dataset any recorder could have written: 1-4 episodes, 1-4 actions, float32 or float64 observations."""
    n_actions = draw(st.integers(1, 4))
    lengths = draw(st.lists(st.integers(1, 4), min_size=1, max_size=4))
    n_rows, obs_dim = sum(lengths), draw(st.integers(1, 3))
    obs_dtype = draw(st.sampled_from([np.float32, np.float64]))
    finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)

    def column(elements, shape, dtype):
        return np.array(draw(st.lists(elements, min_size=int(np.prod(shape)), max_size=int(np.prod(shape)))),
                        dtype=dtype).reshape(shape)  # fmt: skip

    def distributions(actions):
        weights = column(st.floats(0.0, 1.0, width=32), (n_rows, n_actions), np.float64)
        weights[np.arange(n_rows), actions] += 1.0  # the recorded action has a positive probability
        return (weights / weights.sum(axis=1, keepdims=True)).astype(np.float32)

    baseline = column(st.integers(0, n_actions - 1), (n_rows,), np.int64)
    next_baseline = column(st.integers(0, n_actions - 1), (n_rows,), np.int64)
    ends = np.cumsum(lengths) - 1
    endings = np.array(draw(st.lists(st.sampled_from(["terminated", "truncated", "open"]), min_size=len(lengths),
                                     max_size=len(lengths))))  # fmt: skip
    terminated, truncated = np.zeros(n_rows, bool), np.zeros(n_rows, bool)
    terminated[ends[endings == "terminated"]] = True
    truncated[ends[endings == "truncated"]] = True
    return OfflineDataset(
        observations=column(finite, (n_rows, obs_dim), obs_dtype),
        executed_actions=baseline.copy(),
        rewards=column(finite, (n_rows,), np.float32),
        next_observations=column(finite, (n_rows, obs_dim), obs_dtype),
        terminated=terminated,
        truncated=truncated,
        baseline_actions=baseline,
        baseline_probs=distributions(baseline),
        next_baseline_actions=next_baseline,
        next_baseline_probs=distributions(next_baseline),
        episode_ids=np.repeat(np.arange(len(lengths)), lengths),
    )


@FAST
@given(valid_datasets())
def test_any_valid_dataset_round_trips_through_save_and_load_exactly(dataset):
    with tempfile.TemporaryDirectory() as directory:
        dataset.save(Path(directory) / "drives")
        loaded = OfflineDataset.load(Path(directory) / "drives.npz")
    for name in OfflineDataset.field_names():
        original, copy = getattr(dataset, name), getattr(loaded, name)
        assert copy.dtype == original.dtype and copy.shape == original.shape, name
        np.testing.assert_array_equal(copy, original, err_msg=name)


def first_row(value):
    def change(array):
        array = array.copy()
        array[0] = value
        return array

    return change


#: field -> changes that make it invalid
CORRUPTIONS = {
    "rewards": [first_row(np.nan), first_row(np.inf), lambda a: first_row(1e39)(a.astype(np.float64)), lambda a: a[:-1],
                lambda a: a.astype(str)],
    "observations": [first_row(np.nan), lambda a: a[:, None][:-1], lambda a: a.astype(complex)],
    "executed_actions": [first_row(-1), lambda a: a + 4, lambda a: a.astype(np.float32)],
    "baseline_probs": [first_row(np.nan), lambda a: a * 2.0, lambda a: -a],
    "next_baseline_actions": [first_row(7), lambda a: a.astype(bool)],
    "terminated": [lambda a: a.astype(np.int64), lambda a: np.ones_like(a)],
    "truncated": [lambda a: a.astype(np.float32)],
    "episode_ids": [lambda a: a[:, None], lambda a: a.astype(np.float64)],
}


@FAST
@given(valid_datasets(), st.sampled_from([(name, i) for name, changes in CORRUPTIONS.items()
                                          for i in range(len(changes))]))  # fmt: skip
def test_any_corrupted_field_is_an_offline_dataset_error(dataset, corruption):
    name, index = corruption
    changed = CORRUPTIONS[name][index](getattr(dataset, name))
    values = {**{field: getattr(dataset, field) for field in OfflineDataset.field_names()}, name: changed}
    # Every row terminated is valid when every episode is one row long and none is truncated.
    assume(not (name == "terminated" and index == 1 and dataset.n_episodes == len(dataset)
                and not dataset.truncated.any()))  # fmt: skip
    with pytest.raises(OfflineDatasetError):
        OfflineDataset(**values)


@pytest.fixture(scope="module")
def small_drives() -> OfflineDataset:
    return record_driver_drives(shortcut_env(0.0), n_episodes=3, seed=1)


bad_counts = st.one_of(
    st.integers(max_value=0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3),
    st.booleans(),
    st.none(),
    st.just([1]),
)
bad_weights = st.one_of(
    st.floats(max_value=-1e-12, allow_infinity=True),
    st.just(math.nan),
    st.just(math.inf),
    st.text(max_size=3),
    st.booleans(),
    st.none(),
)


@FAST
@given(st.sampled_from(["gradient_steps", "batch_size", "log_interval"]), bad_counts)
def test_any_count_that_is_not_a_positive_integer_is_refused_before_the_buffer_changes(small_drives, name, value):
    assume(not (name == "batch_size" and value is None))  # None is the model's batch_size
    model = fresh_model(small_drives)
    arguments = {"gradient_steps": 1, "theta": 0.5, name: value}
    with pytest.raises((TypeError, ValueError), match=name):
        learn_offline(model, small_drives, **arguments)
    assert_untouched(model)


@FAST
@given(bad_weights)
def test_any_conservative_weight_that_is_not_finite_and_non_negative_is_refused(small_drives, value):
    model = fresh_model(small_drives)
    with pytest.raises((TypeError, ValueError), match="conservative_weight"):
        learn_offline(model, small_drives, 1, theta=0.5, conservative_weight=value)
    assert_untouched(model)


def test_valid_arguments_still_train(small_drives):
    model = fresh_model(small_drives)
    learn_offline(model, small_drives, np.int64(2), theta=0.5, conservative_weight=np.float32(0.1),
                  batch_size=np.int32(4), log_interval=1, add_dataset=np.bool_(True))  # fmt: skip
    assert model._n_updates == 2 and model.replay_buffer.size() == len(small_drives)
    assert all(np.isfinite(p.detach().numpy()).all() for p in model.q_net.parameters())

