"""The paper's comparison (Sun, Bang, Malikopoulos 2025, Table II) on LaneChange-v0, with confidence intervals.

Methods, all with the same training budget and evaluated on the same fixed set of seeded test episodes:

- ``baseline``: the driver alone (it ignores every recommendation);
- ``regular_dqn``: SB3's DQN unchanged, on the same env (partial compliance is noise to it);
- ``full_compliance_dqn``: AdherenceDQN with theta fixed to 1 (Q on executed actions, assumes full compliance);
- ``adherence_dqn_oracle``: AdherenceDQN with theta fixed to the true value;
- ``adherence_dqn``: AdherenceDQN with theta estimated online.

A theta sweep then compares AdherenceDQN, regular DQN and the baseline at several true compliance levels.
Hyperparameters come from the rl-zoo files in ``zoo_configs/`` (one place for them); learning curves are
measured on validation episodes, never on the test episodes. Statistics (IQM, CIs across training seeds,
probability of improvement) come from ``benchmarks/stats.py`` (rliable), on the tidy per-run table.

    python benchmarks/paper_table.py --preset quick --output     # < 30 min on 2 cores
    python benchmarks/paper_table.py --preset paper --output     # the paper's budget
    python benchmarks/paper_table.py --preset quick --executor ray --address auto   # on a Ray cluster

This module is also the runner of ``benchmarks/adherence_map.py``: a run (:class:`RunSpec`) is trained and
evaluated by :func:`run`, cached as it finishes under ``<cache dir>/runs/<preset>/`` (a second call redoes only
what is missing) and run in parallel by :func:`run_all`, locally or as Ray tasks.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

BENCHMARKS = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, BENCHMARKS)
import stats  # noqa: E402
from common import provenance, provenance_markdown, run_commits_markdown  # noqa: E402

from sb3_adherence.adherence_dqn.offline import RESET_BASELINE_PROBS  # noqa: E402
from sb3_adherence.contract import (  # noqa: E402
    BASELINE_ACTION,
    COMPLIANCE_PROBABILITY,
    NEXT_BASELINE_PROBS,
    RECOMMENDED_ACTION,
)
from sb3_adherence.evaluation import read_zoo_hyperparameters, run_driver_alone, run_episodes  # noqa: E402

ROOT = os.path.dirname(BENCHMARKS)
#: The committed results (written only with ``--output``) and the default run cache (``runs/``, committed too).
RESULTS = os.path.join(ROOT, "benchmarks", "results")
#: Where reports go unless ``--output`` or ``--results-dir`` is given (git-ignored).
SCRATCH = os.path.join(ROOT, "logs", "benchmarks")
ENV_ID = "LaneChange-v0"
PAPER_THETA = 0.5
# Test episodes: seeds TEST_SEED_START + i. Never looked at while designing the scenario (whose checks used
# seeds 0.. and 1_000_000..) or choosing hyperparameters (validation seeds).
TEST_SEED_START = 3_000_000
VALIDATION_SEED_START = 2_000_000  # learning-curve episodes, disjoint from the test episodes
#: Bumped when a cached result's format or meaning changes: older results are then redone.
RESULT_FORMAT = 3
#: Columns of the tidy per-run table, besides the metrics.
RUN_COLUMNS = ("theta", "method", "seed", "timesteps", "split")
#: Per-run metrics of the tidy table (episode means within the run; travel time over the drives that finished).
TABLE_METRICS = (
    "return", "travel_time", "average_speed_kmh", "crashed", "lane_changes",
    "speed", "lane_change", "safety", "missed_lane_change",
)  # fmt: skip


@dataclass(frozen=True)
class Budget:
    """What one run does: its hyperparameter set, training steps and evaluation episodes.

    :param zoo_set: which ``zoo_configs/<set>/`` hyperparameters to use (a method may name its own)
    :param n_timesteps: training steps (None: the zoo file's ``n_timesteps``)
    :param n_test_episodes: test episodes of the final evaluation
    :param n_validation_episodes: validation episodes per learning-curve point
    :param n_curve_points: learning-curve points evenly spaced over the budget (when ``curve_timesteps`` is empty)
    :param curve_timesteps: the step counts of the learning-curve points
    :param overrides: (key, value) pairs replacing the zoo file's algorithm kwargs
    :param test_seed_start: the test episodes are seeds ``test_seed_start + i``
    :param validation_seed_start: the learning-curve episodes are seeds ``validation_seed_start + i``
    """

    zoo_set: str
    n_timesteps: int | None
    n_test_episodes: int
    n_validation_episodes: int
    n_curve_points: int = 0
    curve_timesteps: tuple[int, ...] = ()
    overrides: tuple[tuple[str, Any], ...] = ()
    test_seed_start: int = TEST_SEED_START
    validation_seed_start: int = VALIDATION_SEED_START

    def curve(self, n_timesteps: int) -> tuple[int, ...]:
        """The learning-curve step counts of a run of ``n_timesteps``."""
        if self.curve_timesteps:
            return self.curve_timesteps
        interval = max(1, n_timesteps // max(1, self.n_curve_points))
        return tuple(range(interval, n_timesteps + 1, interval))

    @property
    def test_seeds(self) -> range:
        """The seeds of the test episodes."""
        return range(self.test_seed_start, self.test_seed_start + self.n_test_episodes)

    @property
    def validation_seeds(self) -> range:
        """The seeds of the validation episodes (of each learning-curve point)."""
        return range(self.validation_seed_start, self.validation_seed_start + self.n_validation_episodes)


@dataclass(frozen=True)
class Preset:
    """A paper-table benchmark: the budget of each run, seeds and the theta sweep.

    :param budget: what each run does
    :param n_seeds: training seeds per method in the table
    :param sweep_thetas: true compliance levels of the sweep
    :param n_sweep_seeds: training seeds per method and theta in the sweep
    """

    budget: Budget
    n_seeds: int
    sweep_thetas: tuple[float, ...]
    n_sweep_seeds: int


PRESETS = {
    "quick": Preset(Budget("tuned", 20_000, 50, 5, n_curve_points=8), 3, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 1),
    "paper": Preset(Budget("paper", None, 100, 10, n_curve_points=20), 5, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 3),
    # A few hundred steps of every method for the test suite. With the zoo file's learning_starts (1000) no learner
    # would take a gradient step and every method would act alike; from step 50 at lr 1e-3, each takes 350 steps
    # and the methods' policies differ.
    "smoke": Preset(
        Budget("tuned", 400, 3, 1, n_curve_points=2, overrides=(("learning_starts", 50), ("learning_rate", 1e-3))),
        2,
        (0.5,),
        1,
    ),
}


@dataclass(frozen=True)
class Method:
    """A compared method.

    :param label: name in tables and plots
    :param algo: zoo algorithm (``dqn`` or ``adherence_dqn``); None for the driver alone
    :param fixed_theta: AdherenceDQN's theta: None = estimated online, ``"true"`` = the env's true theta
    :param zoo_set: its own ``zoo_configs/<set>/`` (None: the budget's)
    :param initial_theta: AdherenceDQN's estimate before any informative step (None: the algorithm's default)
    :param overrides: (key, value) pairs replacing the zoo file's algorithm kwargs for this method (after the
        budget's); in the cache key only where set (see :func:`inputs_fingerprint`)
    """

    label: str
    algo: str | None
    fixed_theta: float | str | None = None
    zoo_set: str | None = None
    initial_theta: float | None = None
    overrides: tuple[tuple[str, Any], ...] = field(default=(), repr=False)


METHODS: dict[str, Method] = {
    "baseline": Method("Baseline", None),
    "regular_dqn": Method("Regular DQN", "dqn"),
    "full_compliance_dqn": Method("Full-compliance DQN", "adherence_dqn", 1.0),
    "adherence_dqn_oracle": Method("AdherenceDQN (oracle theta)", "adherence_dqn", "true"),
    "adherence_dqn": Method("AdherenceDQN (estimated theta)", "adherence_dqn"),
    # Of the adherence map (benchmarks/adherence_map.py):
    "regular_dqn_paper_hp": Method("Regular DQN (paper hyperparameters)", "dqn", zoo_set="paper"),
    "adherence_dqn_paper_hp": Method("AdherenceDQN (paper hyperparameters)", "adherence_dqn", zoo_set="paper"),
    "adherence_dqn_initial_theta_0.9": Method("AdherenceDQN (theta_hat from 0.9)", "adherence_dqn", initial_theta=0.9),
    # Of the algorithm variants (benchmarks/algorithm_variants.py): double Q for both, exploration for AdherenceDQN.
    "regular_dqn_double": Method("Regular DQN (double Q)", "dqn", overrides=(("double_q", True),)),
    "adherence_dqn_double": Method("AdherenceDQN (double Q)", "adherence_dqn", overrides=(("double_q", True),)),
    "adherence_dqn_informative_exploration": Method(
        "AdherenceDQN (informative exploration)", "adherence_dqn", overrides=(("exploration", "informative"),)
    ),
    # Of the dynamic-compliance benchmark (benchmarks/dynamic_compliance.py):
    "adherence_dqn_contextual": Method(
        "AdherenceDQN (contextual theta)", "adherence_dqn", overrides=(("compliance_model", "contextual"),)
    ),
}
TABLE_METHODS = ("baseline", "regular_dqn", "full_compliance_dqn", "adherence_dqn_oracle", "adherence_dqn")
SWEEP_METHODS = ("baseline", "regular_dqn", "adherence_dqn")

#: metric -> (label, paper's baseline / regular RL / adherence-aware RL values, or None)
METRICS: dict[str, tuple[str, tuple[float, float, float] | None]] = {
    "average_speed_kmh": ("Average speed (km/h)", (23.47, 29.56, 31.02)),
    "travel_time": ("Travel time (s)", (38.83, 35.05, 34.65)),
    "return": ("Cumulative reward", (265.97, 600.79, 874.9)),
    "speed": ("Speed reward", (476.01, 850.03, 1147.92)),
    "lane_change": ("Unnecessary-changing cost", (-29.50, -22.69, -3.29)),
    "safety": ("Safety cost", (-150.78, -198.62, -179.17)),
    "missed_lane_change": ("Missing-changing cost", (-29.76, -27.95, -23.09)),
    "lane_changes": ("Lane changes", None),
    "crashed": ("Crash rate", None),
}


@dataclass(frozen=True)
class RunSpec:
    """One training-and-evaluation run; it carries everything :func:`run` needs (also on a remote worker).

    :param preset: name of the preset (the cache folder)
    :param method: name of the method
    :param theta: the env's true compliance
    :param seed: training seed
    :param budget: what the run does
    :param definition: the method
    :param env_config: (key, value) pairs of the env's ``config`` (e.g. its compliance model); default: the zoo
        file's env
    """

    preset: str
    method: str
    theta: float
    seed: int
    budget: Budget = field(compare=False)
    definition: Method = field(compare=False)
    env_config: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        """File name of the cached result (the env config's values in it, so that each env has its own)."""
        config = "".join(f"_{key}-{value}" for key, value in self.env_config)
        return f"{self.method}_theta{self.theta:g}{config}_seed{self.seed}"

    @property
    def zoo_set(self) -> str:
        """The hyperparameter set the run uses."""
        return self.definition.zoo_set or self.budget.zoo_set

    def execute(self) -> dict[str, Any]:
        """Do the run (:func:`run`); a kind of run with other stages (e.g. ``structural_edge.py``) overrides this."""
        return run(self)

    def stage_inputs(self) -> tuple[Any, ...]:
        """What else decides the result of a kind of run that overrides :meth:`execute` (in its cache key)."""
        return ()


def make_specs(
    preset: str, budget: Budget, method: str, thetas: Any, seeds: Any, env_config: tuple[tuple[str, Any], ...] = ()
) -> list[RunSpec]:
    """The runs of ``method`` (a key of :data:`METHODS`) at each theta and seed, in the env with ``env_config``."""
    return [
        RunSpec(preset, method, float(t), int(s), budget, METHODS[method], tuple(env_config))
        for t in thetas
        for s in seeds
    ]


def driver_alone_specs(preset: str, budget: Budget) -> list[RunSpec]:
    """The driver alone's run: it ignores every recommendation, so one run with no training seed serves every theta."""
    return make_specs(preset, budget, "baseline", [PAPER_THETA], [0])


def zoo_hyperparameters(zoo_set: str, algo: str) -> tuple[dict[str, Any], dict[str, Any], int]:
    """The algorithm kwargs, env kwargs and ``n_timesteps`` of ``zoo_configs/<zoo_set>/<algo>.yml``."""
    return read_zoo_hyperparameters(os.path.join(ROOT, "zoo_configs", zoo_set, f"{algo}.yml"), ENV_ID)


def make_env(theta: float, env_kwargs: dict[str, Any]) -> gym.Env:
    """The benchmark's env at true compliance ``theta``."""
    import sb3_adherence  # noqa: F401  (registers LaneChange-v0)

    return gym.make(ENV_ID, **{**env_kwargs, "theta": theta})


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
    kwargs, env_kwargs, zoo_timesteps = zoo_hyperparameters(spec.zoo_set, spec.definition.algo)
    kwargs.update(dict(spec.budget.overrides))
    kwargs.update(dict(spec.definition.overrides))
    return kwargs, with_env_config(env_kwargs, spec.env_config), spec.budget.n_timesteps or zoo_timesteps


def build_model(spec: RunSpec, **extra_kwargs: Any) -> tuple[Any, dict[str, Any], int]:
    """The method's untrained model at the spec's theta and seed, with the zoo file's hyperparameters.

    :param extra_kwargs: algorithm kwargs applied after the zoo file's, the budget's and the method's overrides
    :return: (model, env kwargs, training steps of the budget)
    """
    import torch as th
    from variants import algorithm_class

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
    model = algorithm("MlpPolicy", make_env(spec.theta, env_kwargs), seed=spec.seed, device="cpu", **kwargs)
    return model, env_kwargs, n_timesteps


def greedy_policy(model: Any) -> Any:
    """The model's greedy recommendation, as a function of the observation."""
    return lambda observation: int(model.predict(observation, deterministic=True)[0])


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
    **learn_kwargs: Any,
) -> tuple[list[dict[str, Any]], float, float]:
    """``model.learn(n_timesteps)``, with a learning-curve point on the validation episodes at each of ``curve_steps``.

    The step counts are counted from the start of this call (also when ``reset_num_timesteps=False`` continues an
    earlier training).

    :param evaluate: ``(model, env, seeds) -> episodes`` of each point (default: :func:`greedy_episodes`)

    :return: (the curve points, the wall and CPU seconds the evaluations took)
    """
    from stable_baselines3.common.callbacks import BaseCallback

    curve: list[dict[str, Any]] = []
    wanted = set(curve_steps)
    evaluation_seconds = [0.0, 0.0]  # wall, CPU

    class LearningCurve(BaseCallback):
        """Validation episodes (and theta_hat) at each learning-curve step count."""

        def _on_training_start(self) -> None:
            self.start = self.num_timesteps

        def _on_step(self) -> bool:
            if self.num_timesteps - self.start in wanted:
                evaluation_started = time.perf_counter(), time.process_time()
                curve.append(
                    curve_point(model, validation_env, validation_seeds, self.num_timesteps - self.start, evaluate)
                )
                evaluation_seconds[0] += time.perf_counter() - evaluation_started[0]
                evaluation_seconds[1] += time.process_time() - evaluation_started[1]
            return True

    model.learn(n_timesteps, callback=LearningCurve(), **learn_kwargs)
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


def run(spec: RunSpec) -> dict[str, Any]:
    """Train (unless baseline) and evaluate one method at one theta and seed.

    :return: the spec, the per-episode metrics on the test episodes (``test``) and at each learning-curve point
        on the validation episodes (``curve``), theta_hat, the number of gradient steps, and the wall and CPU
        seconds taken (in all and in training; CPU time does not depend on how busy the machine is)
    """
    from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN

    budget, method = spec.budget, spec.definition
    started, cpu_started = time.perf_counter(), time.process_time()
    record = spec_record(spec)
    if method.algo is None:
        import sb3_adherence  # noqa: F401  (registers LaneChange-v0)

        _, env_kwargs, _ = zoo_hyperparameters(spec.zoo_set, "adherence_dqn")
        env_kwargs = with_env_config(env_kwargs, spec.env_config)
        record.update(
            n_timesteps=0,
            curve=[{"timesteps": 0, "episodes": run_driver_alone(env_kwargs, budget.validation_seeds, ENV_ID)}],
            test=run_driver_alone(env_kwargs, budget.test_seeds, ENV_ID),
            n_updates=0,
            train_seconds=0.0,
            train_cpu_seconds=0.0,
        )
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}

    model, env_kwargs, n_timesteps = build_model(spec)
    curve, evaluation_wall, evaluation_cpu = learn_with_curve(
        model, n_timesteps, budget.curve(n_timesteps), make_env(spec.theta, env_kwargs), budget.validation_seeds
    )
    train_seconds = time.perf_counter() - started - evaluation_wall
    train_cpu_seconds = time.process_time() - cpu_started - evaluation_cpu
    # The test episodes meet the human where training left it (a drifting driver's clock goes on; for the other
    # drivers a seeded reset makes this the same as a fresh env).
    test_env = InformativeSteps(model.get_env().envs[0])
    record.update(
        n_timesteps=n_timesteps,
        curve=curve,
        test=greedy_episodes(model, test_env, budget.test_seeds),
        n_updates=int(model._n_updates),
        train_seconds=train_seconds,
        train_cpu_seconds=train_cpu_seconds,
    )
    if isinstance(model, AdherenceDQN):
        record["theta_hat"] = model.theta_hat
        record["initial_theta"] = model.compliance_estimator.initial_theta
        if isinstance(model, ContextualAdherenceDQN):
            record["compliance_calibration_error"] = test_env.calibration_error(model)
    return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}


