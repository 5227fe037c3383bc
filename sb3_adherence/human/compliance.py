"""How often the simulated human follows a recommendation: compliance models for :class:`SimulatedHumans`.

A compliance model gives ``theta(situation, u)``, the probability that the human executes recommendation ``u``
in the current situation (for :class:`~sb3_adherence.HumanComplianceWrapper` the situation is the observation),
for one situation (:meth:`HumanCompliance.probability`) or for rows of them (:meth:`HumanCompliance.probabilities`,
what the humans ask). Models may change over time (:class:`DriftingCompliance`) or with experience
(:class:`TrustCompliance`); the humans tell them when an episode starts and what happened at each step. The
probability that applied at a step is reported in the step's info under ``compliance_probability`` (see
:mod:`sb3_adherence.contract`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FunctionType
from typing import Any

import numpy as np

from sb3_adherence.contract import check_theta

#: ``theta(situation, recommended_action) -> probability`` of executing the recommendation.
ComplianceFunction = Callable[[Any, int], float]

STEP = "step"
EPISODE = "episode"
DRIFT_UNITS = (STEP, EPISODE)


def check_finite(value: Any, name: str) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number (a bool or a string is refused).

    :param value: the argument
    :param name: how to call it in the error message
    :return: ``float(value)``
    """
    try:
        number = float(value) if isinstance(value, numbers.Real) and not isinstance(value, bool) else math.nan
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise ValueError(f"{name} must be a finite number, got {value!r} ({type(value).__name__}).")
    return number


def check_learning_rate(value: Any, name: str = "learning_rate") -> float:
    """Return a learning rate as a float, or raise if it is not in (0, 1] (0 would never move).

    :param value: the argument
    :param name: how to call it in the error message
    :return: ``float(value)``
    """
    number = check_finite(value, name)
    if not 0.0 < number <= 1.0:
        raise ValueError(f"{name} must be in (0, 1], got {value!r}.")
    return number


