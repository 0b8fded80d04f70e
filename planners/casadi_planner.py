"""A gradient-based planner over the same objective: CasADi's exact derivatives, multi-start,
refined by a batched trust-region Newton method (default) or IPOPT.

The via-points ``V (n, 2)`` are the decision variables. Everything the numpy scorer computes is
written symbolically, from the same basis matrices and the same GP state:

* the spline: control points ``[start; V]`` times :class:`~planners.paths.SplineBasis`'s
  matrices; arc lengths by the same graded Gauss-Legendre rule, whose split points (the speed
  minima) come from the same grid search and Newton step, written with ``if_else``;
* the fantasy path: ``c + k(V, X) alpha`` for the means (``c`` the GP's constant mean), ``L^-1 k(X, V)`` for the joint covariance,
  the sequential noisy conditioning for the variances (field units as the numpy GP);
* the per-point objective and ``J = sum_i score_i / max(dl_i, delta)``;
* with an energy budget, each segment's predicted energy (:mod:`planners.energy`: tangent
  angles, the terrain's heights as a table) in the budget row and in
  ``J = sum_i score_i / max(E_i, E_floor)`` (:class:`CasadiTrajectory`);
* with a binding slope limit, IPOPT's rows ``tan^2(tilt) - tan^2(allowed) <= 0`` at every slope
  check point (:mod:`planners.traversability`: the four wheel contacts' heights from the same
  table); the Newton solver's steps are accepted by the numpy check of the same limit.

The GP state enters as NLP parameters, padded to a multiple of ``PAD`` observations (padded
inputs sit far outside the domain, their kernel row is 0), so an NLP is built once per padded
size and objective, not per cycle (:attr:`CasadiPlanner.builds` counts).

``max(dl, delta)``: the NLP uses the smooth ``0.5 (dl + delta + sqrt((dl - delta)^2 + eps^2))``
with eps = 1 cm (at most 5 mm above the true max, equal away from the kink), so IPOPT sees
continuous second derivatives (both solvers plan on it); :meth:`CasadiTrajectory.objective`
with ``smooth=False`` is the exact floor, equal to the numpy score. IPOPT's NLP enforces the
domain at 3 of the 12 check points of each segment; candidates that graze the edge in between
are caught by the numpy check (the Newton solver accepts steps by that check alone). In the
NLP, the quadrature's split points are parameters, computed (as numpy does) at each solve's
start, or at each Newton iterate: they only place the quadrature nodes, and leaving the grid search out of the graph
makes the Hessian several times cheaper (with IPOPT, 65 against 75 ms a cycle). Whatever the
NLP uses, every plan is finally scored and checked by the shared numpy scorer: the planner
returns the best plan that scorer calls feasible, and never an infeasible one.
"""

from __future__ import annotations

import math
import time
from functools import cached_property
from typing import Annotated

import casadi as ca
import numpy as np

from .rates import plans_in
from .de import MAX_POPSIZE, DEPlanner, generations_in
from .energy import (ENERGY_RESERVE, HEIGHT_EPS, MIN_EDGE, TURN_EPS, TerrainGrid, height_sample_basis,
                     tangent_sample_basis)
from .newton import minimise
from .objectives import ObjectiveState, has_symbolic_form
from .paths import NEWTON_STEPS, SplineBasis, straight_plan
from .registry import Param
from .result import PLANNERS, PlanResult
from .trajectory import TrajectoryScorer, shrink_to_feasible
from .traversability import MIN_TANGENT, Footprint, slope_sample_bases

PAD = 32
FAR = 1e3  # padded inputs, in lengthscale units: exp(-0.5 * FAR^2) == 0
SMOOTH_FLOOR_EPS = 0.01  # m
NLP_CHECK_STRIDE = 4  # the NLP checks the domain at s = 1/3, 2/3, 1 of each segment
# The objective's parameters fill a block of at least this many (zero-padded): CasADi's order of
# evaluation follows the parameter layout, and this one keeps the built-ins' plans bit for bit.
OBJECTIVE_SLOTS = 3
SOLVERS = ("newton", "ipopt")
# de+casadi: a refinement must beat DE's plan by more than this, relative to DE's score (at
# least 1), or DE's plan is kept. DE scores its plan in a batched call of its population's size
# and the refinement scores an unrefined copy in another of a different size: equal in exact
# arithmetic, they differ in BLAS's last bits, which must not pick the recorded plan or message.
# A tie goes to DE's plan.
DE_KEPT_TOLERANCE = 1e-9


def objective_parameters(objective, state) -> np.ndarray:
    """The numbers the objective's symbolic form takes from the cycle's state, as an array."""
    return np.asarray(objective.symbolic_parameters(state), dtype=float).reshape(-1)


def symbolic_objective_problem(objective) -> str | None:
    """Why ``objective`` (a class or an instance) cannot be written for the NLP, or None."""
    if has_symbolic_form(objective):
        return None
    name = getattr(objective, "__name__", type(objective).__name__)
    return (f"the CasADi planners need the objective's symbolic form (symbolic_parameters and "
            f"symbolic_score), and {name} has none; use the de planner, or add them")


