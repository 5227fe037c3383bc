"""Offline AdherenceDQN against d3rlpy's DiscreteCQL, DQN and DiscreteBC on the same recorded drives of the driver.

Every learner gets the same drives (``record_driver_drives``, 500 per training seed, at the structural edge's drive
seeds), the same gradient-step budget, network (the tuned zoo file's MLP 128x128), batch, learning rate and gamma,
one torch thread. d3rlpy reads the drives from the Minari dataset they are written to
(:mod:`sb3_adherence.adherence_dqn.minari_io`) and learns as if the driver executed every action; AdherenceDQN's
target knows it will be followed with probability theta. Each is a recommender (greedy on its Q; BC: the driver's
own most likely action) against the driver at each theta, next to the rules that need no learning on the same
episodes. The CQL weight of each conservative learner is chosen per theta on the validation episodes (seeds
2_000_000+, highest IQM return); the test episodes (seeds 12_000_000+) were used by no result before.

    python -m benchmarks.offline_peers --output                        # the committed report
    python -m benchmarks.offline_peers --thetas 0.5 --output           # theta 0.5 only
    python -m benchmarks.offline_peers --env-id LaneChangeSituations-v0 --output   # another scenario
    python -m benchmarks.offline_peers --preset tiny --results-dir /tmp/peers      # every stage, for the tests
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, run_and_report
from benchmarks.runner.d3rlpy_peers import D3RLPY_CONFIGS, D3rlpyPeerSpec
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, against_best_rule_columns, best_rule, rules_table
from benchmarks.runner.specs import (
    ENV_ID,
    TINY_OVERRIDES,
    Budget,
    Method,
    RunSpec,
    driver_alone_specs,
    rule_specs,
)
from benchmarks.structural_edge.report import relative_travel_time, result_rows
from benchmarks.structural_edge.stages import OFFLINE_METHOD, UNSUPPORTED, UNSUPPORTED_PROBABILITY, OfflineSpec

OFFLINE = "adherence_dqn_offline"
#: The compared learners, in the report's order, with their labels.
LEARNERS = {
    OFFLINE: "AdherenceDQN offline (learn_offline)",
    "d3rlpy_discrete_cql": "d3rlpy DiscreteCQL",
    "d3rlpy_dqn": "d3rlpy DQN",
    "d3rlpy_discrete_bc": "d3rlpy DiscreteBC",
}
#: d3rlpy's learners read the AdherenceDQN zoo file's hyperparameters (their network, learning rate, batch, gamma).
PEER_METHODS = {name: Method(label, "adherence_dqn") for name, label in LEARNERS.items() if name in D3RLPY_CONFIGS}


@dataclass(frozen=True)
class PeersPreset:
    """The benchmark's runs.

    :param budget: the evaluation episodes (the offline runs train no online steps)
    :param n_seeds: training seeds per method, ``first_seed ..``
    :param first_seed: the first training seed (its drives: ``DRIVE_SEED_START + seed * n_drives + i``)
    :param n_drives: recorded drives per training seed
    :param gradient_steps: every learner's gradient steps
    :param conservative_weights: AdherenceDQN's CQL weights tried (one chosen per theta on validation episodes)
    :param cql_alphas: d3rlpy DiscreteCQL's alphas tried (likewise)
    :param thetas: the drivers met
    """

    budget: Budget
    n_seeds: int
    first_seed: int
    n_drives: int
    gradient_steps: int
    conservative_weights: tuple[float, ...]
    cql_alphas: tuple[float, ...]
    thetas: tuple[float, ...]


PRESETS = {
    "full": PeersPreset(Budget("tuned", 20_000, 300, 100, test_seed_start=12_000_000), 5, 300, 500, 20_000,
                        (0.0, 0.1, 1.0), (0.1, 1.0), (0.5, 0.2, 0.8)),  # fmt: skip
    "tiny": PeersPreset(Budget("tuned", 200, 2, 1, overrides=TINY_OVERRIDES, test_seed_start=12_000_000), 2, 0, 3, 50,
                        (0.0, 1.0), (1.0,), (0.5, 0.8)),  # fmt: skip
}


def cache_preset(preset_name: str, env_id: str) -> str:
    """The cache folder of a preset in an env (each env its own: a run's file name does not name the env)."""
    return f"offline_peers_{preset_name}" + ("" if env_id == ENV_ID else f"_{env_id}")


def specs(preset: PeersPreset, folder: str, thetas: tuple[float, ...]) -> list[RunSpec]:
    """The driver alone, the rules at each theta, the offline AdherenceDQN per theta and weight, the d3rlpy runs."""
    budget, seeds = preset.budget, range(preset.first_seed, preset.first_seed + preset.n_seeds)
    runs = driver_alone_specs(folder, budget) + rule_specs(folder, budget, thetas)
    runs += [
        OfflineSpec(folder, OFFLINE, theta, seed, budget, OFFLINE_METHOD, n_drives=preset.n_drives,
                    gradient_steps=(preset.gradient_steps,), conservative_weight=weight)
        for theta in thetas for weight in preset.conservative_weights for seed in seeds
    ]  # fmt: skip
    # d3rlpy's models do not depend on theta: one model per seed, evaluated at every theta of the preset.
    weights = {"d3rlpy_discrete_cql": preset.cql_alphas, "d3rlpy_dqn": (0.0,), "d3rlpy_discrete_bc": (0.0,)}
    runs += [
        D3rlpyPeerSpec(folder, method, 0.0, seed, budget, PEER_METHODS[method], n_drives=preset.n_drives,
                       gradient_steps=preset.gradient_steps, conservative_weight=weight, thetas=preset.thetas)
        for method in PEER_METHODS for weight in weights[method] for seed in seeds
    ]  # fmt: skip
    return runs


def table(results: list[dict[str, Any]], thetas: tuple[float, ...]) -> Any:
    """The tidy per-run table: one row per run, theta, split (the map's columns and the offline ones)."""
    import pandas as pd

    rows = [row for result in results for row in result_rows(result, thetas)]
    frame = pd.DataFrame(rows).drop(columns=["pretrain_theta"])
    return frame[frame["theta"].map(lambda theta: any(np.isclose(theta, thetas)))].reset_index(drop=True)


def chosen_weights(runs: Any, theta: float) -> dict[str, float]:
    """Per learner, the CQL weight with the highest IQM validation return at ``theta`` (0 for those without one)."""
    chosen = {}
    for method in LEARNERS:
        rows = stats.select(runs, method=method, theta=theta, split="validation")
        validation = {
            float(weight): stats.aggregate(stats.run_scores(rows, "return", conservative_weight=float(weight))).point
            for weight in sorted(rows["conservative_weight"].unique())
        }  # fmt: skip
        if validation:
            chosen[method] = max(validation, key=validation.get)
    return chosen


def _cell(runs: Any, metric: str, digits: int = 2, **where: Any) -> str:
    scores = stats.run_scores(runs, metric, **where)
    return stats.aggregate(scores).format(digits) if np.isfinite(scores).any() else "n/a"


def theta_section(runs: Any, theta: float) -> list[str]:
    """At one theta: each learner at its chosen weight against the best rule, then every weight tried."""
    import pandas as pd

    missing = [label for method, label in LEARNERS.items() if stats.select(runs, method=method, theta=theta).empty]
    if missing:
        return [f"## theta = {theta:g}", "", f"Not run yet: {', '.join(missing)} (no cached run at this theta).", ""]
    chosen, best = chosen_weights(runs, theta), best_rule(runs, theta)
    main, candidates = [], []
    for method, label in LEARNERS.items():
        rows = stats.select(runs, method=method, theta=theta)
        for weight in sorted(rows["conservative_weight"].unique()):
            learner = {"method": method, "conservative_weight": float(weight)}
            where = {**learner, "theta": theta}
            test = stats.run_scores(runs, "return", split="test", **where)
            row = {
                "method": label,
                "CQL weight": f"{weight:g}",
                "n": len(test),
                "validation return": _cell(runs, "return", split="validation", **where),
                "test return": stats.aggregate(test).format(),
                "test travel time vs driver alone (%)":
                    stats.aggregate(relative_travel_time(runs, theta, **learner)).format(1),
                f"recommendations with driver probability < {UNSUPPORTED_PROBABILITY:g}": _cell(
                    runs, UNSUPPORTED, 3, split="test", **where),
                "mean max_u Q(x, u)": _cell(runs, "q_max", 1, split="test", **where),
                "mean Q(x, executed)": _cell(runs, "q_executed", 1, split="test", **where),
            }  # fmt: skip
            candidates.append(row)
            if weight == chosen[method]:
                main.append({**row, **(against_best_rule_columns("return", test, best) if best else {})})
    offline = stats.run_scores(runs, "return", split="test", method=OFFLINE, theta=theta,
                               conservative_weight=chosen[OFFLINE])  # fmt: skip
    comparisons = []
    for method in LEARNERS:
        if method == OFFLINE:
            continue
        peer = stats.run_scores(runs, "return", split="test", method=method, theta=theta,
                                conservative_weight=chosen[method])  # fmt: skip
        comparisons.append(
            f"- AdherenceDQN offline - {LEARNERS[method]}: test return IQM difference "
            f"{stats.difference(offline, peer).format()}, P(AdherenceDQN better) "
            f"{stats.probability_of_improvement(offline, peer).format()}"
        )
    driver_value = np.nanmean(stats.select(runs, theta=theta, method=OFFLINE)["driver_value"])
    return [
        f"## theta = {theta:g}",
        "",
        "Each learner at the CQL weight chosen on the validation episodes"
        + (f"; the best rule that needs no learning is {best[0]} ({best[1]:.2f})." if best else "."),
        "",
        stats.markdown_table(pd.DataFrame(main)),
        "",
        *comparisons,
        f"- The driver's own discounted value at the recorded states: {driver_value:.1f} (mean over the datasets); "
        "the Q columns are the learners' mean estimates over the same states (d3rlpy's learn the value of a driver "
        "who executes every action; AdherenceDQN's, of one who follows the recommendation with probability theta).",
        "",
        "Every weight tried (the test returns of the weights not chosen were not used for the choice):",
        "",
        stats.markdown_table(pd.DataFrame(candidates)),
        "",
    ]


def report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str,
           preset_name: str, preset: PeersPreset, thetas: tuple[float, ...], suffix: str) -> str:  # fmt: skip
    """Write the tidy table and the report; return the report."""
    runs = table(results, thetas)
    runs.to_csv(os.path.join(output_dir, f"offline_peers{suffix}_runs.csv"), index=False)
    budget = preset.budget
    lines = [
        f"# Offline AdherenceDQN against d3rlpy's learners on {budget.env_id} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- runs: {len(results)}, {sum(result['cpu_seconds'] for result in results) / 60:.0f} CPU-min in all",
        run_commits_markdown(result.get("commit") for result in results),
        "",
        f"{preset.n_drives} recorded drives of the driver alone per training seed ({preset.n_seeds} seeds, "
        f"{preset.first_seed}+; the same drives for every learner), {preset.gradient_steps} gradient steps each, MLP "
        "128x128, batch 64, the tuned zoo file's learning rate, gamma and target-update interval, one torch thread. "
        f"d3rlpy {_version('d3rlpy')} reads the drives from their Minari {_version('minari')} dataset. Returns on "
        f"{budget.n_test_episodes} test episodes (seeds {budget.test_seed_start}+) averaged within each run; the CQL "
        f"weight chosen on {budget.n_validation_episodes} validation episodes (seeds {budget.validation_seed_start}+);"
        " IQM [95% stratified-bootstrap CI] across training seeds (rliable). "
        f"Per-run rows: [offline_peers{suffix}_runs.csv](offline_peers{suffix}_runs.csv). {timing}",
        "",
    ]
    for theta in thetas:
        lines += theta_section(runs, theta)
    lines += [f"Rules that need no learning on the same test episodes. {RULES_NOTE}", "", rules_table(runs, thetas), ""]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"offline_peers{suffix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)


