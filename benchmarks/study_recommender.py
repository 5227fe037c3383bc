"""A recommender learnt from a scripted study participant's logs against the generic one, both against that person.

A scripted participant (the browser test's "situation-dependent compliance" one: follows advice with probability
0.9 below 30 km/h and 0.2 above, otherwise drives as the paper's driver) plays a study in-process through the
server's own session code (:func:`sb3_adherence.study.scripted.play_session`), so its logs are in the real format:
a block without advice and blocks with the advice of two rules. ``fit_compliance`` fits its own policy, a constant
theta and a contextual theta(x, u); the fitted human (:func:`~sb3_adherence.study.fit.fitted_human_env`, with the
model the likelihood-ratio test prefers) is the person every recommender meets.

- **learnt from the logs**: AdherenceDQN (the tuned zoo file) trained online against the fitted person;
- **generic**: AdherenceDQN (the same file, the same budget) trained against the project's default simulated driver
  (the zoo file's env, theta 0.5, the paper's baseline driver).

Both are evaluated against the fitted person on fresh test episodes (seeds 14_000_000+, used by no other result),
next to the rules that need no learning and the fitted person alone on the same episodes. Nothing is chosen from
episode returns: the hyperparameters are the zoo file's, the fitted human's model is chosen by the likelihood
ratio; the validation episodes (learning curves) are reported only. Resumable: the runner's run cache, keyed by
the fit.

    python -m benchmarks.study_recommender --workers 1 --output        # the committed report
    python -m benchmarks.study_recommender --preset tiny --results-dir /tmp/study   # every stage, for the tests
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, run_and_report
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown
from benchmarks.runner.rule_comparison import RULES_NOTE, against_best_rule_columns, best_rule, rules_table
from benchmarks.runner.specs import RULE_METHODS, TINY_OVERRIDES, Budget, RunSpec
from benchmarks.runner.study_runs import FROM_LOGS, GENERIC, PERSON_ALONE, STUDY_METHODS, study_specs
from benchmarks.runner.tables import tidy_table

#: The scripted participant: its compliance at a speed [km/h] (the browser test's second participant).
SLOW_KMH, THETA_SLOW, THETA_FAST = 30.0, 0.9, 0.2
PARTICIPANT_SEED = 0


@dataclass(frozen=True)
class StudyPreset:
    """The benchmark's study and runs.

    :param episodes: episodes per block (alone, and each advice block)
    :param budget: what each run does
    :param n_seeds: training seeds per learner
    :param n_resamples: bootstrap resamples of the fit's CI
    """

    episodes: tuple[int, int, int]
    budget: Budget
    n_seeds: int
    n_resamples: int


PRESETS = {
    "full": StudyPreset((30, 15, 15), Budget("tuned", 20_000, 100, 30, curve_timesteps=(5_000, 10_000, 20_000),
                                             test_seed_start=14_000_000), 5, 199),  # fmt: skip
    "tiny": StudyPreset((3, 2, 2), Budget("tuned", 200, 2, 1, curve_timesteps=(200,), overrides=TINY_OVERRIDES,
                                          test_seed_start=14_000_000), 2, 20),  # fmt: skip
}


def study_text(preset: StudyPreset) -> str:
    """The study file the participant plays (self-paced, a fixed block order: the logs repeat exactly)."""
    alone, left, merge = preset.episodes
    return f"""
study: study-recommender
randomize_block_order: false
pace: {{decision_seconds: 6.0, advance_on_key: true}}
blocks:
  - {{name: alone, advice: none, episodes: {alone}, first_seed: 100}}
  - {{name: left, advice: {{rule: constant_left}}, episodes: {left}, first_seed: 200}}
  - {{name: merge, advice: {{rule: leave_merge_lane_early}}, episodes: {merge}, first_seed: 300}}
