"""Learning what to recommend from drives recorded without any recommendation (the driver alone).

A recorded drive of the driver alone still trains ``Q(x, executed action)``: every executed action is the
human's own choice, and the adherence-aware target needs no more than the executed action, the reward, the next
observation and the human's own choice there (see :mod:`.targets`). The compliance level the
recommender will face is not in such data; the user gives it.

- :func:`record_driver_drives` records such drives from any env that follows the info contract
  (:mod:`sb3_adherence.contract`) and whose human ignores recommendations (``theta = 0``);
- :class:`~sb3_adherence.adherence_dqn.dataset.OfflineDataset` holds them, checks them and saves them as an
  ``.npz`` file;
- :func:`learn_offline` puts them in the model's replay buffer and runs the model's own ``train()`` with the
  given theta and conservative weight, with no env interaction.

The driver never takes some actions in some situations (the paper's driver never changes lanes above its
congestion speed): their Q-values get no data, and the ``max`` of the target and the greedy recommendation read
them anyway. ``learn_offline(..., conservative_weight=alpha)`` adds the conservative penalty of CQL
(:func:`~sb3_adherence.adherence_dqn.targets.conservative_penalty`), which pushes those values below the ones the
data supports.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.utils import configure_logger, polyak_update
from stable_baselines3.common.vec_env import VecEnv

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBuffer
from sb3_adherence.adherence_dqn.checks import check_bool, check_non_negative_float, check_positive_int
from sb3_adherence.adherence_dqn.contextual import ContextualAdherenceDQN
from sb3_adherence.adherence_dqn.dataset import OfflineDataset, rows_text
from sb3_adherence.contract import (
    COMPLIANCE_PROBABILITY,
    check_baseline_probs,
    check_discrete_action_space,
    check_theta,
    parse_step_infos,
)

#: Reset-info key of the human's baseline distribution at the initial state. The contract does not require it
#: (LaneChange-v0 gives it); without it the first row of an episode holds the one-hot of the baseline action.
RESET_BASELINE_PROBS = "baseline_probs"


def record_driver_drives(env: gym.Env, n_episodes: int, seed: int | None = None) -> OfflineDataset:
    """Record ``n_episodes`` drives of the driver alone from an env that follows the info contract.

    The driver alone is the env's human ignoring every recommendation (``theta = 0``, as the benchmarks'
    baseline), so that every executed action is its own choice: e.g. ``gym.make("LaneChange-v0", theta=0.0)``
    or ``HumanComplianceWrapper(env, baseline_policy, theta=0.0)``. The recorder's recommendations are drawn at
    random so that a human who does follow them is caught at once; it checks every step and raises otherwise.

    :param env: a gymnasium env (not a VecEnv) with a Discrete action space whose step infos meet the contract
    :param n_episodes: the number of episodes, each played to its end (terminated or truncated)
    :param seed: episode ``i`` is reset with seed ``seed + i`` (``None``: unseeded)
    :return: the recorded drives
    """
    if isinstance(env, VecEnv):
        raise TypeError("record_driver_drives takes a gymnasium env, not a VecEnv: pass one env (e.g. gym.make(...)).")
    n_actions = check_discrete_action_space(env.action_space)
    n_episodes = check_positive_int(n_episodes, "n_episodes")
    recommendation_rng = np.random.default_rng(seed)
    rows: dict[str, list[Any]] = {name: [] for name in OfflineDataset.field_names()}
    for episode in range(n_episodes):
        observation, reset_info = env.reset(seed=None if seed is None else seed + episode)
        probs = reset_info.get(RESET_BASELINE_PROBS)
        if probs is not None:
            probs = check_baseline_probs(probs, n_actions, where=f"reset info[{RESET_BASELINE_PROBS!r}]")
        done, step = False, 0
        while not done:
            recommendation = int(recommendation_rng.integers(n_actions))
            next_observation, reward, terminated, truncated, info = env.step(recommendation)
            steps = parse_step_infos([info], n_actions)
            executed, baseline = int(steps.executed_actions[0]), int(steps.baseline_actions[0])
            if executed != baseline:
                probability = info.get(COMPLIANCE_PROBABILITY)
                at_step = "" if probability is None else f" (its compliance probability there: {probability:g})"
                raise ValueError(
                    f"Step {step} of episode {episode}: the human followed the recommendation {executed}, not its own "
                    f"choice {baseline}{at_step}: record_driver_drives needs a human who never follows one. theta=0 "
                    "gives one only with a constant compliance: a trust human keeps its trust at or above its floor "
                    "(0.05 by default for compliance='trust'), a drifting or contextual one moves from theta. Record "
                    "with gym.make('LaneChange-v0', theta=0.0) (compliance='constant', the default) or "
                    "HumanComplianceWrapper(env, baseline_policy, theta=0.0)."
                )
            if probs is None:
                probs = np.eye(n_actions)[baseline]
            row = {
                "observations": observation,
                "executed_actions": executed,
                "rewards": reward,
                "next_observations": next_observation,
                "terminated": bool(terminated),
                "truncated": bool(truncated and not terminated),
                "baseline_actions": baseline,
                "baseline_probs": probs,
                "next_baseline_actions": int(steps.next_baseline_actions[0]),
                "next_baseline_probs": steps.next_baseline_probs[0],
                "episode_ids": episode,
            }
            for name, value in row.items():
                rows[name].append(value)
            probs = steps.next_baseline_probs[0] if steps.has_probs[0] else None
            observation, done, step = next_observation, bool(terminated or truncated), step + 1
    dtypes = {"rewards": np.float32, "baseline_probs": np.float32, "next_baseline_probs": np.float32,
              "terminated": np.bool_, "truncated": np.bool_}
    for name in ("executed_actions", "baseline_actions", "next_baseline_actions", "episode_ids"):
        dtypes[name] = np.int64
    for name in ("observations", "next_observations"):
        dtypes[name] = env.observation_space.dtype
    return OfflineDataset(**{name: np.asarray(column, dtype=dtypes[name]) for name, column in rows.items()})


def _stored_observations(dataset: OfflineDataset, name: str, replay_buffer: AdherenceReplayBuffer) -> np.ndarray:
    """The dataset's ``name`` in the buffer's dtype, checked there: finite and within the observation space's bounds.

    :raises ValueError: naming the rows that are not
    """
    space = replay_buffer.observation_space
    with np.errstate(over="ignore"):  # an overflow is reported below, naming the rows
        observations = getattr(dataset, name).astype(replay_buffer.observations.dtype)
    n_rows = len(observations)
    flat = observations.reshape(n_rows, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if bad.any():
        raise ValueError(
            f"The dataset's {name} are not finite as {observations.dtype} (the model's observation dtype) at rows "
            f"{rows_text(bad)}."
        )
    if isinstance(space, spaces.Box):
        outside = ((flat < space.low.reshape(-1)) | (flat > space.high.reshape(-1))).any(axis=1)
        if outside.any():
            raise ValueError(
                f"The dataset's {name} lie outside the model's observation space {space} at rows {rows_text(outside)}: "
                "record the drives in the env the model was built for."
            )
    return observations


def add_to_replay_buffer(dataset: OfflineDataset, replay_buffer: AdherenceReplayBuffer) -> None:
    """Append the dataset's transitions to an adherence replay buffer (oldest data overwritten when it wraps).

    No recommendation was made in the recorded drives; each transition is stored with a recommendation equal to
    the human's own choice, the recommendation that changes nothing (and that the informative theta estimator
    would not count). Terminated steps are stored as done; truncated ones are not, so their target bootstraps.
    Every episode's last step that is not terminated is stored as a time limit, so that an n-step return stops there.

    :param dataset: the recorded drives
    :param replay_buffer: the buffer (the model's ``replay_buffer``)
    :raises ValueError: if the dataset does not fit the buffer (nothing is added then)
    """
    n_envs, n_rows = replay_buffer.n_envs, len(dataset)
    if n_envs > 1 and replay_buffer.n_steps > 1:
        raise ValueError(
            f"An n-step return (n_steps={replay_buffer.n_steps}) follows one env's column of the buffer, and a "
            f"dataset is spread over n_envs={n_envs} columns row by row: train offline with a model of one env."
        )
    if n_rows % n_envs:
        raise ValueError(
            f"The replay buffer has n_envs={n_envs} columns and the dataset {n_rows} transitions, not a multiple: "
            "train offline with a model of one env (its buffer then takes any number of transitions)."
        )
    n_slots = n_rows // n_envs
    if n_slots > replay_buffer.buffer_size:
        raise ValueError(
            f"The dataset has {n_rows} transitions and the replay buffer holds {replay_buffer.buffer_size * n_envs}: "
            "build the model with a larger buffer_size, or the buffer would drop part of the dataset."
        )
    obs_shape = replay_buffer.obs_shape
    if dataset.observations.shape[1:] != tuple(obs_shape):
        raise ValueError(
            f"The dataset's observations have shape {dataset.observations.shape[1:]}, the model's observation "
            f"space {tuple(obs_shape)}: record the drives in the env the model was built for."
        )
    if dataset.n_actions != replay_buffer.n_actions:
        raise ValueError(
            f"The dataset has {dataset.n_actions} actions, the model's action space {replay_buffer.n_actions}."
        )
    observations, next_observations = (
        _stored_observations(dataset, name, replay_buffer) for name in ("observations", "next_observations")
    )
    slots = (replay_buffer.pos + np.arange(n_slots)) % replay_buffer.buffer_size

    def put(buffer_array: np.ndarray, values: np.ndarray) -> None:
        buffer_array[slots] = values.reshape(n_slots, n_envs, *buffer_array.shape[2:])

    put(replay_buffer.observations, observations)
    put(replay_buffer.next_observations, next_observations)
    put(replay_buffer.actions, dataset.baseline_actions)
    put(replay_buffer.rewards, dataset.rewards)
    put(replay_buffer.dones, dataset.terminated)
    episode_ends = np.append(np.diff(dataset.episode_ids) != 0, True)
    put(replay_buffer.timeouts, episode_ends & ~dataset.terminated)
    put(replay_buffer.executed_actions, dataset.executed_actions)
    put(replay_buffer.baseline_actions, dataset.baseline_actions)
    put(replay_buffer.next_baseline_actions, dataset.next_baseline_actions)
    put(replay_buffer.next_baseline_probs, dataset.next_baseline_probs)
    end = replay_buffer.pos + n_slots
    replay_buffer.full = replay_buffer.full or end >= replay_buffer.buffer_size
    replay_buffer.pos = end % replay_buffer.buffer_size


def learn_offline(
    model: AdherenceDQN,
    dataset: OfflineDataset,
    gradient_steps: int,
    theta: float | None = None,
    conservative_weight: float = 0.0,
    batch_size: int | None = None,
    log_interval: int = 1000,
    tb_log_name: str = "AdherenceDQN_offline",
    add_dataset: bool = True,
) -> AdherenceDQN:
    """Train an AdherenceDQN on recorded drives of the driver alone, with no env interaction.

    The dataset is appended to the model's replay buffer (:func:`add_to_replay_buffer`; a second call adds it
    again, unless ``add_dataset=False``) and the model's own ``train()`` does the gradient steps, with the target
    network copied (``tau``) every ``model.target_update_interval`` gradient steps. The learning rate stays at its
    current value of the schedule. Afterwards ``model.learn(...)`` fine-tunes online from this start, with the
    recorded drives still in the buffer; ``save``/``load`` work as after ``learn``.

    :param model: the model, built for the env the recommender will be deployed in
    :param dataset: the recorded drives
    :param gradient_steps: number of gradient steps
    :param theta: the compliance level the recommender will face, used in the target (the recorded drives say
        nothing about it). ``None`` uses the model's fixed ``theta``; a model that estimates theta online needs it.
        It applies to these gradient steps only; the model's ``theta`` is unchanged afterwards.
    :param conservative_weight: weight ``alpha >= 0`` of the conservative penalty
        (:func:`~sb3_adherence.adherence_dqn.targets.conservative_penalty`) against the extrapolation to actions the
        driver never takes in a situation; 0 (default) is the plain adherence-aware target
    :param batch_size: minibatch size (default: the model's ``batch_size``)
    :param log_interval: write the logs (``train/...``, ``offline/...``) every this many gradient steps,
        at step ``model._n_updates``
    :param tb_log_name: the tensorboard run name (``<tb_log_name>_N`` under the model's ``tensorboard_log``)
    :param add_dataset: append the dataset to the buffer first; ``False`` trains on the buffer as it is, e.g. to go
        on after an earlier call with the same dataset (evaluating in between) without storing a second copy
    :return: the model
    """
    if not isinstance(model, AdherenceDQN):
        raise TypeError(
            f"learn_offline trains an AdherenceDQN, got {type(model).__name__}: a Q indexed by the recommendation "
            "learns nothing about recommendations from drives without any."
        )
    if isinstance(model, ContextualAdherenceDQN):
        raise ValueError(
            "learn_offline needs an AdherenceDQN with one constant theta: a ContextualAdherenceDQN learns theta(x, u) "
            "from steps where a recommendation differed from the human's own choice, and the recorded drives have none."
        )
    if theta is None:
        if model.theta is None:
            raise ValueError(
                "The recorded drives hold no information about compliance: pass theta=<the compliance level the "
                "recommender will face>, or build the model with a fixed theta."
            )
        theta = model.theta
    # Every argument is checked before anything is added to the buffer.
    if not isinstance(dataset, OfflineDataset):
        raise TypeError(
            f"dataset must be an OfflineDataset, got {type(dataset).__name__}: read a file with "
            "OfflineDataset.load(path), or build one with OfflineDataset(**arrays)."
        )
    theta = check_theta(theta)
    gradient_steps = check_positive_int(gradient_steps, "gradient_steps")
    conservative_weight = check_non_negative_float(conservative_weight, "conservative_weight")
    batch_size = model.batch_size if batch_size is None else check_positive_int(batch_size, "batch_size")
    log_interval = check_positive_int(log_interval, "log_interval")
    if not isinstance(tb_log_name, str):
        raise TypeError(f"tb_log_name must be a string, got {tb_log_name!r}.")
    if not isinstance(model.observation_space, spaces.Box):
        raise ValueError(f"learn_offline needs a Box observation space, got {model.observation_space}.")
    if check_bool(add_dataset, "add_dataset"):
        add_to_replay_buffer(dataset, model.replay_buffer)
    elif model.replay_buffer.size() == 0:
        raise ValueError("add_dataset=False trains on the replay buffer, and it is empty: add the dataset first.")
    if not model._custom_logger:  # as in learn(): a logger given by set_logger is kept
        model._logger = configure_logger(model.verbose, model.tensorboard_log, tb_log_name, reset_num_timesteps=True)
    target_interval = max(model.target_update_interval, 1)
    done = 0
    while done < gradient_steps:
        # Train up to the next target-network copy, log dump or the end, whichever comes first.
        chunk = min(target_interval - done % target_interval, log_interval - done % log_interval, gradient_steps - done)
        model.train(chunk, batch_size, theta=theta, conservative_weight=conservative_weight)
        done += chunk
        if done % target_interval == 0:
            polyak_update(model.q_net.parameters(), model.q_net_target.parameters(), model.tau)
            polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)
        if done % log_interval == 0 or done == gradient_steps:
            model.logger.record("offline/gradient_steps", done)
            model.logger.record("offline/theta", theta)
            model.logger.record("offline/conservative_weight", conservative_weight)
            model.logger.record("offline/transitions", len(dataset))
            model.logger.dump(step=model._n_updates)
    return model
