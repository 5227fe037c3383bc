"""LaneChange-v0 against LaneChangeSumo-v0: the driver alone, rules and learners in both simulators, and transfer.

Runs (through the shared runner: cache, executors, provenance), all at theta 0.5 on the same test seeds in both
simulators (``zoo_configs/sumo/``: the tuned hyperparameters, a LaneChangeSumo-v0 section of the same values):

- the driver alone and every recommender that needs no learning (constant and scripted advice), in each simulator;
- ``regular_dqn`` and ``adherence_dqn`` trained in SUMO from scratch;
- simulator transfer: each trained in LaneChange-v0, tested there, tested in SUMO zero-shot, then fine-tuned in SUMO
  with SUMO's budget (its learning curve next to the from-scratch one: steps to reach the from-scratch final IQM).

    python -m benchmarks.sumo_comparison --output                    # the whole benchmark
    python -m benchmarks.sumo_comparison --parts untrained --output  # the driver alone and the rules first

Every call reports on all the runs of the preset found in the cache: ``sumo_comparison.md`` and the per-run rows
``sumo_runs.csv`` (the tidy columns plus ``simulator`` and ``trained_in``); other presets get their name appended.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, count, run_and_report
from benchmarks.runner.envs import make_env
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.models import (
    build_model,
    curve_point,
    final_evaluation_env,
    greedy_episodes,
    learn_with_curve,
    spec_record,
    with_env_config,
    zoo_hyperparameters,
)
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import against_best_rule, best_rule
from benchmarks.runner.specs import (
    ENV_ID,
    METHODS,
    PAPER_THETA,
    TINY_OVERRIDES,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)
from benchmarks.runner.tables import tidy_rows
from sb3_adherence.envs.lane_change.logic import TrafficSnapshot
from sb3_adherence.evaluation import EPISODE_METRICS, run_episodes

SUMO_ENV_ID = "LaneChangeSumo-v0"
ZOO_SET = "sumo"
LEARNERS = ("regular_dqn", "adherence_dqn")
PARTS = ("untrained", "scratch", "transfer")
#: The env config of every run in SUMO: its default backend, named so that a SUMO run has its own cache file beside
#: the LaneChange-v0 run of the same method and seed (and the tidy table knows where it ran).
SUMO_CONFIG = (("backend", "libsumo"),)
#: Test episodes no earlier benchmark used (paper table 3_000_000+, map 4_000_000+, dynamic 6_000_000+, drives
#: 7_000_000+).
TEST_SEEDS = 8_000_000


#: SUMO's halting threshold (its ``getLastStepHaltingNumber``, queue and jam outputs): slower than this is halting
#: [m/s].
HALTING_SPEED = 0.1
#: The queue measures of a drive (:class:`QueueMeasure`), in the episode's final info: the halting vehicles on the
#: approach (mean and max over the decisions) [vehicles], and the time the ego spent halting [s].
QUEUE_KEYS = ("queue_mean", "queue_max", "ego_halting_s")


def halting_vehicles(snapshot: TrafficSnapshot, road_length: float) -> int:
    """The vehicles halting on the ego's approach: the four freeway lanes from the ego's start to the stop line.

    The same in both simulators: computed from the positions, lanes and speeds of the snapshot each env exposes
    (``env.unwrapped.snapshot()``), the ego included; the entrance lane and the road past the stop line do not count.

    :param snapshot: the traffic state at a decision
    :param road_length: the stop line's position [m]
    :return: the number of vehicles slower than :data:`HALTING_SPEED` there
    """
    positions, lanes = snapshot.positions, snapshot.lanes
    on_approach = (lanes >= 0) & (positions >= 0.0) & (positions <= road_length)
    return int(np.count_nonzero(on_approach & (snapshot.speeds < HALTING_SPEED)))


class QueueMeasure(gym.Wrapper):
    """Adds the drive's queue measures (:data:`QUEUE_KEYS`) to the info of its final step.

    Sampled at every decision (1 s), as the observation is: the halting vehicles on the approach
    (:func:`halting_vehicles`) at the reset and after each step, their mean and max over the drive; the ego's
    halting time is the decision period times the decisions after which it was halting.
    """

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset and count the queue at the start."""
        observation, info = self.env.reset(**kwargs)
        self._queues = [self._halting()]
        self._ego_halting_s = 0.0
        return observation, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step, count the queue; at the drive's end put the queue measures in the info."""
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._queues.append(self._halting())
        env = self.env.unwrapped
        if env.snapshot().ego_speed < HALTING_SPEED:
            self._ego_halting_s += env.config.decision_period
        if terminated or truncated:
            info = {**info, "queue_mean": float(np.mean(self._queues)), "queue_max": float(max(self._queues)),
                    "ego_halting_s": self._ego_halting_s}  # fmt: skip
        return observation, reward, terminated, truncated, info

    def _halting(self) -> int:
        env = self.env.unwrapped
        return halting_vehicles(env.snapshot(), env.config.road_length)