class CasadiTrajectory:
    """The symbolic objective and constraints for one horizon, padded size and objective.

    Parameters (one vector ``p``): padded scaled inputs ``(M, 2)``, their half squared norms
    ``(M,)``, padded ``L^-1 (M, M)``, ``alpha (M,)``, ``1 / lengthscales (2,)``, noise
    variance, output mean and std, the constant prior mean (standardised), domain ``lo, hi (2,)`` each, start ``(2,)``, remaining
    budget, ``L_max``, ``delta``, the objective's symbolic parameters ``(k,)``; with
    ``energy``, then the energy block (:data:`ENERGY_BLOCK`: the model's coefficients, its
    reading's energy, the energy floor, ``cos, sin`` of the heading and 1 if there is one).

    ``energy``: the NLP of an energy budget (the remaining budget is then Wh): the objective
    divides by the segments' predicted energies (floored at the energy floor) and the budget
    row is ``sum_i E_i (1 + ENERGY_RESERVE) - remaining``. The energies are those of
    :meth:`planners.energy.EnergyModel.segment_energies`, written symbolically: the tangents'
    angles by ``atan2``, the same smooth ``|.|`` and ``max(., 0)``, and ``terrain``'s heights
    (baked into the NLP as a table, so an NLP serves one terrain) by the same bilinear
    arithmetic: each point's cell from ``floor``, whose derivative is 0, its four corner
    heights looked up exactly (a linear interpolant on the cells' integer coordinates, at an
    integer point), and the bilinear weights written out, so the derivatives (the Hessian's
    cross term included) are the surface's own.
    """

    def __init__(self, basis: SplineBasis, padded: int, objective, num_objective_parameters: int,
                 max_iter: int = 4, energy: bool = False, terrain: TerrainGrid | None = None,
                 footprint: Footprint | None = None):
        n, m, k = basis.horizon, padded, num_objective_parameters
        self.basis, self.padded, self.energy, self.terrain = basis, m, energy, terrain
        self.footprint = footprint
        if footprint is not None and terrain is None:
            raise ValueError("a slope limit's NLP needs the terrain it holds on")
        x = ca.MX.sym("x", 2 * n)  # [V_1x, V_1y, V_2x, ...], the DE planner's flat layout
        V = ca.reshape(x, 2, n).T
        shapes = [(m, 2), (m, 1), (m, m), (m, 1), (2, 1), (4, 1), (2, 1), (2, 1), (2, 1), (3, 1), (max(k, OBJECTIVE_SLOTS), 1)]
        if energy:
            shapes.append((ENERGY_BLOCK, 1))
        if footprint is not None:
            shapes.append((1, 1))  # the slope block: tan^2 of the tilt the NLP allows
        p = ca.MX.sym("p", sum(r * c for r, c in shapes))
        parts, offset = [], 0
        for rows, cols in shapes:  # column-major blocks, as parameters() writes them
            parts.append(ca.reshape(p[offset:offset + rows * cols], rows, cols))
            offset += rows * cols
        train, train_sq, chol_inv, alpha, inv_ls, scalars, lo, hi, start, limits, obj = parts[:11]
        delta_index = sum(r * c for r, c in shapes[:9]) + 2  # limits: B - l, L_max, delta
        chol_inv = ca.tril(chol_inv)  # L^-1 is lower triangular: its upper zeros cost nothing

        control = ca.vertcat(start.T, V)  # (n + 1, 2)
        lengths = self._segment_lengths(control)
        # The NLP keeps every NLP_CHECK_STRIDE-th domain-check point (each segment's end among
        # them): fewer constraint rows make each IPOPT iteration cheaper (74 against 80 ms a
        # cycle). The numpy check of every candidate uses all of them.
        rows = np.arange(NLP_CHECK_STRIDE - 1, basis.domain_check_basis.shape[0], NLP_CHECK_STRIDE)
        checks = ca.mtimes(ca.DM(basis.domain_check_basis[rows]), control)

        # GP fantasy path
        scale = inv_ls.T / (hi - lo).T
        query = (V - ca.repmat(lo.T, n, 1)) * ca.repmat(scale, n, 1)  # (n, 2) scaled
        half_d2 = ca.repmat(0.5 * ca.sum2(query**2), 1, m) + ca.repmat(train_sq.T, n, 1) - ca.mtimes(query, train.T)
        cross = ca.exp(-ca.fmax(half_d2, 0.0))
        mean = ca.mtimes(cross, alpha)
        v = ca.mtimes(cross, chol_inv.T)
        noise, y_mean, y_std, constant = scalars[0], scalars[1], scalars[2], scalars[3]
        cov = [[None] * n for _ in range(n)]
        for i in range(n):
            for j in range(n):
                d = query[i, :] - query[j, :]
                cov[i][j] = ca.exp(-0.5 * ca.sumsqr(d)) - ca.dot(v[i, :], v[j, :])
        var = []
        for i in range(n):  # sequential noisy conditioning on the fantasies before i
            var.append(cov[i][i])
            pivot = cov[i][i] + noise
            cov = [[cov[a][b] - cov[a][i] * cov[i][b] / pivot for b in range(n)] for a in range(n)]
        var = ca.fmax(ca.vertcat(*var), 0.0)
        mean_f = (constant + mean) * y_std + y_mean
        var_f = var * y_std**2
        scores = objective.symbolic_score(mean_f, var_f, [obj[i] for i in range(k)])

        delta = limits[2]  # limits: B - l, L_max, delta
        if energy:
            block = parts[11]
            lengths_in = ca.MX.sym("lengths", n)
            # E (n,) from x, p and the segments' lengths: the exact ones here, the NLP's below
            energies_of = ca.Function("energies", [x, p, lengths_in],
                                      [self._segment_energies(control, lengths_in, block)])
            costs, delta, floor_eps = energies_of(x, p, lengths), block[ENERGY_FLOOR], SMOOTH_FLOOR_EPS * block[1]
            self.energy_function = ca.Function("E", [x, p], [costs])
        else:
            costs, floor_eps = lengths, SMOOTH_FLOOR_EPS
        exact = ca.sum1(scores / ca.fmax(costs, delta))
        smooth_floor = 0.5 * (costs + delta + ca.sqrt((costs - delta) ** 2 + floor_eps**2))
        smooth = ca.sum1(scores / smooth_floor)
        self.num_checks = checks.shape[0]
        self.objective_function = ca.Function("J", [x, p], [exact, smooth])
        self.gradient_function = ca.Function("dJ", [x, p], [ca.gradient(exact, x)])

        # The NLP: the same J and g, but the quadrature's split points are parameters, set from
        # the start of each solve. They only place the quadrature nodes (the integral does not
        # depend on them), and without the grid search in the graph the Hessian is far cheaper.
        self.num_params = p.shape[0]
        p_nlp = ca.MX.sym("p_nlp", self.num_params + 2 * n)
        splits = ca.reshape(p_nlp[self.num_params:], 2, n).T
        terms = ca.Function("terms", [x, p], [scores])
        fixed_lengths = self._segment_lengths(ca.vertcat(start.T, V), splits)
        fixed_lengths = ca.Function("lengths", [x, p, p_nlp], [fixed_lengths])(x, p_nlp[:self.num_params], p_nlp)
        nlp_scores = terms(x, p_nlp[:self.num_params])
        rest = ca.Function("rest", [x, p], [checks, limits])(x, p_nlp[:self.num_params])
        checks_nlp, limits_nlp = rest[0], rest[1]
        if energy:
            block_nlp = p_nlp[self.num_params - ENERGY_BLOCK:self.num_params]
            costs_nlp = energies_of(x, p_nlp[:self.num_params], fixed_lengths)
            delta_nlp, eps_nlp = block_nlp[ENERGY_FLOOR], SMOOTH_FLOOR_EPS * block_nlp[1]
            budget_row = ca.sum1(costs_nlp) * (1.0 + ENERGY_RESERVE) - limits_nlp[0]
        else:
            costs_nlp, delta_nlp, eps_nlp = fixed_lengths, p_nlp[delta_index], SMOOTH_FLOOR_EPS
            budget_row = ca.sum1(fixed_lengths) - limits_nlp[0]
        floor = 0.5 * (costs_nlp + delta_nlp + ca.sqrt((costs_nlp - delta_nlp) ** 2 + eps_nlp**2))
        # g: dl_1 - L_max <= 0, the budget (sum dl - (B - l) <= 0, or sum E (1 + reserve) - the
        # energy left <= 0), and the domain-check points' x then y coordinates between the
        # domain's bounds (two-sided rows, bounds set per cycle).
        g_nlp = ca.vertcat(fixed_lengths[0] - limits_nlp[1], budget_row, ca.vec(checks_nlp))
        self.num_slope_rows = 0
        if footprint is not None:
            # tan^2(tilt) at every slope check point, as planners.traversability.slope_excess
            # computes it; the NLP allows max(limit, the start's tilt) everywhere (the numpy
            # check, which every returned plan passes, keeps the escape radius exact).
            tilt_squared = self._tilt_squared(control)
            self.tilt_function = ca.Function("tilt2", [x, p], [tilt_squared])
            rows = ca.Function("slope_rows", [x, p], [tilt_squared - p[p.shape[0] - 1]])(x, p_nlp[:self.num_params])
            self.num_slope_rows = rows.shape[0]
            g_nlp = ca.vertcat(g_nlp, rows)
        self._nlp = {"x": x, "p": p_nlp, "f": -ca.sum1(nlp_scores / floor), "g": g_nlp}
        self._max_iter = max_iter
        self._batched_models: dict = {}

    @cached_property
    def model_function(self) -> ca.Function:
        """The Newton solver's model, built on first use: -J (smooth floor, fixed split points),
        its gradient and its exact Hessian, as one expanded function of (x, split points, p);
        sharing the forward sweep makes it cheaper than three functions."""
        n = self.basis.horizon
        nlp_f = ca.Function("nlp_f", [self._nlp["x"], self._nlp["p"]], [self._nlp["f"]]).expand()
        xs, splits_s, ps = ca.SX.sym("x", 2 * n), ca.SX.sym("splits", 2 * n), ca.SX.sym("p", self.num_params)
        value = nlp_f(xs, ca.vertcat(ps, splits_s))
        hessian, gradient = ca.hessian(value, xs)
        return ca.Function("model", [xs, splits_s, ps], [value, gradient, hessian])

    def batched_model(self, starts: int) -> ca.Function:
        """:attr:`model_function` over ``starts`` columns of ``x`` and split points, one ``p``."""
        if starts not in self._batched_models:
            self._batched_models[starts] = self.model_function.map(starts)
        return self._batched_models[starts]

    @cached_property
    def solver(self):
        """IPOPT on the NLP (exact Hessian, at most ``max_iter`` iterations), built on first use."""
        return ca.nlpsol("plan", "ipopt", self._nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": self._max_iter, "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4,
            "error_on_fail": False, "expand": True,
        })

    def _segment_lengths(self, control, splits=None):
        """Arc lengths by the numpy rule (:meth:`SplineBasis.segment_lengths`), symbolically.

        With ``splits (n, 2)`` given, the graded rule's split points are those numbers instead
        of the grid search and Newton step (the NLP's cheaper form, see the class docstring).
        """
        basis = self.basis
        coefficients = ca.mtimes(ca.DM(basis.velocity_coefficient_basis), control)  # (3n, 2)
        grid = basis.slowest_point_grid
        lengths = []
        for i in range(basis.horizon):
            b0, b1, b2 = (coefficients[3 * i + k, :] for k in range(3))
            c = [ca.dot(b0, b0), 2 * ca.dot(b0, b1), ca.dot(b1, b1) + 2 * ca.dot(b0, b2),
                 2 * ca.dot(b1, b2), ca.dot(b2, b2)]
            if splits is not None:
                s1, s2 = splits[i, 0], splits[i, 1]
                lengths.append(self._graded_integral(c, s1, s2))
                continue
            q = [sum(c[k] * s**k for k in range(5)) for s in grid]
            best1, s1, best2, s2 = ca.inf, 0.0, ca.inf, 0.0
            for k, s in enumerate(grid):
                left = q[k] <= q[k - 1] if k > 0 else True
                right = q[k] <= q[k + 1] if k < len(grid) - 1 else True
                is_min = ca.logic_and(left, right) if k not in (0, len(grid) - 1) else (right if k == 0 else left)
                value = ca.if_else(is_min, q[k], ca.inf)
                better1 = value < best1
                better2 = ca.logic_and(ca.logic_not(better1), value < best2)
                best2, s2 = (ca.if_else(better1, best1, ca.if_else(better2, value, best2)),
                             ca.if_else(better1, s1, ca.if_else(better2, s, s2)))
                best1, s1 = ca.if_else(better1, value, best1), ca.if_else(better1, s, s1)
            s2 = ca.if_else(best2 < ca.inf, s2, s1)
            pts = []
            for s in (s1, s2):
                for _ in range(NEWTON_STEPS):
                    slope = c[1] + s * (2 * c[2] + s * (3 * c[3] + s * 4 * c[4]))
                    curvature = 2 * c[2] + s * (2.0 * 3 * c[3] + s * 3.0 * 4 * c[4])
                    s = ca.fmin(ca.fmax(s - slope / (ca.fabs(curvature) + 1e-300), 0.0), 1.0)
                pts.append(s)
            s1, s2 = ca.fmin(pts[0], pts[1]), ca.fmax(pts[0], pts[1])
            lengths.append(self._graded_integral(c, s1, s2))
        return ca.vertcat(*lengths)

    def _segment_energies(self, control, lengths, block):
        """``(n, 1)`` Wh: :meth:`planners.energy.EnergyModel.segment_energies`, symbolically,
        of the spline through ``control (n + 1, 2)`` with arc lengths ``lengths (n, 1)`` and
        the energy ``block`` (:data:`ENERGY_BLOCK`)."""
        basis = self.basis
        heading = ca.horzcat(block[ENERGY_HEADING], block[ENERGY_HEADING + 1])
        tangent_rows, sample_rows = tangent_sample_basis(basis), height_sample_basis(basis)
        energies = []
        for i in range(basis.horizon):
            samples = ca.mtimes(ca.DM(tangent_rows[i]), control)  # (K + 1, 2), as tangent_samples
            tangents = [samples[k, :] for k in range(samples.shape[0])]
            turning = 0
            for a, b in zip(tangents[:-1], tangents[1:]):
                turning += _smooth_abs(_angle_between(a, b, MIN_EDGE**2))
            if i == 0:
                turning += block[ENERGY_HEADING + 2] * _smooth_abs(_angle_between(heading, tangents[0], MIN_EDGE))
            features = [1.0, lengths[i], turning, 0.0, 0.0]
            if self.terrain is not None:
                heights = self._heights(ca.mtimes(ca.DM(sample_rows[i]), control))
                steps = heights[1:] - heights[:-1]
                travel = ca.sum1(ca.sqrt(steps * steps + HEIGHT_EPS * HEIGHT_EPS))  # as EnergyModel._spline_climb
                net = heights[-1] - heights[0]
                features[3], features[4] = 0.5 * (travel + net), 0.5 * (travel - net)
            energy = block[ENERGY_READING]
            for f, feature in enumerate(features):
                energy += block[f] * feature
            energies.append(energy)
        return ca.vertcat(*energies)

    def _tilt_squared(self, control):
        """``(n S, 1)``: ``tan^2`` of the footprint's tilt at every slope check point of the
        spline through ``control (n + 1, 2)``: the wheel contacts' heights from the terrain
        table, facing the tangent's direction (:func:`planners.traversability.footprint_pitch_roll`)."""
        position_rows, tangent_rows = slope_sample_bases(self.basis)
        rows = lambda basis_rows: ca.mtimes(ca.DM(basis_rows.reshape(-1, basis_rows.shape[-1])), control)
        points, tangents = rows(position_rows), rows(tangent_rows)  # (n S, 2)
        speed = ca.sqrt(ca.fmax(tangents[:, 0] ** 2 + tangents[:, 1] ** 2, MIN_TANGENT**2))  # no NaN at a cusp
        ux, uy = tangents[:, 0] / speed, tangents[:, 1] / speed
        a, b = self.footprint.half_length, self.footprint.half_width
        heights = []
        for along, across in ((a, b), (a, -b), (-a, b), (-a, -b)):  # FL FR RL RR
            wheel = ca.horzcat(points[:, 0] + along * ux - across * uy, points[:, 1] + along * uy + across * ux)
            heights.append(self._heights(wheel))
        fl, fr, rl, rr = heights
        pitch = (fl + fr - rl - rr) / (4.0 * a)
        roll = (fl + rl - fr - rr) / (4.0 * b)
        return pitch * pitch + roll * roll

    @cached_property
    def _corner_heights(self) -> ca.Function:
        """``(2, S) -> (4, S)``: the corner heights ``h[i, j], h[i, j + 1], h[i + 1, j],
        h[i + 1, j + 1]`` of the cells ``(j, i)`` (integer columns of the input), a table."""
        h = self.terrain.heights
        table = np.stack([h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]], axis=-1)  # (rows - 1, cols - 1, 4)
        cells = [np.arange(h.shape[1] - 1.0), np.arange(h.shape[0] - 1.0)]  # the x cells vary fastest
        return ca.interpolant("terrain_corners", "linear", cells, table.reshape(-1))

    def _heights(self, points):
        """``(S, 1)``: :meth:`planners.energy.TerrainGrid.height_at` of ``points (S, 2)``,
        symbolically (the same clamped bilinear arithmetic)."""
        terrain = self.terrain
        rows, cols = terrain.heights.shape
        (x0, y0), (dx, dy) = terrain.origin, terrain.spacing
        u = ca.fmin(ca.fmax((points[:, 0] - x0) / dx, 0.0), cols - 1)
        v = ca.fmin(ca.fmax((points[:, 1] - y0) / dy, 0.0), rows - 1)
        j, i = ca.fmin(ca.floor(u), cols - 2), ca.fmin(ca.floor(v), rows - 2)
        corners = self._corner_heights.map(points.shape[0])(ca.horzcat(j, i).T).T  # (S, 4)
        fu, fv = u - j, v - i
        return (corners[:, 0] * (1 - fu) * (1 - fv) + corners[:, 1] * fu * (1 - fv)
                + corners[:, 2] * (1 - fu) * fv + corners[:, 3] * fu * fv)

    def _graded_integral(self, c, s1, s2):
        """The graded rule's four sides around the split points ``s1 <= s2``."""
        d, w = ca.DM(self.basis.graded_distances), ca.DM(self.basis.graded_weights)
        half = 0.5 * (s2 - s1)
        total = 0
        for origin, side, sign in ((s1, s1, -1.0), (s1, half, 1.0), (s2, half, -1.0), (s2, 1.0 - s2, 1.0)):
            nodes = origin + sign * side * d
            speed2 = c[0] + nodes * (c[1] + nodes * (c[2] + nodes * (c[3] + nodes * c[4])))
            total += side * ca.dot(ca.sqrt(ca.fmax(speed2, 0.0)), w)
        return total

    # ----------------------------------------------------------------------------------------
    def parameters(self, scorer: TrajectoryScorer) -> np.ndarray:
        """The NLP parameter vector for one planning cycle."""
        posterior, problem = scorer.posterior, scorer.problem
        n_obs, m = posterior.num_observations, self.padded
        if n_obs > m:
            raise ValueError(f"{n_obs} observations exceed this NLP's padded size {m}")
        ls = np.asarray(posterior.hyperparameters.lengthscales)
        train = np.full((m, 2), FAR)
        train[:n_obs] = posterior.train_inputs / ls
        train_sq = 0.5 * np.sum(train**2, axis=1)
        chol_inv = np.eye(m)
        chol_inv[:n_obs, :n_obs] = posterior.chol_inv
        alpha = np.zeros(m)
        alpha[:n_obs] = posterior.alpha
        s = posterior.standardisation
        values = [train, train_sq, chol_inv, alpha, 1.0 / ls,
                  np.array([posterior.hyperparameters.noise_variance, s.mean, s.std, posterior.constant_mean]),
                  problem.domain[:, 0], problem.domain[:, 1], problem.start,
                  np.array([problem.remaining, problem.max_segment_length, problem.min_segment_length]),
                  _padded(objective_parameters(scorer.objective, scorer.state))]
        if self.energy:
            values.append(energy_parameters(problem, self.terrain))
        elif problem.energy is not None:
            raise ValueError("this NLP has no energy model, and the problem has one: build it with the problem")
        if self.footprint is not None:
            if not problem.slope_binds or problem.terrain.fingerprint != self.terrain.fingerprint:
                raise ValueError("this NLP holds a slope limit on another terrain than the problem's")
            values.append(np.array([max(problem.slope_limit.tan_limit, problem.start_tilt) ** 2]))
        elif problem.slope_binds:
            raise ValueError("this NLP has no slope limit, and the problem has one: build it with the problem")
        return np.concatenate([np.asarray(v, dtype=float).reshape(-1, order="F") for v in values])

    def energies(self, via_points: np.ndarray, params: np.ndarray) -> np.ndarray:
        """``(n,)`` Wh: the segments' predicted energies (the energy NLP only)."""
        return np.asarray(self.energy_function(np.asarray(via_points, dtype=float).reshape(-1), params)).reshape(-1)

    def objective(self, via_points: np.ndarray, params: np.ndarray, smooth: bool = False) -> float:
        exact, smoothed = self.objective_function(np.asarray(via_points, dtype=float).reshape(-1), params)
        return float(smoothed if smooth else exact)

    def gradient(self, via_points: np.ndarray, params: np.ndarray) -> np.ndarray:
        return np.asarray(self.gradient_function(np.asarray(via_points, dtype=float).reshape(-1), params)).reshape(-1, 2)