"""


def play_and_fit(preset: StudyPreset) -> tuple[Any, Any, Any]:
    """The participant's study played in-process, its logs read back and fitted: (spec, decisions, fit)."""
    import yaml

    from sb3_adherence.study.fit import fit_compliance
    from sb3_adherence.study.logs import check_log_dir, read_logs
    from sb3_adherence.study.scripted import ScriptedParticipant, play_session
    from sb3_adherence.study.spec import StudySpec

    spec = StudySpec.from_dict(yaml.safe_load(study_text(preset)), Path.cwd(), where="the benchmark's study")
    participant = ScriptedParticipant(
        "PCTX", lambda speed, recommendation: THETA_SLOW if speed < SLOW_KMH else THETA_FAST, PARTICIPANT_SEED
    )
    with tempfile.TemporaryDirectory(prefix="study_recommender_") as folder:
        log_dir = check_log_dir(folder)
        play_session(spec, log_dir, participant)
        decisions, episodes = read_logs(log_dir)
    if (episodes["status"] != "complete").any():
        raise RuntimeError("The in-process study left an episode incomplete: the session did not run to its end.")
    return spec, decisions, fit_compliance(decisions, n_resamples=preset.n_resamples)


def cell(runs: Any, metric: str, digits: int = 2, **where: Any) -> str:
    """IQM [95% CI] across the matching runs of ``metric``."""
    scores = stats.run_scores(runs, metric, **where)
    return stats.aggregate(scores).format(digits) if np.isfinite(scores).any() else "n/a"