def timing_text(results: list[dict[str, Any]], missing: list[RunSpec]) -> str:
    """CPU minutes of the cached runs, and of the ones missing at the mean of the cached runs of their kind."""
    done = sum(result["cpu_seconds"] for result in results) / 60
    return f"{len(results)} runs cached ({done:.0f} CPU-min), {len(missing)} missing."


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark (cached as it goes) and write its table and report."""
    parser = argparse.ArgumentParser(description="Offline AdherenceDQN against d3rlpy's learners on recorded drives.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--thetas", type=float, nargs="+", default=None,
                        help="the drivers met (default: the preset's); d3rlpy's runs always meet the preset's all")
    parser.add_argument("--env-id", default=ENV_ID, help="the registered env (its section of the zoo files)")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing, report on the cache")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    preset = dataclasses.replace(preset, budget=dataclasses.replace(preset.budget, env_id=args.env_id))
    thetas = tuple(args.thetas or preset.thetas)
    if unknown := [theta for theta in thetas if not np.isclose(theta, preset.thetas).any()]:
        parser.error(f"--thetas {unknown}: the preset's d3rlpy runs meet {list(preset.thetas)} only.")
    folder = cache_preset(args.preset, args.env_id)
    suffix = ("" if args.preset == "full" else f"_{args.preset}") + ("" if args.env_id == ENV_ID else f"_{args.env_id}")
    to_run = specs(preset, folder, thetas)
    run_and_report(
        args, to_run, to_run, timing_text,
        lambda output, results, run_provenance, timing: report(output, results, run_provenance, timing, args.preset,
                                                               preset, thetas, suffix),
        estimate_only=args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
