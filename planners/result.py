"""The planner contract: what a planner promises (:class:`Planner`), what it returns
(:class:`PlanResult`, in the spirit of ``scipy.optimize.OptimizeResult``), and the registry
:data:`PLANNERS` they are found in."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .registry import Registry

if TYPE_CHECKING:
    from .trajectory import TrajectoryScorer

PLANNERS = Registry("planner", "rover_ipp.planners",
                    builtins=("planners.de", "planners.casadi_planner", "planners.coverage"))


@runtime_checkable
class Planner(Protocol):
    """Chooses the next plan; built from keyword parameters (see :mod:`planners.registry`),
    once per episode, so it may keep state across the cycles of one episode.

    ``plan(scorer, rng)`` returns a :class:`PlanResult`. ``scorer`` holds the cycle's belief,
    objective, state and :class:`~planners.paths.PlanningProblem` (pose, budget, limits, and
    ``segment_samples``: how many waypoints the world takes per step); ``rng`` is the
    episode's planner generator, the only randomness a planner may use. The first segment
    must start at ``scorer.problem.start``, stay in the domain and be at most
    ``min(L_max, B - l)`` long.

    Optional class attributes: ``needs_objective = False`` for a planner that scores nothing
    (its method is then named after the planner, like ``coverage``); ``needs_symbolic = True``
    for one that needs the objective's CasADi form (:class:`~planners.objectives.Objective`).
    """

    def plan(self, scorer: "TrajectoryScorer", rng: np.random.Generator) -> "PlanResult": ...


def needs_objective(planner) -> bool:
    """Whether ``planner`` (a class, factory or instance) scores plans by an objective."""
    return bool(getattr(planner, "needs_objective", True))


def needs_symbolic(planner) -> bool:
    """Whether ``planner`` needs the objective's symbolic CasADi form."""
    return bool(getattr(planner, "needs_symbolic", False))


@dataclass(frozen=True)
class PlanResult:
    """One planning cycle's outcome.

    Attributes:
        via_points: ``(n, 2)`` chosen via-points, metres (for Coverage: route waypoints).
        first_segment: ``(K, 2)`` points along the segment to execute, metres, start included.
        score: J of the plan under the shared scorer (NaN for Coverage).
        feasible: whether the plan satisfies every constraint.
        nfev: plans scored.
        time_s: wall-clock planning time, seconds.
        message: how the plan was found (e.g. a fallback and why).
        fallback: whether the plan ignores the objective (the straight line a planner falls
            back to when it finds no feasible plan); missions count these cycles.
    """

    via_points: np.ndarray
    first_segment: np.ndarray
    score: float
    feasible: bool
    nfev: int
    time_s: float
    message: str
    fallback: bool = False
