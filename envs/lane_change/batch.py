"""N LaneChange-v0 episodes stepped together: what one step of the env does, for all scenes in a few kernel calls.

:class:`ScenarioBatch` holds the traffic of N scenes (:class:`~.traffic.TrafficBatch`), their N simulated humans
(one :class:`~sb3_adherence.human.driver.SimulatedHumans`, the wrapper's code) and the episodes' bookkeeping. A
step is: the humans respond (one generator per scene), the egos' masking and safety check
(:func:`~.kinematics.decide_egos`), the traffic's decisions and motion, the reward terms and the next observations
and baseline probabilities, each stage one numba call over all scenes, then the humans observe the new states.
Scene ``e`` draws only from its own generators, so it is bit-identical to a one-scene batch (the single
:class:`~.env.LaneChangeEnv`) reset with the same seed and given the same actions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_adherence.contract import NEXT_REFERENCE_ACTION, check_baseline_probs, info_values
from sb3_adherence.envs.lane_change import kinematics as k
from sb3_adherence.envs.lane_change.config import KMH, MS_TO_KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.human import lane_change_humans, same_human
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    N_ACTIONS,
    OBSERVATION_BOUND,
    OBSERVATION_SIZE,
    REWARD_TERMS,
    RIGHT_TURN,
    BaselineDriver,
    TrafficSnapshot,
    mobil_baseline,
    observation_fields,
    paper_baseline,
)
from sb3_adherence.envs.lane_change.recommenders import RULES
from sb3_adherence.envs.lane_change.traffic import EGO, NO_BLOCK, TrafficBatch
from sb3_adherence.human.driver import SimulatedHumans

# Float tolerance on the time limit, so that 120 steps of 1 s end an episode of 120 s.
TIME_LIMIT_TOLERANCE = 1e-9  # [s]


def baseline_driver(config: LaneChangeConfig) -> BaselineDriver:
    """The configured baseline as a function of (snapshot, layout)."""
    baseline = config.baseline
    if callable(baseline):
        return baseline
    if baseline == "paper":
        congestion = config.baseline_congestion_speed_kmh * KMH
        return lambda snapshot, layout: paper_baseline(snapshot, layout, congestion)
    threshold = config.mobil_gain_threshold_kmh * KMH
    return lambda snapshot, layout: mobil_baseline(snapshot, layout, threshold)


def kernel_parameters(config: LaneChangeConfig) -> np.ndarray:
    """The config as the batch kernels read it (indices ``kinematics.P_*``)."""
    layout, weights = config.layout(), config.reward_weights()
    p = np.zeros(k.N_PARAMETERS)
    p[k.P_LANE_WIDTH], p[k.P_N_LANES], p[k.P_ROAD_LENGTH] = layout.lane_width, layout.n_lanes, layout.road_length
    p[k.P_SOLID_START], p[k.P_SPEED_LIMIT] = layout.solid_zone_start, layout.speed_limit
    p[k.P_VIRTUAL_DISTANCE], p[k.P_CHANGE_DURATION] = config.virtual_distance, layout.lane_change_duration
    p[k.P_SAFETY_CHECK], p[k.P_SAFETY_MIN_GAP] = float(config.safety_check), config.safety_min_gap
    p[k.P_SAFETY_MAX_DECELERATION] = config.safety_max_follower_deceleration
    p[k.P_NO_CONGESTION], p[k.P_MIN_ADVANTAGE] = weights.no_congestion_speed, weights.min_speed_advantage
    p[k.P_HEADWAY], p[k.P_SPEED_WEIGHT] = weights.safety_time_headway, weights.speed_weight
    p[k.P_CHANGE_WEIGHT], p[k.P_SAFETY_WEIGHT] = weights.lane_change_weight, weights.safety_weight
    p[k.P_MISSED_WEIGHT], p[k.P_CRASH_PENALTY] = weights.missed_lane_change_weight, weights.crash_penalty
    p[k.P_BASELINE_THRESHOLD] = (
        config.mobil_gain_threshold_kmh if config.baseline == "mobil" else config.baseline_congestion_speed_kmh
    ) * KMH
    p[k.P_OBSERVATION_BOUND] = OBSERVATION_BOUND
    return p


class ScenarioBatch:
    """``n_scenes`` LaneChange-v0 episodes with one config, stepped together (see the module docstring).

    :param config: the env's config
    :param n_scenes: number of scenes
    :param humans: the humans to keep (e.g. across a config change), one per scene; new ones by default
    """

    def __init__(self, config: LaneChangeConfig, n_scenes: int, humans: SimulatedHumans | None = None) -> None:
        self.config, self.n_scenes = config, n_scenes
        self.layout, self.weights = config.layout(), config.reward_weights()
        self.traffic = TrafficBatch(config, n_scenes)
        self.humans = humans or lane_change_humans(config, n_scenes)
        self.params = kernel_parameters(config)
        kinds = {"paper": k.PAPER_BASELINE, "mobil": k.MOBIL_BASELINE}
        self.baseline_kind = -1 if callable(config.baseline) else kinds[config.baseline]
        self.baseline = baseline_driver(config)
        n = n_scenes
        self.time, self.lane_changes = np.zeros(n), np.zeros(n, dtype=np.int64)
        self.episode_components = np.zeros((n, len(REWARD_TERMS)))
        # The route term (config key missed_route_penalty), in the reward and its components only where configured.
        self.route_term = config.missed_route_penalty > 0
        self.route, self.episode_route = np.zeros(n), np.zeros(n)
        self.observations = np.zeros((n, len(observation_fields(config.situation_observation))), dtype=np.float32)
        # The baseline distributions at the observations, as the kernels (or the callable baseline) give them.
        self.baseline_probs = np.zeros((n, N_ACTIONS))
        self.ego_lanes = np.zeros(n, dtype=np.int64)
        # The reference recommender's advice at the observations (config key reference_recommender), else None.
        self.reference = None if config.reference_recommender is None else RULES[config.reference_recommender]
        self.reference_actions = np.zeros(n, dtype=np.int64)
        # The last step: the outcome of what the humans executed, the reward terms (and their sum, last).
        self.outcome = np.zeros((n, 5), dtype=np.int64)  # applied, masked, refused, left allowed, right allowed
        self.costs = np.zeros((n, 2))
        self.components = np.zeros((n, len(REWARD_TERMS) + 1))
        self.terminated, self.truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)

    def reconfigured(self, config: LaneChangeConfig) -> ScenarioBatch:
        """The batch for ``config``: this one if unchanged, else a new one, with the same humans if it can.

        The humans (their generators, drift clocks, trust) are kept unless a compliance key changed.

        :param config: the new config
        :return: the batch to use
        """
        if config is self.config:
            return self
        return ScenarioBatch(config, self.n_scenes, self.humans if same_human(self.config, config) else None)

    def checked_baseline_probs(self, snapshot: TrafficSnapshot) -> np.ndarray:
        """The configured baseline's distribution at ``snapshot``, checked against the contract.

        Probabilities within the contract's tolerance are renormalized, so that e.g. float32 softmaxes can be
        sampled.

        :param snapshot: the state
        :return: probabilities over (left, keep, right), float64
        """
        where = "the baseline of LaneChangeEnv (config key 'baseline')"
        probs = check_baseline_probs(self.baseline(snapshot, self.layout), N_ACTIONS, where=where)
        return probs / probs.sum()

    # ----------------------------------------------------------------- reset
    def reset(self, scenes: list[int], rngs: list[np.random.Generator], seeds: list[int | None]) -> None:
        """Start new episodes in ``scenes``: their traffic from ``rngs``, their humans seeded by ``seeds``.

        A human is reseeded when its seed is not None or it has never drawn (see
        :meth:`SimulatedHumans.start_episodes`).

        :param scenes: the rows to reset, in increasing order
        :param rngs: the traffic generator of each
        :param seeds: the reset seed of each (None: the human's stream goes on)
        """
        rows = np.zeros(self.n_scenes, dtype=bool)
        for scene, rng in zip(scenes, rngs, strict=True):
            self.traffic.populate(scene, rng)
            rows[scene] = True
        self.time[rows], self.lane_changes[rows], self.episode_components[rows] = 0.0, 0, 0.0
        self.episode_route[rows] = 0.0
        self.terminated[rows] = self.truncated[rows] = False
        self._observe(rows, scenes)
        indices = np.flatnonzero(rows)
        self.humans.start_episodes(indices, self.baseline_probs[indices], seeds)

    # ----------------------------------------------------------------- step
    def decide(self, recommended: np.ndarray, rows: np.ndarray) -> None:
        """The first half of a step in ``rows``: the humans respond, the egos and the traffic decide.

        :param recommended: one recommendation per scene (the others' are ignored)
        :param rows: the scenes to step (bool mask)
        """
        indices = np.flatnonzero(rows)
        humans = self.humans
        humans.respond(indices, recommended[indices], self.observations[indices])
        traffic = self.traffic
        k.decide_egos(
            traffic.x, traffic.y, traffic.speed, traffic.target_lane, traffic.active, rows, humans.executed,
            self.params, self.outcome, self.costs,
        )  # fmt: skip
        self.lane_changes += rows & (self.outcome[:, 0] != KEEP)
        traffic.decide(self.time, rows)

    def advance(self, rows: np.ndarray, on_frame: Callable[[], Any] | None = None) -> None:
        """The second half of a step in ``rows``: simulate one decision period, score it, observe the result.

        :param rows: the scenes to step (as given to :meth:`decide`)
        :param on_frame: called after every simulation frame (e.g. to draw it); frames are simulated in one call
            without it
        """
        cfg, traffic = self.config, self.traffic
        if on_frame is None:
            traffic.step(cfg.frames_per_decision, rows)
        else:
            for _ in range(cfg.frames_per_decision):
                traffic.step(1, rows)
                on_frame()
        self.time[rows] += cfg.decision_period
        indices = np.flatnonzero(rows)
        self._observe(rows, indices.tolist(), score=True)
        crashed, reached = traffic.crashed[:, EGO], traffic.x[:, EGO] >= cfg.road_length
        if self.route_term:  # at the stop line in a lane that does not lead to the ego's destination
            self.route[rows] = np.where(reached & self._missed_route(slice(None)), -cfg.missed_route_penalty, 0.0)[rows]
            self.components[rows, -1] += self.route[rows]
            self.episode_route[rows] += self.route[rows]
        self.humans.transition(indices, self.baseline_probs[indices], self.components[indices, -1])
        self.episode_components[rows] += self.components[rows, : len(REWARD_TERMS)]
        terminated = crashed | reached
        truncated = ~terminated & (self.time >= cfg.time_limit_s - TIME_LIMIT_TOLERANCE)
        self.terminated[rows], self.truncated[rows] = terminated[rows], truncated[rows]

    def step(self, recommended: np.ndarray, rows: np.ndarray) -> None:
        """:meth:`decide` then :meth:`advance` (results in the arrays and :meth:`step_info`)."""
        self.decide(recommended, rows)
        self.advance(rows)

    def _observe(self, rows: np.ndarray, scenes: list[int], score: bool = False) -> None:
        """Observations, baseline probabilities, the reference's advice in ``rows`` (``scenes``; ``score``: rewards)."""
        traffic = self.traffic
        k.observe_rows(
            traffic.x, traffic.y, traffic.speed, traffic.target_lane, traffic.active, traffic.crashed, rows,
            self.params, score, self.costs, self.components, self.baseline_kind, self.observations,
            self.baseline_probs, self.ego_lanes,
        )  # fmt: skip
        if self.config.situation_observation:
            self._observe_situation(rows)
        if self.baseline_kind >= 0 and self.reference is None:
            return
        for scene in scenes:
            snapshot = traffic.snapshot(scene)
            if self.baseline_kind < 0:  # a Python callable: checked (the kernel baselines are exact by construction)
                self.baseline_probs[scene] = self.checked_baseline_probs(snapshot)
            if self.reference is not None:  # before an episode's end is reset: its terminal observation's advice
                self.reference_actions[scene] = self.reference(snapshot, self.layout)

    def _observe_situation(self, rows: np.ndarray) -> None:
        """The situation's entries of the observations in ``rows`` (``logic.SITUATION_OBSERVATION_FIELDS``).

        The destination (0 straight, 1 the right turn); the stopped vehicle's lane / (n_lanes - 1) and its distance
        ahead / virtual_distance (-1 and the bound where there is none, or once it is behind the ego); whether the
        on-ramp is flooded (0 or 1).
        """
        traffic, cfg = self.traffic, self.config
        ahead = (traffic.blocked_lane != NO_BLOCK) & (traffic.blocked_x > traffic.x[:, EGO])
        distance = np.where(ahead, (traffic.blocked_x - traffic.x[:, EGO]) / cfg.virtual_distance, OBSERVATION_BOUND)
        situation = np.stack([
            traffic.ego_destination == RIGHT_TURN,
            np.where(ahead, traffic.blocked_lane / max(cfg.lanes_count - 1, 1), -1.0),
            np.minimum(distance, OBSERVATION_BOUND),
            traffic.entrance_flooded,
        ], axis=1)  # fmt: skip
        self.observations[rows, OBSERVATION_SIZE:] = situation[rows]

    def _missed_route(self, index: Any) -> np.ndarray:
        """Whether the egos at ``index`` are in a lane that does not lead to their destination."""
        first_right = self.layout.n_lanes - self.layout.right_turn_lanes
        in_right_lanes = self.ego_lanes[index] >= first_right
        return in_right_lanes != (self.traffic.ego_destination[index] == RIGHT_TURN)

    # ----------------------------------------------------------------- infos
    def reset_info(self, scene: int) -> dict[str, Any]:
        """The reset info of ``scene``: the human's baseline probabilities and action."""
        return info_values(self.humans.reset_columns(scene))

    def reset_infos(self, rows: np.ndarray) -> dict[str, Any]:
        """The reset infos of ``rows`` batched as gymnasium's vector envs do (with ``_key`` masks)."""
        infos: dict[str, Any] = {}
        for key, value in self.humans.reset_columns(slice(None)).items():
            infos[key], infos[f"_{key}"] = _masked(value, rows, bool(rows.all())), rows.copy()
        return infos

    def step_info(self, scene: int) -> dict[str, Any]:
        """The step info of ``scene`` (see the README, LaneChange-v0, for the keys)."""
        return info_values(self._step_columns(scene))

    def step_info_list(self) -> list[dict[str, Any]]:
        """:meth:`step_info` of every scene, read from one set of columns (what the SB3 VecEnv hands on)."""
        ended = (self.terminated | self.truncated).tolist()
        columns = self._step_columns(slice(None), with_end=any(ended))
        rows = {key: _rows(value) for key, value in columns.items()}
        keys, step_keys = list(rows), [key for key in rows if key not in END_KEYS]
        return [{key: rows[key][i] for key in (keys if ended[i] else step_keys)} for i in range(self.n_scenes)]

    def step_infos(self, rows: np.ndarray, ended: np.ndarray | None = None) -> dict[str, Any]:
        """The step infos of ``rows`` batched as gymnasium's vector envs do (``_key`` masks; end keys in ``ended``).

        :param rows: the scenes whose step infos to give
        :param ended: the scenes whose episode ended (default: the terminated or truncated ones among ``rows``)
        :return: the batched infos
        """
        ended = rows & (self.terminated | self.truncated) if ended is None else ended
        infos: dict[str, Any] = {}
        if not rows.any():  # as gymnasium's: a key is there when some sub-env has it
            return infos
        masks = {False: (rows, bool(rows.all())), True: (ended, False)}
        for key, value in self._step_columns(slice(None), with_end=bool(ended.any())).items():
            mask, everywhere = masks[key in END_KEYS]
            infos[key], infos[f"_{key}"] = _masked(value, mask, everywhere), mask
        return infos

    def _step_columns(self, index: Any, with_end: bool | None = None) -> dict[str, Any]:
        """The step info's values at ``index`` (a scene, or a slice for all).

        The end keys come too if ``with_end`` (by default: if the scene's episode ended).
        """
        traffic, outcome, cfg = self.traffic, self.outcome[index], self.config
        position, time = traffic.x[index, EGO], self.time[index]
        allowed = np.stack([outcome[..., 3] != 0, np.ones_like(outcome[..., 3], dtype=bool), outcome[..., 4] != 0], -1)
        columns: dict[str, Any] = {
            "applied_action": outcome[..., 0],
            "action_masked": outcome[..., 1] != 0,
            "allowed_actions": allowed,
            "safety_refused": outcome[..., 2] != 0,
            "reward_components": self._components(self.components[index, :4], self.route[index]),
            "speed_kmh": traffic.speed[index, EGO] * MS_TO_KMH,
            "lane": self.ego_lanes[index],
            "position": position,
            "time": time,
            "crashed": traffic.crashed[index, EGO],
            **self.humans.step_columns(index),
        }
        if self.reference is not None:
            columns[NEXT_REFERENCE_ACTION] = self.reference_actions[index]
        if with_end is None:
            with_end = bool(self.terminated[index] or self.truncated[index])
        if with_end:
            with np.errstate(divide="ignore", invalid="ignore"):  # scenes not stepped yet are at time 0
                average_speed = MS_TO_KMH * position / time
            reached = position >= cfg.road_length
            columns.update(
                # A crashed or timed-out drive has no travel time: a short crash must not count as a fast trip.
                travel_time=np.where(reached, time, np.nan),
                average_speed_kmh=average_speed,
                lane_changes=self.lane_changes[index],
                reached_stop_line=reached,
                missed_route=self._missed_route(index),
                episode_reward_components=self._components(self.episode_components[index], self.episode_route[index]),
            )
        return columns

    def _components(self, terms: np.ndarray, route: Any) -> dict[str, Any]:
        """The reward's terms by name (the kernels' four, then ``route`` where configured)."""
        components = dict(zip(REWARD_TERMS, np.moveaxis(terms, -1, 0), strict=True))
        if self.route_term:
            components["route"] = route
        return components


#: The step info keys given only at an episode's end.
END_KEYS = (
    "travel_time",
    "average_speed_kmh",
    "lane_changes",
    "reached_stop_line",
    "missed_route",
    "episode_reward_components",
)


def _rows(value: Any) -> list[Any]:
    """A column of all scenes as one info value per scene, as :func:`~sb3_adherence.contract.info_values` gives it.

    Python scalars, rows of a copied array, dicts of floats: what one scene's ``info_values`` holds.
    """
    if isinstance(value, dict):
        items = {name: np.asarray(item, dtype=float).tolist() for name, item in value.items()}
        return [dict(zip(items, row, strict=True)) for row in zip(*items.values(), strict=True)]
    if value.ndim > 1:
        return list(value.copy())
    return value.tolist()


def _masked(value: Any, mask: np.ndarray, everywhere: bool) -> Any:
    """A batched info value with zeros outside ``mask`` (a dict gets its own ``_key`` masks), as gymnasium's.

    ``everywhere``: whether ``mask`` is all True (then the value is only copied).
    """
    if isinstance(value, dict):
        batched = {}
        for key, item in value.items():
            batched[key], batched[f"_{key}"] = _masked(item, mask, everywhere), mask
        return batched
    if everywhere:
        return value.copy()
    return np.where(mask.reshape(mask.shape + (1,) * (value.ndim - 1)), value, np.zeros((), dtype=value.dtype))
