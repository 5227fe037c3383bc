"""Choosing LaneChangeSituations-v0's situation parameters on validation episodes only (issue 21, item 3).

For each candidate of :data:`CANDIDATES` (a complete setting of the situation keys, so that a later change of the
registered defaults changes no run of this script), at theta 0.5: the driver alone, every constant and scripted
rule (:data:`~benchmarks.runner.specs.RULE_METHODS` and :data:`~benchmarks.runner.specs.SITUATION_RULE_METHODS`),
AdherenceDQN (estimated theta) and Regular DQN with ``zoo_configs/situations/`` at the tuned budget of 40k steps (preset
``long``: ``zoo_configs/situations_fast/``, 500k steps; ``long_horizon``: ``zoo_configs/situations_long/``, the same
with gamma 0.99, a buffer of the whole run and a shorter exploration; ``long_norm``: ``zoo_configs/situations_norm/``,
the fast set with the training rewards normalized; ``long_norm_best``: the same, the model kept from its best curve
point on the validation episodes; ``long_attention``: long_norm with the ego-attention network; ``long_data``:
long_norm_best's gradient steps on four times the transitions; ``long_norm_horizon``: long_norm_best with gamma 0.99;
``long_data_horizon``: long_data with gamma 0.99).
Every episode is a validation episode: the learning curves on seeds 2,000,000+, the final evaluation on seeds
2,100,000+ (the runner calls them its "test" split; no test episode of the new scenario is run here).

The rule of choice, fixed before any run: :data:`CHOICE_RULE`.

    python -m benchmarks.scenario_selection                 # run what is missing (cached, resumable), report
    python -m benchmarks.scenario_selection --candidates situations   # one candidate's runs first
    python -m benchmarks.scenario_selection --output        # the report committed: results/scenario_selection.md
    python -m benchmarks.scenario_selection --preset long --seeds 5 --candidates situations   # 500k steps, fast path
    python -m benchmarks.scenario_selection --preset long_horizon --seeds 2 --candidates situations  # gamma 0.99
    python -m benchmarks.scenario_selection --preset long_norm --seeds 2 --candidates situations  # normalized rewards
    python -m benchmarks.scenario_selection --preset long_norm_best --seeds 2 --candidates situations  # best point
    python -m benchmarks.scenario_selection --preset long_attention --seeds 2 --candidates situations  # attention
    python -m benchmarks.scenario_selection --preset long_data --seeds 2 --candidates situations  # 2M transitions
    python -m benchmarks.scenario_selection --preset long_norm_horizon --seeds 2 --candidates situations  # gamma 0.99
    python -m benchmarks.scenario_selection --preset long_data_horizon --seeds 2 --candidates situations  # both
    python -m benchmarks.scenario_selection --preset long_norm_horizon --seeds 5 --candidates situations_crash \
        --methods adherence_dqn_double   # a learner variant (VARIANT_METHODS, docs/situations.md), only where named
    python -m benchmarks.scenario_selection --preset tiny   # a few hundred steps, for the tests

Outputs: ``scenario_selection<suffix>.md`` and the tidy per-run table ``scenario_selection<suffix>_runs.csv``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.runner import stats
from benchmarks.runner.cache import cache_path
from benchmarks.runner.cli import add_run_arguments, apply_run_arguments, count, run_and_report
from benchmarks.runner.estimates import estimate_text
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown, write_report
from benchmarks.runner.rule_comparison import minus_rule
from benchmarks.runner.specs import (
    METHODS,
    PAPER_THETA,
    PLANNER_METHODS,
    RULE_METHODS,
    SITUATION_RULE_METHODS,
    TINY_OVERRIDES,
    Budget,
    RunSpec,
)
from benchmarks.runner.tables import tidy_rows

SITUATIONS_ENV_ID = "LaneChangeSituations-v0"
#: Training seeds no earlier result used (the map's are 0..9, the structural edge's 100+).
SEEDS = (700, 701)
LEARNED_METHODS = ("adherence_dqn", "regular_dqn")
#: The learners whose runs also score their model over the best rule (``Method.default_rule``): run on request only.
RULE_DEFAULT_METHODS = ("adherence_dqn_ttc_default", "regular_dqn_ttc_default", "adherence_dqn_ttc_target_default")
#: Learner variants (algorithm changes), shown with the learners: run on request only. Double Q, 3-step returns,
#: batches of 256 and the route potential for both learners; for AdherenceDQN the value of following the best rule
#: (its next recommendation is the rule's), the best rule's 1 s check on its own recommendations, and that check with
#: the situation said relative to the ego's lane, the squared TD error, that check keeping to the destination, and
#: the rule unless the value of following it says that another action the check allows is better.
VARIANT_METHODS = ("adherence_dqn_double", "regular_dqn_double", "adherence_dqn_ttc_target", "adherence_dqn_n_step",
                   "regular_dqn_n_step", "adherence_dqn_batch_256", "regular_dqn_batch_256",
                   "adherence_dqn_route_potential", "regular_dqn_route_potential",
                   "adherence_dqn_ttc_shield", "adherence_dqn_shield_relative", "adherence_dqn_mse",
                   "adherence_dqn_shield_destination", "adherence_dqn_ttc_target_checked")  # fmt: skip
#: The methods a preset runs only where named (``--methods``); their cached runs are always reported.
ON_REQUEST_METHODS = RULE_DEFAULT_METHODS + VARIANT_METHODS
ALL_RULES = RULE_METHODS + SITUATION_RULE_METHODS
#: Selection episodes: validation seeds (2,000,000+) that the learning curves (2,000,000..) do not use.
SELECTION_SEED_START = 2_100_000
BUDGETS = {
    "full": Budget("situations", 40_000, 100, 20, curve_timesteps=(20_000, 40_000),
                   test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether the budget is what keeps the learners from reading the destination (at 40k steps they do not): the
    # benchmarks' fast path (8 envs, fused Adam), 500k transitions, a learning-curve point every 100k.
    "long": Budget("situations_fast", 500_000, 100, 20, curve_timesteps=(100_000, 200_000, 300_000, 400_000, 500_000),
                   test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether credit assignment is what keeps them from it: the long budget with a horizon of ~100 decisions
    # (gamma 0.99), a buffer of the whole run and a shorter exploration (zoo_configs/situations_long/).
    "long_horizon": Budget("situations_long", 500_000, 100, 20,
                           curve_timesteps=(100_000, 200_000, 300_000, 400_000, 500_000),
                           test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether the Huber loss is what keeps them from it: the long budget with the rewards normalized for training
    # (zoo_configs/situations_norm/: rl-zoo's normalize, rewards only).
    "long_norm": Budget("situations_norm", 500_000, 100, 20,
                        curve_timesteps=(100_000, 200_000, 300_000, 400_000, 500_000),
                        test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether the last model is what holds them back (their validation returns swing by several points between
    # curve points): long_norm with the model kept from the best of ten curve points on 100 validation episodes
    # (rl-zoo's best_model), evaluated on the selection episodes, which the curve never uses.
    "long_norm_best": Budget("situations_norm", 500_000, 100, 100,
                             curve_timesteps=tuple(range(50_000, 500_001, 50_000)), keep_best=True,
                             test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether the network is what holds them back (issue 21, item 4): long_norm with ego-attention over the key
    # vehicles instead of the MLP (zoo_configs/situations_attention/ differs from situations_norm/ only there).
    "long_attention": Budget("situations_attention", 500_000, 100, 20,
                             curve_timesteps=(100_000, 200_000, 300_000, 400_000, 500_000),
                             test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    # Whether fresh data is what holds them back (a return has a spread of tens; the buffer of 50k is about 1,200
    # episodes): long_norm_best's 500k gradient steps on 2M transitions (2 gradient steps per vector step of 8, a
    # buffer of the last 200k: the same age in gradient steps), the best of ten curve points. The env is about four
    # times cheaper per transition than a gradient step, so a run costs about 1.7 times long_norm_best's.
    "long_data": Budget("situations_norm", 2_000_000, 100, 100,
                        curve_timesteps=tuple(range(200_000, 2_000_001, 200_000)), keep_best=True,
                        overrides=(("gradient_steps", 2), ("buffer_size", 200_000)),
                        test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
    "tiny": Budget("situations", 200, 2, 1, curve_timesteps=(100, 200), overrides=TINY_OVERRIDES,
                   test_seed_start=SELECTION_SEED_START, env_id=SITUATIONS_ENV_ID),
}  # fmt: skip


def _longer_horizon(budget: Budget) -> Budget:
    """``budget`` with gamma 0.99 (the runner discounts the normalizing return alike), nothing else changed."""
    return replace(budget, overrides=(*budget.overrides, ("gamma", 0.99)))


# Whether a longer horizon helps once the loss sees the detour (long_horizon's gamma 0.99 was with raw rewards, under
# Huber): a straight-on driver in the rightmost lane needs three changes left some 40 decisions before the stop line,
# where gamma 0.95 leaves an eighth of the detour.
BUDGETS["long_norm_horizon"] = _longer_horizon(BUDGETS["long_norm_best"])
BUDGETS["long_data_horizon"] = _longer_horizon(BUDGETS["long_data"])
#: The learner setting of the scenario map's situations (``benchmarks.scenario_map``), chosen by :data:`CHOICE_RULE`
#: on the selection episodes: the first preset whose AdherenceDQN is above every rule with the lower bound of the CI
#: across 5 training seeds above 0 (in situations_crash, the registered defaults;
#: ``results/scenario_selection_long_norm_horizon.md``).
CHOSEN_PRESET = "long_norm_horizon"

# A missed turn costs a detour: 90 is about one minute standing at the speed weight (0.1 x 15.3 m/s x 60 s), 45 half.
_COMMON = {"situation_observation": True, "max_vehicles": 25, "blocked_zone": (80.0, 200.0),
           "entrance_flood_right_turn_probability": 0.1, "ego_start_lanes": (0, 1, 2, 3),
           "ego_right_turn_probability": 0.5, "blocked_lane_probability": 0.5}  # fmt: skip
#: The candidates: every situation key set, so each run's env is its own whatever the registered defaults. A first
#: set with a 10-reward detour was dropped before any learner ran: "always left" beat every destination-aware rule
#: there (the detour cost less than the right-turn queue), so the destination did not matter.
#: The first three ran with LaneChange-v0's crash penalty (10); "situations_crash" is "situations" with a crash
#: costing more than any trip (275), after the rollout planner was found crashing on purpose in the right turns.
CANDIDATES: dict[str, dict[str, Any]] = {
    "situations": {**_COMMON, "missed_route_penalty": 90.0, "entrance_flood_probability": 0.3, "crash_penalty": 10.0},
    "situations_short_detour": {**_COMMON, "missed_route_penalty": 45.0, "entrance_flood_probability": 0.3,
                                "crash_penalty": 10.0},
    "destination_block": {**_COMMON, "missed_route_penalty": 90.0, "entrance_flood_probability": 0.0,
                          "crash_penalty": 10.0},
    "situations_crash": {**_COMMON, "missed_route_penalty": 90.0, "entrance_flood_probability": 0.3,
                         "crash_penalty": 275.0},
}  # fmt: skip
# The room screen's largest point (benchmarks.situation_room), to the learners outside its rule (docs/situations.md).
CANDIDATES["slow_vehicles"] = {**CANDIDATES["situations_crash"], "slow_vehicles_count": 2}
#: What was tried before these candidates, and how they were found (all on validation episodes).
HISTORY = (
    "Before these candidates: a first set with a 10-reward detour (the same three settings otherwise) ran its rules "
    "on these selection episodes and was stopped before any learner trained: 'always left' beat every "
    "destination-aware rule (-34.7 against -56.1 for go_to_destination_lanes without a stopped vehicle), because "
    "the right-turn queue costs more than such a detour, so the destination did not matter. The rules were then run "
    "on 40 other validation episodes (seeds 2,500,000+) with detours of 45 and 90 (fastest_destination_lane -65.2 "
    "and -75.4, constant_left -61.1 and -81.3), which gave the candidates' detours. A stopped vehicle stood in the "
    "way for good at first (a vehicle behind it could not move over at speed 0), found on those episodes and fixed "
    "in the traffic model before any candidate ran. The candidate situations_crash came after the learners and the "
    "rollout planner had run in the first three: read episode by episode, the planner crashed on purpose (at "
    "LaneChange-v0's crash penalty of 10 a crash, which ends the episode, cost less than the average drive and than "
    "a missed turn), so the situations' crash penalty became 275, more than any trip costs."
)
CHOICE_RULE = (
    "Keep the candidate with the largest lower bound of the 95% CI (across training seeds) of AdherenceDQN's return "
    "minus the best rule's (the highest mean return among the driver alone and every constant and scripted rule, "
    "on the same selection episodes), at theta 0.5 and the final budget; if no lower bound is above 0, say so: no "
    "candidate then shows that the learner beats every rule."
)


RULE_DEFAULT_NOTE = (
    "Can the learnt values improve on the best rule where a learner's own advice does not? The runs of a method "
    "named '..., also over <rule>' train as that learner does (the same seeds and files) and score its model three "
    "ways on the same selection episodes: its own advice; its own advice with every change toward a leader it would "
    "reach within the rule's time to collision replaced by keep; and the rule's advice unless the model's Q-value of "
    "another action is higher than the rule's by more than a margin (in units of the Q-values, returns of the "
    "normalized rewards; at margin 0 the model's own advice but for ties; safe policy improvement over a baseline, as "
    "in Laroche et al. 2019). Uses and margins are chosen here, on validation episodes; a use kept is then tested on "
    "training seeds and episodes that no result has used."
)
HEADROOM_NOTE = (
    "How much better than the best rule can advice do here? The rollout planner (`envs/lane_change/planner.py`) "
    "recommends, at each decision, what did best in rollouts of the true simulator that then follow the rule (one "
    "step of policy improvement; it knows the driver's compliance and own policy, which no recommender does). It is "
    "a reference, not a rule: it is never the best rule. Its gain over the rule estimates a lower bound of the "
    "headroom a learned recommender has in the scenario."
)


@dataclass(frozen=True)
class CandidateRun(RunSpec):
    """A run in one candidate's env, its file named by the candidate (the env config, in the cache key, is long).

    :param candidate: the key of :data:`CANDIDATES`
    """

    candidate: str = ""

    @property
    def name(self) -> str:
        """File name of the cached result."""
        return f"{self.method}_theta{self.theta:g}_{self.candidate}_seed{self.seed}"


def candidate_specs(
    preset: str, budget: Budget, candidate: str, seeds: tuple[int, ...], learned: tuple[str, ...] = LEARNED_METHODS
) -> list[RunSpec]:
    """The runs of one candidate: the driver alone and the rules (one run each), the ``learned`` methods per seed."""
    config = tuple(CANDIDATES[candidate].items())
    untrained = [(method, [0]) for method in ("baseline", *ALL_RULES, *PLANNER_METHODS)]
    return [
        CandidateRun(preset, method, PAPER_THETA, seed, budget, METHODS[method], config, candidate)
        for method, method_seeds in (*untrained, *((method, seeds) for method in learned))
        for seed in method_seeds
    ]


def all_specs(
    preset: str, budget: Budget, seeds: tuple[int, ...], candidates: Any = CANDIDATES,
    learned: tuple[str, ...] = LEARNED_METHODS,
) -> list[RunSpec]:
    """The runs of ``candidates``, ordered so that a partial call covers each: the untrained first, then by seed."""
    specs = [spec for candidate in candidates for spec in candidate_specs(preset, budget, candidate, seeds, learned)]
    untrained = [spec for spec in specs if spec.definition.algo is None]
    return untrained + sorted((spec for spec in specs if spec.definition.algo), key=lambda spec: spec.seed)


def candidate_of(result: dict[str, Any], candidates: dict[str, dict[str, Any]] = CANDIDATES) -> str:
    """The candidate of ``candidates`` whose env config a run used: the same keys, each with the same value."""
    config = result["spec"].get("env_config", {})
    for name, candidate in candidates.items():
        if set(config) == set(candidate) and all(same_value(config[key], value) for key, value in candidate.items()):
            return name
    raise ValueError(f"A run with env config {config} is of no candidate of {sorted(candidates)}.")


def same_value(stored: Any, value: Any) -> bool:
    """Whether a JSON-stored config value (tuples come back as lists) is ``value``."""
    return list(stored) == list(value) if isinstance(value, tuple) else stored == value


def candidate_rows(runs: pd.DataFrame, candidate: str) -> dict[str, Any]:
    """A candidate's row: the best rule, each learner's IQM and its difference from the best rule."""
    frame = runs[runs["scenario"] == candidate]
    rules = {name: stats.run_scores(frame, "return", method=name, split="test") for name in ("baseline", *ALL_RULES)}
    rules = {name: float(values[0]) for name, values in rules.items() if len(values)}
    row: dict[str, Any] = {"candidate": candidate}
    if not rules:
        return row
    best = max(rules, key=rules.get)
    row["best rule"] = f"{best} ({rules[best]:.2f})"
    for method in (*LEARNED_METHODS, *VARIANT_METHODS):
        scores = stats.run_scores(frame, "return", method=method, split="test")
        if len(scores):
            difference = minus_rule(scores, rules[best])
            row[f"{METHODS[method].label} IQM"] = f"{stats.aggregate(scores).format()} (n = {len(scores)})"
            row[f"{METHODS[method].label} - best rule"] = difference.format()
            row[f"{method} lower bound"] = difference.low if difference.n > 1 else np.nan
            row[f"{method} difference"] = difference.point
    return row


def rules_table(runs: pd.DataFrame) -> str:
    """Markdown: every untrained method's selection return (rows) in each candidate with runs (columns)."""
    rows = []
    for name in ("baseline", *ALL_RULES, *PLANNER_METHODS):
        row = {"method": METHODS[name].label}
        for candidate in (candidate for candidate in CANDIDATES if candidate in set(runs["scenario"])):
            scores = stats.run_scores(runs[runs["scenario"] == candidate], "return", method=name, split="test")
            row[candidate] = f"{scores[0]:.2f}" if len(scores) else ""
        rows.append(row)
    return stats.markdown_table(pd.DataFrame(rows))


