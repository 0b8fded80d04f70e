"""Planners: the GP belief, per-point objectives, spline paths, the trajectory scorer and the
optimisers. Sees observations only; never imports ``rover_env``.

Objectives and planners are registered components (:mod:`planners.registry`): the built-ins
register themselves on import, plug-ins through entry points.
"""

from .casadi_planner import CasadiPlanner, CasadiTrajectory
from .coverage import CoveragePlanner, lawnmower_waypoints
from .de import DEPlanner
from .gp import FitResult, GPHyperparameters, GPPosterior, Standardisation, fit_gp
from .objectives import OBJECTIVES, Objective, ObjectiveState, has_symbolic_form, make_objective
from .paths import PlanningProblem, SplineBasis
from .registry import Component, ComponentError, Param, Parameter, Registry, parse_params
from .result import PLANNERS, Planner, PlanResult, needs_objective, needs_symbolic
from .trajectory import PlanScores, TrajectoryScorer


def make_planner(name: str, params: dict | None = None):
    """The planner called ``name``, with ``params`` over its defaults."""
    return PLANNERS.get(name).build(params)


__all__ = [
    "CasadiPlanner", "CasadiTrajectory", "Component", "ComponentError", "CoveragePlanner", "DEPlanner",
    "FitResult", "GPHyperparameters", "GPPosterior", "OBJECTIVES", "Objective", "ObjectiveState",
    "PLANNERS", "Param", "Parameter", "PlanResult", "PlanScores", "Planner", "PlanningProblem",
    "Registry", "SplineBasis", "Standardisation", "TrajectoryScorer", "fit_gp", "has_symbolic_form",
    "lawnmower_waypoints", "make_objective", "make_planner", "needs_objective", "needs_symbolic",
    "parse_params",
]
