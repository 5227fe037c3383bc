"""What ranking the recommendations buys along the best rule's drives: the rule-default use's gain, to first order.

The value diagnosis (:mod:`benchmarks.value_diagnosis`) measures how well a score ranks the planner's gains over the
best rule. What a use of the score earns is another matter: the rule-default use leaves the rule where the score of
the best other recommendation (among those its checks allow) beats the rule's by more than a margin, and a few large
losses can take what many small gains bring. So, on the diagnosis's kept drives, each such deviation is credited with
the planner's gain of it and the credits are summed per episode: the use's gain over the rule to first order. That is
exact for a single deviation in an episode (the planner's gain is that of deviating once and following the rule
after); when deviations follow one another, the drive after the first is no longer the rule's, and the sum is only an
approximation of the use's gain. The scores:

- each saved model's Q gap (:data:`~benchmarks.value_diagnosis.MODELS`), in the use that went to the holdout (its
  margin, the rule's 1 s check and its route restriction) and without the check; the CI across training seeds, and
  with the episodes resampled too (:func:`~benchmarks.runner.stats.difference_over_episodes`);
- a regressor from the observation fit to the planner's gains out of fold
  (:func:`~benchmarks.value_diagnosis.observable_predictions`), fit on a quarter, a half and all of each fold's
  training episodes: what a function of what the models see buys, and whether more data would buy more;
- the same regressor fit on the full traffic state as well (:func:`state_features`: every lane's nearest vehicles and
  how many are near, and the driver's own distribution over the actions), which the planner sees and the models do
  not: whether what the observation leaves out is what the models miss;
- the planner itself, its rollouts split in two: where the first half is sure of a gain (above
  :data:`~benchmarks.value_diagnosis.SURE_STANDARD_ERRORS` standard errors), the second half's gain is credited,
  so that the selection's luck does not inflate the credit: what the true simulator buys, with no learning.

The regressor's and the planner's CIs are over episodes (a paired t interval; they have no training seed). Several
margins are shown, so the best row of a score is an optimistic estimate of its use. Nothing is chosen from these
episodes; no rollout is run.

    python -m benchmarks.value_ceiling --output   # the report from the committed episodes of the value diagnosis
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np
import pandas as pd

from benchmarks import value_diagnosis as diagnosis
from benchmarks.runner import stats
from benchmarks.runner.cli import apply_run_arguments, count
from benchmarks.runner.paths import RESULTS
from benchmarks.runner.provenance import provenance, provenance_markdown, run_commits_markdown, write_report
from benchmarks.runner.specs import METHODS, PAPER_THETA

#: The regressor's margins, in return (it predicts the planner's gain).
REGRESSOR_MARGINS = (0.0, 1.0, 2.0, 4.0)
#: :func:`state_features`: a lane without a vehicle ahead (or behind) has one this far away [m].
NO_VEHICLE_GAP = 300.0
#: :func:`state_features` counts the vehicles this far ahead of the ego and this far behind it [m].
COUNT_AHEAD, COUNT_BEHIND = 100.0, 60.0
#: The shares of each fold's training episodes the regressor is fit on: its learning curve.
TRAIN_SHARES = (0.25, 0.5, 1.0)


def first_order_gains(rows: pd.DataFrame, score: np.ndarray, margin: float, allowed: np.ndarray,
                      episodes: np.ndarray, credit: np.ndarray | None = None) -> pd.Series:  # fmt: skip
    """Per episode, the planner's gains of the deviations a rule-default use of ``score`` makes, summed.

    At each decision the use leaves the rule for the allowed recommendation of the highest score if that score is
    above ``margin`` (a score is a gap over the rule's recommendation, which is always allowed).

    :param rows: :func:`~benchmarks.value_diagnosis.pair_table`'s rows of one model (each recommendation once)
    :param score: each row's score, in ``rows``' order
    :param allowed: whether the use may take each row's recommendation
    :param episodes: every episode's seed: an episode without a deviation counts 0
    :param credit: the gain credited to a deviation (default: the planner's ``gain``)
    :return: the summed gain, indexed by episode seed in ``episodes``' order
    """
    table = rows.assign(score=np.asarray(score, dtype=float),
                        credit=rows["gain"] if credit is None else credit)[np.asarray(allowed, dtype=bool)]  # fmt: skip
    best = table.loc[table.groupby(["episode", "step"])["score"].idxmax()]
    taken = best[best["score"] > margin]
    return taken.groupby("episode")["credit"].sum().reindex(episodes, fill_value=0.0)


def state_features(scenario: str, episode: dict[str, Any]) -> np.ndarray:
    """:func:`~benchmarks.value_diagnosis.decision_features` with the full traffic state at each decision appended.

    Per lane (the entrance lane and each freeway lane): the gap to the nearest vehicle ahead and its speed minus the
    ego's, the same for the nearest behind, and how many vehicles are within :data:`COUNT_AHEAD` ahead and
    :data:`COUNT_BEHIND` behind; then the driver's own probabilities of (left, keep, right) there.
    """
    rows = []
    for (_, env), decision in zip(diagnosis.replay(scenario, episode), episode["decisions"], strict=True):
        lane_change = env.unwrapped
        snapshot = lane_change.snapshot()
        others = np.arange(len(snapshot.positions)) != snapshot.ego_index
        ahead = snapshot.positions - snapshot.positions[snapshot.ego_index]
        faster = snapshot.speeds - snapshot.speeds[snapshot.ego_index]
        state = []
        for lane in range(-1, lane_change.layout.n_lanes):
            here = others & (snapshot.lanes == lane)
            for side in (ahead > 0, ahead <= 0):
                near = np.flatnonzero(here & side)
                nearest = near[np.argmin(np.abs(ahead[near]))] if len(near) else None
                state += [NO_VEHICLE_GAP if nearest is None else min(abs(ahead[nearest]), NO_VEHICLE_GAP),
                          0.0 if nearest is None else faster[nearest]]  # fmt: skip
            state += [np.sum(here & (ahead > 0) & (ahead < COUNT_AHEAD)),
                      np.sum(here & (ahead <= 0) & (ahead > -COUNT_BEHIND))]  # fmt: skip
        rows += [[*state, *lane_change.baseline_probs(snapshot)]] * (len(decision["returns"]) - 1)
    return np.column_stack([diagnosis.decision_features(scenario, episode), np.array(rows)])


def split_planner(episodes: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """The planner's sure gains from its first half of rollouts, and the gains of its second half.

    :return: per :func:`~benchmarks.value_diagnosis.pair_table` row of one model (in its order): the first half's
        mean gain where it is above :data:`~benchmarks.value_diagnosis.SURE_STANDARD_ERRORS` of its standard
        errors, else ``-inf`` (never taken); and the second half's mean gain
    """
    sure, second = [], []
    for episode in episodes:
        for decision in episode["decisions"]:
            returns, rule = np.array(decision["returns"]), decision["rule"]
            half = returns.shape[1] // 2
            for action in (action for action in range(len(returns)) if action != rule):
                gains = returns[action] - returns[rule]
                mean, se = gains[:half].mean(), gains[:half].std(ddof=1) / np.sqrt(half)
                sure.append(mean if mean > diagnosis.SURE_STANDARD_ERRORS * se else -np.inf)
                second.append(gains[half:].mean())
    return np.array(sure), np.array(second)


def model_rows(pairs: pd.DataFrame, scenario: str, seeds: np.ndarray) -> list[dict[str, Any]]:
    """The saved models' uses: with their own checks and margin, then without the check, each across seeds."""
    method = METHODS[diagnosis.MODELS[scenario][1]]
    route = ~pairs["adds_change"].to_numpy() if method.route_kept else np.ones(len(pairs), dtype=bool)
    kept = ", route kept" if method.route_kept else ""
    uses = [(f"the holdout's use (margin {method.rule_margin:g}, 1 s check{kept})", method.rule_margin,
             route & ~pairs["too_close"].to_numpy()),
            (f"margin {method.rule_margin:g}, no check{kept}", method.rule_margin, route),
            (f"margin 1, no check{kept}", 1.0, route)]  # fmt: skip
    rows = []
    for name, margin, allowed in uses:
        gains, deviations = [], []
        for model in sorted(pairs["model"].unique()):
            own = pairs["model"].to_numpy() == model
            mine = pairs[own]
            gains.append(first_order_gains(mine, mine["q_gap"], margin, allowed[own], seeds).to_numpy())
            taken = first_order_gains(mine, mine["q_gap"], margin, allowed[own], seeds, credit=np.ones(len(mine)))
            deviations.append(taken.mean())
        gains_by_run = np.array(gains)
        rows.append({"score": "the models' Q gaps", "use": name, "deviations per episode": np.mean(deviations),
                     "first-order gain per episode": stats.aggregate(gains_by_run.mean(axis=1), "mean").format(),
                     "with the episodes resampled": stats.difference_over_episodes(
                         gains_by_run, np.zeros((1, len(seeds))), "mean").format()})  # fmt: skip
    return rows


def single_row(score: str, use: str, gains: pd.Series, deviations: pd.Series) -> dict[str, Any]:
    """A row for a score without training seeds: its CI over episodes."""
    estimate = stats.paired_difference(gains.to_numpy(), np.zeros(len(gains)))
    return {"score": score, "use": use, "deviations per episode": deviations.mean(),
            "first-order gain per episode": estimate.format(), "with the episodes resampled": ""}


def scenario_section(scenario: str, episodes: list[dict[str, Any]]) -> str:
    """The report's section on one scenario: the models, the regressor's learning curve, the split planner."""
    if not episodes:
        return f"## `{scenario}`\n\nNo episode kept yet: python -m benchmarks.value_diagnosis runs them."
    pairs = diagnosis.pair_table(episodes)
    first = pairs[pairs["model"] == 0].reset_index(drop=True)
    seeds, anywhere = np.array([episode["seed"] for episode in episodes]), np.ones(len(first), dtype=bool)
    ones = np.ones(len(first))
    rows = model_rows(pairs, scenario, seeds)
    features = np.concatenate([diagnosis.decision_features(scenario, episode) for episode in episodes])
    fit_on = round((1 - 1 / diagnosis.OBSERVABLE_FOLDS) * len(episodes))
    predictions = {share: diagnosis.observable_predictions(features, first, train_share=share)
                   for share in TRAIN_SHARES}  # fmt: skip
    curve = [{"training episodes": round(share * fit_on),
              "correlation (disattenuated)": f"{diagnosis.disattenuated_correlation(predicted, first):.2f}",
              **{f"gain per episode, margin {margin:g}": stats.paired_difference(
                  first_order_gains(first, predicted, margin, anywhere, seeds).to_numpy(),
                  np.zeros(len(seeds))).format() for margin in REGRESSOR_MARGINS}}
             for share, predicted in predictions.items()]  # fmt: skip
    full_state = diagnosis.observable_predictions(
        np.concatenate([state_features(scenario, episode) for episode in episodes]), first)
    for name, predicted in ((f"the observation regressor ({fit_on} training episodes)", predictions[1.0]),
                            ("the same from the full state", full_state)):
        for margin in REGRESSOR_MARGINS:
            rows.append(single_row(name, f"margin {margin:g}, no check",
                                   first_order_gains(first, predicted, margin, anywhere, seeds),
                                   first_order_gains(first, predicted, margin, anywhere, seeds, credit=ones)))
    sure, second = split_planner(episodes)
    rows.append(single_row("the planner (the true simulator), half its rollouts choose, half credit",
                           "where sure, no check", first_order_gains(first, sure, 0.0, anywhere, seeds, second),
                           first_order_gains(first, sure, 0.0, anywhere, seeds, ones)))
    table = pd.DataFrame(rows)
    table["deviations per episode"] = table["deviations per episode"].map("{:.2f}".format)
    return "\n\n".join([
        f"## `{scenario}`",
        f"{len(episodes)} of the diagnosis's {diagnosis.N_EPISODES} episodes kept"
        f"{'' if len(episodes) == diagnosis.N_EPISODES else ' (python -m benchmarks.value_diagnosis runs the rest)'}, "
        f"{len(first)} recommendations other than the rule's. First-order gain over "
        f"`{diagnosis.RULE}` per episode, 95 % CI (the models': across their {pairs['model'].nunique()} training "
        "seeds, then with the episodes resampled as well; the others': over episodes):",
        stats.markdown_table(table),
        "The regressor's learning curve (out of fold; the same episodes predicted in every row):",
        stats.markdown_table(pd.DataFrame(curve)),
    ])  # fmt: skip


def report(output_dir: str, episodes: dict[str, list[dict[str, Any]]], run_provenance: dict[str, str]) -> str:
    """Write ``value_ceiling.md`` to ``output_dir`` and return it."""
    text = "\n\n".join([
        "# What ranking the recommendations buys along the best rule's drives (first order)",
        f"Theta {PAPER_THETA}; the value diagnosis's kept drives of `{diagnosis.RULE}` "
        f"(`value_diagnosis.md`, seeds {diagnosis.SEED_START}+). A deviation from the rule is credited with the "
        "planner's gain of it, summed per episode: exact for one deviation per episode, an approximation for more. "
        "Several margins are shown, so a score's best row is optimistic. Chooses nothing "
        "(python -m benchmarks.value_ceiling).",
        *(scenario_section(scenario, own) for scenario, own in episodes.items()),
        provenance_markdown(run_provenance),
        run_commits_markdown(episode["commit"] for own in episodes.values() for episode in own),
    ])  # fmt: skip
    write_report(os.path.join(output_dir, "value_ceiling.md"), text)
    return text


def main(argv: list[str] | None = None) -> None:
    """Report on the value diagnosis's kept episodes (run that first: it keeps them)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", choices=list(diagnosis.MODELS), default=list(diagnosis.MODELS))
    parser.add_argument("--bootstrap-reps", type=count, default=stats.REPS, help="bootstrap replications of the CIs")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--output", action="store_true", help=f"read the committed episodes, write to {RESULTS}")
    where.add_argument("--results-dir", default=None, help="read the episodes and write the report in this folder")
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    seeds = range(diagnosis.SEED_START, diagnosis.SEED_START + diagnosis.N_EPISODES)
    episodes = {scenario: diagnosis.load_episodes(cache_dir, scenario, seeds) for scenario in args.scenarios}
    os.makedirs(output_dir, exist_ok=True)
    print(report(output_dir, episodes, provenance()))
    print(f"Report in {output_dir}")


if __name__ == "__main__":
    main()