@dataclass(frozen=True)
class SumoPreset:
    """The runs of the benchmark.

    :param sumo: the budget of SUMO's runs (training from scratch, fine-tuning, every SUMO evaluation)
    :param lane_change: the budget of LaneChange-v0's runs (the same test seeds)
    :param n_seeds: training seeds per learner and part
    :param first_seed: the training seeds are ``first_seed ..``
    """

    sumo: Budget
    lane_change: Budget
    n_seeds: int
    first_seed: int = 300


def _budgets(n_timesteps: int, n_test: int, n_validation: int, curve: tuple[int, ...], **extra: Any) -> dict:
    shared = dict(curve_timesteps=curve, test_seed_start=TEST_SEEDS, **extra)
    return {
        "sumo": Budget(ZOO_SET, n_timesteps, n_test, n_validation, env_id=SUMO_ENV_ID, **shared),
        "lane_change": Budget(ZOO_SET, n_timesteps, n_test, n_validation, **shared),
    }


PRESETS = {
    # What the shared 2-core machine affords next to six other sessions: 10k steps (~250 episodes), 5 seeds.
    "full": SumoPreset(**_budgets(10_000, 50, 5, (2_500, 5_000, 10_000)), n_seeds=5),
    # Every kind of run, a few hundred steps each, for the test suite.
    "tiny": SumoPreset(**_budgets(150, 1, 1, (150,), overrides=TINY_OVERRIDES), n_seeds=1),
}


@dataclass(frozen=True)
class SimulatorTransferSpec(RunSpec):
    """Train in LaneChange-v0 (``budget``), test there and zero-shot in SUMO, then fine-tune in SUMO (``sumo``)."""

    sumo: Budget = field(default=PRESETS["tiny"].sumo, compare=False)

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"simulator_transfer_{super().name}"

    def stage_inputs(self) -> tuple[Any, ...]:
        """The SUMO budget (in the cache key)."""
        return ("simulator_transfer", self.sumo)

    def execute(self) -> dict[str, Any]:
        """Do the run; its stages are filed as ``<learner>``, ``<learner>_zero_shot`` and ``<learner>_fine_tuned``."""
        started, cpu_started = time.perf_counter(), time.process_time()
        budget, sumo = self.budget, self.sumo
        model, env_kwargs, n_timesteps = build_model(self)
        train_cpu = time.process_time()
        curve, _, evaluation_cpu = learn_with_curve(
            model, n_timesteps, budget.curve(n_timesteps), make_env(self.theta, env_kwargs), budget.validation_seeds
        )
        train_cpu = time.process_time() - train_cpu - evaluation_cpu
        test_env = final_evaluation_env(model, self.theta, env_kwargs, budget.env_id)
        test = greedy_episodes(model, test_env, budget.test_seeds)
        stages = [self._stage(self.method, model, curve, test, n_timesteps)]
        sumo_spec = RunSpec(self.preset, self.method, self.theta, self.seed, sumo, self.definition)
        _, sumo_kwargs, _ = build_model(sumo_spec)  # the SUMO section's env kwargs
        validation_env = make_env(self.theta, sumo_kwargs, SUMO_ENV_ID)
        zero_shot = curve_point(model, validation_env, sumo.validation_seeds, 0)
        test_env = make_env(self.theta, sumo_kwargs, SUMO_ENV_ID)
        zero_shot_test = greedy_episodes(model, test_env, sumo.test_seeds)
        stages.append(self._stage(f"{self.method}_zero_shot", model, [], zero_shot_test, 0))
        model.set_env(make_env(self.theta, sumo_kwargs, SUMO_ENV_ID))
        fine_steps = sumo.n_timesteps or n_timesteps
        fine_cpu = time.process_time()
        fine_curve, _, evaluation_cpu = learn_with_curve(
            model, fine_steps, sumo.curve(fine_steps), validation_env, sumo.validation_seeds, reset_num_timesteps=False
        )
        train_cpu += time.process_time() - fine_cpu - evaluation_cpu
        test_env = final_evaluation_env(model, self.theta, sumo_kwargs, SUMO_ENV_ID)
        test = greedy_episodes(model, test_env, sumo.test_seeds)
        stages.append(self._stage(f"{self.method}_fine_tuned", model, [zero_shot, *fine_curve], test, fine_steps))
        record = spec_record(self)
        # The training CPU time (the runner's time estimates read it), the evaluations left out.
        record.update(stages=stages, n_timesteps=n_timesteps + fine_steps, train_cpu_seconds=train_cpu)
        return {**record, "seconds": time.perf_counter() - started, "cpu_seconds": time.process_time() - cpu_started}

    def _stage(self, method: str, model: Any, curve: list, test: list, n_timesteps: int) -> dict[str, Any]:
        record = spec_record(self)
        record["spec"]["method"] = method
        record.update(curve=curve, test=test, n_timesteps=n_timesteps, n_updates=int(model._n_updates))
        if hasattr(model, "theta_hat"):
            record["theta_hat"] = model.theta_hat
        return record


