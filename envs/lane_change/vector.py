"""N LaneChange-v0 scenarios stepped together: a gymnasium ``VectorEnv`` and an SB3 ``VecEnv`` on top of it.

``gym.make_vec("LaneChange-v0", num_envs=N, vectorization_mode="vector_entry_point")`` builds a
:class:`LaneChangeVectorEnv`: its N scenes are the rows of one :class:`~.batch.ScenarioBatch`, each stage of a
step one numba call for all of them. Reset with seed ``s``, sub-env ``i`` is reset with ``s + i`` and replays
exactly a single :class:`LaneChangeEnv` reset with that seed and given the same actions (the single env is the
one-scene case of the same code).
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
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from sb3_adherence.contract import check_action
from sb3_adherence.envs.lane_change.batch import ScenarioBatch
from sb3_adherence.envs.lane_change.env import (
    checked_seed,
    config_option,
    env_config,
    observation_space,
    updated_config,
)
from sb3_adherence.envs.lane_change.logic import N_ACTIONS


class LaneChangeVectorEnv(VectorEnv):
    """``num_envs`` LaneChange-v0 scenarios with one config, stepped in one call.

    :param num_envs: number of scenarios
    :param config: config overrides, as for :class:`LaneChangeEnv`
    :param theta: the human's compliance
    :param baseline: the human's own policy
    :param autoreset_mode: gymnasium's "NextStep" (default) or "SameStep"
    :param scenario: whose defaults ``config`` overrides, as for :class:`LaneChangeEnv`
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        config: dict | None = None,
        theta: float | None = None,
        baseline: Any = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        scenario: str = "paper",
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("LaneChangeVectorEnv resets its sub-envs itself: use 'NextStep' or 'SameStep'.")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = int(num_envs)
        self.batch = ScenarioBatch(env_config(config, theta, baseline, scenario), self.num_envs)
        self.single_observation_space = observation_space(self.batch.config)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    @property
    def config(self) -> Any:
        """The config shared by the sub-envs (a ``LaneChangeConfig``)."""
        return self.batch.config

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env: seed ``s`` resets sub-env ``i`` with ``s + i`` (a list gives one seed each).

        :param seed: None, an int or one seed per sub-env
        :param options: ``{"config": {...}}`` updates the config of every sub-env first
        :return: batched observations and infos
        """
        seeds = self._seeds(seed)
        overrides = config_option(options)
        if overrides is not None:
            self.batch = self.batch.reconfigured(updated_config(self.config, overrides))
        scenes = list(range(self.num_envs))
        self._reset_scenes(scenes, seeds)
        self._needs_reset[:] = False
        self._started = True
        return self.batch.observations.copy(), self.batch.reset_infos(np.ones(self.num_envs, dtype=bool))

    def _seeds(self, seed: Any) -> list[int | None]:
        """One seed per sub-env from reset's ``seed`` (see :meth:`reset`), or a ValueError saying what to pass."""
        if seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_))):
            first = checked_seed(seed)
            return [None if first is None else first + i for i in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence | np.ndarray):
            raise ValueError(
                f"seed must be None, an integer >= 0 or one such seed (or None) per sub-env, got {seed!r} "
                f"({type(seed).__name__})."
            )
        if len(seed) != self.num_envs:
            raise ValueError(f"Give one seed per sub-env ({self.num_envs}), got {len(seed)}.")
        return [checked_seed(item, f"seed[{i}]") for i, item in enumerate(seed)]

    def _reset_scenes(self, scenes: list[int], seeds: list[int | None]) -> None:
        """Reset scenes as a single env's reset does: a seed (or a first reset) makes a new traffic generator."""
        for scene, seed in zip(scenes, seeds, strict=True):
            if seed is not None or self._rngs[scene] is None:
                self._rngs[scene] = seeding.np_random(seed)[0]
        self.batch.reset(scenes, [self._rngs[scene] for scene in scenes], seeds)

    def _step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step (or, next-step autoreset, reset) every sub-env; infos are left to the callers.

        :return: observations, rewards, terminations, truncations, stepped rows, rows reset this step
        """
        if not self._started:
            raise RuntimeError("LaneChangeVectorEnv.step() called before reset(): call reset() first.")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"Give one action per sub-env: shape ({self.num_envs},), got {actions.shape}.")
        if not np.issubdtype(actions.dtype, np.integer) or ((actions < 0) | (actions >= N_ACTIONS)).any():
            for action in actions:
                check_action(action, N_ACTIONS, "The recommended lane change (0 left, 1 keep, 2 right)")
        batch, resetting = self.batch, self._needs_reset.copy()
        stepped = ~resetting
        if resetting.any():  # next-step autoreset
            scenes = np.flatnonzero(resetting).tolist()
            self._reset_scenes(scenes, [None] * len(scenes))
        batch.step(actions.astype(np.int64), stepped)
        rewards = np.where(stepped, batch.components[:, -1], 0.0)
        terminations, truncations = stepped & batch.terminated, stepped & batch.truncated
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = terminations | truncations
        return batch.observations.copy(), rewards, terminations, truncations, stepped, resetting

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env (gymnasium's batched infos, with ``_key`` masks).

        :param actions: one recommendation per sub-env
        :return: observations, rewards, terminations, truncations, infos
        """
        observations, rewards, terminations, truncations, stepped, resetting = self._step(actions)
        ended = terminations | truncations
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for scene in np.flatnonzero(ended).tolist():
                final_obs[scene] = observations[scene]
            final = {"final_obs": final_obs, "_final_obs": ended.copy()}
            final["final_info"], final["_final_info"] = self.batch.step_infos(ended), ended.copy()
            infos = self.batch.step_infos(stepped & ~ended)
            self._reset_scenes(np.flatnonzero(ended).tolist(), [None] * int(ended.sum()))
            observations = self.batch.observations.copy()
            return observations, rewards, terminations, truncations, {**infos, **self.batch.reset_infos(ended), **final}
        infos = self.batch.step_infos(stepped)
        if resetting.any():
            infos.update(self.batch.reset_infos(resetting))
        return observations, rewards, terminations, truncations, infos

    def step_with_infos(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
        """Step every sub-env with autoreset; the infos as one dict per sub-env.

        :param actions: one recommendation per sub-env
        :return: observations, rewards, terminations, truncations, infos (a list)
        """
        observations, rewards, terminations, truncations, stepped, resetting = self._step(actions)
        batch = self.batch
        infos = batch.step_info_list()
        for i in np.flatnonzero(resetting).tolist():
            infos[i] = batch.reset_info(i)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            ended = np.flatnonzero(terminations | truncations).tolist()
            self._reset_scenes(ended, [None] * len(ended))
            for i in ended:
                infos[i] = {**batch.reset_info(i), "final_obs": observations[i], "final_info": infos[i]}
            observations = batch.observations.copy()
        return observations, rewards, terminations, truncations, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to close: the vector env does not render."""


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

    # The sub-envs are rows of one batch: they share the vector env's attributes (config, batch, ...), so an
    # attribute is read for any of them, but set (or a method called) for all of them at once only.
    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of the vector env, once per sub-env asked for (the sub-envs share it)."""
        return [getattr(self.vector_env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the vector env, shared by every sub-env (``indices`` must be all of them)."""
        self._all_indices(indices, "set_attr")
        setattr(self.vector_env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        """Call a method of the vector env once, for every sub-env (``indices`` must be all of them).

        :return: its result, once per sub-env
        """
        indices = self._all_indices(indices, "env_method")
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in indices]

    def _all_indices(self, indices: Any, what: str) -> list[int]:
        """``indices`` as a list, or a ValueError when they are not every sub-env."""
        chosen = list(self._get_indices(indices))
        if sorted(chosen) != list(range(self.num_envs)):
            raise ValueError(
                f"LaneChangeSB3VecEnv.{what}(indices={indices!r}): the {self.num_envs} sub-envs are rows of one "
                f"batch and share its attributes and methods, so {what} acts on all of them: pass indices=None."
            )
        return chosen

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        """The sub-envs are not wrapped."""
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any) -> VecEnv:
    """An SB3 VecEnv of ``num_envs`` LaneChange-v0 scenarios, with SB3's episode statistics (``VecMonitor``).

    :param num_envs: number of scenarios
    :param seed: seed of the first reset (sub-env ``i`` gets ``seed + i``)
    :param env_kwargs: ``config``, ``theta``, ``baseline``, ``scenario``, as for :class:`LaneChangeEnv`
    :return: the VecEnv
    """
    venv = LaneChangeSB3VecEnv(LaneChangeVectorEnv(num_envs, **env_kwargs))
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
