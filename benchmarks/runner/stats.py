"""Statistics of few-seed RL results with rliable, from the tidy per-run table of the benchmarks.

Following Agarwal et al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS 2021).

The unit of evidence is a training run: episodes are averaged within a run first (the tidy table holds one row per
run, split and step count), and every confidence interval is a stratified bootstrap across runs (training seeds).
Test episodes are never counted as independent samples: they are evaluations of one set of trained models.

- :func:`aggregate`: IQM (25 % trimmed mean) or mean of the runs, with a bootstrap CI;
- :func:`difference`: IQM(A) - IQM(B), CI by resampling each method's runs independently;
- :func:`probability_of_improvement`: P(a run of A scores above a run of B), with its CI;
- :func:`performance_profile`: fraction of runs above each threshold, with CIs;
- :func:`iqm_curve`: IQM learning curve with pointwise bootstrap bands;
- :func:`sample_efficiency`: the steps A needs to reach B's final IQM, with a CI;
- :func:`area_under_curve`: each run's mean return over its learning curve (normalized area);
- :func:`difference_over_episodes`: A - B (or a rule) scored on the same episodes, with a CI that resamples the
  episodes as well as the runs.
- :func:`paired_difference`: two untrained recommenders (one deterministic run each) on the same episodes, mean
  difference with a paired t interval over the episodes.

This module serves the benchmarks only (it needs the ``bench`` extra): users of the algorithms never need it.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from rliable import library, metrics

#: Coverage of every confidence interval.
CONFIDENCE = 0.95
#: Bootstrap replications of every CI unless a call gives its own (rliable's examples use 2000); the benchmarks'
#: ``--bootstrap-reps`` sets it.
REPS = 2000
#: Seed of every bootstrap: the same table gives the same intervals.
SEED = 0


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of all scores: rliable's ``metrics.aggregate_iqm`` (25 % trimmed mean), computed here.

    The same statistic without scipy's per-call argument handling, which took most of the reports' bootstrap
    time (a bootstrap calls it once per replication); ``tests/test_stats.py`` checks it against rliable's.
    """
    flat = np.sort(np.asarray(scores, dtype=float), axis=None)
    cut = int(0.25 * flat.size)
    return float(flat[cut : flat.size - cut].mean())


AGGREGATES: dict[str, Callable[[np.ndarray], float]] = {"iqm": iqm, "mean": metrics.aggregate_mean}


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval.

    :param point: the estimate on the data
    :param low: lower end of the CI
    :param high: upper end of the CI (``inf`` where part of the bootstrap never got there)
    :param n: number of runs behind it (for two methods: the smaller of the two)
    """

    point: float
    low: float
    high: float
    n: int

    def excludes(self, value: float) -> bool:
        """Whether ``value`` lies outside the CI."""
        return bool(value < self.low or value > self.high)

    def format(self, digits: int = 2) -> str:
        """``point [low, high]``, or the point alone where there is no spread to estimate (a single run)."""
        if np.isnan(self.point):
            return "n/a"
        if np.isinf(self.point):
            return "not reached"
        if self.n < 2:
            return f"{self.point:.{digits}f}"
        return f"{self.point:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def comparison_columns(comparison: dict[str, Any], difference_label: str = "IQM difference") -> dict[str, str]:
    """Table columns of an A-against-B comparison: the difference, whether its CI excludes 0, and P(A > B).

    :param comparison: holds ``difference`` and ``improvement`` Estimates, or neither (fewer than 2 runs)
    """
    if "difference" not in comparison:
        return {difference_label: "n/a (< 2 seeds)", "CI excludes 0": "", "P(A > B)": ""}
    difference = comparison["difference"]
    return {
        difference_label: difference.format(),
        "CI excludes 0": "yes" if difference.excludes(0.0) else "no",
        "P(A > B)": comparison["improvement"].format(),
    }


@contextlib.contextmanager
def _seeded_global_rng(seed: int) -> Iterator[np.random.RandomState]:
    """Seed numpy's global RNG, which rliable's stratified bootstraps draw from, and restore it afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            # arch deprecates the RandomState that rliable passes on; the results are the same.
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            yield np.random.RandomState(seed)
    finally:
        np.random.set_state(state)