def cache_preset(preset_name: str) -> str:
    """The run-cache folder of a preset."""
    return f"sumo_comparison_{preset_name}"


def sumo_specs(preset_name: str, parts: Any = PARTS, n_seeds: int | None = None) -> list[RunSpec]:
    """The runs of a preset, or of some of its parts and its first ``n_seeds`` training seeds."""
    preset = PRESETS[preset_name]
    folder = cache_preset(preset_name)
    seeds = range(preset.first_seed, preset.first_seed + (preset.n_seeds if n_seeds is None else n_seeds))
    specs: list[RunSpec] = []
    if "untrained" in parts:
        for budget, config in ((preset.sumo, SUMO_CONFIG), (preset.lane_change, ())):
            untrained = driver_alone_specs(folder, budget) + rule_specs(folder, budget, [PAPER_THETA])
            specs += [dataclasses.replace(spec, env_config=config) for spec in untrained]
    if "scratch" in parts:
        for learner in LEARNERS:
            specs += make_specs(folder, preset.sumo, learner, [PAPER_THETA], seeds, SUMO_CONFIG)
    if "transfer" in parts:
        specs += [
            SimulatorTransferSpec(
                folder, learner, PAPER_THETA, seed, preset.lane_change, METHODS[learner], sumo=preset.sumo
            )  # fmt: skip
            for learner in LEARNERS
            for seed in seeds
        ]
    return specs


def runs_table(results: list[dict[str, Any]]) -> Any:
    """The tidy per-run table with ``simulator`` (where it was evaluated) and ``trained_in`` columns."""
    import pandas as pd

    rows = []
    for result in results:
        env_id = SUMO_ENV_ID if result["spec"].get("env_config") else ENV_ID
        if "stages" in result:
            shared = {key: result[key] for key in ("commit", "command", "machine", "date") if key in result}
            for stage in result["stages"]:
                method = stage["spec"]["method"]
                simulator = ENV_ID if method in LEARNERS else SUMO_ENV_ID
                trained_in = ENV_ID if not method.endswith("_fine_tuned") else f"{ENV_ID} then {SUMO_ENV_ID}"
                for row in tidy_rows({**stage, **shared, "seconds": result["seconds"]}):
                    rows.append({**row, "simulator": simulator, "trained_in": trained_in})
        else:
            trained = result["spec"]["method"] in LEARNERS
            for row in tidy_rows(result):
                rows.append({**row, "simulator": env_id, "trained_in": env_id if trained else "untrained"})
    return pd.DataFrame(rows)


def simulator_section(runs: Any, simulator: str) -> list[str]:
    """Markdown: every method evaluated in ``simulator`` (IQM across seeds of the test return, speed, travel time)."""
    import pandas as pd

    final = runs[(runs["split"] == "test") & (runs["simulator"] == simulator)]
    rows = []
    for (method, trained_in), group in final.groupby(["method", "trained_in"], sort=False):
        label = METHODS[method].label if method in METHODS else method
        rows.append({
            "method": label, "trained in": trained_in, "n": len(group),
            "return (IQM [95% CI])": stats.aggregate(group["return"].to_numpy()).format(),
            "speed km/h": f"{group['average_speed_kmh'].mean():.1f}",
            "travel time s": f"{group['travel_time'].mean():.1f}",
            "lane changes": f"{group['lane_changes'].mean():.2f}",
            "missed lane change cost": f"{group['missed_lane_change'].mean():.2f}",
        })  # fmt: skip
    lines = [f"## Evaluated in {simulator}", "", stats.markdown_table(pd.DataFrame(rows)), ""]
    untrained = final[final["trained_in"] == "untrained"]
    if len(untrained):
        best = best_rule(untrained.assign(theta=PAPER_THETA), PAPER_THETA)
        if best is not None:
            lines += [f"Best rule that needs no learning on these episodes: `{best[0]}`, return {best[1]:.2f}.", ""]
            learned = final[final["trained_in"] != "untrained"]
            for (method, trained_in), group in learned.groupby(["method", "trained_in"], sort=False):
                label = METHODS[method].label if method in METHODS else method
                scores = stats.run_scores(group, "return")
                if stats.n_runs(scores) >= 2:
                    lines.append("- " + against_best_rule(f"{label} (trained in {trained_in})", scores, best))
    return [*lines, ""]