def check_compliance_probability(value: Any, where: str) -> float:
    """Return a compliance probability as a float, or raise saying where it came from.

    Unlike a config value, the output of a compliance function must already be a number: a string, a bool,
    an array or None is a bug in that function, not something to convert.

    :param value: what the compliance function returned
    :param where: the call that returned it, for the error message
    :return: ``float(value)``
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(value):
        raise ValueError(
            f"{where} returned {value!r} ({type(value).__name__}): a compliance probability must be a real number "
            "in [0, 1]."
        )
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{where} returned {value!r}, outside [0, 1]: a compliance probability must be in [0, 1].")
    return float(value)


class HumanCompliance:
    """Base class: ``probability(situation, u)``, with hooks for models that change over time.

    The humans call :meth:`start_episode` at every reset, :meth:`probabilities` once per step before drawing
    whether each complies, and :meth:`record_step` after the step. Models are deterministic: the draw itself
    comes from each human's generator, which is seeded with the env. A model without state (constant,
    contextual) may serve many humans at once; one with state (drifting, trust) belongs to one human.
    """

    def probability(self, situation: Any, recommended_action: int) -> float:
        """The probability that the human executes ``recommended_action`` now.

        :param situation: what the human sees (the observation, for the wrapper)
        :param recommended_action: the recommendation
        :return: a probability in [0, 1]
        """
        raise NotImplementedError

    def probabilities(self, situations: Sequence[Any], recommended_actions: np.ndarray) -> np.ndarray:
        """:meth:`probability` for rows of situations and recommendations (models override it to vectorize).

        :param situations: one situation per row (a sequence, or an array whose rows are the situations)
        :param recommended_actions: one recommendation per row
        :return: the probabilities, float64, one per row
        """
        pairs = zip(situations, recommended_actions, strict=True)
        return np.array([self.probability(situation, int(action)) for situation, action in pairs], dtype=np.float64)

    def start_episode(self) -> None:
        """Called when an episode starts."""

    def record_step(self, recommended_action: int, complied: bool, reward: float | None) -> None:
        """Called after each step with what happened.

        :param recommended_action: the recommendation
        :param complied: whether the human executed it because it complied (not by its own choice)
        :param reward: the step's reward (None when the env does not pass it)
        """


class ConstantCompliance(HumanCompliance):
    """The same probability everywhere, always (the paper's model).

    :param theta: probability of executing the recommendation, in [0, 1]
    """

    def __init__(self, theta: float) -> None:
        self.theta = check_theta(theta)

    def probability(self, situation: Any, recommended_action: int) -> float:
        """``theta``."""
        return self.theta

    def probabilities(self, situations: Sequence[Any], recommended_actions: np.ndarray) -> np.ndarray:
        """``theta`` on every row."""
        return np.full(len(recommended_actions), self.theta)

    def __repr__(self) -> str:
        return f"ConstantCompliance({self.theta})"


class ContextualCompliance(HumanCompliance):
    """A probability that depends on the situation and the recommendation, given as a function.

    :param function: ``theta(situation, recommended_action) -> probability``; its output is checked at every step
    """

    def __init__(self, function: ComplianceFunction) -> None:
        if not callable(function):
            raise TypeError(f"ContextualCompliance needs a callable theta(situation, u), got {function!r}")
        self.function = function

    def probability(self, situation: Any, recommended_action: int) -> float:
        """``function(situation, recommended_action)``, checked."""
        value = self.function(situation, recommended_action)
        return check_compliance_probability(value, f"theta(situation, recommended_action={recommended_action})")

    def __repr__(self) -> str:
        return f"ContextualCompliance({self.function!r})"


class DriftingCompliance(HumanCompliance):
    """A probability that moves with time, following a schedule over steps or over episodes.

    The clock counts this model's steps (or started episodes) since it was made, across episodes and resets,
    so one model per env copy: in a VecEnv each env drifts on its own clock.

    :param schedule: ``schedule(t) -> probability``, ``t`` = steps done (or episodes started, minus one);
        :func:`linear_drift` makes the usual ramp
    :param unit: ``"step"`` or ``"episode"``
    """

    def __init__(self, schedule: Callable[[int], float], unit: str = STEP) -> None:
        if not callable(schedule):
            raise TypeError(f"DriftingCompliance needs a callable schedule(t) -> probability, got {schedule!r}")
        if unit not in DRIFT_UNITS:
            raise ValueError(f"unit must be one of {DRIFT_UNITS}, got {unit!r}.")
        self.schedule = schedule
        self.unit = unit
        self.n_steps = 0
        self.n_episodes = 0

    @property
    def time(self) -> int:
        """Where the schedule is: steps done, or the index of the current episode."""
        return self.n_steps if self.unit == STEP else max(self.n_episodes - 1, 0)

    def probability(self, situation: Any, recommended_action: int) -> float:
        """``schedule(time)``, checked."""
        return check_compliance_probability(self.schedule(self.time), f"schedule({self.time}) ({self.unit}s)")

    def start_episode(self) -> None:
        """Count the episode."""
        self.n_episodes += 1

    def record_step(self, recommended_action: int, complied: bool, reward: float | None) -> None:
        """Count the step."""
        self.n_steps += 1

    def __repr__(self) -> str:
        # A function's name says more than its repr's address.
        schedule = self.schedule.__qualname__ if isinstance(self.schedule, FunctionType) else repr(self.schedule)
        return f"DriftingCompliance({schedule}, unit={self.unit!r}, at {self.unit} {self.time})"


def linear_drift(start: float, end: float, begin: int, duration: int) -> Callable[[int], float]:
    """A schedule for :class:`DriftingCompliance`: ``start`` until ``begin``, then linear to ``end`` in ``duration``.

    :param start: the probability before the drift
    :param end: the probability after it
    :param begin: when the drift begins (steps or episodes)
    :param duration: how long it takes (0: a jump)
    :return: ``schedule(t)``
    """
    return LinearDrift(check_theta(start, "start"), check_theta(end, "end"), begin, duration)


@dataclass(frozen=True)
class LinearDrift:
    """The schedule :func:`linear_drift` makes (a callable with a readable repr).

    :param start: the probability before the drift
    :param end: the probability after it
    :param begin: when the drift begins (steps or episodes)
    :param duration: how long it takes (0: a jump)
    """

    start: float
    end: float
    begin: int
    duration: int

    def __post_init__(self) -> None:
        for name in ("begin", "duration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0 (steps or episodes), got {value!r}.")

    def __call__(self, time: int) -> float:
        """The probability at ``time``."""
        if time < self.begin:
            return self.start
        if time >= self.begin + self.duration:
            return self.end
        return self.start + (self.end - self.start) * (time - self.begin) / self.duration


class TrustCompliance(HumanCompliance):
    """Trust that follows experience: rises after a followed recommendation that paid off, falls otherwise.

    After each step where the human complied, trust moves a fraction ``learning_rate`` of the way to 1 when the
    reward reached ``reward_threshold``, and to 0 when it did not (an exponential moving average of "following
    paid off"); steps where it did not comply leave trust unchanged. Trust persists across episodes.

    :param initial_theta: trust at the start
    :param learning_rate: how far one outcome moves trust, in (0, 1]
    :param reward_threshold: the reward at or above which a followed recommendation counts as paying off
    :param floor: the lowest trust (a human never ignores every recommendation)
    :param ceiling: the highest trust
    """

    def __init__(
        self,
        initial_theta: float = 0.5,
        learning_rate: float = 0.05,
        reward_threshold: float = 0.0,
        floor: float = 0.05,
        ceiling: float = 0.95,
    ) -> None:
        self.learning_rate = check_learning_rate(learning_rate)
        self.reward_threshold = check_finite(reward_threshold, "reward_threshold")
        self.floor, self.ceiling = check_theta(floor, "floor"), check_theta(ceiling, "ceiling")
        if self.floor > self.ceiling:
            raise ValueError(f"floor {floor} must not exceed ceiling {ceiling}.")
        self.theta = min(max(check_theta(initial_theta, "initial_theta"), self.floor), self.ceiling)

    def probability(self, situation: Any, recommended_action: int) -> float:
        """The current trust."""
        return self.theta

    def __repr__(self) -> str:
        return (
            f"TrustCompliance(theta={self.theta}, learning_rate={self.learning_rate}, "
            f"reward_threshold={self.reward_threshold}, floor={self.floor}, ceiling={self.ceiling})"
        )

    def record_step(self, recommended_action: int, complied: bool, reward: float | None) -> None:
        """Move trust towards 1 (paid off) or 0 (did not) after a followed recommendation."""
        if reward is None:
            raise ValueError(
                "TrustCompliance learns from rewards: the env must pass the step's rewards to "
                "SimulatedHumans.transition (reward= to SimulatedDriver.transition_info)."
            )
        if complied:
            paid_off = float(reward >= self.reward_threshold)
            self.theta += self.learning_rate * (paid_off - self.theta)
            self.theta = min(max(self.theta, self.floor), self.ceiling)


def make_compliance(theta: float | ComplianceFunction | HumanCompliance) -> HumanCompliance:
    """A compliance model from what a user passes as ``theta``.

    :param theta: a number (constant), a callable ``theta(situation, recommended_action)`` (contextual), or a model
    :return: the model
    """
    if isinstance(theta, HumanCompliance):
        return theta
    if callable(theta):
        return ContextualCompliance(theta)
    return ConstantCompliance(theta)
