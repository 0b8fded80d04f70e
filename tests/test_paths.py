"""Spline paths, their lengths and the planning constraints, against brute force."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.interpolate

from planners.paths import (
    FEASIBILITY_TOLERANCE,
    PlanningProblem,
    SplineBasis,
    constraint_violation,
    densify_polyline,
    polyline_length,
    straight_plan,
)

DOMAIN = np.array([[0.0, 20.0], [0.0, 20.0]])
DOMAIN_CHECKS = 12  # domain-check points per segment, at s = 1/12, ..., 1


def random_control(rng, num, horizon=3, spread=6.0):
    start = rng.uniform(4.0, 16.0, size=2)
    via = start + rng.uniform(-spread, spread, size=(num, horizon, 2))
    return np.concatenate([np.broadcast_to(start, (num, 1, 2)), via], axis=1)


def dense_segment_lengths(basis, control, per_segment=200_001):
    """Arc lengths of every segment as the length of a dense polyline on the spline."""
    s = np.linspace(0.0, 1.0, per_segment)
    return np.array([polyline_length(basis.evaluate(control, i, s)) for i in range(basis.horizon)])


def polynomial_derivatives(basis, control, segment, s0):
    """(x', x'') at s0 from an exact cubic fit of ``evaluate`` on the segment."""
    s = np.linspace(0.0, 1.0, 9)
    pts = basis.evaluate(control, segment, s)
    out = []
    for d in range(2):
        poly = np.polynomial.Polynomial.fit(s, pts[:, d], 3, domain=[0, 1], window=[0, 1])
        assert np.max(np.abs(poly(s) - pts[:, d])) < 1e-10, "a segment must be a cubic"
        out.append((poly.deriv(1)(s0), poly.deriv(2)(s0)))
    return np.array(out).T  # (2 [first, second], 2 [x, y])


# ------------------------------------------------------------------------------------------
# the spline
@pytest.mark.parametrize("horizon", [1, 2, 3, 5])
def test_spline_interpolates_start_and_via_points_at_segment_ends(horizon):
    rng = np.random.default_rng(horizon)
    basis = SplineBasis(horizon)
    control = random_control(rng, 1, horizon)[0]
    for i in range(horizon):
        ends = basis.evaluate(control, i, np.array([0.0, 1.0]))
        np.testing.assert_allclose(ends[0], control[i], atol=1e-12)
        np.testing.assert_allclose(ends[1], control[i + 1], atol=1e-12)


@pytest.mark.parametrize("horizon", [2, 3, 5])
def test_spline_equals_scipy_natural_cubic_spline_on_uniform_knots(horizon):
    rng = np.random.default_rng(10 + horizon)
    basis = SplineBasis(horizon)
    control = random_control(rng, 1, horizon)[0]
    reference = scipy.interpolate.CubicSpline(np.arange(horizon + 1), control, bc_type="natural")
    s = np.linspace(0.0, 1.0, 17)
    for i in range(horizon):
        np.testing.assert_allclose(basis.evaluate(control, i, s), reference(i + s), atol=1e-11)


def test_spline_is_c2_continuous_at_interior_knots():
    rng = np.random.default_rng(3)
    basis = SplineBasis(3)
    for control in random_control(rng, 5):
        for i in range(2):
            left = polynomial_derivatives(basis, control, i, 1.0)
            right = polynomial_derivatives(basis, control, i + 1, 0.0)
            np.testing.assert_allclose(left, right, atol=1e-8)


def test_spline_first_derivative_is_continuous_by_finite_differences():
    rng = np.random.default_rng(4)
    basis = SplineBasis(3)
    control = random_control(rng, 1)[0]
    h = 1e-6
    for i in range(2):
        back = (basis.evaluate(control, i, np.array([1.0]))[0]
                - basis.evaluate(control, i, np.array([1.0 - h]))[0]) / h
        forward = (basis.evaluate(control, i + 1, np.array([h]))[0]
                   - basis.evaluate(control, i + 1, np.array([0.0]))[0]) / h
        np.testing.assert_allclose(back, forward, atol=1e-4)


def test_spline_has_natural_end_conditions():
    rng = np.random.default_rng(5)
    basis = SplineBasis(3)
    for control in random_control(rng, 4):
        first = polynomial_derivatives(basis, control, 0, 0.0)
        last = polynomial_derivatives(basis, control, 2, 1.0)
        np.testing.assert_allclose(first[1], 0.0, atol=1e-8)
        np.testing.assert_allclose(last[1], 0.0, atol=1e-8)
        assert np.linalg.norm(first[0]) > 1e-3  # not trivially flat


def test_evaluate_is_batched_over_leading_axes():
    rng = np.random.default_rng(6)
    basis = SplineBasis(3)
    control = random_control(rng, 4)
    s = np.linspace(0.0, 1.0, 5)
    batched = basis.evaluate(control, 1, s)
    assert batched.shape == (4, 5, 2)
    for p in range(4):
        np.testing.assert_allclose(batched[p], basis.evaluate(control[p], 1, s), atol=1e-13)


# ------------------------------------------------------------------------------------------
# lengths
def test_segment_lengths_match_a_dense_polyline():
    rng = np.random.default_rng(7)
    basis = SplineBasis(3)
    control = random_control(rng, 6)
    lengths = basis.segment_lengths(control)
    assert lengths.shape == (6, 3)
    for p in range(6):
        np.testing.assert_allclose(lengths[p], dense_segment_lengths(basis, control[p]), rtol=1e-6)


def test_straight_equally_spaced_control_points_give_exact_lengths():
    basis = SplineBasis(3)
    direction = np.array([3.0, 4.0]) / 5.0
    control = np.array([1.0, 2.0]) + np.outer(np.arange(4) * 1.5, direction)
    np.testing.assert_allclose(basis.segment_lengths(control), [1.5, 1.5, 1.5], rtol=1e-13)
    # and the spline is the straight line at constant speed
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(basis.evaluate(control, 1, s),
                               control[1] + np.outer(s * 1.5, direction), atol=1e-12)


def test_collinear_but_unequally_spaced_points_overshoot_the_chord():
    """A natural spline through unequally spaced collinear points is longer than the chord."""
    basis = SplineBasis(3)
    control = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [6.0, 0.0]])
    lengths = basis.segment_lengths(control)
    np.testing.assert_allclose(lengths, dense_segment_lengths(basis, control), rtol=1e-6)