def spec_record(spec: RunSpec) -> dict[str, Any]:
    """The ``spec`` entry of a run's result: what the tidy table files it under."""
    record: dict[str, Any] = {"spec": {"method": spec.method, "theta": spec.theta, "seed": spec.seed,
                                       "zoo_set": spec.zoo_set}}  # fmt: skip
    if spec.env_config:
        record["spec"]["env_config"] = dict(spec.env_config)
    return record


# ---------------------------------------------------------------------------------------------------- runs


def inputs_fingerprint(spec: RunSpec) -> str:
    """Hash of what decides a run's result besides the code: budget, method, env config, hyperparameter file."""
    key: tuple[Any, ...] = (RESULT_FORMAT, spec.budget, spec.definition)
    # Added after results were cached: in the key only where set, so those results stay valid.
    added = {name: value for name, value in
             (("overrides", spec.definition.overrides), ("env_config", spec.env_config),
              ("stages", spec.stage_inputs())) if value}  # fmt: skip
    digest = hashlib.sha256(repr((*key, added) if added else key).encode())
    if spec.definition.algo is not None:
        with open(os.path.join(ROOT, "zoo_configs", spec.zoo_set, f"{spec.definition.algo}.yml"), "rb") as file:
            digest.update(file.read())
    return digest.hexdigest()[:16]


