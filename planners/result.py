"""The planner contract: what a planner promises (:class:`Planner`), what it returns
(:class:`PlanResult`, in the spirit of ``scipy.optimize.OptimizeResult``), and the registry
:data:`PLANNERS` they are found in."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .registry import PlannerSpec, Registry

if TYPE_CHECKING:
    from .trajectory import TrajectoryScorer

PLANNERS = Registry("planner", "rover_ipp.planners",
                    builtins=("planners.de", "planners.casadi_planner", "planners.coverage"), spec_type=PlannerSpec)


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

    What a planner can do beyond this (score no objective, need the objective's CasADi form,
    turn ``--planning-time`` into its parameters) is declared where it is registered, as the
    fields of its :class:`~planners.registry.PlannerSpec`.
    """

    def plan(self, scorer: "TrajectoryScorer", rng: np.random.Generator) -> "PlanResult": ...


def planner_spec(name: str) -> PlannerSpec:
    """The declared capabilities of the planner called ``name`` (ComponentError if unknown)."""
    return PLANNERS.get(name).spec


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
