"""Candidate paths: a natural cubic spline through the pose and n via-points, as basis matrices.

The spline uses uniform knots ``t = 0, 1, ..., n`` through the control points ``P_0`` (the
rover's position) and ``P_1..P_n`` (the via-points). With uniform knots its second derivatives
``M = G P`` are a fixed linear map of the control points, so every position and derivative on
the path is a fixed linear combination of them: ``x(i, s) = B(i, s) @ P``. The same basis
matrices serve numpy (batched with einsum) and, later, a symbolic optimiser.

On segment ``i`` with local parameter ``s in [0, 1]``::

    x(s)  = (1 - s) P_i + s P_{i+1} + ((1 - s)^3 - (1 - s)) M_i / 6 + (s^3 - s) M_{i+1} / 6
    x'(s) = P_{i+1} - P_i - (3 (1 - s)^2 - 1) M_i / 6 + (3 s^2 - 1) M_{i+1} / 6

Segment arc lengths ``dl_i = int_0^1 |x'(s)| ds`` by Gauss-Legendre quadrature.

Shapes: ``control: (..., n + 1, 2)`` metres; via-points ``(..., n, 2)``; lengths ``(..., n)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

QUADRATURE_ORDER = 24
FEASIBILITY_TOLERANCE = 1e-9  # metres: rounding, not slack
DOMAIN_CHECKS_PER_SEGMENT = 12


@dataclass(frozen=True)
class PlanningProblem:
    """One planning cycle's geometry and limits.

    Attributes:
        domain: ``(2, 2)`` ``[[x_min, x_max], [y_min, y_max]]``, metres.
        start: ``(2,)`` the rover's position, metres.
        traveled: distance traveled so far, metres.
        budget: the travel budget ``B``, metres.
        max_segment_length: ``L_max``, cap on the first segment, metres.
        horizon: ``n``, the number of via-points.
        min_segment_length: ``delta``, the arc-length floor of the objective, metres.
    """

    domain: np.ndarray
    start: np.ndarray
    traveled: float
    budget: float
    max_segment_length: float = 5.0
    horizon: int = 3
    min_segment_length: float = 0.3

    @property
    def remaining(self) -> float:
        return max(self.budget - self.traveled, 0.0)

    @property
    def progress(self) -> float:
        return min(self.traveled / self.budget, 1.0)

    def search_bounds(self) -> np.ndarray:
        """``(n, 2, 2)`` per-via-point boxes that contain every feasible plan.

        A feasible ``V_1`` lies within ``min(L_max, B - l)`` of the start and every via-point
        within ``B - l``; intersected with the domain, these boxes exclude no feasible plan.
        """
        reach = np.full(self.horizon, self.remaining)
        reach[0] = min(self.max_segment_length, self.remaining)
        lo = np.maximum(self.start - reach[:, None], self.domain[:, 0])
        hi = np.minimum(self.start + reach[:, None], self.domain[:, 1])
        return np.stack([lo, hi], axis=-1)


class SplineBasis:
    """Basis matrices of the natural cubic spline through ``n + 1`` control points."""

    def __init__(self, horizon: int = 3, quadrature_order: int = QUADRATURE_ORDER,
                 domain_checks_per_segment: int = DOMAIN_CHECKS_PER_SEGMENT):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1 via-point, got {horizon}")
        self.horizon = horizon
        nodes, weights = np.polynomial.legendre.leggauss(quadrature_order)
        self.quadrature_nodes = 0.5 * (nodes + 1.0)
        self.quadrature_weights = 0.5 * weights
        self.domain_check_params = np.linspace(0.0, 1.0, domain_checks_per_segment + 1)[1:]

    @cached_property
    def second_derivative_map(self) -> np.ndarray:
        """``G: (n + 1, n + 1)`` with ``M = G P``; natural end conditions ``M_0 = M_n = 0``."""
        n = self.horizon
        g = np.zeros((n + 1, n + 1))
        if n >= 2:
            tri = 4.0 * np.eye(n - 1) + np.eye(n - 1, k=1) + np.eye(n - 1, k=-1)
            second_diff = np.zeros((n - 1, n + 1))
            for r in range(n - 1):
                second_diff[r, r : r + 3] = (6.0, -12.0, 6.0)
            g[1:n] = np.linalg.solve(tri, second_diff)
        return g

    def position_basis(self, params: np.ndarray) -> np.ndarray:
        """``(n, S, n + 1)``: rows mapping control points to ``x(i, s)`` at ``params: (S,)``."""
        s = np.asarray(params, dtype=float)
        n, g = self.horizon, self.second_derivative_map
        basis = np.zeros((n, len(s), n + 1))
        for i in range(n):
            basis[i, :, i] += 1.0 - s
            basis[i, :, i + 1] += s
            basis[i] += (((1.0 - s) ** 3 - (1.0 - s)) / 6.0)[:, None] * g[i]
            basis[i] += ((s**3 - s) / 6.0)[:, None] * g[i + 1]
        return basis

    def derivative_basis(self, params: np.ndarray) -> np.ndarray:
        """``(n, S, n + 1)``: rows mapping control points to ``x'(i, s)`` (per unit ``s``)."""
        s = np.asarray(params, dtype=float)
        n, g = self.horizon, self.second_derivative_map
        basis = np.zeros((n, len(s), n + 1))
        for i in range(n):
            basis[i, :, i] -= 1.0
            basis[i, :, i + 1] += 1.0
            basis[i] -= ((3.0 * (1.0 - s) ** 2 - 1.0) / 6.0)[:, None] * g[i]
            basis[i] += ((3.0 * s**2 - 1.0) / 6.0)[:, None] * g[i + 1]
        return basis

    @cached_property
    def quadrature_derivative_basis(self) -> np.ndarray:
        """``(n * Q, n + 1)``: derivative rows at every segment's quadrature nodes."""
        basis = self.derivative_basis(self.quadrature_nodes)
        return basis.reshape(-1, basis.shape[-1])

    @cached_property
    def domain_check_basis(self) -> np.ndarray:
        """``(n * S, n + 1)``: position rows at every segment's domain-check parameters."""
        basis = self.position_basis(self.domain_check_params)
        return basis.reshape(-1, basis.shape[-1])

    # ------------------------------------------------------------------------------------
    def control_points(self, start: np.ndarray, via_points: np.ndarray) -> np.ndarray:
        """``(..., n + 1, 2)`` control points from ``start: (2,)`` and ``via_points: (..., n, 2)``."""
        via_points = np.asarray(via_points, dtype=float)
        start = np.broadcast_to(np.asarray(start, dtype=float), via_points[..., :1, :].shape)
        return np.concatenate([start, via_points], axis=-2)

    def segment_lengths(self, control: np.ndarray) -> np.ndarray:
        """``(..., n)`` arc length of each segment, metres (Gauss-Legendre quadrature)."""
        velocity = self.quadrature_derivative_basis @ control  # (..., n * Q, 2)
        speed = np.sqrt(velocity[..., 0] ** 2 + velocity[..., 1] ** 2)
        return speed.reshape(*speed.shape[:-1], self.horizon, -1) @ self.quadrature_weights

    def domain_check_points(self, control: np.ndarray) -> np.ndarray:
        """``(..., n * S, 2)`` points along every segment at which the domain is enforced."""
        return self.domain_check_basis @ control

    def evaluate(self, control: np.ndarray, segment: int, params: np.ndarray) -> np.ndarray:
        """``(..., S, 2)`` positions on ``segment`` at local ``params: (S,)``."""
        basis = self.position_basis(params)[segment]
        return np.einsum("sk,...kd->...sd", basis, control)

    def sample_segment(self, control: np.ndarray, segment: int, num: int) -> np.ndarray:
        """``(num, 2)`` points equally spaced in arc length along one segment, ends included."""
        dense = self.evaluate(control, segment, np.linspace(0.0, 1.0, 8 * num + 1))
        cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        targets = np.linspace(0.0, cumulative[-1], num)
        return np.stack([np.interp(targets, cumulative, dense[:, d]) for d in range(2)], axis=-1)


