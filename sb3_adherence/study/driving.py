"""LaneChange-v0 driven by a person: the env whose human executes what it is told, what the page draws of it.

In a study the person is the human: the env is made with ``theta = 1`` (its own simulated human executes every
action it is given) and stepped with the person's action. :class:`PersonDrivenEnv` hides that inner human from
the adherence contract, so a :class:`~sb3_adherence.HumanComplianceWrapper` can put a fitted human in front of it
(:func:`sb3_adherence.study.fit.fitted_human_env`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_adherence.contract import (
    BASELINE_ACTION,
    BASELINE_PROBS,
    COMPLIANCE_PROBABILITY,
    EXECUTED_ACTION,
    NEXT_BASELINE_ACTION,
    NEXT_BASELINE_PROBS,
    RECOMMENDED_ACTION,
    SIMULATED_HUMAN,
)
from sb3_adherence.envs.lane_change.config import MS_TO_KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.kinematics import VEHICLE_LENGTH, VEHICLE_WIDTH
from sb3_adherence.envs.lane_change.logic import lane_change_allowed
from sb3_adherence.envs.lane_change.traffic import EXIT_DISTANCE

_HUMAN_INFO_KEYS = (
    RECOMMENDED_ACTION, BASELINE_ACTION, EXECUTED_ACTION, NEXT_BASELINE_ACTION, NEXT_BASELINE_PROBS,
    COMPLIANCE_PROBABILITY, BASELINE_PROBS,
)  # fmt: skip
#: What the fit reads of a situation, logged with every decision (see :func:`situation`).
SITUATION_FIELDS = ("ego_speed_kmh", "allowed_left", "allowed_right")


class PersonDrivenEnv(gym.Wrapper):
    """LaneChange-v0 whose own human executes every action (``theta = 1``), without that human's info fields.

    ``step(action)`` drives the action (the person's); the road and the safety module may still turn a change
    into keep (``info["applied_action"]``).

    :param config: a config with ``theta = 1`` and constant compliance (as :class:`~.spec.StudySpec` makes it)
    """

    def __init__(self, config: LaneChangeConfig) -> None:
        if config.theta != 1.0 or config.compliance != "constant":
            raise ValueError("PersonDrivenEnv needs theta=1.0 and compliance='constant': the person is the human.")
        super().__init__(gym.make("LaneChange-v0", config=config).unwrapped)
        self.metadata = {key: value for key, value in self.env.metadata.items() if key != SIMULATED_HUMAN}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Reset the env (the seed fixes the traffic)."""
        observation, info = self.env.reset(seed=seed, options=options)
        return observation, _without_human(info)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Drive ``action`` for one decision period."""
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, _without_human(info)


def _without_human(info: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in info.items() if key not in _HUMAN_INFO_KEYS}


def situation(env: gym.Env) -> dict[str, Any]:
    """What the fit reads of the current state: the ego's speed and whether the road allows each change.

    :param env: a LaneChange-v0 env (wrapped or not)
    :return: ``{field: value}`` for :data:`SITUATION_FIELDS`
    """
    lane_change = env.unwrapped
    snapshot = lane_change.snapshot()
    left, right = lane_change_allowed(snapshot, lane_change.layout)
    return {"ego_speed_kmh": float(snapshot.ego_speed * MS_TO_KMH), "allowed_left": left, "allowed_right": right}


def road(config: LaneChangeConfig) -> dict[str, Any]:
    """The road's geometry as the page draws it (sent once per session)."""
    keys = ("lanes_count", "lane_width", "road_length", "solid_zone_length", "right_turn_lanes",
            "entrance_upstream_length", "merge_zone_start", "merge_zone_end", "speed_limit_kmh")  # fmt: skip
    sizes = {"exit_distance": EXIT_DISTANCE, "vehicle_length": VEHICLE_LENGTH, "vehicle_width": VEHICLE_WIDTH}
    return {**{key: config[key] for key in keys}, **sizes}


def scene(env: gym.Env) -> dict[str, Any]:
    """The current frame as plain values for the page's canvas (the renderer's :class:`FrameState`).

    :param env: a LaneChange-v0 env
    :return: vehicles (x, lateral, heading, destination, crashed; the ego first), time, ego speed and lane
    """
    state = env.unwrapped.frame_state()
    rounded = {name: np.round(getattr(state, name), 2).tolist() for name in ("x", "lateral", "heading")}
    return {
        **rounded,
        "destinations": state.destinations.astype(int).tolist(),
        "crashed": state.crashed.astype(bool).tolist(),
        "ego": int(state.ego_index),
        "time": round(float(state.time), 2),
        "ego_speed_kmh": round(float(state.ego_speed * MS_TO_KMH), 1),
        "ego_lane": int(state.ego_lane),
    }
