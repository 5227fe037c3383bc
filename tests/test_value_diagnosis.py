"""The value diagnosis (``benchmarks.value_diagnosis``): its episodes, its statistics, and one episode's record."""

import numpy as np
import pandas as pd
import pytest
from test_situations_confirmation import used_before

from benchmarks import situations_confirmation as confirmation
from benchmarks import value_diagnosis as diagnosis


def test_its_episodes_are_played_by_no_other_benchmark_or_scratch_probe():
    used, _ = used_before(list(confirmation.STAGES.values()))
    scratch = set(range(2_900_000, 3_000_000)) | set(range(3_200_000, 3_400_000))
    assert not set(range(diagnosis.SEED_START, diagnosis.SEED_START + diagnosis.N_EPISODES)) & (used | scratch)


def synthetic_pairs(n: int, noise: float, seed: int = 0) -> pd.DataFrame:
    """Two models' rows: model 0's gap is a multiple of the true gain, model 1's unrelated to it."""
    rng = np.random.default_rng(seed)
    truth = rng.normal(0.0, 2.0, n)
    estimate = truth + rng.normal(0.0, noise, n)  # the planner's estimate, with standard error ``noise``
    common = {"gain": estimate, "gain_se": np.full(n, noise), "too_close": rng.random(n) < 0.5}
    return pd.concat([pd.DataFrame({**common, "model": 0, "q_gap": 0.1 * truth}),
                      pd.DataFrame({**common, "model": 1, "q_gap": rng.normal(0.0, 0.2, n)})])  # fmt: skip


def test_the_correlation_is_disattenuated_by_the_planners_own_noise():
    # n = 20,000: a correlation's standard error is below 0.01, so 0.05 is five of them.
    pairs = synthetic_pairs(20_000, noise=2.0)
    first = pairs[pairs["model"] == 0]
    assert diagnosis.reliability(first["gain"].to_numpy(), first["gain_se"].to_numpy()) == pytest.approx(0.5, abs=0.05)
    table = diagnosis.seed_table(pairs, (700, 701), margin=0.3)
    exact, unrelated = table["correlation (disattenuated)"]
    assert exact == pytest.approx(1.0, abs=0.05) and unrelated == pytest.approx(0.0, abs=0.05)
    assert np.corrcoef(first["q_gap"], first["gain"])[0, 1] == pytest.approx(np.sqrt(0.5), abs=0.05)
    above = first[first["q_gap"] > 0.3]
    assert table.loc[0, "gap > 0.3, check allows: pairs"] == (~above["too_close"]).sum()


@pytest.mark.usefixtures("one_torch_thread")
def test_one_episode_records_every_decision_of_the_rules_drive_and_refuses_other_models(tmp_path, monkeypatch):
    import json

    from sb3_adherence.envs.lane_change.recommenders import RULES, rule_policy

    monkeypatch.setattr(diagnosis, "N_ROLLOUTS", 2)
    seed = diagnosis.SEED_START
    path = diagnosis.run_episode(("slow_vehicles", seed, str(tmp_path), "abc"))
    episode = diagnosis.load_episodes(str(tmp_path), "slow_vehicles", range(seed, seed + 1))[0]
    # The rule's drive without the planner: the forks leave the episode's own draws alone, so it is the same drive.
    env = diagnosis.scenario_env("slow_vehicles")
    advice, (observation, _), done, actions = rule_policy(RULES[diagnosis.RULE], env), env.reset(seed=seed), False, []
    while not done:
        actions.append(advice(observation))
        observation, _, terminated, truncated, _ = env.step(actions[-1])
        done = terminated or truncated
    decisions = episode["decisions"]
    assert [decision["rule"] for decision in decisions] == actions
    assert all(np.shape(d["returns"]) == (3, 2) and np.shape(d["q"]) == (5, 3) for d in decisions)
    pairs = diagnosis.pair_table([episode])
    assert len(pairs) == 2 * 5 * len(decisions)
    episode["model_sha256"][0] = "other"
    with open(path, "w") as file:
        json.dump(episode, file)
    with pytest.raises(SystemExit, match="other models"):
        diagnosis.load_episodes(str(tmp_path), "slow_vehicles", range(seed, seed + 1))


def test_the_observable_ranking_finds_a_gain_that_is_a_function_of_the_features_and_none_in_noise(monkeypatch):
    rng = np.random.default_rng(1)
    n_episodes, per_episode = 50, 100
    features = rng.normal(size=(n_episodes * per_episode, 3))
    truth = 2.0 * np.sign(features[:, 0])  # a step the regressor can learn
    first = pd.DataFrame({"episode": np.repeat(np.arange(n_episodes), per_episode),
                          "gain": truth + rng.normal(0.0, 1.0, len(truth)), "gain_se": 1.0})  # fmt: skip
    episodes = [{"seed": seed} for seed in range(n_episodes)]
    monkeypatch.setattr(diagnosis, "decision_features", lambda scenario, episode: features[
        episode["seed"] * per_episode:(episode["seed"] + 1) * per_episode])  # fmt: skip
    found, low, high = diagnosis.observable_correlation("slow_vehicles", episodes, first)
    # The truth is all the signal: the disattenuated correlation is about 1 (5000 rows: a standard error ~0.01).
    assert found == pytest.approx(1.0, abs=0.08) and low <= found <= high
    unrelated = first.assign(gain=rng.normal(0.0, 3.0, len(truth)))
    found, _, _ = diagnosis.observable_correlation("slow_vehicles", episodes, unrelated)
    assert abs(found) < 0.1


@pytest.mark.usefixtures("one_torch_thread")
def test_a_models_gaps_scored_on_the_kept_episodes_replay_the_decisions_they_were_kept_at():
    from benchmarks.runner.paths import RESULTS

    seeds = range(diagnosis.SEED_START, diagnosis.SEED_START + 5)
    episodes = diagnosis.load_episodes(RESULTS, "slow_vehicles", seeds)
    assert [episode["seed"] for episode in episodes] == list(seeds)  # committed with the report
    table = diagnosis.seed_table(diagnosis.pair_table(episodes), (700, 701, 702, 703, 704), margin=0.3)
    model = diagnosis._models("slow_vehicles")[0][0]
    assert diagnosis.model_correlation(model, "slow_vehicles", episodes) == pytest.approx(
        table.loc[0, "correlation (disattenuated)"], abs=1e-4)
