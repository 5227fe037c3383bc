"""The gym environment LaneChange-v0: a partially compliant human drives the ego through the paper's scenario.

The pieces: :class:`~sb3_adherence.envs.lane_change.config.LaneChangeConfig` (every key, checked),
:class:`~sb3_adherence.envs.lane_change.traffic.TrafficModel` (the vehicles and their motion),
:mod:`~sb3_adherence.envs.lane_change.logic` (observation, reward, masking, baselines), the human
(:class:`~sb3_adherence.compliance.SimulatedDriver`) and the renderer (loaded only to render, with highway-env).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_adherence.compliance import SimulatedDriver
from sb3_adherence.contract import check_action, check_baseline_probs
from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    N_ACTIONS,
    OBSERVATION_BOUND,
    OBSERVATION_SIZE,
    RIGHT,
    STRAIGHT,
    BaselineDriver,
    RoadLayout,
    TrafficSnapshot,
    gap_is_safe,
    lane_change_allowed,
    mask_action,
    mobil_baseline,
    observation,
    paper_baseline,
    reward_components,
)
from sb3_adherence.envs.lane_change.traffic import EGO, TrafficModel

# Float tolerance on the time limit, so that 120 steps of 1 s end an episode of 120 s.
TIME_LIMIT_TOLERANCE = 1e-9  # [s]
MS_TO_KMH = 3.6
EPISODE_COMPONENTS = ("speed", "lane_change", "safety", "missed_lane_change")


class LaneChangeEnv(gym.Env):
    """A 4-lane city freeway with a left entrance and a right-turn intersection; the agent recommends lane changes.

    Actions: 0 = left, 1 = keep, 2 = right (a recommendation). The simulated human executes it with probability
    ``theta``, otherwise its baseline choice (``executed_action``); the vehicle keeps its lane instead of an
    impossible change (``action_masked``) or one the safety module refuses (``safety_refused``), reported as
    ``applied_action``. See the README (LaneChange-v0) for the scenario, the observation, the reward and the
    info keys. highway-env is used to draw the road only: the traffic is :attr:`traffic`.

    :param config: overrides of the defaults of :class:`LaneChangeConfig` (a dict or a config)
    :param render_mode: None, "rgb_array" or "human"
    :param theta: the human's compliance (overrides ``config["theta"]``)
    :param baseline: the human's own policy: "paper", "mobil", or a callable
        ``(TrafficSnapshot, RoadLayout) -> probabilities over (left, keep, right)``
        (overrides ``config["baseline"]``)
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1}

    def __init__(
        self,
        config: dict | LaneChangeConfig | None = None,
        render_mode: str | None = None,
        theta: float | None = None,
        baseline: str | BaselineDriver | None = None,
    ) -> None:
        super().__init__()
        overrides = config.as_dict() if isinstance(config, LaneChangeConfig) else dict(config or {})
        if theta is not None:
            overrides["theta"] = theta
        if baseline is not None:
            overrides["baseline"] = baseline
        self.config = LaneChangeConfig.from_dict(overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}.")
        self.render_mode = render_mode
        # One rgb_array frame per decision (what a video recorder gets); "human" mode shows every simulation frame.
        self.metadata = {**self.metadata, "render_fps": self.config.policy_frequency}
        self.observation_space = spaces.Box(
            -OBSERVATION_BOUND, OBSERVATION_BOUND, shape=(OBSERVATION_SIZE,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.driver = SimulatedDriver(self.config.theta, N_ACTIONS)
        self.traffic: TrafficModel | None = None
        self.time = 0.0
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
        self.config = LaneChangeConfig.from_dict(config, base=self.config)

    @property
    def layout(self) -> RoadLayout:
        """The road as the decision logic sees it."""
        return self.config.layout()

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
        snapshot = snapshot or self.snapshot()
        probs = check_baseline_probs(
            self._baseline(snapshot, self._layout),
            N_ACTIONS,
            where="the baseline of LaneChangeEnv (config key 'baseline')",
        )
        return probs / probs.sum()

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
        super().reset(seed=seed)
        if options and "config" in options:
            self.configure(options["config"])
        self._layout, self._weights = self.config.layout(), self.config.reward_weights()
        self._baseline = _baseline_driver(self.config)
        self.traffic = TrafficModel(self.config, self.np_random)
        self.traffic.populate()
        self.time, self._lane_changes, self._episode_over = 0.0, 0, False
        self._episode_components = dict.fromkeys(EPISODE_COMPONENTS, 0.0)
        self._last_actions = self._last_theta = None
        if self.driver.theta != self.config.theta:
            self.driver = SimulatedDriver(self.config.theta, N_ACTIONS)
        if seed is not None or self.driver.baseline_action is None:
            self.driver.seed(seed)
        snapshot = self.snapshot()
        self.driver.observe(self.baseline_probs(snapshot))
        info = {"baseline_probs": self.driver.baseline_probs.copy(), "baseline_action": self.driver.baseline_action}
        if self.render_mode == "human":
            self.render()
        return observation(snapshot, self._layout, self.config.virtual_distance), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Let the human respond to the recommended lane change and simulate one decision period.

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
        cfg, traffic = self.config, self._traffic()
        # The human's action is ``executed``; the road or the safety module may turn a change into keep, which
        # makes that override part of the dynamics of the executed action (so Q is learnt for every action).
        executed = self.driver.respond(recommended)
        decision = traffic.snapshot()
        allowed = lane_change_allowed(decision, self._layout)
        applied, masked, refused = self._outcome(executed, decision, allowed)
        if applied != KEEP:
            traffic.steer_ego(decision.ego_lane + (1 if applied == RIGHT else -1))
            self._lane_changes += 1
        # What the frames of this step show (in "human" mode, every simulation frame below).
        self._last_actions, self._last_theta = (recommended, executed, applied), self.driver.theta

        traffic.decide(self.time)
        if self.render_mode == "human":
            for _ in range(cfg.frames_per_decision):
                traffic.step(1)
                self.render()
        else:
            traffic.step(cfg.frames_per_decision)
        self.time += cfg.decision_period

        result = traffic.snapshot()
        crashed = traffic.ego_crashed
        components = reward_components(decision, applied, result, self._layout, self._weights, crashed)
        for key, value in components.items():
            self._episode_components[key] += value
        reward = float(sum(components.values()))
        terminated = crashed or result.ego_position >= cfg.road_length
        truncated = not terminated and self.time >= cfg.time_limit_s - TIME_LIMIT_TOLERANCE
        self._episode_over = terminated or truncated

        info: dict[str, Any] = {
            "applied_action": applied,
            "action_masked": masked,
            "allowed_actions": np.array([allowed[0], True, allowed[1]]),
            "safety_refused": refused,
            "reward_components": components,
            "speed_kmh": result.ego_speed * MS_TO_KMH,
            "lane": result.ego_lane,
            "position": result.ego_position,
            "time": self.time,
            "crashed": crashed,
        }
        info.update(self.driver.transition_info(recommended, executed, self.baseline_probs(result)))
        if self._episode_over:
            reached = bool(result.ego_position >= cfg.road_length)
            info.update(
                # A crashed or timed-out drive has no travel time: a short crash must not count as a fast trip.
                travel_time=self.time if reached else float("nan"),
                average_speed_kmh=MS_TO_KMH * result.ego_position / self.time,
                lane_changes=self._lane_changes,
                reached_stop_line=reached,
                missed_route=result.ego_lane not in self._layout.destination_lanes(STRAIGHT),
                episode_reward_components=dict(self._episode_components),
            )
        return observation(result, self._layout, cfg.virtual_distance), reward, terminated, truncated, info

    def _outcome(self, action: int, decision: TrafficSnapshot, allowed: tuple[bool, bool]) -> tuple[int, bool, bool]:
        """What the vehicle does when the human executes ``action``: keep instead of a masked or refused change.

        :param action: the human's executed action
        :param decision: the state at the decision
        :param allowed: (left allowed, right allowed) by the road
        :return: (applied action, masked, refused by the safety module)
        """
        applied, masked = mask_action(action, allowed)
        if applied == KEEP or not self.config.safety_check:
            return applied, masked, False
        target = decision.ego_lane + (1 if applied == RIGHT else -1)
        cfg = self.config
        safe = gap_is_safe(
            decision, EGO, target, self._layout.speed_limit, cfg.safety_min_gap, cfg.safety_max_follower_deceleration
        )
        return (applied, False, False) if safe else (KEEP, False, True)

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


def _baseline_driver(config: LaneChangeConfig) -> BaselineDriver:
    """The configured baseline as a function of (snapshot, layout)."""
    baseline = config.baseline
    if callable(baseline):
        return baseline
    if baseline == "paper":
        congestion = config.baseline_congestion_speed_kmh * KMH
        return lambda snapshot, layout: paper_baseline(snapshot, layout, congestion)
    threshold = config.mobil_gain_threshold_kmh * KMH
    return lambda snapshot, layout: mobil_baseline(snapshot, layout, threshold)