def _finite_runs(scores: np.ndarray) -> np.ndarray:
    """Per-run scores as rliable's (runs, tasks) matrix, NaN runs left out.

    One score per run (any shape but 2-D) is one task; a 2-D array is already (runs, tasks), and the bootstrap
    resamples the runs of each task on their own. (A run whose drives all crashed has no travel time.)
    """
    scores = np.asarray(scores, dtype=float)
    scores = scores if scores.ndim == 2 else scores.reshape(-1, 1)
    return scores[np.isfinite(scores).all(axis=1)]


def n_runs(scores: np.ndarray) -> int:
    """How many runs every estimate of ``scores`` uses: those with a finite score (a report's "n")."""
    return len(_finite_runs(scores))


def _as_runs(scores: np.ndarray) -> np.ndarray:
    """:func:`_finite_runs`, at least one."""
    scores = _finite_runs(scores)
    if len(scores) == 0:
        raise ValueError("No finite per-run score to aggregate: every run is missing or NaN.")
    return scores


def _interval(scores: np.ndarray | tuple[np.ndarray, ...], func: Callable, seed: int, reps: int) -> tuple[float, ...]:
    with _seeded_global_rng(seed) as random_state:
        points, intervals = library.get_interval_estimates(
            {"x": scores}, func, reps=reps, confidence_interval_size=CONFIDENCE, random_state=random_state
        )
    return float(np.squeeze(points["x"])), float(np.squeeze(intervals["x"][0])), float(np.squeeze(intervals["x"][1]))


def aggregate(scores: np.ndarray, statistic: str = "iqm", seed: int = SEED, reps: int | None = None) -> Estimate:
    """IQM or mean of per-run scores with a stratified-bootstrap CI across runs.

    :param scores: one value per run (episodes already averaged within the run)
    :param statistic: ``"iqm"`` or ``"mean"``
    """
    if statistic not in AGGREGATES:
        raise ValueError(f"Unknown statistic {statistic!r}: use one of {sorted(AGGREGATES)}.")
    runs = _as_runs(scores)
    aggregate_fn = AGGREGATES[statistic]
    return Estimate(*_interval(runs, lambda x: np.array([aggregate_fn(x)]), seed, reps or REPS), n=len(runs))


def difference(
    scores_a: np.ndarray, scores_b: np.ndarray, statistic: str = "iqm", seed: int = SEED, reps: int | None = None
) -> Estimate:
    """``statistic(A) - statistic(B)`` with a CI from resampling each method's runs independently."""
    aggregate_fn = AGGREGATES[statistic]
    runs_a, runs_b = _as_runs(scores_a), _as_runs(scores_b)
    func = lambda a, b: np.array([aggregate_fn(a) - aggregate_fn(b)])  # noqa: E731
    estimate = _interval((runs_a, runs_b), func, seed, reps or REPS)
    return Estimate(*estimate, n=min(len(runs_a), len(runs_b)))


def probability_of_improvement(
    scores_a: np.ndarray, scores_b: np.ndarray, seed: int = SEED, reps: int | None = None
) -> Estimate:
    """P(A > B): the probability that a run of A scores above a run of B (ties count half), with its CI.

    With (runs, tasks) arrays, rliable's average over the tasks of each task's P(A > B).
    """
    runs_a, runs_b = _as_runs(scores_a), _as_runs(scores_b)
    func = lambda a, b: np.array([metrics.probability_of_improvement(a, b)])  # noqa: E731
    estimate = _interval((runs_a, runs_b), func, seed, reps or REPS)
    return Estimate(*estimate, n=min(len(runs_a), len(runs_b)))