def test_segment_lengths_match_a_dense_polyline_on_gently_curving_paths():
    rng = np.random.default_rng(14)
    basis = SplineBasis(3)
    start = np.array([10.0, 10.0])
    for _ in range(6):
        heading = rng.uniform(0, 2 * np.pi)
        line = start + np.outer(np.arange(1, 4) * 2.0, [np.cos(heading), np.sin(heading)])
        control = basis.control_points(start, line + rng.normal(0.0, 0.4, size=(3, 2)))
        np.testing.assert_allclose(basis.segment_lengths(control),
                                   dense_segment_lengths(basis, control), rtol=1e-6)


# ------------------------------------------------------------------------------------------
# constraints
PROBLEMS = [
    PlanningProblem(DOMAIN, np.array([10.0, 10.0]), traveled=0.0, budget=200.0),
    PlanningProblem(DOMAIN, np.array([0.0, 0.0]), traveled=50.0, budget=200.0),
    PlanningProblem(DOMAIN, np.array([19.0, 3.0]), traveled=198.0, budget=200.0),
    PlanningProblem(DOMAIN, np.array([2.0, 18.5]), traveled=10.0, budget=22.0,
                    max_segment_length=4.0),
]


def random_walk_plans(rng, problem, num):
    """Plans made of random short steps from the start (many of them feasible)."""
    scale = max(min(problem.remaining, 3.0 * problem.max_segment_length), 0.1) / problem.horizon
    steps = rng.normal(size=(num, problem.horizon, 2))
    steps *= (rng.uniform(0.0, 1.2, size=(num, 1, 1)) * scale
              / np.linalg.norm(steps, axis=-1, keepdims=True))
    return problem.start + np.cumsum(steps, axis=1)


@pytest.mark.parametrize("problem", PROBLEMS)
def test_search_bounds_contain_every_feasible_plan(problem):
    rng = np.random.default_rng(8)
    basis = SplineBasis(problem.horizon)
    via = random_walk_plans(rng, problem, 4000)
    violation, _ = constraint_violation(problem, basis, basis.control_points(problem.start, via))
    feasible = via[violation <= FEASIBILITY_TOLERANCE]
    assert len(feasible) > 100
    bounds = problem.search_bounds()
    assert bounds.shape == (problem.horizon, 2, 2)
    assert np.all(bounds[..., 0] <= bounds[..., 1])
    assert np.all(feasible >= bounds[None, ..., 0] - FEASIBILITY_TOLERANCE)
    assert np.all(feasible <= bounds[None, ..., 1] + FEASIBILITY_TOLERANCE)


