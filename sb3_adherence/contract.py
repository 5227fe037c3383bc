"""The info contract between an environment with a partially compliant human and AdherenceDQN.

Every ``step`` of such an environment returns, in its ``info`` dict:

- ``recommended_action``: the action the agent recommended (the action passed to ``step``);
- ``baseline_action``: the human's own choice at this step's state;
- ``executed_action``: the action the human actually took (the recommendation if it complied, else its own
  choice). An env that may still override it (no lane there, a safety system) treats the override as part of
  the dynamics of that action and reports it under a key of its own;
- ``next_baseline_action``: the human's own choice at the returned observation
  (also on the last step of an episode, where it refers to the terminal observation);
- ``next_baseline_probs`` (optional): the human's baseline distribution over the actions
  at the returned observation;
- ``compliance_probability`` (optional): the probability with which the human followed this step's
  recommendation, theta(x, u) at this step (the simulated humans report it, so evaluations can check estimates;
  AdherenceDQN does not read it);
- ``next_reference_action`` (optional): the recommendation of a reference recommender (a rule that needs no
  learning) at the returned observation, also on the last step; a learner that values following that rule from
  the next state on reads it (``require_reference_actions`` of the replay buffer), AdherenceDQN does not.

An env whose human chooses at the first state too (LaneChange-v0) reports that choice in its ``reset`` info:
``baseline_action`` (the human's own choice at the first observation) and ``baseline_probs`` (its distribution
there); the wrapper leaves the reset info to the wrapped env.

This module is the one place that names these keys and checks them.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

RECOMMENDED_ACTION = "recommended_action"
BASELINE_ACTION = "baseline_action"
EXECUTED_ACTION = "executed_action"
NEXT_BASELINE_ACTION = "next_baseline_action"
NEXT_BASELINE_PROBS = "next_baseline_probs"
COMPLIANCE_PROBABILITY = "compliance_probability"
BASELINE_PROBS = "baseline_probs"
NEXT_REFERENCE_ACTION = "next_reference_action"

#: The metadata key of an env that already has a simulated human in the loop; its value says how to set that
#: human's compliance (a second human would make each follow only part of the time).
SIMULATED_HUMAN = "simulated_human"

REQUIRED_KEYS = (RECOMMENDED_ACTION, BASELINE_ACTION, EXECUTED_ACTION, NEXT_BASELINE_ACTION)

#: Tolerance on the sum of ``next_baseline_probs`` (a float32 softmax is off by ~1e-7). Probabilities within it are
#: renormalized, because numpy's sampler needs the sum to about 1e-8.
PROBS_SUM_ATOL = 1e-5


class AdherenceInfoError(ValueError):
    """An environment's ``info`` does not meet the adherence info contract."""


class AdherenceSteps(NamedTuple):
    """The adherence fields of one vectorized step, one entry per environment.

    :param recommended_actions: shape (n_envs,)
    :param baseline_actions: shape (n_envs,)
    :param executed_actions: shape (n_envs,)
    :param next_baseline_actions: shape (n_envs,)
    :param next_baseline_probs: shape (n_envs, n_actions); rows of environments that gave no
        probabilities hold the one-hot vector of ``next_baseline_action``
    :param has_probs: shape (n_envs,), whether the environment gave ``next_baseline_probs``
    """

    recommended_actions: np.ndarray
    baseline_actions: np.ndarray
    executed_actions: np.ndarray
    next_baseline_actions: np.ndarray
    next_baseline_probs: np.ndarray
    has_probs: np.ndarray


def check_theta(theta: float, name: str = "theta") -> float:
    """Return ``theta`` as a float, or raise if it is not a probability.

    :param theta: a compliance level: a real number (a bool or a string is refused, not converted)
    :param name: how to call it in the error message
    :return: ``float(theta)``
    """
    if isinstance(theta, (bool, np.bool_)) or not isinstance(theta, numbers.Real):
        raise ValueError(
            f"{name} must be a number in [0, 1], got {theta!r} of type {type(theta).__name__}: pass a float."
        )
    value = float(theta)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be in [0, 1] (a probability of compliance), got {value}.")
    return value


