"""Per-point scores from the GP's mean and variance: EFE, aEFE and the baselines.

Every objective maps ``mean: (...)`` and latent ``variance: (...)`` in field units (the
de-standardised GP posterior) to a score ``(...)`` to maximise (the :class:`Objective`
contract). The context of the current planning cycle (best reading so far, budget progress,
sensor noise) is an :class:`ObjectiveState`. Objectives are registered in :data:`OBJECTIVES`;
their parameters are their dataclass fields. The lawnmower Coverage baseline needs no score:
it is a planner of its own (:mod:`planners.coverage`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Protocol, Sequence, runtime_checkable

import numpy as np

from .registry import Param, Registry

SENSOR_NOISE_STD = 0.3


@dataclass(frozen=True)
class ObjectiveState:
    """The planning cycle's context.

    Attributes:
        best_value: ``y_best``, the best (noisy) reading so far, field units.
        progress: ``p = traveled / budget`` in [0, 1].
        sensor_noise_std: ``sigma_n``, field units.
        problem: the cycle's :class:`~planners.paths.PlanningProblem` (pose, budget, domain,
            teammates), for an objective that needs more than the belief; None outside a
            mission's cycle.
    """

    best_value: float
    progress: float
    sensor_noise_std: float = SENSOR_NOISE_STD
    problem: object = dataclasses.field(default=None, compare=False, repr=False)


@runtime_checkable
class Objective(Protocol):
    """A per-point score to maximise; built from keyword parameters (see
    :mod:`planners.registry`).

    ``__call__(mean, variance, state)``: ``mean`` and latent ``variance`` are arrays of one
    shape, field units; returns the score, same shape. It must be vectorised (the scorer calls
    it on ``(S, n, K)`` arrays) and deterministic.

    Optional, for gradient planners (``casadi``, ``de+casadi``): ``symbolic_parameters(state)``
    returns the numbers the score needs from the cycle's state (a short sequence of floats,
    fed to the NLP as parameters so it is built once per run, not per cycle), and
    ``symbolic_score(mean, variance, p)`` the same score as a CasADi expression of symbolic
    ``mean``, ``variance`` and ``p`` (a list of symbols, one per parameter). A planner that
    needs them and finds them missing says so in one line before the run.
    """

    def __call__(self, mean, variance, state: "ObjectiveState"): ...


@runtime_checkable
class SymbolicObjective(Protocol):
    """An :class:`Objective` with the CasADi form the gradient planners need (see there)."""

    def symbolic_parameters(self, state: "ObjectiveState"): ...

    def symbolic_score(self, mean, variance, p): ...


def has_symbolic_form(objective) -> bool:
    """Whether ``objective`` (a class or an instance) has the optional CasADi form: it keeps
    the :class:`SymbolicObjective` protocol."""
    return isinstance(objective, SymbolicObjective)


OBJECTIVES = Registry("objective", "rover_ipp.objectives")


def efe_score(mean, variance, target: float, tau2: float, sensor_noise_std: float):
    """Paper eq. 4: ``-((mu - y*)^2 + s^2) / (2 tau^2) + 0.5 log(1 + s^2 / sigma_n^2)``."""
    pragmatic = -((mean - target) ** 2 + variance) / (2.0 * tau2)
    epistemic = 0.5 * np.log1p(variance / sensor_noise_std**2)
    return pragmatic + epistemic


def symbolic_efe(mean, variance, target, tau2, sensor_noise_std):
    """:func:`efe_score` as a CasADi expression."""
    import casadi as ca

    return -((mean - target) ** 2 + variance) / (2.0 * tau2) + 0.5 * ca.log1p(variance / sensor_noise_std**2)


def logistic_tau2(progress, tau2_max: float = 20.0, tau2_min: float = 0.6, p0: float = 0.4,
                 k: float = 10.0):
    """Paper eq. 5: ``tau^2(p) = tau_min^2 + (tau_max^2 - tau_min^2) / (1 + exp(k (p - p0)))``.

    ``progress`` a number (then a float) or an array."""
    if np.ndim(progress) == 0:
        return tau2_min + (tau2_max - tau2_min) / (1.0 + math.exp(k * (float(progress) - p0)))
    return tau2_min + (tau2_max - tau2_min) / (1.0 + np.exp(k * (np.asarray(progress) - p0)))


# The objectives' parameters are bounded in field units (every field is standardised to unit std
# over its domain), where each still weighs in the score: tau^2, a variance of the preferred
# outcome, from 1e-6 to 1e6, beyond which one of EFE's two terms is less than a millionth of the
# other at the field's scale (EFE is then pure exploitation, or MI, to six digits); UCB's beta to
# 1e12, beyond which the mean weighs less than a millionth of sqrt(beta) s at the field's scale
# (UCB is VAR to six digits); kappa within 1000 either way, beyond every value of a standardised
# field and its readings (a field lies within sqrt(65535) ~ 256 of its mean on its 256 x 256
# standardisation grid). At tau2=1e-308, beta=1e308 or kappa=1e308 the scores overflowed.
TAU2_RANGE = (1e-6, 1e6)
MAX_BETA = 1e12
MAX_KAPPA = 1e3
# aEFE's steepness k: exp(k (p - p0)) stays finite for every p and p0 in [0, 1] up to k = 709 (the
# log of float64's largest number); at 700 the schedule is a step at p0 (k = 1e308 overflowed).
MAX_STEEPNESS = 700.0
KAPPA = Annotated[float, Param("the target's offset above y_best: y* = y_best + kappa, field units (within "
                               "1000 either way: beyond any standardised field's values)", ge=-MAX_KAPPA, le=MAX_KAPPA)]


@OBJECTIVES.register("aefe", label="aEFE")
@dataclass(frozen=True)
class AdaptiveEFE:
    """aEFE: EFE with the budget-aware logistic schedule ``tau^2(p)``: 20 -> 0.6."""

    tau2_max: Annotated[float, Param("tau^2 at the start of the budget, field units^2 (from 1e-6 to 1e6: "
                                     "beyond, EFE is MI or pure exploitation to six digits)",
                                     ge=TAU2_RANGE[0], le=TAU2_RANGE[1])] = 20.0
    tau2_min: Annotated[float, Param("tau^2 once the budget is spent, field units^2 (from 1e-6 to 1e6)",
                                     ge=TAU2_RANGE[0], le=TAU2_RANGE[1])] = 0.6
    p0: Annotated[float, Param("the progress p = l / B at the schedule's midpoint", ge=0, le=1)] = 0.4
    k: Annotated[float, Param("the schedule's steepness (at most 700: a step at p0, and exp(k (p - p0)) "
                              "finite)", gt=0, le=MAX_STEEPNESS)] = 10.0
    kappa: KAPPA = 0.1

    def tau2(self, progress: float) -> float:
        return logistic_tau2(progress, self.tau2_max, self.tau2_min, self.p0, self.k)

    def __call__(self, mean, variance, state: ObjectiveState):
        return efe_score(mean, variance, state.best_value + self.kappa,
                         self.tau2(state.progress), state.sensor_noise_std)

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return [state.best_value + self.kappa, self.tau2(state.progress), state.sensor_noise_std]

    def symbolic_score(self, mean, variance, p):
        return symbolic_efe(mean, variance, *p)


@OBJECTIVES.register("efe", label="EFE")
@dataclass(frozen=True)
class EFE:
    """Expected free energy with a fixed temperature; ``y* = y_best + kappa``."""

    tau2: Annotated[float, Param("the temperature tau^2 of the pragmatic term, field units^2 (from 1e-6 to 1e6: "
                                 "beyond, EFE is MI or pure exploitation to six digits)",
                                 ge=TAU2_RANGE[0], le=TAU2_RANGE[1])] = 7.0
    kappa: KAPPA = 0.1

    def __call__(self, mean, variance, state: ObjectiveState):
        return efe_score(mean, variance, state.best_value + self.kappa, self.tau2,
                         state.sensor_noise_std)

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return [state.best_value + self.kappa, self.tau2, state.sensor_noise_std]

    def symbolic_score(self, mean, variance, p):
        return symbolic_efe(mean, variance, *p)


@OBJECTIVES.register("ei", label="EI")
@dataclass(frozen=True)
class ExpectedImprovement:
    """``EI = (mu - y_best) Phi(z) + s phi(z)``, ``z = (mu - y_best) / s``."""

    def __call__(self, mean, variance, state: ObjectiveState):
        from scipy.special import ndtr  # SciPy's special functions load slowly: on first use

        std = np.sqrt(np.maximum(variance, 1e-300))
        improvement = mean - state.best_value
        z = improvement / std
        pdf = np.exp(-0.5 * z**2) / math.sqrt(2.0 * math.pi)
        return improvement * ndtr(z) + std * pdf

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return [state.best_value]

    def symbolic_score(self, mean, variance, p):
        import casadi as ca

        std = ca.sqrt(ca.fmax(variance, 1e-300))
        z = (mean - p[0]) / std
        return (mean - p[0]) * 0.5 * (1.0 + ca.erf(z / math.sqrt(2.0))) + std * ca.exp(-0.5 * z**2) / math.sqrt(2 * math.pi)


@OBJECTIVES.register("ucb", label="UCB")
@dataclass(frozen=True)
class UpperConfidenceBound:
    """``UCB = mu + sqrt(beta) s``."""

    beta: Annotated[float, Param("the exploration weight beta (at most 1e12: beyond, UCB is VAR to six digits)",
                                 ge=0, le=MAX_BETA)] = 2.5

    def __call__(self, mean, variance, state: ObjectiveState):
        return mean + math.sqrt(self.beta) * np.sqrt(variance)

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return [math.sqrt(self.beta)]

    def symbolic_score(self, mean, variance, p):
        import casadi as ca

        return mean + p[0] * ca.sqrt(variance)


@OBJECTIVES.register("mi", label="MI")
@dataclass(frozen=True)
class MutualInformation:
    """``MI = 0.5 log(1 + s^2 / sigma_n^2)``: information a noisy reading gives about f."""

    def __call__(self, mean, variance, state: ObjectiveState):
        return 0.5 * np.log1p(variance / state.sensor_noise_std**2)

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return [state.sensor_noise_std]

    def symbolic_score(self, mean, variance, p):
        import casadi as ca

        return 0.5 * ca.log1p(variance / p[0] ** 2)


@OBJECTIVES.register("var", label="VAR")
@dataclass(frozen=True)
class PosteriorVariance:
    """``VAR = s^2``."""

    def __call__(self, mean, variance, state: ObjectiveState):
        return np.asarray(variance, dtype=float) + 0.0 * mean

    def symbolic_parameters(self, state: ObjectiveState) -> Sequence[float]:
        return []

    def symbolic_score(self, mean, variance, p):
        return variance + 0.0 * mean


def make_objective(name: str, params: dict | None = None):
    """The objective called ``name``, with ``params`` over its defaults (the paper's)."""
    return OBJECTIVES.get(name).build(params)


class OutputCheck:
    """Checks an objective's output once: the first scores it returns (per episode, one check
    shared by the episode's scorers) must be finite and of the means' shape. A plug-in's NaN or
    wrong shape would otherwise make every plan infeasible or every plan equal, and the run would
    say it completed.

    ``check(scores, shape)`` returns ``scores``; ComponentError (one line naming the objective)
    if they are not one finite value per point. After the first call it does nothing.
    """

    def __init__(self, name: str):
        self.name, self.done = name, False

    def check(self, scores, shape: tuple[int, ...]):
        if self.done:
            return scores
        self.done = True
        from .registry import ComponentError

        count = math.prod(shape)
        got = np.shape(scores)
        rule = "it must return one finite value per point (an array of the mean's shape)"
        if got != tuple(shape):
            raise ComponentError(f"objective {self.name!r} returned shape {got} for {count} points (mean and "
                                 f"variance of shape {tuple(shape)}); {rule}")
        values = np.asarray(scores)
        if not np.issubdtype(values.dtype, np.number) or np.issubdtype(values.dtype, np.complexfloating):
            raise ComponentError(f"objective {self.name!r} returned values of type {values.dtype} for {count} "
                                 f"points; {rule}")
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        if bad:
            raise ComponentError(f"objective {self.name!r} returned {bad} non-finite values (NaN or infinite) "
                                 f"for {count} points; {rule}")
        return scores