# The energy block of the NLP's parameters: the 5 coefficients, then these.
ENERGY_READING, ENERGY_FLOOR, ENERGY_HEADING = 5, 6, 7  # heading: cos, sin, 1 if there is one
ENERGY_BLOCK = 10


def energy_parameters(problem, terrain: TerrainGrid | None) -> np.ndarray:
    """``(ENERGY_BLOCK,)`` the energy block for ``problem`` (whose energy model it needs), on
    the NLP's ``terrain`` (which must be the problem's)."""
    energy = problem.energy
    if energy is None:
        raise ValueError("this NLP plans on an energy budget, and the problem has no energy model")
    if (terrain is None) != (problem.terrain is None) or (
            terrain is not None and terrain.fingerprint != problem.terrain.fingerprint):
        raise ValueError("this NLP was built for another terrain than the problem's")
    heading = problem.heading
    turn = [1.0, 0.0, 0.0] if heading is None else [math.cos(heading), math.sin(heading), 1.0]
    return np.array([*energy.coefficients, energy.reading_energy, energy.floor(problem.min_segment_length), *turn])


def _angle_between(a, b, no_direction):
    """The signed angle from row vector ``a (1, 2)`` to ``b (1, 2)``, as
    :func:`planners.energy._angle_between`."""
    return ca.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1] + no_direction)


