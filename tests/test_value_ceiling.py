"""What a ranking buys (``benchmarks.value_ceiling``): the first-order credit, the split planner, the full state."""

import numpy as np
import pandas as pd
import pytest

from benchmarks import value_ceiling as ceiling
from benchmarks import value_diagnosis as diagnosis


def test_a_deviation_is_credited_where_the_best_allowed_score_clears_the_margin_and_an_episode_without_one_is_0():
    # Episode 1: at step 0 action 0 scores highest but is not allowed, so action 2 (score 0.5) is taken: gain -1.
    # At step 1 no score clears 0.3. Episode 2 has no row at all.
    rows = pd.DataFrame({"episode": [1, 1, 1, 1], "step": [0, 0, 1, 1], "action": [0, 2, 0, 2],
                         "gain": [5.0, -1.0, 3.0, 2.0]})  # fmt: skip
    score, allowed = np.array([0.9, 0.5, 0.1, 0.2]), np.array([False, True, True, True])
    gains = ceiling.first_order_gains(rows, score, 0.3, allowed, np.array([1, 2]))
    assert gains.to_dict() == {1: -1.0, 2: 0.0}
    assert ceiling.first_order_gains(rows, score, 0.3, np.ones(4, bool), np.array([1, 2])).to_dict() == {1: 5.0, 2: 0.0}
    counted = ceiling.first_order_gains(rows, score, 0.0, np.ones(4, bool), np.array([1, 2]), credit=np.ones(4))
    assert counted.to_dict() == {1: 2.0, 2: 0.0}  # one deviation per decision


def test_the_split_planner_credits_a_sure_gain_with_rollouts_it_did_not_choose_on():
    # Pure noise: no recommendation gains anything. Choosing and crediting on the same rollouts credits a gain
    # (the winner's curse); the split planner's credit is unbiased: its mean over 4000 decisions has a standard error
    # of about sqrt(2 / 6 / taken), and what is taken is a few hundred.
    rng = np.random.default_rng(0)
    episodes = [{"seed": 0, "decisions": [{"rule": 1, "returns": rng.normal(0.0, 1.0, (3, 12)).tolist()}
                                          for _ in range(4000)]}]  # fmt: skip
    sure, second = ceiling.split_planner(episodes)
    taken = np.isfinite(sure)
    assert 100 < taken.sum() < 1000 and np.all(sure[taken] > 0)
    assert abs(second[taken].mean()) < 4 * np.sqrt(2 / 6 / taken.sum())


@pytest.mark.usefixtures("one_torch_thread")
def test_the_full_state_extends_the_decision_features_of_a_kept_episode_row_for_row():
    from benchmarks.runner.paths import RESULTS

    seeds = range(diagnosis.SEED_START, diagnosis.SEED_START + 1)
    episode = diagnosis.load_episodes(RESULTS, "situations_crash", seeds)[0]
    features = diagnosis.decision_features("situations_crash", episode)
    full = ceiling.state_features("situations_crash", episode)
    assert full.shape[0] == features.shape[0] == 2 * len(episode["decisions"])
    np.testing.assert_array_equal(full[:, :features.shape[1]], features)
    assert np.allclose(full[:, -3:].sum(axis=1), 1.0)  # the driver's own distribution over the three actions
    gaps = full[:, features.shape[1]:-3].reshape(len(full), -1, 6)[:, :, [0, 2]]
    assert np.all((gaps >= 0) & (gaps <= ceiling.NO_VEHICLE_GAP))