def performance_profile(
    scores: dict[str, np.ndarray], thresholds: np.ndarray, seed: int = SEED, reps: int | None = None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Score distributions: the fraction of each method's runs scoring above each threshold.

    :return: (profiles, CIs): per method, an array of the thresholds' size and a (2, thresholds) array of bounds
    """
    thresholds = np.asarray(thresholds, dtype=float)
    with _seeded_global_rng(seed) as random_state:
        return library.get_interval_estimates(
            {method: _as_runs(values) for method, values in scores.items()},
            lambda x: library.score_distributions(x, thresholds),
            reps=reps or REPS,
            confidence_interval_size=CONFIDENCE,
            random_state=random_state,
        )


def iqm_curve(
    curves: np.ndarray, seed: int = SEED, reps: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM across runs at each point of the learning curves, with pointwise bootstrap bands.

    :param curves: (runs, points) scores of each run at each step count
    :return: (IQM, lower band, upper band), each of length ``points``
    """
    curves = np.asarray(curves, dtype=float)
    with _seeded_global_rng(seed) as random_state:
        points, intervals = library.get_interval_estimates(
            {"x": curves[:, None, :]},
            lambda x: np.array([iqm(x[..., point]) for point in range(x.shape[-1])]),
            reps=reps or REPS,
            confidence_interval_size=CONFIDENCE,
            random_state=random_state,
        )
    return points["x"], intervals["x"][0], intervals["x"][1]


def steps_to_reach(steps: np.ndarray, curve: np.ndarray, target: float) -> float:
    """The first step count at which ``curve`` reaches ``target`` (``inf`` if it never does).

    Linearly interpolated between evaluation points.
    """
    steps, curve = np.asarray(steps, dtype=float), np.asarray(curve, dtype=float)
    reached = np.flatnonzero(curve >= target)
    if len(reached) == 0:
        return float("inf")
    index = reached[0]
    if index == 0:
        return float(steps[0])
    fraction = (target - curve[index - 1]) / (curve[index] - curve[index - 1])
    return float(steps[index - 1] + fraction * (steps[index] - steps[index - 1]))


def sample_efficiency(
    steps: np.ndarray, curves_a: np.ndarray, curves_b: np.ndarray, seed: int = SEED, reps: int | None = None
) -> Estimate:
    """The steps A's IQM learning curve needs to reach B's final IQM (B's value at its last step count).

    The CI resamples whole runs (curves stay whole) of each method independently; bootstrap samples in which
    A never gets there count as ``inf``, so an upper bound of ``inf`` says: within the budget, not always.
    Divide by ``steps[-1]`` for the ratio to B's budget (below 1: A needs fewer steps).

    :param steps: the step counts of A's curve points (ascending)
    :param curves_a: (runs, points) learning curves of A
    :param curves_b: (runs, points) learning curves of B; only their last point (B's final score) is used, so B's
        step counts may differ from A's (e.g. a fine-tuning curve that starts at 0 against training from scratch)
    """
    from arch.bootstrap import IndependentSamplesBootstrap

    curves_a, curves_b = np.asarray(curves_a, dtype=float), np.asarray(curves_b, dtype=float)
    if curves_a.ndim != 2 or curves_b.ndim != 2 or curves_a.shape[1] != len(steps):
        raise ValueError(
            f"Curves of shapes {curves_a.shape} (A) and {curves_b.shape} (B) for {len(steps)} steps: A needs one "
            "column per step count, both (runs, points)."
        )

    def needed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        iqm_a = [iqm(a[:, point]) for point in range(a.shape[1])]
        return np.array([steps_to_reach(steps, np.array(iqm_a), iqm(b[:, -1]))])

    point = float(needed(curves_a, curves_b)[0])
    replicates = IndependentSamplesBootstrap(curves_a, curves_b, seed=seed).apply(needed, reps or REPS)[:, 0]
    # No interpolation between bootstrap values: some may be inf.
    low, high = np.quantile(replicates, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], method="inverted_cdf")
    return Estimate(point, float(low), float(high), n=min(len(curves_a), len(curves_b)))


