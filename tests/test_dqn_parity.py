"""DQN's generic behaviours, run on SB3's DQN and on AdherenceDQN (each env given a simulated human).

Written from what SB3 documents for DQN (save/load, set_env, parameters, predict, policies, Dict observations,
callbacks, seeding, learning_starts, replay buffers), so that AdherenceDQN is checked as a drop-in: every test
runs on both algorithms, with the same assertions.
"""

from contextlib import nullcontext

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv, SimpleMultiObsEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_adherence import AdherenceDQN, AdherenceReplayBuffer, HumanComplianceWrapper
from sb3_adherence.adherence_dqn.buffers import AdherenceDictReplayBuffer

ALGORITHMS = [DQN, AdherenceDQN]
SMALL = {"learning_starts": 50, "buffer_size": 1000, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
THETA = 0.7

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def human(env: gym.Env) -> HumanComplianceWrapper:
    """The simulated human of the issue: uniform baseline, theta 0.7."""
    n_actions = env.action_space.n
    return HumanComplianceWrapper(env, lambda observation: np.full(n_actions, 1 / n_actions), THETA)


def env_for(algorithm: type, make_env) -> gym.Env:
    """The env as each algorithm gets it: DQN the plain env, AdherenceDQN the env with a human in the loop."""
    return human(make_env()) if algorithm is AdherenceDQN else make_env()


def cartpole():
    return gym.make("CartPole-v1")


def vec_env_for(algorithm: type, make_env, n_envs: int):
    wrapper = human if algorithm is AdherenceDQN else None
    return make_vec_env(make_env, n_envs=n_envs, seed=0, wrapper_class=wrapper)


def parameters_equal(first, second) -> bool:
    return all(th.equal(a, b) for a, b in zip(first.parameters(), second.parameters(), strict=True))


@pytest.fixture(params=ALGORITHMS, ids=lambda algorithm: algorithm.__name__)
def algorithm(request):
    return request.param


def test_save_load_without_and_with_env(algorithm, tmp_path):
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **SMALL).learn(120)
    observations = np.stack([cartpole().reset(seed=seed)[0] for seed in range(20)])
    actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "model")

    without_env = algorithm.load(tmp_path / "model")
    assert without_env.get_env() is None
    np.testing.assert_array_equal(without_env.predict(observations, deterministic=True)[0], actions)
    assert parameters_equal(without_env.policy, model.policy)

    with_env = algorithm.load(tmp_path / "model", env=env_for(algorithm, cartpole))
    with_env.learn(60, reset_num_timesteps=False)
    assert with_env.num_timesteps == 180


def test_set_env_and_learn_on_the_new_env(algorithm):
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **SMALL).learn(60)
    new_env = env_for(algorithm, cartpole)
    model.set_env(new_env)
    assert model.get_env().envs[0].unwrapped is new_env.unwrapped
    model.learn(60, reset_num_timesteps=False)
    assert model.num_timesteps == 120
    # As SB3 documents: another number of envs needs load(path, env).
    with pytest.raises(AssertionError, match="number of environments"):
        model.set_env(vec_env_for(algorithm, cartpole, 2))


def test_set_env_refuses_other_spaces(algorithm):
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), **SMALL)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.set_env(env_for(algorithm, lambda: gym.make("Acrobot-v1")))


def test_get_and_set_parameters(algorithm):
    source = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **SMALL).learn(100)
    target = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=1, **SMALL)
    assert not parameters_equal(source.policy, target.policy)
    parameters = source.get_parameters()
    assert set(parameters) == {"policy", "policy.optimizer"}
    target.set_parameters(parameters)
    assert parameters_equal(source.policy, target.policy)
    with pytest.raises(RuntimeError, match="Missing key"):
        target.set_parameters({"policy": {"not_a_layer": th.zeros(1)}}, exact_match=True)


