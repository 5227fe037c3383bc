"""How well the learnt values rank the recommendations where the best rule drives: a diagnosis, not a setting.

Every use of AdherenceDQN's values that keeps to the best rule unless they say otherwise came out within a few
tenths of the rule (docs/situations.md), while the rollout planner, one step of policy improvement over the same rule
with the true simulator, finds several points above it. This asks why. Along the best rule's drives (theta 0.5; the
rule's advice, followed as the driver follows it), at every decision, the planner's estimate of each other
recommendation's gain over the rule's (:meth:`~sb3_adherence.envs.lane_change.planner.RolloutPlanner.rollout_returns`:
:data:`N_ROLLOUTS` rollouts per recommendation with common random numbers, the rule followed after) is set against
each saved model's Q gap (its Q-value of that recommendation minus that of the rule's). Per training seed:

- the correlation of the two, disattenuated by the rollout estimate's own noise (divided by the square root of its
  reliability, 1 - mean squared standard error / variance): how well the model's gaps rank the true gains;
- its square: the share of the true gains' variance that a linear function of the model's gaps explains;
- where the model's gap exceeds its use's margin: how often, and the planner's mean gain there, apart for the
  recommendations the rule's 1 s time-to-collision check forbids (the checked uses never take those);
- where the planner is sure of a gain (more than 2 of its standard errors): how often the model's gap is above 0.

Against what the observation holds: a gradient-boosted regressor (scikit-learn's) from the observation, the two
recommendations and the check, fit to the planner's gains on four fifths of the episodes and scored on the rest
(:func:`observable_correlation`), disattenuated alike: a lower bound of how well a function of what the models see
can rank the gains. And the same correlation for every saved model of the scenario, by setting
(:func:`setting_table`): :func:`model_correlation` scores any model on the kept episodes in seconds, with no rollout.

The models are the ones the confirmation stages saved (:data:`MODELS`), trained on other episodes. The episodes
(seeds :data:`SEED_START`+) are played by no other benchmark, and nothing is chosen from them.

    python -m benchmarks.value_diagnosis --output                  # run what is missing (resumable), report
    python -m benchmarks.value_diagnosis --estimate-only --output  # the report from the committed episodes
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd
from tqdm.contrib.concurrent import process_map

from benchmarks import situations_confirmation as confirmation
from benchmarks.runner import stats
from benchmarks.runner.cache import load_cached, model_path
from benchmarks.runner.cli import apply_run_arguments, count
from benchmarks.runner.envs import make_env
from benchmarks.runner.models import lane_changes_after, q_values, with_env_config, zoo_hyperparameters
from benchmarks.runner.paths import RESULTS
from benchmarks.runner.provenance import provenance, provenance_markdown, run_commits_markdown, write_report
from benchmarks.runner.saved_models import load_trained_model
from benchmarks.runner.specs import METHODS, PAPER_THETA, RunSpec

#: Per scenario (a candidate of the selection): the confirmation stage whose saved models are read, and their method.
MODELS = {
    "situations_crash": ("more_validation", "adherence_dqn_ttc_reference_checked"),
    "slow_vehicles": ("slow_route_validation", confirmation.ROUTE_KEPT),
}
#: The rule the models' uses keep to (their methods' ``default_rule``) and along whose drives the decisions are read.
RULE = "destination_outer_lane_ttc"
N_ROLLOUTS = 12
N_EPISODES = 500
#: Episodes no other benchmark plays (tests/test_value_diagnosis.py checks), the same seeds in each scenario.
SEED_START = 3_700_000
#: "The planner is sure of a gain": its mean gain above this many standard errors (as the careful planner's).
SURE_STANDARD_ERRORS = 2.0
#: The selection's run cache whose saved models of a scenario :func:`setting_table` also scores.
SELECTION_SAVED = {"situations_crash": "scenario_selection_long_norm_horizon"}
#: The observation regressor's folds, by episode.
OBSERVABLE_FOLDS = 5


def model_specs(scenario: str) -> list[RunSpec]:
    """The runs whose saved models :data:`MODELS` names for ``scenario``, by training seed."""
    stage, method = MODELS[scenario]
    return [spec for spec in confirmation.stage_specs(stage) if spec.method == method]


@functools.cache
def _models(scenario: str) -> tuple[list[Any], list[str]]:
    """The saved models of ``scenario`` (from the committed run cache) and their sha256."""
    specs = model_specs(scenario)
    return ([load_trained_model(spec, RESULTS) for spec in specs],
            [load_cached(spec, RESULTS)["model_sha256"] for spec in specs])  # fmt: skip


def scenario_env(scenario: str) -> Any:
    """The env the models of ``scenario`` were tested in (their zoo file's env kwargs and config), at theta 0.5."""
    spec = model_specs(scenario)[0]
    _, env_kwargs, _ = zoo_hyperparameters(spec.zoo_set, "adherence_dqn", spec.budget.env_id)
    return make_env(PAPER_THETA, with_env_config(env_kwargs, spec.env_config), spec.budget.env_id)


def episode_path(cache_dir: str, scenario: str, seed: int) -> str:
    """Where one episode's decisions are kept."""
    return os.path.join(cache_dir, "runs", "value_diagnosis", scenario, f"episode{seed}.json")


def episode_decisions(scenario: str, seed: int) -> dict[str, Any]:
    """Drive the rule in episode ``seed`` of ``scenario``; at each decision, the planner's and the models' view.

    :return: ``{"seed", "model_sha256", "decisions"}``; a decision: the rule's advice, the rollout returns
        (recommendation x rollout), each model's Q-values (model x recommendation), and per recommendation whether
        the rule's check forbids it and whether it adds a change to those still to make to the destination's lanes
    """
    from sb3_adherence.envs.lane_change.logic import KEEP, N_ACTIONS
    from sb3_adherence.envs.lane_change.planner import RolloutPlanner
    from sb3_adherence.envs.lane_change.recommenders import RULES, change_too_close, rule_policy

    env = scenario_env(scenario)
    lane_change, models, model_sha256 = env.unwrapped, *_models(scenario)
    advice, planner = rule_policy(RULES[RULE], env), RolloutPlanner(RULES[RULE], env, N_ROLLOUTS, seed)
    observation, _ = env.reset(seed=seed)
    decisions, done = [], False
    while not done:
        snapshot, rule_action = lane_change.snapshot(), advice(observation)
        keep_changes = lane_changes_after(snapshot, KEEP, lane_change.layout)
        decisions.append({
            "rule": int(rule_action),
            "returns": planner.rollout_returns().round(4).tolist(),
            "q": [q_values(model, observation).round(6).tolist() for model in models],
            "too_close": [bool(change_too_close(snapshot, action)) for action in range(N_ACTIONS)],
            "adds_change": [bool(lane_changes_after(snapshot, action, lane_change.layout) > keep_changes)
                            for action in range(N_ACTIONS)],
        })  # fmt: skip
        observation, _, terminated, truncated, _ = env.step(rule_action)
        done = terminated or truncated
    return {"seed": seed, "model_sha256": model_sha256, "decisions": decisions}


def run_episode(task: tuple[str, int, str, str]) -> str:
    """Compute and keep one episode's decisions (written whole or not at all); return its path."""
    import torch

    torch.set_num_threads(1)  # one episode per core: the Q-values of one observation need no more
    scenario, seed, cache_dir, commit = task
    path = episode_path(cache_dir, scenario, seed)
    record = {**episode_decisions(scenario, seed), "commit": commit}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(f"{path}.tmp", "w") as file:
        json.dump(record, file)
    os.replace(f"{path}.tmp", path)
    return path


def load_episodes(cache_dir: str, scenario: str, seeds: range) -> list[dict[str, Any]]:
    """The kept episodes of ``scenario`` among ``seeds``.

    :raises SystemExit: a kept episode was read with other models than the saved ones now (it names the file)
    """
    _, model_sha256 = _models(scenario)
    episodes = []
    for seed in seeds:
        path = episode_path(cache_dir, scenario, seed)
        if os.path.exists(path):
            with open(path) as file:
                episode = json.load(file)
            if episode["model_sha256"] != model_sha256:
                raise SystemExit(f"error: {path} was read with other models than {MODELS[scenario]}'s saved ones: "
                                 "delete it and run again.")  # fmt: skip
            episodes.append(episode)
    return episodes


def pair_table(episodes: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per decision, recommendation other than the rule's, and model: the planner's gain and the model's.

    Columns: ``episode``, ``step``, ``action``, ``gain`` (the planner's mean gain over the rule's advice, rollout by
    rollout), ``gain_se`` (its standard error), ``too_close``, ``adds_change``, ``model`` (index in the training
    seeds' order) and ``q_gap``.
    """
    rows = []
    for episode in episodes:
        for step, decision in enumerate(episode["decisions"]):
            returns, q, rule = np.array(decision["returns"]), np.array(decision["q"]), decision["rule"]
            for action in (action for action in range(len(returns)) if action != rule):
                gains = returns[action] - returns[rule]
                common = {"episode": episode["seed"], "step": step, "action": action, "gain": gains.mean(),
                          "gain_se": gains.std(ddof=1) / np.sqrt(len(gains)),
                          "too_close": decision["too_close"][action], "adds_change": decision["adds_change"][action]}
                rows.extend({**common, "model": model, "q_gap": q[model, action] - q[model, rule]}
                            for model in range(len(q)))  # fmt: skip
    return pd.DataFrame(rows)


def reliability(gain: np.ndarray, gain_se: np.ndarray) -> float:
    """The share of the rollout gains' variance that is not their own noise: 1 - mean squared SE / variance."""
    return float(1.0 - np.mean(gain_se**2) / np.var(gain))


def disattenuated_correlation(values: Any, first: pd.DataFrame) -> float:
    """The correlation of ``values`` with the planner's gains, divided by the square root of their reliability.

    :param first: :func:`pair_table`'s rows of one model (each recommendation once), in ``values``' order
    """
    gain = first["gain"].to_numpy()
    return float(np.corrcoef(values, gain)[0, 1] / np.sqrt(reliability(gain, first["gain_se"].to_numpy())))


def seed_table(pairs: pd.DataFrame, seeds: tuple[int, ...], margin: float) -> pd.DataFrame:
    """Per model (training seed): how well its Q gaps rank the planner's gains (see the module's docstring).

    :param pairs: :func:`pair_table`'s rows of one scenario
    :param seeds: the models' training seeds, in the models' order
    :param margin: the gap the model's use needs to leave the rule
    """
    rows = []
    for model, own in pairs.groupby("model"):
        correlation = disattenuated_correlation(own["q_gap"], own)
        above = own[own["q_gap"] > margin]
        sure = own[own["gain"] > SURE_STANDARD_ERRORS * own["gain_se"]]
        row = {"training seed": seeds[model], "correlation (disattenuated)": correlation,
               "share of the true gains' variance": correlation**2}
        for name, part in (("check allows", above[~above["too_close"]]), ("check forbids", above[above["too_close"]])):
            row[f"gap > {margin:g}, {name}: pairs"] = len(part)
            row[f"gap > {margin:g}, {name}: planner's mean gain"] = part["gain"].mean() if len(part) else np.nan
        row["planner sure of a gain: share with gap > 0"] = (sure["q_gap"] > 0).mean() if len(sure) else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def scenario_section(scenario: str, episodes: list[dict[str, Any]]) -> str:
    """The report's section on one scenario's kept episodes."""
    stage, method = MODELS[scenario]
    seeds, margin = tuple(spec.seed for spec in model_specs(scenario)), METHODS[method].rule_margin
    head = f"## `{scenario}`: the saved models of `{method}` (stage `{stage}`), training seeds {seeds[0]}-{seeds[-1]}"
    if not episodes:
        return f"{head}\n\nNo episode yet."
    pairs = pair_table(episodes)
    first = pairs[pairs["model"] == 0]
    sure = first[first["gain"] > SURE_STANDARD_ERRORS * first["gain_se"]]
    table = seed_table(pairs, seeds, margin)
    correlation = stats.aggregate(table["correlation (disattenuated)"].to_numpy(), "mean")
    observable, observable_low, observable_high = observable_correlation(scenario, episodes, first)
    shown = table.copy()
    for column in shown.columns[1:]:
        if not column.endswith(": pairs"):
            shown[column] = shown[column].map(lambda value: "" if np.isnan(value) else f"{value:.2f}")
    return "\n\n".join([
        head,
        f"{len(episodes)} episodes (seeds {min(e['seed'] for e in episodes)}-{max(e['seed'] for e in episodes)}), "
        f"{sum(len(episode['decisions']) for episode in episodes)} decisions, {len(first)} recommendations other "
        f"than the rule's. The planner's gain over the rule: mean "
        f"{first['gain'].mean():+.2f}, standard deviation {first['gain'].std():.2f}; reliability "
        f"{reliability(first['gain'].to_numpy(), first['gain_se'].to_numpy()):.2f}; sure of a gain in {len(sure)} "
        f"(mean gain there {sure['gain'].mean():+.2f}).",
        f"Correlation of the models' Q gaps with the true gains (disattenuated), mean across the {correlation.n} "
        f"training seeds: **{correlation.point:.2f} [{correlation.low:.2f}, {correlation.high:.2f}]** (95 % CI "
        "across seeds). A regressor from the observation, fit to the planner's gains on other episodes of these "
        f"(5 folds by episode): **{observable:.2f}** (the folds {observable_low:.2f}-{observable_high:.2f}), a "
        f"share of {observable**2:.2f} of the true gains' variance against the models' {correlation.point**2:.2f}.",
        stats.markdown_table(shown),
        "Every saved model of this scenario, by setting (the selection's and the confirmation's runs; a model that "
        "several runs share counts once):",
        stats.markdown_table(setting_table(scenario, episodes)),
    ])  # fmt: skip


def replay(scenario: str, episode: dict[str, Any]) -> Iterator[tuple[np.ndarray, Any]]:
    """The rule's drive of ``episode`` replayed (it draws as it did): (observation, env) at each of its decisions.

    :raises SystemExit: the replayed drive is not the kept one (the env changed since)
    """
    from sb3_adherence.envs.lane_change.recommenders import RULES, rule_policy

    env = scenario_env(scenario)
    advice, (observation, _) = rule_policy(RULES[RULE], env), env.reset(seed=episode["seed"])
    for decision in episode["decisions"]:
        if advice(observation) != decision["rule"]:
            raise SystemExit(f"error: episode {episode['seed']} of {scenario} no longer replays as it was kept: "
                             f"delete runs/value_diagnosis/{scenario}/ and run again.")  # fmt: skip
        yield observation, env
        observation, *_ = env.step(decision["rule"])


def decision_observations(scenario: str, episode: dict[str, Any]) -> np.ndarray:
    """The observation at each of ``episode``'s decisions (:func:`replay`)."""
    return np.array([observation for observation, _ in replay(scenario, episode)])


def _recommendations(scenario: str, episode: dict[str, Any]) -> Iterator[tuple[np.ndarray, dict[str, Any], int]]:
    """(observation, decision, recommendation) of each recommendation other than the rule's, in pair_table's order."""
    for observation, decision in zip(decision_observations(scenario, episode), episode["decisions"], strict=True):
        yield from ((observation, decision, action) for action in range(len(decision["returns"]))
                    if action != decision["rule"])  # fmt: skip


def decision_features(scenario: str, episode: dict[str, Any]) -> np.ndarray:
    """The features of each recommendation other than the rule's, in :func:`pair_table`'s order.

    The observation, the recommendation, the rule's, and whether the check forbids it and it adds a change.
    """
    return np.array([[*observation, action, decision["rule"], decision["too_close"][action],
                      decision["adds_change"][action]]
                     for observation, decision, action in _recommendations(scenario, episode)], dtype=float)


def q_gaps(model: Any, observations: np.ndarray, episodes: list[dict[str, Any]]) -> np.ndarray:
    """A model's Q gap of each recommendation other than the rule's, in :func:`pair_table`'s order.

    :param observations: the episodes' decision observations, concatenated (:func:`decision_observations`)
    """
    import torch

    with torch.no_grad():
        values = model.q_net(model.policy.obs_to_tensor(observations)[0]).numpy()
    rules = np.array([decision["rule"] for episode in episodes for decision in episode["decisions"]])
    others = np.array([[action for action in range(values.shape[1]) if action != rule] for rule in rules])
    rows = np.arange(len(rules))[:, None]
    return (values[rows, others] - values[rows, rules[:, None]]).ravel()


def model_correlation(model: Any, scenario: str, episodes: list[dict[str, Any]], observations: np.ndarray | None = None,
                      first: pd.DataFrame | None = None) -> float:  # fmt: skip
    """The disattenuated correlation of any model's Q gaps with the kept episodes' planner gains (no rollout).

    :param model: a DQN or AdherenceDQN for ``scenario``'s observations (e.g. of a setting not yet run on
        validation episodes)
    :param observations: the episodes' decision observations, if already replayed
    :param first: :func:`pair_table`'s rows of one model, if already built
    """
    if observations is None:
        observations = np.concatenate([decision_observations(scenario, episode) for episode in episodes])
    if first is None:
        first = pair_table(episodes).query("model == 0")
    return disattenuated_correlation(q_gaps(model, observations, episodes), first)


def saved_specs(scenario: str) -> list[RunSpec]:
    """Every committed run of ``scenario`` that kept its model: the selection's settings and the confirmation's."""
    from benchmarks import scenario_selection as selection

    specs = [spec for stage, own in confirmation.STAGES.items() if own.candidate == scenario
             for spec in confirmation.stage_specs(stage) if spec.definition.algo]  # fmt: skip
    if scenario in SELECTION_SAVED:
        preset = SELECTION_SAVED[scenario]
        specs += [spec for spec in selection.all_specs(preset, selection.BUDGETS[selection.CHOSEN_PRESET],
                                                       tuple(range(700, 705)), (scenario,),
                                                       (*selection.LEARNED_METHODS, *selection.ON_REQUEST_METHODS))
                  if spec.definition.algo]  # fmt: skip
    return [spec for spec in specs if os.path.exists(model_path(spec, RESULTS))]


def _parameters_sha256(model: Any) -> str:
    """The sha256 of a model's Q-network parameters (two runs' zips differ in metadata, not in these)."""
    return hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in model.q_net.parameters())).hexdigest()


def setting_table(scenario: str, episodes: list[dict[str, Any]]) -> pd.DataFrame:
    """Per setting with saved models of ``scenario``: its training seeds and their mean correlation, with a CI.

    A model that several runs share (the same training, another use or another stage's test episodes; the
    parameters checked) counts once, under the first run's method; the others are named with it.
    """
    observations = np.concatenate([decision_observations(scenario, episode) for episode in episodes])
    first = pair_table(episodes).query("model == 0")
    scores: dict[str, dict[str, tuple[int, float]]] = {}
    also: dict[str, set[str]] = {}
    owner: dict[str, str] = {}
    for spec in saved_specs(scenario):
        model = load_trained_model(spec, RESULTS)
        parameters = _parameters_sha256(model)
        if parameters in owner:
            if owner[parameters] != spec.method:
                also.setdefault(owner[parameters], set()).add(spec.method)
            continue
        owner[parameters] = spec.method
        scores.setdefault(spec.method, {})[parameters] = (
            spec.seed, model_correlation(model, scenario, episodes, observations, first))
    rows = []
    for method, own in scores.items():
        seeds, values = zip(*sorted(own.values()), strict=True)
        same = f" (the same models as {', '.join(sorted(also[method]))})" if method in also else ""
        rows.append({"setting": f"`{method}`{same}", "training seeds": ", ".join(map(str, seeds)),
                     "correlation (disattenuated), mean across seeds": stats.aggregate(np.array(values),
                                                                                       "mean").format()})  # fmt: skip
    return pd.DataFrame(rows)


def observable_predictions(features: np.ndarray, first: pd.DataFrame, train_share: float = 1.0,
                           seed: int = 0) -> np.ndarray:  # fmt: skip
    """Out-of-fold predictions of the planner's gains by a regressor from :func:`decision_features`.

    A gradient-boosted regressor (scikit-learn's) is fit on four fifths of the episodes and predicts the rest,
    :data:`OBSERVABLE_FOLDS` times (folds by episode, so no episode is both fit and predicted).

    :param features: :func:`decision_features` of the episodes, in ``first``'s order
    :param first: :func:`pair_table`'s rows of one model (each recommendation once)
    :param train_share: the share of each fold's training episodes that it is fit on (drawn with ``seed``): a
        learning curve
    """
    from sklearn.ensemble import HistGradientBoostingRegressor
    from sklearn.model_selection import GroupKFold

    gain, groups = first["gain"].to_numpy(), first["episode"].to_numpy()
    rng, predicted = np.random.default_rng(seed), np.zeros(len(gain))
    for train, test in GroupKFold(OBSERVABLE_FOLDS).split(features, gain, groups):
        episodes = np.unique(groups[train])
        kept = np.isin(groups, rng.choice(episodes, max(1, round(train_share * len(episodes))), replace=False))
        regressor = HistGradientBoostingRegressor(max_iter=200, learning_rate=0.05, min_samples_leaf=50,
                                                  l2_regularization=1.0, random_state=0)  # fmt: skip
        predicted[test] = regressor.fit(features[kept], gain[kept]).predict(features[test])
    return predicted


def observable_correlation(scenario: str, episodes: list[dict[str, Any]], first: pd.DataFrame) -> tuple[float, ...]:
    """How well :func:`observable_predictions` rank the planner's gains: a lower bound of what the observation holds.

    :param first: :func:`pair_table`'s rows of one model (each recommendation once)
    :return: the disattenuated correlation of the out-of-fold predictions with the gains, then the lowest and the
        highest of the 5 folds' own
    """
    from sklearn.model_selection import GroupKFold

    features = np.concatenate([decision_features(scenario, episode) for episode in episodes])
    predicted = observable_predictions(features, first)
    folds = GroupKFold(OBSERVABLE_FOLDS).split(features, predicted, first["episode"].to_numpy())
    per_fold = [disattenuated_correlation(predicted[test], first.iloc[test]) for _, test in folds]
    return disattenuated_correlation(predicted, first), min(per_fold), max(per_fold)


def report(output_dir: str, episodes: dict[str, list[dict[str, Any]]], run_provenance: dict[str, str],
           n_episodes: int) -> str:  # fmt: skip
    """Write ``value_diagnosis.md`` to ``output_dir`` and return it."""
    text = "\n\n".join([
        "# How well the learnt values rank the recommendations where the best rule drives (a diagnosis)",
        f"Theta {PAPER_THETA}; along the drives of `{RULE}` on {n_episodes} episodes per scenario (seeds "
        f"{SEED_START}+, played by no other benchmark), at every decision: the rollout planner's gain of each other "
        f"recommendation over the rule's ({N_ROLLOUTS} rollouts each, common random numbers, the rule followed "
        "after; true simulator) against each saved model's Q gap (the same two recommendations). The planner's gain "
        "is in return; a model's gap in its own units (values of normalized rewards), so only their ranking is "
        "compared. \"Sure of a gain\": the planner's gain above "
        f"{SURE_STANDARD_ERRORS:g} of its standard errors. Chooses nothing (python -m benchmarks.value_diagnosis).",
        *(scenario_section(scenario, own) for scenario, own in episodes.items()),
        provenance_markdown(run_provenance),
        run_commits_markdown(episode["commit"] for own in episodes.values() for episode in own),
    ])  # fmt: skip
    write_report(os.path.join(output_dir, "value_diagnosis.md"), text)
    return text


def main(argv: list[str] | None = None) -> None:
    """Compute the missing episodes (in parallel, each kept as it finishes), then report on every kept one."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", choices=list(MODELS), default=list(MODELS))
    parser.add_argument("--episodes", type=count, default=N_EPISODES, help="episodes per scenario (%(default)s)")
    parser.add_argument("--workers", type=count, default=os.cpu_count() or 1, help="parallel episodes")
    parser.add_argument("--bootstrap-reps", type=count, default=stats.REPS, help="bootstrap replications of the CIs")
    parser.add_argument("--estimate-only", action="store_true", help="compute nothing: report on the kept episodes")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--output", action="store_true", help=f"write the report to the committed {RESULTS}")
    where.add_argument("--results-dir", default=None, help="keep episodes and write the report in this folder")
    args = parser.parse_args(argv)
    cache_dir, output_dir = apply_run_arguments(args)
    run_provenance, started = provenance(), time.perf_counter()
    seeds = range(SEED_START, SEED_START + args.episodes)
    tasks = [(scenario, seed, cache_dir, run_provenance["commit"]) for scenario in args.scenarios for seed in seeds
             if not os.path.exists(episode_path(cache_dir, scenario, seed))]  # fmt: skip
    if tasks and not args.estimate_only:
        process_map(run_episode, tasks, max_workers=args.workers, chunksize=1, desc="episodes")
    run_provenance["wall_seconds"] = f"{time.perf_counter() - started:.0f}"
    episodes = {scenario: load_episodes(cache_dir, scenario, seeds) for scenario in args.scenarios}
    os.makedirs(output_dir, exist_ok=True)
    print(report(output_dir, episodes, run_provenance, args.episodes))
    print(f"Report in {output_dir}")


if __name__ == "__main__":
    main()
