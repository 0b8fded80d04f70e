"""The paper's planner: differential evolution over the via-points, one batched score per
generation (``scipy.optimize.differential_evolution`` with ``vectorized=True``)."""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np

from .calibration import plans_in
from .paths import straight_plan
from .registry import Param
from .result import PLANNERS, PlanResult
from .trajectory import TrajectoryScorer

# Any infeasible plan costs more than any feasible one: feasible costs are -J, and with the
# field standardised (unit variance) |J| stays below ~1e3.
# (A violation within FEASIBILITY_TOLERANCE counts as feasible.)
INFEASIBLE_COST = 1e6


def generations_in(plans: int, popsize: int, horizon: int) -> int:
    """DE generations (at least one) that ``plans`` scored plans buy, at ``popsize`` x 2n
    members a generation and one more for the initial population."""
    return max(1, plans // (popsize * 2 * horizon) - 1)


# A generation's popsize x 2n plans are scored in one batch: about 110 KB a plan at 500 readings
# (measured: 0.3 GB at popsize 100, n = 8), so 1000 keeps a batch near 2 GB.
MAX_POPSIZE = 1000


@PLANNERS.register("de", label="DE")
class DEPlanner:
    """Differential evolution (maxiter 12, popsize 5, no polish) over ``[V_1..V_n]``.

    Every generation runs (``tol = atol = 0``): 390 scored plans per cycle at ``n = 3``. With
    scipy's default ``tol``, a population that is all infeasible (all costs near ``1e6``) would
    look converged and stop after one generation.

    Each generation's population is scored in one call to the shared
    :class:`~planners.trajectory.TrajectoryScorer`. Infeasible plans are rejected by ranking
    them below every feasible plan (cost ``1e6 + violation``, which still steers the search
    toward feasibility). The search box per via-point is the smallest that contains every
    feasible plan (:meth:`~planners.paths.PlanningProblem.search_bounds`). If no member is
    feasible, the plan is the straight line toward the best member's first via-point.
    """

    def __init__(self, maxiter: Annotated[int, Param("DE generations", ge=1)] = 12,
                 popsize: Annotated[int, Param("DE's population size per dimension", ge=1, le=MAX_POPSIZE)] = 5):
        self.maxiter = maxiter
        self.popsize = popsize
        self.last_population: np.ndarray | None = None

    @staticmethod
    def planning_params(seconds: float, horizon: int, rates, params: dict) -> dict:
        """``--planning-time``: as many generations as ``seconds`` buys (at least one), the
        population (``popsize`` x 2n, scored once more at the start) kept."""
        return {"maxiter": generations_in(plans_in(seconds, rates), params["popsize"], horizon)}

    def plan(self, scorer: TrajectoryScorer, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        problem, basis = scorer.problem, scorer.basis
        n = problem.horizon
        nfev = 0

        def cost(flat: np.ndarray) -> np.ndarray:  # flat: (2n, S) as scipy passes it
            nonlocal nfev
            nfev += flat.shape[1]
            scores = scorer.score(flat.T.reshape(-1, n, 2))
            # Members are random continuous points; a flip needs two costs within an ulp.
            return np.where(scores.feasible, -scores.values, INFEASIBLE_COST + scores.violation)

        bounds = problem.search_bounds().reshape(-1, 2)
        fixed = bounds[:, 1] - bounds[:, 0] <= 1e-12
        bounds[fixed, 1] = bounds[fixed, 0] + 1e-12  # scipy needs lo < hi
        import scipy.optimize  # loaded on first use: the CLI parses arguments without it

        result = scipy.optimize.differential_evolution(
            cost, bounds, maxiter=self.maxiter, popsize=self.popsize, polish=False,
            vectorized=True, updating="deferred", rng=rng, tol=0.0, atol=0.0,
        )
        self.last_population = result.population.reshape(-1, n, 2)
        via_points = result.x.reshape(n, 2)
        # Feasible costs are -J, far below INFEASIBLE_COST, and infeasible ones exceed it by their violation: no near tie.
        score, feasible, message = -float(result.fun), bool(result.fun < INFEASIBLE_COST), "de"
        if not feasible:
            via_points = straight_plan(problem, via_points[0])
            best = scorer.score(via_points[None])
            score, feasible = float(best.values[0]), bool(best.feasible[0])
            message = "fallback: no feasible DE member; straight line toward its best V_1"
        control = basis.control_points(problem.start, via_points)
        # Between domain-check points the curve may graze past the edge by millimetres;
        # projecting onto the (convex) domain can only shorten the segment.
        segment = np.clip(basis.sample_segment(control, 0, problem.segment_samples),
                          problem.domain[:, 0], problem.domain[:, 1])
        return PlanResult(
            via_points=via_points,
            first_segment=segment,
            score=score,
            feasible=feasible,
            nfev=nfev,
            time_s=time.perf_counter() - t0,
            message=message,
        )
