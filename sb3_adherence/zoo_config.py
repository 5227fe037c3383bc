"""rl-zoo hyperparameter files read as the zoo reads them, checked, and with their Python expressions never eval'd."""

from __future__ import annotations

import ast
import importlib
import inspect
import os
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize
from torch import nn

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.torch_layers import EgoAttentionExtractor, SituationFeaturesExtractor


class ZooConfigError(ValueError):
    """A zoo hyperparameter file the zoo cannot use; the message names the file and key and says what to write."""


#: Keys of a zoo entry that configure rl_zoo3's own machinery, not the algorithm.
ZOO_KEYS = (
    "n_timesteps", "policy", "env_kwargs", "n_envs", "normalize", "frame_stack", "env_wrapper", "vec_env_wrapper",
    "callback", "monitor_kwargs", "noise_type", "noise_std",
)  # fmt: skip
#: Algorithm arguments rl_zoo3 takes from its command line; in the file they would clash with them.
COMMAND_LINE_KEYS = {
    "env": "--env", "seed": "--seed", "verbose": "--verbose", "device": "--device", "tensorboard_log": "-tb",
}  # fmt: skip
#: Keys whose string values rl_zoo3 evaluates as Python; here :func:`evaluate_zoo_expression` reads them instead.
EXPRESSION_KEYS = ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs", "monitor_kwargs", "normalize")
#: rl_zoo3's schedule keys: a number or ``lin_<initial value>``.
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")
#: Keys naming classes that rl_zoo3 imports and builds, with the kind of class each must name.
CLASS_KEYS: dict[str, type] = {
    "callback": BaseCallback,
    "env_wrapper": gym.Wrapper,
    "vec_env_wrapper": VecEnvWrapper,
    "policy": BasePolicy,
}
#: Names a zoo expression may use besides literals and ``nn.<activation>``: those of rl_zoo3's shipped files and this
#: package's features extractor.
ZOO_EXPRESSION_NAMES: dict[str, Any] = {
    "dict": dict, "HerReplayBuffer": HerReplayBuffer, "RMSpropTFLike": RMSpropTFLike,
    "EgoAttentionExtractor": EgoAttentionExtractor,
    "SituationFeaturesExtractor": SituationFeaturesExtractor,
}  # fmt: skip


def _required_arguments(function: Callable) -> list[str]:
    """The arguments of ``function`` that have no default (``*args`` and ``**kwargs`` are not required)."""
    optional = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [
        name
        for name, argument in inspect.signature(function).parameters.items()
        if argument.default is inspect.Parameter.empty and argument.kind not in optional
    ]


#: ``nn.<name>`` a zoo expression may use: torch's activation classes that SB3 can build as ``activation_fn()``.
ACTIVATION_CLASSES = frozenset(
    name
    for name, value in vars(nn.modules.activation).items()
    if isinstance(value, type)
    and value.__module__ == nn.modules.activation.__name__
    and not _required_arguments(value)
)
#: How to write a number in YAML, for error messages.
NUMBER_ADVICE = "PyYAML reads 1e-4 without a dot as a string: write 0.0001 or !!float 1e-4"


