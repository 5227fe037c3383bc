"""The gym environment LaneChange-v0: a partially compliant human drives the ego through the paper's scenario.

The pieces: :class:`~sb3_adherence.envs.lane_change.config.LaneChangeConfig` (every key, checked),
:class:`~sb3_adherence.envs.lane_change.traffic.TrafficModel` (the vehicles and their motion),
:mod:`~sb3_adherence.envs.lane_change.logic` (observation, reward, masking, baselines), the human
(:class:`~sb3_adherence.human.driver.SimulatedHumans`, a group of one) and the renderer (pygame, loaded only to
render).
"""

from __future__ import annotations

from collections.abc import Mapping
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_adherence.contract import SIMULATED_HUMAN, check_action
from sb3_adherence.envs.lane_change.batch import ScenarioBatch
from sb3_adherence.envs.lane_change.config import LaneChangeConfig, scenario_config
from sb3_adherence.envs.lane_change.logic import (
    N_ACTIONS,
    OBSERVATION_BOUND,
    BaselineDriver,
    RoadLayout,
    TrafficSnapshot,
    observation_fields,
)
from sb3_adherence.envs.lane_change.traffic import EGO, TrafficModel
from sb3_adherence.human.driver import SimulatedDriver

#: Spawn key of a fork's random streams, so that a fork seeded with ``s`` does not replay a reset with seed ``s``.
FORK_STREAM = 0xF02C


def env_config(
    config: dict | LaneChangeConfig | None,
    theta: float | None,
    baseline: str | BaselineDriver | None,
    scenario: str = "paper",
) -> LaneChangeConfig:
    """The checked config of a LaneChange-v0 env from its constructor's arguments (``theta``, ``baseline`` win).

    ``config`` overrides the defaults of ``scenario`` (:func:`~.config.scenario_config`); a whole
    :class:`LaneChangeConfig` replaces them.
    """
    overrides = config.as_dict() if isinstance(config, LaneChangeConfig) else dict(config or {})
    if theta is not None:
        overrides["theta"] = theta
    if baseline is not None:
        overrides["baseline"] = baseline
    return LaneChangeConfig.from_dict(overrides, base=scenario_config(scenario))


def checked_seed(seed: Any, what: str = "seed") -> int | None:
    """A reset seed as gymnasium takes it (a Python int >= 0, or None), or a ValueError saying what to pass.

    :param seed: None or an integer (a numpy integer is converted; a bool or a float is refused)
    :param what: how to call it in the error message
    :return: the seed
    """
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{what} must be None or an integer >= 0, got {seed!r} ({type(seed).__name__}).")
    return int(seed)


def config_option(options: Any) -> dict | None:
    """The config overrides of reset's ``options`` (None when there are none), or a ValueError for bad options.

    :param options: None or a dict, whose ``"config"`` entry updates the config
    :return: the overrides
    """
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(
            f"reset(options=...) must be None or a dict such as {{'config': {{'theta': 0.3}}}}, got {options!r}."
        )
    return options.get("config")


def updated_config(config: LaneChangeConfig, overrides: Mapping[str, Any]) -> LaneChangeConfig:
    """``config`` with ``overrides`` (checked), keeping the observation's size, which fixes the observation space.

    :raises ValueError: on a bad key or value, or a change of ``situation_observation``
    """
    updated = LaneChangeConfig.from_dict(overrides, base=config)
    if updated.situation_observation != config.situation_observation:
        raise ValueError(
            "Config key 'situation_observation' changes the observation space: set it when the env is made "
            "(gym.make(..., config={'situation_observation': ...})), not at reset or with configure()."
        )
    return updated


class _RenderModes(list):
    """The render modes, listing any non-str value too, so that ``gym.make`` hands it to the constructor.

    gymnasium's ``make`` calls ``render_mode.endswith`` on a mode that is not listed (an AttributeError for
    ``render_mode=1``); listed, the mode reaches :class:`LaneChangeEnv`, which refuses it with a clear error.
    """

    def __contains__(self, mode: object) -> bool:
        return not isinstance(mode, str) or super().__contains__(mode)


def observation_space(config: LaneChangeConfig) -> spaces.Box:
    """The observation space of an env with ``config`` (:func:`~.logic.observation_fields`)."""
    size = len(observation_fields(config.situation_observation))
    return spaces.Box(-OBSERVATION_BOUND, OBSERVATION_BOUND, shape=(size,), dtype=np.float32)


