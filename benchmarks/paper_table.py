"""The paper's comparison (Sun, Bang, Malikopoulos 2025, Table II) on LaneChange-v0, with confidence intervals.

Methods, all with the same training budget and evaluated on the same fixed set of seeded test episodes:

- ``baseline``: the driver alone (it ignores every recommendation);
- ``regular_dqn``: SB3's DQN unchanged, on the same env (partial compliance is noise to it);
- ``full_compliance_dqn``: AdherenceDQN with theta fixed to 1 (Q on executed actions, assumes full compliance);
- ``adherence_dqn_oracle``: AdherenceDQN with theta fixed to the true value;
- ``adherence_dqn``: AdherenceDQN with theta estimated online.

A theta sweep then compares AdherenceDQN, regular DQN and the baseline at several true compliance levels.
Hyperparameters come from the rl-zoo files in ``zoo_configs/`` (one place for them); learning curves are
measured on validation episodes, never on the test episodes.

    python benchmarks/paper_table.py --preset quick      # < 30 min on 2 cores
    python benchmarks/paper_table.py --preset paper      # the paper's budget

Runs are cached under ``benchmarks/results/runs/<preset>/``: a second call redoes only what is missing.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import multiprocessing
import os
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import provenance, provenance_markdown  # noqa: E402

from sb3_adherence.evaluation import read_zoo_hyperparameters, run_episodes  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
ENV_ID = "LaneChange-v0"
PAPER_THETA = 0.5
# Test episodes: seeds TEST_SEED_START + i. Never looked at while designing the scenario (whose checks used
# seeds 0.. and 1_000_000..) or choosing hyperparameters (validation seeds).
TEST_SEED_START = 3_000_000
VALIDATION_SEED_START = 2_000_000  # learning-curve episodes, disjoint from the test episodes


@dataclass(frozen=True)
class Preset:
    """Budget of one benchmark run.

    :param zoo_set: which ``zoo_configs/<set>/`` hyperparameters to use
    :param n_timesteps: training steps per run (None: the zoo file's ``n_timesteps``)
    :param n_seeds: training seeds per method
    :param n_test_episodes: test episodes per evaluation
    :param n_curve_points: validation points on the learning curve
    :param n_validation_episodes: episodes per validation point
    :param sweep_thetas: true compliance levels of the sweep
    :param n_sweep_seeds: training seeds per method and theta in the sweep
    """

    zoo_set: str
    n_timesteps: int | None
    n_seeds: int
    n_test_episodes: int
    n_curve_points: int
    n_validation_episodes: int
    sweep_thetas: tuple[float, ...]
    n_sweep_seeds: int


PRESETS = {
    "quick": Preset("tuned", 20_000, 3, 50, 8, 5, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 1),
    "paper": Preset("paper", None, 5, 100, 20, 10, (0.1, 0.3, 0.5, 0.7, 0.9, 1.0), 3),
    # A few hundred steps of every method, for the test suite.
    "smoke": Preset("tuned", 300, 1, 2, 2, 1, (0.5,), 1),
}

#: method name -> (zoo algorithm, fixed theta: None = estimated, "true" = the env's true theta)
METHODS: dict[str, tuple[str, float | str | None] | None] = {
    "baseline": None,
    "regular_dqn": ("dqn", None),
    "full_compliance_dqn": ("adherence_dqn", 1.0),
    "adherence_dqn_oracle": ("adherence_dqn", "true"),
    "adherence_dqn": ("adherence_dqn", None),
}
SWEEP_METHODS = ("baseline", "regular_dqn", "adherence_dqn")
LABELS = {
    "baseline": "Baseline",
    "regular_dqn": "Regular DQN",
    "full_compliance_dqn": "Full-compliance DQN",
    "adherence_dqn_oracle": "AdherenceDQN (oracle theta)",
    "adherence_dqn": "AdherenceDQN (estimated theta)",
}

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
    """One training-and-evaluation run."""

    preset: str
    method: str
    theta: float
    seed: int
    results_dir: str

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"{self.method}_theta{self.theta:g}_seed{self.seed}"


def zoo_hyperparameters(zoo_set: str, algo: str) -> tuple[dict[str, Any], dict[str, Any], int]:
    """The algorithm kwargs, env kwargs and ``n_timesteps`` of ``zoo_configs/<zoo_set>/<algo>.yml``."""
    return read_zoo_hyperparameters(os.path.join(ROOT, "zoo_configs", zoo_set, f"{algo}.yml"), ENV_ID)


def make_env(theta: float, env_kwargs: dict[str, Any]) -> gym.Env:
    """The benchmark's env at true compliance ``theta``."""
    import sb3_adherence  # noqa: F401  (registers LaneChange-v0)

    return gym.make(ENV_ID, **{**env_kwargs, "theta": theta})


def run(spec: RunSpec) -> dict[str, Any]:
    """Train (unless baseline) and evaluate one method at one theta and seed."""
    import torch as th
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_adherence import AdherenceDQN

    th.set_num_threads(1)
    preset = PRESETS[spec.preset]
    test_seeds = range(TEST_SEED_START, TEST_SEED_START + preset.n_test_episodes)
    validation_seeds = range(VALIDATION_SEED_START, VALIDATION_SEED_START + preset.n_validation_episodes)
    started = time.perf_counter()
    method = METHODS[spec.method]
    if method is None:
        _, env_kwargs, _ = zoo_hyperparameters(preset.zoo_set, "adherence_dqn")
        # The driver alone: with theta = 0 every recommendation is ignored.
        episodes = run_episodes(lambda observation: 1, make_env(0.0, env_kwargs), test_seeds)
        return {"spec": spec.__dict__, "episodes": episodes, "curve": [], "seconds": time.perf_counter() - started}

    algo, fixed_theta = method
    kwargs, env_kwargs, zoo_timesteps = zoo_hyperparameters(preset.zoo_set, algo)
    n_timesteps = preset.n_timesteps or zoo_timesteps
    if algo == "adherence_dqn":
        kwargs["theta"] = spec.theta if fixed_theta == "true" else fixed_theta
        algorithm_class: type = AdherenceDQN
    else:
        algorithm_class = DQN
    model = algorithm_class("MlpPolicy", make_env(spec.theta, env_kwargs), seed=spec.seed, device="cpu", **kwargs)

    def greedy(observation: np.ndarray) -> int:
        return int(model.predict(observation, deterministic=True)[0])

    curve: list[dict[str, float]] = []
    validation_env = make_env(spec.theta, env_kwargs)

    class LearningCurve(BaseCallback):
        """Validation return (and theta_hat) every ``n_timesteps / n_curve_points`` steps."""

        def _on_step(self) -> bool:
            if self.num_timesteps % max(1, n_timesteps // preset.n_curve_points) == 0:
                returns = [e["return"] for e in run_episodes(greedy, validation_env, validation_seeds)]
                point = {"timesteps": self.num_timesteps, "return": float(np.mean(returns))}
                if isinstance(model, AdherenceDQN):
                    point["theta_hat"] = model.theta_hat
                curve.append(point)
            return True

    model.learn(n_timesteps, callback=LearningCurve())
    episodes = run_episodes(greedy, make_env(spec.theta, env_kwargs), test_seeds)
    result = {"spec": spec.__dict__, "episodes": episodes, "curve": curve, "seconds": time.perf_counter() - started}
    if isinstance(model, AdherenceDQN):
        result["theta_hat"] = model.theta_hat
    return result


def inputs_fingerprint(spec: RunSpec) -> str:
    """Hash of what decides a run's result besides the code: the preset and the hyperparameter files."""
    digest = hashlib.sha256(repr(PRESETS[spec.preset]).encode())
    for algo in ("adherence_dqn", "dqn"):
        with open(os.path.join(ROOT, "zoo_configs", PRESETS[spec.preset].zoo_set, f"{algo}.yml"), "rb") as file:
            digest.update(file.read())
    return digest.hexdigest()[:16]


def cached_run(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec`` unless a result made with the same preset and hyperparameter files is already on disk.

    Each result records the commit it was made with; the report lists them, so a table built from runs of
    different code says so.
    """
    path = os.path.join(spec.results_dir, "runs", spec.preset, f"{spec.name}.json")
    fingerprint = inputs_fingerprint(spec)
    if os.path.exists(path):
        with open(path) as file:
            cached = json.load(file)
        if cached.get("inputs") == fingerprint:
            return cached
    result = run(spec)
    result.update(inputs=fingerprint, commit=provenance()["commit"])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path + ".tmp", "w") as file:
        json.dump(result, file)
    os.replace(path + ".tmp", path)  # a killed run leaves no half-written result
    return result


def run_all(specs: list[RunSpec], n_workers: int) -> list[dict[str, Any]]:
    """Run the specs in parallel worker processes, with a progress bar, in a stable order."""
    from tqdm import tqdm

    results: dict[int, dict[str, Any]] = {}
    context = multiprocessing.get_context("spawn")  # no torch state shared with the workers
    with context.Pool(n_workers) as pool, tqdm(total=len(specs), desc="runs", unit="run") as progress:
        for index, result in pool.imap_unordered(_indexed_run, list(enumerate(specs))):
            results[index] = result
            progress.update()
    return [results[index] for index in range(len(specs))]


def _indexed_run(indexed_spec: tuple[int, RunSpec]) -> tuple[int, dict[str, Any]]:
    """:func:`cached_run` that returns the spec's index, so results can arrive in any order."""
    index, spec = indexed_spec
    return index, cached_run(spec)


# ---------------------------------------------------------------------------------------------------- statistics


def mean_ci(values: np.ndarray) -> tuple[float, float, int]:
    """Mean, half-width of the 95% Student-t confidence interval, and number of the finite values.

    NaN values (travel times of drives that crashed or timed out) are left out; the half-width is NaN below
    two values.
    """
    from scipy import stats

    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) < 2:
        return (float(values.mean()) if len(values) else float("nan")), float("nan"), len(values)
    half_width = stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return float(values.mean()), float(half_width), len(values)


def _nanmean(values: Any, axis: int | None = None) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN slice stays NaN
        return np.nanmean(np.asarray(values, dtype=float), axis=axis)


def per_seed_means(results: list[dict[str, Any]], metric: str) -> np.ndarray:
    """A method's metric averaged over the test episodes (NaNs left out), one value per training seed."""
    return np.array([_nanmean([episode[metric] for episode in result["episodes"]]) for result in results])


def per_episode_means(results: list[dict[str, Any]], metric: str) -> np.ndarray:
    """A method's metric per test episode, averaged over training seeds (episodes are paired across methods)."""
    return _nanmean([[episode[metric] for episode in result["episodes"]] for result in results], axis=0)


def spread(results: list[dict[str, Any]], metric: str) -> tuple[float, float, int, str]:
    """Mean, 95% CI half-width, sample size and what the CI is over.

    Across training seeds when there are several; across test episodes for the untrained baseline or a single
    training seed.
    """
    if len(results) == 1:
        return (*mean_ci(np.array([episode[metric] for episode in results[0]["episodes"]])), "test episodes")
    return (*mean_ci(per_seed_means(results, metric)), "training seeds")


# ---------------------------------------------------------------------------------------------------- reports


def fmt(mean: float, half_width: float, *_: Any) -> str:
    """``mean ± half_width`` (extra fields of :func:`spread` are ignored)."""
    return f"{mean:.2f}" if np.isnan(half_width) else f"{mean:.2f} ± {half_width:.2f}"


def comparisons(by_method: dict[str, list[dict[str, Any]]]) -> list[str]:
    """The paper's two headline comparisons, with significance tests."""
    from scipy import stats

    lines = []
    baseline_time = per_episode_means(by_method["baseline"], "travel_time")
    for method in METHODS:
        if method == "baseline":
            continue
        method_time = per_episode_means(by_method[method], "travel_time")
        relative = per_seed_means(by_method[method], "travel_time") / _nanmean(baseline_time) - 1
        mean, half_width, _ = mean_ci(100 * relative)
        paired = stats.ttest_rel(method_time, baseline_time, nan_policy="omit")
        lines.append(
            f"- {LABELS[method]}: travel time {fmt(mean, half_width)} % against the baseline "
            f"(paired t-test over the test episodes: p = {paired.pvalue:.2g})"
        )
    regular = by_method["regular_dqn"]
    for method in ("adherence_dqn", "adherence_dqn_oracle", "full_compliance_dqn"):
        difference = per_seed_means(by_method[method], "return").mean() - per_seed_means(regular, "return").mean()
        relative = 100 * difference / abs(per_seed_means(regular, "return").mean())
        welch = stats.ttest_ind(
            per_seed_means(by_method[method], "return"), per_seed_means(regular, "return"), equal_var=False
        )
        paired = stats.ttest_rel(
            per_episode_means(by_method[method], "return"), per_episode_means(regular, "return"), nan_policy="omit"
        )
        lines.append(
            f"- {LABELS[method]}: return {difference:+.2f} ({relative:+.1f} %) against Regular DQN "
            f"(Welch t-test across seeds: p = {welch.pvalue:.2g}; paired over test episodes: p = {paired.pvalue:.2g})"
        )
    return lines


def write_table(
    results_dir: str,
    preset_name: str,
    by_method: dict[str, list[dict[str, Any]]],
    run_provenance: dict[str, str],
) -> str:
    """Write the markdown and CSV of the paper's table; return the markdown."""
    preset = PRESETS[preset_name]
    header = ["Metric", *(LABELS[m] for m in METHODS), "Paper: Baseline", "Paper: Regular RL", "Paper: Adherence RL"]
    rows = []
    for metric, (label, paper) in METRICS.items():
        cells = [fmt(*spread(by_method[method], metric)) for method in METHODS]
        paper_cells = [f"{value:g}" for value in paper] if paper else ["", "", ""]
        rows.append([label, *cells, *paper_cells])
    trained = [r for method in METHODS if method != "baseline" for r in by_method[method]]
    theta_hats = [r["theta_hat"] for r in by_method["adherence_dqn"]]
    budget = preset.n_timesteps or zoo_hyperparameters(preset.zoo_set, "adherence_dqn")[2]
    lines = [
        f"# Paper table on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- training runs: {sum(r['seconds'] for r in trained) / 60:.1f} CPU-min in all; made at commit(s) "
        f"{', '.join(sorted({r.get('commit', 'unknown') for method in METHODS for r in by_method[method]}))}",
        "",
        f"True theta {PAPER_THETA}; {budget} training steps per run with the `zoo_configs/{preset.zoo_set}/` "
        f"hyperparameters; {preset.n_seeds} training seeds per method; {preset.n_test_episodes} fixed test "
        "episodes. Mean ± 95% CI across training seeds (for the untrained baseline: across test episodes). Travel "
        "times are those of the drives that reached the stop line (crashes are in the crash rate). "
        "The paper's cumulative and speed rewards are shifted by an unstated constant and its reward weights are "
        "not given, so only signs and orderings of the reward rows compare.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        f"theta_hat at the end of training (estimated): {fmt(*mean_ci(np.array(theta_hats)))}",
        "",
        *comparisons(by_method),
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(results_dir, f"paper_table_{preset_name}.md"), "w") as file:
        file.write(markdown)
    with open(os.path.join(results_dir, f"paper_table_{preset_name}.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["metric", "method", "mean", "ci95_half_width", "n", "ci_over"])
        for metric in METRICS:
            for method in METHODS:
                writer.writerow([metric, method, *spread(by_method[method], metric)])
        writer.writerow([])
        for key, value in run_provenance.items():
            writer.writerow([f"# {key}", value])
    return markdown


def plot_curves(results_dir: str, preset_name: str, by_method: dict[str, list[dict[str, Any]]]) -> None:
    """Learning curves (validation return against steps, band = min..max across seeds) and theta_hat."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (returns_axis, theta_axis) = plt.subplots(1, 2, figsize=(12, 4.5))
    for method, results in by_method.items():
        if method == "baseline" or not results[0]["curve"]:
            continue
        steps = [point["timesteps"] for point in results[0]["curve"]]
        values = np.array([[point["return"] for point in r["curve"]] for r in results])
        returns_axis.plot(steps, values.mean(axis=0), label=LABELS[method])
        returns_axis.fill_between(steps, values.min(axis=0), values.max(axis=0), alpha=0.2)
        if method == "adherence_dqn":
            thetas = np.array([[point["theta_hat"] for point in r["curve"]] for r in results])
            theta_axis.plot(steps, thetas.mean(axis=0), label="theta_hat (mean over seeds)")
            theta_axis.fill_between(steps, thetas.min(axis=0), thetas.max(axis=0), alpha=0.2)
    baseline_return = np.mean([e["return"] for e in by_method["baseline"][0]["episodes"]])
    returns_axis.axhline(baseline_return, color="gray", linestyle="--", label="Baseline (test episodes)")
    returns_axis.set(xlabel="environment steps", ylabel="validation return", title="Learning curves")
    returns_axis.legend(fontsize=8)
    theta_axis.axhline(PAPER_THETA, color="gray", linestyle="--", label="true theta")
    theta_axis.set(xlabel="environment steps", ylabel="theta_hat", ylim=(0, 1), title="Compliance estimate")
    theta_axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(os.path.join(results_dir, f"learning_curves_{preset_name}.png"), dpi=110)
    plt.close(figure)


def write_sweep(
    results_dir: str,
    preset_name: str,
    sweep: dict[tuple[str, float], list[dict[str, Any]]],
    run_provenance: dict[str, str],
) -> str:
    """Markdown, CSV and plot of the theta sweep; return the markdown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    thetas = PRESETS[preset_name].sweep_thetas
    lines = [
        f"# Theta sweep on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        "",
        f"{PRESETS[preset_name].n_sweep_seeds} training seed(s) per method and theta; mean ± 95% CI across training "
        "seeds, or across the test episodes where there is one seed (and for the baseline).",
        "",
        "| theta | " + " | ".join(f"{LABELS[m]}: travel time (s) | {LABELS[m]}: return" for m in SWEEP_METHODS) + " |",
        "|" + "---|" * (1 + 2 * len(SWEEP_METHODS)),
    ]
    rows = []
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for method in SWEEP_METHODS:
        for axis, metric in zip(axes, ("travel_time", "return"), strict=True):
            stats = [spread(sweep[(method, theta)], metric) for theta in thetas]
            means, half_widths = [row[0] for row in stats], np.array([row[1] for row in stats])
            axis.errorbar(thetas, means, yerr=np.nan_to_num(half_widths), marker="o", capsize=3, label=LABELS[method])
    for theta in thetas:
        cells = []
        for method in SWEEP_METHODS:
            for metric in ("travel_time", "return"):
                cells.append(fmt(*spread(sweep[(method, theta)], metric)))
        rows.append([f"{theta:g}", *cells])
        lines.append("| " + " | ".join(rows[-1]) + " |")
    axes[0].set(xlabel="true theta", ylabel="travel time (s)")
    axes[1].set(xlabel="true theta", ylabel="return")
    axes[1].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(os.path.join(results_dir, f"theta_sweep_{preset_name}.png"), dpi=110)
    plt.close(figure)
    markdown = "\n".join(lines) + "\n"
    with open(os.path.join(results_dir, f"theta_sweep_{preset_name}.md"), "w") as file:
        file.write(markdown)
    with open(os.path.join(results_dir, f"theta_sweep_{preset_name}.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["theta", *(f"{m}_{k}" for m in SWEEP_METHODS for k in ("travel_time", "return"))])
        writer.writerows(rows)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line."""
    parser = argparse.ArgumentParser(description="Reproduce the paper's Table II on LaneChange-v0.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel runs (default: cores)")
    parser.add_argument("--no-sweep", action="store_true", help="skip the theta sweep")
    parser.add_argument("--results-dir", default=RESULTS, help="where results and the run cache go")
    args = parser.parse_args(argv)
    results_dir = os.path.abspath(args.results_dir)
    preset = PRESETS[args.preset]
    started = time.perf_counter()
    run_provenance = provenance()  # the code that runs is the code at the start

    table_specs = [
        RunSpec(args.preset, method, PAPER_THETA, seed, results_dir)
        for method in METHODS
        for seed in range(1 if method == "baseline" else preset.n_seeds)
    ]
    # The driver alone ignores recommendations whatever theta: one baseline run (the table's) serves every theta.
    sweep_runs = [
        (theta, RunSpec(args.preset, method, PAPER_THETA if method == "baseline" else theta, seed, results_dir))
        for theta in ([] if args.no_sweep else preset.sweep_thetas)
        for method in SWEEP_METHODS
        for seed in range(1 if method == "baseline" else preset.n_sweep_seeds)
    ]
    # The sweep reuses the table's theta = 0.5 runs.
    specs = list(dict.fromkeys(table_specs + [spec for _, spec in sweep_runs]))
    results = dict(zip(specs, run_all(specs, args.workers), strict=True))
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"

    os.makedirs(results_dir, exist_ok=True)
    by_method = {method: [results[s] for s in table_specs if s.method == method] for method in METHODS}
    print(write_table(results_dir, args.preset, by_method, run_provenance))
    plot_curves(results_dir, args.preset, by_method)
    if sweep_runs:
        sweep: dict[tuple[str, float], list[dict[str, Any]]] = {}
        for theta, spec in sweep_runs:
            sweep.setdefault((spec.method, theta), []).append(results[spec])
        print(write_sweep(results_dir, args.preset, sweep, run_provenance))


if __name__ == "__main__":
    main()
