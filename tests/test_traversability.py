"""The slope limit: the footprint's tilt against closed forms, the planners' check against a
brute-force one, every planner refusing slope-breaking plans, and CasADi's constraint rows and
their derivatives against numpy's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planners import PlanningProblem, SplineBasis, TrajectoryScorer, fit_gp, make_objective, make_planner
from planners.energy import TerrainGrid
from planners.paths import FEASIBILITY_TOLERANCE, constraint_violation
from planners.traversability import (ESCAPE_RADIUS, MAX_SLOPE_LIMIT_DEG, PLANNING_MARGIN_DEG, SLOPE_SAMPLES,
                                     TRACKING_CLEARANCE, Footprint, SlopeLimit, footprint_pitch_roll, slope_excess, worst_footprint_tilt)
from rover_env.husky import TRACK, WHEELBASE
from rover_env.terrain import EXTENT, crater_heights, crater_ice_field, crater_layout, procedural_heights, ramp_heights

DOMAIN = np.array([[0.0, 20.0], [0.0, 20.0]])
FOOTPRINT = Footprint(WHEELBASE / 2, TRACK / 2)
LIMIT = SlopeLimit(20.0, FOOTPRINT)


@pytest.fixture(scope="module")
def craters() -> TerrainGrid:
    return TerrainGrid(crater_heights(), (EXTENT, EXTENT))


def wheel_heights_tilt(terrain: TerrainGrid, position, direction) -> float:
    """Brute force, written out: the plane through the four wheel contacts by least squares
    (numpy's lstsq on [x, y, 1]), its tilt in degrees."""
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    v = np.array([-u[1], u[0]])
    a, b = FOOTPRINT.half_length, FOOTPRINT.half_width
    wheels = np.array([position + sa * a * u + sb * b * v for sa in (1, -1) for sb in (1, -1)])
    heights = terrain.height_at(wheels)
    (gx, gy, _), *_ = np.linalg.lstsq(np.column_stack([wheels, np.ones(4)]), heights, rcond=None)
    return math.degrees(math.atan(math.hypot(gx, gy)))


def dense_max_tilt(terrain: TerrainGrid, basis: SplineBasis, control: np.ndarray, segments=None,
                   points: int = 1200, shift: float = 0.0) -> float:
    """The footprint's steepest tilt, degrees, at ``points`` parameters a segment, facing the
    spline's tangent (its velocity polynomial evaluated afresh), ``shift`` m to its left."""
    s = np.linspace(0.0, 1.0, points + 1)[1:]
    worst = 0.0
    for i in range(basis.horizon) if segments is None else segments:
        positions = basis.position_basis(s)[i] @ control
        b0, b1, b2 = basis.velocity_coefficients(control)[i]
        tangents = b0 + np.outer(s, b1) + np.outer(s * s, b2)
        directions = tangents / np.linalg.norm(tangents, axis=1, keepdims=True)
        positions = positions + shift * np.stack([-directions[:, 1], directions[:, 0]], axis=1)
        pitch, roll = footprint_pitch_roll(terrain, FOOTPRINT, positions, directions)
        worst = max(worst, float(np.degrees(np.arctan(np.hypot(pitch, roll))).max()))
    return worst


def problem_on(terrain, start, limit=LIMIT, heading=0.0, **kwargs) -> PlanningProblem:
    return PlanningProblem(DOMAIN, np.asarray(start, dtype=float), 0.0, 100.0, terrain=terrain, slope_limit=limit,
                           heading=heading, **kwargs)


def test_a_ramps_tilt_is_its_slope_at_every_heading_split_into_pitch_and_roll():
    """On a plane rising along +x at theta: tan(pitch) = tan(theta) cos(phi), tan(roll) = -tan(theta)
    sin(phi) (heading phi; the left side is downhill facing +y), the tilt theta whatever phi."""
    theta = 17.0
    ramp = TerrainGrid(ramp_heights(theta, start_x=0.0), (EXTENT, EXTENT))
    phi = np.linspace(0.0, 2 * math.pi, 13)
    directions = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    pitch, roll = footprint_pitch_roll(ramp, FOOTPRINT, np.full((13, 2), 3.0), directions)
    slope = math.tan(math.radians(theta))
    np.testing.assert_allclose(pitch, slope * np.cos(phi), atol=1e-12)
    np.testing.assert_allclose(roll, -slope * np.sin(phi), atol=1e-12)
    np.testing.assert_allclose(worst_footprint_tilt(ramp, FOOTPRINT, np.array([3.0, 3.0])), slope, rtol=1e-12)


def test_footprint_tilt_is_the_least_squares_plane_through_the_wheels(craters):
    rng = np.random.default_rng(3)
    for _ in range(40):
        position, angle = rng.uniform(1.0, 19.0, 2), rng.uniform(-math.pi, math.pi)
        direction = np.array([math.cos(angle), math.sin(angle)])
        pitch, roll = footprint_pitch_roll(craters, FOOTPRINT, position, direction)
        assert math.degrees(math.atan(math.hypot(pitch, roll))) == pytest.approx(
            wheel_heights_tilt(craters, position, direction), abs=1e-9)


def test_the_limit_binds_on_craters_and_never_on_the_dunes(craters):
    assert LIMIT.binds(craters)
    for seed in range(5):
        assert not LIMIT.binds(TerrainGrid(procedural_heights(np.random.RandomState(seed)), (EXTENT, EXTENT)))
    assert not SlopeLimit(MAX_SLOPE_LIMIT_DEG, FOOTPRINT).binds(craters)
    assert not LIMIT.binds(None)


@pytest.mark.parametrize("bad", [0.0, -5.0, 91.0, float("nan"), float("inf"), True, "20"])
def test_a_slope_limit_out_of_range_is_refused_in_one_line(bad):
    with pytest.raises(ValueError, match=r"slope limit must be a number of degrees in \(0, 90\]") as err:
        SlopeLimit(bad, FOOTPRINT)
    assert "\n" not in str(err.value)


def random_plans(rng, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(start (2,), via-points (3, 2))`` around the craters: starts within 1.5 radii of a
    crater's centre, first segments 1-5 m, the others random."""
    plans = []
    layout = crater_layout()
    for _ in range(count):
        crater = layout[rng.integers(len(layout))]
        start = np.clip(np.array(crater.centre) + rng.uniform(-1.5, 1.5, 2) * crater.radius, 0.5, 19.5)
        angle, length = rng.uniform(0, 2 * math.pi), rng.uniform(1.0, 5.0)
        first = start + length * np.array([math.cos(angle), math.sin(angle)])
        plans.append((start, np.vstack([first, first + rng.uniform(-5, 5, 2), first + rng.uniform(-8, 8, 2)])))
    return plans


def test_the_planners_check_is_the_rule_at_its_samples_and_holds_densely_between_them(craters):
    """Brute force: each plan's tilt, from the least-squares plane through its wheels, at the
    rule's own points (s = k / 48 on every segment, facing the tangent, and on the first
    segment the lane 0.4 m to either side) decides whether the slope check passes it, exactly;
    and every plan it passes keeps its first segment (the one driven) within the limit at 1,200
    points, on the spline and on its lane."""
    basis, rng = SplineBasis(3), np.random.default_rng(11)
    s = np.arange(1, SLOPE_SAMPLES + 1) / SLOPE_SAMPLES
    allowed = LIMIT.max_slope_deg - PLANNING_MARGIN_DEG
    passed = refused = 0
    for start, via_points in random_plans(rng, 200):
        problem = problem_on(craters, start)
        if problem.start_tilt > LIMIT.tan_limit:
            continue  # the escape allowance: tested on its own below
        control = basis.control_points(start, via_points)
        tilts = []
        for segment, ((b0, b1, b2), rows) in enumerate(zip(basis.velocity_coefficients(control), basis.position_basis(s))):
            for sk, position in zip(s, rows @ control):
                tangent = b0 + sk * b1 + sk * sk * b2
                left = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
                shifts = (0.0, TRACKING_CLEARANCE, -TRACKING_CLEARANCE) if segment == 0 else (0.0,)
                tilts += [wheel_heights_tilt(craters, position + shift * left, tangent) for shift in shifts]
        if float(slope_excess(problem, basis, control)) == 0.0:
            passed += 1
            assert max(tilts) <= allowed + 1e-9
            assert dense_max_tilt(craters, basis, control, segments=[0]) <= LIMIT.max_slope_deg
            for shift in (TRACKING_CLEARANCE, -TRACKING_CLEARANCE):
                assert dense_max_tilt(craters, basis, control, segments=[0], shift=shift) <= LIMIT.max_slope_deg
        else:
            refused += 1
            assert max(tilts) > allowed - 1e-9
    assert passed > 30 and refused > 30  # both kinds were exercised


def test_a_steep_start_may_leave_within_the_escape_radius_but_not_climb_on(craters):
    crater = crater_layout()[0]
    bearing = crater.breach + math.pi  # the steep wall, opposite the breach
    outward = np.array([math.cos(bearing), math.sin(bearing)])
    radii = np.linspace(0.6, 1.0, 41) * crater.radius
    steepest = radii[np.argmax(worst_footprint_tilt(craters, FOOTPRINT, np.array(crater.centre) + np.outer(radii, outward)))]
    start = np.array(crater.centre) + (steepest - 0.1) * outward  # just below the steepest: down is gentler
    problem = problem_on(craters, start)
    assert problem.start_tilt > LIMIT.tan_limit  # on the wall
    basis = SplineBasis(3)
    inward = [start - t * outward for t in (0.3, 0.6, 0.9)]  # down the wall, within the escape radius
    down, _ = constraint_violation(problem, basis, basis.control_points(start, np.array(inward)))
    along = np.array([-outward[1], outward[0]])
    around = [np.array(crater.centre) + steepest * (math.cos(a) * outward + math.sin(a) * along)
              for a in (0.3, 0.6, 0.9)]  # along the wall, beyond the escape radius
    around_violation, _ = constraint_violation(problem, basis, basis.control_points(start, np.array(around)))
    assert np.linalg.norm(around[2] - start) > ESCAPE_RADIUS
    assert down <= FEASIBILITY_TOLERANCE and around_violation > 0.0


@pytest.fixture(scope="module")
def rim_cycle(craters):
    """A cycle beside the steep wall of the richest crater (the field's maximum in its floor),
    the rover facing it: the objective pulls into the crater, the limit forbids the wall."""
    crater = crater_layout()[0]
    bearing = crater.breach + math.pi
    outward = np.array([math.cos(bearing), math.sin(bearing)])
    start = np.clip(np.array(crater.centre) + (crater.radius + 0.8) * outward, 0.5, 19.5)
    field, rng = crater_ice_field(), np.random.default_rng(0)
    points = np.vstack([rng.uniform(0, 20, (25, 2)), start[None], crater.centre])  # one reading in the floor
    fit = fit_gp(DOMAIN, points, field(points) + 0.3 * rng.normal(size=len(points)))
    problem = dataclasses.replace(problem_on(craters, start, heading=float(math.atan2(-outward[1], -outward[0]))),
                                  traveled=85.0)  # late in the budget: aEFE exploits
    return fit.posterior, problem, float(field(points).max())


@pytest.mark.parametrize("planner, params", [("de", {}), ("casadi", {}), ("casadi", {"solver": "ipopt"}),
                                             ("de+casadi", {}), ("coverage", {})])
def test_every_planner_refuses_slope_breaking_plans(rim_cycle, craters, planner, params):
    posterior, problem, best = rim_cycle
    basis = SplineBasis(3)
    objective = None if planner == "coverage" else make_objective("aefe")
    scorer = TrajectoryScorer.for_cycle(posterior, objective, problem, best, basis=basis)
    free = TrajectoryScorer.for_cycle(posterior, objective, problem_on(craters, problem.start, limit=None,
                                                                       heading=problem.heading), best, basis=basis)
    plan = make_planner(planner, params).plan(scorer, np.random.default_rng(2))
    if planner == "coverage":  # a polyline: checked along it, facing along it
        def steepest(path):
            return max((wheel_heights_tilt(craters, a + t * (b - a), b - a) for a, b in zip(path[:-1], path[1:])
                        if np.linalg.norm(b - a) > 1e-9 for t in np.linspace(0, 1, 6)), default=0.0)

        assert steepest(plan.first_segment) <= LIMIT.max_slope_deg
        unlimited = make_planner(planner, params).plan(free, np.random.default_rng(2))
        assert steepest(unlimited.first_segment) > LIMIT.max_slope_deg  # its route runs up the wall
        return
    assert plan.feasible
    control = basis.control_points(problem.start, plan.via_points)
    assert dense_max_tilt(craters, basis, control, segments=[0]) <= LIMIT.max_slope_deg
    unlimited = make_planner(planner, params).plan(free, np.random.default_rng(2))
    # without the limit the same planner plans down the wall, which the limit refuses: it decided the plan
    assert not scorer.score(unlimited.via_points[None]).feasible[0]


def test_casadi_slope_rows_and_their_derivatives_are_numpys(rim_cycle):
    from planners.casadi_planner import CasadiPlanner

    posterior, problem, best = rim_cycle
    basis = SplineBasis(3)
    scorer = TrajectoryScorer.for_cycle(posterior, make_objective("aefe"), problem, best, basis=basis)
    model = CasadiPlanner().model(basis, posterior.num_observations, scorer.objective, scorer.state, problem)
    params = model.parameters(scorer)
    assert model.num_slope_rows == 3 * SLOPE_SAMPLES
    assert params[-1] == max(LIMIT.tan_limit, problem.start_tilt) ** 2  # what each row allows
    rng = np.random.default_rng(5)

    def numpy_tilt2(flat):
        from planners.traversability import plan_samples

        control = basis.control_points(problem.start, flat.reshape(3, 2))
        positions, directions = plan_samples(basis, control)
        pitch, roll = footprint_pitch_roll(problem.terrain, FOOTPRINT, positions, directions)
        return pitch**2 + roll**2

    import casadi as ca

    x = ca.MX.sym("x", 6)
    jacobian = ca.Function("J", [x], [ca.jacobian(model.tilt_function(x, params), x)])
    for _ in range(5):
        flat = (problem.start + rng.uniform(-4, 4, (3, 2))).reshape(-1)
        np.testing.assert_allclose(np.asarray(model.tilt_function(flat, params)).ravel(), numpy_tilt2(flat),
                                   rtol=1e-12, atol=1e-14)
        h = 1e-6
        numeric = np.stack([(numpy_tilt2(flat + h * e) - numpy_tilt2(flat - h * e)) / (2 * h) for e in np.eye(6)], 1)
        exact = np.asarray(jacobian(flat))
        # a wheel whose +-h straddles a cell edge sees the bilinear surface's kink: those rows aside
        close = np.isclose(exact, numeric, rtol=1e-5, atol=1e-7).all(axis=1)
        assert close.mean() > 0.97
