"""The trajectory objective: per-metre score along the fantasy path, for a batch of plans.

``J(V) = sum_i score(mu_i, s_i^2) / max(dl_i, delta)`` with ``mu_i, s_i^2`` the GP mean and
fantasy variance at via-point ``i`` (:meth:`planners.gp.GPPosterior.fantasy_path_moments`) and
``dl_i`` the spline arc length of segment ``i``. Every optimiser scores plans here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gp import GPPosterior
from .objectives import ObjectiveState
from .paths import FEASIBILITY_TOLERANCE, PlanningProblem, SplineBasis, arc_length_floor, constraint_violation


@dataclass(frozen=True)
class PlanScores:
    """Scores of ``P`` plans: ``values (P,)`` J, ``violation (P,)`` metres (feasible up to
    ``FEASIBILITY_TOLERANCE``, 1 nm of rounding),
    ``segment_lengths (P, n)`` metres."""

    values: np.ndarray
    violation: np.ndarray
    segment_lengths: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        return self.violation <= FEASIBILITY_TOLERANCE


@dataclass(frozen=True, eq=False)
class TrajectoryScorer:
    """Scores candidate via-points for one planning cycle (belief, pose, budget, objective)."""

    posterior: GPPosterior
    objective: object
    state: ObjectiveState
    problem: PlanningProblem
    basis: SplineBasis

    def point_scores(self, via_points: np.ndarray) -> np.ndarray:
        """``(P, n)`` per-point scores along each fantasy path."""
        means, variances = self.posterior.fantasy_path_moments(via_points)
        return self.objective(means, variances, self.state)

    def score(self, via_points: np.ndarray) -> PlanScores:
        """Score ``via_points: (P, n, 2)`` metres in one batched call."""
        via_points = np.asarray(via_points, dtype=float)
        control = self.basis.control_points(self.problem.start, via_points)
        violation, lengths = constraint_violation(self.problem, self.basis, control)
        per_metre = self.point_scores(via_points) / arc_length_floor(
            lengths, self.problem.min_segment_length)
        return PlanScores(per_metre.sum(axis=-1), violation, lengths)
