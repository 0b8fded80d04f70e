"""What every planner returns: a small result in the spirit of ``scipy.optimize.OptimizeResult``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    """

    via_points: np.ndarray
    first_segment: np.ndarray
    score: float
    feasible: bool
    nfev: int
    time_s: float
    message: str
