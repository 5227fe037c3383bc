"""The structural edge's presets and their runs."""

from __future__ import annotations

from dataclasses import dataclass

from benchmarks.runner.specs import (
    METHODS,
    PAPER_THETA,
    TINY_BUDGET,
    Budget,
    RunSpec,
    driver_alone_specs,
    make_specs,
    rule_specs,
)
from benchmarks.structural_edge.stages import OFFLINE_METHOD, OfflineSpec, TransferSpec


@dataclass(frozen=True)
class EdgePreset:
    """The two benchmarks' runs.

    :param budget: every online training (from scratch, pretraining, fine-tuning): steps, curve points, episodes
    :param n_seeds: training seeds per method
    :param first_seed: training seeds ``first_seed .. first_seed + n_seeds - 1``
    :param new_thetas: the new drivers' compliance levels (pretraining at ``PAPER_THETA``)
    :param n_drives: recorded drives of the driver alone per training seed
    :param offline_gradient_steps: the offline learning-curve points (gradient steps); the last is the total
    :param conservative_weights: the CQL weights tried offline (one is chosen on validation episodes)
    """

    budget: Budget
    n_seeds: int
    first_seed: int
    new_thetas: tuple[float, ...]
    n_drives: int
    offline_gradient_steps: tuple[int, ...]
    conservative_weights: tuple[float, ...]


PRESETS = {
    # 500 drives of ~40 decisions: about the 20k transitions of the online budget.
    "full": EdgePreset(
        Budget("tuned", 20_000, 100, 20, curve_timesteps=(2_500, 5_000, 10_000, 20_000), test_seed_start=5_000_000),
        5,
        300,
        (0.2, 0.8),
        500,
        (5_000, 10_000, 20_000),
        (0.0, 0.1, 1.0),
    ),
    "tiny": EdgePreset(TINY_BUDGET, 2, 0, (0.2,), 3, (50, 100), (0.0, 1.0)),
}


def cache_preset(preset_name: str) -> str:
    """The cache folder of a preset (apart from the other benchmarks' presets of the same name)."""
    return f"structural_edge_{preset_name}"


def transfer_specs(preset_name: str) -> list[RunSpec]:
    """The driver alone, the pretrained-then-transferred runs and the from-scratch runs on the new drivers.

    With them, the rules that need no learning at each new driver's theta and at the pretraining (and offline) theta.
    """
    preset, folder = PRESETS[preset_name], cache_preset(preset_name)
    seeds = range(preset.first_seed, preset.first_seed + preset.n_seeds)
    specs = driver_alone_specs(folder, preset.budget)
    for method in ("regular_dqn", "adherence_dqn"):
        specs += [
            TransferSpec(folder, method, PAPER_THETA, seed, preset.budget, METHODS[method],
                         new_thetas=preset.new_thetas)
            for seed in seeds
        ]  # fmt: skip
        specs += make_specs(folder, preset.budget, method, preset.new_thetas, seeds)
    return specs + rule_specs(folder, preset.budget, (*preset.new_thetas, PAPER_THETA))


def offline_specs(preset_name: str, conservative_weights: tuple[float, ...], fine_tune: bool) -> list[RunSpec]:
    """The offline runs at each CQL weight, with or without online fine-tuning afterwards."""
    preset, folder = PRESETS[preset_name], cache_preset(preset_name)
    return [
        OfflineSpec(folder, "adherence_dqn_offline", PAPER_THETA, seed, preset.budget, OFFLINE_METHOD,
                    n_drives=preset.n_drives, gradient_steps=preset.offline_gradient_steps,
                    conservative_weight=weight, fine_tune=fine_tune)
        for weight in conservative_weights
        for seed in range(preset.first_seed, preset.first_seed + preset.n_seeds)
    ]  # fmt: skip