def test_predict_on_vec_envs(algorithm):
    vec_env = vec_env_for(algorithm, cartpole, 3)
    model = algorithm("MlpPolicy", vec_env, seed=0, **SMALL).learn(90)
    observations = vec_env.reset()
    actions, states = model.predict(observations, deterministic=True)
    assert actions.shape == (3,) and states is None
    assert all(vec_env.action_space.contains(int(action)) for action in actions)
    # A single observation gives a single action, as with any SB3 model.
    single, _ = model.predict(observations[0], deterministic=True)
    assert single.shape == () and single == actions[0]
    rewards, _ = evaluate_policy(model, vec_env, n_eval_episodes=3)
    assert rewards > 0


def test_cnn_policy_on_image_observations(algorithm):
    def images():
        return gym.wrappers.TimeLimit(FakeImageEnv(action_dim=3, screen_height=40, screen_width=40), 20)

    model = algorithm("CnnPolicy", env_for(algorithm, images), seed=0, **{**SMALL, "policy_kwargs": None})
    model.learn(80)
    assert model._n_updates > 0
    observation = images().reset(seed=0)[0]
    assert model.predict(observation, deterministic=True)[0] in range(3)


def multi_obs():
    return gym.wrappers.TimeLimit(SimpleMultiObsEnv(random_start=True), 30)


# The 64x64 image of SimpleMultiObsEnv goes through NatureCNN: a small output keeps the tests fast.
DICT_SMALL = {**SMALL, "policy_kwargs": {"net_arch": [16], "features_extractor_kwargs": {"cnn_output_dim": 16}}}


def test_dict_observations_learn_save_load(algorithm, tmp_path):
    """Issue 10, item 2: AdherenceDQN("MultiInputPolicy", dict_env) failed in its buffer."""
    model = algorithm("MultiInputPolicy", vec_env_for(algorithm, multi_obs, 2), seed=0, **DICT_SMALL).learn(120)
    assert isinstance(model.replay_buffer, DictReplayBuffer)
    if algorithm is AdherenceDQN:
        assert isinstance(model.replay_buffer, AdherenceDictReplayBuffer)
        assert model.compliance_estimator.n_steps == 120
    assert model._n_updates > 0
    observation = multi_obs().reset(seed=0)[0]
    action, _ = model.predict(observation, deterministic=True)

    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = algorithm.load(tmp_path / "model", env=vec_env_for(algorithm, multi_obs, 2))
    assert loaded.predict(observation, deterministic=True)[0] == action
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert loaded.replay_buffer.size() == model.replay_buffer.size()
    for key in model.replay_buffer.observations:
        np.testing.assert_array_equal(loaded.replay_buffer.observations[key], model.replay_buffer.observations[key])
    loaded.learn(40, reset_num_timesteps=False)


def test_dict_samples_keep_every_field_of_one_transition_together():
    model = AdherenceDQN("MultiInputPolicy", vec_env_for(AdherenceDQN, multi_obs, 3), seed=0, **DICT_SMALL).learn(150)
    buffer = model.replay_buffer
    samples = buffer.sample(64)
    # Find each sampled observation in the buffer and check that its adherence fields come from the same slot.
    flat_vec = buffer.observations["vec"][: buffer.pos].reshape(-1, 5)
    flat_executed = buffer.executed_actions[: buffer.pos].reshape(-1)
    flat_actions = buffer.actions[: buffer.pos].reshape(-1)
    fields = (samples.observations["vec"], samples.actions, samples.executed_actions)
    for vec, action, executed in zip(*fields, strict=True):
        slots = np.flatnonzero(np.all(flat_vec == vec.numpy(), axis=1))
        assert any(flat_actions[s] == action.item() and flat_executed[s] == executed.item() for s in slots)


