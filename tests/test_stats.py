"""benchmarks.runner.stats on synthetic per-run scores whose answer is known."""

import numpy as np
import pandas as pd
import pytest
import scipy.stats
from rliable import metrics

from benchmarks.runner import stats

REPS = 500  # enough for 95% CIs of these sizes; fixed bootstrap seed
WIDTH_REPS = 2000  # where CI widths are compared with what theory says: the bootstrap's own error a few per cent


def normal_runs(mean: float, n: int, seed: int, scale: float = 0.5) -> np.ndarray:
    return np.random.default_rng(seed).normal(mean, scale, n)


def test_iqm_is_the_quarter_trimmed_mean_and_ignores_one_wild_seed():
    scores = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 1000.0])
    estimate = stats.aggregate(scores, "iqm", reps=REPS)
    assert estimate.point == pytest.approx(scipy.stats.trim_mean(scores, 0.25))
    assert estimate.point < 10 < stats.aggregate(scores, "mean", reps=REPS).point
    assert estimate.low <= estimate.point <= estimate.high and estimate.n == 8


@pytest.mark.parametrize("shape", [(1,), (3,), (7,), (10,), (10, 3), (5, 1, 4)])
def test_iqm_is_rliables_on_every_shape_the_bootstraps_pass(shape):
    scores = np.random.default_rng(len(shape)).normal(0.0, 10.0, shape)
    assert stats.iqm(scores) == pytest.approx(metrics.aggregate_iqm(scores), rel=1e-12, abs=1e-12)


def test_ci_across_runs_covers_the_true_mean_and_shrinks_with_more_runs():
    few, many = stats.aggregate(normal_runs(3.0, 8, 0), reps=REPS), stats.aggregate(normal_runs(3.0, 64, 0), reps=REPS)
    assert few.low < 3.0 < few.high and many.low < 3.0 < many.high
    assert many.high - many.low < few.high - few.low


def test_a_single_run_has_no_spread_and_nan_runs_are_left_out():
    single = stats.aggregate(np.array([2.0, np.nan]), reps=REPS)
    assert (single.point, single.low, single.high, single.n) == (2.0, 2.0, 2.0, 1)
    assert single.format() == "2.00"
    with pytest.raises(ValueError, match="No finite per-run score"):
        stats.aggregate(np.array([np.nan]))
    with pytest.raises(ValueError, match="Unknown statistic"):
        stats.aggregate(np.ones(3), "median")


def test_clearly_better_method_has_probability_of_improvement_above_one_half():
    better, worse = normal_runs(1.0, 10, 1), normal_runs(0.0, 10, 2)
    improvement = stats.probability_of_improvement(better, worse, reps=REPS)
    assert improvement.low > 0.5 and improvement.point > 0.85
    difference = stats.difference(better, worse, reps=REPS)
    assert difference.excludes(0.0) and difference.low < 1.0 < difference.high


def test_identical_distributions_give_probability_one_half():
    same = normal_runs(0.0, 10, 3)
    assert stats.probability_of_improvement(same, same.copy(), reps=REPS).point == 0.5
    # Two samples of one distribution: an estimate near 0.5 whose CI contains it, a difference whose CI has 0.
    improvement = stats.probability_of_improvement(normal_runs(0.0, 20, 4), normal_runs(0.0, 20, 5), reps=REPS)
    assert improvement.low < 0.5 < improvement.high and abs(improvement.point - 0.5) < 0.2
    assert not stats.difference(normal_runs(0.0, 20, 4), normal_runs(0.0, 20, 5), reps=REPS).excludes(0.0)


def test_probability_of_improvement_over_several_tasks_averages_the_tasks():
    # Task 1: A's runs all beat B's (P = 1); task 2: the same runs for both (P = 0.5). Averaged: 0.75.
    better, worse, same = normal_runs(5.0, 10, 7), normal_runs(0.0, 10, 8), normal_runs(0.0, 10, 9)
    pooled = stats.probability_of_improvement(
        np.column_stack([better, same]), np.column_stack([worse, same.copy()]), reps=REPS
    )
    assert pooled.point == pytest.approx(0.75) and pooled.n == 10
    assert pooled.low <= 0.75 <= pooled.high


