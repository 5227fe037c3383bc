"""The pieces of a theta x budget map of AdherenceDQN against a regular DQN, shared by the maps' benchmarks.

``benchmarks.adherence_map`` (on LaneChange-v0) and ``benchmarks.scenario_map`` (per scenario: an env id and a zoo
set) build their runs, tables and figures from these: a :class:`MapPreset` says which runs; the tables read the
tidy per-run table (:func:`~benchmarks.runner.tables.tidy_table`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cache import inputs_fingerprint
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.plots import plot_iqm_curve, pyplot
from benchmarks.runner.rule_comparison import (
    RULES_NOTE,
    against_best_rule_columns,
    best_rule,
    best_rule_text,
    excludes_zero,
    minus_rule,
    rule_scores,
    rules_table,
)
from benchmarks.runner.specs import (
    METHODS,
    PAPER_THETA,
    RULE_METHODS,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)

#: The compared pair: the difference and P(improvement) are A against B.
METHOD_A, METHOD_B = "adherence_dqn", "regular_dqn"
PAPER_HP_METHODS = ("regular_dqn_paper_hp", "adherence_dqn_paper_hp")
PRIOR_METHOD = "adherence_dqn_initial_theta_0.9"


@dataclass(frozen=True)
class MapPreset:
    """A map: the runs' budget, the thetas and the seeds.

    :param budget: what each run does; its ``curve_timesteps`` are the map's budgets
    :param thetas: true compliance levels
    :param n_seeds: training seeds per method and theta
    :param paper_hp_thetas: thetas at which both DQNs also train with ``zoo_configs/paper/``
    :param prior_thetas: thetas at which AdherenceDQN also starts its estimate at 0.9
    :param first_seed: the training seeds are ``first_seed .. first_seed + n_seeds - 1``
    :param rules: the recommenders that need no learning run at every theta (names of
        :data:`~benchmarks.runner.specs.RULE_METHODS` and :data:`~benchmarks.runner.specs.SITUATION_RULE_METHODS`)
    :param rule_theta: the theta at which a report sets AdherenceDQN against each rule
    """

    budget: Budget
    thetas: tuple[float, ...]
    n_seeds: int
    paper_hp_thetas: tuple[float, ...]
    prior_thetas: tuple[float, ...]
    first_seed: int = 0
    rules: tuple[str, ...] = RULE_METHODS
    rule_theta: float = PAPER_THETA


def preset_specs(
    preset_name: str,
    preset: MapPreset,
    thetas: tuple[float, ...] | None = None,
    n_seeds: int | None = None,
    methods: Any = None,
) -> list[RunSpec]:
    """The runs of a map preset (cache folder ``preset_name``), or of the part of it given by the other arguments."""
    thetas = preset.thetas if thetas is None else thetas
    seeds = range(preset.first_seed, preset.first_seed + (preset.n_seeds if n_seeds is None else n_seeds))
    specs = driver_alone_specs(preset_name, preset.budget)
    for method in (METHOD_B, METHOD_A):
        specs += make_specs(preset_name, preset.budget, method, thetas, seeds)
    for method in PAPER_HP_METHODS:
        specs += make_specs(
            preset_name, preset.budget, method, [t for t in thetas if t in preset.paper_hp_thetas], seeds
        )
    specs += make_specs(
        preset_name, preset.budget, PRIOR_METHOD, [t for t in thetas if t in preset.prior_thetas], seeds
    )
    specs += rule_specs(preset_name, preset.budget, thetas, rules=preset.rules)
    return [spec for spec in specs if methods is None or spec.method in methods]


# ---------------------------------------------------------------------------------------------------- reports


def difference_cells(runs: Any, thetas: tuple[float, ...], budgets: tuple[int, ...]) -> list[dict[str, Any]]:
    """IQM return difference (A - B) and P(A > B) per theta and budget (validation), and at the end (test)."""
    cells = []
    for theta in thetas:
        for split, timesteps in [*(("validation", b) for b in budgets), ("test", budgets[-1])]:
            where = {"theta": theta, "split": split, "timesteps": timesteps}
            scores_a = stats.run_scores(runs, "return", method=METHOD_A, **where)
            scores_b = stats.run_scores(runs, "return", method=METHOD_B, **where)
            cell = {"theta": theta, "split": split, "timesteps": timesteps, "n_a": len(scores_a), "n_b": len(scores_b)}
            if len(scores_a) >= 2 and len(scores_b) >= 2:
                cell["difference"] = stats.difference(scores_a, scores_b)
                cell["improvement"] = stats.probability_of_improvement(scores_a, scores_b)
            cells.append(cell)
    return cells


def sample_efficiency_cell(runs: Any, theta: float) -> dict[str, Any] | None:
    steps, curves_a = stats.run_curves(runs, "return", method=METHOD_A, theta=theta, split="validation")
    _, curves_b = stats.run_curves(runs, "return", method=METHOD_B, theta=theta, split="validation")
    if len(curves_a) < 2 or len(curves_b) < 2 or len(steps) < 2:
        return None
    return {
        "steps": stats.sample_efficiency(steps, curves_a, curves_b),
        "budget": steps[-1],
        "auc_a": stats.aggregate(stats.area_under_curve(steps, curves_a)),
        "auc_b": stats.aggregate(stats.area_under_curve(steps, curves_b)),
    }


def ratio_to_budget(estimate: stats.Estimate, budget: float) -> stats.Estimate:
    return stats.Estimate(estimate.point / budget, estimate.low / budget, estimate.high / budget, estimate.n)


def rules_section(runs: Any, thetas: tuple[float, ...], final_budget: int) -> list[str]:
    """Both DQNs against the best rule that needs no learning at each theta (test episodes), and every rule.

    Also on the validation episodes at the final budget, against the same rule's validation return.
    """
    import pandas as pd

    rows = []
    for theta in thetas:
        if best := best_rule(runs, theta):
            validation = rule_scores(runs, theta, split="validation")[best[0]]
            row = {"theta": f"{theta:g}", "best rule": best[0], "its return": f"{best[1]:.2f}",
                   "its validation return": f"{validation:.2f}"}  # fmt: skip
            for method, label in ((METHOD_A, "AdherenceDQN"), (METHOD_B, "Regular DQN")):
                scores = stats.run_scores(runs, "return", method=method, theta=theta, split="test")
                if len(scores):
                    row |= against_best_rule_columns(label, scores, best)
                final = stats.run_scores(runs, "return", method=method, theta=theta, split="validation",
                                         timesteps=final_budget)  # fmt: skip
                if len(final):
                    row[f"{label} - best rule, validation"] = minus_rule(final, validation).format()
            rows.append(row)
    return [
        "## Against the best recommender that needs no learning (test episodes)",
        "",
        RULES_NOTE,
        f"The validation columns compare the final models ({final_budget} steps) with the same rule on the "
        "validation episodes.",
        "",
        stats.markdown_table(pd.DataFrame(rows)) if rows else "No rule run yet.",
        "",
        "Every rule's test return:",
        "",
        rules_table(runs, thetas),
    ]


def episodes_share_section(
    results: list[dict[str, Any]], specs: list[RunSpec], thetas: tuple[float, ...], runs: Any
) -> list[str]:
    """Both DQNs minus the best rule, and AdherenceDQN - Regular DQN, at each theta (test episodes), with two CIs.

    The CI across training seeds, and next to it the one that resamples the test episodes too
    (:func:`~benchmarks.runner.stats.difference_over_episodes`).

    :param results: the cached results, of which those of ``specs`` are read (their per-episode returns)
    """
    import pandas as pd

    own = {inputs_fingerprint(spec) for spec in specs}
    test = {(r["spec"]["method"], r["spec"]["theta"], r["spec"]["seed"]): [e["return"] for e in r["test"]]
            for r in results if r["inputs"] in own}  # fmt: skip
    rows = []
    for theta in thetas:
        if (best := best_rule(runs, theta)) is None:
            continue
        episodes = {best[0]: np.array([test[(best[0], theta, 0)]])}
        for method in (METHOD_A, METHOD_B):
            seeds = sorted(seed for (name, at, seed) in test if name == method and at == theta)
            if len(seeds) >= 2:
                episodes[method] = np.array([test[(method, theta, seed)] for seed in seeds])
        pairs = [(method, best[0]) for method in (METHOD_A, METHOD_B) if method in episodes]
        for a, b in pairs + ([(METHOD_A, METHOD_B)] if len(pairs) == 2 else []):
            against_rule = b == best[0]
            means_a, means_b = episodes[a].mean(axis=1), episodes[b].mean(axis=1)
            # The CIs across seeds of the map's other tables: a rule's score is a constant of the bootstrap.
            across_seeds = minus_rule(means_a, means_b[0]) if against_rule else stats.difference(means_a, means_b)
            both = stats.difference_over_episodes(episodes[a], episodes[b])
            name_b = b if against_rule else METHODS[b].label
            row = {"theta": f"{theta:g}", "difference": f"{METHODS[a].label} - {name_b}", "n": both.n}
            for label, estimate in (("across seeds", across_seeds), ("across seeds and episodes", both)):
                row |= {f"IQM difference [CI {label}]": estimate.format(),
                        f"excludes 0 ({label})": excludes_zero(estimate)}  # fmt: skip
            rows.append(row)
    return [
        "## The test episodes' share of the uncertainty: the learners against the best rule and each other, two CIs",
        "",
        "Every run and the rule are scored on the same test episodes, so the episodes drawn move all the runs' "
        "scores together, which a CI across training seeds does not see. The second CI resamples the test "
        "episodes (the same for every run and the rule) as well as each method's seeds: the two-way bootstrap of "
        "a crossed design, conservative if anything. A difference that only the first CI separates from 0 may not "
        "hold on other episodes.",
        "",
        stats.markdown_table(pd.DataFrame(rows)) if rows else "No trained run next to a rule yet.",
    ]


def plot_heatmap(path: str, cells: list[dict[str, Any]], thetas: tuple[float, ...], budgets: tuple[int, ...]) -> None:
    """IQM return difference per theta (rows) and budget (columns); ``*``: the 95% CI excludes 0."""
    plt = pyplot()

    columns = [*(f"{b / 1000:g}k" for b in budgets), f"{budgets[-1] / 1000:g}k\n(test)"]
    values = np.full((len(thetas), len(columns)), np.nan)
    for cell in cells:
        if "difference" in cell:
            row = thetas.index(cell["theta"])
            column = len(budgets) if cell["split"] == "test" else budgets.index(cell["timesteps"])
            values[row, column] = cell["difference"].point
    limit = np.nanmax(np.abs(values)) if np.isfinite(values).any() else 1.0
    figure, axis = plt.subplots(figsize=(1.4 * len(columns) + 2.5, 0.75 * len(thetas) + 2))
    image = axis.imshow(values, cmap="RdBu", vmin=-limit, vmax=limit, aspect="auto")
    for cell in cells:
        if "difference" not in cell:
            continue
        row = thetas.index(cell["theta"])
        column = len(budgets) if cell["split"] == "test" else budgets.index(cell["timesteps"])
        marked = cell["difference"].excludes(0.0)
        value = cell["difference"].point
        color = "white" if abs(value) > 0.6 * limit else "black"  # readable on the dark ends of the colour map
        weight = "bold" if marked else "normal"
        seeds = min(cell["n_a"], cell["n_b"])  # a CI from 2 seeds means little: the reader sees how many
        axis.text(column, row, f"{value:+.1f}{'*' if marked else ''}\nn={seeds}", ha="center", va="center",
                  fontsize=9, fontweight=weight, color=color)  # fmt: skip
    axis.set_xticks(range(len(columns)), columns)
    axis.set_yticks(range(len(thetas)), [f"{theta:g}" for theta in thetas])
    axis.set(xlabel="training steps (validation episodes; last column: test episodes)", ylabel="true theta")
    axis.set_title(
        "IQM return, AdherenceDQN - Regular DQN, n seeds per method\n"
        "(* and bold: 95% CI across seeds excludes 0; blank: < 2 seeds)"
    )
    figure.colorbar(image, ax=axis, label="IQM return difference")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_sample_efficiency(path: str, efficiency: dict[float, dict[str, Any]]) -> None:
    """Steps AdherenceDQN needs to reach Regular DQN's final IQM, as a fraction of the budget, per theta."""
    plt = pyplot()

    figure, axis = plt.subplots(figsize=(6.5, 4))
    thetas = sorted(efficiency)
    ratios = [ratio_to_budget(efficiency[theta]["steps"], efficiency[theta]["budget"]) for theta in thetas]
    # Never reached within the budget (inf) is drawn at the top of the axis.
    cap = 1.5
    points = np.minimum([r.point for r in ratios], cap)
    errors = np.abs(np.minimum([[r.low for r in ratios], [r.high for r in ratios]], cap) - points)
    axis.errorbar(thetas, points, yerr=errors, marker="o", capsize=3)
    axis.axhline(1.0, color="gray", linestyle="--", label="Regular DQN's budget")
    axis.axhline(0.5, color="gray", linestyle=":", label="half of it")
    title = "Steps AdherenceDQN needs to reach Regular DQN's final IQM\n(95% CI across seeds; top: not reached)"
    axis.set(xlabel="true theta", ylabel="steps needed / budget", ylim=(0, cap + 0.05), xticks=thetas, title=title)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_profiles(path: str, runs: Any, thetas: tuple[float, ...], n_thresholds: int = 50) -> None:
    """Performance profiles on the test episodes: the fraction of runs whose return exceeds each threshold."""
    plt = pyplot()

    methods = ("baseline", METHOD_B, METHOD_A)
    final = stats.select(runs, split="test")
    final = final[final["method"].isin(methods)]  # the thresholds span the plotted methods' returns only
    figure, axes = plt.subplots(1, len(thetas), figsize=(4 * len(thetas), 3.6), squeeze=False, sharey=True)
    thresholds = np.linspace(final["return"].min(), final["return"].max(), n_thresholds)
    for axis, theta in zip(axes[0], thetas, strict=True):
        scores = {m: stats.run_scores(final, "return", method=m, theta=theta) for m in methods}
        profiles, intervals = stats.performance_profile({m: v for m, v in scores.items() if len(v)}, thresholds)
        for method, profile in profiles.items():
            (line,) = axis.plot(thresholds, profile, label=f"{METHODS[method].label} (n={len(scores[method])})")
            axis.fill_between(thresholds, *intervals[method], alpha=0.2, color=line.get_color())
        axis.set(title=f"theta = {theta:g}", xlabel="test return threshold")
        axis.legend(fontsize=7)
    axes[0][0].set_ylabel("fraction of runs above")
    figure.suptitle("Performance profiles at the final budget (band: 95% CI across seeds)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_learning_curves(path: str, runs: Any, thetas: tuple[float, ...]) -> None:
    """Per theta: IQM validation-return curves of the trained methods and the best rule; theta_hat from its prior."""
    plt = pyplot()
    # At least 7 inches wide: the title fits over a single theta
    figure, axes = plt.subplots(2, len(thetas), figsize=(max(4.2 * len(thetas), 7.0), 7), squeeze=False, sharex=True)
    trained = [m for m in (METHOD_B, METHOD_A, *PAPER_HP_METHODS, PRIOR_METHOD) if m in set(runs["method"])]
    for column, theta in enumerate(thetas):
        returns_axis, theta_axis = axes[0][column], axes[1][column]
        for method in trained:
            plot_iqm_curve(returns_axis, runs, METHODS[method].label, method=method, theta=theta)
            if METHODS[method].algo == "adherence_dqn":
                plot_iqm_curve(theta_axis, runs, METHODS[method].label, "theta_hat", method=method, theta=theta)
        if best := best_rule(runs, theta, split="validation"):
            returns_axis.axhline(best[1], color="black", linestyle=":", label=f"best rule: {best_rule_text(best)}")
        returns_axis.set(title=f"theta = {theta:g}", ylabel="validation return (IQM)")
        returns_axis.legend(fontsize=6)
        theta_axis.axhline(theta, color="gray", linestyle="--", label="true theta")
        theta_axis.set(xlabel="training steps", ylabel="theta_hat (IQM)", ylim=(0, 1))
        theta_axis.legend(fontsize=6)
    figure.suptitle("Learning curves and the compliance estimate (band: 95% CI across seeds)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def runs_present_table(runs: Any) -> str:
    """Markdown: the training seeds present per method and theta (test split)."""
    return stats.markdown_table(
        runs[runs["split"] == "test"].pivot_table(index="method", columns="theta", values="seed", aggfunc="nunique")
        .fillna(0).astype(int).reset_index()
    )  # fmt: skip


def difference_table(cells: list[dict[str, Any]]) -> str:
    """Markdown: the cells of :func:`difference_cells` (A - B and P(A > B) per theta, split and steps)."""
    import pandas as pd

    table = [{"theta": f"{cell['theta']:g}", "split": cell["split"], "steps": cell["timesteps"],
              "n (A/B)": f"{cell['n_a']}/{cell['n_b']}", **stats.comparison_columns(cell)}
             for cell in cells]  # fmt: skip
    return stats.markdown_table(pd.DataFrame(table))


def sample_efficiency_table(efficiency: dict[float, dict[str, Any]]) -> str:
    """Markdown: the cells of :func:`sample_efficiency_cell` per theta."""
    import pandas as pd

    if not efficiency:
        return "Not enough runs yet."
    return stats.markdown_table(pd.DataFrame([
        {"theta": f"{theta:g}", "steps needed": e["steps"].format(0),
         "ratio to budget": ratio_to_budget(e["steps"], e["budget"]).format(), "AUC AdherenceDQN": e["auc_a"].format(),
         "AUC Regular DQN": e["auc_b"].format()}
        for theta, e in efficiency.items()
    ]))  # fmt: skip


def method_table(runs: Any) -> str:
    """Markdown: every method at every theta on the test episodes: IQM return, travel time and crash rate [95% CI]."""
    import pandas as pd

    final = stats.select(runs, split="test")
    # The methods in METHODS' order (the driver alone, the learners, then the rules), not alphabetically
    final = final.assign(order=final["method"].map(list(METHODS).index)).sort_values(["order", "theta"])
    rows = []
    for (method, theta), group in final.groupby(["method", "theta"], sort=False):
        rows.append({"method": METHODS[method].label, "theta": f"{theta:g}", "n": len(group),
                     "return": stats.aggregate(group["return"].to_numpy()).format(),
                     "travel time (s)": stats.aggregate(group["travel_time"].to_numpy()).format()
                     if group["travel_time"].notna().any() else "n/a",
                     "crash rate": stats.aggregate(group["crashed"].to_numpy()).format()})  # fmt: skip
    return stats.markdown_table(pd.DataFrame(rows))


def compliance_estimate_table(runs: Any) -> str:
    """Markdown: AdherenceDQN's theta_hat and its error along training (validation points), IQM [95% CI]."""
    import pandas as pd

    estimated = stats.select(runs, split="validation")
    estimated = estimated[estimated["theta_hat"].notna() & estimated["method"].str.startswith("adherence_dqn")]
    rows = []
    for (method, theta, timesteps), group in estimated.groupby(["method", "theta", "timesteps"]):
        rows.append({"method": METHODS[method].label, "theta": f"{theta:g}", "steps": timesteps,
                     "initial theta_hat": f"{group['initial_theta'].iloc[0]:g}",
                     "theta_hat": stats.aggregate(group["theta_hat"].to_numpy()).format(3),
                     "|theta_hat - theta|": stats.aggregate(np.abs(group["theta_hat"] - theta)).format(3)})  # fmt: skip
    return stats.markdown_table(pd.DataFrame(rows)) if rows else "No run yet."


def timing_report(measured: list[dict[str, Any]], whole: list[RunSpec], missing: list[RunSpec], cores: int,
                  what: str = "full map") -> str:  # fmt: skip
    """Measured per-run times and the estimated time of ``whole`` (the full design) and of the missing runs."""
    import pandas as pd

    frame = pd.DataFrame([{"method": r["spec"]["method"], "wall": r["seconds"], "cpu": r["cpu_seconds"],
                           "steps": r["n_timesteps"]} for r in measured])  # fmt: skip
    per_method = frame.groupby("method").agg(
        runs=("wall", "size"), steps=("steps", "max"), median_wall_s=("wall", "median"), median_cpu_s=("cpu", "median")
    )
    per_method = per_method.round(1).reset_index()
    return stats.markdown_table(per_method) + "\n\n" + estimate_text(measured, whole, missing, cores, what)