def area_under_curve(steps: np.ndarray, curves: np.ndarray) -> np.ndarray:
    """Each run's area under its learning curve divided by the step range: its mean score over the budget."""
    steps = np.asarray(steps, dtype=float)
    return np.trapezoid(np.asarray(curves, dtype=float), steps, axis=1) / (steps[-1] - steps[0])


def difference_over_episodes(
    episodes_a: np.ndarray,
    episodes_b: np.ndarray,
    statistic: str = "iqm",
    seed: int = SEED,
    reps: int | None = None,
) -> Estimate:
    """``statistic(A) - statistic(B)`` of the runs' mean scores, with a CI that resamples the episodes too.

    Both methods' runs are scored on the same episodes (B may be a rule: one deterministic run), so which episodes
    were drawn moves all the runs' scores together, and the CIs across runs (:func:`difference`, :func:`aggregate`)
    do not see it. Each bootstrap replication here draws the episodes with replacement (the same for every run of
    both) and, independently, each method's runs: the two-way bootstrap of a crossed design, which, if anything,
    overstates the variance (McCullagh 2000, "Resampling and exchangeable arrays"). Percentile interval.

    :param episodes_a: (runs, episodes) score of each run of A on each episode
    :param episodes_b: (runs, episodes) the same for B, the same episodes in the same order
    :return: n is the smaller of the two run counts; against a single run (a rule), A's
    """
    episodes_a, episodes_b = np.asarray(episodes_a, dtype=float), np.asarray(episodes_b, dtype=float)
    if episodes_a.ndim != 2 or episodes_b.ndim != 2 or episodes_a.shape[1] != episodes_b.shape[1]:
        raise ValueError(
            f"Scores of shapes {episodes_a.shape} (A) and {episodes_b.shape} (B): give each as (runs, episodes), "
            "the same episodes in each."
        )
    if statistic not in AGGREGATES:
        raise ValueError(f"Unknown statistic {statistic!r}: use one of {sorted(AGGREGATES)}.")
    aggregate_fn, reps = AGGREGATES[statistic], reps or REPS
    n_episodes = episodes_a.shape[1]
    rng = np.random.default_rng(seed)
    # Each replication's per-run means over its episode draw: the draw as counts, so one product for all of them.
    counts = rng.multinomial(n_episodes, np.full(n_episodes, 1.0 / n_episodes), size=reps) / n_episodes
    statistics = []
    for episodes in (episodes_a, episodes_b):
        means = counts @ episodes.T  # (reps, runs)
        drawn = np.take_along_axis(means, rng.integers(len(episodes), size=means.shape), axis=1)
        # rliable's aggregates take (runs, tasks).
        statistics.append([aggregate_fn(row[:, None]) for row in drawn])
    replicates = np.subtract(*statistics)
    low, high = np.quantile(replicates, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2])
    point = aggregate_fn(episodes_a.mean(axis=1)[:, None]) - aggregate_fn(episodes_b.mean(axis=1)[:, None])
    counts_ab = sorted((len(episodes_a), len(episodes_b)))
    return Estimate(float(point), float(low), float(high), n=counts_ab[0] if counts_ab[0] > 1 else counts_ab[1])