def episode_situations(config: dict[str, Any], n_episodes: int, seed_start: int = SELECTION_SEED_START) -> pd.DataFrame:
    """The ego's destination and start lane in each of the episodes with seeds ``seed_start``.. (drawn at reset).

    :param config: the env's situation keys (a candidate's; ``{}``: the registered defaults)
    """
    import gymnasium as gym

    import sb3_adherence  # noqa: F401  (registers the envs)
    from sb3_adherence.envs.lane_change.logic import RIGHT_TURN

    env = gym.make(SITUATIONS_ENV_ID, config=config).unwrapped
    rows = []
    for index in range(n_episodes):
        env.reset(seed=seed_start + index)
        snapshot = env.snapshot()
        destination = "right turn" if snapshot.ego_destination == RIGHT_TURN else "straight on"
        rows.append({"episode": index, "destination": destination, "start lane": snapshot.ego_lane})
    return pd.DataFrame(rows)


def situation_table(results: list[dict[str, Any]], candidate: str, best_rule: str) -> str:
    """Markdown: the selection return by destination and start lane, of the best rule and each learner.

    Descriptive: the mean over the episodes of a situation, pooled over a learner's runs (not a comparison across
    training seeds); with each destination's share of missed turns (a negative route term) and of crashes.
    """
    methods = (best_rule, *LEARNED_METHODS, *VARIANT_METHODS, *PLANNER_METHODS)
    episodes = pd.DataFrame([
        {"method": result["spec"]["method"], "episode": index, "return": episode["return"],
         "missed turn": episode.get("route", 0.0) < 0, "crashed": bool(episode.get("crashed"))}
        for result in results
        if candidate_of(result) == candidate and result["spec"]["method"] in methods
        for index, episode in enumerate(result["test"])
    ])  # fmt: skip
    if episodes.empty:
        return ""
    situations = episode_situations(CANDIDATES[candidate], int(episodes["episode"].max()) + 1)
    episodes = episodes.merge(situations, on="episode")
    present = [method for method in methods if method in set(episodes["method"])]
    labels = {method: METHODS[method].label for method in present}
    by_lane = episodes.pivot_table("return", ["destination", "start lane"], "method", aggfunc="mean")[present]
    counts = episodes[episodes["method"] == best_rule].groupby(["destination", "start lane"]).size()
    by_lane = by_lane.map("{:.2f}".format).rename(columns=labels).assign(episodes=counts).reset_index()
    shares = {
        event: (100 * episodes.pivot_table(event, "destination", "method", aggfunc="mean")[present])
        .map("{:.1f}".format).rename(columns=labels).reset_index()
        for event in ("missed turn", "crashed")
    }
    return (f"### {candidate}\n\nMean selection return:\n\n{stats.markdown_table(by_lane)}\n\n"
            f"Missed turns (% of episodes):\n\n{stats.markdown_table(shares['missed turn'])}\n\n"
            f"Crashes (% of episodes):\n\n{stats.markdown_table(shares['crashed'])}")


