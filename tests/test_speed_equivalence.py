"""Speed changes keep the default numerics to the bit (issue 25): short trainings against digests of the old code.

Each case trains (or steps) briefly with a fixed seed and hashes what it ends with: the networks' weights, the
optimizer's state, the compliance estimate and the replay buffer's contents. The reference digests below were
made by the code before the speed work (main at 9492ff0), on this machine kind (x86-64, one torch thread, torch
2.13.0+cpu), with::

    git checkout 9492ff0 -- sb3_adherence envs
    ATEN_CPU_CAPABILITY=avx2 .venv/bin/python tests/test_speed_equivalence.py

(run from the repository root; it prints the ``REFERENCE`` dict); ``situations_fast``, the benchmarks' fast path, by
main at e8a210c, which made its committed runs, in the same way. A change that alters numerics must be an
opt-in option, not the default: this test fails if the default path does anything else than the old code did.

torch picks its vectorized CPU kernels by the CPU's capability, and their last bits differ between them (on an AVX512
machine the contextual case's digest is another one, on the code that made the references too). The references are
those of the AVX2 kernels, so the cases run in one subprocess with ``ATEN_CPU_CAPABILITY=avx2`` (torch reads it at
import), and are skipped, saying why, on a CPU without AVX2.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN, HumanComplianceWrapper
from sb3_adherence.adherence_dqn.offline import learn_offline, record_driver_drives
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env
from sb3_adherence.human.driver import sample_action, sample_actions
from sb3_adherence.tabular import FiniteMDPEnv
from sb3_adherence.zoo_config import read_zoo_hyperparameters

ROOT = Path(__file__).resolve().parent.parent
TUNED_ZOO_FILE = ROOT / "zoo_configs" / "tuned" / "adherence_dqn.yml"
SITUATIONS_FAST_ZOO_FILE = ROOT / "zoo_configs" / "situations_fast" / "adherence_dqn.yml"
N_STATES, N_ACTIONS = 20, 3


def toy_env(seed: int = 0, theta: float | Callable = 0.7) -> HumanComplianceWrapper:
    """A random finite MDP (one-hot observations, episodes of ~30 steps) behind a simulated human."""
    rng = np.random.default_rng(seed)
    transitions = rng.dirichlet(np.ones(N_STATES), size=(N_STATES, N_ACTIONS)) * 0.97
    rewards = rng.normal(size=(N_STATES, N_ACTIONS))
    probs = rng.dirichlet(np.ones(N_ACTIONS), size=N_STATES)
    return HumanComplianceWrapper(
        FiniteMDPEnv(transitions, rewards), lambda observation: probs[int(np.argmax(observation))], theta=theta
    )


def model_digest(model: AdherenceDQN) -> str:
    """sha256 of the weights, the optimizer state, the estimate, the counters and the replay buffer's arrays."""
    digest = hashlib.sha256()
    for module in model._get_torch_save_params()[0]:
        state = _attribute(model, module).state_dict()
        _hash_state(digest, state)
    estimator = model.compliance_estimator
    numbers = (model.theta_hat, estimator.complied_weight, estimator.counted_weight, estimator.n_informative,
               model.num_timesteps, model._n_updates, model.exploration_rate)
    digest.update(repr(numbers).encode())
    buffer = model.replay_buffer
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "executed_actions",
                 "baseline_actions", "next_baseline_actions", "next_baseline_probs"):
        digest.update(np.ascontiguousarray(getattr(buffer, name)).tobytes())
    return digest.hexdigest()


def _attribute(model: AdherenceDQN, dotted: str) -> object:
    value: object = model
    for name in dotted.split("."):
        value = getattr(value, name)
    return value