def test_bootstrap_is_reproducible_and_leaves_the_global_rng_alone():
    scores = normal_runs(0.0, 10, 6)
    np.random.seed(123)
    expected_next = np.random.random()
    np.random.seed(123)
    first = stats.aggregate(scores, reps=REPS)
    assert np.random.random() == expected_next
    assert stats.aggregate(scores, reps=REPS) == first


def test_performance_profile_counts_the_runs_above_each_threshold():
    profiles, intervals = stats.performance_profile(
        {"a": np.array([1.0, 2.0, 3.0, 4.0]), "b": np.array([0.0, 0.0, 0.0, 5.0])}, np.array([0.5, 2.5, 4.5]), reps=REPS
    )
    np.testing.assert_allclose(profiles["a"], [1.0, 0.5, 0.0])
    np.testing.assert_allclose(profiles["b"], [0.25, 0.25, 0.25])
    assert intervals["a"].shape == (2, 3) and np.all(intervals["a"][0] <= profiles["a"] + 1e-12)


def saturating(steps: np.ndarray) -> np.ndarray:
    return -100.0 * np.exp(-steps / 10_000)


STEPS = np.arange(0, 40_001, 2_500, dtype=float)


def shifted_curves(factor: float, n: int, seed: int) -> np.ndarray:
    """Runs whose curve is the saturating one at ``factor`` times the steps, plus a per-run offset."""
    return saturating(factor * STEPS)[None, :] + np.random.default_rng(seed).normal(0, 1.0, (n, 1))


def test_sample_efficiency_of_curves_shifted_by_a_factor_two_is_half_the_budget():
    needed = stats.sample_efficiency(STEPS, shifted_curves(2.0, 20, 7), shifted_curves(1.0, 20, 8), reps=REPS)
    # A(t) = B(2t): A reaches B's final value at half of B's budget (linear interpolation adds a little).
    assert needed.point / STEPS[-1] == pytest.approx(0.5, abs=0.06)
    assert needed.low / STEPS[-1] < 0.5 < needed.high / STEPS[-1]
    assert needed.high < STEPS[-1]


def test_sample_efficiency_of_a_slower_method_is_not_reached():
    needed = stats.sample_efficiency(STEPS, shifted_curves(0.5, 10, 9), shifted_curves(1.0, 10, 10), reps=REPS)
    assert needed.point == np.inf and needed.format() == "not reached"
    with pytest.raises(ValueError, match="one column per step count"):
        stats.sample_efficiency(STEPS[:-1], shifted_curves(1.0, 3, 0), shifted_curves(1.0, 3, 1))


def test_sample_efficiency_reads_only_the_final_point_of_b():
    a, b = shifted_curves(2.0, 12, 3), shifted_curves(1.0, 12, 4)
    whole = stats.sample_efficiency(STEPS, a, b, reps=REPS)
    assert stats.sample_efficiency(STEPS, a, b[:, -1:], reps=REPS) == whole


def test_steps_to_reach_interpolates_between_evaluation_points():
    assert stats.steps_to_reach([0, 10, 20], [0.0, 1.0, 2.0], 1.5) == 15.0
    assert stats.steps_to_reach([0, 10, 20], [3.0, 1.0, 2.0], 1.5) == 0.0
    assert stats.steps_to_reach([0, 10, 20], [0.0, 1.0, 2.0], 2.5) == np.inf


def test_area_under_curve_is_the_mean_score_over_the_budget():
    steps = np.array([0.0, 10.0, 20.0])
    np.testing.assert_allclose(stats.area_under_curve(steps, np.array([[2.0, 2.0, 2.0], [0.0, 1.0, 2.0]])), [2.0, 1.0])


def test_iqm_curve_has_a_band_around_each_point():
    curves = shifted_curves(1.0, 10, 11)
    iqm, low, high = stats.iqm_curve(curves, reps=REPS)
    assert iqm.shape == low.shape == high.shape == (len(STEPS),)
    assert np.all(low <= iqm) and np.all(iqm <= high)
    np.testing.assert_allclose(iqm, scipy.stats.trim_mean(curves, 0.25, axis=0))