class LaneChangeEnv(gym.Env):
    """A 4-lane city freeway with a left entrance and a right-turn intersection; the agent recommends lane changes.

    Actions: 0 = left, 1 = keep, 2 = right (a recommendation). The simulated human executes it with probability
    ``theta`` (or, with config key ``compliance``, a theta that depends on the situation or drifts over episodes:
    :mod:`~.compliance`; the step info's ``compliance_probability``), otherwise its baseline choice
    (``executed_action``); the vehicle keeps its lane instead of an
    impossible change (``action_masked``) or one the safety module refuses (``safety_refused``), reported as
    ``applied_action``. See the README (LaneChange-v0) for the scenario, the observation, the reward and the
    info keys. The traffic is :attr:`traffic` (highway-env's vehicle models as numba kernels); the renderer draws
    it with pygame. A step is that of a one-scene :class:`~.batch.ScenarioBatch`, the code the batched vector env
    runs on all its scenes.

    :param config: overrides of the defaults of :class:`LaneChangeConfig` (a dict or a config)
    :param render_mode: None, "rgb_array" or "human"
    :param theta: the human's compliance (overrides ``config["theta"]``)
    :param baseline: the human's own policy: "paper", "mobil", or a callable
        ``(TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)``
        (overrides ``config["baseline"]``)
    :param scenario: whose defaults ``config`` overrides: ``"paper"`` (LaneChange-v0) or ``"situations"``
        (LaneChangeSituations-v0: :data:`~.config.SITUATIONS_DEFAULTS`)
    """

    metadata = {
        "render_modes": _RenderModes(["human", "rgb_array"]),
        "render_fps": 1,
        SIMULATED_HUMAN: "set its compliance with the config keys theta and compliance, e.g. "
        "gym.make('LaneChange-v0', theta=0.3, config={'compliance': 'contextual'}) (README, Dynamic compliance)",
    }

    def __init__(
        self,
        config: dict | LaneChangeConfig | None = None,
        render_mode: str | None = None,
        theta: float | None = None,
        baseline: str | BaselineDriver | None = None,
        scenario: str = "paper",
    ) -> None:
        super().__init__()
        self.config = env_config(config, theta, baseline, scenario)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}.")
        self.render_mode = render_mode
        # One rgb_array frame per decision (what a video recorder gets); "human" mode shows every simulation frame.
        self.metadata = {**self.metadata, "render_fps": self.config.policy_frequency}
        self.observation_space = observation_space(self.config)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._batch = ScenarioBatch(self.config, 1)
        self._row = np.ones(1, dtype=bool)
        self.traffic: TrafficModel | None = None
        self._episode_over = True
        self._renderer: Any = None
        self._last_actions: tuple[int, int, int] | None = None
        self._last_theta: float | None = None

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """All config keys with their defaults (the fields of :class:`LaneChangeConfig`)."""
        return LaneChangeConfig().as_dict()

    def configure(self, config: dict[str, Any]) -> None:
        """Update the config after checking it; the traffic follows at the next reset.

        :param config: overrides of the current config
        :raises ValueError: on an unknown key or a bad value, saying what to change
        """
        self.config = updated_config(self.config, config)

    @property
    def layout(self) -> RoadLayout:
        """The road as the decision logic sees it."""
        return self.config.layout()

    @property
    def driver(self) -> SimulatedDriver:
        """The simulated human (its compliance ``theta`` and random generator): the batch's one human."""
        return SimulatedDriver.of(self._batch.humans, 0)

    @property
    def time(self) -> float:
        """Simulated time since the reset [s]."""
        return float(self._batch.time[0])

    # ----------------------------------------------------------------- state
    def snapshot(self) -> TrafficSnapshot:
        """The plain state of the active vehicles, the ego first (see :meth:`TrafficModel.snapshot`)."""
        return self._traffic().snapshot()

    def baseline_probs(self, snapshot: TrafficSnapshot | None = None) -> np.ndarray:
        """The human's own distribution over (left, keep, right) at a state (the current one by default).

        Probabilities within the contract's tolerance are renormalized, so that e.g. float32 softmaxes can be
        sampled.

        :param snapshot: the state
        :return: probabilities (float64, summing to 1)
        """
        return self._batch.checked_baseline_probs(snapshot or self.snapshot())

    def _traffic(self) -> TrafficModel:
        if self.traffic is None:
            raise RuntimeError("LaneChangeEnv has no state yet: call reset() first.")
        return self.traffic

    # ----------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; the seed fixes the traffic and the human's draws.

        :param seed: the seed
        :param options: ``{"config": {...}}`` updates the config first
        :return: observation and info
        """
        seed = checked_seed(seed)
        overrides = config_option(options)
        super().reset(seed=seed)
        if overrides is not None:
            self.configure(overrides)
        self._batch = self._batch.reconfigured(self.config)
        self.traffic = TrafficModel(self.config, self.np_random, self._batch.traffic)
        self._batch.reset([0], [self.np_random], [seed])
        self._episode_over, self._last_actions, self._last_theta = False, None, None
        if self.render_mode == "human":
            self.render()
        return self._batch.observations[0].copy(), self._batch.reset_info(0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Let the human respond to the recommended lane change and simulate one decision period.

        The human's action is ``executed_action``; the road or the safety module may turn a change into keep,
        which makes that override part of the dynamics of the executed action (so Q is learnt for every action).

        :param action: the recommendation, 0 = left, 1 = keep, 2 = right
        :return: observation, reward, terminated, truncated, info (see the README)
        :raises RuntimeError: before the first reset or after the episode ended (terminated or truncated)
        """
        if self._episode_over:
            raise RuntimeError(
                "LaneChangeEnv.step() called "
                + ("before reset()" if self.traffic is None else "after the episode ended (terminated or truncated)")
                + ": call reset() to start an episode."
            )
        recommended = check_action(action, N_ACTIONS, "The recommended lane change (0 left, 1 keep, 2 right)")
        batch = self._batch
        batch.decide(np.full(1, recommended), self._row)
        # What the frames of this step show (in "human" mode, every simulation frame).
        self._last_actions = (recommended, int(batch.humans.executed[0]), int(batch.outcome[0, 0]))
        self._last_theta = float(batch.humans.compliance_probabilities[0])
        batch.advance(self._row, self.render if self.render_mode == "human" else None)
        terminated, truncated = bool(batch.terminated[0]), bool(batch.truncated[0])
        self._episode_over = terminated or truncated
        return batch.observations[0].copy(), float(batch.components[0, -1]), terminated, truncated, batch.step_info(0)

    def fork(self, seed: int) -> LaneChangeEnv:
        """A copy of the env in its current state whose future random draws all come from ``seed``.

        For planning with the simulator: forks of one state made with the same seed draw the same traffic (new
        vehicles, their destinations and speeds) and the same human coin flips whatever is recommended, so that
        returns after different recommendations differ by the recommendations (common random numbers). The
        human's own choice at the current state, drawn when the state was observed, is drawn again from the fork's
        stream: a fork does not reveal it. The copy does not render.

        :param seed: the fork's seed (any int >= 0)
        :return: the fork, ready to step
        :raises RuntimeError: before the first reset or after the episode ended
        """
        if self._episode_over:
            raise RuntimeError("LaneChangeEnv.fork() needs an episode under way: call reset() first.")
        seed = checked_seed(seed, "fork seed")
        renderer, self._renderer = self._renderer, None
        try:
            fork = deepcopy(self)
        finally:
            self._renderer = renderer
        fork.render_mode = None
        traffic_stream, human_stream = np.random.SeedSequence(seed, spawn_key=(FORK_STREAM,)).spawn(2)
        # In place: the traffic model and the batch hold this same generator.
        fork.np_random.bit_generator.state = type(fork.np_random.bit_generator)(traffic_stream).state
        humans = fork._batch.humans
        humans.rngs[0] = np.random.default_rng(human_stream)
        humans.observe_one(0, humans.baseline_probs[0])
        return fork

    # ----------------------------------------------------------------- rendering
    def frame_state(self) -> Any:
        """Everything one frame shows, as plain values (a ``renderer.FrameState``)."""
        from sb3_adherence.envs.lane_change.renderer import FrameState

        traffic = self._traffic()
        slots = np.flatnonzero(traffic.active)
        recommended, executed, applied = self._last_actions or (None, None, None)
        snapshot = traffic.snapshot()
        return FrameState(
            x=traffic.x[slots].copy(),
            lateral=traffic.y[slots].copy(),
            heading=traffic.heading[slots].copy(),
            destinations=traffic.destination[slots].copy(),
            crashed=traffic.crashed[slots].copy(),
            ego_index=EGO,
            time=self.time,
            ego_speed=snapshot.ego_speed,
            ego_lane=snapshot.ego_lane,
            recommended_action=recommended,
            executed_action=executed,
            applied_action=applied,
            theta=self._last_theta,
        )

    def render(self) -> np.ndarray | None:
        """Draw the current frame (see the README, section Rendering).

        :return: an RGB frame in "rgb_array" mode
        """
        if self.render_mode is None:
            gym.logger.warn('Call LaneChangeEnv(render_mode="rgb_array") or "human" to render.')
            return None
        if self._renderer is None:
            from sb3_adherence.envs.lane_change.renderer import LaneChangeRenderer

            self._renderer = LaneChangeRenderer(self.config, self.render_mode)
        return self._renderer.render(self.frame_state())

    def close(self) -> None:
        """Close the renderer's window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
