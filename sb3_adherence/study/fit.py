"""Fitting a person: their own policy p(b | x), their compliance theta and theta(x, u), with bootstrap CIs.

The model of a decision in an advice block (recommendation ``u`` at situation ``x``, the person's action ``a``):
with probability theta(x, u) the person executes ``u``, otherwise a draw from their own policy p(b | x), so

    P(a | x, u) = theta(x, u) [a = u] + (1 - theta(x, u)) p(a | x).

- **Own policy** (:class:`OwnPolicy`): p(b | x) from the blocks without advice, the empirical distribution of the
  person's actions in each situation cell (:func:`situation_cells`: the ego's speed in 5 km/h bins and which
  changes the road allows, what the paper's driver decides on), smoothed toward the person's overall action
  frequencies with one pseudo-decision (a cell seen once is mostly its one decision; an unseen cell is the
  overall frequencies).
- **Constant theta**: the maximum-likelihood theta in [0, 1] (``scipy.optimize.minimize_scalar``).
- **Contextual theta(x, u)**: a logistic model, ``sigmoid(w . f(x, u))`` with the features of
  :data:`CONTEXT_FEATURES` (a change or keep, the ego's speed, whether the road allows the recommended move),
  fitted by maximum likelihood (``scipy.optimize.minimize``).
- **Bootstrap CIs** (``scipy.stats.bootstrap``, percentile): resampling episodes (the advice and the no-advice
  episodes each with replacement, p(b | x) refitted each time), or participants for a group.
- **Likelihood ratio**: 2 (log L contextual - log L constant) against chi-square with (features - 1) degrees of
  freedom (``scipy.stats.chi2``).

Only decisions where the recommendation differs from what the person might do anyway carry information on theta;
:attr:`ComplianceFit.n_decisions` counts all advice decisions, :attr:`ComplianceFit.n_informative` those whose
recommendation differs from the person's most likely own action in that situation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, N_ACTIONS, RIGHT

SPEED_BIN_KMH = 5.0
#: Speed bins above this fall into one (the speed limit is 55 km/h by default).
MAX_SPEED_BIN = 20
SMOOTHING = 1.0  # pseudo-decisions at the overall frequencies, per cell
CONTEXT_FEATURES = ("intercept", "change", "ego_speed_per_50kmh", "move_allowed")
EPSILON = 1e-9


def situation_cells(decisions: Any) -> np.ndarray:
    """The situation cell of each decision: (speed bin, left allowed, right allowed) as one integer.

    :param decisions: a DataFrame (or a mapping of arrays) with the columns of :data:`~.driving.SITUATION_FIELDS`
    :return: the cells, int64
    """
    speed_bin = np.minimum(np.floor(np.asarray(decisions["ego_speed_kmh"], float) / SPEED_BIN_KMH), MAX_SPEED_BIN)
    left, right = np.asarray(decisions["allowed_left"], bool), np.asarray(decisions["allowed_right"], bool)
    return speed_bin.astype(np.int64) * 4 + left * 2 + right


@dataclass(frozen=True)
class OwnPolicy:
    """A person's own policy p(b | x): smoothed action frequencies per situation cell.

    :param cell_probs: {cell: probabilities over (left, keep, right)}
    :param overall: the overall action frequencies (unseen cells)
    """

    cell_probs: dict[int, np.ndarray]
    overall: np.ndarray

    @classmethod
    def fit(cls, cells: np.ndarray, actions: np.ndarray) -> OwnPolicy:
        """Fit from decisions without advice.

        :param cells: their situation cells
        :param actions: the person's actions
        :return: the policy
        """
        if len(actions) == 0:
            raise ValueError("No decisions without advice: the own policy p(b | x) needs a block with advice: none.")
        overall = (np.bincount(actions, minlength=N_ACTIONS) + SMOOTHING / N_ACTIONS) / (len(actions) + SMOOTHING)
        cell_probs = {}
        for cell in np.unique(cells):
            counts = np.bincount(actions[cells == cell], minlength=N_ACTIONS)
            cell_probs[int(cell)] = (counts + SMOOTHING * overall) / (counts.sum() + SMOOTHING)
        return cls(cell_probs, overall)

    def probs(self, cells: np.ndarray) -> np.ndarray:
        """p(. | x) for each cell, shape (n, 3)."""
        return np.array([self.cell_probs.get(int(cell), self.overall) for cell in cells]).reshape(-1, N_ACTIONS)


def context_features(decisions: Any) -> np.ndarray:
    """The features f(x, u) of :data:`CONTEXT_FEATURES` for decisions with a recommendation, shape (n, 4)."""
    u = np.asarray(decisions["recommendation"], np.int64)
    left, right = np.asarray(decisions["allowed_left"], bool), np.asarray(decisions["allowed_right"], bool)
    allowed = np.where(u == LEFT, left, np.where(u == RIGHT, right, True))
    speed = np.asarray(decisions["ego_speed_kmh"], float) / 50.0
    return np.column_stack([np.ones(len(u)), (u != KEEP).astype(float), speed, allowed.astype(float)])


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def mixture_log_likelihood(theta: Any, followed: np.ndarray, own_probability: np.ndarray) -> float:
    """Log L of "the recommendation with probability theta, otherwise a draw from p(b | x)".

    :param theta: theta per decision (or one for all)
    :param followed: whether each action equals the recommendation
    :param own_probability: p(a | x) of each action under the own policy
    :return: the log-likelihood
    """
    return float(np.sum(np.log(theta * followed + (1.0 - theta) * own_probability + EPSILON)))


@dataclass(frozen=True)
class _Rows:
    """The arrays the fits read, for a set of decisions."""

    alone_cells: np.ndarray
    alone_actions: np.ndarray
    advice_cells: np.ndarray
    advice_actions: np.ndarray
    recommendations: np.ndarray
    followed: np.ndarray
    features: np.ndarray

    @classmethod
    def of(cls, decisions: Any) -> _Rows:
        alone = decisions[decisions["recommendation"].isna()]
        advice = decisions[decisions["recommendation"].notna()]
        return cls(
            situation_cells(alone), alone["action"].to_numpy(np.int64), situation_cells(advice),
            advice["action"].to_numpy(np.int64), advice["recommendation"].to_numpy(np.int64),
            (advice["action"].to_numpy(np.int64) == advice["recommendation"].to_numpy(np.int64)).astype(float),
            context_features(advice),
        )  # fmt: skip

    @classmethod
    def concatenate(cls, parts: list[_Rows]) -> _Rows:
        return cls(*(np.concatenate([getattr(part, name) for part in parts]) for name in cls.__dataclass_fields__))

    def own_probability(self, own: OwnPolicy) -> np.ndarray:
        return own.probs(self.advice_cells)[np.arange(len(self.advice_actions)), self.advice_actions]


def _constant_theta(rows: _Rows, own: OwnPolicy) -> tuple[float, float]:
    from scipy.optimize import minimize_scalar

    own_probability = rows.own_probability(own)
    result = minimize_scalar(
        lambda theta: -mixture_log_likelihood(theta, rows.followed, own_probability),
        bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-6},
    )  # fmt: skip
    return float(result.x), -float(result.fun)


def _contextual_theta(rows: _Rows, own: OwnPolicy) -> tuple[np.ndarray, float]:
    from scipy.optimize import minimize

    own_probability = rows.own_probability(own)
    result = minimize(
        lambda w: -mixture_log_likelihood(_sigmoid(rows.features @ w), rows.followed, own_probability),
        np.zeros(rows.features.shape[1]), method="L-BFGS-B", bounds=[(-20.0, 20.0)] * rows.features.shape[1],
    )  # fmt: skip
    return result.x, -float(result.fun)


@dataclass(frozen=True)
class ComplianceFit:
    """A person's (or a group's) fitted own policy and compliance.

    :param own_policy: p(b | x)
    :param theta: the constant theta (maximum likelihood)
    :param theta_ci: its 95 % bootstrap CI
    :param weights: the contextual model's weights (of :data:`CONTEXT_FEATURES`)
    :param log_likelihood_constant: log L of the constant model at its maximum
    :param log_likelihood_contextual: log L of the contextual model at its maximum
    :param likelihood_ratio: 2 (contextual - constant)
    :param p_value: of the likelihood ratio against chi-square (features - 1 degrees of freedom)
    :param n_decisions: decisions with advice
    :param n_informative: those that say something about theta (see the module docstring)
    :param n_alone: decisions without advice (the own policy's data)
    :param n_units: the episodes (or participants) resampled by the bootstrap
    """

    own_policy: OwnPolicy
    theta: float
    theta_ci: tuple[float, float]
    weights: np.ndarray
    log_likelihood_constant: float
    log_likelihood_contextual: float
    likelihood_ratio: float
    p_value: float
    n_decisions: int
    n_informative: int
    n_alone: int
    n_units: int

    @property
    def prefers_contextual(self) -> bool:
        """Whether the likelihood ratio rejects the constant model at the 5 % level."""
        return self.p_value < 0.05

    def contextual_theta(self, decisions: Any) -> np.ndarray:
        """theta(x, u) of the contextual model at decisions with a recommendation."""
        return _sigmoid(context_features(decisions) @ self.weights)

    def summary(self) -> str:
        """One line: theta [CI], n, the likelihood ratio."""
        return (
            f"theta {self.theta:.3f} [{self.theta_ci[0]:.3f}, {self.theta_ci[1]:.3f}] (95 % bootstrap CI over "
            f"{self.n_units} units; {self.n_decisions} advice decisions, {self.n_informative} informative; "
            f"{self.n_alone} decisions alone); contextual vs constant: LR {self.likelihood_ratio:.1f}, "
            f"p {self.p_value:.2g} ({'contextual' if self.prefers_contextual else 'constant'} preferred)"
        )


def fit_compliance(decisions: Any, unit: str = "episode", n_resamples: int = 199, seed: int = 0) -> ComplianceFit:
    """Fit the own policy, constant and contextual theta, bootstrap CIs and the likelihood ratio.

    :param decisions: decisions of complete episodes (:func:`~.logs.read_logs`), of one person (``unit``
        "episode") or of a group (``unit`` "participant": the bootstrap resamples participants)
    :param unit: what the bootstrap resamples: "episode" or "participant"
    :param n_resamples: bootstrap resamples
    :param seed: the bootstrap's seed
    :return: the fit
    """
    from scipy.stats import bootstrap, chi2

    if unit not in ("episode", "participant"):
        raise ValueError(f"unit must be 'episode' or 'participant', got {unit!r}.")
    # Units in an order that does not depend on the drawn block order, so that a seeded bootstrap repeats.
    keys = ["participant", "block", "episode_seed", "session"] if unit == "episode" else ["participant"]
    groups = {key: _Rows.of(part) for key, part in decisions.groupby(keys, sort=True)}
    rows = _Rows.concatenate(list(groups.values()))
    own = OwnPolicy.fit(rows.alone_cells, rows.alone_actions)
    if len(rows.advice_actions) == 0:
        raise ValueError("No decisions with advice: theta needs a block with a rule or a model as advice.")
    theta, ll_constant = _constant_theta(rows, own)
    weights, ll_contextual = _contextual_theta(rows, own)
    ratio = max(0.0, 2.0 * (ll_contextual - ll_constant))
    p_value = float(chi2.sf(ratio, len(CONTEXT_FEATURES) - 1))
    units = list(groups.values())

    def refit(indices: np.ndarray) -> float:
        sample = _Rows.concatenate([units[i] for i in indices.astype(int)])
        return _constant_theta(sample, OwnPolicy.fit(sample.alone_cells, sample.alone_actions))[0]

    interval = bootstrap((np.arange(len(units)),), refit, vectorized=False, n_resamples=n_resamples,
                         method="percentile", rng=np.random.default_rng(seed)).confidence_interval  # fmt: skip
    informative = rows.recommendations != own.probs(rows.advice_cells).argmax(axis=1)
    return ComplianceFit(
        own, theta, (float(interval.low), float(interval.high)), weights, ll_constant, ll_contextual, ratio,
        p_value, len(rows.advice_actions), int(informative.sum()), len(rows.alone_actions), len(units),
    )  # fmt: skip


def fitted_human_env(fit: ComplianceFit, config: Any, contextual: bool = False) -> Any:
    """The fitted person as a simulated human: a :class:`~sb3_adherence.HumanComplianceWrapper` around the env.

    Its own choice is a draw from the fitted p(b | x) at the env's situation, its compliance the fitted constant
    theta, or with ``contextual`` the fitted theta(x, u).

    :param fit: the fit
    :param config: the study's env config (``theta = 1``: see :class:`~.driving.PersonDrivenEnv`)
    :param contextual: use theta(x, u) instead of the constant theta
    :return: the env, stepped with recommendations
    """
    from sb3_adherence.human.compliance import ContextualCompliance
    from sb3_adherence.human.wrapper import HumanComplianceWrapper
    from sb3_adherence.study.driving import PersonDrivenEnv, situation

    env = PersonDrivenEnv(config)

    def here(recommendation: int = 0) -> dict[str, np.ndarray]:
        return {key: np.array([value]) for key, value in {**situation(env), "recommendation": recommendation}.items()}

    def own(observation: Any) -> np.ndarray:
        return fit.own_policy.probs(situation_cells(here()))[0]

    def theta(observation: Any, recommended: int) -> float:
        return float(fit.contextual_theta(here(recommended))[0])

    return HumanComplianceWrapper(env, own, ContextualCompliance(theta) if contextual else fit.theta)


def fit_report(log_dir: str | Path) -> str:
    """Each participant's fit and the group's, one line each (``python -m sb3_adherence.study fit``)."""
    from sb3_adherence.study.logs import read_logs

    decisions, episodes = read_logs(log_dir)
    if decisions.empty:
        return f"No complete episodes in {log_dir}."
    lines = [f"{len(episodes)} episodes ({(episodes['status'] == 'incomplete').sum()} incomplete) in {log_dir}"]
    for participant, part in decisions.groupby("participant"):
        lines.append(f"{participant}: {fit_compliance(part).summary()}")
    if decisions["participant"].nunique() > 1:
        lines.append(f"group: {fit_compliance(decisions, unit='participant').summary()}")
    return "\n".join(lines)
