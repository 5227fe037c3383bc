"""The rule with a learnt model's deviations (``benchmarks.runner.models.rule_default_policy``): the rule's
time-to-collision check on the deviations (``checked``), and the method whose test is that use alone
(``Method.rule_margin``)."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_adherence  # noqa: F401  (registers the envs)
from benchmarks.runner.models import rule_default_policy
from benchmarks.runner.specs import METHODS, Method
from sb3_adherence.envs.lane_change.logic import LEFT
from sb3_adherence.envs.lane_change.recommenders import RULES, change_too_close, rule_policy

RULE = "destination_outer_lane_ttc"


def model_preferring(action: int) -> SimpleNamespace:
    """A stand-in for a trained DQN whose Q-values prefer ``action`` by 5 everywhere (what ``q_values`` reads)."""
    values = th.zeros(1, 3)
    values[0, action] = 5.0
    policy = SimpleNamespace(obs_to_tensor=lambda observation: (th.as_tensor(observation)[None],))
    return SimpleNamespace(policy=policy, q_net=lambda observations: values)


def refused_deviations(checked: bool, n_episodes: int = 20) -> tuple[int, int]:
    """(steps that left the rule, of them changes the check refuses) with a model that always prefers left."""
    env = gym.make("LaneChangeSituations-v0", theta=0.5)
    policy = rule_default_policy(model_preferring(LEFT), RULE, env, margin=0.3, checked=checked)
    rule = rule_policy(RULES[RULE], env)
    deviations = refused = 0
    for seed in range(n_episodes):
        observation, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, rule_action = policy(observation), rule(observation)
            if action != rule_action:
                deviations += 1
                refused += change_too_close(env.unwrapped.snapshot(), action)
            observation, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return deviations, refused


def test_checked_deviations_are_never_changes_the_rules_check_refuses():
    deviations, refused = refused_deviations(checked=True)
    assert deviations > 0 and refused == 0
    # Unchecked, the same model leaves the rule for such changes too (so the check has something to refuse).
    assert refused_deviations(checked=False)[1] > 0


def test_route_kept_deviations_never_add_a_change_to_the_destinations_lanes():
    # A model preferring left everywhere: kept to the route, it leaves the rule for left only where left adds no
    # change to those still to make (straight on, in the straight lanes but the leftmost); unkept it also does so
    # toward the leftmost lane on a right turn, away from the route.
    from sb3_adherence.envs.lane_change.logic import lane_changes_to_destination

    def deviations(route_kept: bool) -> tuple[int, int]:
        env = gym.make("LaneChangeSituations-v0", theta=0.5)
        policy = rule_default_policy(model_preferring(LEFT), RULE, env, 0.3, checked=True, route_kept=route_kept)
        rule, layout, counts = rule_policy(RULES[RULE], env), env.unwrapped.layout, [0, 0]
        for seed in range(20):
            observation, _ = env.reset(seed=seed)
            done = False
            while not done:
                snapshot, action = env.unwrapped.snapshot(), policy(observation)
                if action != rule(observation):
                    changes = [abs(lane_changes_to_destination(np.array(lane), snapshot.ego_destination,
                                                               layout.n_lanes, layout.right_turn_lanes))
                               for lane in (snapshot.ego_lane, snapshot.ego_lane - 1)]  # fmt: skip
                    counts[int(changes[1] > changes[0])] += 1
                observation, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        return counts[0], counts[1]

    kept, away = deviations(route_kept=True)
    assert kept > 0 and away == 0
    assert deviations(route_kept=False)[1] > 0


@pytest.mark.parametrize("restriction", [{"route_kept": True}, {"ttc_checked": False}])
def test_a_restriction_of_the_deviations_needs_a_rule_margin(restriction):
    with pytest.raises(ValueError, match=f"{next(iter(restriction))} .* needs a rule_margin"):
        Method("x", "adherence_dqn", default_rule=RULE, **restriction)


def test_a_rule_margin_needs_a_default_rule_and_a_margin_above_zero():
    with pytest.raises(ValueError, match="needs a default_rule"):
        Method("x", "adherence_dqn", rule_margin=0.3)
    for margin in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="margin above 0"):
            Method("x", "adherence_dqn", default_rule=RULE, rule_margin=margin)


def test_the_checked_method_trains_as_its_learner_and_tests_that_use_alone():
    import io

    from benchmarks import scenario_selection as selection
    from benchmarks.runner.cache import inputs_fingerprint
    from benchmarks.runner.envs import make_env
    from benchmarks.runner.models import algorithm_kwargs, run
    from benchmarks.variants import AdherenceDQNVariant
    from sb3_adherence.evaluation import run_episodes

    budget, config = selection.BUDGETS["tiny"], tuple(selection.CANDIDATES["situations_crash"].items())
    specs = {method: selection.CandidateRun("p", method, 0.5, 0, budget, METHODS[method], config, "situations_crash")
             for method in ("adherence_dqn_ttc_target_checked", "adherence_dqn_ttc_target_default")}  # fmt: skip
    assert len({inputs_fingerprint(spec) for spec in specs.values()}) == 2
    checked, scored = (run(specs[method]) for method in specs)
    assert "rule_default" not in checked and len(checked["test"]) == budget.n_test_episodes
    models = [AdherenceDQNVariant.load(io.BytesIO(result["model_zip"]), device="cpu") for result in (checked, scored)]
    # The test's use changes no training: the same parameters as the learner's run.
    assert all(th.equal(a, b) for a, b in zip(*(model.policy.state_dict().values() for model in models), strict=True))
    # Its test episodes are the checked use of that model at the method's margin, on a fresh env.
    _, env_kwargs, _ = algorithm_kwargs(specs["adherence_dqn_ttc_target_checked"])
    env = make_env(0.5, env_kwargs, budget.env_id)
    policy = rule_default_policy(models[0], RULE, env, METHODS["adherence_dqn_ttc_target_checked"].rule_margin, True)
    assert run_episodes(policy, env, budget.test_seeds) == checked["test"]
