"""A simulated human who follows recommendations only part of the time: the one implementation of its response."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_adherence.contract import (
    BASELINE_ACTION,
    COMPLIANCE_PROBABILITY,
    EXECUTED_ACTION,
    NEXT_BASELINE_ACTION,
    NEXT_BASELINE_PROBS,
    RECOMMENDED_ACTION,
    check_baseline_probs,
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


class SimulatedDriver:
    """The partially compliant human: executes the recommendation with probability ``theta``, else its own choice.

    The human's own (baseline) choice at a state is drawn once, when the state is observed, so that the
    ``next_baseline_action`` reported for a state is the ``baseline_action`` of the step taken from it.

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
        self.compliance = make_compliance(theta)
        self.n_actions = n_actions
        self.source = source
        self.rng = np.random.default_rng()
        self.baseline_probs: np.ndarray | None = None
        self.baseline_action: int | None = None
        self.situation: Any = None
        #: The probability of compliance that applied at the last ``respond``, and whether the human complied.
        self.compliance_probability: float | None = None
        self.complied = False
        self.episode_steps = 0

    @property
    def theta(self) -> float:
        """The compliance level of a constant model (other models have no single value: see ``compliance``)."""
        if not isinstance(self.compliance, ConstantCompliance):
            raise AttributeError(
                f"The driver's compliance {self.compliance!r} is not constant: read driver.compliance_probability "
                "(the value at the last step) or info['compliance_probability'] instead of driver.theta."
            )
        return self.compliance.theta

    def seed(self, seed: int | None) -> None:
        """Seed the driver's random generator (its own stream, so the env's draws are not shifted).

        :param seed: the env's seed; ``None`` draws fresh entropy
        """
        # A fixed spawn key separates this stream from any generator seeded with the same integer.
        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0xADE,)))

    def start_episode(self, baseline_probs: np.ndarray, situation: Any = None) -> int:
        """Start an episode (the compliance model is told) and observe its first state.

        :param baseline_probs: the baseline distribution at the first state
        :param situation: what the compliance model sees there
        :return: the baseline action
        """
        self.compliance.start_episode()
        self.episode_steps = 0
        return self.observe(baseline_probs, situation)

    def observe(self, baseline_probs: np.ndarray, situation: Any = None) -> int:
        """Draw the human's own choice at a newly observed state.

        :param baseline_probs: the baseline distribution at that state (renormalized when its sum is within
            :data:`sb3_adherence.contract.PROBS_SUM_ATOL` of 1)
        :param situation: what the compliance model sees there (the wrapper passes the observation)
        :return: the baseline action
        """
        self.situation = situation
        self.baseline_probs = check_baseline_probs(baseline_probs, self.n_actions, where=self.source)
        self.baseline_action = int(sample_actions(self.baseline_probs, self.rng.random()))
        return self.baseline_action

    def respond(self, recommended_action: int) -> int:
        """Decide what the human executes at the current state.

        :param recommended_action: the recommendation
        :return: the executed action
        """
        if self.baseline_action is None:
            raise RuntimeError("SimulatedDriver.respond() called before observe(): reset the environment first.")
        try:
            theta = self.compliance.probability(self.situation, int(recommended_action))
        except ValueError as error:
            raise ValueError(f"At step {self.episode_steps} of the episode, {self.compliance!r}: {error}") from None
        self.compliance_probability = theta
        complied, executed = comply(int(recommended_action), self.baseline_action, self.rng.random(), theta)
        self.complied = bool(complied)
        return int(executed)

    def transition_info(
        self,
        recommended_action: int,
        executed_action: int,
        next_baseline_probs: np.ndarray,
        next_situation: Any = None,
        reward: float | None = None,
    ) -> dict[str, Any]:
        """Observe the next state and return the step's info fields of the adherence contract.

        :param recommended_action: the recommendation of this step
        :param executed_action: what the human did (see ``executed_action`` in :mod:`sb3_adherence.contract`)
        :param next_baseline_probs: the baseline distribution at the returned observation
        :param next_situation: what the compliance model sees at the returned observation
        :param reward: the step's reward, for compliance models that learn from outcomes
        :return: the contract's info fields
        """
        self.compliance.record_step(int(recommended_action), self.complied, reward)
        self.episode_steps += 1
        baseline_action = self.baseline_action
        next_baseline_action = self.observe(next_baseline_probs, next_situation)
        return {
            RECOMMENDED_ACTION: int(recommended_action),
            BASELINE_ACTION: baseline_action,
            EXECUTED_ACTION: int(executed_action),
            NEXT_BASELINE_ACTION: next_baseline_action,
            NEXT_BASELINE_PROBS: self.baseline_probs.copy(),
            COMPLIANCE_PROBABILITY: self.compliance_probability,
        }