def test_search_bounds_by_hand():
    problem = PlanningProblem(DOMAIN, np.array([1.0, 10.0]), traveled=193.0, budget=200.0)
    bounds = problem.search_bounds()
    # V_1 within min(5, 7) = 5 m, V_2, V_3 within 7 m; clipped at x = 0
    np.testing.assert_allclose(bounds[0], [[0.0, 6.0], [5.0, 15.0]])
    np.testing.assert_allclose(bounds[1], [[0.0, 8.0], [3.0, 17.0]])
    np.testing.assert_allclose(bounds[2], bounds[1])


@pytest.mark.parametrize("problem", PROBLEMS)
def test_constraint_violation_is_zero_iff_every_constraint_holds(problem):
    rng = np.random.default_rng(9)
    basis = SplineBasis(problem.horizon)
    via = random_walk_plans(rng, problem, 400)
    control = basis.control_points(problem.start, via)
    violation, lengths = constraint_violation(problem, basis, control)
    np.testing.assert_array_equal(lengths, basis.segment_lengths(control))
    lo, hi = problem.domain[:, 0], problem.domain[:, 1]
    s = np.linspace(0.0, 1.0, DOMAIN_CHECKS + 1)[1:]
    num_feasible = 0
    for p in range(len(via)):
        checks = np.concatenate([basis.evaluate(control[p], i, s) for i in range(problem.horizon)])
        inside = bool(np.all((checks >= lo) & (checks <= hi)))
        first_ok = lengths[p, 0] <= problem.max_segment_length
        total_ok = lengths[p].sum() <= problem.remaining
        assert (violation[p] <= FEASIBILITY_TOLERANCE) == (inside and first_ok and total_ok)
        excess = (max(lengths[p, 0] - problem.max_segment_length, 0.0)
                  + max(lengths[p].sum() - problem.remaining, 0.0)
                  + (np.maximum(lo - checks, 0.0) + np.maximum(checks - hi, 0.0)).sum())
        assert violation[p] == pytest.approx(excess, rel=1e-12, abs=1e-12)
        num_feasible += violation[p] <= FEASIBILITY_TOLERANCE
    assert 10 < num_feasible < len(via) - 10


@pytest.mark.parametrize("problem", PROBLEMS)
def test_plans_flagged_feasible_hold_every_constraint_under_dense_sampling(problem):
    rng = np.random.default_rng(13)
    basis = SplineBasis(problem.horizon)
    via = random_walk_plans(rng, problem, 600)
    control = basis.control_points(problem.start, via)
    lengths = basis.segment_lengths(control)
    # stretch each plan about the start so it ends right at a limit (lengths scale linearly)
    to_budget = problem.remaining / lengths.sum(axis=1)
    to_first = problem.max_segment_length / lengths[:, 0]
    scale = np.minimum(to_budget, to_first)[:, None, None]
    via = problem.start + scale * (via - problem.start)
    control = basis.control_points(problem.start, via)
    violation, _ = constraint_violation(problem, basis, control)
    lo, hi = problem.domain[:, 0], problem.domain[:, 1]
    checked = 0
    for p in np.flatnonzero(violation <= FEASIBILITY_TOLERANCE):
        dense = dense_segment_lengths(basis, control[p], per_segment=100_001)
        assert dense[0] <= problem.max_segment_length * (1 + 1e-6), (p, dense)
        assert dense.sum() <= problem.remaining * (1 + 1e-6), (p, dense)
        checks = basis.domain_check_points(control[p])
        assert np.all((checks >= lo) & (checks <= hi))
        checked += 1
    assert checked > 20


def test_domain_check_points_lie_on_every_segment_and_include_the_via_points():
    rng = np.random.default_rng(10)
    basis = SplineBasis(3)
    control = random_control(rng, 1)[0]
    points = basis.domain_check_points(control).reshape(3, -1, 2)
    for i in range(3):
        np.testing.assert_allclose(points[i, -1], control[i + 1], atol=1e-12)
        s = np.linspace(0.0, 1.0, 13)[1:]
        np.testing.assert_allclose(points[i], basis.evaluate(control, i, s), atol=1e-12)


