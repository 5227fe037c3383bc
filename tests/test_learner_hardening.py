"""Bad input to the learner gets a clear error naming what is wrong and what to do (issue 20)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from mdps import shortcut_env
from stable_baselines3 import DQN

from benchmarks.variants import AdherenceDQNVariant, algorithm_class
from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN, HumanComplianceWrapper
from sb3_adherence.tabular import FiniteMDPEnv
from sb3_adherence.zoo_config import ZooConfigError, read_zoo_hyperparameters

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"learning_starts": 20, "policy_kwargs": {"net_arch": [8]}, "buffer_size": 500, "seed": 0}


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    """A contextual and a constant model of the shortcut env, trained a little and saved."""
    directory = tmp_path_factory.mktemp("models")
    ContextualAdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL).learn(40).save(directory / "contextual")
    AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL).learn(40).save(directory / "constant")
    return directory / "contextual.zip", directory / "constant.zip"


def test_loading_a_contextual_model_as_a_constant_one_names_the_class_to_load_it_with(saved_models):
    contextual, _ = saved_models
    with pytest.raises(ValueError, match=r"compliance_net.*ContextualAdherenceDQN\.load"):
        AdherenceDQN.load(contextual)
    with pytest.raises(ValueError, match=r"ContextualAdherenceDQN\.load"):
        AdherenceDQN.load(contextual, custom_objects={"learning_rate": 1e-3})
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL)
    with pytest.raises(ValueError, match=r"ContextualAdherenceDQN\.load"):
        model.set_parameters(str(contextual), exact_match=False)


def test_loading_a_constant_model_as_a_contextual_one_names_the_class_or_starts_from_its_q_network(saved_models):
    contextual_path, constant_path = saved_models
    with pytest.raises(ValueError, match=r"no compliance_net.*AdherenceDQN\.load"):
        ContextualAdherenceDQN.load(constant_path)
    model = ContextualAdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL)
    model.set_parameters(str(constant_path), exact_match=False)
    constant = AdherenceDQN.load(constant_path)
    observations = np.eye(3, dtype=np.float32)
    np.testing.assert_array_equal(model.policy.predict(observations, deterministic=True)[0],
                                  constant.policy.predict(observations, deterministic=True)[0])  # fmt: skip
    assert type(ContextualAdherenceDQN.load(contextual_path)) is ContextualAdherenceDQN


def cartpole_env() -> HumanComplianceWrapper:
    return HumanComplianceWrapper(gym.make("CartPole-v1"), lambda observation: np.array([0.5, 0.5]), 0.5)


def two_action_env() -> HumanComplianceWrapper:
    """The shortcut env's observations (3 one-hot states) with 2 actions."""
    env = FiniteMDPEnv(np.full((3, 2, 3), 0.3), np.zeros((3, 2)))
    return HumanComplianceWrapper(env, lambda observation: np.array([0.5, 0.5]), 0.5)


@pytest.mark.parametrize(
    ("make_other", "message"),
    [(cartpole_env, "observation_space"), (two_action_env, "action_space")],
)
def test_a_replay_buffer_of_another_env_is_refused_at_load_and_the_models_own_is_kept(tmp_path, make_other, message):
    other = AdherenceDQN("MlpPolicy", make_other(), **SMALL).learn(30)
    other.save_replay_buffer(tmp_path / "buffer")
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL).learn(30)
    own = model.replay_buffer
    with pytest.raises(ValueError, match=f"has the {message}.*not loaded"):
        model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert model.replay_buffer is own
    model.learn(10, reset_num_timesteps=False)  # and it trains on with its own


def test_a_replay_buffer_of_sb3s_dqn_is_refused_at_load(tmp_path):
    dqn = DQN("MlpPolicy", shortcut_env(0.5), learning_starts=20, buffer_size=500).learn(30)
    dqn.save_replay_buffer(tmp_path / "buffer")
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL)
    with pytest.raises(ValueError, match="is a ReplayBuffer, without the executed and baseline actions"):
        model.load_replay_buffer(tmp_path / "buffer.pkl")


@pytest.mark.parametrize("value", ["no", "False", 0, 1, None])
def test_bool_options_take_bools_only(value):
    with pytest.raises(TypeError, match="double_q must be True or False"):
        AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), double_q=value, **SMALL)
    with pytest.raises(TypeError, match="optimize_memory_usage must be True or False"):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), optimize_memory_usage=value, **SMALL)


def test_numpy_bools_are_bools():
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), double_q=np.bool_(True), **SMALL)
    assert model.double_q is True
    AdherenceDQN("MlpPolicy", shortcut_env(0.5), optimize_memory_usage=np.bool_(False), **SMALL)


def test_a_bool_option_given_as_a_string_in_a_zoo_file_is_an_error(tmp_path):
    path = tmp_path / "adherence_dqn.yml"
    path.write_text('LaneChange-v0:\n  n_timesteps: 100\n  double_q: "no"\n  learning_starts: 20\n')
    with pytest.raises(ZooConfigError, match="double_q is 'no': write true or false"):
        read_zoo_hyperparameters(str(path), "LaneChange-v0", AdherenceDQNVariant)
    with pytest.raises(TypeError, match="double_q must be True or False, got 'no'"):
        algorithm_class("dqn", {"double_q": "no"})


def test_an_unknown_compliance_net_key_is_an_error_naming_it():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['bogus'\].*net_arch"):
        ContextualAdherenceDQN("MlpPolicy", shortcut_env(0.5), compliance_net_kwargs={"bogus": 1}, **SMALL)


@pytest.mark.parametrize("net_arch", ["abc", 16, [16.5], [0], [True]])
def test_a_bad_net_arch_is_an_error_naming_it(net_arch):
    with pytest.raises(ValueError, match=r"policy_kwargs\['net_arch'\] must be a list of hidden layer sizes"):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), policy_kwargs={"net_arch": net_arch})
    with pytest.raises(ValueError, match="net_arch must be a list of hidden layer sizes"):
        ContextualAdherenceDQN("MlpPolicy", shortcut_env(0.5), compliance_net_kwargs={"net_arch": net_arch})


class DictObservations(gym.ObservationWrapper):
    """The shortcut env's one-hot state under two keys."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = spaces.Box(0.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Dict({"img": box, "state": box})

    def observation(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return {"img": observation, "state": observation}


@pytest.mark.parametrize("algorithm", [AdherenceDQN, ContextualAdherenceDQN])
def test_predicting_compliance_from_a_dict_without_a_key_names_the_missing_key(algorithm):
    model = algorithm("MultiInputPolicy", DictObservations(shortcut_env(0.5)), **SMALL)
    observations = {"img": np.eye(3, dtype=np.float32), "state": np.eye(3, dtype=np.float32)}
    assert model.predict_compliance(observations).shape == (3, 3)
    del observations["img"]
    with pytest.raises(KeyError, match=r"lack the key\(s\) \['img'\]"):
        model.predict_compliance(observations)
    if algorithm is ContextualAdherenceDQN:
        with pytest.raises(KeyError, match=r"\['img'\]"):
            model.predict_baseline(observations)