def test_callbacks_eval_callback_and_early_stop(algorithm, tmp_path):
    calls = []

    class StopAt(BaseCallback):
        def _on_step(self):
            calls.append(self.num_timesteps)
            return self.num_timesteps < 150

    evaluation = EvalCallback(
        env_for(algorithm, cartpole), n_eval_episodes=2, eval_freq=50, log_path=str(tmp_path), warn=False
    )
    checkpoints = CheckpointCallback(save_freq=100, save_path=str(tmp_path / "checkpoints"), name_prefix="model")
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **SMALL)
    model.learn(1000, callback=CallbackList([evaluation, checkpoints, StopAt()]))
    assert calls[-1] == 150 == model.num_timesteps  # returning False stops training
    assert len(evaluation.evaluations_results) == 3  # at 50, 100, 150
    assert np.load(tmp_path / "evaluations.npz")["timesteps"].tolist() == [50, 100, 150]
    assert (tmp_path / "checkpoints" / "model_100_steps.zip").exists()
    algorithm.load(tmp_path / "checkpoints" / "model_100_steps.zip")


def test_training_is_deterministic_with_a_seed(algorithm):
    models = [algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=3, **SMALL).learn(200) for _ in range(2)]
    assert parameters_equal(models[0].policy, models[1].policy)
    np.testing.assert_array_equal(models[0].replay_buffer.rewards, models[1].replay_buffer.rewards)
    other = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=4, **SMALL).learn(200)
    assert not parameters_equal(models[0].policy, other.policy)


def test_learning_starts(algorithm):
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **{**SMALL, "learning_starts": 100})
    before = [p.clone() for p in model.policy.parameters()]
    # AdherenceDQN also says so (SB3's DQN is silent).
    with pytest.warns(UserWarning, match="no gradient step") if algorithm is AdherenceDQN else nullcontext():
        model.learn(100)
    assert model._n_updates == 0
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    model.learn(20, reset_num_timesteps=False)
    assert model._n_updates > 0


def test_replay_buffer_save_load(algorithm, tmp_path):
    model = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=0, **SMALL).learn(120)
    model.save_replay_buffer(tmp_path / "buffer")
    fresh = algorithm("MlpPolicy", env_for(algorithm, cartpole), seed=1, **SMALL)
    fresh.load_replay_buffer(tmp_path / "buffer")
    assert type(fresh.replay_buffer) is type(model.replay_buffer)
    assert fresh.replay_buffer.size() == 120
    np.testing.assert_array_equal(fresh.replay_buffer.observations, model.replay_buffer.observations)
    if algorithm is AdherenceDQN:
        np.testing.assert_array_equal(fresh.replay_buffer.executed_actions, model.replay_buffer.executed_actions)
    fresh.learn(60)
    assert fresh.replay_buffer.size() == 180


def test_replay_buffer_extend(algorithm):
    """BaseBuffer.extend adds a batch of vectorized steps (time first), as add() would one by one."""
    vec_env = vec_env_for(algorithm, cartpole, 2)
    model = algorithm("MlpPolicy", vec_env, seed=0, **SMALL)
    steps = {"obs": [], "next_obs": [], "actions": [], "rewards": [], "dones": [], "infos": []}
    observation = vec_env.reset()
    for _ in range(10):
        actions = np.array([vec_env.action_space.sample() for _ in range(2)])
        next_observation, rewards, dones, infos = vec_env.step(actions)
        for key, value in zip(steps, (observation, next_observation, actions, rewards, dones, infos), strict=True):
            steps[key].append(value)
        observation = next_observation
    model.replay_buffer.extend(*(np.array(v) if k != "infos" else v for k, v in steps.items()))
    assert model.replay_buffer.size() == 10
    np.testing.assert_array_equal(model.replay_buffer.rewards[:10], np.array(steps["rewards"]))
    if algorithm is AdherenceDQN:
        assert isinstance(model.replay_buffer, AdherenceReplayBuffer)
        executed = [[info["executed_action"] for info in infos] for infos in steps["infos"]]
        np.testing.assert_array_equal(model.replay_buffer.executed_actions[:10], executed)


def test_env_id_strings_work(algorithm):
    if algorithm is AdherenceDQN:
        gym.register("HumanCartPole-v1", entry_point=lambda: human(cartpole()))
        model = algorithm("MlpPolicy", "HumanCartPole-v1", seed=0, **SMALL)
    else:
        model = algorithm("MlpPolicy", "CartPole-v1", seed=0, **SMALL)
    assert isinstance(model.get_env(), DummyVecEnv)
    model.learn(60)
