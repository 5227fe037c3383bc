"""What a benchmark run is: its budget, its method and the run spec that carries both (also to a remote worker)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

ENV_ID = "LaneChange-v0"
PAPER_THETA = 0.5
# Test episodes: seeds TEST_SEED_START + i. Never looked at while designing the scenario (whose checks used
# seeds 0.. and 1_000_000..) or choosing hyperparameters (validation seeds).
TEST_SEED_START = 3_000_000
VALIDATION_SEED_START = 2_000_000  # learning-curve episodes, disjoint from the test episodes
#: Algorithm kwargs of the test suite's few-hundred-step presets: with the zoo file's learning_starts (1000) no
#: learner would take a gradient step and every method would act alike; from step 50 at lr 1e-3 they learn.
TINY_OVERRIDES = (("learning_starts", 50), ("learning_rate", 1e-3))


@dataclass(frozen=True)
class Budget:
    """What one run does: its hyperparameter set, training steps and evaluation episodes.

    :param zoo_set: which ``zoo_configs/<set>/`` hyperparameters to use (a method may name its own)
    :param n_timesteps: training steps (None: the zoo file's ``n_timesteps``)
    :param n_test_episodes: test episodes of the final evaluation
    :param n_validation_episodes: validation episodes per learning-curve point
    :param n_curve_points: learning-curve points evenly spaced over the budget (when ``curve_timesteps`` is empty)
    :param curve_timesteps: the step counts of the learning-curve points
    :param overrides: (key, value) pairs replacing the zoo file's algorithm kwargs
    :param test_seed_start: the test episodes are seeds ``test_seed_start + i``
    :param validation_seed_start: the learning-curve episodes are seeds ``validation_seed_start + i``
    :param env_id: the registered env the runs train and are evaluated in (its section of the zoo file); in the
        cache key only where it is not ``LaneChange-v0``
    :param keep_best: the final model is the learning-curve point with the highest mean validation return, not the
        last (rl-zoo's ``best_model``; the test episodes are never the curve's); in the cache key only where set
    """

    zoo_set: str
    n_timesteps: int | None
    n_test_episodes: int
    n_validation_episodes: int
    n_curve_points: int = 0
    curve_timesteps: tuple[int, ...] = ()
    overrides: tuple[tuple[str, Any], ...] = ()
    test_seed_start: int = TEST_SEED_START
    validation_seed_start: int = VALIDATION_SEED_START
    env_id: str = field(default=ENV_ID, repr=False)
    keep_best: bool = field(default=False, repr=False)

    def curve(self, n_timesteps: int) -> tuple[int, ...]:
        """The learning-curve step counts of a run of ``n_timesteps``."""
        if self.curve_timesteps:
            return self.curve_timesteps
        interval = max(1, n_timesteps // max(1, self.n_curve_points))
        return tuple(range(interval, n_timesteps + 1, interval))

    @property
    def test_seeds(self) -> range:
        """The seeds of the test episodes."""
        return range(self.test_seed_start, self.test_seed_start + self.n_test_episodes)

    @property
    def validation_seeds(self) -> range:
        """The seeds of the validation episodes (of each learning-curve point)."""
        return range(self.validation_seed_start, self.validation_seed_start + self.n_validation_episodes)


@dataclass(frozen=True)
class Method:
    """A compared method.

    :param label: name in tables and plots
    :param algo: zoo algorithm (``dqn`` or ``adherence_dqn``); None for the driver alone
    :param fixed_theta: AdherenceDQN's theta: None = estimated online, ``"true"`` = the env's true theta
    :param zoo_set: its own ``zoo_configs/<set>/`` (None: the budget's)
    :param initial_theta: AdherenceDQN's estimate before any informative step (None: the algorithm's default)
    :param overrides: (key, value) pairs replacing the zoo file's algorithm kwargs for this method (after the
        budget's); in the cache key only where set (see :func:`~benchmarks.runner.cache.inputs_fingerprint`)
    :param recommender: a recommender that needs no learning (a key of
        :data:`~sb3_adherence.envs.lane_change.recommenders.RULES`, ``algo`` None), followed with probability
        theta; in the cache key only where set
    :param rollouts: with ``recommender``, not the rule itself but the simulator's rollout planner on it
        (:class:`~sb3_adherence.envs.lane_change.planner.RolloutPlanner`), this many rollouts per recommendation:
        a reference for what advice can gain, never a rule that needs no learning; in the cache key only where set
    :param rollout_standard_errors: with ``rollouts``, the planner leaves the rule only for a gain of more than this
        many standard errors (its ``min_standard_errors``); in the cache key only where set
    :param default_rule: a learned method whose runs also score, on their test episodes, two uses of the trained
        model with this rule (a key of ``RULES``): the rule's advice unless the model's Q-value of another action
        exceeds the rule's by more than a margin (each of :data:`RULE_DEFAULT_MARGINS`), and the model's own advice
        with its changes that the rule's time-to-collision check refuses replaced by keep; their test stays the
        model's own advice; in the cache key only where set
    :param rule_margin: with ``default_rule``, the runs' test is instead one use of the model: the rule's advice
        unless another action (that the rule's time-to-collision check allows, see ``ttc_checked``) has a Q-value
        higher by more than this (no other use is scored); in the cache key only where set
    :param route_kept: with ``rule_margin``, leave the rule also only for an action that adds no lane change to
        those still to make to the destination's lanes; in the cache key only where set
    :param ttc_checked: with ``rule_margin``, leave the rule only for an action the rule's time-to-collision check
        allows (False: for any action whose Q-value is higher by the margin); in the cache key only where False
    :param env_config: (key, value) pairs of the env's ``config`` that this method's runs add to the spec's (e.g. a
        key the algorithm reads from the step infos); in the cache key only where set
    :param route_potential: train on rewards with the missed-turn detour's potential-based shaping
        (:class:`~sb3_adherence.envs.lane_change.shaping.RoutePotentialShaping`; LaneChangeSituations-v0 only); the
        evaluations score the env's own reward; in the cache key only where set
    """

    label: str
    algo: str | None
    fixed_theta: float | str | None = None
    zoo_set: str | None = None
    initial_theta: float | None = None
    overrides: tuple[tuple[str, Any], ...] = field(default=(), repr=False)
    recommender: str | None = field(default=None, repr=False)
    rollouts: int = field(default=0, repr=False)
    rollout_standard_errors: float = field(default=0.0, repr=False)
    default_rule: str | None = field(default=None, repr=False)
    rule_margin: float | None = field(default=None, repr=False)
    env_config: tuple[tuple[str, Any], ...] = field(default=(), repr=False)
    route_potential: bool = field(default=False, repr=False)
    route_kept: bool = field(default=False, repr=False)
    ttc_checked: bool = field(default=True, repr=False)

    def __post_init__(self) -> None:
        # Above 0: at 0 the advice is the model's own under the check (the shield of benchmarks.variants), and the
        # cache key, which leaves out unset (falsy) fields, could not tell it from no margin.
        if self.rule_margin is not None and (self.default_rule is None or not self.rule_margin > 0):
            raise ValueError(f"Method {self.label!r}: rule_margin {self.rule_margin!r} needs a default_rule and a "
                             "margin above 0 (in the model's Q-value units).")  # fmt: skip
        for restriction in ("route_kept", "ttc_checked"):
            if getattr(self, restriction) != getattr(Method, restriction) and self.rule_margin is None:
                raise ValueError(f"Method {self.label!r}: {restriction} decides the deviations from a rule: it needs "
                                 "a rule_margin (and a default_rule).")  # fmt: skip


#: The recommenders that need no learning (the keys of
#: :data:`~sb3_adherence.envs.lane_change.recommenders.RULES`, named here so that this module imports no env):
#: constant advice, then the scenario check's scripted recommenders.
RULE_METHODS = (
    "constant_left",
    "constant_keep",
    "constant_right",
    "leave_merge_lane_early",
    "fastest_straight_lane",
    "stay_in_straight_lanes",
)
#: The scripted recommenders of LaneChangeSituations-v0 (keys of ``recommenders.SITUATION_RECOMMENDERS``): they read
#: the ego's destination and the stopped vehicle, so they are run in that scenario only (not in every preset).
SITUATION_RULE_METHODS = (
    "go_to_destination_lanes",
    "avoid_blocked_lane",
    "fastest_destination_lane",
    "destination_lanes_late",
    "destination_outer_lane",
    "destination_outer_lane_ttc",
)

#: The margins of a ``default_rule`` method's rule-default advice, in units of the model's Q-values (the discounted
#: return of the rewards it trained on: divided by their running scale where the zoo file normalizes them); at 0 the
#: advice is the model's own but for ties, as the margin grows it becomes the rule's.
RULE_DEFAULT_MARGINS = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0)

#: The rollout planners (:class:`~sb3_adherence.envs.lane_change.planner.RolloutPlanner`) on a rule: they use the
#: true simulator, so they are a reference for the scenario's headroom over that rule, not one of the rules.
PLANNER_METHODS = (
    "rollout_destination_outer_lane",
    "careful_rollout_destination_outer_lane",
    "careful_rollout_destination_outer_lane_ttc",
)

#: AdherenceDQN valuing the best rule of the situations from its own drives with random deviations (exploration
#: around it), tested as the rule unless another action its 1 s check allows is worth 0.3 more (docs/situations.md).
_REFERENCE_CHECKED = Method(
    "AdherenceDQN (estimated theta), exploring around destination_outer_lane_ttc and following it unless its value "
    "says otherwise", "adherence_dqn", overrides=(("next_recommendation", "reference"), ("exploration", "reference")),
    env_config=(("reference_recommender", "destination_outer_lane_ttc"),),
    default_rule="destination_outer_lane_ttc", rule_margin=0.3,
)

METHODS: dict[str, Method] = {
    "baseline": Method("Baseline", None),
    "regular_dqn": Method("Regular DQN", "dqn"),
    "full_compliance_dqn": Method("Full-compliance DQN", "adherence_dqn", 1.0),
    "adherence_dqn_oracle": Method("AdherenceDQN (oracle theta)", "adherence_dqn", "true"),
    "adherence_dqn": Method("AdherenceDQN (estimated theta)", "adherence_dqn"),
    # Of the adherence map (benchmarks.adherence_map):
    "regular_dqn_paper_hp": Method("Regular DQN (paper hyperparameters)", "dqn", zoo_set="paper"),
    "adherence_dqn_paper_hp": Method("AdherenceDQN (paper hyperparameters)", "adherence_dqn", zoo_set="paper"),
    "adherence_dqn_initial_theta_0.9": Method("AdherenceDQN (theta_hat from 0.9)", "adherence_dqn", initial_theta=0.9),
    # Of the algorithm variants (benchmarks.algorithm_variants): double Q for both, exploration for AdherenceDQN.
    "regular_dqn_double": Method("Regular DQN (double Q)", "dqn", overrides=(("double_q", True),)),
    "adherence_dqn_double": Method("AdherenceDQN (double Q)", "adherence_dqn", overrides=(("double_q", True),)),
    # N-step returns (docs/algorithm.md) for both: reward that reaches back three decisions in one update.
    "regular_dqn_n_step": Method("Regular DQN (3-step returns)", "dqn", overrides=(("n_steps", 3),)),
    "adherence_dqn_n_step": Method("AdherenceDQN (3-step returns)", "adherence_dqn", overrides=(("n_steps", 3),)),
    # Batches of 256 transitions, not 64: a quarter of the gradient's variance at the same learning rate (situations).
    "regular_dqn_batch_256": Method("Regular DQN (batches of 256)", "dqn", overrides=(("batch_size", 256),)),
    "adherence_dqn_batch_256": Method("AdherenceDQN (batches of 256)", "adherence_dqn",
                                      overrides=(("batch_size", 256),)),
    # No recommended change toward a leader reached within 1 s (the best rule's check), in training and in tests.
    "adherence_dqn_ttc_shield": Method("AdherenceDQN (1 s shield)", "adherence_dqn",
                                       overrides=(("shield_time_to_collision", 1.0),)),
    # The 1 s shield, and the situation said relative to the ego's lane (zoo_configs/situations_relative/).
    "adherence_dqn_shield_relative": Method("AdherenceDQN (1 s shield, relative situation)", "adherence_dqn",
                                            zoo_set="situations_relative",
                                            overrides=(("shield_time_to_collision", 1.0),)),
    # The 1 s shield, and no recommended change away from the destination's lanes (situations).
    "adherence_dqn_shield_destination": Method("AdherenceDQN (1 s shield, keeps to the destination)", "adherence_dqn",
                                               overrides=(("shield_time_to_collision", 1.0),
                                                          ("keep_to_destination", True))),
    # The squared TD error, not Huber's: its Q is the mean of the targets, rare large costs included (situations).
    "adherence_dqn_mse": Method("AdherenceDQN (squared TD error)", "adherence_dqn", overrides=(("td_loss", "mse"),)),
    # The missed-turn detour's potential-based shaping (situations): a change toward the destination pays at once.
    "regular_dqn_route_potential": Method("Regular DQN (route potential)", "dqn", route_potential=True),
    "adherence_dqn_route_potential": Method("AdherenceDQN (route potential)", "adherence_dqn", route_potential=True),
    "adherence_dqn_informative_exploration": Method(
        "AdherenceDQN (informative exploration)", "adherence_dqn", overrides=(("exploration", "informative"),)
    ),
    # Of the dynamic-compliance benchmark (benchmarks.dynamic_compliance):
    "adherence_dqn_contextual": Method(
        "AdherenceDQN (contextual theta)", "adherence_dqn", overrides=(("compliance_model", "contextual"),)
    ),
    # Of the scenario selection: the trained model over the best rule of the situations (docs/situations.md).
    "adherence_dqn_ttc_default": Method("AdherenceDQN (estimated theta), also over destination_outer_lane_ttc",
                                        "adherence_dqn", default_rule="destination_outer_lane_ttc"),
    "regular_dqn_ttc_default": Method("Regular DQN, also over destination_outer_lane_ttc", "dqn",
                                      default_rule="destination_outer_lane_ttc"),
    # The value of following the best rule, improved on by acting greedily (benchmarks.variants, docs/situations.md).
    "adherence_dqn_ttc_target": Method(
        "AdherenceDQN (estimated theta), valuing destination_outer_lane_ttc's advice", "adherence_dqn",
        overrides=(("next_recommendation", "reference"),),
        env_config=(("reference_recommender", "destination_outer_lane_ttc"),),
    ),
    # That value as the judge of leaving the rule: the rule unless another action's value is higher by a margin.
    "adherence_dqn_ttc_target_default": Method(
        "AdherenceDQN (estimated theta), valuing destination_outer_lane_ttc's advice, also over it", "adherence_dqn",
        overrides=(("next_recommendation", "reference"),),
        env_config=(("reference_recommender", "destination_outer_lane_ttc"),),
        default_rule="destination_outer_lane_ttc",
    ),
    # The same model, its test the rule unless another action the rule's 1 s check allows is worth 0.3 more.
    "adherence_dqn_ttc_target_checked": Method(
        "AdherenceDQN (estimated theta), following destination_outer_lane_ttc unless its value says otherwise",
        "adherence_dqn", overrides=(("next_recommendation", "reference"),),
        env_config=(("reference_recommender", "destination_outer_lane_ttc"),),
        default_rule="destination_outer_lane_ttc", rule_margin=0.3,
    ),
    # The same use, the rule's value learnt from the rule's own drives with random deviations (exploration around it).
    "adherence_dqn_ttc_reference_checked": _REFERENCE_CHECKED,
    # The same model, its deviations also never adding a change to those still to make to the destination's lanes.
    "adherence_dqn_ttc_reference_route_kept": replace(
        _REFERENCE_CHECKED, label=_REFERENCE_CHECKED.label + ", never away from the destination's lanes",
        route_kept=True),
    # The same model, its deviations also those the rule's 1 s check forbids (session 49: where the values' gaps
    # agree with the planner most, benchmarks.value_diagnosis).
    "adherence_dqn_ttc_reference_unchecked": replace(
        _REFERENCE_CHECKED, label=_REFERENCE_CHECKED.label + ", also where its 1 s check forbids",
        ttc_checked=False),
    # No training: evaluated like the driver alone, but at each theta (the driver follows them with probability theta).
    **{name: Method(f"Rule: {name}", None, recommender=name) for name in RULE_METHODS + SITUATION_RULE_METHODS},
    "rollout_destination_outer_lane": Method(
        "Planner: destination_outer_lane improved by 8 rollouts (true simulator)", None,
        recommender="destination_outer_lane", rollouts=8,
    ),
    **{f"careful_rollout_{rule}": Method(
        f"Planner: {rule} left only for a gain of 2 standard errors in 12 rollouts (true simulator)",
        None, recommender=rule, rollouts=12, rollout_standard_errors=2.0,
    ) for rule in ("destination_outer_lane", "destination_outer_lane_ttc")},
}


@dataclass(frozen=True)
class RunSpec:
    """One training-and-evaluation run; it carries everything a run needs (also on a remote worker).

    :param preset: name of the preset (the cache folder)
    :param method: name of the method
    :param theta: the env's true compliance
    :param seed: training seed
    :param budget: what the run does
    :param definition: the method
    :param env_config: (key, value) pairs of the env's ``config`` (e.g. its compliance model); default: the zoo
        file's env
    """

    preset: str
    method: str
    theta: float
    seed: int
    budget: Budget = field(compare=False)
    definition: Method = field(compare=False)
    env_config: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        """File name of the cached result (the env config's values in it, so that each env has its own)."""
        config = "".join(f"_{key}-{value}" for key, value in self.env_config)
        return f"{self.method}_theta{self.theta:g}{config}_seed{self.seed}"

    @property
    def zoo_set(self) -> str:
        """The hyperparameter set the run uses."""
        return self.definition.zoo_set or self.budget.zoo_set

    def execute(self) -> dict[str, Any]:
        """Do the run (:func:`~benchmarks.runner.models.run`); a kind of run with other stages overrides this.

        (E.g. those of ``benchmarks.structural_edge``.)
        """
        from benchmarks.runner.models import run  # the model factory imports this module

        return run(self)

    def stage_inputs(self) -> tuple[Any, ...]:
        """What else decides the result of a kind of run that overrides :meth:`execute` (in its cache key)."""
        return ()


def make_specs(
    preset: str, budget: Budget, method: str, thetas: Any, seeds: Any, env_config: tuple[tuple[str, Any], ...] = ()
) -> list[RunSpec]:
    """The runs of ``method`` (a key of :data:`METHODS`) at each theta and seed, in the env with ``env_config``."""
    return [
        RunSpec(preset, method, float(t), int(s), budget, METHODS[method], tuple(env_config))
        for t in thetas
        for s in seeds
    ]


def driver_alone_specs(preset: str, budget: Budget) -> list[RunSpec]:
    """The driver alone's run: it ignores every recommendation, so one run with no training seed serves every theta."""
    return make_specs(preset, budget, "baseline", [PAPER_THETA], [0])


def rule_specs(
    preset: str,
    budget: Budget,
    thetas: Any,
    env_config: tuple[tuple[str, Any], ...] = (),
    rules: tuple[str, ...] = RULE_METHODS,
) -> list[RunSpec]:
    """The runs of the recommenders that need no learning at each theta: one run each (no training, seed 0).

    :param env_config: the env config the runs meet (as in :func:`make_specs`)
    :param rules: which of them (names of :data:`RULE_METHODS` and :data:`SITUATION_RULE_METHODS`)
    """
    return [spec for rule in rules for spec in make_specs(preset, budget, rule, thetas, [0], env_config)]


#: The adherence map's budget (``benchmarks.adherence_map``), also that of the algorithm variants, which reuse the
#: map's runs. Test episodes that no earlier result used (the paper table's are 3_000_000+).
MAP_BUDGET = Budget(
    "tuned", 40_000, 100, 20, curve_timesteps=(2_500, 5_000, 10_000, 20_000, 40_000), test_seed_start=4_000_000
)
#: Every kind of run of a benchmark, a few hundred steps each, for the test suite.
TINY_BUDGET = Budget("tuned", 200, 2, 1, curve_timesteps=(100, 200), overrides=TINY_OVERRIDES)
