"""Why contextual AdherenceDQN does not beat the constant one on LaneChange-v0's contextual driver.

The dynamic-compliance benchmark found contextual and constant AdherenceDQN within noise of each other on the
contextual driver. With the same Q, the two differ only in the recommendation rule: the constant rule recommends
``argmax_u Q(x, u)`` (theta drops out), the contextual one ``argmax_u theta(x, u) Q(x, u) + (1 - theta(x, u)) B(x)``.
So the gain available from knowing theta(x, u) is bounded by how often the two rules disagree and by what a
disagreement is worth. This script retrains the benchmark's contextual models (same specs and seeds, so the
same models: their test returns are checked against the cached benchmark runs) and, along their own greedy drives
on the validation episodes, measures at every decision, with the env's TRUE theta(x, u) and the driver's true
distribution:

- how often the rules disagree (the constant rule's recommendation is not the best one given theta(x, u));
- the one-step value the constant rule gives up there, ``V(u_true) - V(u_constant)`` by the model's own Q, summed
  over an episode: a first-order estimate of the return a perfect theta(x, u) could add per episode;
- how often a recommended change meets a lowered compliance (a slower target lane, or a change at speed);
- how often the model's own learnt rule picks the best recommendation given the true theta(x, u);
- its test return against the best recommender that needs no learning on the same test episodes and driver (the
  benchmark's cached rule runs).

    python -m benchmarks.contextual_diagnosis --output     # the benchmark's 5 seeds, ~5 min on 2 cores
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from benchmarks.runner import stats
from benchmarks.runner.cache import UnusableCacheFile, load_all, load_cached
from benchmarks.runner.cli import count
from benchmarks.runner.dynamic_runs import CONTEXTUAL, PRESETS, dynamic_specs
from benchmarks.runner.envs import make_env
from benchmarks.runner.models import DriverDistribution, build_model, greedy_policy
from benchmarks.runner.paths import RESULTS
from benchmarks.runner.provenance import provenance, provenance_markdown, write_report
from benchmarks.runner.specs import RULE_METHODS, RunSpec
from sb3_adherence.adherence_dqn.targets import recommendation_values
from sb3_adherence.envs.lane_change.human import contextual_theta
from sb3_adherence.evaluation import run_episodes


def diagnose(spec: RunSpec, n_episodes: int = 50) -> dict[str, Any]:
    """Retrain one contextual run of the benchmark and measure its recommendations against the true theta(x, u).

    :param n_episodes: validation episodes to measure on
    """
    model, env_kwargs, n_timesteps = build_model(spec)
    model.learn(n_timesteps)
    env = DriverDistribution(make_env(spec.theta, env_kwargs))
    config = env.unwrapped.config
    records: list[dict[str, float]] = []
    act = greedy_policy(model)

    def recommend(observation: np.ndarray) -> int:
        tensor, _ = model.policy.obs_to_tensor(observation)
        q_values = model.q_net(tensor).detach().cpu().numpy()
        n_actions = q_values.shape[1]
        theta = contextual_theta(np.repeat(observation[None], n_actions, 0), np.arange(n_actions), config)[None]
        values = recommendation_values(q_values, theta, env.probs[None])[0]
        constant_rule, best = int(np.argmax(q_values[0])), int(np.argmax(values))
        chosen = act(observation)
        records.append({
            "disagree": float(constant_rule != best),
            "given_up": float(values[best] - values[constant_rule]),
            "change_lowered": float(constant_rule != 1 and theta[0, constant_rule] < config.theta),
            "change": float(constant_rule != 1),
            "model_best": float(chosen == best),
        })  # fmt: skip
        return chosen

    budget = PRESETS["full"].budget
    validation_seeds = range(budget.validation_seed_start, budget.validation_seed_start + n_episodes)
    episodes = run_episodes(recommend, env, validation_seeds)
    test = run_episodes(act, make_env(spec.theta, env_kwargs), budget.test_seeds)
    columns = {key: np.array([record[key] for record in records]) for key in records[0]}
    changes = columns["change"].sum()
    return {
        "seed": spec.seed,
        "decisions per episode": len(records) / len(episodes),
        "rules disagree (share of decisions)": columns["disagree"].mean(),
        "value given up per episode": columns["given_up"].sum() / len(episodes),
        "recommended changes meeting lowered compliance": columns["change_lowered"].sum() / max(changes, 1),
        "learnt rule picks the best recommendation": columns["model_best"].mean(),
        "test return": float(np.mean([episode["return"] for episode in test])),
    }


def best_cached_rule() -> tuple[str, float]:
    """(name, mean test return) of the best rule that needs no learning among the benchmark's contextual-driver runs.

    :raises SystemExit: when the benchmark's rule runs are not all cached (it says how to make them)
    """
    try:
        results, missing = load_all(dynamic_specs("full", ["contextual"], methods=RULE_METHODS), RESULTS)
    except UnusableCacheFile as error:
        raise SystemExit(f"error: {error}") from error
    if missing:
        raise SystemExit(f"error: {len(missing)} of the dynamic-compliance benchmark's rule runs are not cached: run "
                         "python -m benchmarks.dynamic_compliance --drivers contextual --output first.")  # fmt: skip
    returns = {r["spec"]["method"]: float(np.mean([e["return"] for e in r["test"]])) for r in results}
    best = max(returns, key=returns.get)
    return best, returns[best]


def main(argv: list[str] | None = None) -> None:
    """Diagnose the benchmark's contextual runs on the contextual driver; print (and with --output write) it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=PRESETS["full"].n_seeds)
    parser.add_argument("--workers", type=count, default=2)
    parser.add_argument("--output", action="store_true", help="write benchmarks/results/contextual_diagnosis.md")
    args = parser.parse_args(argv)
    import pandas as pd
    from tqdm.contrib.concurrent import process_map

    recorded = provenance()
    rule, rule_return = best_cached_rule()
    specs = dynamic_specs("full", ["contextual"], args.seeds, [CONTEXTUAL])
    rows = process_map(diagnose, specs, max_workers=args.workers, chunksize=1)
    for spec, row in zip(specs, rows, strict=True):
        try:
            cached = load_cached(spec, RESULTS)
        except UnusableCacheFile as error:  # this script retrains the runs; it does not redo the benchmark's
            raise SystemExit(f"error: {error}") from error
        row["benchmark's test return"] = (
            float(np.mean([e["return"] for e in cached["test"]])) if cached is not None else float("nan")
        )
        row["test return - best rule"] = row["test return"] - rule_return
    frame = pd.DataFrame(rows)
    summary = pd.DataFrame([
        {"measure": column, "mean [95% CI] across seeds": stats.aggregate(frame[column].to_numpy(), "mean").format(3)}
        for column in frame.columns if column != "seed"
    ])  # fmt: skip
    text = "\n".join([
        "# Why contextual AdherenceDQN does not pay on the contextual driver",
        "",
        provenance_markdown(recorded).rstrip(),
        "",
        f"The benchmark's contextual AdherenceDQN runs on the contextual driver (seeds {specs[0].seed}+, "
        f"{PRESETS['full'].budget.n_timesteps} steps), retrained; measured along their greedy drives on "
        "50 validation episodes with the env's true theta(x, u) and the "
        "driver's true distribution; 'value given up' is by each model's own Q (see the script's docstring). "
        "Test returns: this retraining against the cached benchmark run (they match when training is reproduced). "
        f"The best recommender that needs no learning on the same {PRESETS['full'].budget.n_test_episodes} test "
        f"episodes and driver (the benchmark's cached rule runs, one each): {rule} ({rule_return:.2f}); 'test "
        "return - best rule' is each model's test return minus it.",
        "",
        stats.markdown_table(summary),
        "",
        "Per seed:",
        "",
        stats.markdown_table(frame.round(3)),
        "",
    ])  # fmt: skip
    if args.output:
        write_report(os.path.join(RESULTS, "contextual_diagnosis.md"), text)
    else:
        print(text)


if __name__ == "__main__":
    main()
