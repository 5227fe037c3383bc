"""The dynamic-compliance runs: reported by ``benchmarks.dynamic_compliance``, retrained by ``contextual_diagnosis``.

Both experiments build the same runs (the same cache files and models), so they are built here.

Drivers are set by LaneChange-v0's config key ``compliance``: ``contextual``, ``drift`` and, as a check,
``constant`` (the default driver).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from benchmarks.runner.specs import (
    PAPER_THETA,
    TINY_OVERRIDES,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)

#: driver -> the env config that makes it
DRIVERS: dict[str, tuple[tuple[str, Any], ...]] = {
    "contextual": (("compliance", "contextual"),),
    "drift": (("compliance", "drift"),),
    "constant": (),
}
TRAINED_METHODS = ("regular_dqn", "adherence_dqn", "adherence_dqn_contextual")
CONTEXTUAL, CONSTANT, REGULAR = "adherence_dqn_contextual", "adherence_dqn", "regular_dqn"


@dataclass(frozen=True)
class DynamicPreset:
    """The benchmark's runs: their budget and training seeds.

    :param budget: what each run does
    :param n_seeds: training seeds per method and driver
    :param first_seed: the training seeds are ``first_seed .. first_seed + n_seeds - 1``
    """

    budget: Budget
    n_seeds: int
    first_seed: int = 0


PRESETS = {
    # Training seeds and test episodes no earlier benchmark used (paper table: seeds 0-2, tests 3_000_000+; map:
    # seeds 100+, tests 4_000_000+).
    "full": DynamicPreset(Budget("tuned", 20_000, 50, 5, n_curve_points=4, test_seed_start=6_000_000), 5, 200),
    # Every kind of run, a few hundred steps each (gradient steps from step 50), for the test suite.
    "tiny": DynamicPreset(
        Budget("tuned", 150, 1, 1, curve_timesteps=(150,), overrides=TINY_OVERRIDES, test_seed_start=6_000_000), 2, 200
    ),
}


def cache_preset(preset_name: str) -> str:
    """The run-cache folder of a preset (apart from the other benchmarks' presets of the same name)."""
    return f"dynamic_compliance_{preset_name}"


def dynamic_specs(
    preset_name: str, drivers: Any = None, n_seeds: int | None = None, methods: Any = None
) -> list[RunSpec]:
    """The runs of a preset, or of the part of it given by ``drivers``, ``n_seeds`` and ``methods``.

    With them, each rule that needs no learning under each driver (one run each: no training seed).
    """
    preset = PRESETS[preset_name]
    folder = cache_preset(preset_name)
    seeds = range(preset.first_seed, preset.first_seed + (preset.n_seeds if n_seeds is None else n_seeds))
    specs = driver_alone_specs(folder, preset.budget)
    for driver in DRIVERS if drivers is None else drivers:
        for method in TRAINED_METHODS:
            specs += make_specs(folder, preset.budget, method, [PAPER_THETA], seeds, DRIVERS[driver])
        specs += rule_specs(folder, preset.budget, [PAPER_THETA], DRIVERS[driver])
    return [spec for spec in specs if methods is None or spec.method in methods]