def tidy_runs() -> pd.DataFrame:
    rows = [
        {"theta": 0.5, "method": method, "seed": seed, "timesteps": steps, "split": "validation", "return": value}
        for method, offset in (("a", 1.0), ("b", 0.0))
        for seed in range(3)
        for steps, value in ((100, offset + seed), (200, offset + seed + 1))
    ]
    return pd.DataFrame(rows)


def test_tidy_table_selection_gives_one_score_per_run_and_whole_curves():
    runs = tidy_runs()
    np.testing.assert_allclose(stats.run_scores(runs, "return", method="a", timesteps=200, theta=0.5), [2, 3, 4])
    with pytest.raises(ValueError, match="Several rows per seed"):
        stats.run_scores(runs, "return", method="a")
    with pytest.raises(KeyError, match="no column 'budget'"):
        stats.select(runs, budget=1)
    steps, curves = stats.run_curves(runs, "return", method="b")
    np.testing.assert_allclose(steps, [100, 200])
    np.testing.assert_allclose(curves, [[0, 1], [1, 2], [2, 3]])
    assert stats.markdown_table(runs.head(1)).splitlines()[1] == "|---|---|---|---|---|---|"


def test_comparison_columns_say_whether_the_ci_excludes_zero_and_mark_missing_runs():
    comparison = {"difference": stats.Estimate(1.5, 0.2, 3.0, 5), "improvement": stats.Estimate(0.8, 0.6, 0.95, 5)}
    assert stats.comparison_columns(comparison) == {
        "IQM difference": "1.50 [0.20, 3.00]", "CI excludes 0": "yes", "P(A > B)": "0.80 [0.60, 0.95]"
    }  # fmt: skip
    straddling = {**comparison, "difference": stats.Estimate(1.5, -0.2, 3.0, 5)}
    assert stats.comparison_columns(straddling, "A - B")["CI excludes 0"] == "no"
    assert stats.comparison_columns({})["IQM difference"] == "n/a (< 2 seeds)"


def test_pooled_improvement_reads_each_theta_of_the_tidy_table_as_a_task():
    # theta 0.1: A's runs all beat B's; theta 0.3: the same scores for both. Averaged over the thetas: 0.75.
    better, worse, same = normal_runs(5.0, 10, 7), normal_runs(0.0, 10, 8), normal_runs(0.0, 10, 9)
    rows = [
        {"method": method, "theta": theta, "seed": seed, "split": "test", "return": score}
        for method, by_theta in (("a", {0.1: better, 0.3: same}), ("b", {0.1: worse, 0.3: same}))
        for theta, scores in by_theta.items()
        for seed, score in enumerate(scores)
    ]
    runs = pd.DataFrame(rows + [{**rows[0], "split": "validation", "return": -100.0}])  # other splits are ignored
    pooled = stats.pooled_improvement(runs, "a", "b", (0.1, 0.3), reps=REPS)
    assert pooled.point == pytest.approx(0.75) and pooled.n == 10
    assert stats.pooled_improvement(runs, "a", "b", (0.1, 0.2)) is None  # a theta without runs
    assert stats.pooled_improvement(runs[runs["seed"] > 0], "a", "b", (0.1,), reps=REPS).n == 9
    assert stats.pooled_improvement(runs[runs["seed"] == 0], "a", "b", (0.1,)) is None  # one seed: no CI


