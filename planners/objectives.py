"""Per-point scores from the GP's mean and variance: EFE, aEFE and the baselines.

Every objective maps ``mean: (...)`` and latent ``variance: (...)`` in field units (the
de-standardised GP posterior) to a score ``(...)`` to maximise. The context of the current
planning cycle (best reading so far, budget progress, sensor noise) is an
:class:`ObjectiveState`. The lawnmower Coverage baseline needs no score: it is a planner of its
own (:mod:`planners.coverage`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

SENSOR_NOISE_STD = 0.3


@dataclass(frozen=True)
class ObjectiveState:
    """The planning cycle's context.

    Attributes:
        best_value: ``y_best``, the best (noisy) reading so far, field units.
        progress: ``p = traveled / budget`` in [0, 1].
        sensor_noise_std: ``sigma_n``, field units.
    """

    best_value: float
    progress: float
    sensor_noise_std: float = SENSOR_NOISE_STD


def efe_score(mean, variance, target: float, tau2: float, sensor_noise_std: float):
    """Paper eq. 4: ``-((mu - y*)^2 + s^2) / (2 tau^2) + 0.5 log(1 + s^2 / sigma_n^2)``."""
    pragmatic = -((mean - target) ** 2 + variance) / (2.0 * tau2)
    epistemic = 0.5 * np.log1p(variance / sensor_noise_std**2)
    return pragmatic + epistemic


def logistic_tau2(progress, tau2_max: float = 20.0, tau2_min: float = 0.6, p0: float = 0.4,
                 k: float = 10.0):
    """Paper eq. 5: ``tau^2(p) = tau_min^2 + (tau_max^2 - tau_min^2) / (1 + exp(k (p - p0)))``.

    ``progress`` a number (then a float) or an array."""
    if np.ndim(progress) == 0:
        return tau2_min + (tau2_max - tau2_min) / (1.0 + math.exp(k * (float(progress) - p0)))
    return tau2_min + (tau2_max - tau2_min) / (1.0 + np.exp(k * (np.asarray(progress) - p0)))


@dataclass(frozen=True)
class EFE:
    """Expected free energy with a fixed temperature; ``y* = y_best + kappa``."""

    tau2: float = 7.0
    kappa: float = 0.1
    name = "efe"

    def __call__(self, mean, variance, state: ObjectiveState):
        return efe_score(mean, variance, state.best_value + self.kappa, self.tau2,
                         state.sensor_noise_std)


@dataclass(frozen=True)
class AdaptiveEFE:
    """aEFE: EFE with the budget-aware logistic schedule ``tau^2(p)``: 20 -> 0.6."""

    tau2_max: float = 20.0
    tau2_min: float = 0.6
    p0: float = 0.4
    k: float = 10.0
    kappa: float = 0.1
    name = "aefe"

    def tau2(self, progress: float) -> float:
        return logistic_tau2(progress, self.tau2_max, self.tau2_min, self.p0, self.k)

    def __call__(self, mean, variance, state: ObjectiveState):
        return efe_score(mean, variance, state.best_value + self.kappa,
                         self.tau2(state.progress), state.sensor_noise_std)


@dataclass(frozen=True)
class ExpectedImprovement:
    """``EI = (mu - y_best) Phi(z) + s phi(z)``, ``z = (mu - y_best) / s``."""

    name = "ei"

    def __call__(self, mean, variance, state: ObjectiveState):
        std = np.sqrt(np.maximum(variance, 1e-300))
        improvement = mean - state.best_value
        z = improvement / std
        pdf = np.exp(-0.5 * z**2) / math.sqrt(2.0 * math.pi)
        return improvement * ndtr(z) + std * pdf


@dataclass(frozen=True)
class UpperConfidenceBound:
    """``UCB = mu + sqrt(beta) s``."""

    beta: float = 2.5
    name = "ucb"

    def __call__(self, mean, variance, state: ObjectiveState):
        return mean + math.sqrt(self.beta) * np.sqrt(variance)


@dataclass(frozen=True)
class MutualInformation:
    """``MI = 0.5 log(1 + s^2 / sigma_n^2)``: information a noisy reading gives about f."""

    name = "mi"

    def __call__(self, mean, variance, state: ObjectiveState):
        return 0.5 * np.log1p(variance / state.sensor_noise_std**2)


@dataclass(frozen=True)
class PosteriorVariance:
    """``VAR = s^2``."""

    name = "var"

    def __call__(self, mean, variance, state: ObjectiveState):
        return np.asarray(variance, dtype=float) + 0.0 * mean


OBJECTIVES = {
    "aefe": AdaptiveEFE,
    "efe": EFE,
    "ei": ExpectedImprovement,
    "ucb": UpperConfidenceBound,
    "mi": MutualInformation,
    "var": PosteriorVariance,
}
METHODS = (*OBJECTIVES, "coverage")


def make_objective(name: str):
    """The objective called ``name`` with the paper's settings."""
    if name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; allowed: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]()
