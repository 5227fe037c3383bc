"""LaneChangeSituations-v0: the situations drawn per episode, observed, in the single, vector and SB3 envs."""

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers the envs)
from benchmarks.runner.specs import METHODS, RULE_METHODS, SITUATION_RULE_METHODS
from sb3_adherence.envs.lane_change import LaneChangeEnv, recommenders
from sb3_adherence.envs.lane_change.config import SITUATIONS_DEFAULTS, LaneChangeConfig, scenario_config
from sb3_adherence.envs.lane_change.kinematics import VEHICLE_LENGTH
from sb3_adherence.envs.lane_change.logic import (
    KEEP,
    LEFT,
    OBSERVATION_FIELDS,
    OBSERVATION_SIZE,
    RIGHT,
    RIGHT_TURN,
    SITUATION_OBSERVATION_FIELDS,
    STRAIGHT,
    TrafficSnapshot,
    situation_observation,
)
from sb3_adherence.envs.lane_change.vector import LaneChangeVectorEnv, make_sb3_vec_env

SHORT = {"time_limit_s": 15.0}
FIELDS = OBSERVATION_FIELDS + SITUATION_OBSERVATION_FIELDS
DESTINATION, BLOCKED_LANE, BLOCKED_DISTANCE, FLOODED = (FIELDS.index(name) for name in SITUATION_OBSERVATION_FIELDS)


def situation(env):
    """(start lane, destination, blocked lane, flooded) of the env's current episode."""
    snapshot = env.unwrapped.snapshot()
    return snapshot.ego_lane, snapshot.ego_destination, snapshot.blocked_lane, snapshot.entrance_flooded


def test_registered_id_is_the_same_class_with_the_situations_defaults():
    env = gym.make("LaneChangeSituations-v0", config=SHORT)
    assert type(env.unwrapped) is LaneChangeEnv
    config = env.unwrapped.config
    assert all(config[key] == value for key, value in SITUATIONS_DEFAULTS.items()) and config.time_limit_s == 15.0
    assert env.observation_space.shape == (len(FIELDS),)
    # The paper's scenario: no situation, the observation of old.
    paper = gym.make("LaneChange-v0")
    assert paper.observation_space.shape == (OBSERVATION_SIZE,)
    assert scenario_config("paper") == LaneChangeConfig()


def test_situations_are_drawn_per_episode_from_the_seed_and_observed():
    env = gym.make("LaneChangeSituations-v0", config=SHORT)
    seen = {}
    for seed in range(30):
        observation, _ = env.reset(seed=seed)
        lane, destination, blocked, flooded = seen[seed] = situation(env)
        assert observation[DESTINATION] == (destination == RIGHT_TURN)
        assert observation[FLOODED] == flooded
        if blocked is None:
            assert (observation[BLOCKED_LANE], observation[BLOCKED_DISTANCE]) == (-1.0, 2.0)
        else:
            position = env.unwrapped.snapshot().blocked_position
            assert observation[BLOCKED_LANE] == pytest.approx(blocked / 3)
            assert observation[BLOCKED_DISTANCE] == pytest.approx(position / 100.0, abs=1e-6)
            assert 80.0 <= position <= 200.0
    # Every situation varies over 30 episodes; the same seed gives the same one.
    assert len({s[0] for s in seen.values()}) == 4 and {s[1] for s in seen.values()} == {STRAIGHT, RIGHT_TURN}
    assert {s[2] is None for s in seen.values()} == {True, False} and {s[3] for s in seen.values()} == {True, False}
    for seed in (3, 17):
        env.reset(seed=seed)
        assert situation(env) == seen[seed]


def drive(config, action=KEEP):
    """A LaneChangeSituations-v0 drive (seed 1, theta 1) with constant advice; the env and the last info."""
    env = gym.make("LaneChangeSituations-v0", theta=1.0, config=config)
    env.reset(seed=1)
    done = False
    while not done:
        _, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        assert reward == pytest.approx(sum(info["reward_components"].values()))
    return env, info


