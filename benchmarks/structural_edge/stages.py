"""The structural edge's kinds of run: pretraining then a new driver (transfer), and recorded drives (offline)."""

from __future__ import annotations

import inspect
import os
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import DQN

from benchmarks.runner.envs import make_env
from benchmarks.runner.models import (
    DriverDistribution,
    algorithm_kwargs,
    build_model,
    curve_point,
    final_evaluation_env,
    greedy_policy,
    learn_with_curve,
    spec_record,
)
from benchmarks.runner.specs import Method, RunSpec
from benchmarks.runner.tables import TABLE_METRICS
from sb3_adherence.evaluation import run_episodes

#: A recommendation the driver itself makes with a probability below this is one the recorded drives hardly show.
UNSUPPORTED_PROBABILITY = 0.01
#: Per-episode metric: the share of an episode's recommendations below :data:`UNSUPPORTED_PROBABILITY`.
UNSUPPORTED = "unsupported_recommendations"
METRICS = (*TABLE_METRICS, UNSUPPORTED)
OFFLINE_METHOD = Method("AdherenceDQN (offline)", "adherence_dqn")
#: Where each recorded dataset's drives start: seeds no evaluation uses (the drives are training data).
DRIVE_SEED_START = 7_000_000


class SupportCheck(DriverDistribution):
    """Scores each recommendation against the driver's own distribution where it was made.

    ``unsupported`` is 1.0 after a step whose recommendation the driver itself makes with a probability below
    :data:`UNSUPPORTED_PROBABILITY` at that state, else 0.0.
    """

    unsupported = 0.0

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Score the recommendation, then step."""
        self.unsupported = float(self.probs[int(action)] < UNSUPPORTED_PROBABILITY)
        return super().step(action)


def evaluate(model: Any, env: gym.Env, seeds: Any) -> list[dict[str, float]]:
    """The model's greedy episodes, with the share of driver-unsupported recommendations in each (every split)."""
    return run_episodes(greedy_policy(model), SupportCheck(env), seeds, step_metrics={UNSUPPORTED: _unsupported})


def _unsupported(env: SupportCheck) -> float:
    return env.unsupported


def _stage(spec: RunSpec, method: str, theta: float, model: Any, curve: list, test: list, n_timesteps: int) -> dict:
    """One stage of a run in the shape :func:`~benchmarks.runner.tables.tidy_rows` reads."""
    record = spec_record(spec)
    record["spec"].update(method=method, theta=theta)
    record.update(curve=curve, test=test, n_timesteps=n_timesteps, n_updates=int(model._n_updates))
    if hasattr(model, "theta_hat"):
        record["theta_hat"] = model.theta_hat
        record["initial_theta"] = model.compliance_estimator.initial_theta
    return record


@dataclass(frozen=True)
class TransferSpec(RunSpec):
    """Pretrain at ``theta``, then zero-shot and fine-tuning on a driver at each of ``new_thetas``."""

    new_thetas: tuple[float, ...] = ()

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"transfer_{super().name}"

    def stage_inputs(self) -> tuple[Any, ...]:
        """The new drivers (in the cache key)."""
        return ("transfer", self.new_thetas)

    def execute(self) -> dict[str, Any]:
        """Do the run: pretraining (a from-scratch run at ``theta``), then each new driver from the pretrained model."""
        started, cpu_started = time.perf_counter(), time.process_time()
        budget = self.budget
        model, env_kwargs, n_timesteps = build_model(self)
        algorithm_class = type(model)
        curve, _, _ = learn_with_curve(
            model, n_timesteps, budget.curve(n_timesteps), make_env(self.theta, env_kwargs), budget.validation_seeds,
            evaluate,
        )  # fmt: skip
        test = evaluate(model, final_evaluation_env(model, self.theta, env_kwargs, budget.env_id), budget.test_seeds)
        stages = [_stage(self, self.method, self.theta, model, curve, test, n_timesteps)]
        with tempfile.TemporaryDirectory() as directory:
            model.save(os.path.join(directory, "model"))
            model.save_replay_buffer(os.path.join(directory, "buffer"))
            for index, theta in enumerate(self.new_thetas):
                env = make_env(theta, env_kwargs)
                tuned = algorithm_class.load(os.path.join(directory, "model"), env=env, device="cpu")
                tuned.load_replay_buffer(os.path.join(directory, "buffer"))
                tuned.set_random_seed(self.seed + 1000 * (index + 1))  # its own draws, the same on every rerun
                if hasattr(tuned, "reset_compliance_estimate"):
                    tuned.reset_compliance_estimate(tuned.compliance_estimator.initial_theta)
                validation_env = make_env(theta, env_kwargs)
                zero_shot = curve_point(tuned, validation_env, budget.validation_seeds, 0, evaluate)
                zero_shot_test = evaluate(tuned, make_env(theta, env_kwargs), budget.test_seeds)
                fine_curve, _, _ = learn_with_curve(
                    tuned, n_timesteps, budget.curve(n_timesteps), validation_env, budget.validation_seeds, evaluate,
                    reset_num_timesteps=False,
                )  # fmt: skip
                test = evaluate(tuned, final_evaluation_env(tuned, theta, env_kwargs, budget.env_id), budget.test_seeds)
                method = f"{self.method}_transfer"
                stages.append(_stage(self, method, theta, tuned, [], zero_shot_test, 0))
                stages.append(_stage(self, method, theta, tuned, [zero_shot, *fine_curve], test, n_timesteps))
        record = spec_record(self)
        record.update(stages=stages, n_timesteps=n_timesteps)
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}


