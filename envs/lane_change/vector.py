"""N LaneChange-v0 scenarios stepped together: a gymnasium ``VectorEnv`` and an SB3 ``VecEnv`` on top of it.

``gym.make_vec("LaneChange-v0", num_envs=N, vectorization_mode="vector_entry_point")`` builds a
:class:`LaneChangeVectorEnv`. Sub-env ``i`` is a :class:`LaneChangeEnv`; reset with seed ``s`` it is reset with
``s + i``, so each sub-env replays exactly a single env reset with that seed and given the same actions.
Gymnasium 1.x autoreset: next step by default (the step after an episode's end resets that sub-env and returns
reward 0), or same step (``autoreset_mode="SameStep"``, the final observation and info in ``info["final_obs"]``
and ``info["final_info"]``).

For Stable-Baselines3 (whose VecEnvs reset in the same step and give one info dict per env),
:func:`make_sb3_vec_env` returns an SB3 ``VecEnv`` over the same batched stepping, with the adherence infos of
every sub-env: ``AdherenceDQN("MlpPolicy", make_sb3_vec_env(8, seed=0))``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_adherence.envs.lane_change.env import LaneChangeEnv


class LaneChangeVectorEnv(VectorEnv):
    """``num_envs`` LaneChange-v0 scenarios with one config, stepped in one call.

    :param num_envs: number of scenarios
    :param config: config overrides, as for :class:`LaneChangeEnv`
    :param theta: the human's compliance
    :param baseline: the human's own policy
    :param autoreset_mode: gymnasium's "NextStep" (default) or "SameStep"
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        config: dict | None = None,
        theta: float | None = None,
        baseline: Any = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("LaneChangeVectorEnv resets its sub-envs itself: use 'NextStep' or 'SameStep'.")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.envs = [LaneChangeEnv(config=config, theta=theta, baseline=baseline) for _ in range(num_envs)]
        self.num_envs = int(num_envs)
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._observations = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env: seed ``s`` resets sub-env ``i`` with ``s + i`` (a list gives one seed each).

        :param seed: None, an int or one seed per sub-env
        :param options: passed to every sub-env's reset
        :return: batched observations and infos
        """
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"Give one seed per sub-env ({self.num_envs}), got {len(seeds)}.")
        infos: dict[str, Any] = {}
        for i, (env, env_seed) in enumerate(zip(self.envs, seeds, strict=True)):
            self._observations[i], info = env.reset(seed=env_seed, options=options)
            infos = self._add_info(infos, info, i)
        self._needs_reset[:] = False
        return self._observations.copy(), infos

    def step_with_infos(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
        """Step every sub-env with autoreset; the infos as one dict per sub-env.

        :param actions: one recommendation per sub-env
        :return: observations, rewards, terminations, truncations, infos (a list)
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"Give one action per sub-env: shape ({self.num_envs},), got {actions.shape}.")
        rewards = np.zeros(self.num_envs)
        terminations = np.zeros(self.num_envs, dtype=bool)
        truncations = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = []
        for i, env in enumerate(self.envs):
            if self._needs_reset[i]:  # next-step autoreset
                self._observations[i], info = env.reset()
                infos.append(info)
                continue
            observation, rewards[i], terminations[i], truncations[i], info = env.step(actions[i])
            if self.autoreset_mode == AutoresetMode.SAME_STEP and (terminations[i] or truncations[i]):
                final = {"final_obs": observation, "final_info": info}
                observation, reset_info = env.reset()
                info = {**reset_info, **final}
            self._observations[i] = observation
            infos.append(info)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = terminations | truncations
        return self._observations.copy(), rewards, terminations, truncations, infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env (gymnasium's batched infos, with ``_key`` masks).

        :param actions: one recommendation per sub-env
        :return: observations, rewards, terminations, truncations, infos
        """
        observations, rewards, terminations, truncations, env_infos = self.step_with_infos(actions)
        infos: dict[str, Any] = {}
        for i, info in enumerate(env_infos):
            infos = self._add_info(infos, info, i)
        return observations, rewards, terminations, truncations, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Close the sub-envs."""
        for env in self.envs:
            env.close()


class LaneChangeSB3VecEnv(VecEnv):
    """Stable-Baselines3's VecEnv API over a :class:`LaneChangeVectorEnv` (same-step autoreset, infos per env).

    :param vector_env: the batched env; it is switched to same-step autoreset
    """

    def __init__(self, vector_env: LaneChangeVectorEnv) -> None:
        vector_env.autoreset_mode = AutoresetMode.SAME_STEP
        self.vector_env = vector_env
        super().__init__(vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        """Reset every sub-env with the seeds given to :meth:`seed` (used once), as SB3's VecEnvs do."""
        observations, _ = self.vector_env.reset(seed=list(self._seeds))
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions of the next :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every sub-env; a finished one is reset at once, its last observation in ``terminal_observation``."""
        observations, rewards, terminations, truncations, env_infos = self.vector_env.step_with_infos(self._actions)
        infos = []
        for i, info in enumerate(env_infos):
            if "final_info" in info:
                info = {**info["final_info"], "terminal_observation": info["final_obs"]}
            info["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
            infos.append(info)
        return observations, rewards.astype(np.float32), terminations | truncations, infos

    def close(self) -> None:
        """Close the sub-envs."""
        self.vector_env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """Attribute of the sub-envs."""
        return [getattr(env, attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the sub-envs."""
        for env in self._targets(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        """Call a method of the sub-envs."""
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        """The sub-envs are bare LaneChangeEnvs."""
        return [False for _ in self._targets(indices)]

    def _targets(self, indices: Any) -> list[LaneChangeEnv]:
        return [self.vector_env.envs[i] for i in self._get_indices(indices)]


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any) -> VecEnv:
    """An SB3 VecEnv of ``num_envs`` LaneChange-v0 scenarios, with SB3's episode statistics (``VecMonitor``).

    :param num_envs: number of scenarios
    :param seed: seed of the first reset (sub-env ``i`` gets ``seed + i``)
    :param env_kwargs: ``config``, ``theta``, ``baseline``, as for :class:`LaneChangeEnv`
    :return: the VecEnv
    """
    venv = LaneChangeSB3VecEnv(LaneChangeVectorEnv(num_envs, **env_kwargs))
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
