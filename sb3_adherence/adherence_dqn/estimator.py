"""Online estimate of the compliance level theta: how often the human executes the recommendation."""

from __future__ import annotations

import numpy as np

from sb3_adherence.contract import check_theta

THETA_ESTIMATORS = ("informative", "paper")


class ComplianceEstimator:
    """Running estimate of theta from (recommended, baseline, executed) actions.

    ``"informative"`` (default) counts only the steps where the recommendation differs from the human's
    own choice: there ``executed == recommended`` happens exactly when the human
    complied, so the running mean is unbiased. When the two coincide the step says nothing about compliance
    and is not counted.

    ``"paper"`` is the estimator of Sun et al. (2025): every step counts with ``Y = [executed == recommended]``.
    It is biased upward by ``(1 - theta) * P(recommended == baseline)``.

    With ``forgetting < 1`` older counted steps are down-weighted geometrically (weight ``forgetting**age``),
    so the estimate tracks a compliance level that drifts; its effective window is ``1 / (1 - forgetting)``
    counted steps.

    :param mode: ``"informative"`` or ``"paper"``
    :param forgetting: weight kept by the past at each counted step, in (0, 1]; 1 is the plain running mean
    :param initial_theta: the estimate before any step was counted
    """

    def __init__(self, mode: str = "informative", forgetting: float = 1.0, initial_theta: float = 0.5) -> None:
        if mode not in THETA_ESTIMATORS:
            raise ValueError(f"theta_estimator must be one of {THETA_ESTIMATORS}, got {mode!r}.")
        if not 0.0 < float(forgetting) <= 1.0:
            raise ValueError(f"theta_forgetting must be in (0, 1] (1 = no forgetting), got {forgetting!r}.")
        self.mode = mode
        self.forgetting = float(forgetting)
        self.initial_theta = check_theta(initial_theta, "initial_theta")
        self.reset()

    def reset(self, initial_theta: float | None = None) -> None:
        """Forget every counted step (e.g. for another human), keeping the mode and the forgetting factor.

        :param initial_theta: the new estimate before any step is counted; ``None`` keeps the current one
        """
        if initial_theta is not None:
            self.initial_theta = check_theta(initial_theta, "initial_theta")
        # Weighted counts of complied and counted steps (weights decay with ``forgetting``).
        self.complied_weight = 0.0
        self.counted_weight = 0.0
        # Plain totals over all steps, for monitoring.
        self.n_steps = 0
        self.n_informative = 0
        self.n_executed_recommended = 0

    @property
    def theta_hat(self) -> float:
        """The current estimate of theta."""
        if self.counted_weight == 0.0:
            return self.initial_theta
        return self.complied_weight / self.counted_weight

    @property
    def observed_compliance_rate(self) -> float:
        """Fraction of all steps where the executed action was the recommended one (NaN before any step)."""
        return self.n_executed_recommended / self.n_steps if self.n_steps else float("nan")

    @property
    def disagreement_rate(self) -> float:
        """Fraction of all steps where the recommendation differed from the human's own choice."""
        return self.n_informative / self.n_steps if self.n_steps else float("nan")

    def update(self, recommended: np.ndarray, baseline: np.ndarray, executed: np.ndarray) -> None:
        """Count a batch of steps (one per environment, in order).

        :param recommended: recommended actions
        :param baseline: the human's own choices at the same states
        :param executed: the executed actions
        """
        # Called at every training step with a few envs: a loop over Python ints is faster than numpy here.
        steps = zip(*(np.asarray(a).reshape(-1).tolist() for a in (recommended, baseline, executed)), strict=True)
        count_all = self.mode == "paper"
        for recommended_action, baseline_action, executed_action in steps:
            followed = executed_action == recommended_action
            informative = recommended_action != baseline_action
            if informative or count_all:
                self.complied_weight = self.forgetting * self.complied_weight + float(followed)
                self.counted_weight = self.forgetting * self.counted_weight + 1.0
            self.n_steps += 1
            self.n_informative += informative
            self.n_executed_recommended += followed
