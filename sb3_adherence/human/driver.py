"""Simulated humans who follow recommendations only part of the time: the one implementation of their response."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_adherence.contract import (
    BASELINE_ACTION,
    BASELINE_PROBS,
    COMPLIANCE_PROBABILITY,
    EXECUTED_ACTION,
    NEXT_BASELINE_ACTION,
    NEXT_BASELINE_PROBS,
    RECOMMENDED_ACTION,
    check_baseline_probs,
    info_values,
)
from sb3_adherence.human.compliance import ComplianceFunction, ConstantCompliance, HumanCompliance, make_compliance

#: A baseline policy maps an observation to the human's own action distribution (one probability per action).
BaselinePolicy = Callable[[Any], np.ndarray]


def comply(recommended: Any, baseline_actions: Any, uniforms: Any, theta: Any) -> tuple[np.ndarray, np.ndarray]:
    """Whether the human complies (its draw is below ``theta``) and what it executes (the recommendation, or not).

    :param recommended: the recommendations (one per human)
    :param baseline_actions: the humans' own choices
    :param uniforms: one draw in [0, 1) per human
    :param theta: the probability of compliance (one per human, or one for all)
    :return: (complied, executed actions)
    """
    complied = np.asarray(uniforms) < theta
    return complied, np.where(complied, recommended, baseline_actions)


def sample_actions(probs: np.ndarray, uniforms: Any) -> np.ndarray:
    """One action per row of ``probs`` from one uniform draw each, as ``Generator.choice(n, p=row)`` draws it.

    numpy's ``choice`` with ``p`` takes one ``random()`` and searches it in the normalized cumulative sum (side
    "right"); doing the same here lets many humans be sampled at once, each from its own generator's draw.

    :param probs: probabilities, shape (..., n)
    :param uniforms: draws in [0, 1), shape (...)
    :return: the actions, shape (...)
    """
    cdf = np.cumsum(np.asarray(probs, dtype=np.float64), axis=-1)
    cdf /= cdf[..., -1:]
    return (cdf <= np.asarray(uniforms)[..., None]).sum(axis=-1)


def sample_action(probs: Sequence[float], uniform: float) -> int:
    """:func:`sample_actions` for one human, in Python floats: the same sums, so the same action.

    numpy's per-call cost dominates on one row (the wrapper and the single env draw one at every step).

    :param probs: the probabilities of the actions
    :param uniform: a draw in [0, 1)
    :return: the action
    """
    cdf = list(itertools.accumulate(probs))
    total = cdf[-1]
    return sum(cumulative / total <= uniform for cumulative in cdf)


class SimulatedHumans:
    """N partially compliant humans: each executes a recommendation with probability theta, else its own choice.

    The one implementation of "the human responds to a recommendation", over arrays: the wrapper's and the
    single env's human is a group of one (seen through :class:`SimulatedDriver`), the batched env's N humans one
    group. Each human draws from its own generator only (seeded by :meth:`start_episodes`), so human ``i`` does
    exactly what a group of one would do with the same inputs. Its own (baseline) choice at a state is drawn once,
    when the state is observed, so that the ``next_baseline_action`` reported for a state is the
    ``baseline_action`` of the step taken from it.

    Each method acts on the humans ``rows`` (their indices, increasing) and takes one entry per human in ``rows``,
    in that order (an array, or a sequence for the situations). Humans that share one compliance model are asked
    together, in one :meth:`~.compliance.HumanCompliance.probabilities` call: share a model without state
    (constant, contextual), never one with state (drifting, trust).

    :param compliance: one compliance model per human (see :mod:`sb3_adherence.human.compliance`)
    :param n_actions: number of actions
    """

    def __init__(self, compliance: Sequence[HumanCompliance], n_actions: int) -> None:
        self.compliance = list(compliance)
        self.n_humans, self.n_actions = len(self.compliance), n_actions
        self._one_model = len({id(model) for model in self.compliance}) == 1
        n = self.n_humans
        self.rngs = [np.random.default_rng() for _ in range(n)]
        self.observed = np.zeros(n, dtype=bool)  # whether a human has drawn a baseline action yet
        self.episode_steps = np.zeros(n, dtype=np.int64)
        # The current state: each human's baseline distribution and own choice there.
        self.baseline_probs = np.zeros((n, n_actions))
        self.baseline_actions = np.zeros(n, dtype=np.int64)
        # The last step: the recommendation, the theta that applied, whether it complied, what it executed, and
        # its own choice at the state the step was taken from.
        self.recommended = np.zeros(n, dtype=np.int64)
        self.compliance_probabilities = np.full(n, np.nan)
        self.complied = np.zeros(n, dtype=bool)
        self.executed = np.zeros(n, dtype=np.int64)
        self.previous_baseline_actions = np.zeros(n, dtype=np.int64)

    def seed(self, index: int, seed: int | None) -> None:
        """Seed human ``index``'s generator (its own stream, so the env's draws are not shifted).

        :param index: the human
        :param seed: the env's seed; ``None`` draws fresh entropy
        """
        # A fixed spawn key separates this stream from any generator seeded with the same integer.
        self.rngs[index] = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0xADE,)))

    def start_episodes(self, rows: np.ndarray, baseline_probs: np.ndarray, seeds: Sequence[int | None]) -> None:
        """Start an episode for the humans ``rows`` and observe its first state.

        A human is reseeded when its seed is not None or it has never drawn (a reset without a seed goes on with
        the stream); its compliance model is told that an episode starts.

        :param rows: the humans
        :param baseline_probs: the baseline distributions at the first states (see :meth:`observe`)
        :param seeds: the reset seed of each
        """
        for index, seed in zip(rows.tolist(), seeds, strict=True):
            if seed is not None or not self.observed[index]:
                self.seed(index, seed)
            self.compliance[index].start_episode()
        self.episode_steps[rows] = 0
        self.observe(rows, baseline_probs)

    def observe(self, rows: np.ndarray, baseline_probs: np.ndarray) -> None:
        """Draw the own choice of the humans ``rows`` at their newly observed states.

        :param rows: the humans
        :param baseline_probs: shape (len(rows), n_actions), distributions as
            :func:`~sb3_adherence.contract.check_baseline_probs` returns them (whoever computes them checks them)
        """
        if len(rows) == 1:
            self.observe_one(int(rows[0]), baseline_probs[0])
            return
        uniforms = np.array([self.rngs[index].random() for index in rows.tolist()])
        self.baseline_probs[rows] = baseline_probs
        self.baseline_actions[rows] = sample_actions(baseline_probs, uniforms)
        self.observed[rows] = True

    def respond(self, rows: np.ndarray, recommended: np.ndarray, situations: Any) -> np.ndarray:
        """Decide what the humans ``rows`` execute at their current states.

        :param rows: the humans
        :param recommended: their recommendations
        :param situations: what each one's compliance model sees (an array or a sequence)
        :return: what they execute
        """
        if len(rows) == 1:
            return np.array([self.respond_one(int(rows[0]), int(recommended[0]), _take(situations, slice(None)))])
        if not self.observed[rows].all():
            raise RuntimeError("SimulatedHumans.respond() called before observe(): reset the environment first.")
        indices = rows.tolist()
        uniforms = np.array([self.rngs[index].random() for index in indices])
        theta = np.empty(len(indices))
        for model, positions in self._by_model(indices):
            try:
                theta[positions] = model.probabilities(_take(situations, positions), recommended[positions])
            except ValueError as error:
                steps = self.episode_steps[rows[positions]].tolist()
                when = f"At step {steps[0]} of the episode" if len(steps) == 1 else f"At steps {steps}"
                raise ValueError(f"{when}, {model!r}: {error}") from None
        complied, executed = comply(recommended, self.baseline_actions[rows], uniforms, theta)
        self.recommended[rows], self.compliance_probabilities[rows] = recommended, theta
        self.complied[rows], self.executed[rows] = complied, executed
        return executed

    def _by_model(self, indices: list[int]) -> list[tuple[HumanCompliance, Any]]:
        """(model, positions in ``indices`` of the humans it serves) for each model of the humans ``indices``."""
        if self._one_model:
            return [(self.compliance[0], slice(None))]
        positions: dict[int, list[int]] = {}
        for position, index in enumerate(indices):
            positions.setdefault(id(self.compliance[index]), []).append(position)
        return [(self.compliance[indices[group[0]]], np.array(group)) for group in positions.values()]

    def transition(self, rows: np.ndarray, next_baseline_probs: np.ndarray, rewards: Sequence[float] | None) -> None:
        """End the step of the humans ``rows``: tell their compliance models, observe the next states.

        :param rows: the humans
        :param next_baseline_probs: the baseline distributions at the next states (see :meth:`observe`)
        :param rewards: the step's reward of each, for models that learn from outcomes (None when the env gives
            none)
        """
        if len(rows) == 1:
            self.transition_one(int(rows[0]), next_baseline_probs[0], None if rewards is None else rewards[0])
            return
        indices = rows.tolist()
        for position, index in enumerate(indices):
            reward = None if rewards is None else rewards[position]
            self.compliance[index].record_step(int(self.recommended[index]), bool(self.complied[index]), reward)
        self.episode_steps[rows] += 1
        self.previous_baseline_actions[rows] = self.baseline_actions[rows]
        self.observe(rows, next_baseline_probs)

    def observe_one(self, index: int, baseline_probs: np.ndarray) -> None:
        """:meth:`observe` for the one human ``index`` (what a single env or the wrapper does at every step).

        :param index: the human
        :param baseline_probs: shape (n_actions,), checked as for :meth:`observe`
        """
        self.baseline_probs[index] = baseline_probs
        self.baseline_actions[index] = sample_action(baseline_probs.tolist(), self.rngs[index].random())
        self.observed[index] = True

    def respond_one(self, index: int, recommended: int, situations: Any) -> int:
        """:meth:`respond` for the one human ``index``, with Python scalars (the same draws and the same model call).

        :param index: the human
        :param recommended: its recommendation
        :param situations: what its compliance model sees, as one row (a one-element sequence or array, given to
            :meth:`~.compliance.HumanCompliance.probabilities` as it is)
        :return: what it executes
        """
        if not self.observed[index]:
            raise RuntimeError("SimulatedHumans.respond() called before observe(): reset the environment first.")
        uniform = self.rngs[index].random()
        model = self.compliance[index]
        try:
            theta = float(model.probabilities(situations, np.array([recommended]))[0])
        except ValueError as error:
            raise ValueError(f"At step {self.episode_steps[index]} of the episode, {model!r}: {error}") from None
        complied = uniform < theta
        executed = recommended if complied else int(self.baseline_actions[index])
        self.recommended[index], self.compliance_probabilities[index] = recommended, theta
        self.complied[index], self.executed[index] = complied, executed
        return executed

    def transition_one(self, index: int, next_baseline_probs: np.ndarray, reward: float | None) -> None:
        """:meth:`transition` for the one human ``index``.

        :param index: the human
        :param next_baseline_probs: shape (n_actions,), the baseline distribution at the next state
        :param reward: the step's reward (None when the env gives none)
        """
        self.compliance[index].record_step(int(self.recommended[index]), bool(self.complied[index]), reward)
        self.episode_steps[index] += 1
        self.previous_baseline_actions[index] = self.baseline_actions[index]
        self.observe_one(index, next_baseline_probs)

    def step_columns(self, index: Any) -> dict[str, Any]:
        """The step info fields of the adherence contract at ``index`` (a human, or a slice for all), as arrays."""
        return {
            RECOMMENDED_ACTION: self.recommended[index],
            BASELINE_ACTION: self.previous_baseline_actions[index],
            EXECUTED_ACTION: self.executed[index],
            NEXT_BASELINE_ACTION: self.baseline_actions[index],
            NEXT_BASELINE_PROBS: self.baseline_probs[index],
            COMPLIANCE_PROBABILITY: self.compliance_probabilities[index],
        }

    def reset_columns(self, index: Any) -> dict[str, Any]:
        """The reset info fields of the adherence contract at ``index`` (a human, or a slice for all), as arrays."""
        return {BASELINE_PROBS: self.baseline_probs[index], BASELINE_ACTION: self.baseline_actions[index]}


def _take(situations: Any, positions: Any) -> Any:
    """The situations at ``positions`` (a slice, or an index array) of an array or a sequence of them."""
    if isinstance(positions, slice) or isinstance(situations, np.ndarray):
        return situations[positions]
    return [situations[position] for position in positions.tolist()]


class SimulatedDriver:
    """One partially compliant human: one row of :class:`SimulatedHumans`, with scalars in and out.

    Built from a compliance, it is a group of one of its own (what :class:`~sb3_adherence.HumanComplianceWrapper`
    uses); :meth:`of` shows one human of an existing group (what ``LaneChangeEnv.driver`` gives).

    :param theta: probability of executing the recommendation: a number, a callable
        ``theta(situation, recommended_action)``, or a model of :mod:`sb3_adherence.human.compliance`
        (drifting, trust); ``situation`` is what :meth:`observe` was given
    :param n_actions: number of actions
    :param source: what gives the baseline distributions, named in error messages (e.g. the policy and the env)
    """

    def __init__(
        self,
        theta: float | ComplianceFunction | HumanCompliance,
        n_actions: int,
        source: str = "the baseline policy's output",
    ) -> None:
        self._attach(SimulatedHumans([make_compliance(theta)], n_actions), 0, source)

    @classmethod
    def of(cls, humans: SimulatedHumans, index: int, source: str = "the baseline probabilities") -> SimulatedDriver:
        """Human ``index`` of ``humans`` as a driver (reads and acts on that row).

        :param humans: the group
        :param index: the human's row
        :param source: what gives its baseline distributions, for error messages
        :return: the driver
        """
        driver = cls.__new__(cls)
        driver._attach(humans, index, source)
        return driver

    def _attach(self, humans: SimulatedHumans, index: int, source: str) -> None:
        self.humans, self.index, self.source = humans, index, source
        self.n_actions = humans.n_actions
        self._rows = np.array([index])
        self.situation: Any = None

    @property
    def compliance(self) -> HumanCompliance:
        """The human's compliance model."""
        return self.humans.compliance[self.index]

    @property
    def rng(self) -> np.random.Generator:
        """The human's random generator."""
        return self.humans.rngs[self.index]

    @property
    def theta(self) -> float:
        """The compliance level of a constant model (other models have no single value: see ``compliance``)."""
        if not isinstance(self.compliance, ConstantCompliance):
            raise AttributeError(
                f"The driver's compliance {self.compliance!r} is not constant: read driver.compliance_probability "
                "(the value at the last step) or info['compliance_probability'] instead of driver.theta."
            )
        return self.compliance.theta

    @property
    def baseline_probs(self) -> np.ndarray | None:
        """The baseline distribution at the current state (None before the first observation)."""
        return self.humans.baseline_probs[self.index] if self.humans.observed[self.index] else None

    @property
    def baseline_action(self) -> int | None:
        """The human's own choice at the current state (None before the first observation)."""
        return int(self.humans.baseline_actions[self.index]) if self.humans.observed[self.index] else None

    @property
    def compliance_probability(self) -> float | None:
        """The probability of compliance that applied at the last :meth:`respond` (None before the first)."""
        theta = float(self.humans.compliance_probabilities[self.index])
        return None if np.isnan(theta) else theta

    @property
    def complied(self) -> bool:
        """Whether the human complied at the last :meth:`respond`."""
        return bool(self.humans.complied[self.index])

    @property
    def episode_steps(self) -> int:
        """Steps done in the current episode."""
        return int(self.humans.episode_steps[self.index])

    def seed(self, seed: int | None) -> None:
        """Seed the driver's random generator (see :meth:`SimulatedHumans.seed`)."""
        self.humans.seed(self.index, seed)

    def start_episode(self, baseline_probs: np.ndarray, situation: Any = None, seed: int | None = None) -> int:
        """Start an episode (see :meth:`SimulatedHumans.start_episodes`) and observe its first state.

        :param baseline_probs: the baseline distribution at the first state
        :param situation: what the compliance model sees there
        :param seed: the reset's seed (None: the stream goes on, once the driver has drawn)
        :return: the baseline action
        """
        self.situation = situation
        self.humans.start_episodes(self._rows, self._checked(baseline_probs)[None], [seed])
        return int(self.humans.baseline_actions[self.index])

    def observe(self, baseline_probs: np.ndarray, situation: Any = None) -> int:
        """Draw the human's own choice at a newly observed state.

        :param baseline_probs: the baseline distribution at that state (renormalized when its sum is within
            :data:`sb3_adherence.contract.PROBS_SUM_ATOL` of 1)
        :param situation: what the compliance model sees there (the wrapper passes the observation)
        :return: the baseline action
        """
        self.situation = situation
        self.humans.observe_one(self.index, self._checked(baseline_probs))
        return int(self.humans.baseline_actions[self.index])

    def respond(self, recommended_action: int) -> int:
        """Decide what the human executes at the current state.

        :param recommended_action: the recommendation
        :return: the executed action
        """
        if not self.humans.observed[self.index]:
            raise RuntimeError("SimulatedDriver.respond() called before observe(): reset the environment first.")
        return self.humans.respond_one(self.index, int(recommended_action), [self.situation])

    def transition_info(
        self, next_baseline_probs: np.ndarray, next_situation: Any = None, reward: float | None = None
    ) -> dict[str, Any]:
        """Observe the next state and return the step's info fields of the adherence contract.

        :param next_baseline_probs: the baseline distribution at the returned observation
        :param next_situation: what the compliance model sees at the returned observation
        :param reward: the step's reward, for compliance models that learn from outcomes
        :return: the contract's info fields
        """
        self.situation = next_situation
        self.humans.transition_one(self.index, self._checked(next_baseline_probs), reward)
        return info_values(self.humans.step_columns(self.index))

    def _checked(self, baseline_probs: Any) -> np.ndarray:
        """A checked distribution, shape (n_actions,)."""
        return check_baseline_probs(baseline_probs, self.n_actions, where=self.source)
