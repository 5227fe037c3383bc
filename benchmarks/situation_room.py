"""How much room a LaneChangeSituations-v0 setting leaves above its best rule: a screen before any learner trains.

Thirteen learner settings in ``situations_crash`` (docs/situations.md) came out level with its best rule,
``destination_outer_lane_ttc``, and the rollout planner with the true simulator, which no recommender has, is only
+3.79 [+0.01, +7.56] above it on the selection episodes: the scenario leaves little to learn beyond a good script.
This screen measures that room in other settings of the situation keys, with no training: at theta 0.5, the driver
alone, every constant and scripted rule and the careful rollout planner on the destination's outer lane
(:data:`PLANNER`, one step of policy improvement over that rule), on :data:`N_EPISODES` validation episodes that no
other benchmark uses (seeds :data:`ROOM_SEED_START`+). Its room: the planner's mean return minus the best rule's,
with a 95 % paired t interval over the episodes (both are one deterministic run;
:func:`~benchmarks.runner.stats.paired_difference`, as the selection's headroom). Where another rule is best, the
planner improves on a rule that is not the best, so its room there is a lower bound.

The rule of the screen, fixed before its runs: :data:`SCREEN_RULE`.

    python -m benchmarks.situation_room                  # run what is missing (cached, resumable), report
    python -m benchmarks.situation_room --output         # the report committed: results/situation_room.md
    python -m benchmarks.situation_room --candidates busy   # one candidate's runs first
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np
import pandas as pd

from benchmarks import scenario_selection as selection
from benchmarks.runner import stats
from benchmarks.runner.cli import add_run_arguments, run_and_report
from benchmarks.runner.provenance import provenance_markdown, run_commits_markdown, write_report
from benchmarks.runner.specs import METHODS, PAPER_THETA, Budget, RunSpec

#: The planner whose gain over the best rule is the room, and the rule it improves on (situations_crash's best).
PLANNER = "careful_rollout_destination_outer_lane_ttc"
PLANNER_RULE = METHODS[PLANNER].recommender
CONSTANTS = ("constant_left", "constant_keep", "constant_right")
#: What the best rule is the best of (as in the selection): the driver alone and every rule, not the planner.
RULES = ("baseline", *selection.ALL_RULES)
UNTRAINED = (*RULES, PLANNER)
#: Validation seeds of no other benchmark (the selection's are 2,000,000+ and 2,100,000+, the detour exploration's
#: 2,500,000+).
ROOM_SEED_START = 2_600_000
N_EPISODES = 60
#: Each candidate: situations_crash with these keys changed (the reference changes none), each with its reason.
CHANGES: dict[str, dict[str, Any]] = {
    "situations_crash": {},
    # A stopped vehicle in every drive and a flooded on-ramp in most: the outer lane is more often the wrong one.
    "busy": {"blocked_lane_probability": 1.0, "entrance_flood_probability": 0.6},
    # One right-turn lane: a right turn needs a gap in a single queue; going straight leaves three lanes to choose.
    "one_turn_lane": {"right_turn_lanes": 1},
    # Twice the freeway's random vehicles: fewer gaps, so when to ask for a change matters more.
    "dense": {"random_vehicles_count": 12, "max_vehicles": 31},
    # Added in session 42, judged by the same rule: two of the six random vehicles drive at 20 km/h. The outer
    # lane the best rule keeps to may hold one for 200 m, and passing it needs a gap in another lane of the
    # destination: what a rule that ignores the traffic cannot see, and what the learners gain on it (speed).
    "slow_vehicles": {"slow_vehicles_count": 2},
    # Four of the six: a slow vehicle ahead in most drives, often in both lanes of a destination.
    "slow_traffic": {"slow_vehicles_count": 4},
}
CANDIDATES = {name: {**selection.CANDIDATES["situations_crash"], **change} for name, change in CHANGES.items()}
SCREEN_RULE = (
    "A candidate goes on to the learners (as a candidate of benchmarks.scenario_selection, its rule of choice "
    "unchanged) only if the lower bound of its room's 95% CI is above situations_crash's room (the point estimate) "
    "on the same episodes; of several, the one with the largest lower bound. If none, say so: none of these settings "
    "leaves clearly more room than situations_crash."
)
#: The runner keeps a curve point of validation episodes for every run: one episode, of seeds no report reads.
_CURVE_SEED_START = ROOM_SEED_START + 100_000
BUDGETS = {
    "full": Budget("situations_norm", 0, N_EPISODES, 1, curve_timesteps=(), test_seed_start=ROOM_SEED_START,
                   validation_seed_start=_CURVE_SEED_START, env_id=selection.SITUATIONS_ENV_ID),
    "tiny": Budget("situations_norm", 0, 2, 1, curve_timesteps=(), test_seed_start=ROOM_SEED_START,
                   validation_seed_start=_CURVE_SEED_START, env_id=selection.SITUATIONS_ENV_ID),
}  # fmt: skip


def room_specs(preset: str, candidates: tuple[str, ...] = tuple(CANDIDATES)) -> list[RunSpec]:
    """One run of each untrained method in each of ``candidates`` (the planner's last: it costs the most).

    :param preset: a key of :data:`BUDGETS`
    :param candidates: keys of :data:`CANDIDATES`
    """
    budget, cache_preset = BUDGETS[preset], "situation_room" if preset == "full" else f"situation_room_{preset}"
    return [selection.CandidateRun(cache_preset, method, PAPER_THETA, 0, budget, METHODS[method],
                                   tuple(CANDIDATES[candidate].items()), candidate)
            for method in UNTRAINED for candidate in candidates]  # fmt: skip


def _room_text(room: stats.Estimate) -> str:
    """``point [low, high]`` of a room, signed as the reports write differences (Estimate.format is unsigned)."""
    return f"{room.point:+.2f} [{room.low:+.2f}, {room.high:+.2f}]"


def room_table(results: list[dict[str, Any]]) -> pd.DataFrame:
    """Per candidate with runs: the best rule and constant, the planner, its room and its gain over its own rule.

    The best rule is the best of :data:`RULES`, never the planner. The room is the planner minus the best rule
    (:func:`~benchmarks.runner.stats.paired_difference`); where the planner's own rule is not the best, it improves
    on another rule, so the room is a lower bound, and its gain over its own rule is shown too.

    :param results: cached runs of :data:`CANDIDATES`
    """
    returns: dict[str, dict[str, np.ndarray]] = {}
    for result in results:
        returns.setdefault(selection.candidate_of(result, CANDIDATES), {})[result["spec"]["method"]] = np.array(
            [episode["return"] for episode in result["test"]])
    rows = []
    for candidate in (name for name in CANDIDATES if name in returns):
        own = returns[candidate]
        rules = {method: scores.mean() for method, scores in own.items() if method in RULES}
        changes = ", ".join(f"{key} {value}" for key, value in CHANGES[candidate].items())
        row: dict[str, Any] = {"candidate": candidate, "changes": changes or "(the reference)"}
        if rules:
            best = max(rules, key=rules.get)
            row["best rule"] = f"{best} ({rules[best]:.2f})"
            if constants := [method for method in CONSTANTS if method in rules]:
                constant = max(constants, key=rules.get)
                row["best constant"] = f"{constant} ({rules[constant]:.2f})"
            if PLANNER in own:
                room = stats.paired_difference(own[PLANNER], own[best])
                row |= {"planner": f"{own[PLANNER].mean():.2f}", "room": _room_text(room),
                        "room low": room.low, "room point": room.point}  # fmt: skip
                if best != PLANNER_RULE and PLANNER_RULE in own:
                    gain = stats.paired_difference(own[PLANNER], own[PLANNER_RULE])
                    row["planner over its own rule (the room a lower bound)"] = _room_text(gain)
        rows.append(row)
    return pd.DataFrame(rows)


def screen_verdict(table: pd.DataFrame) -> str:
    """What :data:`SCREEN_RULE` says of ``table``'s candidates (columns candidate, room low, room point).

    :param table: :func:`room_table`'s
    """
    reference = table.loc[table["candidate"] == "situations_crash", "room point"] if "room point" in table else ()
    if len(reference) == 0 or np.isnan(reference.iloc[0]):
        return "The rule cannot be applied yet: it needs situations_crash's planner and rule runs."
    reference = float(reference.iloc[0])
    passed = table[(table["candidate"] != "situations_crash") & (table["room low"] > reference)]
    if passed.empty:
        return (f"By the rule: no candidate's lower bound is above situations_crash's room ({reference:+.2f}): none "
                "of these settings leaves clearly more room than situations_crash.")
    best = passed.loc[passed["room low"].idxmax()]
    return (f"By the rule: **{best['candidate']}** goes on to the learners (lower bound {best['room low']:+.2f}, "
            f"above situations_crash's room {reference:+.2f}).")


def report(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], preset: str,
           timing: str) -> str:  # fmt: skip
    """Write the markdown report of ``preset`` and return it.

    :param output_dir: where the report goes
    :param results: the cached runs of the screen
    :param run_provenance: the commit, command and machine of this call
    :param preset: a key of :data:`BUDGETS`
    :param timing: the sentence on the runs' time
    """
    table = room_table(results)
    means = pd.DataFrame([{"candidate": selection.candidate_of(result, CANDIDATES), "method": result["spec"]["method"],
                           "return": np.mean([episode["return"] for episode in result["test"]])}
                          for result in results])  # fmt: skip
    present = [candidate for candidate in CANDIDATES if candidate in set(means["candidate"])]
    every = means.pivot_table("return", "method", "candidate")[present].map("{:.2f}".format).reset_index()
    budget = BUDGETS[preset]
    text = "\n\n".join([
        "# Room above the best rule in settings of LaneChangeSituations-v0 (validation episodes, no training)",
        f"Theta {PAPER_THETA}; {budget.n_test_episodes} validation episodes (seeds {budget.test_seed_start}+, the "
        f"same seeds in every candidate, whose traffic differs); the room is the planner `{PLANNER}` minus the best "
        "rule (the best of the driver alone and the rules): the mean over the episodes with a 95% paired t "
        "interval (one deterministic run each).",
        f"Rule of the screen (fixed before the runs): {SCREEN_RULE}",
        "## Room per candidate\n\n"
        + stats.markdown_table(table.drop(columns=[c for c in ("room low", "room point") if c in table])),
        "## Every untrained method's mean return\n\n" + stats.markdown_table(every),
        "## Verdict\n\n" + screen_verdict(table),
        timing,
        provenance_markdown(run_provenance),
        run_commits_markdown(result.get("commit") for result in results),
    ])  # fmt: skip
    suffix = "" if preset == "full" else f"_{preset}"
    write_report(os.path.join(output_dir, f"situation_room{suffix}.md"), text)
    return text


def main(argv: list[str] | None = None) -> None:
    """Run the missing runs of the screen and report on every cached one."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(BUDGETS), default="full")
    parser.add_argument("--candidates", nargs="+", choices=list(CANDIDATES), default=list(CANDIDATES),
                        help="run only these (the report covers every cached run)")  # fmt: skip
    parser.add_argument("--estimate-only", action="store_true", help="run nothing: report on the cached runs")
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    specs, to_run = room_specs(args.preset), room_specs(args.preset, args.candidates)

    def timing(results: list[dict[str, Any]], missing: list[RunSpec]) -> str:
        # Nothing trains, and a planner's episode costs a hundred times a rule's: the measured time, per kind.
        planner = sum(result["cpu_seconds"] for result in results if result["spec"]["method"] == PLANNER)
        total = sum(result["cpu_seconds"] for result in results)
        return (f"The {len(results)} runs took {total / 60:.0f} CPU-minutes, the planner's {planner / 60:.0f} of "
                f"them; {len(missing)} of the screen's {len(specs)} runs missing.")

    def write(output_dir: str, results: list[dict[str, Any]], run_provenance: dict[str, str], text: str) -> str:
        return report(output_dir, results, run_provenance, args.preset, text)

    run_and_report(args, to_run, specs, timing, write, estimate_only=args.estimate_only)


if __name__ == "__main__":
    main()
