"""The env and model factory of the benchmarks, and :func:`run`: train (unless the driver alone) and evaluate a run."""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.runner.envs import make_env, training_env
from benchmarks.runner.paths import ROOT
from benchmarks.runner.specs import ENV_ID, RunSpec
from sb3_adherence.adherence_dqn.offline import RESET_BASELINE_PROBS
from sb3_adherence.contract import (
    BASELINE_ACTION,
    COMPLIANCE_PROBABILITY,
    NEXT_BASELINE_PROBS,
    RECOMMENDED_ACTION,
)
from sb3_adherence.evaluation import run_driver_alone, run_episodes
from sb3_adherence.zoo_config import read_zoo_hyperparameters


def zoo_file(zoo_set: str, algo: str) -> str:
    """The path of ``zoo_configs/<zoo_set>/<algo>.yml``."""
    return os.path.join(ROOT, "zoo_configs", zoo_set, f"{algo}.yml")


def zoo_hyperparameters(zoo_set: str, algo: str, env_id: str = ENV_ID) -> tuple[dict[str, Any], dict[str, Any], int]:
    """The algorithm kwargs, env kwargs and ``n_timesteps`` of ``env_id`` in ``zoo_configs/<zoo_set>/<algo>.yml``."""
    from stable_baselines3 import DQN

    from sb3_adherence import AdherenceDQN

    # Each file is checked against the arguments of its own algorithm (a dqn.yml with an AdherenceDQN key fails).
    algo_class = DQN if algo == "dqn" else AdherenceDQN
    return read_zoo_hyperparameters(zoo_file(zoo_set, algo), env_id, algo_class)


