"""Candidate paths: a natural cubic spline through the pose and n via-points, as basis matrices.

The spline uses uniform knots ``t = 0, 1, ..., n`` through the control points ``P_0`` (the
rover's position) and ``P_1..P_n`` (the via-points). With uniform knots its second derivatives
``M = G P`` are a fixed linear map of the control points, so every position and derivative on
the path is a fixed linear combination of them: ``x(i, s) = B(i, s) @ P``. The same basis
matrices serve numpy (batched with einsum) and, later, a symbolic optimiser.

On segment ``i`` with local parameter ``s in [0, 1]``::

    x(s)  = (1 - s) P_i + s P_{i+1} + ((1 - s)^3 - (1 - s)) M_i / 6 + (s^3 - s) M_{i+1} / 6
    x'(s) = P_{i+1} - P_i - (3 (1 - s)^2 - 1) M_i / 6 + (3 s^2 - 1) M_{i+1} / 6

Segment arc lengths ``dl_i = int_0^1 |x'(s)| ds`` by a composite Gauss-Legendre rule graded
geometrically toward the segment's speed minima. A plain rule loses accuracy on sharp turns:
there the speed ``|x'|`` nearly vanishes and is nearly a kink (``sqrt(e^2 + c^2 t^2)``), which
no fixed polynomial rule resolves (24 Gauss nodes miss by up to 2e-3 relative on random
plans). Panels that shrink geometrically toward each minimum keep the near-singularity a fixed
relative distance from every panel, so the error stays below 1e-7 whatever the turn
(hp-quadrature). ``|x'|^2`` is a quartic in ``s``: its at most two local minima come from a
grid search refined by Newton steps.

Shapes: ``control: (..., n + 1, 2)`` metres; via-points ``(..., n, 2)``; lengths ``(..., n)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .energy import ENERGY_RESERVE, HEIGHT_EPS, EnergyModel, TerrainGrid, height_sample_basis
from .traversability import SlopeLimit, slope_excess

# The graded rule (96 nodes a segment): on 4,500 random segments, sharp turns included, its
# worst relative error is 1.4e-7 against adaptive quadrature.
QUADRATURE_ORDER = 6  # Gauss-Legendre nodes per panel
GRADING_RATIO = 0.1  # panel widths shrink by this factor toward a speed minimum
GRADING_LEVELS = 2  # graded panels per side beyond the outermost; the innermost spans 0.01
MAX_PANEL = 0.5  # no panel wider than half its side
SLOWEST_POINT_GRID = 33
NEWTON_STEPS = 1
# Plans built on a limit miss it by ~1e-14 m, far inside 1e-9.
FEASIBILITY_TOLERANCE = 1e-9  # metres: rounding, not slack
DOMAIN_CHECKS_PER_SEGMENT = 12
SEARCH_BOXES = ("feasible", "domain")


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
        search_box: the optimisers' box per via-point, ``"feasible"`` (the smallest box that
            holds every feasible plan) or ``"domain"`` (the whole domain, the paper's literal
            ``[0, 20]^2``); see :meth:`search_bounds`.
        segment_samples: waypoints of a first segment, as the world's action takes them.
        teammate_segments: ``(M, 2)`` polylines, m: the segments teammates are driving, and a
            stopped teammate's position as ``(1, 2)``. The first segment keeps at least
            ``separation`` m from each, or, from one the rover is already closer to than
            that, no closer than it is (so it can always stay or move away); a fleet's rover
            only, empty alone.
        energy: an :class:`~planners.energy.EnergyModel`, or None (a distance budget). With
            one, ``traveled``, ``budget`` and so ``remaining`` are Wh, ``progress`` is the
            energy spent over the budget, the budget constraint is ``sum_i E_i (1 +
            ENERGY_RESERVE) <= remaining`` on the segments' predicted energies ``E_i``
            (:meth:`~planners.energy.EnergyModel.segment_energies`), and the objective is per
            Wh (:attr:`cost_floor`). ``L_max`` and ``delta`` stay metres.
        heading: the rover's yaw, rad (the first segment's turn starts from it), or None.
        terrain: a :class:`~planners.energy.TerrainGrid`: the ground the energies climb and
            the slope limit is checked on, or None (flat).
        slope_limit: a :class:`~planners.traversability.SlopeLimit`: every check point of
            every segment keeps the footprint's tilt within it on ``terrain``
            (:func:`~planners.traversability.slope_excess`); None, or a terrain that cannot
            break it (:attr:`slope_binds`), checks nothing.
    """

    domain: np.ndarray
    start: np.ndarray
    traveled: float
    budget: float
    max_segment_length: float = 5.0
    horizon: int = 3
    min_segment_length: float = 0.3
    search_box: str = "feasible"
    segment_samples: int = 32
    teammate_segments: tuple = ()
    separation: float = 1.5
    energy: EnergyModel | None = None
    heading: float | None = None
    terrain: TerrainGrid | None = None
    slope_limit: SlopeLimit | None = None

    @cached_property
    def slope_binds(self) -> bool:
        """Whether the slope limit can rule out a plan here (a limit, and ground that can
        break it: :meth:`~planners.traversability.SlopeLimit.binds`)."""
        return self.slope_limit is not None and self.slope_limit.binds(self.terrain)

    @cached_property
    def start_tilt(self) -> float:
        """``tan`` of the footprint's worst tilt at the start (0 without a binding limit)."""
        if not self.slope_binds:
            return 0.0
        return float(self.slope_limit.worst_tilt(self.terrain, self.start))

    @cached_property
    def teammates_in_reach(self) -> tuple[tuple, np.ndarray]:
        """``(segments, clearances (J,))``: the teammates' segments the first segment could come
        within ``separation`` of (it stays within ``min(L_max, B - l)`` of the start, so one
        farther than that plus the separation cannot be too close; a stopped rover's point as
        a polyline of two equal points), and the metres it keeps from each: ``min(separation,
        the start's distance from it)``."""
        reach = self.first_segment_reach + self.separation
        segments, clearances = [], []
        for segment in self.teammate_segments:
            segment = np.asarray(segment, dtype=float).reshape(-1, 2)
            if len(segment) == 1:
                segment = np.repeat(segment, 2, axis=0)
            gap = float(_distances_to_polylines(self.start[None], (segment,))[0, 0])
            if gap < reach:
                segments.append(segment)
                clearances.append(min(self.separation, gap))
        return tuple(segments), np.array(clearances)

    @property
    def remaining(self) -> float:
        return max(self.budget - self.traveled, 0.0)

    @property
    def progress(self) -> float:
        return min(self.traveled / self.budget, 1.0)

    @property
    def usable_energy(self) -> float:
        """Wh a plan may be predicted to spend: ``remaining / (1 + ENERGY_RESERVE)``."""
        return self.remaining / (1.0 + ENERGY_RESERVE)

    @property
    def cost_floor(self) -> float:
        """The objective's floor on a segment's cost: ``delta`` metres, or with an energy
        model the Wh of a straight ``delta``-metre segment and its reading."""
        if self.energy is None:
            return self.min_segment_length
        return self.energy.floor(self.min_segment_length)

    def segment_costs(self, basis: SplineBasis, control: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        """``(..., n)`` what each segment of the splines through ``control (..., n + 1, 2)``
        costs the budget and the objective: its arc length, metres, or with an energy model
        its predicted energy, Wh (its reading included). ``lengths (..., n)``: the arc
        lengths, if already computed."""
        if lengths is None:
            lengths = basis.segment_lengths(control)
        if self.energy is None:
            return lengths
        return self.energy.segment_energies(basis, control, self.heading, self.terrain, lengths)

    def via_point_reach(self) -> np.ndarray:
        """``(n,)`` metres: how far from the start each via-point of a feasible plan can lie.

        A distance budget: ``B - l`` (the path to it is at least that straight line), the first
        also within ``L_max``. An energy budget: each of the ``n`` segments costs at least
        :attr:`~planners.energy.EnergyModel.fixed_energy` plus the per-metre coefficient times
        its length (its other features are at least 0), so the path to any via-point, and so
        the via-point, lies within ``energy.reach(usable - (n - 1) fixed)``; the first also
        within ``L_max``.
        """
        if self.energy is None:
            reach = np.full(self.horizon, self.remaining)
            reach[0] = min(self.max_segment_length, self.remaining)
            return reach
        others_fixed = (self.horizon - 1) * self.energy.fixed_energy
        reach = np.full(self.horizon, self.energy.reach(self.usable_energy - others_fixed))
        reach[0] = min(self.max_segment_length, reach[0])
        return reach

    @property
    def first_segment_reach(self) -> float:
        """Metres a first segment can be long: ``min(L_max, B - l)``, or with an energy model
        ``min(L_max, energy.reach(usable energy))`` (what one segment alone may spend)."""
        if self.energy is None:
            return min(self.max_segment_length, self.remaining)
        return min(self.max_segment_length, self.energy.reach(self.usable_energy))

    def search_bounds(self) -> np.ndarray:
        """``(n, 2, 2)`` per-via-point boxes: ``[[x_lo, x_hi], [y_lo, y_hi]]`` metres.

        ``"feasible"``: via-point ``i`` lies within :meth:`via_point_reach` of the start (with
        a distance budget ``min(L_max, B - l)`` for ``V_1``, ``B - l`` for the others);
        intersected with the domain, these boxes exclude no feasible plan. ``"domain"``: the
        domain for every via-point.
        """
        if self.search_box == "domain":
            return np.broadcast_to(self.domain, (self.horizon, 2, 2)).copy()
        reach = self.via_point_reach()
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
        # Panels on a unit side, as distances from s*: graded [r^(k+1), r^k] down to [0, r^L],
        # each split into pieces no wider than MAX_PANEL (a milder second dip in speed, away
        # from s*, then still meets enough nodes).
        graded = np.append(GRADING_RATIO ** np.arange(GRADING_LEVELS + 1), 0.0)[::-1]
        edges = np.unique(np.concatenate([
            np.linspace(a, b, int(np.ceil((b - a) / MAX_PANEL - 1e-9)) + 1)
            for a, b in zip(graded[:-1], graded[1:])
        ]))
        lower, width = edges[:-1], np.diff(edges)
        self.graded_distances = (lower[:, None] + width[:, None] * 0.5 * (nodes + 1.0)).ravel()
        self.graded_weights = (width[:, None] * 0.5 * weights).ravel()
        self.slowest_point_grid = np.linspace(0.0, 1.0, SLOWEST_POINT_GRID)
        self._grid_powers = self.slowest_point_grid[None, :] ** np.arange(5)[:, None]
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

    def velocity_basis(self, params: np.ndarray) -> np.ndarray:
        """``(n, S, n + 1)``: rows mapping control points to ``x'(i, s)`` at ``params: (S,)``
        (``b_0 + b_1 s + b_2 s^2``, :attr:`velocity_coefficient_basis`)."""
        s = np.asarray(params, dtype=float)
        powers = np.stack([np.ones_like(s), s, s * s], axis=1)  # (S, 3)
        return powers @ self.velocity_coefficient_basis.reshape(self.horizon, 3, -1)

    @cached_property
    def velocity_coefficient_basis(self) -> np.ndarray:
        """``(n * 3, n + 1)``: rows giving ``b_0, b_1, b_2`` of ``x'(i, s) = b_0 + b_1 s + b_2 s^2``.

        From the segment formula: ``b_0 = P_{i+1} - P_i - M_i / 3 - M_{i+1} / 6``,
        ``b_1 = M_i``, ``b_2 = (M_{i+1} - M_i) / 2``.
        """
        n, g = self.horizon, self.second_derivative_map
        rows = np.zeros((n, 3, n + 1))
        for i in range(n):
            rows[i, 0, i + 1] += 1.0
            rows[i, 0, i] -= 1.0
            rows[i, 0] -= g[i] / 3.0 + g[i + 1] / 6.0
            rows[i, 1] = g[i]
            rows[i, 2] = (g[i + 1] - g[i]) / 2.0
        return rows.reshape(-1, n + 1)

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

    def velocity_coefficients(self, control: np.ndarray) -> np.ndarray:
        """``(..., n, 3, 2)``: ``b_0, b_1, b_2`` of each segment's velocity polynomial."""
        coefficients = self.velocity_coefficient_basis @ control
        return coefficients.reshape(*coefficients.shape[:-2], self.horizon, 3, 2)

    # |x'(s)|^2 = G00 + 2 G01 s + (G11 + 2 G02) s^2 + 2 G12 s^3 + G22 s^4 with G_ij = b_i . b_j:
    # products of the six velocity coefficients (pairs below), mapped to the five powers.
    _pair_rows = np.array([0, 1, 0, 1, 2, 3, 0, 1, 2, 3, 4, 5])
    _pair_cols = np.array([0, 1, 2, 3, 2, 3, 4, 5, 4, 5, 4, 5])
    _side_signs = np.array([-1.0, 1.0, -1.0, 1.0])

    @cached_property
    def _speed_polynomial_map(self) -> np.ndarray:
        """``(12, 5)``: coefficient products (``_pair_rows * _pair_cols``) to powers of ``s``."""
        m = np.zeros((12, 5))
        m[[0, 1], 0] = 1.0  # b0.b0
        m[[2, 3], 1] = 2.0  # 2 b0.b1
        m[[4, 5], 2] = 1.0  # b1.b1
        m[[6, 7], 2] = 2.0  # 2 b0.b2
        m[[8, 9], 3] = 2.0  # 2 b1.b2
        m[[10, 11], 4] = 1.0  # b2.b2
        return m

    def speed_polynomials(self, coefficients: np.ndarray) -> np.ndarray:
        """``(S, 5)``: ``c_0..c_4`` of ``|x'(s)|^2 = sum_k c_k s^k`` per segment, from velocity
        coefficients ``(..., n, 3, 2)`` (segments flattened, ``S = prod(...) * n``)."""
        flat = coefficients.reshape(-1, 6)  # b0x b0y b1x b1y b2x b2y
        return (flat[:, self._pair_rows] * flat[:, self._pair_cols]) @ self._speed_polynomial_map

    def slowest_points(self, speed_polynomials: np.ndarray) -> np.ndarray:
        """``(S, 2)``: the (at most two) local minima ``s1 <= s2`` of each segment's speed.

        ``q(s) = |x'(s)|^2`` is a quartic, so it has at most two local minima in [0, 1]: the
        two lowest local minima on a grid, refined by a Newton step on ``q'``. With a single
        minimum, ``s1 = s2``. (A poor split point costs accuracy, never correctness.)
        """
        c = speed_polynomials
        speed2 = c @ self._grid_powers
        interior = (speed2[:, 1:-1] <= speed2[:, :-2]) & (speed2[:, 1:-1] <= speed2[:, 2:])
        is_min = np.column_stack([speed2[:, 0] <= speed2[:, 1], interior, speed2[:, -1] <= speed2[:, -2]])
        masked = np.where(is_min, speed2, np.inf)
        rows = np.arange(len(masked))
        first = np.argmin(masked, axis=1)
        masked[rows, first] = np.inf
        second = np.argmin(masked, axis=1)
        second = np.where(masked[rows, second] < np.inf, second, first)
        s = self.slowest_point_grid[np.column_stack([first, second])]
        c1, c2, c3, c4 = c[:, 1:2], 2.0 * c[:, 2:3], 3.0 * c[:, 3:4], 4.0 * c[:, 4:5]
        for _ in range(NEWTON_STEPS):
            slope = c1 + s * (c2 + s * (c3 + s * c4))
            curvature = c2 + s * (2.0 * c3 + s * 3.0 * c4)
            s = np.clip(s - slope / (np.abs(curvature) + 1e-300), 0.0, 1.0)
        return np.sort(s, axis=1)

    def split_points(self, control: np.ndarray) -> np.ndarray:
        """``(S, 2)``: :meth:`slowest_points` of every segment of ``control (..., n + 1, 2)``
        (segments flattened), where the arc-length quadrature splits them."""
        return self.slowest_points(self.speed_polynomials(self.velocity_coefficients(control)))

    def quadrature_rule(self, speed_polynomials: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(nodes (S, 4, K), side_lengths (S, 4))``: every segment's graded rule.

        Four sides, each graded toward a speed minimum: ``[0, s1]`` and ``[s1, m]`` toward
        ``s1``, ``[m, s2]`` and ``[s2, 1]`` toward ``s2``, with ``m = (s1 + s2) / 2``. A side
        of length ``T`` uses nodes ``origin -+ T d_k`` and weights ``T w_k``
        (:attr:`graded_distances`, :attr:`graded_weights`).
        """
        slowest = self.slowest_points(speed_polynomials)
        s1, s2 = slowest[:, 0:1], slowest[:, 1:2]
        half = 0.5 * (s2 - s1)
        sides = np.concatenate([s1, half, half, 1.0 - s2], axis=1)
        origins = np.concatenate([s1, s1, s2, s2], axis=1)
        nodes = (sides * self._side_signs)[:, :, None] * self.graded_distances
        nodes += origins[:, :, None]
        return nodes, sides

    def segment_lengths(self, control: np.ndarray) -> np.ndarray:
        """``(..., n)`` arc length of each segment, metres (graded Gauss-Legendre quadrature)."""
        c = self.speed_polynomials(self.velocity_coefficients(control))
        nodes, sides = self.quadrature_rule(c)
        c = c[:, :, None, None]
        speed = nodes * c[:, 4]  # Horner for |x'|^2, in place: these are the big arrays
        for k in (3, 2, 1):
            speed += c[:, k]
            speed *= nodes
        speed += c[:, 0]
        np.maximum(speed, 0.0, out=speed)
        np.sqrt(speed, out=speed)
        per_side = speed @ self.graded_weights
        return np.sum(per_side * sides, axis=1).reshape(control.shape[:-2] + (self.horizon,))

    def domain_check_points(self, control: np.ndarray) -> np.ndarray:
        """``(..., n * S, 2)`` points along every segment at which the domain is enforced."""
        return self.domain_check_basis @ control

    def evaluate(self, control: np.ndarray, segment: int, params: np.ndarray) -> np.ndarray:
        """``(..., S, 2)`` positions on ``segment`` at local ``params: (S,)``."""
        basis = self.position_basis(params)[segment]
        return np.einsum("sk,...kd->...sd", basis, control)

    def sample_segment(self, control: np.ndarray, segment: int, num: int) -> np.ndarray:
        """``(num, 2)`` points equally spaced in arc length along one segment, ends included."""
        return resample_polyline(self.evaluate(control, segment, np.linspace(0.0, 1.0, 8 * num + 1)), num)


def constraint_violation(problem: PlanningProblem, basis: SplineBasis,
                         control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each plan is from feasible (0 when feasible) and its segment lengths.

    The constraints: ``dl_1 <= L_max``, the budget (``sum_i dl_i <= B - l``, or with an energy
    model ``sum_i E_i (1 + ENERGY_RESERVE) <= remaining``), every domain-check point inside
    the domain, (in a fleet) the first segment's check points at least ``separation`` m
    from every teammate's segment, and (with a binding slope limit) the footprint's tilt
    within it along every segment. Returns ``(violation (...,), lengths (..., n) metres)``:
    the violation is the sum of each constraint's excess in its own unit, metres, except the
    energy budget's, Wh, and the slope's, a sum of tangents (feasible is ``violation <= FEASIBILITY_TOLERANCE`` either way).
    """
    violation, lengths, _ = constraint_violation_and_costs(problem, basis, control)
    return violation, lengths


def constraint_violation_and_costs(problem: PlanningProblem, basis: SplineBasis,
                                   control: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`constraint_violation` and each segment's cost, in one pass: ``(violation (...,),
    lengths (..., n) metres, costs (..., n))``, the costs the lengths themselves (metres), or
    with an energy model the segments' predicted energies (Wh)."""
    lengths = basis.segment_lengths(control)
    points = basis.domain_check_points(control)
    lo, hi = problem.domain[:, 0], problem.domain[:, 1]
    outside = np.maximum(lo - points, 0.0) + np.maximum(points - hi, 0.0)
    costs = problem.segment_costs(basis, control, lengths)
    if problem.energy is None:
        over_budget = np.maximum(lengths.sum(axis=-1) - problem.remaining, 0.0)
    else:
        over_budget = np.maximum(costs.sum(axis=-1) * (1.0 + ENERGY_RESERVE) - problem.remaining, 0.0)
    violation = (
        np.maximum(lengths[..., 0] - problem.max_segment_length, 0.0)
        + over_budget
        + outside.sum(axis=(-1, -2))
    )
    near, clearances = problem.teammates_in_reach
    if near:
        first = points[..., : points.shape[-2] // problem.horizon, :]  # the first segment's checks
        violation = violation + _separation_violation(first, near, clearances)
    if problem.slope_binds:
        violation = violation + slope_excess(problem, basis, control)
    return violation, lengths, costs


ENERGY_BISECTIONS = 40  # halvings of the scale's bracket on terrain: to ~1e-12 of it


def largest_feasible_scale(problem: PlanningProblem, basis: SplineBasis, via_points: np.ndarray) -> np.ndarray:
    """``(K,)`` for each plan of ``via_points (K, n, 2)``, the largest ``t`` in ``[0, 1]`` for
    which the plan scaled about the start (``start + t (V - start)``) meets the length and
    domain constraints: the same plan's shape, as large as the budget, ``L_max`` and the
    domain allow.

    The spline is linear in its control points, so scaling them about the start scales the
    whole path: every segment length by ``t`` (the quadrature's nodes sit at the speed's
    minima, which scaling leaves in place) and every domain-check point's offset from the start
    by ``t``. So ``t = min(1, L_max / dl_1, (B - l) / sum dl, the domain's own limit per check
    point)`` in closed form. A teammate's keep-out region is not convex and is not accounted
    for: check the scaled plans' feasibility where there is one.

    With an energy model, the tangents' directions do not change with ``t``, so the plan's
    energy is ``A + t B + C(t)``: ``A`` its segments, turns and readings, ``B`` its length's
    price, ``C(t)`` its climb's and descent's. Flat (no terrain), ``C = 0`` and the energy
    limit is ``(usable - A) / B`` in closed form. On terrain ``C(t)`` need not be monotone, so
    the rule brackets ``t``: below by the limit ``C`` cannot break (each height step at most
    the terrain's :attr:`~planners.energy.TerrainGrid.max_slope` times its chord, plus the
    smoothing's ``HEIGHT_EPS``), above by the flat limit (``C >= 0``); the upper end is taken
    if its plan is within the budget, else :data:`ENERGY_BISECTIONS` bisection steps keep the
    lower end within it. The scaled plan is always within the energy budget (up to rounding),
    and the scale is the largest that is when the energy rises with ``t`` throughout (always on
    the flat); otherwise it is at least the lower bound.
    """
    via_points = np.asarray(via_points, dtype=float)
    control = basis.control_points(problem.start, via_points)
    lengths = basis.segment_lengths(control)
    offsets = basis.domain_check_points(control) - problem.start  # (K, C, 2)
    room_up, room_down = problem.domain[:, 1] - problem.start, problem.domain[:, 0] - problem.start
    with np.errstate(divide="ignore", invalid="ignore"):
        domain_limit = np.where(offsets > 0, room_up / offsets, np.where(offsets < 0, room_down / offsets, np.inf))
        if problem.energy is None:
            budget_limit = problem.remaining / lengths.sum(axis=-1)
        else:
            budget_limit, safe_limit = _energy_scale_limits(problem, basis, control, lengths)
        limits = np.stack([problem.max_segment_length / lengths[:, 0],
                           budget_limit,
                           domain_limit.min(axis=(-1, -2))], axis=-1)
    scale = np.clip(np.nan_to_num(limits.min(axis=-1), nan=1.0, posinf=1.0), 0.0, 1.0)
    if problem.energy is None or problem.terrain is None:
        return scale
    with np.errstate(divide="ignore", invalid="ignore"):
        limits[:, 1] = safe_limit
    lower = np.minimum(np.clip(np.nan_to_num(limits.min(axis=-1), nan=1.0, posinf=1.0), 0.0, 1.0), scale)
    return _bisect_energy_scale(problem, basis, control, lengths, lower, scale)


def _energy_scale_limits(problem: PlanningProblem, basis: SplineBasis, control: np.ndarray,
                         lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(flat (K,), safe (K,))``: the energy budget's limit on the scale ignoring the climb
    (exact without terrain), and on terrain one the climb cannot break (the plan's energy
    ``A + t B + C(t)``; see :func:`largest_feasible_scale`)."""
    energy, usable = problem.energy, problem.usable_energy
    features = energy.spline_features(basis, control, problem.heading, None, lengths)  # flat
    coefficients = np.asarray(energy.coefficients)
    fixed = features.copy()
    fixed[..., 1] = 0.0  # the length's column: what scales
    constant = (fixed @ coefficients + energy.reading_energy).sum(axis=-1)
    per_scale = coefficients[1] * lengths.sum(axis=-1)
    flat = (usable - constant) / per_scale
    if problem.terrain is None:
        return flat, flat
    rows = height_sample_basis(basis)  # (n, S, n + 1)
    positions = (rows.reshape(-1, rows.shape[-1]) @ control).reshape(control.shape[:-2] + rows.shape[:2] + (2,))
    chords = np.linalg.norm(np.diff(positions, axis=-2), axis=-1).sum(axis=(-1, -2))
    steepest_price = max(coefficients[3], coefficients[4])
    smoothing = steepest_price * HEIGHT_EPS * positions.shape[-3] * (positions.shape[-2] - 1)
    safe = (usable - constant - smoothing) / (per_scale + steepest_price * problem.terrain.max_slope * chords)
    return flat, safe


def _bisect_energy_scale(problem: PlanningProblem, basis: SplineBasis, control: np.ndarray, lengths: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``(K,)``: ``upper`` where its scaled plan is within the energy budget, else a scale in
    ``[lower, upper)`` that is, by bisection (``lower``'s plans are)."""
    start = problem.start

    def within_budget(scale):
        scaled = start + scale[:, None, None] * (control - start)
        costs = problem.energy.segment_energies(basis, scaled, problem.heading, problem.terrain,
                                                scale[:, None] * lengths)
        return costs.sum(axis=-1) * (1.0 + ENERGY_RESERVE) <= problem.remaining

    done = within_budget(upper)
    lower, upper = np.where(done, upper, lower), upper.copy()
    for _ in range(ENERGY_BISECTIONS):
        if done.all():
            break
        middle = 0.5 * (lower + upper)
        ok = within_budget(middle)
        lower, upper = np.where(ok, middle, lower), np.where(ok, upper, middle)
        done |= upper - lower <= 1e-12
    return lower


def _separation_violation(points: np.ndarray, segments: tuple, clearances: np.ndarray) -> np.ndarray:
    """``(...,)`` the metres by which ``points (..., S, 2)`` come closer than ``clearances[j]``
    to the polyline ``segments[j]``, summed over points and polylines. Only the points within
    a clearance of a polyline's bounding box can come that close; the others are skipped."""
    flat = points.reshape(-1, 2)
    close = np.zeros(len(flat), dtype=bool)
    for segment, clearance in zip(segments, clearances):
        lo, hi = segment.min(axis=0) - clearance, segment.max(axis=0) + clearance
        close |= np.all((flat >= lo) & (flat <= hi), axis=1)
    out = np.zeros(len(flat))
    if close.any():
        gaps = _distances_to_polylines(flat[close], segments)
        out[close] = np.maximum(clearances - gaps, 0.0).sum(axis=-1)
    return out.reshape(points.shape[:-1]).sum(axis=-1)


def straight_plan(problem: PlanningProblem, toward: np.ndarray, basis: SplineBasis | None = None) -> np.ndarray:
    """``(n, 2)`` equally spaced via-points on the straight line from the start toward ``toward``.

    Collinear, equally spaced control points make the spline that very line at constant speed.
    Its total length is ``min(B - l, n L_max, distance to the domain's edge)``, so the plan is
    feasible and spends as much of the remaining budget as it may. With an energy model, the
    line of length ``min(n L_max, distance to the edge)`` is scaled by its
    :func:`largest_feasible_scale` (``basis``: the problem's horizon's, built if not given):
    a line spends ``A + t B`` on the flat, so it is then as long as the energy allows. Only
    when the segments' fixed costs and the first one's turn alone exceed the energy left is
    no line feasible; the plan is then the start itself, repeated.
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
    steps = np.arange(1, problem.horizon + 1) / problem.horizon
    if problem.energy is not None:
        total = max(min(problem.horizon * problem.max_segment_length, float(exits.min())), 0.0)
        line = problem.start + np.outer(steps * total, unit)
        scale = largest_feasible_scale(problem, basis or SplineBasis(problem.horizon), line[None])[0]
        return problem.start + scale * (line - problem.start)
    total = max(min(problem.remaining, problem.horizon * problem.max_segment_length, float(exits.min())), 0.0)
    return problem.start + np.outer(steps * total, unit)


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """``(...,)`` distance from each of ``points (..., 2)`` to the polyline ``(K, 2)``, metres."""
    points, polyline = np.asarray(points, dtype=float), np.asarray(polyline, dtype=float)
    if len(polyline) == 1:
        return np.linalg.norm(points - polyline[0], axis=-1)
    a, b = polyline[:-1], polyline[1:]
    edge = b - a
    squared = np.maximum((edge**2).sum(axis=1), 1e-300)
    t = np.clip(((points[..., None, :] - a) * edge).sum(axis=-1) / squared, 0.0, 1.0)  # (..., K-1)
    nearest = a + t[..., None] * edge
    return np.linalg.norm(points[..., None, :] - nearest, axis=-1).min(axis=-1)


def _distances_to_polylines(points: np.ndarray, polylines: tuple) -> np.ndarray:
    """``(M, J)`` distance from each of ``points (M, 2)`` to each of ``J`` polylines (each
    ``(K_j, 2)``, ``K_j >= 2``), metres: :func:`distance_to_polyline` for all at once, in
    components. It is twice as fast, which the separation check in every scored plan needs,
    and equal to it up to rounding; the tracking error, recorded in results bit for bit, keeps
    :func:`distance_to_polyline`."""
    edges = [(np.asarray(p, dtype=float)[:-1], np.diff(np.asarray(p, dtype=float), axis=0)) for p in polylines]
    (ax, ay), (ex, ey) = np.concatenate([a for a, _ in edges]).T, np.concatenate([e for _, e in edges]).T
    starts = np.cumsum([0] + [len(a) for a, _ in edges[:-1]])  # each polyline's first edge
    squared = np.maximum(ex * ex + ey * ey, 1e-300)
    px, py = points[:, 0, None] - ax, points[:, 1, None] - ay
    t = np.clip((px * ex + py * ey) / squared, 0.0, 1.0)
    dx, dy = px - t * ex, py - t * ey
    return np.sqrt(np.minimum.reduceat(dx * dx + dy * dy, starts, axis=-1))


def polyline_length(points: np.ndarray) -> float:
    """Length of the polyline through ``points: (K, 2)``, metres."""
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def resample_polyline(points: np.ndarray, num: int) -> np.ndarray:
    """``(num, 2)`` points equally spaced in arc length along the polyline ``points: (K, 2)``,
    ends included (corners between the samples are cut)."""
    points = np.asarray(points, dtype=float)
    cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    targets = np.linspace(0.0, cumulative[-1], num)
    return np.stack([np.interp(targets, cumulative, points[:, d]) for d in range(2)], axis=-1)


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
        # Ties move only which straight edge gets a sample; the polyline is unchanged.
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
    "FEASIBILITY_TOLERANCE", "PlanningProblem", "SplineBasis", "constraint_violation",
    "constraint_violation_and_costs", "largest_feasible_scale", "straight_plan",
    "distance_to_polyline", "polyline_length", "resample_polyline", "densify_polyline", "arc_length_floor",
]