def queue_drives(preset_name: str) -> dict[str, list[dict[str, float]]]:
    """The driver alone's test drives in each simulator again, with the queue measures (:class:`QueueMeasure`).

    Outside the run cache (the cached runs of the driver alone predate the queue measures): the same env kwargs and
    seeds as the cached run, at theta 0 and advice "keep" as :func:`~sb3_adherence.evaluation.run_driver_alone`.

    :param preset_name: the preset
    :return: {simulator: episodes}
    """
    drives = {}
    for spec in sumo_specs(preset_name, ["untrained"]):
        if spec.method != "baseline":
            continue
        env_id = spec.budget.env_id
        _, env_kwargs, _ = zoo_hyperparameters(spec.zoo_set, "adherence_dqn", env_id)
        env = QueueMeasure(make_env(0.0, with_env_config(env_kwargs, spec.env_config), env_id))
        keys = (*EPISODE_METRICS, *QUEUE_KEYS)
        drives[env_id] = run_episodes(lambda observation: 1, env, spec.budget.test_seeds, keys)
        env.close()
    return drives


#: The driver table's columns: (episode key, column label).
DRIVER_COLUMNS = (
    ("average_speed_kmh", "speed km/h"),
    ("travel_time", "travel time s"),
    ("lane_changes", "lane changes"),
    ("queue_mean", "queue: mean halting vehicles"),
    ("queue_max", "queue: max halting vehicles"),
    ("ego_halting_s", "ego halting s"),
    ("return", "return"),
)


def driver_section(results: list[dict[str, Any]], queues: dict[str, list[dict[str, float]]]) -> list[str]:
    """Markdown: the driver alone in both simulators, means over the test drives with 95% bootstrap CIs.

    :param results: the cached runs (the driver alone's among them)
    :param queues: :func:`queue_drives`, the same drives with the queue measures
    """
    import pandas as pd

    rows, same_drives = [], []
    for result in results:
        if result["spec"]["method"] != "baseline":
            continue
        simulator = SUMO_ENV_ID if result["spec"].get("env_config") else ENV_ID
        drives = result["test"]
        again = queues.get(simulator, [])
        same_drives.append([episode["return"] for episode in drives] == [episode["return"] for episode in again])
        drives = [{**episode, **{key: queue.get(key, np.nan) for key in QUEUE_KEYS}}
                  for episode, queue in zip(drives, again or [{}] * len(drives), strict=True)]  # fmt: skip
        row: dict[str, Any] = {"simulator": simulator, "drives": len(drives)}
        for metric, label in DRIVER_COLUMNS:
            values = np.array([episode.get(metric, np.nan) for episode in drives], dtype=float)
            row[label] = stats.aggregate(values, "mean").format(1)  # drives that did not finish have no travel time
        finished = np.isfinite([episode.get("travel_time", np.nan) for episode in drives])
        row["reached the stop line"] = f"{finished.mean():.2f}"
        rows.append(row)
    if not rows:
        return []
    check = ("they gave the cached drives' returns exactly" if all(same_drives) else
             "WARNING: their returns differ from the cached drives' (the code changed since that run)")  # fmt: skip
    return ["## The driver alone (theta 0: every action its own)", "",
            "Means over the test drives, 95% bootstrap CIs over drives (one run, no training seed).", "",
            stats.markdown_table(pd.DataFrame(rows)), "",
            f"Queues: the vehicles halting (slower than {HALTING_SPEED} m/s, SUMO's halting threshold) on the ego's "
            "approach (the four freeway lanes from its start to the stop line, the ego included), counted at every "
            "decision (1 s) from the positions and speeds each simulator exposes, their mean and max per drive; the "
            "ego's halting time in s (decisions after which it was halting, times 1 s). Measured by re-running the "
            f"same drives at this commit (`QueueMeasure`, outside the run cache); {check}.", ""]  # fmt: skip