def test_the_stopped_vehicle_holds_its_lane_and_the_route_penalty_is_paid_at_the_stop_line():
    # Straight on from the right-most lane (a right-turn lane), no other traffic on the freeway.
    config = {"ego_start_lanes": (3,), "ego_right_turn_probability": 0.0, "random_vehicles_count": 0,
              "fixed_vehicles": (), "missed_route_penalty": 7.0, "time_limit_s": 60.0}  # fmt: skip
    blocked = {**config, "blocked_lane_probability": 1.0, "blocked_zone": (60.0, 60.0), "time_limit_s": 30.0}
    env, info = drive(blocked)
    traffic = env.unwrapped.traffic
    (stopped,) = np.flatnonzero(traffic.active & (traffic.cruise_speed == 0.0))
    assert (traffic.x[stopped], traffic.speed[stopped], traffic.y[stopped]) == (60.0, 0.0, 3 * 3.5)
    assert not info["reached_stop_line"] and traffic.x[0] < 60.0 - 5.0
    assert info["episode_reward_components"]["route"] == 0.0
    # Without the block, keep reaches the stop line in the wrong lanes: the penalty, once, at the last step.
    _, info = drive(config)
    assert info["reached_stop_line"] and info["missed_route"] and info["lane"] == 3
    assert info["reward_components"]["route"] == info["episode_reward_components"]["route"] == -7.0
    # Advice to go left reaches the straight lanes: no penalty.
    _, info = drive(config, LEFT)
    assert info["reached_stop_line"] and not info["missed_route"] and info["episode_reward_components"]["route"] == 0.0


def test_a_crash_in_the_situations_costs_more_than_any_trip():
    # Else ending the episode by a crash can be the cheapest way out of the right-turn queue (the rollout planner
    # found it at LaneChange-v0's penalty of 10): the worst trip stands still to the time limit and misses its route.
    config = scenario_config("situations")
    standstill = config.speed_weight * config.speed_limit * config.time_limit_s / config.decision_period
    assert config.crash_penalty > standstill + config.missed_route_penalty
    assert scenario_config("paper").crash_penalty == 10.0  # LaneChange-v0's is the paper scenario's, unchanged


def test_vector_env_replays_single_envs_of_the_situations():
    venv = gym.make_vec("LaneChangeSituations-v0", num_envs=3, vectorization_mode="vector_entry_point", config=SHORT)
    assert isinstance(venv, LaneChangeVectorEnv) and venv.single_observation_space.shape == (len(FIELDS),)
    actions = np.random.default_rng(1).integers(0, 3, size=(20, 3))
    observations, _ = venv.reset(seed=11)
    batched = [observations] + [venv.step(step)[0] for step in actions]
    for i in range(3):
        env = gym.make("LaneChangeSituations-v0", config=SHORT)
        expected = [env.reset(seed=11 + i)[0]]
        for action in actions[:, i]:
            observation, _, terminated, truncated, _ = env.step(int(action))
            expected.append(observation)
            if terminated or truncated:
                break
        for got, want in zip(batched, expected, strict=False):
            np.testing.assert_array_equal(got[i], want)
    sb3 = make_sb3_vec_env(2, seed=0, scenario="situations", config=SHORT)
    assert sb3.reset().shape == (2, len(FIELDS))


def test_slow_vehicles_are_the_first_random_ones_at_their_speed_and_change_nothing_else():
    slow = {**SHORT, "slow_vehicles_count": 2, "slow_vehicle_speed_kmh": 18.0}
    envs = [gym.make("LaneChangeSituations-v0", config=config) for config in (SHORT, slow)]
    for env in envs:
        env.reset(seed=5)
    traffics = [env.unwrapped.traffic.batch for env in envs]
    first_random = 1 + len(envs[1].unwrapped.config.fixed_vehicles)  # slot 0 is the ego
    cruise = [traffic.cruise_speed[0] for traffic in traffics]
    np.testing.assert_allclose(cruise[1][first_random:first_random + 2], 18.0 / 3.6)
    changed = np.flatnonzero(cruise[0] != cruise[1])
    np.testing.assert_array_equal(changed, [first_random, first_random + 1])
    for name in ("x", "target_lane", "destination", "active"):
        np.testing.assert_array_equal(getattr(traffics[0], name), getattr(traffics[1], name))
    # The slow ones keep to their speed (IDM's free road): after the short episode they are no faster.
    for _ in range(10):
        envs[1].step(KEEP)
    assert traffics[1].speed[0, first_random:first_random + 2].max() <= 18.0 / 3.6 + 1e-6