def headroom_text(results: list[dict[str, Any]], candidate: str, best_rule: str) -> str:
    """Markdown: each rollout planner's return minus the best rule's, episode by episode (neither is trained).

    The planner improves a rule with the true simulator (:data:`~benchmarks.runner.specs.PLANNER_METHODS`), so
    the difference estimates a lower bound of what the scenario leaves to a recommender beyond that rule; both are
    deterministic given the episode seeds, so the uncertainty is over episodes (a paired t interval).
    """
    own = [result for result in results
           if candidate_of(result) == candidate and result["spec"]["method"] in (best_rule, *PLANNER_METHODS)]
    returns = {result["spec"]["method"]: np.array([episode["return"] for episode in result["test"]]) for result in own}
    crashed = {result["spec"]["method"]: np.array([bool(episode.get("crashed")) for episode in result["test"]])
               for result in own}  # fmt: skip
    lines = []
    for planner in PLANNER_METHODS:
        if planner in returns and best_rule in returns:
            difference = returns[planner] - returns[best_rule]
            gain = stats.paired_difference(returns[planner], returns[best_rule])
            # A crash ends the episode: where it is cheaper than driving on, part of a gain can be crashes.
            only_planner = crashed[planner] & ~crashed[best_rule]
            lines.append(f"- {METHODS[planner].label} minus {best_rule}: **{gain.point:+.2f}** "
                         f"[{gain.low:+.2f}, {gain.high:+.2f}] (mean over {gain.n} selection episodes, 95% paired t "
                         f"interval; equal in {np.mean(difference == 0):.0%} of them); crashed in "
                         f"{crashed[planner].sum()} (the rule in {crashed[best_rule].sum()}), and the "
                         f"{only_planner.sum()} where only the planner crashed make "
                         f"{difference[only_planner].sum() / len(difference):+.2f} of the mean")  # fmt: skip
    return "\n".join(lines)


