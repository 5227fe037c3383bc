"""The runs of ``benchmarks.study_recommender``: recommenders evaluated against a study participant's fitted human.

A :class:`StudyRunSpec` is a run of the runner's cache (:mod:`~benchmarks.runner.cache`) whose inputs include the
participant's fit (:attr:`StudyRunSpec.fit_key`): the same logs give the same fit and the same cached runs. It
trains (unless a rule or the person alone) and evaluates against the fitted person
(:func:`~sb3_adherence.study.fit.fitted_human_env`, with the model the likelihood-ratio test prefers), on the
budget's validation and test episodes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.runner.specs import METHODS, PAPER_THETA, Method, RunSpec

#: AdherenceDQN trained against the participant's fitted human (made from their logs).
FROM_LOGS = "adherence_dqn_from_logs"
#: AdherenceDQN trained against the project's default simulated driver (the tuned zoo file's env, theta 0.5).
GENERIC = "adherence_dqn_generic"
#: The fitted person driving alone (the fitted theta set to 0: every action their own).
PERSON_ALONE = "person_alone"
STUDY_METHODS: dict[str, Method] = {
    FROM_LOGS: Method("AdherenceDQN learnt from the logs (against the fitted person)", "adherence_dqn"),
    GENERIC: Method(f"AdherenceDQN generic (against the default driver, theta {PAPER_THETA:g})", "adherence_dqn"),
    PERSON_ALONE: Method("The fitted person alone", None),
}


def fit_key(fit: Any) -> str:
    """A short hash of what a fit gives the fitted human: theta, the contextual weights, the own policy."""
    own = sorted((cell, np.round(probs, 12).tolist()) for cell, probs in fit.own_policy.cell_probs.items())
    overall = np.round(fit.own_policy.overall, 12).tolist()
    values = (round(fit.theta, 12), np.round(fit.weights, 12).tolist(), own, overall, fit.prefers_contextual)
    return hashlib.sha256(repr(values).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StudyRunSpec(RunSpec):
    """A run against a participant's fitted human (``theta``: the fitted constant theta, rounded, for the tables).

    :param fit_key: :func:`fit_key` of ``fit`` (in the cache key)
    :param fit: the participant's :class:`~sb3_adherence.study.fit.ComplianceFit`
    :param study_env: the study's env config (``StudySpec.env``)
    """

    fit_key: str = ""
    fit: Any = field(default=None, compare=False, repr=False)
    study_env: Any = field(default=None, compare=False, repr=False)

    def stage_inputs(self) -> tuple[Any, ...]:
        """The fit and the study's env config decide the result too."""
        return (self.fit_key, tuple(sorted(self.study_env.as_dict().items())))

    def person_env(self, theta: float | None = None) -> gym.Env:
        """The fitted person (with the model the likelihood-ratio test prefers), or with another constant theta."""
        from sb3_adherence.study.fit import fitted_human_env

        if theta is not None:
            return fitted_human_env(dataclasses.replace(self.fit, theta=theta), self.study_env, contextual=False)
        return fitted_human_env(self.fit, self.study_env, contextual=self.fit.prefers_contextual)

    def execute(self) -> dict[str, Any]:
        """Train (the two learners) and evaluate against the fitted person on the validation and test episodes."""
        import torch as th

        from benchmarks.runner.envs import make_env
        from benchmarks.runner.models import algorithm_kwargs, greedy_episodes, learn_with_curve, spec_record
        from sb3_adherence import AdherenceDQN
        from sb3_adherence.envs.lane_change.logic import KEEP
        from sb3_adherence.envs.lane_change.recommenders import RULES, rule_policy
        from sb3_adherence.evaluation import run_episodes

        th.set_num_threads(1)  # runs go in parallel, one per core
        started, cpu_started = time.perf_counter(), time.process_time()
        budget, record = self.budget, spec_record(self)
        if self.definition.algo is None:
            env = self.person_env(0.0 if self.method == PERSON_ALONE else None)
            policy = rule_policy(RULES[self.definition.recommender], env) if self.definition.recommender else (
                lambda observation: KEEP)  # fmt: skip
            record.update(n_timesteps=0, n_updates=0, test=run_episodes(policy, env, budget.test_seeds),
                          curve=[{"timesteps": 0, "episodes": run_episodes(policy, env, budget.validation_seeds)}])
        else:
            kwargs, env_kwargs, n_timesteps = algorithm_kwargs(self)
            train_env = self.person_env() if self.method == FROM_LOGS else make_env(PAPER_THETA, env_kwargs)
            model = AdherenceDQN("MlpPolicy", train_env, seed=self.seed, device="cpu", **kwargs)
            curve, _, _ = learn_with_curve(model, n_timesteps, budget.curve(n_timesteps), self.person_env(),
                                           budget.validation_seeds)  # fmt: skip
            record.update(n_timesteps=n_timesteps, curve=curve, n_updates=int(model._n_updates),
                          test=greedy_episodes(model, self.person_env(), budget.test_seeds),
                          theta_hat=model.theta_hat)  # fmt: skip
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}


def study_specs(
    preset: str, budget: Any, fit: Any, study_env: Any, seeds: Any, rules: tuple[str, ...]
) -> list[RunSpec]:
    """The two learners at each training seed, the fitted person alone and each rule (one run each)."""
    theta, key = round(float(fit.theta), 3), fit_key(fit)

    def spec(method: str, seed: int, definition: Method) -> StudyRunSpec:
        return StudyRunSpec(preset, method, theta, seed, budget, definition, (), key, fit, study_env)

    runs = [spec(method, seed, STUDY_METHODS[method]) for method in (FROM_LOGS, GENERIC) for seed in seeds]
    runs.append(spec(PERSON_ALONE, 0, STUDY_METHODS[PERSON_ALONE]))
    return runs + [spec(rule, 0, METHODS[rule]) for rule in rules]