def check_discrete_action_space(action_space: spaces.Space) -> int:
    """Return the number of actions, or raise if the action space is not ``Discrete``.

    :param action_space: the environment's action space
    :return: ``action_space.n``
    """
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(
            f"Adherence-aware learning needs a Discrete action space (recommend one of n actions), "
            f"got {action_space}. Discretize the actions, e.g. with a gymnasium ActionWrapper."
        )
    return int(action_space.n)


def check_action(value: Any, n_actions: int, what: str = "action") -> int:
    """Return ``value`` as an action of ``Discrete(n_actions)``, or raise (a float such as 1.7 is not truncated).

    :param value: an integer, a numpy integer or a one-element integer array (a bool is not an action)
    :param n_actions: the number of actions
    :param what: how to call it in the error message
    :return: the action as an int
    :raises AdherenceInfoError: (a ValueError) when ``value`` is not one integer in ``[0, n_actions)``
    """
    # Fast path for what a well-behaved env returns (a bool is an int subclass, but not an action).
    if type(value) is int or isinstance(value, np.integer):
        if 0 <= value < n_actions:
            return int(value)
    try:
        number = np.asarray(value).item()
    except (TypeError, ValueError):  # not one element
        number = None
    # Python ints are finite whatever their size (np.isfinite refuses those beyond int64).
    if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number):
        raise AdherenceInfoError(f"{what} must be a single integer action, got {value!r}.")
    action = int(number)
    if not 0 <= action < n_actions or action != number:
        raise AdherenceInfoError(
            f"{what} is {value!r}, outside the action space Discrete({n_actions}): "
            f"use an integer in [0, {n_actions - 1}]."
        )
    return action


def check_baseline_probs(probs: Any, n_actions: int, where: str = "baseline probabilities") -> np.ndarray:
    """Return a baseline distribution as a float array summing to 1, or raise if it is not one over ``n_actions``.

    Probabilities whose sum is within :data:`PROBS_SUM_ATOL` of 1 (a float32 softmax) are renormalized.

    :param probs: the probabilities, one number per action (a list, tuple or array; not strings or a dict)
    :param n_actions: the number of actions
    :param where: how to call them in the error message (the key and the env)
    :return: the probabilities as a float64 array of shape (n_actions,)
    :raises AdherenceInfoError: (a ValueError) naming ``where`` and what is wrong
    """
    # Fast path (what the compliance wrapper and LaneChange-v0 give): skip the conversions and checks of the type.
    if type(probs) is np.ndarray and probs.dtype == np.float64 and probs.shape == (n_actions,):
        array = probs
    else:
        array = _as_probability_array(probs, n_actions, where)
    values = array.tolist()  # Python's sum and min are faster than numpy's on a few values
    total = sum(values)
    # A NaN or an infinity makes the sum fail the comparison.
    if min(values) >= 0.0 and abs(total - 1.0) <= PROBS_SUM_ATOL:
        return array if total == 1.0 else array / total
    if not np.all(np.isfinite(array)) or np.any(array < 0.0):
        raise AdherenceInfoError(f"{where} must be finite and non-negative, got {values}.")
    raise AdherenceInfoError(
        f"{where} must sum to 1 (within {PROBS_SUM_ATOL:g}), got {values} (sum {total:.6g}). Normalize them."
    )


def _as_probability_array(probs: Any, n_actions: int, where: str) -> np.ndarray:
    """``probs`` as a float64 array of shape (n_actions,), or an error that names ``where`` and what it got."""
    try:
        array = np.asarray(probs)
    except ValueError:  # a ragged list
        raise AdherenceInfoError(
            f"{where} must be one number per action ({n_actions} values), got {probs!r}."
        ) from None
    if array.dtype.kind not in "fiu":
        raise AdherenceInfoError(
            f"{where} must be numbers, one per action ({n_actions} values), got {probs!r} "
            f"of type {type(probs).__name__}: return a list or array of floats."
        )
    if array.shape != (n_actions,):
        raise AdherenceInfoError(
            f"{where} must hold one probability per action ({n_actions} values), got shape {array.shape}."
        )
    return array.astype(np.float64)


