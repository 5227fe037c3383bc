"""The algorithm variants tried by ``benchmarks.algorithm_variants``, which its pre-registered selection did not choose.

- :class:`AdherenceDQNVariant`: AdherenceDQN with double Q (``double_q``), informative exploration
  (``exploration="informative"``), exploration around a reference rule (``exploration="reference"``), the value of
  following a reference rule (``next_recommendation="reference"``), a time-to-collision shield on its
  recommendations (``shield_time_to_collision``), one against changes away from the destination's lanes
  (``keep_to_destination``) and the squared TD error as its loss (``td_loss="mse"``);
- :class:`DoubleDQN`: SB3's DQN with the double-Q target, the regular-DQN counterpart of ``double_q``;
- :func:`algorithm_class`: the class a benchmark method's overrides name.

Double Q (van Hasselt, Guez, Silver, "Deep Reinforcement Learning with Double Q-learning", AAAI 2016): DQN's
target values the next state as ``max_a Q_target(x', a)``, so the same noisy estimates pick the action and value
it and the target is biased upwards. Double Q picks with the online network and values with the target network::

    y = r + gamma * (1 - done) * Q_target(x', argmax_a Q(x', a))

In AdherenceDQN's target (:mod:`sb3_adherence.adherence_dqn.targets`) this is ``Q_select = Q``, the online network.

The value of following a reference rule (``next_recommendation="reference"``): the target's next recommendation is
not the greedy one but what a rule that needs no learning recommends at x' (the step info's
``next_reference_action``, :mod:`sb3_adherence.contract`)::

    y = r + gamma * (1 - done) * [theta * Q_target(x', rule(x')) + (1 - theta) * B(x')]

so Q is the value of executing an action now and following the rule's advice from then on (policy evaluation,
with no max to overestimate), and acting greedily on it is one step of policy improvement over the rule: what the
rollout planner (``sb3_adherence.envs.lane_change.planner``) does with the true simulator, learnt from experience.

The squared TD error (``td_loss="mse"``): DQN's Huber loss is a robust regression, whose minimizer over a state's
sampled targets lies between their median and their mean; where a rare large cost follows an action (a crash or a
missed turn's detour, 3 to 10 times the normalized rewards' scale against ordinary steps' 0.05), Huber's Q is
above the expected return it is meant to estimate. The squared error's minimizer is the mean.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.dqn.policies import DQNPolicy
from torch.nn import functional as F

from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN
from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBufferSamples
from sb3_adherence.adherence_dqn.checks import check_bool
from sb3_adherence.adherence_dqn.targets import gradient_step
from sb3_adherence.contract import AdherenceSteps, parse_reference_actions
from sb3_adherence.envs.lane_change.kinematics import OBS_EGO_LANE, OBS_EGO_SPEED, OBS_FIRST_KEY_VEHICLE, VEHICLE_LENGTH
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT, lane_changes_to_destination
from sb3_adherence.envs.lane_change.recommenders import closing_within
from sb3_adherence.envs.lane_change.shaping import OBS_EGO_DESTINATION

EXPLORATIONS = ("uniform", "informative", "reference")
#: What the target's next recommendation is: the greedy one (DQN's) or the reference rule's.
NEXT_RECOMMENDATIONS = ("greedy", "reference")
#: The regression loss of the Q-values on their targets: DQN's Huber loss or the squared error.
TD_LOSSES = {"huber": F.smooth_l1_loss, "mse": F.mse_loss}
#: The keyword arguments of AdherenceDQNVariant that AdherenceDQN does not have.
VARIANT_OPTIONS = frozenset(
    {"double_q", "exploration", "next_recommendation", "shield_time_to_collision", "keep_to_destination", "td_loss"}
)


class AdherenceDQNVariant(AdherenceDQN):
    """AdherenceDQN with the options the selection did not choose; every other parameter is AdherenceDQN's.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param double_q: pick the next state's recommendation with the online network and value it with the target
        network (double Q) instead of ``max_a Q_target(x', a)``; :class:`DoubleDQN` is the same change to DQN
    :param exploration: how an exploratory recommendation is drawn while collecting experience:
        ``"uniform"`` (DQN's epsilon-greedy) or ``"informative"``: uniformly among the actions other than the
        human's own choice at that step (the last step's ``next_baseline_action``; uniform at an episode's first
        step, where it is not known yet). Recommending the human's own choice teaches nothing about the
        compliance level, and the human executes it anyway. ``"reference"``: the recommendation that is not
        random is the reference rule's (the last step's ``next_reference_action``, as for ``next_recommendation``)
        instead of the greedy one, so that the experience is of the rule's drives with random deviations; with
        ``next_recommendation="reference"`` Q is then the rule's value learnt where the rule drives (epsilon-greedy
        at an episode's first step, where the rule's advice is not known yet)
    :param next_recommendation: the recommendation at the next state in the target: ``"greedy"`` (DQN's) or
        ``"reference"``, the advice of a reference rule there, which every step's info must then carry
        (``next_reference_action``; LaneChangeEnv's config key ``reference_recommender``): Q is then the value of
        following that rule from the next state on (see the module docstring); not with ``double_q``
    :param shield_time_to_collision: above 0, no recommendation (greedy, exploratory or in the warm-up) is a change
        toward a leader the ego would reach within this many seconds: such a change becomes keep before the env
        sees it (the rule ``destination_outer_lane_ttc``'s check at 1 s, read from the observation's key vehicles:
        LaneChange-v0's observation, whose env config must be readable as ``env.get_attr("config")``)
    :param keep_to_destination: no recommendation is a change that leaves the ego more lane changes from its
        destination's lanes than before (out of them, or away from them): it becomes keep, as the shield's do
        (LaneChangeSituations-v0's observation, with the destination: ``situation_observation``)
    :param td_loss: the loss of the Q-values on their targets, a key of :data:`TD_LOSSES`: ``"huber"`` (DQN's) or
        ``"mse"``, the squared error (see the module docstring)
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    :param kwargs: the keyword arguments of :class:`~sb3_adherence.AdherenceDQN`
    """

    def __init__(
        self,
        policy: str | type[DQNPolicy],
        env: GymEnv | str,
        *,
        double_q: bool = False,
        exploration: str = "uniform",
        next_recommendation: str = "greedy",
        shield_time_to_collision: float = 0.0,
        keep_to_destination: bool = False,
        td_loss: str = "huber",
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if exploration not in EXPLORATIONS:
            raise ValueError(f"exploration must be one of {EXPLORATIONS}, got {exploration!r}.")
        if next_recommendation not in NEXT_RECOMMENDATIONS:
            raise ValueError(f"next_recommendation must be one of {NEXT_RECOMMENDATIONS}, got {next_recommendation!r}.")
        if td_loss not in TD_LOSSES:
            raise ValueError(f"td_loss must be one of {sorted(TD_LOSSES)}, got {td_loss!r}.")
        double_q = check_bool(double_q, "double_q")
        if double_q and next_recommendation == "reference":
            raise ValueError(
                "double_q picks the next recommendation with the online network, next_recommendation='reference' "
                "takes the reference rule's: choose one."
            )
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        self.double_q = double_q
        self.exploration = exploration
        self.next_recommendation = next_recommendation
        self.td_loss = td_loss
        if next_recommendation == "reference":
            # A new dict: SB3 keeps the caller's, which may be reused for another model.
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "require_reference_actions": True}
        # The human's own choice and the reference rule's advice at each env's current observation, -1 where unknown
        # (informative and reference exploration).
        self._next_baseline_actions: np.ndarray | None = None
        self._next_reference_actions: np.ndarray | None = None
        if not (np.isfinite(shield_time_to_collision) and shield_time_to_collision >= 0):
            raise ValueError(f"shield_time_to_collision is {shield_time_to_collision!r}: give seconds >= 0 (0: none).")
        self.shield_time_to_collision = float(shield_time_to_collision)
        # The observation's scales [m, m/s] (LaneChange-v0's config), read once: the shield needs them in metres.
        self._shield_scales: tuple[float, float] | None = None
        self.keep_to_destination = check_bool(keep_to_destination, "keep_to_destination")
        if self.shield_time_to_collision > 0 or self.keep_to_destination:
            config = self.env.get_attr("config", [0])[0]
        if self.shield_time_to_collision > 0:
            self._shield_scales = (config.virtual_distance, config.speed_limit)
        # The freeway's lanes and right-turn lanes, read once (None: no such check).
        self._destination_layout: tuple[int, int] | None = None
        if self.keep_to_destination:
            if not config.situation_observation:
                raise ValueError(
                    "keep_to_destination reads the destination from the observation, but this env has "
                    "situation_observation False: use LaneChangeSituations-v0 (or set that config key)."
                )
            layout = config.layout()
            self._destination_layout = (layout.n_lanes, layout.right_turn_lanes)
        if _init_setup_model:
            self._setup_model()

    @property
    def shielding(self) -> bool:
        """Whether any recommendation can be refused (:attr:`shield_time_to_collision`, :attr:`keep_to_destination`)."""
        return self._shield_scales is not None or self._destination_layout is not None

    def shielded_actions(self, observations: np.ndarray) -> np.ndarray:
        """Which recommendations the shields refuse at each observation: shape (n, 3), True for a refused change.

        Refused: a change toward a leader the ego would reach within :attr:`shield_time_to_collision`, and with
        :attr:`keep_to_destination` a change that leaves more lane changes to the destination's lanes (keep never is).

        :param observations: LaneChange-v0 observations, shape (n, observation size)
        """
        refused = np.zeros((len(observations), 3), dtype=bool)
        if self._destination_layout is not None:
            n_lanes, right_turn_lanes = self._destination_layout
            lanes = np.rint(observations[:, OBS_EGO_LANE] * (n_lanes - 1))
            destinations = np.rint(observations[:, OBS_EGO_DESTINATION])
            changes = np.abs(lane_changes_to_destination(lanes, destinations, n_lanes, right_turn_lanes))
            for action, step in ((LEFT, -1), (RIGHT, 1)):
                after = np.abs(lane_changes_to_destination(lanes + step, destinations, n_lanes, right_turn_lanes))
                refused[:, action] = after > changes
        if self._shield_scales is None:
            return refused
        virtual_distance, speed_limit = self._shield_scales
        ego_speed = observations[:, OBS_EGO_SPEED] * speed_limit
        for action, leader in ((LEFT, 1), (RIGHT, 3)):  # the rows of KEY_VEHICLE_NAMES: left and right leaders
            first = OBS_FIRST_KEY_VEHICLE + 3 * leader
            gap = observations[:, first] * virtual_distance - VEHICLE_LENGTH
            closing = ego_speed - observations[:, first + 1] * speed_limit
            refused[:, action] |= closing_within(gap, closing, self.shield_time_to_collision)
        return refused

    def shielded(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``actions`` with each change the shield refuses (:meth:`shielded_actions`) replaced by keep.

        :param observations: LaneChange-v0 observations, one row per action
        :param actions: recommendations (0 left, 1 keep, 2 right)
        """
        if not self.shielding:
            return actions
        actions = np.array(actions)
        refused = self.shielded_actions(np.asarray(observations).reshape(len(actions), -1))
        return np.where(refused[np.arange(len(actions)), actions], KEEP, actions)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]:  # fmt: skip
        """DQN's prediction (epsilon-greedy unless ``deterministic``), through :meth:`shielded`."""
        actions, state = super().predict(observation, state, episode_start, deterministic)
        if not self.shielding:
            return actions, state
        single = np.ndim(actions) == 0
        shown = self.shielded(observation, np.atleast_1d(actions))
        return (shown[0] if single else shown), state

    def _td_loss(self, q_values: th.Tensor, target_q_values: th.Tensor) -> th.Tensor:
        """The loss named by ``td_loss``: DQN's Huber loss or the squared error."""
        return TD_LOSSES[self.td_loss](q_values, target_q_values)

    def _excluded_save_params(self) -> list[str]:
        # Belongs to the env's current step, not to the model.
        return [*super()._excluded_save_params(), "_next_baseline_actions", "_next_reference_actions"]

    def _selecting_q_values(self, replay_data: AdherenceReplayBufferSamples, next_q_values: th.Tensor) -> th.Tensor:
        if self.next_recommendation == "reference":  # a one-hot row: its argmax is the rule's recommendation
            return F.one_hot(replay_data.next_reference_actions[:, 0], next_q_values.shape[1]).to(next_q_values)
        selecting = self.q_net(replay_data.next_observations) if self.double_q else next_q_values
        if not self.shielding:
            return selecting
        # The next recommendation is never a change the shield refuses: the max is over the others.
        refused = self.shielded_actions(replay_data.next_observations.cpu().numpy())
        return selecting.masked_fill(th.as_tensor(refused, device=selecting.device), -th.inf)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        if reset_num_timesteps:
            self._next_baseline_actions = self._next_reference_actions = None  # the env is reset
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    def _observe_steps(self, steps: AdherenceSteps, dones: np.ndarray) -> None:
        super()._observe_steps(steps, dones)
        # After an episode's end, next_baseline_action refers to the terminal observation, not to the reset one.
        self._next_baseline_actions = np.where(dones, -1, steps.next_baseline_actions)

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.exploration == "reference":  # as next_baseline_action, the advice at the terminal observation
            self._next_reference_actions = np.where(dones, -1, parse_reference_actions(infos, self.action_space.n))

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        actions, _ = self._explored_action(learning_starts, action_noise, n_envs)
        actions = self.shielded(self._last_obs, actions)  # the warm-up's random actions too
        return actions, actions

    def _explored_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        known = self._next_reference_actions if self.exploration == "reference" else self._next_baseline_actions
        if self.exploration == "uniform" or known is None:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        # Epsilon-greedy as in DQN.predict (every action random before learning_starts, as in SB3), but either the
        # action that is not random is the rule's where known (reference), or a random recommendation is one of the
        # n - 1 actions the human would not take anyway, where that choice is known (informative).
        epsilon = 1.0 if self.num_timesteps < learning_starts else self.exploration_rate
        greedy_actions, _ = self.predict(self._last_obs, deterministic=True)
        n_actions = int(self.action_space.n)
        if self.exploration == "reference":
            random_actions = np.random.randint(n_actions, size=n_envs)
            chosen_actions = np.where(known >= 0, known, greedy_actions)
        else:  # the draws in this order, as the runs of informative exploration made them
            other_actions = (known + np.random.randint(1, n_actions, size=n_envs)) % n_actions
            random_actions = np.where(known >= 0, other_actions, np.random.randint(n_actions, size=n_envs))
            chosen_actions = greedy_actions
        actions = np.where(np.random.rand(n_envs) < epsilon, random_actions, chosen_actions)
        return actions, actions


class DoubleDQN(DQN):
    """SB3's DQN with the double-Q target; every parameter is DQN's, with the same meaning (see ``DQN``)."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Do ``gradient_steps`` gradient steps on the double-Q target.

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            # gamma ** n with n-step replay (DQN's n_steps), gamma otherwise.
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            with th.no_grad():
                greedy_actions = self.q_net(replay_data.next_observations).argmax(dim=1, keepdim=True)
                next_values = th.gather(self.q_net_target(replay_data.next_observations), dim=1, index=greedy_actions)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_values
            q_values = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
            losses.append(gradient_step(self, F.smooth_l1_loss(q_values, target_q_values)))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))


def algorithm_class(algo: str, kwargs: dict[str, Any]) -> type[DQN]:
    """The class of a benchmark method's algorithm; pops from ``kwargs`` the keys that chose it.

    The benchmarks' methods (``benchmarks.runner.specs.METHODS``) name their options by the keys they had when they were
    arguments of AdherenceDQN itself: ``("double_q", True)``, ``("exploration", "informative")``,
    ``("compliance_model", "contextual")`` (and ``compliance_model_kwargs`` in ``compliance_drift.py``). Those
    overrides are hashed into the fingerprints of the committed run cache (``benchmarks/results/runs/``), so they
    keep their names and this function maps them to the classes that now hold the options.

    :param algo: ``"dqn"`` or ``"adherence_dqn"`` (a method's ``algo``)
    :param kwargs: the run's algorithm keyword arguments; ``double_q`` of ``dqn``, ``compliance_model`` and
        ``compliance_model_kwargs`` are popped (the latter becomes ``compliance_net_kwargs``)
    :return: DQN or DoubleDQN for ``dqn``; AdherenceDQN, AdherenceDQNVariant or ContextualAdherenceDQN otherwise
    """
    if algo == "dqn":
        return DoubleDQN if check_bool(kwargs.pop("double_q", False), "double_q") else DQN
    if algo != "adherence_dqn":
        raise ValueError(f"algo must be 'dqn' or 'adherence_dqn', got {algo!r}.")
    compliance_model = kwargs.pop("compliance_model", "constant")
    net_kwargs = kwargs.pop("compliance_model_kwargs", None)
    variant_options = sorted(VARIANT_OPTIONS & set(kwargs))
    if compliance_model == "contextual":
        if variant_options:
            raise ValueError(f"{variant_options} are options of AdherenceDQNVariant, not of ContextualAdherenceDQN.")
        if net_kwargs is not None:
            kwargs["compliance_net_kwargs"] = net_kwargs
        return ContextualAdherenceDQN
    if compliance_model != "constant":
        raise ValueError(f"compliance_model must be 'constant' or 'contextual', got {compliance_model!r}.")
    if net_kwargs is not None:
        raise ValueError("compliance_model_kwargs configure the contextual model: add compliance_model='contextual'.")
    return AdherenceDQNVariant if variant_options else AdherenceDQN
