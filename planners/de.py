"""The paper's planner: differential evolution over the via-points, one batched score per
generation (``scipy.optimize.differential_evolution`` with ``vectorized=True``)."""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np

from .rates import plans_in
from .paths import largest_feasible_scale, straight_plan
from .registry import Param
from .result import PLANNERS, PlanResult
from .trajectory import TrajectoryScorer, shrink_to_feasible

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


def de_planning_params(seconds: float, horizon: int, rates, params: dict) -> dict:
    """``--planning-time``: as many generations as ``seconds`` buys (at least one), the
    population (``popsize`` x 2n, scored once more at the start) kept."""
    return {"maxiter": generations_in(plans_in(seconds, rates), params["popsize"], horizon)}


@PLANNERS.register("de", label="DE", planning_params=de_planning_params)
class DEPlanner:
    """Differential evolution (maxiter 12, popsize 5, no polish) over ``[V_1..V_n]``.

    Every generation runs (``tol = atol = 0``): 390 scored plans per cycle at ``n = 3``. With
    scipy's default ``tol``, a population that is all infeasible (all costs near ``1e6``) would
    look converged and stop after one generation.

    Each generation's population is scored in one call to the shared
    :class:`~planners.trajectory.TrajectoryScorer`. Infeasible plans are rejected by ranking
    them below every feasible plan (cost ``1e6 + violation``, which still steers the search
    toward feasibility). The search box per via-point is the smallest that contains every
    feasible plan (:meth:`~planners.paths.PlanningProblem.search_bounds`).

    Late in a long-horizon mission a random population can hold no feasible plan at all (at
    ``n = 8`` with 27 m left, 8 via-points drawn in a box of +-27 m are far longer than 27 m),
    and rejection alone may never find one. When DE ends with no feasible member, each member
    of its last population is pulled toward the rover into the feasible set
    (:func:`~planners.trajectory.shrink_to_feasible`: the plan's shape kept, its size cut) and
    DE runs again from there, as many generations (so such a cycle costs up to twice a
    cycle's plans; ``nfev`` counts them all). Every other cycle is scipy's DE as it was. Only a
    population that no pull makes feasible (a teammate's keep-out region and the ground the
    slope limit forbids are not convex) ends
    in the objective-blind fallback: the straight line toward the best member's first
    via-point (``PlanResult.fallback``).
    """

    def __init__(self, maxiter: Annotated[int, Param("DE generations", ge=1)] = 12,
                 popsize: Annotated[int, Param("DE's population size per dimension", ge=1, le=MAX_POPSIZE)] = 5):
        self.maxiter = maxiter
        self.popsize = popsize
        self.last_population: np.ndarray | None = None

    @staticmethod
    def _pulled_into_feasible_set(scorer: TrajectoryScorer, population: np.ndarray) -> tuple[np.ndarray, int]:
        """``(M, 2n)`` an infeasible population ``(M, n, 2)`` made a feasible one that keeps
        each member's shape: each scaled about the rover by its
        :func:`~planners.paths.largest_feasible_scale` (so it spends as much of the budget as
        it may), those a teammate or the slope limit still rules out pulled in further
        (:func:`~planners.trajectory.shrink_to_feasible`), and the last member replaced by
        the straight plan toward the best member's first via-point, so that DE's result is
        never worse than the fallback it replaces; and the plans that scored (a teammate's)."""
        problem, origin = scorer.problem, scorer.problem.start
        scale = largest_feasible_scale(problem, scorer.basis, population)
        pulled, evaluations = origin + scale[:, None, None] * (population - origin), 0
        if problem.teammate_segments or problem.slope_binds:  # neither keep-out is convex
            pulled, evaluations = shrink_to_feasible(scorer, pulled)
        pulled[-1] = straight_plan(problem, population[0, 0], scorer.basis)  # scipy's population: best first
        return pulled.reshape(len(pulled), -1), evaluations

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

        def evolve(init):
            return scipy.optimize.differential_evolution(
                cost, bounds, maxiter=self.maxiter, popsize=self.popsize, polish=False, init=init,
                vectorized=True, updating="deferred", rng=rng, tol=0.0, atol=0.0,
            )

        result, message = evolve("latinhypercube"), "de"
        if result.fun >= INFEASIBLE_COST:
            pulled, evaluations = self._pulled_into_feasible_set(scorer, result.population.reshape(-1, n, 2))
            nfev += evaluations
            result = evolve(pulled)
            message = (f"de; no feasible member after {self.maxiter} generations: the population pulled "
                       f"toward the rover, {self.maxiter} more")
        self.last_population = result.population.reshape(-1, n, 2)
        via_points = result.x.reshape(n, 2)
        # Feasible costs are -J, far below INFEASIBLE_COST, and infeasible ones exceed it by their violation: no near tie.
        score, feasible = -float(result.fun), bool(result.fun < INFEASIBLE_COST)
        blind = False
        if not feasible:
            via_points = straight_plan(problem, via_points[0], basis)
            best = scorer.score(via_points[None])
            score, feasible = float(best.values[0]), bool(best.feasible[0])
            message = "fallback: no feasible DE member; straight line toward its best V_1"
            blind = True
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
            fallback=blind,
        )

