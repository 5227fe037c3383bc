"""Figures shared by the benchmarks' reports."""

from __future__ import annotations

from typing import Any

from benchmarks.runner import stats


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