def _hash_state(digest: Any, state: object) -> None:
    if isinstance(state, dict):
        for key in sorted(state, key=str):
            digest.update(str(key).encode())
            _hash_state(digest, state[key])
    elif isinstance(state, (list, tuple)):
        for item in state:
            _hash_state(digest, item)
    elif isinstance(state, th.Tensor):
        digest.update(state.detach().cpu().contiguous().numpy().tobytes())
    else:
        digest.update(repr(state).encode())


def lane_change_tuned() -> str:
    """AdherenceDQN with the tuned zoo file on LaneChange-v0 (shorter warm-up and target interval)."""
    kwargs, env_kwargs, _ = read_zoo_hyperparameters(str(TUNED_ZOO_FILE), "LaneChange-v0")
    kwargs.update(learning_starts=200, target_update_interval=100)
    model = AdherenceDQN("MlpPolicy", gym.make("LaneChange-v0", **env_kwargs), seed=0, device="cpu", **kwargs)
    model.learn(700)
    return model_digest(model)


def toy_defaults() -> str:
    """SB3's default DQN settings (train_freq 4) with batch 64 on the toy; the expected baseline target."""
    model = AdherenceDQN("MlpPolicy", toy_env(), batch_size=64, learning_starts=200, target_update_interval=300,
                         seed=0, device="cpu")
    model.learn(1200)
    return model_digest(model)


def toy_two_envs_sampled() -> str:
    """Two envs in a DummyVecEnv (samples draw env indices), the sampled baseline target, a fixed theta."""
    env = DummyVecEnv([lambda: toy_env(1), lambda: toy_env(1)])
    model = AdherenceDQN("MlpPolicy", env, batch_size=32, learning_starts=100, train_freq=2, gradient_steps=2,
                         baseline_target="sampled", theta=0.6, target_update_interval=200, seed=1, device="cpu")
    model.learn(800)
    return model_digest(model)


def situations_fast() -> str:
    """The benchmarks' fast path: 8 envs of LaneChangeSituations-v0's native vector env, one gradient step per
    transition (several per ``train`` call), fused Adam (``zoo_configs/situations_fast/``, shorter warm-up)."""
    kwargs, env_kwargs, _ = read_zoo_hyperparameters(str(SITUATIONS_FAST_ZOO_FILE), "LaneChangeSituations-v0")
    kwargs.update(learning_starts=200, target_update_interval=160)
    env = make_sb3_vec_env(8, seed=5, scenario="situations", **env_kwargs)
    model = AdherenceDQN("MlpPolicy", env, seed=5, device="cpu", **kwargs)
    model.learn(1200)
    return model_digest(model)


def toy_contextual() -> str:
    """ContextualAdherenceDQN on the toy with a human whose compliance depends on the recommendation."""
    def theta(observation: np.ndarray, recommended_action: int) -> float:
        return 0.3 + 0.2 * recommended_action

    model = ContextualAdherenceDQN("MlpPolicy", toy_env(2, theta), batch_size=32, learning_starts=100,
                                   target_update_interval=200, seed=2, device="cpu")
    model.learn(700)
    return model_digest(model)


def toy_offline() -> str:
    """learn_offline from recorded drives of the toy's driver alone, with the conservative penalty."""
    drives = record_driver_drives(toy_env(3, 0.0), n_episodes=20, seed=3)
    model = AdherenceDQN("MlpPolicy", toy_env(3), batch_size=32, seed=3, device="cpu")
    learn_offline(model, drives, gradient_steps=300, theta=0.5, conservative_weight=0.5)
    return model_digest(model)


def wrapper_trajectory() -> str:
    """sha256 of the infos and observations of HumanComplianceWrapper on CartPole (a contextual theta, resets)."""
    def theta(observation: np.ndarray, recommended_action: int) -> float:
        return 0.4 if observation[0] > 0 else 0.8

    env = HumanComplianceWrapper(gym.make("CartPole-v1"), lambda observation: np.array([0.35, 0.65]), theta=theta)
    digest = hashlib.sha256()
    observation, _ = env.reset(seed=4)
    rng = np.random.default_rng(4)
    for step in range(600):
        observation, reward, terminated, truncated, info = env.step(int(rng.integers(2)))
        digest.update(observation.tobytes() + repr(sorted((key, repr(value)) for key, value in info.items())).encode())
        if terminated or truncated:
            observation, _ = env.reset(seed=step if step % 2 else None)
    return digest.hexdigest()


