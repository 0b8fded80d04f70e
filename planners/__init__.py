"""Planners: the GP belief, per-point objectives, spline paths, the trajectory scorer and the
optimisers. Sees observations only; never imports ``rover_env``.

Objectives and planners are registered components (:mod:`planners.registry`): the built-ins
register themselves when their registry is first read, plug-ins through entry points.
Importing the package is cheap: each name below loads its module on first use (PEP 562), so
parsing a command line never loads CasADi or SciPy's optimisers.
"""

import importlib

_WHERE = {  # public name -> the module that defines it
    **dict.fromkeys(("CasadiPlanner", "CasadiTrajectory"), "casadi_planner"),
    **dict.fromkeys(("CoveragePlanner", "lawnmower_waypoints"), "coverage"),
    "DEPlanner": "de",
    **dict.fromkeys(("EnergyModel", "TerrainGrid"), "energy"),
    **dict.fromkeys(("GPHyperparameters", "GPPosterior", "Standardisation"), "gp"),
    **dict.fromkeys(("FitResult", "fit_gp"), "gp_fit"),
    **dict.fromkeys(("OBJECTIVES", "Objective", "ObjectiveState", "has_symbolic_form", "make_objective"),
                    "objectives"),
    **dict.fromkeys(("PlanningProblem", "SplineBasis"), "paths"),
    **dict.fromkeys(("Component", "ComponentError", "ComponentSpec", "Param", "Parameter", "PlannerSpec", "Registry",
                     "parse_params"), "registry"),
    **dict.fromkeys(("PLANNERS", "Planner", "PlanResult", "planner_spec"), "result"),
    **dict.fromkeys(("PlanScores", "TrajectoryScorer"), "trajectory"),
}
__all__ = sorted([*_WHERE, "make_planner"])


def make_planner(name: str, params: dict | None = None):
    """The planner called ``name``, with ``params`` over its defaults."""
    from .result import PLANNERS

    return PLANNERS.get(name).build(params)


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *__all__})
