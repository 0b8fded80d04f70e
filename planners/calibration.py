"""Planning time as counted work: what a cycle of ``T`` seconds buys each planner.

Planners are compared at equal planning time (``--planning-time T``) without timing anything
inside a run, so runs stay deterministic: the work a second buys is measured once per machine
and horizon (:func:`measure_rates`), kept in a cache file, and each planner's rule
(``planning_params(seconds, horizon, rates)`` on its factory) turns ``T`` into its own
parameters: DE's generations, CasADi's starts. The effective parameters and the rates are
recorded in the results' ``config``.

Rates (:class:`PlanningRates`), measured on a synthetic belief of :data:`CALIBRATION_N`
readings: ``plans_per_second``, plans DE scores a second in its default cycle (scipy's
bookkeeping included); ``plans_per_start``, the cost of one CasADi start (its share of the
batched Newton refinement, and its scoring) in those plans; ``plans_per_ipopt_start``, the same
for one IPOPT solve (``solver=ipopt``). Rates without the IPOPT figure (measured before it was
added) are measured anew. A mission's beliefs grow past and stay below that N, so equal time
is equal on average, not in every cycle.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

CALIBRATION_N = 60
CACHE_ENV = "ROVER_IPP_CACHE"  # a directory for the rates file (default ~/.cache/rover-ipp)


@dataclass(frozen=True)
class PlanningRates:
    """Work per second on this machine at one horizon (see the module docstring)."""

    plans_per_second: float
    plans_per_start: float
    plans_per_ipopt_start: float | None = None

    def per_start(self, solver: str) -> float:
        """The plans one start of ``solver`` (``newton`` or ``ipopt``) costs."""
        rate = self.plans_per_ipopt_start if solver == "ipopt" else self.plans_per_start
        if rate is None:
            raise ValueError("these planning rates have no IPOPT figure; run rover-ipp calibrate")
        return rate


def cache_path() -> Path:
    root = os.environ.get(CACHE_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "rover-ipp")
    return Path(root) / "planning_rates.json"


def measure_rates(horizon: int, repeats: int = 5) -> PlanningRates:
    """Measure :class:`PlanningRates` at ``horizon`` via-points (medians of ``repeats``)."""
    from .casadi_planner import CasadiPlanner
    from .de import DEPlanner
    from .gp import GPHyperparameters, GPPosterior
    from .objectives import AdaptiveEFE, ObjectiveState
    from .paths import PlanningProblem, SplineBasis
    from .trajectory import TrajectoryScorer

    rng = np.random.default_rng(0)
    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    points = rng.uniform(0.0, 20.0, (CALIBRATION_N, 2))
    values = np.exp(-0.5 * np.sum((points - [14.0, 6.0]) ** 2, axis=1) / 9.0) + 0.05 * rng.normal(size=CALIBRATION_N)
    posterior = GPPosterior.from_data(domain, points, values, GPHyperparameters((0.2, 0.2), 0.02, 0.0))
    problem = PlanningProblem(domain, np.array([10.0, 10.0]), 50.0, 200.0, horizon=horizon)
    scorer = TrajectoryScorer(posterior, AdaptiveEFE(), ObjectiveState(posterior.best_observed_value, problem.progress),
                              problem, SplineBasis(horizon))
    de = DEPlanner()
    de.plan(scorer, np.random.default_rng(0))
    cycles = [de.plan(scorer, np.random.default_rng(k)) for k in range(repeats)]
    plans_per_second = float(np.median([c.nfev / c.time_s for c in cycles]))
    per_start = {}
    for solver in ("newton", "ipopt"):
        planner = CasadiPlanner(starts=4, solver=solver)
        planner.plan(scorer, np.random.default_rng(0))  # builds the NLP
        per_start[solver] = float(np.median([planner.plan(scorer, np.random.default_rng(k)).time_s / planner.starts
                                             for k in range(repeats)])) * plans_per_second
    return PlanningRates(plans_per_second, per_start["newton"], per_start["ipopt"])


def planning_rates(horizon: int, remeasure: bool = False) -> PlanningRates:
    """This machine's rates at ``horizon``: from the cache file, else measured and cached (so
    every run of a sweep, and its resume, converts time to work alike)."""
    path = cache_path()
    try:
        cached = json.loads(path.read_text())
    except (OSError, ValueError):
        cached = {}
    key = str(horizon)
    entry = cached.get(key)
    complete = isinstance(entry, dict) and entry.get("plans_per_ipopt_start") is not None
    if remeasure or not complete:
        cached[key] = asdict(measure_rates(horizon))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_text(json.dumps(cached, indent=1))
            os.replace(tmp, path)
        except OSError:
            pass  # no cache: measured again next time
    return PlanningRates(**cached[key])


def plans_in(seconds: float, rates: PlanningRates) -> int:
    """Scored plans that ``seconds`` of planning buys."""
    return int(math.floor(seconds * rates.plans_per_second))