CASES: dict[str, Callable[[], str]] = {
    "lane_change_tuned": lane_change_tuned,
    "toy_defaults": toy_defaults,
    "toy_two_envs_sampled": toy_two_envs_sampled,
    "situations_fast": situations_fast,
    "toy_contextual": toy_contextual,
    "toy_offline": toy_offline,
    "wrapper_trajectory": wrapper_trajectory,
}

REFERENCE: dict[str, str] = {
    "lane_change_tuned": "9c804e640159c4781326384d0b7b80341f5e9584f80c7e4f743c0e7879fe9305",
    "toy_defaults": "c387487b3bc5ff8988124c20721343e1cd0232ad9d5e6847425d73dcc05057ed",
    "toy_two_envs_sampled": "cda8de0f9df3c56551d51423fa79ce44b01d41706088acef9cf2e7867fc9b675",
    # Made by main at e8a210c (the code of the committed situations_fast runs), before train() gathered minibatches.
    "situations_fast": "fe4b6d928569749931e6ce5bd79f846b15b89669f200807e81bf8d725da718cc",
    "toy_contextual": "9d11bde51f31eb4ebb94b188f144c23548efbaf1079508957786c97735c96bf0",
    "toy_offline": "e8e41d9585728ad1901f92ab7ca431f36c4f7517d4789437817447a5c903f98b",
    "wrapper_trajectory": "864cb32901259d8b6424219e61dedecda98464ab71882eb179a48ef4fe6f132d",
}


#: The CPU capability whose kernels made :data:`REFERENCE`.
REFERENCE_CAPABILITY = "AVX2"


@pytest.fixture(scope="module")
def digests() -> dict[str, str]:
    """Every case's digest, from one subprocess on torch's AVX2 kernels (see the module docstring)."""
    environment = {**os.environ, "ATEN_CPU_CAPABILITY": REFERENCE_CAPABILITY.lower()}
    command = [sys.executable, __file__, "--json"]
    done = subprocess.run(command, capture_output=True, text=True, env=environment, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.splitlines()[-1])
    if result["capability"] != REFERENCE_CAPABILITY:
        pytest.skip(f"torch runs {result['capability']} kernels here, not the {REFERENCE_CAPABILITY} ones of the "
                    "references: their last bits differ, so this machine cannot check them.")  # fmt: skip
    return result["digests"]


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_default_path_reproduces_the_old_code_to_the_bit(case, digests):
    assert digests[case] == REFERENCE[case]


def test_the_one_human_draw_is_the_batched_draw():
    rng = np.random.default_rng(5)
    probs = rng.dirichlet(np.ones(N_ACTIONS), size=2000)
    probs[::7] = np.eye(N_ACTIONS)[rng.integers(N_ACTIONS, size=len(probs[::7]))]  # deterministic humans too
    uniforms = rng.random(len(probs))
    one_by_one = [sample_action(row.tolist(), uniform) for row, uniform in zip(probs, uniforms, strict=True)]
    assert one_by_one == sample_actions(probs, uniforms).tolist()


if __name__ == "__main__":
    th.set_num_threads(1)
    if sys.argv[1:] == ["--json"]:  # for the test: the capability of the kernels used, and every digest
        print(json.dumps({"capability": th.backends.cpu.get_cpu_capability(),
                          "digests": {name: case() for name, case in CASES.items()}}))  # fmt: skip
    else:
        print("REFERENCE: dict[str, str] = {")
        for name, case in CASES.items():
            print(f"    {name!r}: {case()!r},")
        print("}")