def transfer_section(runs: Any) -> list[str]:
    """Markdown: from scratch in SUMO against trained in LaneChange-v0 (zero-shot, fine-tuned): IQM and steps."""
    lines = ["## Simulator transfer", ""]
    sumo = runs[runs["simulator"] == SUMO_ENV_ID]
    for learner in LEARNERS:
        scratch = stats.run_scores(stats.select(sumo, split="test", method=learner), "return")
        zero = stats.run_scores(stats.select(sumo, split="test", method=f"{learner}_zero_shot"), "return")
        tuned = stats.run_scores(stats.select(sumo, split="test", method=f"{learner}_fine_tuned"), "return")
        if not (stats.n_runs(scratch) and stats.n_runs(zero)):
            continue
        line = (f"- {METHODS[learner].label}: from scratch in SUMO {stats.aggregate(scratch).format()} (n = "
                f"{stats.n_runs(scratch)}); trained in {ENV_ID}, zero-shot {stats.aggregate(zero).format()} (n = "
                f"{stats.n_runs(zero)}), zero-shot - scratch {stats.difference(zero, scratch).format()}")  # fmt: skip
        if stats.n_runs(tuned):
            line += (f"; fine-tuned {stats.aggregate(tuned).format()} (n = {stats.n_runs(tuned)}), fine-tuned - "
                     f"scratch {stats.difference(tuned, scratch).format()}")  # fmt: skip
            steps_scratch, curves_scratch = stats.run_curves(stats.select(sumo, split="validation", method=learner),
                                                             "return")  # fmt: skip
            steps_tuned, curves_tuned = stats.run_curves(
                stats.select(sumo, split="validation", method=f"{learner}_fine_tuned"), "return"
            )
            target = stats.iqm(curves_scratch[:, -1])
            reach_scratch = stats.steps_to_reach(steps_scratch, np.apply_along_axis(stats.iqm, 0, curves_scratch),
                                                 target)  # fmt: skip
            reach_tuned = stats.steps_to_reach(steps_tuned, np.apply_along_axis(stats.iqm, 0, curves_tuned), target)
            line += (f"; steps to reach the from-scratch final validation IQM ({target:.2f}): from scratch "
                     f"{reach_scratch:g}, fine-tuned {reach_tuned:g} (inf: not reached)")  # fmt: skip
        lines.append(line)
    return [*lines, ""]


def write_report(
    output_dir: str, preset_name: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str
) -> str:
    """The per-run CSV and the markdown; return the markdown."""
    suffix = "" if preset_name == "full" else f"_{preset_name}"
    runs = runs_table(results)
    runs.to_csv(os.path.join(output_dir, f"sumo_runs{suffix}.csv"), index=False)
    preset = PRESETS[preset_name]
    lines = [
        f"# {ENV_ID} and {SUMO_ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"theta {PAPER_THETA}; `zoo_configs/{ZOO_SET}/` (the tuned hyperparameters, not tuned on SUMO), "
        f"{preset.sumo.n_timesteps} training steps, {preset.n_seeds} training seeds; {preset.sumo.n_test_episodes} "
        f"test episodes (seeds {TEST_SEEDS}+, the same seeds in both simulators), averaged within each run; IQM and "
        f"95% stratified-bootstrap CIs across training seeds (rliable). Per-run rows: [sumo_runs{suffix}.csv]"
        f"(sumo_runs{suffix}.csv).",
        "",
        *driver_section(results, queue_drives(preset_name)),
        *simulator_section(runs, ENV_ID),
        *simulator_section(runs, SUMO_ENV_ID),
        *transfer_section(runs),
        "## Time",
        "",
        timing,
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"sumo_comparison{suffix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run (part of) the benchmark from the command line and report on every cached run of the preset."""
    parser = argparse.ArgumentParser(description="LaneChange-v0 against LaneChangeSumo-v0, and transfer.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS), help="run only these parts")
    parser.add_argument("--seeds", type=count, default=None, help="run only the preset's first N training seeds")
    parser.add_argument("--estimate-cores", type=count, default=2, help="cores of the time estimate (default 2)")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    run_and_report(
        args, sumo_specs(args.preset, args.parts, args.seeds), sumo_specs(args.preset),
        # Estimated from the runs of one stage (a transfer run counts as its LaneChange-v0 training only).
        lambda results, missing: estimate_text([r for r in results if "stages" not in r], sumo_specs("full"),
                                               missing, args.estimate_cores, "full benchmark"),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, args.preset, results, run_provenance, timing
        ),
    )  # fmt: skip


if __name__ == "__main__":
    main()
