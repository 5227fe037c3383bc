"""The structural edge's tidy tables, report sections and figure."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cache import PROVENANCE_KEYS
from benchmarks.runner.plots import plot_iqm_curve, pyplot
from benchmarks.runner.rule_comparison import RULES_NOTE, best_rule, best_rule_text, minus_rule, rules_table
from benchmarks.runner.specs import PAPER_THETA, RULE_METHODS
from benchmarks.runner.tables import tidy_rows
from benchmarks.structural_edge.presets import EdgePreset
from benchmarks.structural_edge.stages import METRICS, UNSUPPORTED, UNSUPPORTED_PROBABILITY, VALUE_COLUMNS

LABELS = {
    "baseline": "Baseline (driver alone)",
    "regular_dqn": "Regular DQN",
    "adherence_dqn": "AdherenceDQN",
    "regular_dqn_transfer": "Regular DQN, pretrained at 0.5",
    "adherence_dqn_transfer": "AdherenceDQN, pretrained at 0.5",
    "adherence_dqn_offline": "AdherenceDQN, offline",
    "adherence_dqn_offline_finetuned": "AdherenceDQN, offline then online",
}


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


def tables(results: list[dict[str, Any]], preset: EdgePreset) -> tuple[Any, Any]:
    """(transfer table, offline table): the tidy per-run tables of the two benchmarks."""
    import pandas as pd

    rows = [row for result in results for row in result_rows(result, (*preset.new_thetas, PAPER_THETA))]
    frame = pd.DataFrame(rows)
    transfer_methods = ("baseline", "regular_dqn", "adherence_dqn", "regular_dqn_transfer", "adherence_dqn_transfer",
                        *RULE_METHODS)  # fmt: skip
    transfer = frame[frame["method"].isin(transfer_methods)].drop(columns=["conservative_weight", "gradient_steps"],
                                                                   errors="ignore")  # fmt: skip
    offline = frame[
        frame["method"].isin(("adherence_dqn_offline", "adherence_dqn_offline_finetuned"))
        | (frame["method"].isin(("baseline", "adherence_dqn", *RULE_METHODS)) & np.isclose(frame["theta"], PAPER_THETA))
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
        ]
        if best := best_rule(runs, theta):
            scratch = {m: stats.run_scores(runs, "return", method=m, theta=theta, split="test") for m in scores}
            lines += [
                f"- {LABELS[method]} - best rule that needs no learning {best_rule_text(best)}, return IQM difference: "
                f"zero-shot {minus_rule(scores[method][0], best[1]).format()}, fine-tuned "
                f"{minus_rule(scores[method][1], best[1]).format()}, from scratch "
                f"{minus_rule(scratch[method], best[1]).format()}"
                for method in ("adherence_dqn", "regular_dqn")
            ]
        lines.append("")
    lines += [f"Rules that need no learning on the new drivers. {RULES_NOTE}", "",
              rules_table(runs, preset.new_thetas), ""]  # fmt: skip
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
    best = best_rule(runs, PAPER_THETA)
    if best:
        rows.append(row(f"best rule that needs no learning: {best[0]} (one run)", method=best[0]))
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
        offline_scores = stats.run_scores(runs, "return", method="adherence_dqn_offline", split="test",
                                          conservative_weight=weight, gradient_steps=last)  # fmt: skip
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
            *([f"- against the best rule that needs no learning {best_rule_text(best)}, return IQM difference: "
               f"after fine-tuning {minus_rule(finetuned, best[1]).format()}, offline alone (CQL weight {weight:g}) "
               f"{minus_rule(offline_scores, best[1]).format()}, from scratch {minus_rule(scratch, best[1]).format()}"]
              if best else []),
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