def rule_default_table(results: list[dict[str, Any]], candidate: str, best_rule: tuple[str, float]) -> str:
    """Markdown: each use of the trained models with a rule (``Method.default_rule``) against the best rule.

    Per method and use: the IQM of the runs' selection returns, its difference from the best rule with a 95% CI
    across training seeds, and the crashes per run (in 100 episodes).
    """
    own = [result for result in results if candidate_of(result) == candidate and "rule_default" in result]
    rows = []
    for method in (method for method in RULE_DEFAULT_METHODS if any(r["spec"]["method"] == method for r in own)):
        runs = [result for result in own if result["spec"]["method"] == method]
        rule = runs[0]["rule_default"]["rule"]
        uses = {"its own advice": [result["test"] for result in runs],
                "its own advice, no change within the time to collision": [
                    result["rule_default"]["shielded"] for result in runs],
                **{f"{rule} unless another action's Q is higher by more than {margin}": [
                    result["rule_default"]["margins"][margin] for result in runs]
                   for margin in runs[0]["rule_default"]["margins"]}}  # fmt: skip
        for use, episode_lists in uses.items():
            scores = np.array([np.mean([episode["return"] for episode in episodes]) for episodes in episode_lists])
            crashes = np.mean([sum(bool(episode.get("crashed")) for episode in episodes) for episodes in episode_lists])
            rows.append({"method": METHODS[method].label, "advice": use, "IQM": stats.aggregate(scores).format(),
                         f"- {best_rule[0]}": minus_rule(scores, best_rule[1]).format(),
                         "crashes per run": f"{crashes:.1f}", "n": len(scores)})  # fmt: skip
    return f"### {candidate}\n\n{stats.markdown_table(pd.DataFrame(rows))}" if rows else ""