def test_bad_situation_keys_are_named():
    for config, message in (
        ({"ego_start_lanes": (0, 7)}, "ego_start_lanes entry 7"),
        ({"ego_start_lanes": ()}, "non-empty list"),
        ({"blocked_zone": (250.0, 260.0)}, "blocked_zone"),
        ({"blocked_lane_probability": 0.5}, "max_vehicles"),
        ({"missed_route_penalty": -1.0}, "missed_route_penalty"),
        ({"slow_vehicles_count": 7}, "slow_vehicles_count \\(7\\) counts slow vehicles among the random ones"),
        ({"slow_vehicle_speed_kmh": 0.0}, "slow_vehicle_speed_kmh"),
    ):
        with pytest.raises(ValueError, match=message):
            LaneChangeConfig.from_dict(config)
    with pytest.raises(ValueError, match="scenario must be one of"):
        LaneChangeEnv(scenario="harder")
    env = gym.make("LaneChangeSituations-v0")
    with pytest.raises(ValueError, match="situation_observation"):
        env.reset(seed=0, options={"config": {"situation_observation": False}})


def snapshot(lane, destination=STRAIGHT, blocked=None, position=0.0):
    """An ego alone in ``lane`` at ``position``, a stopped vehicle in ``blocked`` at 100 m if given."""
    return TrafficSnapshot(positions=np.array([position]), speeds=np.array([12.0]), lanes=np.array([lane]),
                           destinations=np.array([destination]), blocked_lane=blocked,
                           blocked_position=100.0 if blocked is not None else np.inf)  # fmt: skip


def test_situation_rules_go_to_the_destination_and_around_the_block():
    layout = LaneChangeConfig().layout()
    go, avoid = recommenders.go_to_destination_lanes, recommenders.avoid_blocked_lane
    late = recommenders.destination_lanes_late
    assert go(snapshot(0, RIGHT_TURN), layout) == RIGHT and go(snapshot(3, STRAIGHT), layout) == LEFT
    assert go(snapshot(1, STRAIGHT), layout) == KEEP and go(snapshot(2, RIGHT_TURN), layout) == KEEP
    # The block ahead in a destination lane: move to the other one; once past it, the lane is open again.
    assert avoid(snapshot(2, RIGHT_TURN, blocked=2), layout) == RIGHT
    assert avoid(snapshot(2, RIGHT_TURN, blocked=2, position=120.0), layout) == KEEP
    # Late: keep far from the solid-line zone, go when the changes to go need the remaining road.
    assert late(snapshot(0, RIGHT_TURN), layout) == KEEP
    assert late(snapshot(0, RIGHT_TURN, position=160.0), layout) == RIGHT
    # Outer: the rightmost open lane to turn (the leftmost straight on), the other destination lane past a block.
    outer = recommenders.destination_outer_lane
    assert outer(snapshot(2, RIGHT_TURN), layout) == RIGHT and outer(snapshot(1, STRAIGHT), layout) == LEFT
    assert outer(snapshot(3, RIGHT_TURN), layout) == KEEP and outer(snapshot(3, RIGHT_TURN, blocked=3), layout) == LEFT
    # With a time to collision: no change toward a slower leader that the ego would reach within 1 s.
    ttc = recommenders.destination_outer_lane_ttc

    def with_leader(gap, leader_speed):  # the ego (12 m/s, lane 1, straight on) and a leader in lane 0
        return TrafficSnapshot(positions=np.array([0.0, gap + VEHICLE_LENGTH]), speeds=np.array([12.0, leader_speed]),
                               lanes=np.array([1, 0]), destinations=np.array([STRAIGHT, STRAIGHT]))  # fmt: skip

    assert ttc(snapshot(1, STRAIGHT), layout) == LEFT and ttc(with_leader(30.0, 12.0), layout) == LEFT
    assert ttc(with_leader(5.0, 6.0), layout) == KEEP and ttc(with_leader(7.0, 6.0), layout) == LEFT  # 6 m/s closing
    assert ttc(snapshot(3, RIGHT_TURN), layout) == KEEP
    assert set(SITUATION_RULE_METHODS) <= set(recommenders.RULES)
    assert not set(SITUATION_RULE_METHODS) & set(RULE_METHODS)
    assert all(METHODS[name].recommender == name for name in SITUATION_RULE_METHODS)


