"""Optuna search space of AdherenceDQN for rl_zoo3's ``-optimize`` (registered by :mod:`sb3_adherence.zoo`).

The sampler draws raw values (what Optuna stores in the study) and :func:`convert_adherence_dqn_params` turns them
into constructor keyword arguments; rl_zoo3 applies the same converter to a stored trial's params with
``--trial-id`` (or to the best trial), so the two must agree on the raw names.
"""

from __future__ import annotations

from typing import Any

import optuna
from torch import nn

#: Network shapes by name (Optuna stores the name; the paper's net is one hidden layer of 128).
NET_ARCHS: dict[str, list[int]] = {
    "paper": [128],
    "small": [64, 64],
    "medium": [128, 128],
    "big": [256, 256],
}

ACTIVATION_FNS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}

#: ``"linear"`` is SB3's schedule over ``exploration_fraction`` of training; ``"episode_decay"`` multiplies epsilon
#: by ``exploration_decay`` after every episode (the paper's schedule).
EXPLORATION_SCHEDULES = ("linear", "episode_decay")


def sample_adherence_dqn_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Sample AdherenceDQN hyperparameters (rl_zoo3's sampler signature).

    :param trial: the Optuna trial to draw from
    :param n_actions: passed by rl_zoo3 for action noise; unused (actions are discrete)
    :param n_envs: number of training envs; ``gradient_steps`` is scaled by it to keep one update per transition
    :param additional_args: rl_zoo3's extra arguments (HER settings); unused, AdherenceDQN has its own buffer
    :return: keyword arguments for :class:`sb3_adherence.AdherenceDQN`
    """
    trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True)
    trial.suggest_float("one_minus_gamma", 0.005, 0.1, log=True)  # gamma in [0.9, 0.995]
    trial.suggest_int("batch_size_pow", 5, 8)  # 32 to 256
    trial.suggest_categorical("buffer_size", [10_000, 50_000, 100_000, 300_000])
    trial.suggest_int("train_freq", 1, 8)
    trial.suggest_int("target_update_interval", 100, 10_000, log=True)
    trial.suggest_float("exploration_final_eps", 0.001, 0.2, log=True)
    if trial.suggest_categorical("exploration_schedule", EXPLORATION_SCHEDULES) == "linear":
        trial.suggest_float("exploration_fraction", 0.05, 0.5)
    else:
        trial.suggest_float("exploration_decay", 0.95, 0.999)
    trial.suggest_categorical("net_arch", list(NET_ARCHS))
    trial.suggest_categorical("activation_fn", list(ACTIVATION_FNS))
    # None: the expectation over the human's choice where the env gives its probabilities, else the sampled action.
    trial.suggest_categorical("baseline_target", [None, "sampled"])
    # 1.0 is the plain running mean; below 1 the estimate tracks a drifting theta over ~1 / (1 - f) steps.
    trial.suggest_categorical("theta_forgetting", [1.0, 0.9999, 0.999, 0.99])
    # rl_zoo3 rebuilds a stored trial with the converter alone (--trial-id), so nothing may be added here:
    # gradient_steps = train_freq is one gradient step per vectorized env step, whatever n_envs.
    return convert_adherence_dqn_params(trial.params)


def convert_adherence_dqn_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """Turn raw sampled values (a trial's ``params``) into AdherenceDQN keyword arguments.

    :param sampled_params: the values drawn by :func:`sample_adherence_dqn_params`
    :return: keyword arguments for :class:`sb3_adherence.AdherenceDQN`
    """
    hyperparams = {
        "learning_rate": sampled_params["learning_rate"],
        "gamma": 1.0 - sampled_params["one_minus_gamma"],
        "batch_size": 2 ** sampled_params["batch_size_pow"],
        "buffer_size": sampled_params["buffer_size"],
        "train_freq": sampled_params["train_freq"],
        "gradient_steps": sampled_params["train_freq"],
        "target_update_interval": sampled_params["target_update_interval"],
        "exploration_final_eps": sampled_params["exploration_final_eps"],
        # Explicit None, so that an exploration_decay in the YAML file does not override a linear schedule.
        "exploration_decay": None,
        "policy_kwargs": {
            "net_arch": NET_ARCHS[sampled_params["net_arch"]],
            "activation_fn": ACTIVATION_FNS[sampled_params["activation_fn"]],
        },
        "baseline_target": sampled_params["baseline_target"],
        "theta_forgetting": sampled_params["theta_forgetting"],
    }
    if sampled_params["exploration_schedule"] == "linear":
        hyperparams["exploration_fraction"] = sampled_params["exploration_fraction"]
    else:
        hyperparams["exploration_decay"] = sampled_params["exploration_decay"]
    return hyperparams