def _smooth_abs(values):
    return values * ca.tanh(values / TURN_EPS)


def _padded(values: np.ndarray) -> np.ndarray:
    return np.concatenate([values, np.zeros(max(OBJECTIVE_SLOTS - len(values), 0))])


class CasadiPlanner:
    """Multi-start refinement of the via-points with exact derivatives; ``seed_with_de`` makes
    it ``de+casadi``.

    Two solvers over the same NLP (``solver``):

    * ``newton`` (default): every start at once by :func:`planners.newton.minimise`, a batched
      trust-region Newton method on the NLP's objective (CasADi's exact gradient and Hessian,
      one mapped call for all starts), each step accepted by the numpy scorer's J and
      feasibility checks, so every iterate is a feasible plan. Infeasible starts are first
      pulled toward the rover (:func:`shrink_to_feasible`). ``max_iter`` is Hessian
      evaluations a start: at N = 60 with 8 starts, 2 take about 12 ms of a 21 ms cycle.
    * ``ipopt``: IPOPT (exact Hessian, MUMPS) on the NLP, one start at a time, at most
      ``max_iter`` iterations: about 1.4 ms of set-up and bookkeeping a solve beside the
      derivatives (52 ms a cycle with 4 iterations).

    Both are refinements, not solves to convergence: from DE's plan the objective keeps
    climbing for tens of iterations on this non-convex landscape.

    Starts: for ``de+casadi``, DE's plan and other members of DE's last population; then
    scrambled-Sobol points in the search box, up to ``starts`` in all. Each start and each
    solution is scored by the numpy scorer; the best feasible one wins (with DE's plan among
    the candidates, ``de+casadi`` never scores below DE). Solver failures (IPOPT's iteration
    limit, restoration failure, NaN, exceptions) only lose that start, or with Newton the
    refinement; their messages are counted in the result's message.
    """

    def __init__(self, starts: int = 8, seed_with_de: bool = False, de_planner: DEPlanner | None = None,
                 max_iter: int = 2, solver: str = "newton"):
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        self.starts = starts
        self.max_iter = max_iter
        self.solver = solver
        self.seed_with_de = seed_with_de
        self.de = de_planner or DEPlanner()
        self.name = "de+casadi" if seed_with_de else "casadi"
        self._models: dict = {}
        self.builds = 0

    def model(self, basis: SplineBasis, num_observations: int, objective, state=None,
              planning_problem=None) -> CasadiTrajectory:
        """The NLP for ``basis``'s horizon, the padded size of ``num_observations`` and
        ``objective`` (built on first use; ``state`` only counts the objective's symbolic
        parameters), and, if ``planning_problem`` has an energy model, for an energy budget on
        its terrain. Energy NLPs are kept for one terrain at a time: a new terrain (a new
        mission's ground) drops the others'."""
        padded = PAD * max(1, math.ceil(num_observations / PAD))
        problem = symbolic_objective_problem(objective)
        if problem is not None:
            raise ValueError(problem)
        try:
            key = (basis.horizon, padded, hash(objective), objective)  # equal objectives share an NLP
        except TypeError:  # an unhashable plug-in objective: the same object
            key = (basis.horizon, padded, id(objective), None)
        energy = planning_problem is not None and planning_problem.energy is not None
        slope = planning_problem is not None and planning_problem.slope_binds
        terrain = planning_problem.terrain if energy or slope else None
        footprint = planning_problem.slope_limit.footprint if slope else None
        if energy or slope:
            ground = None if terrain is None else terrain.fingerprint
            key += (("ground", energy, footprint, ground),)
            if ground is not None:
                for old in [k for k in self._models if len(k) == 5 and k[4][3] not in (None, ground)]:
                    del self._models[old]
        if key not in self._models:
            size = len(objective_parameters(objective, state or ObjectiveState(0.0, 0.0)))
            self._models[key] = CasadiTrajectory(basis, padded, objective, size, self.max_iter,
                                                 energy=energy, terrain=terrain, footprint=footprint)
            self.builds += 1
        return self._models[key]

    def plan(self, scorer: TrajectoryScorer, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        problem, basis = scorer.problem, scorer.basis
        n = problem.horizon
        candidates, nfev = [], 0
        de_result = None
        if self.seed_with_de:
            de_result = self.de.plan(scorer, rng)
            nfev += de_result.nfev
            population = self.de.last_population
            candidates.append(de_result.via_points)
            candidates += [p for p in population[1:self.starts]]
        bounds = problem.search_bounds()  # (n, 2, 2)
        lo, hi = bounds[..., 0].reshape(-1), bounds[..., 1].reshape(-1)
        missing = self.starts - len(candidates)
        if missing > 0:
            from scipy.stats import qmc

            sobol = qmc.Sobol(2 * n, scramble=True, rng=rng).random_base2(max(math.ceil(math.log2(missing)), 0))[:missing]
            candidates += list((lo + sobol * (hi - lo)).reshape(-1, n, 2))
        starts = np.array(candidates[: self.starts])
        model = self.model(basis, scorer.posterior.num_observations, scorer.objective, scorer.state, problem)
        params = model.parameters(scorer)
        if self.solver == "newton":
            solutions, failures, evaluations, note = self._newton(scorer, model, params, starts, lo, hi)
            nfev += evaluations
        else:
            solutions, failures = self._ipopt(scorer, model, params, starts, lo, hi)
            note = f"{len(solutions)} of {len(starts)} starts solved"
        pool = np.concatenate([starts, np.array(solutions).reshape(-1, n, 2)]) if solutions else starts
        scores = scorer.score(pool)
        nfev += len(pool)
        if not scores.feasible.any() and not (de_result is not None and de_result.feasible):
            # IPOPT's few iterations from infeasible starts (the slope limit's keep-out is not
            # convex): each pulled toward the rover, as DE's population is, before any fallback
            pool, evaluations = shrink_to_feasible(scorer, pool)
            scores = scorer.score(pool)
            nfev += evaluations + len(pool)
        message = f"{self.name}: {note}"
        if failures:
            message += "; " + ", ".join(f"{k} x{v}" for k, v in sorted(failures.items()))
        blind = False
        if scores.feasible.any():
            # Exact ties are a start and its unrefined copy (the same plan); distinct plans' J differ far beyond rounding.
            best = int(np.argmax(np.where(scores.feasible, scores.values, -np.inf)))
            via_points, score, feasible = pool[best], float(scores.values[best]), True
            if (de_result is not None and de_result.feasible
                    and score <= de_result.score + DE_KEPT_TOLERANCE * max(1.0, abs(de_result.score))):
                via_points, score, blind = de_result.via_points, de_result.score, de_result.fallback
                message += "; DE's plan kept"
        elif de_result is not None and de_result.feasible:
            via_points, score, feasible, blind = de_result.via_points, de_result.score, True, de_result.fallback
        else:
            blind = True
            via_points = straight_plan(problem, pool[0][0], basis)
            fallback = scorer.score(via_points[None])
            score, feasible = float(fallback.values[0]), bool(fallback.feasible[0])
            message += "; fallback: no feasible start or solution, straight line"
        control = basis.control_points(problem.start, via_points)
        segment = np.clip(basis.sample_segment(control, 0, problem.segment_samples),
                          problem.domain[:, 0], problem.domain[:, 1])
        return PlanResult(via_points=np.asarray(via_points), first_segment=segment, score=score,
                          feasible=feasible, nfev=nfev, time_s=time.perf_counter() - t0,
                          message=message, fallback=blind)

    def _ipopt(self, scorer, model, params, starts, lo, hi):
        """One IPOPT solve per start: the solutions (clipped to the box) and failure counts."""
        problem, basis = scorer.problem, scorer.basis
        bounds = problem.search_bounds()
        checks = model.num_checks
        slope_rows = model.num_slope_rows
        glo = np.concatenate([[-np.inf, -np.inf], np.repeat(problem.domain[:, 0], checks), np.full(slope_rows, -np.inf)])
        ghi = np.concatenate([[0.0, 0.0], np.repeat(problem.domain[:, 1], checks), np.zeros(slope_rows)])
        solutions, failures = [], {}
        for start in starts:
            try:
                control = basis.control_points(problem.start, start)
                splits = basis.split_points(control)
                sol = model.solver(x0=start.reshape(-1), p=np.concatenate([params, splits.reshape(-1)]),
                                   lbx=lo, ubx=hi, lbg=glo, ubg=ghi)
                status = model.solver.stats()["return_status"]
                x = np.asarray(sol["x"]).reshape(problem.horizon, 2)
                if not np.all(np.isfinite(x)):
                    status = "NaN in the solution"
                else:
                    solutions.append(np.clip(x, bounds[..., 0], bounds[..., 1]))
            except Exception as err:  # a solver crash loses this start only
                status = f"{type(err).__name__}"
            if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
                failures[status] = failures.get(status, 0) + 1
        return solutions, failures

    def _newton(self, scorer, model, params, starts, lo, hi):
        """All starts refined together by :func:`planners.newton.minimise`: steps planned on
        the NLP's model, accepted by the numpy scorer's J and feasibility."""
        problem, basis = scorer.problem, scorer.basis
        n, count = problem.horizon, len(starts)
        batched, p = model.batched_model(count), ca.DM(params)
        evaluations = 0

        def derivatives(x):
            control = basis.control_points(problem.start, x.reshape(count, n, 2))
            splits = basis.split_points(control)
            value, gradient, hessian = batched(x.T, splits.reshape(count, 2 * n).T, p)
            hessian = np.asarray(hessian).reshape(2 * n, count, 2 * n).transpose(1, 0, 2)  # [H_1 | H_2 | ...]
            return np.asarray(value).reshape(-1), np.asarray(gradient).T, hessian

        def merit(x):
            nonlocal evaluations
            evaluations += len(x)
            scores = scorer.score(x.reshape(-1, n, 2))
            return -scores.values, scores.feasible

        restored, evaluations = shrink_to_feasible(scorer, starts)
        try:
            result = minimise(derivatives, merit, restored.reshape(count, -1), lo, hi, self.max_iter)
        except Exception as err:  # a failed refinement keeps the starts
            return [], {type(err).__name__: count}, evaluations, f"Newton failed ({type(err).__name__})"
        moved = int(np.count_nonzero(result.accepted))
        note = f"{moved} of {count} starts improved ({result.iterations} Hessians)"
        return list(result.x.reshape(count, n, 2)), {}, evaluations, note

# Memory grows as starts x readings, about 30 KB each (measured: 15 GB for 1000 starts at 500
# readings, n = 8), so at most 256 starts (4 GB there; 8 is the default).
MAX_STARTS = 256
STARTS = Annotated[int, Param("starts a cycle", ge=1, le=MAX_STARTS)]
MAX_ITER = Annotated[int, Param("iterations a start (Newton: Hessians; IPOPT: its iterations)", ge=1)]
SOLVER = Annotated[str, Param("the refinement: batched trust-region Newton, or IPOPT a start at a time",
                              choices=SOLVERS)]


def _casadi_planning_params(seconds: float, horizon: int, rates, params: dict) -> dict:
    """``--planning-time``: as many starts as ``seconds`` buys (at least one), at the rate of
    the planner's solver."""
    return {"starts": max(1, int(plans_in(seconds, rates) // rates.per_start(params["solver"])))}


@PLANNERS.register("casadi", label="CasADi", needs_symbolic=True, planning_params=_casadi_planning_params,
                   beliefs=("exact",))
def casadi_planner(starts: STARTS = 8, max_iter: MAX_ITER = 2, solver: SOLVER = "newton") -> CasadiPlanner:
    """Exact-derivative refinement from ``starts`` scrambled-Sobol starts in the search box."""
    return CasadiPlanner(starts=starts, max_iter=max_iter, solver=solver)


def _de_casadi_planning_params(seconds: float, horizon: int, rates, params: dict) -> dict:
    """``--planning-time``: DE with its generations, then as many starts as the rest buys; if
    that is not one start, DE gets half the time and the refinement one start."""
    plans, population = plans_in(seconds, rates), params["de_popsize"] * 2 * horizon
    rest, per_start = plans - (params["de_maxiter"] + 1) * population, rates.per_start(params["solver"])
    if rest >= per_start:
        return {"de_maxiter": params["de_maxiter"], "starts": int(rest // per_start)}
    return {"de_maxiter": generations_in(plans // 2, params["de_popsize"], horizon), "starts": 1}


@PLANNERS.register("de+casadi", label="DE+CasADi", needs_symbolic=True,
                   planning_params=_de_casadi_planning_params, beliefs=("exact",))
def de_casadi_planner(starts: STARTS = 8, max_iter: MAX_ITER = 2, solver: SOLVER = "newton",
                      de_maxiter: Annotated[int, Param("generations of the seeding DE", ge=1)] = 12,
                      de_popsize: Annotated[int, Param("population per dimension of the seeding DE", ge=1,
                                                       le=MAX_POPSIZE)] = 5,
                      ) -> CasadiPlanner:
    """DE's plan and population refined with exact derivatives, topped up with Sobol starts."""
    return CasadiPlanner(starts=starts, seed_with_de=True, de_planner=DEPlanner(de_maxiter, de_popsize),
                         max_iter=max_iter, solver=solver)