def test_scenario_selection_runs_only_validation_episodes_and_every_run_has_its_own_file():
    from benchmarks import scenario_selection as selection
    from benchmarks.runner.cache import cache_path, inputs_fingerprint
    from benchmarks.runner.specs import TEST_SEED_START, VALIDATION_SEED_START

    for preset, budget in selection.BUDGETS.items():
        specs = selection.all_specs(f"scenario_selection_{preset}", budget, selection.SEEDS)
        assert budget.env_id == "LaneChangeSituations-v0"
        for seeds in (budget.test_seeds, budget.validation_seeds):
            assert VALIDATION_SEED_START <= min(seeds) and max(seeds) < TEST_SEED_START
        assert len({cache_path(spec, "cache") for spec in specs}) == len(specs)
        # The cache key (which leaves the seed to the file name) tells the candidates apart.
        assert len({(inputs_fingerprint(spec), spec.seed) for spec in specs}) == len(specs)
        # Every candidate sets every situation key, so the registered defaults decide no run.
        for spec in specs:
            config = dict(spec.env_config)
            assert set(SITUATIONS_DEFAULTS) - {"max_vehicles", "situation_observation"} <= set(config)
            assert selection.candidate_of({"spec": {"env_config": config}}) == spec.candidate
    # The registered defaults are the candidate they were last set from.
    assert selection.CANDIDATES["situations_crash"] == SITUATIONS_DEFAULTS


def test_the_selection_breaks_returns_down_by_the_episodes_situation():
    from benchmarks import scenario_selection as selection

    situations = selection.episode_situations(selection.CANDIDATES["situations"], 6)
    env = gym.make("LaneChangeSituations-v0", config=selection.CANDIDATES["situations"]).unwrapped
    for index, row in situations.iterrows():
        env.reset(seed=selection.SELECTION_SEED_START + index)
        assert row["start lane"] == env.snapshot().ego_lane
        assert (row["destination"] == "right turn") == (env.snapshot().ego_destination == RIGHT_TURN)
    config = {key: list(value) if isinstance(value, tuple) else value
              for key, value in selection.CANDIDATES["situations"].items()}  # as JSON stores it  # fmt: skip

    def result(method, returns, routes):
        episodes = [{"return": value, "route": route, "crashed": float(index == 1 and route < 0)}
                    for index, (value, route) in enumerate(zip(returns, routes, strict=True))]  # fmt: skip
        return {"spec": {"method": method, "env_config": config}, "test": episodes}

    returns = np.arange(6.0)
    results = [
        result("constant_left", -returns, [0.0] * 6),
        result("adherence_dqn", -2 * returns, [-90.0, -90.0, 0, 0, 0, 0]),  # missed turns; the second crashed
        result("adherence_dqn", -4 * returns, [0.0] * 6),
    ]
    text = selection.situation_table(results, "situations", "constant_left")
    frame = situations.assign(rule=-returns, learner=-3 * returns)  # the learner's two runs pooled
    for (destination, lane), group in frame.groupby(["destination", "start lane"]):
        line = next(line for line in text.splitlines() if line.startswith(f"| {destination} | {lane} |"))
        cells = line.strip("|").split("|")
        assert float(cells[2]) == pytest.approx(group["rule"].mean())
        assert float(cells[3]) == pytest.approx(group["learner"].mean())
        assert int(cells[4]) == len(group)
    missed_text, crashed_text = text.split("Missed turns (% of episodes):")[1].split("Crashes (% of episodes):")
    for table, episodes in ((missed_text, (0, 1)), (crashed_text, (1,))):
        for destination in set(situations.loc[list(episodes), "destination"]):
            line = next(line for line in table.splitlines() if line.startswith(f"| {destination} |"))
            in_it = sum(situations.loc[episode, "destination"] == destination for episode in episodes)
            share = 100 * in_it / (2 * int((situations["destination"] == destination).sum()))
            assert float(line.strip("|").split("|")[2]) == pytest.approx(share, abs=0.05), (table, destination)


