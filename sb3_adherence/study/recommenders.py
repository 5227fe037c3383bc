"""The advice of a block: a function of the env (its state) and the observation, or no advice at all.

Rules come from :data:`sb3_adherence.envs.lane_change.recommenders.RULES` (the constant and scripted advice the
benchmarks compare with); models are loaded with their class's ``load``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sb3_adherence.envs.lane_change.recommenders import RULES
from sb3_adherence.study.spec import Advice

#: ``advise(env, observation) -> recommendation`` (0 left, 1 keep, 2 right) or None for no advice.
Advise = Callable[[Any, Any], "int | None"]


def rule_names() -> tuple[str, ...]:
    """The names a block's ``advice: {rule: NAME}`` may use."""
    return tuple(RULES)


def make_advise(advice: Advice) -> Advise:
    """The function that gives a block's recommendation at each decision.

    :param advice: the block's advice
    :return: ``advise(env, observation)``
    """
    if advice.kind == "none":
        return lambda env, observation: None
    if advice.kind == "rule":
        rule = RULES[advice.name]
        return lambda env, observation: int(rule(env.unwrapped.snapshot(), env.unwrapped.layout))
    import sb3_adherence

    model = getattr(sb3_adherence, advice.algorithm, None)
    if model is None:
        from stable_baselines3 import DQN as model
    loaded = model.load(advice.path, device="cpu")
    return lambda env, observation: int(loaded.predict(observation, deterministic=True)[0])
