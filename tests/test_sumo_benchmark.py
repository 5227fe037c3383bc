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
