"""benchmarks.learn_speed's runner section: the runner's model of the fast set, its timing and its table.

(The whole benchmark runs briefly in tests/test_train_overhead.py.)
"""

from benchmarks.learn_speed import FAST_ZOO_SET, OPTIMIZER_VARIANTS, runner_learner, table_lines, timed_learn


def test_the_runner_learner_of_the_fast_set_trains_on_8_envs_with_the_adam_asked_for():
    model = runner_learner(FAST_ZOO_SET, OPTIMIZER_VARIANTS["default"], warm_up=8)
    assert model.n_envs == 8 and not model.policy.optimizer.defaults["fused"]
    updates = model._n_updates
    # learn(20) stops after the vector step that reaches 20 transitions: 3 of 8, and 8 gradient steps each.
    assert timed_learn(model)(20) == 24
    assert model._n_updates - updates == 24


def test_each_row_is_set_against_the_default_adam_step_and_the_step_of_its_own_adam():
    rates = {"bare step (x), default Adam": 400.0, "bare step (x), fused Adam": 500.0,
             "runner, fast (8 envs), default Adam": 300.0, "runner, fast (8 envs), fused Adam": 450.0}  # fmt: skip
    lines = table_lines(rates, "bare step (x), default Adam")
    assert lines[2:] == [
        "| bare step (x), default Adam | 400 | 1.000 | 1.000 |",
        "| bare step (x), fused Adam | 500 | 1.250 | 1.000 |",
        "| runner, fast (8 envs), default Adam | 300 | 0.750 | 0.750 |",
        "| runner, fast (8 envs), fused Adam | 450 | 1.125 | 0.900 |",
    ]