def info_values(columns: dict[str, Any]) -> dict[str, Any]:
    """One env's info from columns read at its row: numpy scalars as Python ones, arrays copied, dicts of floats.

    :param columns: {key: a numpy scalar, an array or a dict of numbers}
    :return: the info dict
    """
    info: dict[str, Any] = {}
    for key, value in columns.items():
        if isinstance(value, np.generic):  # the common case first: a field at one env's row
            info[key] = value.item()
        elif isinstance(value, dict):
            info[key] = {name: float(item) for name, item in value.items()}
        elif isinstance(value, np.ndarray) and value.ndim:
            info[key] = value.copy()
        else:
            info[key] = np.asarray(value).item()
    return info


def parse_step_infos(infos: Sequence[dict[str, Any]], n_actions: int) -> AdherenceSteps:
    """Check the adherence fields of one vectorized step and gather them into arrays.

    :param infos: one info dict per environment, as returned by ``VecEnv.step``
    :param n_actions: the size of the Discrete action space
    :return: the adherence fields
    :raises AdherenceInfoError: naming the first field that breaks the contract, the env, and what to do
    """
    # Called at every step of training: plain Python on the few values of each env, numpy once at the end.
    actions = []
    probs = []
    has_probs = []
    for env_index, info in enumerate(infos):
        try:
            values = [info[key] for key in REQUIRED_KEYS]
        except KeyError:
            missing = [key for key in REQUIRED_KEYS if key not in info]
            raise AdherenceInfoError(
                f"The step info of env {env_index} lacks {missing}: AdherenceDQN needs "
                f"{list(REQUIRED_KEYS)} (and optionally {NEXT_BASELINE_PROBS!r}) in every step's info. "
                "Wrap the environment in sb3_adherence.HumanComplianceWrapper(env, baseline_policy, theta) "
                "or add these keys in its step()."
            ) from None
        for row, value in enumerate(values):
            if not (type(value) is int and 0 <= value < n_actions):
                values[row] = check_action(value, n_actions, f"info[{REQUIRED_KEYS[row]!r}] of env {env_index}")
        recommended, baseline, executed, next_baseline = values
        if executed != recommended and executed != baseline:
            raise AdherenceInfoError(
                f"info[{EXECUTED_ACTION!r}] of env {env_index} is {executed}, neither the recommendation "
                f"({recommended}) nor the human's own choice ({baseline}): the human executes one of the two. "
                f"Report what the vehicle did after an override under another key, and keep {EXECUTED_ACTION!r} "
                "for what the human did."
            )
        actions.append(values)
        given_probs = info.get(NEXT_BASELINE_PROBS)
        if given_probs is not None:
            where = f"info[{NEXT_BASELINE_PROBS!r}] of env {env_index}"
            probs.append(check_baseline_probs(given_probs, n_actions, where))
        else:
            one_hot = np.zeros(n_actions)
            one_hot[next_baseline] = 1.0
            probs.append(one_hot)
        has_probs.append(given_probs is not None)
    columns = np.array(actions, dtype=np.int64).reshape(len(infos), 4).T
    return AdherenceSteps(
        *columns,
        next_baseline_probs=np.array(probs, dtype=np.float32).reshape(len(infos), n_actions),
        has_probs=np.array(has_probs, dtype=bool),
    )


def parse_reference_actions(infos: Sequence[dict[str, Any]], n_actions: int) -> np.ndarray:
    """The ``next_reference_action`` of each env's step info, checked, shape (n_envs,).

    :param infos: one info dict per environment, as returned by ``VecEnv.step``
    :param n_actions: the size of the Discrete action space
    :raises AdherenceInfoError: naming the first env whose info lacks it or holds no action, and what to do
    """
    actions = []
    for env_index, info in enumerate(infos):
        if NEXT_REFERENCE_ACTION not in info:
            raise AdherenceInfoError(
                f"The step info of env {env_index} lacks {NEXT_REFERENCE_ACTION!r}, which a learner of the value of "
                "following a reference recommender needs at every step: set LaneChangeEnv's config key "
                "'reference_recommender' (or add the key in the env's step())."
            )
        actions.append(
            check_action(info[NEXT_REFERENCE_ACTION], n_actions, f"info[{NEXT_REFERENCE_ACTION!r}] of env {env_index}")
        )
    return np.array(actions, dtype=np.int64)