def test_a_snapshots_situation_entries_are_the_vector_envs():
    # The SUMO env observes the situation of a snapshot; LaneChange-v0 of all its scenes at once (batch.py).
    env = gym.make("LaneChangeSituations-v0", config={"blocked_lane_probability": 1.0})
    observation, _ = env.reset(seed=3)
    lane_change = env.unwrapped
    for _ in range(30):
        entries = situation_observation(lane_change.snapshot(), lane_change.layout, lane_change.config.virtual_distance)
        assert np.array_equal(entries, observation[OBSERVATION_SIZE:])
        observation, _, terminated, truncated, _ = env.step(KEEP)
        if terminated or truncated:
            break
    assert observation[OBSERVATION_SIZE + 1] == -1.0  # the stopped vehicle is behind the ego by now
    env.close()


def test_the_selection_reports_the_planners_gain_over_the_best_rule_episode_by_episode():
    from scipy import stats as scipy_stats

    from benchmarks import scenario_selection as selection
    from benchmarks.runner.specs import PLANNER_METHODS

    config = {key: list(value) if isinstance(value, tuple) else value
              for key, value in selection.CANDIDATES["situations"].items()}  # as JSON stores it  # fmt: skip
    rule = -np.arange(10.0)
    gain = np.array([0.0, 0, 0, 0, 1, 2, 3, 0, 5, -1])

    def result(method, returns, crashes=()):
        episodes = [{"return": value, "crashed": float(index in crashes)} for index, value in enumerate(returns)]
        return {"spec": {"method": method, "env_config": config}, "test": episodes}

    assert selection.headroom_text([result("constant_left", rule)], "situations", "constant_left") == ""
    text = selection.headroom_text([result("constant_left", rule, crashes=(8, 9)),
                                    result(PLANNER_METHODS[0], rule + gain, crashes=(5, 8))],
                                   "situations", "constant_left")  # fmt: skip
    low, high = scipy_stats.t.interval(0.95, 9, gain.mean(), scipy_stats.sem(gain))
    assert f"**{gain.mean():+.2f}** [{low:+.2f}, {high:+.2f}]" in text
    assert "over 10 selection episodes" in text and "equal in 50% of them" in text
    # Episode 5 (gain 2) is the one crash of the planner's that the rule did not make: 0.2 of the mean gain.
    assert "crashed in 2 (the rule in 2), and the 1 where only the planner crashed make +0.20 of the mean" in text


def test_a_rule_default_run_scores_its_model_between_its_own_advice_and_the_rule():
    from benchmarks import scenario_selection as selection
    from benchmarks.runner.cache import inputs_fingerprint
    from benchmarks.runner.models import run
    from benchmarks.runner.specs import RULE_DEFAULT_MARGINS

    budget, config = selection.BUDGETS["tiny"], tuple(selection.CANDIDATES["situations_crash"].items())
    specs = {method: selection.CandidateRun("p", method, 0.5, 0, budget, METHODS[method], config, "situations_crash")
             for method in ("adherence_dqn_ttc_default", "adherence_dqn", "destination_outer_lane_ttc")}  # fmt: skip
    # A different method from its learner (the extra scores are in its result), whose cache key stays its own.
    assert inputs_fingerprint(specs["adherence_dqn_ttc_default"]) != inputs_fingerprint(specs["adherence_dqn"])
    result = run(specs["adherence_dqn_ttc_default"])
    uses = result["rule_default"]
    assert uses["rule"] == "destination_outer_lane_ttc"
    assert list(uses["margins"]) == [f"{margin:g}" for margin in RULE_DEFAULT_MARGINS]

    def returns(episodes):
        return [episode["return"] for episode in episodes]

    # At margin 0 the model's own advice (its Q-values have no ties); a margin above any Q gap gives the rule's.
    rule_returns = returns(run(specs["destination_outer_lane_ttc"])["test"])
    assert returns(uses["margins"]["0"]) == returns(result["test"])
    assert returns(uses["margins"]["1"]) == rule_returns
    assert len(uses["shielded"]) == budget.n_test_episodes
    # The report puts each use against the best rule.
    rule_return = float(np.mean(rule_returns))
    text = selection.rule_default_table([{**result, "spec": {**result["spec"], "env_config": dict(config)}}],
                                        "situations_crash", ("destination_outer_lane_ttc", rule_return))
    assert text.count("| AdherenceDQN") == 2 + len(RULE_DEFAULT_MARGINS)
    own = float(np.mean(returns(result["test"])))
    assert f"{own - rule_return:.2f}" in text.splitlines()[4]