def report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], timing: str,
           preset_name: str, preset: StudyPreset, fit: Any, decisions: Any, suffix: str) -> str:  # fmt: skip
    """Write the per-run csv and the report; return the report."""
    import pandas as pd

    runs = tidy_table(results)
    runs.to_csv(os.path.join(output_dir, f"study_recommender{suffix}_runs.csv"), index=False)
    theta = float(runs["theta"].iloc[0])
    budget, best = preset.budget, best_rule(runs, theta)
    rows = []
    for method in (FROM_LOGS, GENERIC, PERSON_ALONE):
        test = stats.run_scores(runs, "return", method=method, split="test")
        last = budget.curve(budget.n_timesteps)[-1] if method != PERSON_ALONE else 0
        rows.append({
            "method": STUDY_METHODS[method].label,
            "n": len(test),
            "validation return (end of training)": cell(runs, "return", method=method, split="validation",
                                                        timesteps=last),
            "test return": stats.aggregate(test).format(),
            "test travel time [s]": cell(runs, "travel_time", method=method, split="test"),
            "test crashed": cell(runs, "crashed", 3, method=method, split="test"),
            "theta_hat at the end": cell(runs, "theta_hat", 3, method=method, split="test"),
            **(against_best_rule_columns("test return", test, best) if best else {}),
        })  # fmt: skip
    from_logs = stats.run_scores(runs, "return", method=FROM_LOGS, split="test")
    generic = stats.run_scores(runs, "return", method=GENERIC, split="test")
    difference = stats.difference(from_logs, generic)
    improvement = stats.probability_of_improvement(from_logs, generic)
    curve_rows = []
    for method in (FROM_LOGS, GENERIC):
        steps, curves = stats.run_curves(stats.select(runs, method=method, split="validation"), "return")
        for index, step in enumerate(steps):
            curve_rows.append({"method": STUDY_METHODS[method].label, "steps": int(step),
                               "validation return": stats.aggregate(curves[:, index]).format()})  # fmt: skip
    advice = decisions[decisions["recommendation"].notna()]
    slow = advice["ego_speed_kmh"] < SLOW_KMH
    lines = [
        f"# A recommender learnt from a study participant's logs against the generic one (preset `{preset_name}`)",
        "",
        provenance_markdown(run_provenance).rstrip(),
        f"- runs: {len(results)}, {sum(result['cpu_seconds'] for result in results) / 60:.1f} CPU-min in all",
        run_commits_markdown(result.get("commit") for result in results),
        "",
        "## The participant and its fit",
        "",
        f"A scripted participant follows advice with probability {THETA_SLOW:g} below {SLOW_KMH:g} km/h and "
        f"{THETA_FAST:g} above (otherwise the paper's driver), played in-process through the study server's session "
        f"code (logs in the real format): {preset.episodes[0]} episodes without advice, {preset.episodes[1]} with "
        f"constant_left's advice, {preset.episodes[2]} with leave_merge_lane_early's ({len(decisions)} decisions, "
        f"{len(advice)} with advice, {int(slow.sum())} of them below {SLOW_KMH:g} km/h).",
        "",
        f"- fit: {fit.summary()}",
        f"- the fitted person every recommender meets: `fitted_human_env(fit, contextual="
        f"{fit.prefers_contextual})` (the {'contextual' if fit.prefers_contextual else 'constant'} model, as the "
        "likelihood-ratio test prefers); its own choice a draw from the fitted p(b | x).",
        "",
        "## Learnt from the logs against the generic recommender",
        "",
        f"Both AdherenceDQN with the tuned zoo file ({budget.n_timesteps} steps, {preset.n_seeds} training seeds "
        "each, theta estimated online), the learnt one trained against the fitted person, the generic one against "
        "the default simulated driver (theta 0.5, the paper's baseline driver). Why online against the fit rather "
        "than `learn_offline` on the drives without advice: the fit is the person's model, from which training "
        "draws as many drives as the budget wants; the drives alone are a few dozen episodes without a single "
        "followed recommendation. Returns against the fitted person on "
        f"{budget.n_test_episodes} test episodes (seeds {budget.test_seed_start}+) averaged within each run; IQM "
        "[95% stratified-bootstrap CI] across training seeds (rliable). Per-run rows: "
        f"[study_recommender{suffix}_runs.csv](study_recommender{suffix}_runs.csv). {timing}",
        "",
        stats.markdown_table(pd.DataFrame(rows)),
        "",
        f"- learnt from the logs - generic: test return IQM difference {difference.format()} (n = {difference.n} "
        f"training seeds each; CI {'excludes' if difference.excludes(0.0) else 'includes'} 0); "
        f"P(learnt from the logs better) {improvement.format()}",
        "",
        f"Learning curves against the fitted person ({budget.n_validation_episodes} validation episodes, seeds "
        f"{budget.validation_seed_start}+; reported, nothing chosen from them):",
        "",
        stats.markdown_table(pd.DataFrame(curve_rows)),
        "",
        f"Rules that need no learning against the fitted person, on the same test episodes. {RULES_NOTE}",
        "",
        rules_table(runs, [theta]),
        "",
    ]
    markdown = "\n".join(lines)
    with open(os.path.join(output_dir, f"study_recommender{suffix}.md"), "w") as file:
        file.write(markdown)
    return markdown


def timing_text(results: list[dict[str, Any]], missing: list[RunSpec]) -> str:
    """CPU minutes of the cached runs, and how many are missing."""
    done = sum(result["cpu_seconds"] for result in results) / 60
    return f"{len(results)} runs cached ({done:.1f} CPU-min), {len(missing)} missing."


def main(argv: list[str] | None = None) -> None:
    """Play and fit the study, run the benchmark (cached as it goes) and write its table and report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="full")
    parser.add_argument("--estimate-only", action="store_true", help="run nothing, report on the cache")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    spec, decisions, fit = play_and_fit(preset)
    print(f"fit: {fit.summary()}")
    to_run = study_specs(f"study_recommender_{args.preset}", preset.budget, fit, spec.env, range(preset.n_seeds),
                         RULE_METHODS)  # fmt: skip
    suffix = "" if args.preset == "full" else f"_{args.preset}"
    run_and_report(
        args, to_run, to_run, timing_text,
        lambda output, results, run_provenance, timing: report(output, results, run_provenance, timing, args.preset,
                                                               preset, fit, decisions, suffix),
        estimate_only=args.estimate_only,
    )  # fmt: skip


if __name__ == "__main__":
    main()
