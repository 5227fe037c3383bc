"""benchmarks.sumo_comparison's runs: one cache file each, SUMO's runs marked, the transfer's budgets in its key."""

import dataclasses

from benchmarks.runner.cache import cache_path, inputs_fingerprint
from benchmarks.sumo_comparison import PRESETS, SUMO_CONFIG, SUMO_ENV_ID, SimulatorTransferSpec, sumo_specs


def test_every_run_has_its_own_cache_file_and_sumo_runs_are_marked():
    specs = sumo_specs("full")
    paths = [cache_path(spec, "cache") for spec in specs]
    assert len(set(paths)) == len(paths) == 34  # 2 x 7 untrained, 2 learners x 5 seeds x (scratch, transfer)
    for spec in specs:
        in_sumo = spec.budget.env_id == SUMO_ENV_ID
        assert (spec.env_config == SUMO_CONFIG) == in_sumo or isinstance(spec, SimulatorTransferSpec)
    assert {spec.budget.test_seeds for spec in specs} == {PRESETS["full"].sumo.test_seeds}


def test_the_transfer_runs_sumo_budget_is_in_its_cache_key():
    spec = next(spec for spec in sumo_specs("tiny") if isinstance(spec, SimulatorTransferSpec))
    longer = dataclasses.replace(spec, sumo=dataclasses.replace(spec.sumo, n_timesteps=300))
    assert inputs_fingerprint(spec) != inputs_fingerprint(longer)


def test_halting_vehicles_counts_the_approachs_freeway_lanes_only():
    import numpy as np

    from benchmarks.sumo_comparison import halting_vehicles
    from sb3_adherence.envs.lane_change.logic import TrafficSnapshot

    snapshot = TrafficSnapshot(
        positions=np.array([0.0, 50.0, 100.0, 150.0, 310.0, -10.0, 299.0]),
        speeds=np.array([0.0, 0.05, 0.2, 0.0, 0.0, 0.0, 0.09]),
        lanes=np.array([0, 1, 2, -1, 3, 0, 3]),  # the entrance lane, past the stop line and behind the start: out
        destinations=np.zeros(7, dtype=np.int64),
    )
    assert halting_vehicles(snapshot, 300.0) == 3


def test_queue_measure_in_sumo_agrees_with_sumos_own_halting_count():
    import gymnasium as gym
    import numpy as np

    from benchmarks.sumo_comparison import QueueMeasure, halting_vehicles
    from sb3_adherence.envs.sumo import town06

    env = QueueMeasure(gym.make(SUMO_ENV_ID, theta=0.0))
    env.reset(seed=8_000_000)
    last_edge_start = town06.STRAIGHT_EDGES[-1][1] - town06.X_START  # where -19 begins on the approach [m]
    queued, done, info = [], False, {}
    while not done:
        *_, terminated, truncated, info = env.step(1)
        done = terminated or truncated
        sumo, snapshot = env.unwrapped._simulation.api, env.unwrapped.snapshot()
        on_last_edge = snapshot.positions >= last_edge_start
        ours = halting_vehicles(
            dataclasses.replace(snapshot, speeds=np.where(on_last_edge, snapshot.speeds, 1.0)), 300.0
        )  # fmt: skip
        if not done:
            theirs = sum(sumo.lane.getLastStepHaltingNumber(f"-19_{lane}") for lane in range(town06.N_LANES))
            assert ours == theirs
            queued.append(ours)
    env.close()
    assert max(queued) >= 2  # the signal holds a queue on -19
    assert info["queue_max"] >= max(queued) and 0 < info["queue_mean"] <= info["queue_max"]
    assert info["ego_halting_s"] % 1.0 == 0.0 and info["ego_halting_s"] <= info["travel_time"]


def test_the_runner_runs_a_rule_in_the_sumo_situations_env():
    from benchmarks.runner.models import run
    from benchmarks.runner.specs import Budget, rule_specs

    budget = Budget("sumo_situations", 0, 2, 1, env_id="LaneChangeSumoSituations-v0", test_seed_start=8_000_000)
    (spec,) = rule_specs("sumo_situations_test", budget, [0.5], rules=("avoid_blocked_lane",))
    result = run(spec)
    assert len(result["test"]) == 2
    assert all("route" in episode for episode in result["test"])  # the detour term of the situations' reward