def report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], preset: str,
           timing: str) -> str:  # fmt: skip
    """Write the tidy table and the markdown report of ``preset`` (a key of :data:`BUDGETS`); return the markdown."""
    suffix = "" if preset == "full" else f"_{preset}"
    runs = pd.DataFrame([{"scenario": candidate_of(result), **row} for result in results for row in tidy_rows(result)])
    runs.to_csv(os.path.join(output_dir, f"scenario_selection{suffix}_runs.csv"), index=False)
    present = [candidate for candidate in CANDIDATES if candidate in set(runs["scenario"])]  # a preset may run a few
    rows = [candidate_rows(runs, candidate) for candidate in present]
    table = pd.DataFrame(rows)
    chosen = "No learned run yet."
    if "adherence_dqn lower bound" in table and table["adherence_dqn lower bound"].notna().any():
        best = table.loc[table["adherence_dqn lower bound"].idxmax()]
        positive = best["adherence_dqn lower bound"] > 0
        chosen = (f"By the rule: **{best['candidate']}** (lower bound {best['adherence_dqn lower bound']:.2f}). "
                  + ("" if positive else "No lower bound is above 0: on these validation episodes no candidate "
                     "shows AdherenceDQN above every rule."))  # fmt: skip
    elif "adherence_dqn difference" in table and table["adherence_dqn difference"].notna().any():
        best = table.loc[table["adherence_dqn difference"].idxmax()]
        chosen = (f"One training seed per candidate so far: no CI, so the rule cannot be applied yet. The largest "
                  f"point difference is **{best['candidate']}**'s ({best['adherence_dqn difference']:.2f})"
                  + ("." if best["adherence_dqn difference"] > 0 else ": below 0, in no candidate is AdherenceDQN "
                     "above the best rule."))  # fmt: skip
    shown = table.drop(columns=[column for column in table if column.endswith(("lower bound", " difference"))])
    best_rules = {row["candidate"]: row["best rule"].split(" ")[0] for row in rows if "best rule" in row}
    over_rule = []
    for candidate, rule in best_rules.items():
        frame = runs[runs["scenario"] == candidate]
        rule_return = float(stats.run_scores(frame, "return", method=rule, split="test")[0])
        if table := rule_default_table(results, candidate, (rule, rule_return)):
            over_rule.append(table)
    by_situation = [situation_table(results, candidate, rule) for candidate, rule in best_rules.items()]
    headroom = [f"### {candidate}\n\n{lines}" for candidate, rule in best_rules.items()
                if (lines := headroom_text(results, candidate, rule))]  # fmt: skip
    text = "\n\n".join([
        "# Scenario selection: LaneChangeSituations-v0 on validation episodes",
        f"Theta {PAPER_THETA}; learners trained {BUDGETS[preset].n_timesteps} steps with "
        f"zoo_configs/{BUDGETS[preset].zoo_set}/"
        + "".join(f", {key} {value}" for key, value in BUDGETS[preset].overrides) + "; "
        + ("the model of the best learning-curve point; " if BUDGETS[preset].keep_best else "") +
        f"final evaluation on validation seeds {SELECTION_SEED_START}+ (no test episode of the scenario is run).",
        f"Rule of choice (fixed before the runs): {CHOICE_RULE}",
        "## What was tried\n\n" + HISTORY,
        "## Candidates\n\n" + "\n".join(f"- **{name}**: {config}" for name, config in CANDIDATES.items()),
        "## Learners against the best rule (selection episodes)\n\n" + stats.markdown_table(shown),
        "## Every rule (selection return, one run each)\n\n" + rules_table(runs),
        "## Headroom: the simulator's planner against the best rule\n\n" + HEADROOM_NOTE + "\n\n"
        + ("\n\n".join(headroom) or "No planner run yet."),
        *(["## The trained models over the best rule (selection episodes)\n\n" + RULE_DEFAULT_NOTE + "\n\n"
           + "\n\n".join(over_rule)] if over_rule else []),
        "## By situation (selection episodes)\n\nWhere the best rule and the learners gain and lose: means over "
        "the episodes of each situation, pooled over a learner's runs (descriptive, not a comparison across "
        "training seeds).\n\n" + "\n\n".join(table for table in by_situation if table),
        "## Choice\n\n" + chosen,
        timing,
        provenance_markdown(run_provenance),
        run_commits_markdown(result.get("commit") for result in results),
    ])  # fmt: skip
    write_report(os.path.join(output_dir, f"scenario_selection{suffix}.md"), text)
    return text