def cache_path(spec: RunSpec, cache_dir: str) -> str:
    """Where the result of ``spec`` is cached."""
    return os.path.join(cache_dir, "runs", spec.preset, f"{spec.name}.json")


def load_cached(spec: RunSpec, cache_dir: str) -> dict[str, Any] | None:
    """The cached result of ``spec`` if one made with the same inputs is on disk, else None."""
    path = cache_path(spec, cache_dir)
    if not os.path.exists(path):
        return None
    with open(path) as file:
        cached = json.load(file)
    return cached if cached.get("inputs") == inputs_fingerprint(spec) else None


def load_all(specs: list[RunSpec], cache_dir: str) -> tuple[list[dict[str, Any]], list[RunSpec]]:
    """The cached results among ``specs`` (in their order) and the specs that have none yet."""
    cached = {spec: load_cached(spec, cache_dir) for spec in specs}
    return [r for r in cached.values() if r is not None], [spec for spec, r in cached.items() if r is None]


def store(spec: RunSpec, result: dict[str, Any], cache_dir: str, run_provenance: dict[str, str]) -> dict[str, Any]:
    """Cache a finished run with the commit, command, machine and date that made it (a killed call loses none)."""
    result = {**result, "inputs": inputs_fingerprint(spec), **{key: run_provenance[key] for key in PROVENANCE_KEYS}}
    path = cache_path(spec, cache_dir)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path + ".tmp", "w") as file:
        json.dump(result, file)
    os.replace(path + ".tmp", path)  # no half-written result
    return result


