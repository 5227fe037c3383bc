"""Where a Q indexed by the executed action has a structural edge: a new driver, and drives recorded without help.

AdherenceDQN's ``Q(x, executed action)`` does not depend on the driver's compliance (theta enters only the target
and the recommendation rule); a regular DQN's ``Q(x, recommendation)`` has it built in. Two benchmarks test what
that buys, on LaneChange-v0 with the tuned zoo files, on the runner of ``paper_table.py`` (same cache, resume and
executors) and the statistics of ``stats.py`` (rliable: IQM, stratified-bootstrap CIs across training seeds):

- **Transfer.** AdherenceDQN and SB3's DQN train at theta 0.5 (that run is also their from-scratch run at 0.5),
  then meet drivers with theta 0.2 and 0.8. Zero-shot: the models as they are. Fine-tuning: ``load`` the
  pretrained model on the new driver, ``load_replay_buffer`` (its data stay: a deployed recommender keeps what it
  has seen), AdherenceDQN also ``reset_compliance_estimate()`` (it re-estimates theta from its prior), then
  ``learn(..., reset_num_timesteps=False)`` (the exploration schedule goes on where it ended). Against training
  from scratch on the new driver: the steps each method's fine-tuning curve needs to reach the from-scratch final
  IQM return. Files ``transfer_runs.csv``.
- **Offline.** Drives of the driver alone (``record_driver_drives``: no recommendation ever followed, as many
  transitions as the online budget) train AdherenceDQN with ``learn_offline`` at the compliance the recommender
  will face, with no env interaction; a regular DQN learns nothing about recommendations from them. The
  extrapolation problem is measured as the share of recommendations the driver itself makes with probability
  below 1 % (the data hardly show their outcome there); the conservative (CQL) weight is chosen on validation
  episodes among a few. Then online fine-tuning from the offline start against AdherenceDQN from scratch. Files
  ``offline_runs.csv``.

    python benchmarks/structural_edge.py --output            # both, reports committed (~1 h on 2 cores)
    python benchmarks/structural_edge.py --preset tiny --results-dir /tmp/edge   # every stage, for the tests

Training seeds 300+ and test episodes at seeds 5_000_000+ were used by nothing before this benchmark.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import DQN

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import stats  # noqa: E402
from common import provenance, provenance_markdown, run_commits_markdown  # noqa: E402
from paper_table import (  # noqa: E402
    ENV_ID,
    METHODS,
    PAPER_THETA,
    PROVENANCE_KEYS,
    TABLE_METRICS,
    Budget,
    DriverDistribution,
    Method,
    RunSpec,
    add_run_arguments,
    algorithm_kwargs,
    apply_run_arguments,
    build_model,
    curve_point,
    driver_alone_specs,
    greedy_policy,
    learn_with_curve,
    make_env,
    make_specs,
    plot_iqm_curve,
    pyplot,
    run_all,
    spec_record,
    tidy_rows,
)

from sb3_adherence.evaluation import run_episodes  # noqa: E402

#: A recommendation the driver itself makes with a probability below this is one the recorded drives hardly show.
UNSUPPORTED_PROBABILITY = 0.01
#: Per-episode metric: the share of an episode's recommendations below :data:`UNSUPPORTED_PROBABILITY`.
UNSUPPORTED = "unsupported_recommendations"
METRICS = (*TABLE_METRICS, UNSUPPORTED)
OFFLINE_METHOD = Method("AdherenceDQN (offline)", "adherence_dqn")
LABELS = {
    "baseline": "Baseline (driver alone)",
    "regular_dqn": "Regular DQN",
    "adherence_dqn": "AdherenceDQN",
    "regular_dqn_transfer": "Regular DQN, pretrained at 0.5",
    "adherence_dqn_transfer": "AdherenceDQN, pretrained at 0.5",
    "adherence_dqn_offline": "AdherenceDQN, offline",
    "adherence_dqn_offline_finetuned": "AdherenceDQN, offline then online",
}


@dataclass(frozen=True)
class EdgePreset:
    """The two benchmarks' runs.

    :param budget: every online training (from scratch, pretraining, fine-tuning): steps, curve points, episodes
    :param n_seeds: training seeds per method
    :param first_seed: training seeds ``first_seed .. first_seed + n_seeds - 1``
    :param new_thetas: the new drivers' compliance levels (pretraining at ``PAPER_THETA``)
    :param n_drives: recorded drives of the driver alone per training seed
    :param offline_gradient_steps: the offline learning-curve points (gradient steps); the last is the total
    :param conservative_weights: the CQL weights tried offline (one is chosen on validation episodes)
    """

    budget: Budget
    n_seeds: int
    first_seed: int
    new_thetas: tuple[float, ...]
    n_drives: int
    offline_gradient_steps: tuple[int, ...]
    conservative_weights: tuple[float, ...]


PRESETS = {
    # 500 drives of ~40 decisions: about the 20k transitions of the online budget.
    "full": EdgePreset(
        Budget("tuned", 20_000, 100, 20, curve_timesteps=(2_500, 5_000, 10_000, 20_000), test_seed_start=5_000_000),
        5,
        300,
        (0.2, 0.8),
        500,
        (5_000, 10_000, 20_000),
        (0.0, 0.1, 1.0),
    ),
    "tiny": EdgePreset(
        Budget(
            "tuned", 200, 2, 1, curve_timesteps=(100, 200), overrides=(("learning_starts", 50), ("learning_rate", 1e-3))
        ),
        2,
        0,
        (0.2,),
        3,
        (50, 100),
        (0.0, 1.0),
    ),
}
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
    """One stage of a run in the shape :func:`paper_table.tidy_rows` reads."""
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
        test = evaluate(model, model.get_env().envs[0], budget.test_seeds)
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
                test = evaluate(tuned, tuned.get_env().envs[0], budget.test_seeds)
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
            make_env(0.0, env_kwargs), self.n_drives, seed=DRIVE_SEED_START + self.seed * self.n_drives
        )
        validation_env = make_env(self.theta, env_kwargs)
        curve, done = [], 0
        for point in self.gradient_steps:
            learn_offline(model, dataset, point - done, theta=self.theta, conservative_weight=self.conservative_weight,
                          add_dataset=done == 0)  # fmt: skip
            done = point
            point_record = curve_point(model, validation_env, budget.validation_seeds, 0, evaluate)
            curve.append({**point_record, "gradient_steps": point, **value_estimates(model, dataset)})
        test = evaluate(model, make_env(self.theta, env_kwargs), budget.test_seeds)
        stages = [_stage(self, "adherence_dqn_offline", self.theta, model, curve, test, 0)]
        stages[0].update({key: curve[-1][key] for key in VALUE_COLUMNS})
        if self.fine_tune:
            fine_curve, _, _ = learn_with_curve(
                model, n_timesteps, budget.curve(n_timesteps), validation_env, budget.validation_seeds, evaluate
            )
            test = evaluate(model, model.get_env().envs[0], budget.test_seeds)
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


# ---------------------------------------------------------------------------------------------------- runs


def cache_preset(preset_name: str) -> str:
    """The cache folder of a preset (apart from the other benchmarks' presets of the same name)."""
    return f"structural_edge_{preset_name}"


def transfer_specs(preset_name: str) -> list[RunSpec]:
    """The driver alone, the pretrained-then-transferred runs and the from-scratch runs on the new drivers."""
    import structural_edge  # by name, so that the specs pickle by reference (see paper_table._ray_runs)

    preset, folder = PRESETS[preset_name], cache_preset(preset_name)
    seeds = range(preset.first_seed, preset.first_seed + preset.n_seeds)
    specs = driver_alone_specs(folder, preset.budget)
    for method in ("regular_dqn", "adherence_dqn"):
        specs += [
            structural_edge.TransferSpec(folder, method, PAPER_THETA, seed, preset.budget, METHODS[method],
                                         new_thetas=preset.new_thetas)
            for seed in seeds
        ]  # fmt: skip
        specs += make_specs(folder, preset.budget, method, preset.new_thetas, seeds)
    return specs


def offline_specs(preset_name: str, conservative_weights: tuple[float, ...], fine_tune: bool) -> list[RunSpec]:
    """The offline runs at each CQL weight, with or without online fine-tuning afterwards."""
    import structural_edge

    preset, folder = PRESETS[preset_name], cache_preset(preset_name)
    return [
        structural_edge.OfflineSpec(folder, "adherence_dqn_offline", PAPER_THETA, seed, preset.budget, OFFLINE_METHOD,
                                    n_drives=preset.n_drives, gradient_steps=preset.offline_gradient_steps,
                                    conservative_weight=weight, fine_tune=fine_tune)
        for weight in conservative_weights
        for seed in range(preset.first_seed, preset.first_seed + preset.n_seeds)
    ]  # fmt: skip


# ---------------------------------------------------------------------------------------------------- tidy tables


def result_rows(result: dict[str, Any], baseline_thetas: tuple[float, ...]) -> list[dict[str, Any]]:
    """The tidy rows of one cached result (its stages, if it has several), with the columns of this benchmark."""
    shared = {key: result.get(key, "unknown") for key in PROVENANCE_KEYS}
    spec = result["spec"]
    if "stages" not in result:
        thetas = baseline_thetas if spec["method"] == "baseline" else (spec["theta"],)
        return [{**row, "pretrain_theta": np.nan} for theta in thetas for row in tidy_rows(result, theta, METRICS)]
    rows = []
    offline = "conservative_weight" in spec
    for stage in result["stages"]:
        method = stage["spec"]["method"]
        if offline and method == "adherence_dqn_offline" and spec.get("fine_tune"):
            continue  # the same offline stage as the run without fine-tuning (same seed and data): filed once
        stage_rows = tidy_rows({**stage, **shared, "seconds": result["seconds"]}, metrics=METRICS)
        points = [*stage["curve"], {}]  # the test row last
        for row, point in zip(stage_rows, points, strict=True):
            row["pretrain_theta"] = PAPER_THETA if method.endswith("_transfer") else np.nan
            if method.endswith("_transfer") and row["timesteps"] == 0 and "initial_theta" in stage:
                # The stage record is written after fine-tuning; zero-shot, the model acted with the prior.
                row["theta_hat"] = stage["initial_theta"]
            if offline:
                row["conservative_weight"] = spec["conservative_weight"]
                row["gradient_steps"] = point.get("gradient_steps", spec["gradient_steps"][-1])
                row["driver_value"], row["max_reward"] = result["driver_value"], result["max_reward"]
                for key in VALUE_COLUMNS:
                    row[key] = point.get(key, stage.get(key, np.nan))
        rows += stage_rows
    return rows


def tables(results: list[dict[str, Any]], preset_name: str) -> tuple[Any, Any]:
    """(transfer table, offline table): the tidy per-run tables of the two benchmarks."""
    import pandas as pd

    preset = PRESETS[preset_name]
    rows = [row for result in results for row in result_rows(result, (*preset.new_thetas, PAPER_THETA))]
    frame = pd.DataFrame(rows)
    transfer_methods = ("baseline", "regular_dqn", "adherence_dqn", "regular_dqn_transfer", "adherence_dqn_transfer")
    transfer = frame[frame["method"].isin(transfer_methods)].drop(columns=["conservative_weight", "gradient_steps"],
                                                                   errors="ignore")  # fmt: skip
    offline = frame[
        frame["method"].isin(("adherence_dqn_offline", "adherence_dqn_offline_finetuned"))
        | (frame["method"].isin(("baseline", "adherence_dqn")) & np.isclose(frame["theta"], PAPER_THETA))
    ].drop(columns=["pretrain_theta"])
    return transfer.reset_index(drop=True), offline.reset_index(drop=True)


# ---------------------------------------------------------------------------------------------------- reports


def relative_travel_time(runs: Any, theta: float, **where: Any) -> np.ndarray:
    """Per-run travel time on the test episodes against the driver alone's, in percent."""
    baseline = float(np.nanmean(stats.run_scores(runs, "travel_time", method="baseline", theta=theta, split="test")))
    return 100 * (stats.run_scores(runs, "travel_time", theta=theta, split="test", **where) / baseline - 1)


def transfer_section(runs: Any, preset: EdgePreset) -> list[str]:
    """Per new driver: zero-shot, fine-tuned and from-scratch returns, and the steps fine-tuning needs."""
    import pandas as pd

    final = preset.budget.n_timesteps
    lines = ["## A new driver: pretrained at theta 0.5, zero-shot and fine-tuned, against training from scratch", ""]
    for theta in preset.new_thetas:
        rows, scores = [], {}
        for method in ("regular_dqn", "adherence_dqn"):
            moved = f"{method}_transfer"
            zero = stats.run_scores(runs, "return", method=moved, theta=theta, split="test", timesteps=0)
            tuned = stats.run_scores(runs, "return", method=moved, theta=theta, split="test", timesteps=final)
            scratch = stats.run_scores(runs, "return", method=method, theta=theta, split="test")
            steps, tuned_curves = stats.run_curves(runs, "return", method=moved, theta=theta, split="validation")
            _, scratch_curves = stats.run_curves(runs, "return", method=method, theta=theta, split="validation")
            needed = stats.sample_efficiency(steps, tuned_curves, scratch_curves)
            scores[method] = (zero, tuned)
            rows.append({
                "method": LABELS[method], "n": len(zero),
                "zero-shot return": stats.aggregate(zero).format(),
                "zero-shot travel time vs driver alone (%)":
                    stats.aggregate(relative_travel_time(runs, theta, method=moved, timesteps=0)).format(1),
                f"fine-tuned {final} steps": stats.aggregate(tuned).format(),
                f"from scratch {final} steps": stats.aggregate(scratch).format(),
                "fine-tuning steps to reach the from-scratch final IQM": needed.format(0),
            })  # fmt: skip
        zero_diff = stats.difference(scores["adherence_dqn"][0], scores["regular_dqn"][0])
        tuned_diff = stats.difference(scores["adherence_dqn"][1], scores["regular_dqn"][1])
        theta_hat = stats.run_scores(runs, "theta_hat", method="adherence_dqn_transfer", theta=theta, split="test",
                                     timesteps=final)  # fmt: skip
        lines += [
            f"### New driver theta = {theta:g}",
            "",
            stats.markdown_table(pd.DataFrame(rows)),
            "",
            f"- AdherenceDQN - Regular DQN, both pretrained: zero-shot return {zero_diff.format()}, P(better) "
            f"{stats.probability_of_improvement(*scores['adherence_dqn'][:1], scores['regular_dqn'][0]).format()}; "
            f"after fine-tuning {tuned_diff.format()}, P(better) "
            f"{stats.probability_of_improvement(scores['adherence_dqn'][1], scores['regular_dqn'][1]).format()}",
            f"- AdherenceDQN's theta_hat after fine-tuning (from its prior 0.5): "
            f"{stats.aggregate(theta_hat).format(3)}",
            "",
        ]
    return lines


def chosen_weight(runs: Any, preset: EdgePreset) -> float:
    """The CQL weight whose offline models have the best IQM return on the validation episodes."""
    last = preset.offline_gradient_steps[-1]
    validation = {
        weight: stats.aggregate(stats.run_scores(runs, "return", method="adherence_dqn_offline", split="validation",
                                                 conservative_weight=weight, gradient_steps=last)).point
        for weight in preset.conservative_weights
    }  # fmt: skip
    return max(validation, key=validation.get)


def offline_section(runs: Any, preset: EdgePreset, weight: float) -> list[str]:
    """Offline models per CQL weight, the chosen one against the driver alone, and fine-tuning from it."""
    import pandas as pd

    last = preset.offline_gradient_steps[-1]

    def row(label: str, **where: Any) -> dict[str, Any]:
        def cell(metric: str, digits: int = 2, split: str = "test", **extra: Any) -> str:
            scores = stats.run_scores(runs, metric, split=split, **where, **extra)
            return stats.aggregate(scores).format(digits) if np.isfinite(scores).any() else ""

        return {
            "CQL weight": label,
            "n": len(stats.run_scores(runs, "return", split="test", **where)),
            f"validation return ({last} gradient steps)": cell("return", split="validation", gradient_steps=last),
            "test return": cell("return"),
            "test travel time vs driver alone (%)":
                stats.aggregate(relative_travel_time(runs, PAPER_THETA, **where)).format(1),
            "driver-unsupported recommendations (test)": cell(UNSUPPORTED, 3),
            "mean max_u Q(x, u), recorded states": cell("q_max", 1),
        }  # fmt: skip

    rows = [
        row(f"{candidate:g}" + (" (chosen)" if candidate == weight else ""), method="adherence_dqn_offline",
            conservative_weight=candidate)
        for candidate in preset.conservative_weights
    ]  # fmt: skip
    rows.append(row("online AdherenceDQN (reference)", method="adherence_dqn"))
    lines = [
        "## Recorded drives of the driver alone: offline AdherenceDQN, then online",
        "",
        f"{preset.n_drives} recorded drives per training seed (their own seeds), {last} gradient steps offline at the "
        f"compliance the recommender will face ({PAPER_THETA}), no env interaction. The CQL weight is chosen on the "
        "validation episodes (highest IQM return); 'driver-unsupported': the share of recommendations the driver "
        f"itself makes with probability < {UNSUPPORTED_PROBABILITY:g} at that state. The largest recorded reward is "
        f"{np.nanmax(runs['max_reward']):.2f}"
        + (" (every reward is <= 0, so is every true value: a mean max_u Q above 0 is extrapolation)"
           if np.nanmax(runs["max_reward"]) <= 0 else "")
        + f"; the driver's own discounted value at the recorded states is {np.nanmean(runs['driver_value']):.1f} "
        "(mean over the datasets).",
        "",
        stats.markdown_table(pd.DataFrame(rows)),
        "",
    ]
    finetuned = stats.run_scores(runs, "return", method="adherence_dqn_offline_finetuned", split="test",
                                 timesteps=preset.budget.n_timesteps)  # fmt: skip
    if len(finetuned):
        steps, curves = stats.run_curves(runs, "return", method="adherence_dqn_offline_finetuned", split="validation")
        _, scratch_curves = stats.run_curves(runs, "return", method="adherence_dqn", split="validation")
        scratch = stats.run_scores(runs, "return", method="adherence_dqn", split="test")
        lines += [
            f"Online fine-tuning from the offline start (CQL weight {weight:g}) against AdherenceDQN from scratch, "
            f"{preset.budget.n_timesteps} steps:",
            "",
            f"- steps to reach the from-scratch final IQM (validation): "
            f"{stats.sample_efficiency(steps, curves, scratch_curves).format(0)}",
            f"- test return after fine-tuning {stats.aggregate(finetuned).format()}, from scratch "
            f"{stats.aggregate(scratch).format()}; difference {stats.difference(finetuned, scratch).format()}",
            f"- mean validation return over the budget (normalized AUC): from the offline start "
            f"{stats.aggregate(stats.area_under_curve(steps, curves)).format()}, from scratch "
            f"{stats.aggregate(stats.area_under_curve(steps[1:], scratch_curves)).format()}",
            "",
        ]
    return lines


def plot_curves(path: str, transfer: Any, offline: Any, preset: EdgePreset) -> None:
    """IQM validation curves on each new driver (and after the recorded drives) against training from scratch."""
    plt = pyplot()

    panels = [(f"new driver theta = {t:g}", transfer, t, (("regular_dqn", "regular_dqn_transfer"),
              ("adherence_dqn", "adherence_dqn_transfer"))) for t in preset.new_thetas]  # fmt: skip
    panels.append(("recorded drives, theta = 0.5", offline, PAPER_THETA,
                   (("adherence_dqn", "adherence_dqn_offline_finetuned"),)))  # fmt: skip
    # Each method's start in a solid line, its training from scratch dashed, in the same colour.
    figure, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 3.8), squeeze=False)
    for axis, (title, runs, theta, pairs) in zip(axes[0], panels, strict=True):
        for scratch, started in pairs:
            color = "C0" if scratch == "regular_dqn" else "C1"
            plot_iqm_curve(axis, runs, f"{LABELS[scratch]}, from scratch", style={"color": color, "linestyle": "--"},
                           method=scratch, theta=theta)  # fmt: skip
            plot_iqm_curve(axis, runs, LABELS[started], style={"color": color}, method=started, theta=theta)
        axis.set(title=title, xlabel="steps on this driver", ylabel="validation return (IQM)")
        axis.legend(fontsize=7)
    figure.suptitle("Fine-tuning from a start against training from scratch (band: 95% CI across seeds)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main(argv: list[str] | None = None) -> None:
    """Run the two benchmarks (cached as they go) and write their tables and report."""
    parser = argparse.ArgumentParser(description="Transfer to a new driver and learning from recorded drives.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    preset = PRESETS[args.preset]
    started = time.perf_counter()
    run_provenance = provenance()

    first = transfer_specs(args.preset) + offline_specs(args.preset, preset.conservative_weights, fine_tune=False)
    results = run_all(first, cache_dir, args.workers, args.executor, args.address, run_provenance)
    _, offline = tables(results, args.preset)
    weight = chosen_weight(offline, preset)
    results += run_all(offline_specs(args.preset, (weight,), fine_tune=True), cache_dir, args.workers, args.executor,
                       args.address, run_provenance)  # fmt: skip
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"

    transfer, offline = tables(results, args.preset)
    suffix = "" if args.preset == "full" else f"_{args.preset}"
    os.makedirs(output_dir, exist_ok=True)
    transfer.to_csv(os.path.join(output_dir, f"transfer_runs{suffix}.csv"), index=False)
    offline.to_csv(os.path.join(output_dir, f"offline_runs{suffix}.csv"), index=False)
    plot_curves(os.path.join(output_dir, f"structural_edge{suffix}.png"), transfer, offline, preset)
    cpu_minutes = sum(result["cpu_seconds"] for result in results) / 60
    lines = [
        f"# Structural edge of the executed-action Q on {ENV_ID} (preset `{args.preset}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- runs: {len(results)}, {cpu_minutes:.0f} CPU-min in all",
        run_commits_markdown(result.get("commit") for result in results),
        "",
        f"Tuned hyperparameters (`zoo_configs/{preset.budget.zoo_set}/`), {preset.budget.n_timesteps} steps for every "
        f"online training; {preset.n_seeds} training seeds ({preset.first_seed}+) per method; learning curves on "
        f"{preset.budget.n_validation_episodes} validation episodes per point, returns on "
        f"{preset.budget.n_test_episodes} test episodes (seeds {preset.budget.test_seed_start}+) averaged within each "
        "run; IQM [95% stratified-bootstrap CI] across training seeds (rliable). Steps to reach: where the IQM "
        "fine-tuning curve first reaches the from-scratch final IQM (linear between points; 0: already at the "
        "start; 'not reached': not within the budget). Per-run tables: "
        f"[transfer_runs{suffix}.csv](transfer_runs{suffix}.csv), "
        f"[offline_runs{suffix}.csv](offline_runs{suffix}.csv).",
        "",
        *transfer_section(transfer, preset),
        *offline_section(offline, preset, weight),
        f"![curves](structural_edge{suffix}.png)",
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"structural_edge{suffix}.md"), "w") as file:
        file.write(markdown)
    print(markdown)
    print(f"Reports in {output_dir}")


if __name__ == "__main__":
    main()