def with_env_config(env_kwargs: dict[str, Any], env_config: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    """The zoo file's env kwargs with ``env_config`` merged into their ``config``."""
    if not env_config:
        return env_kwargs
    return {**env_kwargs, "config": {**(env_kwargs.get("config") or {}), **dict(env_config)}}


class InformativeSteps(gym.Wrapper):
    """Records the observation, recommendation and true compliance of each informative step.

    A step is informative where the recommendation differs from the human's own choice; the records check a learnt
    theta_hat(x, u) against the probability the simulated human used.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observations: list[np.ndarray] = []
        self.recommendations: list[int] = []
        self.probabilities: list[float] = []
        self._observation: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset and keep the observation the next recommendation is made from."""
        observation, info = self.env.reset(**kwargs)
        self._observation = observation
        return observation, info

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step and record the step if it was informative."""
        observation, reward, terminated, truncated, info = self.env.step(action)
        if info[RECOMMENDED_ACTION] != info[BASELINE_ACTION]:
            self.observations.append(self._observation)
            self.recommendations.append(int(info[RECOMMENDED_ACTION]))
            self.probabilities.append(float(info[COMPLIANCE_PROBABILITY]))
        self._observation = observation
        return observation, reward, terminated, truncated, info

    def calibration_error(self, model: Any) -> float:
        """Mean |theta_hat(x, u) - theta(x, u)| of ``model`` over the recorded steps (NaN without any)."""
        if not self.observations:
            return float("nan")
        theta_hat = model.predict_compliance(np.stack(self.observations))
        predicted = theta_hat[np.arange(len(self.recommendations)), self.recommendations]
        return float(np.mean(np.abs(predicted - np.array(self.probabilities))))


def algorithm_kwargs(spec: RunSpec) -> tuple[dict[str, Any], dict[str, Any], int]:
    """The run's algorithm kwargs (zoo file, then the budget's and the method's overrides), env kwargs and steps."""
    kwargs, env_kwargs, zoo_timesteps = zoo_hyperparameters(spec.zoo_set, spec.definition.algo, spec.budget.env_id)
    kwargs.update(dict(spec.budget.overrides))
    kwargs.update(dict(spec.definition.overrides))
    env_config = spec.env_config + spec.definition.env_config
    return kwargs, with_env_config(env_kwargs, env_config), spec.budget.n_timesteps or zoo_timesteps


def build_model(spec: RunSpec, **extra_kwargs: Any) -> tuple[Any, dict[str, Any], int]:
    """The method's untrained model at the spec's theta and seed, with the zoo file's hyperparameters.

    It trains on :func:`~benchmarks.runner.envs.training_env` (the zoo file's ``n_envs`` envs).

    :param extra_kwargs: algorithm kwargs applied after the zoo file's, the budget's and the method's overrides
    :return: (model, env kwargs, training steps of the budget)
    """
    import torch as th

    from benchmarks.variants import algorithm_class

    th.set_num_threads(1)  # runs go in parallel, one per core
    method = spec.definition
    kwargs, env_kwargs, n_timesteps = algorithm_kwargs(spec)
    kwargs.update(extra_kwargs)
    if n_timesteps <= kwargs.get("learning_starts", 100):
        warnings.warn(
            f"{spec.name}: {n_timesteps} training steps <= learning_starts {kwargs.get('learning_starts', 100)}: "
            "the learner takes no gradient step.",
            stacklevel=2,
        )
    if method.algo == "adherence_dqn":
        kwargs["theta"] = spec.theta if method.fixed_theta == "true" else method.fixed_theta
        if method.initial_theta is not None:
            kwargs["initial_theta"] = method.initial_theta
    algorithm = algorithm_class(method.algo, kwargs)
    env = training_env(spec, zoo_file(spec.zoo_set, method.algo), env_kwargs, kwargs.get("gamma", 0.99))
    model = algorithm("MlpPolicy", env, seed=spec.seed, device="cpu", **kwargs)
    return model, env_kwargs, n_timesteps


def final_evaluation_env(model: Any, theta: float, env_kwargs: dict[str, Any], env_id: str = ENV_ID) -> gym.Env:
    """The env of a trained model's test episodes: its training env if it trained on one, else a fresh single env.

    The test episodes meet the human where training left it (a drifting driver's clock goes on; for the other
    drivers a seeded reset makes this the same as a fresh env, which is what a vector env's run gets: see
    :func:`~benchmarks.runner.envs.make_training_env`).

    :param model: the trained model
    :param theta: the compliance of its (last) training env
    :param env_kwargs: the env kwargs it trained with
    :param env_id: the env it trained on
    """
    if model.n_envs == 1:
        return model.get_env().envs[0]
    return make_env(theta, env_kwargs, env_id)


def greedy_policy(model: Any) -> Any:
    """The model's greedy recommendation, as a function of the observation."""
    return lambda observation: int(model.predict(observation, deterministic=True)[0])


def q_values(model: Any, observation: np.ndarray) -> np.ndarray:
    """The model's Q-values of the actions at one observation."""
    import torch as th

    with th.no_grad():
        return model.q_net(model.policy.obs_to_tensor(observation)[0])[0].numpy()


def lane_changes_after(snapshot: Any, action: int, layout: Any) -> int:
    """How many lane changes to the ego's destination lanes would remain after ``action`` in ``snapshot``'s state."""
    from sb3_adherence.envs.lane_change.logic import LEFT, RIGHT, lane_changes_to_destination

    lane = snapshot.ego_lane + (action == RIGHT) - (action == LEFT)
    return abs(lane_changes_to_destination(np.array(lane), snapshot.ego_destination, layout.n_lanes,
                                           layout.right_turn_lanes))  # fmt: skip


def rule_default_policy(model: Any, rule: str, env: gym.Env, margin: float, checked: bool = False,
                        route_kept: bool = False) -> Callable[[Any], int]:  # fmt: skip
    """``rule``'s advice in ``env``, unless the model's Q-value of another action exceeds the rule's by ``margin``.

    Safe policy improvement in the spirit of baseline bootstrapping (Laroche et al. 2019): the rule where the learnt
    values do not clearly say otherwise, the model's best action where they do.

    :param checked: leave the rule only for an action that the rules' time-to-collision check allows
        (:func:`~sb3_adherence.envs.lane_change.recommenders.change_too_close`)
    :param route_kept: leave the rule only for an action that adds no lane change to those still to make to the
        ego's destination lanes (:func:`~sb3_adherence.envs.lane_change.logic.lane_changes_to_destination`)
    """
    from sb3_adherence.envs.lane_change.logic import KEEP
    from sb3_adherence.envs.lane_change.recommenders import RULES, change_too_close, rule_policy

    advice, lane_change = rule_policy(RULES[rule], env), env.unwrapped
    layout = lane_change.layout

    def allowed(snapshot: Any, action: int, rule_action: int) -> bool:
        if action == rule_action:
            return True
        if checked and change_too_close(snapshot, action):
            return False
        return not route_kept or (lane_changes_after(snapshot, action, layout)
                                  <= lane_changes_after(snapshot, KEEP, layout))

    def policy(observation: Any) -> int:
        values, rule_action = q_values(model, observation), advice(observation)
        if checked or route_kept:
            snapshot = lane_change.snapshot()
            values = np.array([value if allowed(snapshot, action, rule_action) else -np.inf
                               for action, value in enumerate(values)])  # fmt: skip
        best = int(np.argmax(values))
        return best if values[best] - values[rule_action] > margin else rule_action

    return policy


def shielded_policy(model: Any, env: gym.Env) -> Callable[[Any], int]:
    """The model's greedy advice, a change toward a leader within the rule's time to collision replaced by keep."""
    from sb3_adherence.envs.lane_change.logic import KEEP
    from sb3_adherence.envs.lane_change.recommenders import change_too_close

    greedy, lane_change = greedy_policy(model), env.unwrapped

    def policy(observation: Any) -> int:
        action = greedy(observation)
        return KEEP if change_too_close(lane_change.snapshot(), action) else action

    return policy


def rule_default_evaluations(model: Any, spec: RunSpec, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The test episodes of the model with its method's ``default_rule`` (see :class:`~benchmarks.runner.specs.Method`).

    Each on a fresh env (as the test episodes of a vector env's run): ``{"rule": name, "margins": {margin: episodes},
    "shielded": episodes}``.
    """
    from benchmarks.runner.specs import RULE_DEFAULT_MARGINS

    rule, env_id, seeds = spec.definition.default_rule, spec.budget.env_id, spec.budget.test_seeds
    margins = {}
    for margin in RULE_DEFAULT_MARGINS:
        env = make_env(spec.theta, env_kwargs, env_id)
        margins[f"{margin:g}"] = run_episodes(rule_default_policy(model, rule, env, margin), env, seeds)
    env = make_env(spec.theta, env_kwargs, env_id)
    return {"rule": rule, "margins": margins, "shielded": run_episodes(shielded_policy(model, env), env, seeds)}


def greedy_episodes(model: Any, env: gym.Env, seeds: Any) -> list[dict[str, float]]:
    """The model's greedy episodes at ``seeds`` (:func:`run_episodes`)."""
    return run_episodes(greedy_policy(model), env, seeds)


def curve_point(
    model: Any, env: gym.Env, seeds: Any, timesteps: int, evaluate: Callable = greedy_episodes
) -> dict[str, Any]:
    """A learning-curve point: ``evaluate(model, env, seeds)`` (and the model's theta_hat, if it has one)."""
    from sb3_adherence import AdherenceDQN

    point = {"timesteps": timesteps, "episodes": evaluate(model, env, seeds)}
    if isinstance(model, AdherenceDQN):
        point["theta_hat"] = model.theta_hat
    return point


def learn_with_curve(
    model: Any,
    n_timesteps: int,
    curve_steps: Any,
    validation_env: gym.Env,
    validation_seeds: Any,
    evaluate: Callable = greedy_episodes,
    keep_best: bool = False,
    **learn_kwargs: Any,
) -> tuple[list[dict[str, Any]], float, float]:
    """``model.learn(n_timesteps)``, with a learning-curve point on the validation episodes at each of ``curve_steps``.

    The step counts are transitions counted from the start of this call (also when ``reset_num_timesteps=False``
    continues an earlier training). On N envs a vector step adds N transitions: a point is taken after the first
    vector step that reaches its count, filed under that count, with the transitions trained so far in
    ``trained_timesteps`` where they differ (by at most N - 1).

    :param evaluate: ``(model, env, seeds) -> episodes`` of each point (default: :func:`greedy_episodes`)
    :param keep_best: at the end, give the model the policy weights of the point with the highest mean validation
        return (the first of equals), as rl-zoo keeps its ``best_model``; that point is marked ``"kept": True``

    :return: (the curve points, the wall and CPU seconds the evaluations took)
    """
    from stable_baselines3.common.callbacks import BaseCallback

    curve: list[dict[str, Any]] = []
    pending = sorted(step for step in set(curve_steps) if step > 0)  # a count of 0 is never reached by a step
    evaluation_seconds = [0.0, 0.0]  # wall, CPU
    best: dict[str, Any] = {}  # with keep_best: the best point so far and a copy of its policy weights

    class LearningCurve(BaseCallback):
        """Validation episodes (and theta_hat) at each learning-curve step count."""

        def _on_training_start(self) -> None:
            self.start = self.num_timesteps

        def _on_step(self) -> bool:
            trained = self.num_timesteps - self.start
            while pending and pending[0] <= trained:
                evaluation_started = time.perf_counter(), time.process_time()
                point = curve_point(model, validation_env, validation_seeds, pending.pop(0), evaluate)
                if point["timesteps"] != trained:
                    point["trained_timesteps"] = trained
                curve.append(point)
                mean_return = float(np.mean([episode["return"] for episode in point["episodes"]]))
                if keep_best and (not best or mean_return > best["return"]):
                    weights = {key: value.detach().clone() for key, value in model.policy.state_dict().items()}
                    best.update(point=point, weights=weights, **{"return": mean_return})
                evaluation_seconds[0] += time.perf_counter() - evaluation_started[0]
                evaluation_seconds[1] += time.process_time() - evaluation_started[1]
            return True

    model.learn(n_timesteps, callback=LearningCurve(), **learn_kwargs)
    if best:
        model.policy.load_state_dict(best["weights"])
        best["point"]["kept"] = True
    return curve, evaluation_seconds[0], evaluation_seconds[1]


class DriverDistribution(gym.Wrapper):
    """Keeps ``probs``, the driver's own distribution over actions at the current observation.

    Read from the contract: the reset info's ``baseline_probs`` (LaneChange-v0 gives it), then each step info's
    ``next_baseline_probs``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.probs = np.empty(0)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset and keep the driver's distribution at the initial state."""
        observation, info = self.env.reset(**kwargs)
        if RESET_BASELINE_PROBS not in info:
            raise KeyError(f"{type(self).__name__} needs the driver's distribution in the reset info: "
                           f"{RESET_BASELINE_PROBS!r}.")  # fmt: skip
        self.probs = np.asarray(info[RESET_BASELINE_PROBS])
        return observation, info

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step and keep the driver's distribution at the next state."""
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.probs = np.asarray(info[NEXT_BASELINE_PROBS])
        return observation, reward, terminated, truncated, info


def untrained_episodes(spec: RunSpec) -> Callable[[Any], list[dict[str, float]]]:
    """``seeds -> episodes`` of a method without training: the driver alone, or a rule followed with probability theta.

    Both in the zoo file's env (with the spec's env config); each call meets a fresh env. A method with
    ``rollouts`` is the rollout planner on its rule (its rollouts seeded by the spec's seed).
    """
    import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
    from sb3_adherence.envs.lane_change.planner import RolloutPlanner
    from sb3_adherence.envs.lane_change.recommenders import RULES, rule_policy

    env_id = spec.budget.env_id
    _, env_kwargs, _ = zoo_hyperparameters(spec.zoo_set, "adherence_dqn", env_id)
    env_kwargs = with_env_config(env_kwargs, spec.env_config)
    name = spec.definition.recommender
    if name is None:
        return lambda seeds: run_driver_alone(env_kwargs, seeds, env_id)
    if name not in RULES:
        raise KeyError(f"Method {spec.method!r}: no recommender {name!r}; use one of {sorted(RULES)}.")

    def rule_episodes(seeds: Any) -> list[dict[str, float]]:
        env = make_env(spec.theta, env_kwargs, env_id)
        rollouts, definition = spec.definition.rollouts, spec.definition
        policy = (RolloutPlanner(RULES[name], env, rollouts, spec.seed, definition.rollout_standard_errors)
                  if rollouts else rule_policy(RULES[name], env))  # fmt: skip
        return run_episodes(policy, env, seeds)

    return rule_episodes


def run(spec: RunSpec) -> dict[str, Any]:
    """Train (unless a method without training) and evaluate one method at one theta and seed.

    :return: the spec, the per-episode metrics on the test episodes (``test``) and at each learning-curve point
        on the validation episodes (``curve``), theta_hat, the number of gradient steps, and the wall and CPU
        seconds taken (in all and in training; CPU time does not depend on how busy the machine is); for a trained
        method also ``model_zip``, the model that played the test episodes as the bytes of SB3's ``save``
        (:func:`~benchmarks.runner.cache.store` writes them next to the result,
        :func:`~benchmarks.runner.saved_models.load_trained_model` reads them)
    """
    from benchmarks.runner.saved_models import saved_model  # which imports this module
    from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN

    budget, method = spec.budget, spec.definition
    started, cpu_started = time.perf_counter(), time.process_time()
    record = spec_record(spec)
    if method.algo is None:
        episodes = untrained_episodes(spec)
        record.update(
            n_timesteps=0,
            curve=[{"timesteps": 0, "episodes": episodes(budget.validation_seeds)}],
            test=episodes(budget.test_seeds),
            n_updates=0,
            train_seconds=0.0,
            train_cpu_seconds=0.0,
        )
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}

    model, env_kwargs, n_timesteps = build_model(spec)
    curve, evaluation_wall, evaluation_cpu = learn_with_curve(
        model,
        n_timesteps,
        budget.curve(n_timesteps),
        make_env(spec.theta, env_kwargs, budget.env_id),
        budget.validation_seeds,
        keep_best=budget.keep_best,
    )
    train_seconds = time.perf_counter() - started - evaluation_wall
    train_cpu_seconds = time.process_time() - cpu_started - evaluation_cpu
    if method.rule_margin is not None:  # the test is the rule with the model's deviations, nothing else
        env = make_env(spec.theta, env_kwargs, budget.env_id)
        policy = rule_default_policy(model, str(method.default_rule), env, method.rule_margin,
                                     checked=method.ttc_checked, route_kept=method.route_kept)  # fmt: skip
        test = run_episodes(policy, env, budget.test_seeds)
    else:
        test_episodes_env = InformativeSteps(final_evaluation_env(model, spec.theta, env_kwargs, spec.budget.env_id))
        test = greedy_episodes(model, test_episodes_env, budget.test_seeds)
    record.update(
        n_timesteps=n_timesteps,
        curve=curve,
        test=test,
        n_updates=int(model._n_updates),
        train_seconds=train_seconds,
        train_cpu_seconds=train_cpu_seconds,
        model_zip=saved_model(model),
    )
    if method.default_rule is not None and method.rule_margin is None:
        record["rule_default"] = rule_default_evaluations(model, spec, env_kwargs)
    if model.n_envs > 1:  # in the record only where set, so that the one-env records stay as they were
        record["n_envs"] = model.n_envs
    if isinstance(model, AdherenceDQN):
        record["theta_hat"] = model.theta_hat
        record["initial_theta"] = model.compliance_estimator.initial_theta
        if isinstance(model, ContextualAdherenceDQN):
            record["compliance_calibration_error"] = test_episodes_env.calibration_error(model)
    return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}


def spec_record(spec: RunSpec) -> dict[str, Any]:
    """The ``spec`` entry of a run's result: what the tidy table files it under."""
    record: dict[str, Any] = {"spec": {"method": spec.method, "theta": spec.theta, "seed": spec.seed,
                                       "zoo_set": spec.zoo_set}}  # fmt: skip
    if spec.env_config:
        record["spec"]["env_config"] = dict(spec.env_config)
    return record
