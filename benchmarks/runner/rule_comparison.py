"""The recommenders that need no learning in the reports: their rows, the best of them, and a learned method against it.

Every learned result stands next to the best rule that needs no learning (constant or scripted advice,
:data:`~benchmarks.runner.specs.RULE_METHODS`), on the same episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.specs import METHODS, RULE_METHODS, SITUATION_RULE_METHODS

#: What a report says about the rules' rows and the comparisons with the best of them.
RULES_NOTE = (
    "Rules (recommenders that need no learning: constant advice, and the scripted recommenders of the scenario "
    "check) are one deterministic run each at each theta, on the same episodes as the learned methods: they have "
    "no training seed, so their uncertainty is over episodes only and their rows have no CI. The best rule is the "
    "one with the highest mean return on these test episodes (chosen on them, which favours the rules). A learned "
    "method minus the best rule is the IQM of its runs' returns minus that rule's, with a 95% CI across the "
    "method's training seeds (the rule's score a constant of the bootstrap)."
)


def rule_scores(runs: Any, theta: float, metric: str = "return", split: str = "test") -> dict[str, float]:
    """Each rule's ``metric`` (the episode mean of its one run) at ``theta``, for the rules in ``runs``."""
    scores = {rule: stats.run_scores(runs, metric, method=rule, theta=theta, split=split)
              for rule in (*RULE_METHODS, *SITUATION_RULE_METHODS)}  # fmt: skip
    return {rule: float(values[0]) for rule, values in scores.items() if len(values)}


def best_rule(runs: Any, theta: float, split: str = "test") -> tuple[str, float] | None:
    """(method, return) of the rule with the highest mean return on ``split`` at ``theta``; None without rule runs."""
    scores = rule_scores(runs, theta, split=split)
    if not scores:
        return None
    best = max(scores, key=scores.get)
    return best, scores[best]


def minus_rule(scores: np.ndarray, rule_score: float, statistic: str = "iqm") -> stats.Estimate:
    """IQM (or mean) of per-run ``scores`` minus ``rule_score`` (IQM(x - c) = IQM(x) - c), with a CI across the runs."""
    return stats.aggregate(np.asarray(scores, dtype=float) - rule_score, statistic)


def best_rule_text(best: tuple[str, float]) -> str:
    """The best rule and its return, as a report names it."""
    return f"{best[0]} ({best[1]:.2f})"


def against_best_rule(label: str, scores: np.ndarray, best: tuple[str, float]) -> str:
    """A report line: a learned method's return minus the best rule's, and whether its CI includes 0."""
    difference = minus_rule(scores, best[1])
    verdict = {"yes": "; CI excludes 0", "no": "; CI includes 0", "": ""}[excludes_zero(difference)]
    return (
        f"{label} - best rule {best_rule_text(best)}: return IQM difference {difference.format()} "
        f"(n = {difference.n} training seeds{verdict})"
    )


def rules_table(runs: Any, thetas: Any, split: str = "test") -> str:
    """Markdown: each rule's return on ``split`` at each theta (rows), and the best of them."""
    import pandas as pd

    rows = []
    for theta in thetas:
        scores = rule_scores(runs, theta, split=split)
        if scores:
            best = max(scores, key=scores.get)
            rows.append({"theta": f"{theta:g}", **{rule: f"{value:.2f}" for rule, value in scores.items()},
                         "best rule": best})  # fmt: skip
    return stats.markdown_table(pd.DataFrame(rows)) if rows else "No rule run yet."


def rules_metric_table(runs: Any, theta: float, metrics: dict[str, str]) -> str:
    """Markdown: each rule's ``metrics`` (key -> column label) on the test episodes at ``theta`` (one row each)."""
    import pandas as pd

    values = {metric: rule_scores(runs, theta, metric) for metric in metrics}
    rows = [{"rule": METHODS[rule].label, **{label: f"{values[metric][rule]:.2f}" for metric, label in metrics.items()}}
            for rule in values[next(iter(metrics))]]  # fmt: skip
    return stats.markdown_table(pd.DataFrame(rows)) if rows else "No rule run yet."


def against_best_rule_columns(label: str, scores: np.ndarray, best: tuple[str, float]) -> dict[str, str]:
    """Table columns: a learned method's return minus the best rule's, and whether its CI excludes 0."""
    difference = minus_rule(scores, best[1])
    return {f"{label} - best rule": difference.format(), f"{label}: CI excludes 0": excludes_zero(difference)}


def minus_each_rule_table(runs: Any, method: str, theta: float, split: str = "test") -> str:
    """Markdown: ``method``'s per-run returns at ``theta`` minus each rule's, as IQM and as mean, with CIs and n."""
    import pandas as pd

    scores = stats.run_scores(runs, "return", method=method, theta=theta, split=split)
    rows = []
    for rule, rule_return in sorted(rule_scores(runs, theta, split=split).items(), key=lambda item: -item[1]):
        row = {"rule": rule, "its return": f"{rule_return:.2f}"}
        for statistic, name in (("iqm", "IQM"), ("mean", "mean")):
            difference = minus_rule(scores, rule_return, statistic) if len(scores) else None
            row[f"{name} difference"] = difference.format() if difference else "n/a"
            row[f"{name}: CI excludes 0"] = excludes_zero(difference) if difference else ""
        rows.append({**row, "n": stats.n_runs(scores)})
    return stats.markdown_table(pd.DataFrame(rows)) if rows else "No rule run yet."


def excludes_zero(difference: stats.Estimate) -> str:
    """Whether the CI of ``difference`` excludes 0 (``yes``/``no``; empty for a single run, which has no CI)."""
    return "" if difference.n < 2 else ("yes" if difference.excludes(0.0) else "no")