def paired_difference(returns_a: np.ndarray, returns_b: np.ndarray) -> Estimate:
    """Mean of ``A - B`` over the same episodes, with a 95 % paired t interval: for methods without training.

    Neither has a training seed (a rule, a planner on the true simulator), so the uncertainty is over the episodes
    alone, which the pairing keeps: both played each episode.

    :param returns_a: A's return in each episode
    :param returns_b: B's, the same episodes in the same order
    :return: n is the number of episodes
    """
    from scipy import stats as scipy_stats

    returns_a, returns_b = np.asarray(returns_a, dtype=float), np.asarray(returns_b, dtype=float)
    if returns_a.ndim != 1 or returns_a.shape != returns_b.shape or len(returns_a) < 2:
        raise ValueError(f"Returns of shapes {returns_a.shape} and {returns_b.shape}: give one return per episode, "
                         "at least two episodes, the same episodes for both.")  # fmt: skip
    difference = returns_a - returns_b
    spread = scipy_stats.sem(difference)
    if spread == 0:  # the same difference in every episode (often 0: the planner kept to its rule): no spread
        return Estimate(float(difference.mean()), float(difference.mean()), float(difference.mean()), n=len(difference))
    low, high = scipy_stats.t.interval(CONFIDENCE, len(difference) - 1, difference.mean(), spread)
    return Estimate(float(difference.mean()), float(low), float(high), n=len(difference))


# ---------------------------------------------------------------------------------------------------- tidy tables


def select(runs: pd.DataFrame, **where: object) -> pd.DataFrame:
    """The rows of the tidy per-run table matching every ``column=value`` (floats compared with a tolerance)."""
    mask = np.ones(len(runs), dtype=bool)
    for column, value in where.items():
        if column not in runs.columns:
            raise KeyError(f"The per-run table has no column {column!r} (it has {list(runs.columns)}).")
        if isinstance(value, float):
            mask &= np.isclose(runs[column].to_numpy(dtype=float), value)
        else:
            mask &= (runs[column] == value).to_numpy()
    return runs[mask]


def run_scores(runs: pd.DataFrame, metric: str, **where: object) -> np.ndarray:
    """One value per run (sorted by seed) of ``metric`` in the rows matching ``where``.

    :raises ValueError: when a seed appears twice (``where`` does not pin one row per run)
    """
    rows = select(runs, **where).sort_values("seed")
    if rows["seed"].duplicated().any():
        raise ValueError(f"Several rows per seed for {where}: also give the column that tells them apart.")
    return rows[metric].to_numpy(dtype=float)


def run_curves(runs: pd.DataFrame, metric: str, **where: object) -> tuple[np.ndarray, np.ndarray]:
    """Learning curves of the matching runs: (step counts, (runs, points) array); runs lacking a point are left out."""
    table = select(runs, **where).pivot_table(index="seed", columns="timesteps", values=metric, aggfunc="first")
    table = table.dropna()
    return table.columns.to_numpy(dtype=float), table.to_numpy(dtype=float)


def pooled_improvement(
    runs: pd.DataFrame,
    method_a: str,
    method_b: str,
    thetas: tuple[float, ...],
    split: str = "test",
    reps: int | None = None,
) -> Estimate | None:
    """P(A > B) over ``thetas`` at once, each theta a task: rliable's average of the tasks' P(A > B).

    The bootstrap resamples each theta's seeds on their own. None unless every theta has >= 2 runs of both.
    """
    rows = select(runs, split=split)
    matrices = []
    for method in (method_a, method_b):
        table = rows[rows["method"] == method].pivot_table(index="seed", columns="theta", values="return")
        if not all(theta in table.columns for theta in thetas):
            return None
        matrices.append(table[list(thetas)].dropna().to_numpy())
    if min(len(matrix) for matrix in matrices) < 2:
        return None
    return probability_of_improvement(*matrices, reps=reps)


def markdown_table(frame: pd.DataFrame) -> str:
    """A DataFrame as a GitHub markdown table (no extra dependency); a missing value (NaN) is an empty cell."""
    header = "| " + " | ".join(str(column) for column in frame.columns) + " |"
    def cell(value: Any) -> str:
        return "" if isinstance(value, float) and np.isnan(value) else str(value)

    rows = ["| " + " | ".join(cell(value) for value in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, "|" + "---|" * len(frame.columns), *rows])