def constraint_violation(problem: PlanningProblem, basis: SplineBasis,
                         control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each plan is from feasible (0 when feasible) and its segment lengths.

    The constraints: ``dl_1 <= L_max``, ``sum_i dl_i <= B - l`` and every domain-check point
    inside the domain. Returns ``(violation (...,) metres, lengths (..., n) metres)``.
    """
    lengths = basis.segment_lengths(control)
    points = basis.domain_check_points(control)
    lo, hi = problem.domain[:, 0], problem.domain[:, 1]
    outside = np.maximum(lo - points, 0.0) + np.maximum(points - hi, 0.0)
    violation = (
        np.maximum(lengths[..., 0] - problem.max_segment_length, 0.0)
        + np.maximum(lengths.sum(axis=-1) - problem.remaining, 0.0)
        + outside.sum(axis=(-1, -2))
    )
    return violation, lengths


def straight_plan(problem: PlanningProblem, toward: np.ndarray) -> np.ndarray:
    """``(n, 2)`` equally spaced via-points on the straight line from the start toward ``toward``.

    Collinear, equally spaced control points make the spline that very line at constant speed.
    Its total length is ``min(B - l, n L_max, distance to the domain's edge)``, so the plan is
    feasible and spends as much of the remaining budget as it may.
    """
    direction = np.asarray(toward, dtype=float) - problem.start
    if np.linalg.norm(direction) < 1e-9:
        direction = problem.domain.mean(axis=1) - problem.start
    if np.linalg.norm(direction) < 1e-9:
        direction = np.array([1.0, 0.0])
    unit = direction / np.linalg.norm(direction)
    with np.errstate(divide="ignore", invalid="ignore"):
        exits = np.where(unit > 0, (problem.domain[:, 1] - problem.start) / unit,
                         np.where(unit < 0, (problem.domain[:, 0] - problem.start) / unit, np.inf))
    total = max(min(problem.remaining, problem.horizon * problem.max_segment_length, float(exits.min())), 0.0)
    steps = np.arange(1, problem.horizon + 1) / problem.horizon
    return problem.start + np.outer(steps * total, unit)


def polyline_length(points: np.ndarray) -> float:
    """Length of the polyline through ``points: (K, 2)``, metres."""
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def densify_polyline(points: np.ndarray, num: int) -> np.ndarray:
    """``(num, 2)`` points along the polyline ``points: (K, 2)``, keeping every vertex.

    Each edge gets extra, equally spaced points in proportion to its length, so the result
    traces exactly the same polyline. Needs ``num >= K``.
    """
    points = np.asarray(points, dtype=float)
    if num < len(points):
        raise ValueError(f"cannot densify {len(points)} vertices into {num} points")
    edges = np.linalg.norm(np.diff(points, axis=0), axis=1)
    extra = np.zeros(len(edges), dtype=int)
    for _ in range(num - len(points)):  # greedy: split the edge with the longest pieces
        extra[np.argmax(edges / (extra + 1))] += 1
    out = [points[:1]]
    for a, b, k in zip(points[:-1], points[1:], extra):
        t = np.arange(1, k + 2)[:, None] / (k + 1)
        out.append(a + t * (b - a))
    return np.vstack(out)


def arc_length_floor(lengths: np.ndarray, delta: float) -> np.ndarray:
    """``max(dl, delta)``: the objective's floor on vanishingly short segments."""
    return np.maximum(lengths, delta)


__all__ = [
    "FEASIBILITY_TOLERANCE", "PlanningProblem", "SplineBasis", "constraint_violation", "straight_plan",
    "polyline_length", "densify_polyline", "arc_length_floor",
]