# ------------------------------------------------------------------------------------------
# straight plans and polylines
def distance_to_domain_edge(problem, unit):
    """How far the ray from the start along ``unit`` stays in the domain (bisection)."""
    lo, hi = problem.domain[:, 0], problem.domain[:, 1]
    a, b = 0.0, 100.0
    for _ in range(200):
        mid = 0.5 * (a + b)
        point = problem.start + mid * unit
        a, b = (mid, b) if np.all((point >= lo) & (point <= hi)) else (a, mid)
    return a


@pytest.mark.parametrize("problem", PROBLEMS)
def test_straight_plan_is_feasible_collinear_and_of_the_documented_length(problem):
    """Total length ``min(B - l, n L_max, distance to the domain's edge)``, equally split."""
    rng = np.random.default_rng(11)
    basis = SplineBasis(problem.horizon)
    for toward in rng.uniform(0.0, 20.0, size=(20, 2)):
        via = straight_plan(problem, toward)
        control = basis.control_points(problem.start, via)
        violation, lengths = constraint_violation(problem, basis, control)
        assert violation <= FEASIBILITY_TOLERANCE
        unit = (toward - problem.start) / np.linalg.norm(toward - problem.start)
        total = min(problem.remaining, problem.horizon * problem.max_segment_length,
                    distance_to_domain_edge(problem, unit))
        assert lengths.sum() == pytest.approx(total, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(lengths, lengths.sum() / problem.horizon, rtol=1e-12, atol=1e-12)
        offsets = via - problem.start
        cross = offsets[:, 0] * unit[1] - offsets[:, 1] * unit[0]
        np.testing.assert_allclose(cross, 0.0, atol=1e-12)
        assert np.all(offsets @ unit >= 0.0)


def test_straight_plan_toward_its_own_start_heads_for_the_domain_centre():
    problem = PlanningProblem(DOMAIN, np.array([4.0, 10.0]), traveled=190.0, budget=200.0)
    via = straight_plan(problem, problem.start)
    np.testing.assert_allclose(via, [[4.0 + 10 / 3, 10.0], [4.0 + 20 / 3, 10.0], [14.0, 10.0]],
                               atol=1e-12)


def test_straight_plan_stops_at_the_domain_edge():
    problem = PlanningProblem(DOMAIN, np.array([18.5, 10.0]), traveled=0.0, budget=200.0)
    via = straight_plan(problem, np.array([19.9, 10.0]))
    np.testing.assert_allclose(via, [[19.0, 10.0], [19.5, 10.0], [20.0, 10.0]], atol=1e-12)


def test_densify_polyline_keeps_vertices_and_total_length():
    rng = np.random.default_rng(12)
    points = rng.uniform(0.0, 20.0, size=(5, 2))
    for num in (5, 6, 17, 32, 100):
        dense = densify_polyline(points, num)
        assert dense.shape == (num, 2)
        assert polyline_length(dense) == pytest.approx(polyline_length(points), rel=1e-12)
        # every vertex survives, in order
        index = [int(np.argmin(np.linalg.norm(dense - v, axis=1))) for v in points]
        assert index == sorted(index) and index[0] == 0 and index[-1] == num - 1
        np.testing.assert_allclose(dense[index], points, atol=1e-12)
        # the points in between are equally spaced on their edge
        for a, b in zip(index[:-1], index[1:]):
            gaps = np.linalg.norm(np.diff(dense[a:b + 1], axis=0), axis=1)
            np.testing.assert_allclose(gaps, gaps[0], rtol=1e-9)
    with pytest.raises(ValueError):
        densify_polyline(points, 4)


def test_polyline_length_by_hand():
    assert polyline_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == pytest.approx(6.0)


def test_problem_remaining_and_progress():
    problem = PlanningProblem(DOMAIN, np.array([1.0, 1.0]), traveled=150.0, budget=200.0)
    assert problem.remaining == 50.0 and problem.progress == 0.75
    over = PlanningProblem(DOMAIN, np.array([1.0, 1.0]), traveled=210.0, budget=200.0)
    assert over.remaining == 0.0 and over.progress == 1.0
