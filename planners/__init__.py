"""Planners: the GP belief, per-point objectives, spline paths, the trajectory scorer and the
optimisers. Sees observations only; never imports ``rover_env``."""

from .casadi_planner import CasadiPlanner, CasadiTrajectory
from .coverage import CoveragePlanner, lawnmower_waypoints
from .de import DEPlanner
from .gp import FitResult, GPHyperparameters, GPPosterior, Standardisation, fit_gp
from .objectives import METHODS, OBJECTIVES, ObjectiveState, make_objective
from .paths import PlanningProblem, SplineBasis
from .result import PlanResult
from .trajectory import PlanScores, TrajectoryScorer

PLANNERS = {
    "de": DEPlanner,
    "casadi": lambda: CasadiPlanner(seed_with_de=False),
    "de+casadi": lambda: CasadiPlanner(seed_with_de=True),
}


def make_planner(name: str, objective: str):
    """The planner called ``name``; the ``coverage`` objective always gets the lawnmower."""
    if objective == "coverage":
        return CoveragePlanner()
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; allowed: {', '.join(PLANNERS)}")
    return PLANNERS[name]()


__all__ = [
    "CasadiPlanner", "CasadiTrajectory", "CoveragePlanner", "DEPlanner", "FitResult", "GPHyperparameters", "GPPosterior",
    "METHODS", "OBJECTIVES", "ObjectiveState", "PLANNERS", "PlanResult", "PlanScores",
    "PlanningProblem", "SplineBasis", "Standardisation", "TrajectoryScorer", "fit_gp",
    "lawnmower_waypoints", "make_objective", "make_planner",
]
