"""The tidy per-run table of the benchmarks: one row per run, split and step count, episodes averaged within a run."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.runner.cache import PROVENANCE_KEYS

#: Columns of the tidy per-run table, besides the metrics.
RUN_COLUMNS = ("theta", "method", "seed", "timesteps", "split")
#: Per-run metrics of the tidy table (episode means within the run; travel time over the drives that finished).
TABLE_METRICS = (
    "return", "travel_time", "average_speed_kmh", "crashed", "lane_changes",
    "speed", "lane_change", "safety", "missed_lane_change",
)  # fmt: skip


def _episode_means(episodes: list[dict[str, float]], metrics: tuple[str, ...]) -> dict[str, float]:
    """Metrics averaged over a run's episodes (NaN travel times, of drives that did not finish, left out)."""
    means = {}
    for metric in metrics:
        values = np.array([episode.get(metric, np.nan) for episode in episodes], dtype=float)
        means[metric] = float(values[np.isfinite(values)].mean()) if np.isfinite(values).any() else float("nan")
    return means


def tidy_rows(
    result: dict[str, Any], theta: float | None = None, metrics: tuple[str, ...] = TABLE_METRICS
) -> list[dict[str, Any]]:
    """One row per split and step count of a run: episode means of ``metrics``, with provenance.

    :param theta: the theta to file the run under (the driver alone serves every theta); default: the run's own
    :param metrics: the per-episode metrics to average (:data:`TABLE_METRICS` and any a benchmark records)
    """
    spec = result["spec"]
    common = {
        "theta": spec["theta"] if theta is None else theta,
        "method": spec["method"],
        "seed": spec["seed"],
    }
    extra = {
        "zoo_set": spec["zoo_set"],
        "initial_theta": result.get("initial_theta", np.nan),
        "compliance_calibration_error": result.get("compliance_calibration_error", np.nan),
        "n_updates": result["n_updates"],
        "run_seconds": round(result["seconds"], 2),
        **{key: result.get(key, "unknown") for key in PROVENANCE_KEYS},
    }
    rows = [
        {**common, "timesteps": point["timesteps"], "split": "validation", **_episode_means(point["episodes"], metrics),
         "n_episodes": len(point["episodes"]), "theta_hat": point.get("theta_hat", np.nan), **extra}
        for point in result["curve"]
    ]  # fmt: skip
    rows.append(
        {**common, "timesteps": result["n_timesteps"], "split": "test", **_episode_means(result["test"], metrics),
         "n_episodes": len(result["test"]), "theta_hat": result.get("theta_hat", np.nan), **extra}
    )  # fmt: skip
    return rows


def tidy_table(results: list[dict[str, Any]], baseline_thetas: tuple[float, ...] = ()) -> Any:
    """The tidy per-run table (pandas): one row per (theta, method, seed, timesteps, split).

    :param baseline_thetas: thetas under which to file the baseline runs too (the driver alone is one run,
        whatever the compliance)
    """
    import pandas as pd

    rows = []
    for result in results:
        if result["spec"]["method"] == "baseline" and baseline_thetas:
            for theta in baseline_thetas:
                rows.extend(tidy_rows(result, theta))
        else:
            rows.extend(tidy_rows(result))
    return pd.DataFrame(rows).drop_duplicates(subset=list(RUN_COLUMNS)).reset_index(drop=True)