def evaluate_zoo_expression(text: str, source: str) -> Any:
    """The value of a zoo file's Python expression (``policy_kwargs: "dict(net_arch=[64], activation_fn=nn.ReLU)"``).

    rl_zoo3 gives such strings to ``eval`` with builtins reachable, so a zoo file could run any code. Here the
    expression is read from its syntax tree and none of it runs: literals, lists, tuples, dicts,
    ``dict(key=value, ...)``, ``nn.<activation class>`` and the names of :data:`ZOO_EXPRESSION_NAMES` are all it may
    hold; anything else (a call of another name, an attribute walk, a subscript, an operator) is refused.

    :param text: the expression
    :param source: where it comes from (file and key), for the error message
    :return: its value
    :raises ZooConfigError: the expression holds anything else
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ZooConfigError(f"{source}: {text!r} is not a Python expression ({error.msg}).") from None
    return _expression_value(tree.body, text, source)


def _expression_value(node: ast.expr, text: str, source: str) -> Any:
    def value(child: ast.expr) -> Any:
        return _expression_value(child, text, source)

    if isinstance(node, ast.Constant) and isinstance(node.value, (str, int, float, bool, type(None))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = value(node.operand)
        if isinstance(operand, (int, float)) and not isinstance(operand, bool):
            return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.List):
        return [value(element) for element in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(value(element) for element in node.elts)
    if isinstance(node, ast.Dict) and None not in node.keys:  # a None key is a ``**`` unpacking
        return {value(key): value(item) for key, item in zip(node.keys, node.values, strict=True)}  # type: ignore[arg-type]
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "dict"
        and not node.args
        and all(keyword.arg is not None for keyword in node.keywords)
    ):
        return {keyword.arg: value(keyword.value) for keyword in node.keywords}
    if isinstance(node, ast.Name) and node.id in ZOO_EXPRESSION_NAMES:
        return ZOO_EXPRESSION_NAMES[node.id]
    if (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id == "nn"
        and node.attr in ACTIVATION_CLASSES
    ):
        return getattr(nn, node.attr)
    refused = f"a call of {ast.unparse(node.func)}" if isinstance(node, ast.Call) else repr(ast.unparse(node))
    raise ZooConfigError(
        f"{source}: {refused} is not allowed (in {text!r}). A zoo expression may hold literals, lists, "
        f"dicts, dict(key=value, ...), nn.<activation> (nn.ReLU, nn.Tanh, ...) and the names "
        f"{', '.join(sorted(ZOO_EXPRESSION_NAMES))}; "
        'e.g. policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)".'
    )


def read_zoo_file(path: str) -> dict[str, Any]:
    """The entries of a zoo hyperparameter file, checked to be a mapping from env id to hyperparameters.

    :param path: the YAML file
    :return: {env id: its hyperparameters}
    :raises ZooConfigError: the file is missing, is not YAML, is empty or holds anything but such a mapping
    """
    if not os.path.exists(path):
        raise ZooConfigError(
            f"No hyperparameter file {path!r}: run from the repository root or pass its path "
            "(for the zoo: -conf zoo_configs/paper/adherence_dqn.yml)."
        )
    try:
        with open(path) as file:
            entries = yaml.safe_load(file)
    except yaml.YAMLError as error:
        raise ZooConfigError(f"{path} is not valid YAML: {error}") from None
    example = "LaneChange-v0:\n  n_timesteps: 100000\n  policy: MlpPolicy"
    if entries is None:
        raise ZooConfigError(f"{path} is empty: write one entry of hyperparameters per env id, e.g.\n{example}")
    if not isinstance(entries, dict) or not all(isinstance(entry, dict) for entry in entries.values()):
        raise ZooConfigError(f"{path} must map each env id to a mapping of hyperparameters, e.g.\n{example}")
    return entries


def zoo_entry(path: str, env_id: str) -> dict[str, Any]:
    """The hyperparameters of ``env_id`` in a zoo file, as written (:func:`read_zoo_file`).

    :raises ZooConfigError: the file cannot be read or has no entry for ``env_id``
    """
    entries = read_zoo_file(path)
    if env_id not in entries:
        raise ZooConfigError(f"{path} has no entry for {env_id!r} (it has {sorted(entries)}): add one.")
    return entries[env_id]


def check_zoo_hyperparameters(
    hyperparameters: Mapping[str, Any], source: str, algo_class: type[BaseAlgorithm]
) -> dict[str, Any]:
    """Check one zoo entry as rl_zoo3 will use it; evaluate its expression strings safely.

    Every key is one of :data:`ZOO_KEYS` or an argument of ``algo_class``; an argument whose default is a bool takes
    a bool (``optimize_memory_usage: "no"`` is refused, not read as true), one whose default is a number takes a
    number; the schedules are a number or ``lin_<number>``; the class names of :data:`CLASS_KEYS` name a class of
    their kind.

    :param hyperparameters: the entry (after rl_zoo3's command-line overrides, on its ``train`` path)
    :param source: the file and entry, for error messages
    :param algo_class: the algorithm the entry configures
    :return: the entry with the strings of :data:`EXPRESSION_KEYS` replaced by their values
        (:func:`evaluate_zoo_expression`), so that rl_zoo3 does not ``eval`` them
    :raises ZooConfigError: naming the key and what to write
    """
    checked = dict(hyperparameters)
    n_timesteps = checked.get("n_timesteps")
    if not _is_number(n_timesteps) or n_timesteps <= 0:
        raise ZooConfigError(f"{source}: n_timesteps is {n_timesteps!r}: write a positive number ({NUMBER_ADVICE}).")
    _check_n_envs(checked.get("n_envs", 1), source)
    parameters = inspect.signature(algo_class.__init__).parameters
    for key in sorted(checked):
        value = checked[key]
        where = f"{source}: {key}"
        if key in COMMAND_LINE_KEYS:
            option = COMMAND_LINE_KEYS[key]
            raise ZooConfigError(f"{where} is set on the command line (rl_zoo3's {option}): remove it from the file.")
        if key not in ZOO_KEYS and key not in parameters:
            raise ZooConfigError(
                f"{where} is not an argument of {algo_class.__name__} nor a zoo key: remove it or fix its spelling "
                f"(zoo keys: {', '.join(ZOO_KEYS)})."
            )
        if key in EXPRESSION_KEYS and isinstance(value, str):
            value = checked[key] = evaluate_zoo_expression(value, where)
        if key in SCHEDULE_KEYS:
            _check_schedule(value, where)
        elif key in CLASS_KEYS:
            _check_class_names(value, CLASS_KEYS[key], where)
        elif key in parameters:
            _check_argument_type(value, parameters[key].default, where)
    return checked


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_n_envs(n_envs: Any, source: str) -> None:
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ZooConfigError(f"{source}: n_envs is {n_envs!r}: write a whole number >= 1 (training envs).")


def _check_schedule(value: Any, where: str) -> None:
    if _is_number(value):
        return
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            float(value.removeprefix("lin_"))
            return
        except ValueError:
            pass
    raise ZooConfigError(
        f"{where} is {value!r}: write a number ({NUMBER_ADVICE}) or a linear schedule from an initial value, "
        "e.g. lin_0.0003."
    )


def _check_argument_type(value: Any, default: Any, where: str) -> None:
    if isinstance(default, bool) and not isinstance(value, bool):
        raise ZooConfigError(f"{where} is {value!r}: write true or false (a YAML bool, without quotes).")
    if _is_number(default) and (value is None or isinstance(value, (str, bool))):
        raise ZooConfigError(f"{where} is {value!r}: write a number ({NUMBER_ADVICE}).")


def _check_class_names(value: Any, kind: type, where: str) -> None:
    # rl_zoo3's forms: one name, a list of names, each name alone or as {name: kwargs}.
    for item in value if isinstance(value, list) else [value]:
        name = next(iter(item)) if isinstance(item, dict) and len(item) == 1 else item
        if not isinstance(name, str) or (kind is BasePolicy and "." not in name):
            continue  # objects from a Python config file; a policy without a dot is the algorithm's own alias
        module_name, _, class_name = name.rpartition(".")
        try:
            named = getattr(importlib.import_module(module_name), class_name) if module_name else None
        except (ImportError, AttributeError) as error:
            raise ZooConfigError(f"{where}: cannot import {name!r} ({error}): write module.Class.") from None
        if not (isinstance(named, type) and issubclass(named, kind)):
            raise ZooConfigError(
                f"{where}: {name!r} is not a {kind.__module__}.{kind.__qualname__} subclass: name one, as module.Class."
            )


def read_zoo_hyperparameters(
    path: str, env_id: str, algo_class: type[BaseAlgorithm] = AdherenceDQN
) -> tuple[dict[str, Any], dict[str, Any], int]:
    """Read an rl-zoo hyperparameter file as the zoo would: algorithm kwargs, env kwargs and ``n_timesteps``.

    The file and the entry are checked (:func:`read_zoo_file`, :func:`check_zoo_hyperparameters`) and the
    ``policy_kwargs`` string is evaluated by :func:`evaluate_zoo_expression`, not by ``eval``.

    :param path: the YAML file
    :param env_id: the entry to read
    :param algo_class: the algorithm the entry configures (its arguments are the keys the entry may hold)
    :return: (algorithm constructor kwargs, ``env_kwargs``, ``n_timesteps``)
    :raises ZooConfigError: naming the file, the key and what to write
    """
    hyperparameters = check_zoo_hyperparameters(zoo_entry(path, env_id), f"{path} ({env_id})", algo_class)
    n_timesteps = int(hyperparameters.pop("n_timesteps"))
    env_kwargs = dict(hyperparameters.pop("env_kwargs", None) or {})
    for zoo_key in ZOO_KEYS:
        hyperparameters.pop(zoo_key, None)
    if isinstance(hyperparameters.get("train_freq"), list):
        hyperparameters["train_freq"] = tuple(hyperparameters["train_freq"])
    return hyperparameters, env_kwargs, n_timesteps


def read_zoo_n_envs(path: str, env_id: str) -> int:
    """The number of training envs of ``env_id``'s entry in a zoo file (rl-zoo's ``n_envs``; 1 where it has none).

    :param path: the YAML file
    :param env_id: the entry to read
    :return: ``n_envs``
    :raises ZooConfigError: the file or entry is missing, or ``n_envs`` is not a whole number >= 1
    """
    n_envs = zoo_entry(path, env_id).get("n_envs", 1)
    _check_n_envs(n_envs, f"{path} ({env_id})")
    return n_envs


def read_zoo_normalize(path: str, env_id: str) -> dict[str, Any] | None:
    """The ``VecNormalize`` kwargs of ``env_id``'s entry (rl-zoo's ``normalize``), or None where it has none.

    As rl-zoo reads the key: ``true`` is VecNormalize's defaults, a string such as
    ``"dict(norm_obs=False, norm_reward=True)"`` its kwargs; the entry's ``gamma`` is the discount of the return
    whose scale normalizes the rewards (rl-zoo uses the algorithm's too).

    :param path: the YAML file
    :param env_id: the entry to read
    :return: VecNormalize's kwargs (without the env), or None
    :raises ZooConfigError: ``normalize`` is neither a bool nor a dict of VecNormalize's arguments
    """
    entry = zoo_entry(path, env_id)
    where = f"{path} ({env_id}): normalize"
    normalize = entry.get("normalize", False)
    if isinstance(normalize, str):
        normalize = evaluate_zoo_expression(normalize, where)
    if normalize is False:
        return None
    kwargs = {} if normalize is True else normalize
    arguments = set(inspect.signature(VecNormalize.__init__).parameters) - {"self", "venv"}
    if not isinstance(kwargs, dict) or not set(kwargs) <= arguments:
        raise ZooConfigError(
            f"{where} is {normalize!r}: write true, false or a dict of VecNormalize's arguments "
            f"({', '.join(sorted(arguments))}), e.g. \"dict(norm_obs=False, norm_reward=True)\"."
        )
    if "gamma" in entry:
        kwargs = {**kwargs, "gamma": entry["gamma"]}
    return kwargs
