"""Dynamic compliance: AdherenceDQN with a learnt theta(x, u) against a constant theta and a regular DQN.

On LaneChange-v0 with three drivers (config key ``compliance``; see the README's "Dynamic compliance"):
``contextual`` (compliance depends on the situation and the recommendation), ``drift`` (theta moves from 0.5 to
0.2 over the first 500 episodes) and, as a check, ``constant`` (the default driver). Methods, with the same budget
(``zoo_configs/tuned/``, 20k steps) and the same fixed test episodes:

- ``baseline``: the driver alone (it ignores every recommendation, so one run serves every driver);
- ``regular_dqn``: SB3's DQN (it learns the value of a recommendation, whatever the compliance);
- ``adherence_dqn``: AdherenceDQN with one constant theta, estimated online;
- ``adherence_dqn_contextual``: ContextualAdherenceDQN (a learnt theta(x, u)); its calibration on the test
  episodes (mean |theta_hat(x, u) - theta(x, u)| on the informative steps, theta(x, u) from the env's
  ``info["compliance_probability"]``) is reported;
- the recommenders that need no learning (constant and scripted advice,
  ``sb3_adherence.envs.lane_change.recommenders``), one run each under each driver, and every trained method
  against the best of them.

The runs (``benchmarks.runner.dynamic_runs``) go through the shared runner (its cache and executors).

    python -m benchmarks.dynamic_compliance --output                       # the whole benchmark
    python -m benchmarks.dynamic_compliance --drivers contextual --seeds 2 # part of it (cached as it goes)
    python -m benchmarks.dynamic_compliance --executor ray --address auto  # as Ray tasks on a cluster

Every call reports on all the runs of the preset found in the cache. Outputs (``<prefix>`` is
``dynamic_compliance`` for the full preset, ``dynamic_compliance_<preset>`` otherwise): ``<prefix>.md`` (a table
per driver and the comparisons) and ``<prefix>_runs.csv`` (tidy per-run rows with a ``driver`` column).

The drifting driver's clock is its history (episodes since the env was made): the test episodes run in the
training env, so they meet the driver where training left it (at the end of its drift); the learning-curve
episodes run in a separate env and meet it at the start of its drift. A rule has no training, so its test
episodes meet the drifting driver at the start of its drift too (theta 0.5, not the trained methods' lower theta).
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, count, run_and_report
from benchmarks.runner.dynamic_runs import (
    CONSTANT,
    CONTEXTUAL,
    DRIVERS,
    PRESETS,
    REGULAR,
    TRAINED_METHODS,
    dynamic_specs,
)
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, against_best_rule, best_rule, rule_scores
from benchmarks.runner.specs import ENV_ID, METHODS, PAPER_THETA, RULE_METHODS
from benchmarks.runner.tables import tidy_table


def driver_of(result: dict[str, Any]) -> str:
    """The driver a result was run with (from its env config)."""
    env_config = tuple(result["spec"].get("env_config", {}).items())
    return next(driver for driver, config in DRIVERS.items() if config == env_config)


def runs_table(results: list[dict[str, Any]]) -> Any:
    """The tidy per-run table with a ``driver`` column; the baseline run is filed under every driver."""
    import pandas as pd

    baselines = [r for r in results if r["spec"]["method"] == "baseline"]
    frames = []
    for driver in DRIVERS:
        trained = [r for r in results if r["spec"]["method"] != "baseline" and driver_of(r) == driver]
        if trained:
            frames.append(tidy_table(baselines + trained).assign(driver=driver))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def driver_section(runs: Any, driver: str) -> list[str]:
    """Markdown: the table of one driver (method x IQM return, travel time, n) and the comparisons."""
    import pandas as pd

    final = stats.select(runs, split="test", driver=driver)
    rows = []
    for method in ("baseline", *TRAINED_METHODS, *rule_scores(final, PAPER_THETA)):
        group = final[final["method"] == method]
        if group.empty:
            continue
        travel = group["travel_time"].to_numpy()
        rows.append({"method": METHODS[method].label, "n": len(group),
                     "IQM return [95% CI]": stats.aggregate(group["return"].to_numpy()).format(),
                     "travel time (s)": stats.aggregate(travel).format() if group["travel_time"].notna().any()
                     else "n/a"})  # fmt: skip
    lines = [f"## Driver `{driver}`", "", stats.markdown_table(pd.DataFrame(rows)), ""]
    contextual = stats.run_scores(final, "return", method=CONTEXTUAL)
    for other in (CONSTANT, REGULAR):
        scores = stats.run_scores(final, "return", method=other)
        if len(contextual) >= 2 and len(scores) >= 2:
            lines.append(
                f"- {METHODS[CONTEXTUAL].label} - {METHODS[other].label}: IQM return difference "
                f"{stats.difference(contextual, scores).format()}, P(contextual > other) "
                f"{stats.probability_of_improvement(contextual, scores).format()} "
                f"(n = {stats.n_runs(contextual)} and {stats.n_runs(scores)} seeds)"
            )
    if best := best_rule(final, PAPER_THETA):
        lines += [f"- {against_best_rule(METHODS[method].label, scores, best)}" for method in TRAINED_METHODS
                  if len(scores := stats.run_scores(final, "return", method=method))]  # fmt: skip
        if driver == "drift":
            lines.append("- The rules' test episodes meet the drifting driver at the start of its drift (theta 0.5), "
                         "the trained methods' after training (lower theta): not the same driver.")  # fmt: skip
    errors = stats.run_scores(final, "compliance_calibration_error", method=CONTEXTUAL)
    if stats.n_runs(errors):
        lines.append(
            f"- Calibration of the contextual theta_hat(x, u) on the test episodes' informative steps: mean "
            f"|theta_hat - theta| {stats.aggregate(errors).format(3)} (IQM across {stats.n_runs(errors)} seeds)"
        )
    return [*lines, ""]


def write_report(
    output_dir: str, preset_name: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str
) -> str:
    """The tidy CSV and the markdown of the benchmark; return the markdown."""
    budget = PRESETS[preset_name].budget
    prefix = "dynamic_compliance" if preset_name == "full" else f"dynamic_compliance_{preset_name}"
    runs = runs_table(results)
    runs.to_csv(os.path.join(output_dir, f"{prefix}_runs.csv"), index=False)
    lines = [
        f"# Dynamic compliance on {ENV_ID} (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        run_commits_markdown(result["commit"] for result in results),
        "",
        f"Drivers: config key `compliance` of {ENV_ID} (theta {PAPER_THETA}). Tuned hyperparameters "
        f"(`zoo_configs/{budget.zoo_set}/`), {budget.n_timesteps} training steps; final models on "
        f"{budget.n_test_episodes} test episodes (seeds {budget.test_seed_start}+), averaged within each run; IQM "
        "and 95% stratified-bootstrap CIs across training seeds (rliable); the baseline is one run of the driver "
        "alone (no training seed, no CI). The test episodes run in the training env: they meet the drifting driver "
        f"where training left it. Per-run table: [{prefix}_runs.csv]({prefix}_runs.csv).",
        "",
        RULES_NOTE,
        "",
    ]
    for driver in DRIVERS:
        if len(runs) and driver in set(runs["driver"]):
            lines += driver_section(runs, driver)
    lines += ["## Time", "", timing, ""]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"{prefix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def main(argv: list[str] | None = None) -> None:
    """Run (part of) the benchmark from the command line and report on every cached run of the preset."""
    parser = argparse.ArgumentParser(description="Dynamic compliance: contextual vs constant AdherenceDQN.")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--drivers", nargs="+", choices=list(DRIVERS), default=None, help="run only these drivers")
    parser.add_argument("--methods", nargs="+", choices=("baseline", *TRAINED_METHODS, *RULE_METHODS), default=None,
                        help="run only these methods")  # fmt: skip
    parser.add_argument("--seeds", type=count, default=None, help="run only the preset's first N training seeds")
    parser.add_argument("--estimate-cores", type=count, default=2, help="cores of the time estimate (default 2)")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    to_run = dynamic_specs(args.preset, args.drivers, args.seeds, args.methods)
    run_and_report(
        args, to_run, dynamic_specs(args.preset),
        lambda results, missing: estimate_text(results, dynamic_specs("full"), missing, args.estimate_cores,
                                               "full benchmark"),
        lambda output_dir, results, run_provenance, timing: write_report(
            output_dir, args.preset, results, run_provenance, timing
        ),
    )  # fmt: skip


if __name__ == "__main__":
    main()