PROVENANCE_KEYS = ("commit", "command", "machine", "date")
EXECUTORS = ("local", "ray")


def run_all(
    specs: list[RunSpec],
    cache_dir: str,
    n_workers: int,
    executor: str = "local",
    address: str | None = None,
    run_provenance: dict[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Results of ``specs`` in their order: cached ones loaded, the others run in parallel and cached as they finish.

    :param executor: ``"local"``: worker processes on this machine; ``"ray"``: Ray tasks (one CPU each) on the
        cluster at ``address``, or on a local Ray instance of ``n_workers`` CPUs when ``address`` is None. Results
        come back to this process, which caches them, so the cache and resume are the same for both.
    """
    from tqdm import tqdm

    if executor not in EXECUTORS:
        raise ValueError(f"Unknown executor {executor!r}: use one of {EXECUTORS}.")
    run_provenance = run_provenance or provenance()
    results: dict[int, dict[str, Any]] = {}
    for index, spec in enumerate(specs):
        cached = load_cached(spec, cache_dir)
        if cached is not None:
            results[index] = cached
    missing = [(index, spec) for index, spec in enumerate(specs) if index not in results]
    with tqdm(total=len(specs), initial=len(results), desc="runs", unit="run") as progress:
        if missing:
            finished = _ray_runs(missing, n_workers, address) if executor == "ray" else _local_runs(missing, n_workers)
            for index, result in finished:
                results[index] = store(specs[index], result, cache_dir, run_provenance)
                progress.update()
    return [results[index] for index in range(len(specs))]


def _indexed_run(indexed_spec: tuple[int, RunSpec]) -> tuple[int, dict[str, Any]]:
    """The spec's run that returns the spec's index, so results can arrive in any order."""
    index, spec = indexed_spec
    return index, spec.execute()


def _local_runs(missing: list[tuple[int, RunSpec]], n_workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    context = multiprocessing.get_context("spawn")  # no torch state shared with the workers
    with context.Pool(min(n_workers, len(missing))) as pool:
        yield from pool.imap_unordered(_indexed_run, missing)


def _ray_runs(
    missing: list[tuple[int, RunSpec]], n_workers: int, address: str | None
) -> Iterator[tuple[int, dict[str, Any]]]:
    try:
        import ray
    except ImportError as error:
        raise ImportError('--executor ray needs Ray: pip install -e ".[cluster]"') from error

    # Workers import this module by name (and sb3_adherence, installed); on a cluster every node needs this
    # checkout at the same path with the package installed (a shared filesystem or image).
    runtime_env = {"env_vars": {"PYTHONPATH": BENCHMARKS, "OMP_NUM_THREADS": "1"}}
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(num_cpus=n_workers, include_dashboard=False, runtime_env=runtime_env)
    try:
        import paper_table  # by name, not __main__, so that tasks pickle it by reference

        remote_run = ray.remote(num_cpus=1)(paper_table._indexed_run)
        pending = [remote_run.remote(indexed_spec) for indexed_spec in missing]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------------- tidy table


def _episode_means(episodes: list[dict[str, float]], metrics: tuple[str, ...]) -> dict[str, float]:
    """Metrics averaged over a run's episodes (NaN travel times, of drives that did not finish, left out)."""
    means = {}
    for metric in metrics:
        values = np.array([episode.get(metric, np.nan) for episode in episodes], dtype=float)
        means[metric] = float(values[np.isfinite(values)].mean()) if np.isfinite(values).any() else float("nan")
    return means


def tidy_rows(
    result: dict[str, Any], theta: float | None = None, metrics: tuple[str, ...] = TABLE_METRICS
) -> list[dict[str, Any]]:
    """One row per split and step count of a run: episode means of ``metrics``, with provenance.

    :param theta: the theta to file the run under (the driver alone serves every theta); default: the run's own
    :param metrics: the per-episode metrics to average (:data:`TABLE_METRICS` and any a benchmark records)
    """
    spec = result["spec"]
    common = {
        "theta": spec["theta"] if theta is None else theta,
        "method": spec["method"],
        "seed": spec["seed"],
    }
    extra = {
        "zoo_set": spec["zoo_set"],
        "initial_theta": result.get("initial_theta", np.nan),
        "compliance_calibration_error": result.get("compliance_calibration_error", np.nan),
        "n_updates": result["n_updates"],
        "run_seconds": round(result["seconds"], 2),
        **{key: result.get(key, "unknown") for key in PROVENANCE_KEYS},
    }
    rows = [
        {**common, "timesteps": point["timesteps"], "split": "validation", **_episode_means(point["episodes"], metrics),
         "n_episodes": len(point["episodes"]), "theta_hat": point.get("theta_hat", np.nan), **extra}
        for point in result["curve"]
    ]  # fmt: skip
    rows.append(
        {**common, "timesteps": result["n_timesteps"], "split": "test", **_episode_means(result["test"], metrics),
         "n_episodes": len(result["test"]), "theta_hat": result.get("theta_hat", np.nan), **extra}
    )  # fmt: skip
    return rows


def tidy_table(results: list[dict[str, Any]], baseline_thetas: tuple[float, ...] = ()) -> Any:
    """The tidy per-run table (pandas): one row per (theta, method, seed, timesteps, split).

    :param baseline_thetas: thetas under which to file the baseline runs too (the driver alone is one run,
        whatever the compliance)
    """
    import pandas as pd

    rows = []
    for result in results:
        if result["spec"]["method"] == "baseline" and baseline_thetas:
            for theta in baseline_thetas:
                rows.extend(tidy_rows(result, theta))
        else:
            rows.extend(tidy_rows(result))
    return pd.DataFrame(rows).drop_duplicates(subset=list(RUN_COLUMNS)).reset_index(drop=True)


# ---------------------------------------------------------------------------------------------------- reports


def final_scores(runs: Any, metric: str, method: str, theta: float) -> np.ndarray:
    """Per-run values of ``metric`` on the test episodes."""
    return stats.run_scores(runs, metric, method=method, theta=theta, split="test")


def comparisons(runs: Any, methods: tuple[str, ...], theta: float) -> list[str]:
    """Each trained method against the baseline (travel time) and against Regular DQN (return), across seeds."""
    baseline_time = float(np.nanmean(final_scores(runs, "travel_time", "baseline", theta)))
    regular_return = final_scores(runs, "return", "regular_dqn", theta)
    lines = []
    for method in methods:
        if method == "baseline":
            continue
        relative = 100 * (final_scores(runs, "travel_time", method, theta) / baseline_time - 1)
        lines.append(
            f"- {METHODS[method].label}: travel time {stats.aggregate(relative).format()} % against the driver alone "
            f"(IQM [95% CI] over {len(relative)} training seeds)"
        )
    for method in methods:
        if method in ("baseline", "regular_dqn"):
            continue
        scores = final_scores(runs, "return", method, theta)
        lines.append(
            f"- {METHODS[method].label} against Regular DQN: return IQM difference "
            f"{stats.difference(scores, regular_return).format()}, P(better) "
            f"{stats.probability_of_improvement(scores, regular_return).format()} "
            f"(n = {len(scores)} and {len(regular_return)} seeds)"
        )
    steps, adherence = stats.run_curves(runs, "return", method="adherence_dqn", theta=theta, split="validation")
    _, regular = stats.run_curves(runs, "return", method="regular_dqn", theta=theta, split="validation")
    if len(steps) >= 2 and len(adherence) and len(regular):
        needed = stats.sample_efficiency(steps, adherence, regular)
        lines.append(
            f"- Sample efficiency (validation curves): AdherenceDQN's IQM reaches Regular DQN's final IQM return "
            f"after {needed.format(0)} steps of {steps[-1]:.0f} (inf: not within the budget); normalized area under "
            f"the curve {stats.aggregate(stats.area_under_curve(steps, adherence)).format()} against "
            f"{stats.aggregate(stats.area_under_curve(steps, regular)).format()}"
        )
    return lines


def write_table(output_dir: str, preset_name: str, runs: Any, run_provenance: dict[str, str]) -> str:
    """Write the markdown and CSV of the paper's table from the tidy per-run table; return the markdown."""
    import pandas as pd

    budget = PRESETS[preset_name].budget
    header = ["Metric", *(METHODS[m].label for m in TABLE_METHODS), "Paper: Baseline", "Paper: Regular RL",
              "Paper: Adherence RL"]  # fmt: skip
    rows, csv_rows = [], []
    for metric, (label, paper) in METRICS.items():
        cells = []
        for method in TABLE_METHODS:
            scores = final_scores(runs, metric, method, PAPER_THETA)
            iqm, mean = stats.aggregate(scores, "iqm"), stats.aggregate(scores, "mean")
            cells.append(iqm.format())
            csv_rows.append({"metric": metric, "method": method, "iqm": iqm.point, "iqm_low": iqm.low,
                             "iqm_high": iqm.high, "mean": mean.point, "mean_low": mean.low, "mean_high": mean.high,
                             "n_runs": iqm.n})  # fmt: skip
        rows.append([label, *cells, *([f"{value:g}" for value in paper] if paper else ["", "", ""])])
    tested = stats.select(runs, split="test", theta=PAPER_THETA)
    trained = tested[tested["method"] != "baseline"]
    theta_hats = final_scores(runs, "theta_hat", "adherence_dqn", PAPER_THETA)
    n_timesteps = budget.n_timesteps or zoo_hyperparameters(budget.zoo_set, "adherence_dqn")[2]
    seeds = tested.groupby("method")["seed"].nunique()
    lines = [
        f"# Paper table on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- training runs: {trained['run_seconds'].sum() / 60:.1f} CPU-min in all",
        run_commits_markdown(tested["commit"]),
        "",
        f"True theta {PAPER_THETA}; {n_timesteps} training steps per run with the `zoo_configs/{budget.zoo_set}/` "
        f"hyperparameters; {int(seeds.drop('baseline').min())} training seeds per method; {budget.n_test_episodes} "
        "fixed test episodes, averaged within each run. IQM [95% stratified-bootstrap CI] across training seeds "
        "(rliable); the baseline is one run (the driver alone has no training seed), so it has no CI. Travel "
        "times are those of the drives that reached the stop line (crashes are in the crash rate). The paper's "
        "cumulative and speed rewards are shifted by an unstated constant and its reward weights are not given, "
        "so only signs and orderings of the reward rows compare.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        f"theta_hat at the end of training (estimated): {stats.aggregate(theta_hats).format()}",
        "",
        *comparisons(runs, TABLE_METHODS, PAPER_THETA),
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"paper_table_{preset_name}.md"), "w") as file:
        file.write(markdown)
    pd.DataFrame(csv_rows).to_csv(os.path.join(output_dir, f"paper_table_{preset_name}.csv"), index=False)
    return markdown


def pyplot() -> Any:
    """Matplotlib's pyplot on the file-only Agg backend (the benchmarks write figures, they never show them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_iqm_curve(
    axis: Any, runs: Any, label: str, metric: str = "return", style: dict[str, Any] | None = None, **where: Any
) -> None:
    """One IQM validation curve of the matching runs with its 95% bootstrap band (nothing without runs).

    :param style: matplotlib line keywords (colour, line style)
    :param where: the runs: ``column=value`` of the tidy table
    """
    steps, curves = stats.run_curves(runs, metric, split="validation", **where)
    if len(curves) == 0:
        return
    iqm, low, high = stats.iqm_curve(curves)
    (line,) = axis.plot(steps, iqm, marker="o", markersize=3, label=f"{label} (n={len(curves)})", **(style or {}))
    axis.fill_between(steps, low, high, alpha=0.2, color=line.get_color())


def plot_curves(output_dir: str, preset_name: str, runs: Any, theta: float = PAPER_THETA) -> None:
    """IQM learning curves (validation return; band: 95% bootstrap CI across seeds) and theta_hat."""
    plt = pyplot()
    figure, (returns_axis, theta_axis) = plt.subplots(1, 2, figsize=(12, 4.5))
    for method in TABLE_METHODS:
        if method != "baseline":
            plot_iqm_curve(returns_axis, runs, METHODS[method].label, method=method, theta=theta)
    plot_iqm_curve(theta_axis, runs, "theta_hat, IQM", "theta_hat", method="adherence_dqn", theta=theta)
    baseline = stats.run_scores(runs, "return", method="baseline", theta=theta, split="validation")
    if len(baseline):
        returns_axis.axhline(baseline.mean(), color="gray", linestyle="--", label="Baseline (driver alone)")
    returns_axis.set(xlabel="training steps", ylabel="validation return (IQM across seeds)",
                     title=f"Learning curves at theta = {theta:g} (band: 95% CI)")  # fmt: skip
    returns_axis.legend(fontsize=8)
    theta_axis.axhline(theta, color="gray", linestyle="--", label="true theta")
    theta_axis.set(xlabel="training steps", ylabel="theta_hat", ylim=(0, 1), title="Compliance estimate")
    theta_axis.legend(fontsize=8)
    figure.suptitle(f"{ENV_ID}, preset `{preset_name}`")
    figure.tight_layout()
    figure.savefig(os.path.join(output_dir, f"learning_curves_{preset_name}.png"), dpi=110)
    plt.close(figure)


def write_sweep(output_dir: str, preset_name: str, runs: Any, run_provenance: dict[str, str]) -> str:
    """Markdown, CSV and plot of the theta sweep from the tidy per-run table; return the markdown."""
    import pandas as pd

    preset = PRESETS[preset_name]
    thetas = preset.sweep_thetas
    plot_metrics = {"travel_time": "travel time (s)", "return": "return"}
    lines = [
        f"# Theta sweep on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        "",
        f"{preset.n_sweep_seeds} training seed(s) per method and theta; IQM [95% CI] across training seeds (no CI "
        "from a single seed, nor for the baseline, one run of the driver alone whatever theta); test episodes.",
        "",
    ]
    header = ["theta", *(f"{METHODS[m].label}: {label}" for m in SWEEP_METHODS for label in plot_metrics.values()),
              "P(AdherenceDQN > Regular DQN), return"]  # fmt: skip
    rows, csv_rows = [], []
    plt = pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    # Offsets keep the error bars of the three methods apart.
    for offset, method in zip((-0.01, 0.0, 0.01), SWEEP_METHODS, strict=True):
        for axis, metric in zip(axes, plot_metrics, strict=True):
            estimates = [stats.aggregate(final_scores(runs, metric, method, theta)) for theta in thetas]
            points = np.array([e.point for e in estimates])
            errors = np.abs(np.array([[e.low, e.high] for e in estimates]).T - points)
            axis.errorbar(np.array(thetas) + offset, points, yerr=errors, marker="o", capsize=3,
                          label=METHODS[method].label)  # fmt: skip
    for theta in thetas:
        cells = []
        for method in SWEEP_METHODS:
            for metric in plot_metrics:
                estimate = stats.aggregate(final_scores(runs, metric, method, theta))
                cells.append(estimate.format())
                csv_rows.append({"theta": theta, "method": method, "metric": metric, "iqm": estimate.point,
                                 "iqm_low": estimate.low, "iqm_high": estimate.high, "n_runs": estimate.n})  # fmt: skip
        improvement = stats.probability_of_improvement(
            final_scores(runs, "return", "adherence_dqn", theta), final_scores(runs, "return", "regular_dqn", theta)
        )
        rows.append([f"{theta:g}", *cells, improvement.format()])
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    for axis, label in zip(axes, plot_metrics.values(), strict=True):
        axis.set(xlabel="true theta (compliance)", ylabel=f"{label}, IQM across seeds",
                 title=f"{label.capitalize()} on the test episodes")  # fmt: skip
        axis.set_xticks(thetas)
        axis.set_xlim(min(thetas) - 0.1, max(thetas) + 0.1)
        axis.legend(fontsize=8)
    figure.suptitle(f"Theta sweep, preset `{preset_name}` (error bars: 95% CI across {preset.n_sweep_seeds} seed(s))")
    figure.tight_layout()
    figure.savefig(os.path.join(output_dir, f"theta_sweep_{preset_name}.png"), dpi=110)
    plt.close(figure)
    markdown = "\n".join(lines) + "\n"
    with open(os.path.join(output_dir, f"theta_sweep_{preset_name}.md"), "w") as file:
        file.write(markdown)
    pd.DataFrame(csv_rows).to_csv(os.path.join(output_dir, f"theta_sweep_{preset_name}.csv"), index=False)
    return markdown


# ---------------------------------------------------------------------------------------------------- command line


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options shared with ``adherence_map.py``: parallelism, executor, where results go."""
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel runs (default: cores)")
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="local worker processes (default) or Ray tasks")  # fmt: skip
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (e.g. auto or ray://host:10001); default: a local Ray")  # fmt: skip
    parser.add_argument("--bootstrap-reps", type=int, default=stats.REPS,
                        help="bootstrap replications of every CI (default: %(default)s)")  # fmt: skip
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--output", action="store_true", help=f"write the reports to the committed {RESULTS}")
    where.add_argument("--results-dir", default=None, help="write reports and the run cache to this folder")


def apply_run_arguments(args: argparse.Namespace) -> tuple[str, str]:
    """Apply the options of :func:`add_run_arguments` (the bootstrap size) and return (cache dir, output dir).

    The run cache stays in ``benchmarks/results/runs`` unless ``--results-dir`` is given, so a scratch call and a
    later ``--output`` share their runs; reports go to the scratch folder unless asked.
    """
    stats.REPS = args.bootstrap_reps
    if args.results_dir:
        directory = os.path.abspath(args.results_dir)
        return directory, directory
    return RESULTS, RESULTS if args.output else SCRATCH


def run_and_report(
    args: argparse.Namespace,
    to_run: list[RunSpec],
    all_specs: list[RunSpec],
    timing: Callable[[list[dict[str, Any]], list[RunSpec]], str],
    report: Callable[[str, list[dict[str, Any]], dict[str, str], str], str],
    estimate_only: bool = False,
) -> None:
    """The end of a resumable benchmark's ``main``: run ``to_run``, then report on every cached run of ``all_specs``.

    :param args: the parsed options of :func:`add_run_arguments`
    :param timing: ``(cached results, missing specs) -> text`` on the time taken and still needed
    :param report: ``(output dir, results, provenance, timing text) -> markdown``; it writes the report files
    :param estimate_only: run nothing, only report
    """
    cache_dir, output_dir = apply_run_arguments(args)
    started = time.perf_counter()
    run_provenance = provenance()  # the code that runs is the code at the start
    if not estimate_only:
        run_all(to_run, cache_dir, args.workers, args.executor, args.address, run_provenance)
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"
    results, missing = load_all(list(dict.fromkeys(all_specs + to_run)), cache_dir)
    timing_text = timing(results, missing) if results else "No run yet."
    print(timing_text)
    if results:
        os.makedirs(output_dir, exist_ok=True)
        print(report(output_dir, results, run_provenance, timing_text))
        print(f"Reports in {output_dir}")


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line."""
    parser = argparse.ArgumentParser(description="Reproduce the paper's Table II on LaneChange-v0.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    parser.add_argument("--no-sweep", action="store_true", help="skip the theta sweep")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    preset = PRESETS[args.preset]
    started = time.perf_counter()
    run_provenance = provenance()  # the code that runs is the code at the start

    specs = driver_alone_specs(args.preset, preset.budget) + [
        spec
        for method in TABLE_METHODS
        if method != "baseline"
        for spec in make_specs(args.preset, preset.budget, method, [PAPER_THETA], range(preset.n_seeds))
    ]
    sweep_thetas = () if args.no_sweep else preset.sweep_thetas
    # The driver alone ignores recommendations whatever theta: the table's baseline run serves every theta.
    for method in SWEEP_METHODS[1:]:
        specs += make_specs(args.preset, preset.budget, method, sweep_thetas, range(preset.n_sweep_seeds))
    specs = list(dict.fromkeys(specs))  # the sweep reuses the table's theta = 0.5 runs
    results = run_all(specs, cache_dir, args.workers, args.executor, args.address, run_provenance)
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"

    os.makedirs(output_dir, exist_ok=True)
    runs = tidy_table(results, baseline_thetas=tuple(dict.fromkeys((PAPER_THETA, *sweep_thetas))))
    runs.to_csv(os.path.join(output_dir, f"paper_table_{args.preset}_runs.csv"), index=False)
    print(write_table(output_dir, args.preset, runs, run_provenance))
    plot_curves(output_dir, args.preset, runs)
    if sweep_thetas:
        print(write_sweep(output_dir, args.preset, runs, run_provenance))
    print(f"Reports in {output_dir}")


if __name__ == "__main__":
    main()
