"""Potential-based shaping of the missed-turn detour, for training on LaneChangeSituations-v0 only.

The detour (config key ``missed_route_penalty``) is paid once, at the stop line, for a drive that ends in a lane of
the other destination: the learner sees the value of a change toward its destination's lanes only after that reward
has been bootstrapped back through every decision between. Potential-based shaping (Ng, Harada & Russell 1999,
"Policy invariance under reward transformations") adds ``F = gamma * phi(s') - phi(s)`` to each reward, with the
potential

    phi(s) = -missed_route_penalty * (changes still to make to reach a lane of the destination) / (the most any drive
             needs)

so that each change toward the destination's lanes is rewarded when it is made and each away from them costs at
once. Over a drive the added rewards telescope to ``-phi(s_0)`` (plus ``gamma**T phi(s_T)`` for a drive cut by the
time limit, whose value the learner bootstraps), which no action changes: the optimal advice is the same, only the
delay of the signal goes. The adherence-mixed target mixes actions at the next state, whose potential does not depend
on them, so the same holds for AdherenceDQN.

It wraps the training env only: the learning curves and test episodes score the env's own reward.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_adherence.envs.lane_change.kinematics import OBS_EGO_LANE
from sb3_adherence.envs.lane_change.logic import lane_changes_to_destination, observation_fields

#: Where the ego's destination is in a LaneChangeSituations-v0 observation.
OBS_EGO_DESTINATION = observation_fields(True).index("ego_destination")


class RoutePotentialShaping(VecEnvWrapper):
    """A VecEnv whose rewards add the route potential's difference (module docstring): for training only.

    :param venv: the training env (LaneChange-v0's env class with ``situation_observation`` and a
        ``missed_route_penalty``)
    :param gamma: the learner's discount factor (the shaping keeps the optimal policy only with the learner's own)
    :raises ValueError: the env has no destination in its observation or no detour to shape
    """

    def __init__(self, venv: VecEnv, gamma: float) -> None:
        super().__init__(venv)
        config = venv.get_attr("config", [0])[0]
        if not config.situation_observation or config.missed_route_penalty <= 0:
            raise ValueError(
                f"RoutePotentialShaping shapes the missed-turn detour from the destination in the observation, but "
                f"this env has situation_observation {config.situation_observation} and missed_route_penalty "
                f"{config.missed_route_penalty}: use LaneChangeSituations-v0 (or set both keys in its config)."
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma is {gamma}: pass the learner's discount factor, in [0, 1].")
        self.gamma = gamma
        self._layout = layout = config.layout()
        # From the leftmost lane to the nearest right-turn lane, or from the rightmost to the nearest straight one.
        most_changes = max(layout.n_lanes - layout.right_turn_lanes, layout.right_turn_lanes)
        self.penalty_per_change = config.missed_route_penalty / most_changes
        self._potentials = np.zeros(self.num_envs)

    def potentials(self, observations: np.ndarray) -> np.ndarray:
        """The route potential of each observation (rows): minus the detour's share per change still to make.

        :param observations: LaneChangeSituations-v0 observations, shape (n, observation size)
        :return: shape (n,)
        """
        lanes = np.rint(observations[:, OBS_EGO_LANE] * (self._layout.n_lanes - 1))
        destinations = np.rint(observations[:, OBS_EGO_DESTINATION])
        changes = lane_changes_to_destination(lanes, destinations, self._layout.n_lanes, self._layout.right_turn_lanes)
        return -self.penalty_per_change * np.abs(changes)

    def reset(self) -> np.ndarray:
        """Reset the env; the potentials start at the first observations'."""
        observations = self.venv.reset()
        self._potentials = self.potentials(observations)
        return observations

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step the env; each reward gains ``gamma * phi(next) - phi(now)``.

        A drive that ended has potential 0 at its end (the detour is then in the reward), one cut by the time limit
        its last observation's (the learner bootstraps its value); the next drive starts from its first observation's.
        """
        observations, rewards, dones, infos = self.venv.step_wait()
        following = self.potentials(observations)
        next_potentials = following.copy()
        for i in np.flatnonzero(dones):
            last = infos[i]["terminal_observation"] if infos[i].get("TimeLimit.truncated", False) else None
            next_potentials[i] = 0.0 if last is None else self.potentials(np.asarray(last)[None])[0]
        shaped = rewards + self.gamma * next_potentials - self._potentials
        self._potentials = following
        return observations, shaped.astype(rewards.dtype), dones, infos