def test_a_difference_over_episodes_widens_the_ci_by_the_episodes_shared_spread():
    rng = np.random.default_rng(3)
    # Five identical runs against a zero rule: no spread across runs, so the CI is the episodes' alone, about
    # +-1.96 SD / sqrt(episodes).
    shared = rng.normal(1.0, 10.0, 400)
    identical = stats.difference_over_episodes(np.tile(shared, (5, 1)), np.zeros((1, 400)), reps=WIDTH_REPS)
    assert identical.point == pytest.approx(shared.mean()) and identical.n == 5  # a single-run B: A's count
    expected_half_width = scipy.stats.norm.ppf(0.975) * shared.std(ddof=1) / np.sqrt(400)
    assert (identical.high - identical.low) / 2 == pytest.approx(expected_half_width, rel=0.1)
    # Spread across runs and across episodes: wider than the CI across runs alone, which ignores the episodes.
    runs = rng.normal(0.0, 1.0, (10, 1)) + shared[:300] + rng.normal(0.0, 1.0, (10, 300))
    rule = rng.normal(0.0, 1.0, (1, 300))
    both = stats.difference_over_episodes(runs, rule, statistic="mean", reps=WIDTH_REPS)
    across_runs = stats.aggregate((runs - rule).mean(axis=1), statistic="mean", reps=WIDTH_REPS)
    assert both.point == pytest.approx(across_runs.point)
    # Expected ratio of the widths: sqrt(SE episodes^2 + SE runs^2) / SE runs = sqrt(0.58^2 + 0.32^2) / 0.32, about 2.
    assert both.high - both.low > 1.5 * (across_runs.high - across_runs.low)


def test_a_difference_over_episodes_of_two_methods_cancels_what_the_episodes_do_to_both():
    rng = np.random.default_rng(4)
    shared = rng.normal(0.0, 10.0, 300)  # every run of both methods gains or loses the same on an episode
    runs_a = rng.normal(2.0, 1.0, (10, 1)) + shared + rng.normal(0.0, 1.0, (10, 300))
    runs_b = rng.normal(0.0, 1.0, (8, 1)) + shared + rng.normal(0.0, 1.0, (8, 300))
    both = stats.difference_over_episodes(runs_a, runs_b, reps=WIDTH_REPS)
    across_runs = stats.difference(runs_a.mean(axis=1), runs_b.mean(axis=1), reps=WIDTH_REPS)
    assert both.point == pytest.approx(across_runs.point) and both.n == 8
    # The shared part cancels: the same width as resampling the runs alone, up to the bootstraps' own error.
    assert (both.high - both.low) / (across_runs.high - across_runs.low) == pytest.approx(1.0, abs=0.25)


def test_a_difference_over_episodes_refuses_scores_of_other_episodes():
    with pytest.raises(ValueError, match=r"give each as \(runs, episodes\)"):
        stats.difference_over_episodes(np.zeros((3, 10)), np.zeros((1, 9)))
    with pytest.raises(ValueError, match=r"give each as \(runs, episodes\)"):
        stats.difference_over_episodes(np.zeros((3, 10)), np.zeros(10))
    with pytest.raises(ValueError, match="Unknown statistic"):
        stats.difference_over_episodes(np.zeros((3, 10)), np.zeros((1, 10)), statistic="median")


def test_a_paired_difference_keeps_the_pairing_and_covers_the_true_gain_at_its_level():
    rng = np.random.default_rng(3)
    shared = rng.normal(-70.0, 30.0, size=(400, 60))  # what each episode does to both recommenders
    gains = rng.normal(2.0, 4.0, size=(400, 60))
    intervals = [stats.paired_difference(shared[i] + gains[i], shared[i]) for i in range(len(shared))]
    covered = np.mean([interval.low <= 2.0 <= interval.high for interval in intervals])
    # 400 draws of a 95 % interval: within 3 binomial standard errors (0.011) of 0.95.
    assert covered == pytest.approx(0.95, abs=0.033)
    # The episodes' own spread (30) cancels: the intervals are as wide as the gains' spread (4) makes them.
    assert np.median([interval.high - interval.low for interval in intervals]) < 3.0
    assert intervals[0].n == 60


def test_a_paired_difference_without_spread_is_its_point_and_refuses_unpaired_returns():
    same = stats.paired_difference(np.arange(5.0) + 1.5, np.arange(5.0))
    assert (same.point, same.low, same.high) == (1.5, 1.5, 1.5)
    with pytest.raises(ValueError, match="the same episodes for both"):
        stats.paired_difference(np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError, match="at least two episodes"):
        stats.paired_difference(np.zeros(1), np.zeros(1))