#: Offline value estimates over the recorded states (every reward of LaneChange-v0 is <= 0, so is every true value).
VALUE_COLUMNS = ("q_max", "q_executed")


def value_estimates(model: Any, dataset: Any) -> dict[str, float]:
    """Mean ``max_u Q(x, u)`` and mean ``Q(x, executed action)`` over the recorded states."""
    import torch as th

    with th.no_grad():
        q_values = model.q_net(th.as_tensor(dataset.observations, device=model.device)).cpu().numpy()
    executed = q_values[np.arange(len(q_values)), dataset.executed_actions]
    return {"q_max": float(q_values.max(axis=1).mean()), "q_executed": float(executed.mean())}


def driver_value(dataset: Any, gamma: float) -> float:
    """Mean discounted return-to-go of the recorded drives: the value of the driver alone at the recorded states.

    Drives cut by the time limit are cut here too (their value after the cut is not in the data).
    """
    values, following, episode = np.zeros(len(dataset)), 0.0, None
    for row in range(len(dataset) - 1, -1, -1):
        if dataset.episode_ids[row] != episode:
            following, episode = 0.0, dataset.episode_ids[row]
        following = dataset.rewards[row] + gamma * following
        values[row] = following
    return float(values.mean())


@dataclass(frozen=True)
class OfflineSpec(RunSpec):
    """Record drives of the driver alone, train on them offline, optionally fine-tune online.

    :param n_drives: recorded drives (episodes), at seeds ``DRIVE_SEED_START + seed * n_drives + i``
    :param gradient_steps: offline learning-curve points (gradient steps); the last is the total
    :param conservative_weight: the CQL weight of ``learn_offline``
    :param fine_tune: also fine-tune online for the budget's steps from the offline start
    """

    n_drives: int = 1
    gradient_steps: tuple[int, ...] = ()
    conservative_weight: float = 0.0
    fine_tune: bool = False

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"{super().name}_alpha{self.conservative_weight:g}{'_finetuned' if self.fine_tune else ''}"

    def stage_inputs(self) -> tuple[Any, ...]:
        """The recorded data, the offline training and the fine-tuning (in the cache key)."""
        return ("offline", self.n_drives, self.gradient_steps, self.conservative_weight, self.fine_tune, "values")

    def execute(self) -> dict[str, Any]:
        """Do the run: record, learn offline with a curve on validation episodes, test, then fine-tune if asked."""
        from sb3_adherence import learn_offline, record_driver_drives

        started, cpu_started = time.perf_counter(), time.process_time()
        budget = self.budget
        # Online fine-tuning from a useful start: no random warm-up (the buffer holds the drives) and the final
        # exploration rate from the first step.
        kwargs, _, _ = algorithm_kwargs(self)
        final_eps = kwargs.get(
            "exploration_final_eps", inspect.signature(DQN).parameters["exploration_final_eps"].default
        )
        model, env_kwargs, n_timesteps = build_model(self, learning_starts=0, exploration_initial_eps=final_eps)
        dataset = record_driver_drives(
            make_env(0.0, env_kwargs, budget.env_id), self.n_drives, seed=DRIVE_SEED_START + self.seed * self.n_drives
        )
        validation_env = make_env(self.theta, env_kwargs, budget.env_id)
        curve, done = [], 0
        for point in self.gradient_steps:
            learn_offline(model, dataset, point - done, theta=self.theta, conservative_weight=self.conservative_weight,
                          add_dataset=done == 0)  # fmt: skip
            done = point
            point_record = curve_point(model, validation_env, budget.validation_seeds, 0, evaluate)
            curve.append({**point_record, "gradient_steps": point, **value_estimates(model, dataset)})
        test = evaluate(model, make_env(self.theta, env_kwargs, budget.env_id), budget.test_seeds)
        stages = [_stage(self, "adherence_dqn_offline", self.theta, model, curve, test, 0)]
        stages[0].update({key: curve[-1][key] for key in VALUE_COLUMNS})
        if self.fine_tune:
            fine_curve, _, _ = learn_with_curve(
                model, n_timesteps, budget.curve(n_timesteps), validation_env, budget.validation_seeds, evaluate
            )
            test_env = final_evaluation_env(model, self.theta, env_kwargs, budget.env_id)
            test = evaluate(model, test_env, budget.test_seeds)
            stages.append(
                _stage(self, "adherence_dqn_offline_finetuned", self.theta, model, [curve[-1], *fine_curve], test,
                       n_timesteps)
            )  # fmt: skip
        record = spec_record(self)
        record["spec"].update(conservative_weight=self.conservative_weight, fine_tune=self.fine_tune,
                              gradient_steps=list(self.gradient_steps), n_drives=self.n_drives)  # fmt: skip
        record.update(stages=stages, n_transitions=len(dataset), n_timesteps=n_timesteps,
                      driver_value=driver_value(dataset, model.gamma),
                      max_reward=float(dataset.rewards.max()))  # fmt: skip
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}