def main(argv: list[str] | None = None) -> None:
    """Run the missing runs of the selection and report on every cached one."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(BUDGETS), default="full")
    parser.add_argument("--seeds", type=count, default=len(SEEDS), help="training seeds per learner and candidate")
    parser.add_argument("--candidates", nargs="+", choices=list(CANDIDATES), default=list(CANDIDATES),
                        help="run only these (the report covers every cached run)")  # fmt: skip
    parser.add_argument("--methods", nargs="+",
                        choices=["baseline", *ALL_RULES, *PLANNER_METHODS, *LEARNED_METHODS, *ON_REQUEST_METHODS],
                        help="run only these methods (default: all; the report covers every cached run)")  # fmt: skip
    # "--estimate" is the name the committed reports' commands used before it was named as in the other benchmarks.
    parser.add_argument("--estimate-only", "--estimate", dest="estimate_only", action="store_true",
                        help="run nothing: report and estimate the missing time")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    seeds = tuple(SEEDS[0] + i for i in range(args.seeds))
    preset = "scenario_selection" if args.preset == "full" else f"scenario_selection_{args.preset}"
    # The on-request methods' runs only where named or cached: a rule-default learner retrains a learner to score
    # more uses of its model, a variant is one more learner setting; neither is part of a preset unless asked for.
    cache_dir, _ = apply_run_arguments(args)
    named = set(args.methods or ())

    def wanted(spec: CandidateRun) -> bool:
        return (spec.method not in ON_REQUEST_METHODS or (spec.method in named and spec.candidate in args.candidates)
                or os.path.exists(cache_path(spec, cache_dir)))  # fmt: skip

    learned = (*LEARNED_METHODS, *ON_REQUEST_METHODS)
    specs = [spec for spec in all_specs(preset, BUDGETS[args.preset], seeds, learned=learned) if wanted(spec)]
    to_run = [spec for spec in all_specs(preset, BUDGETS[args.preset], seeds, args.candidates, learned) if wanted(spec)]
    if args.methods is not None:
        to_run = [spec for spec in to_run if spec.method in args.methods]

    def timing(results: list[dict[str, Any]], missing: list[RunSpec]) -> str:
        return estimate_text(results, specs, missing, args.workers, "selection")

    def write(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], text: str) -> str:
        return report(output_dir, results, run_provenance, args.preset, text)

    run_and_report(args, to_run, specs, timing, write, estimate_only=args.estimate_only)


if __name__ == "__main__":
    main()
