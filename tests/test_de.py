"""The differential-evolution planner: feasible, self-consistent and deterministic plans."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from planners.de import DEPlanner
from planners.gp import GPHyperparameters, GPPosterior
from planners.objectives import AdaptiveEFE, ObjectiveState
from planners.paths import (
    FEASIBILITY_TOLERANCE,
    PlanningProblem,
    SplineBasis,
    constraint_violation,
    polyline_length,
    straight_plan,
)
from planners.trajectory import TrajectoryScorer

DOMAIN = np.array([[0.0, 20.0], [0.0, 20.0]])
BUDGET = 200.0


@dataclass(frozen=True, eq=False)
class RecordingScorer(TrajectoryScorer):
    """A scorer that remembers every batch it scored."""

    calls: list = field(default_factory=list)
    final_population: object = None

    def score(self, via_points):
        scores = super().score(via_points)
        self.calls.append((np.array(via_points, dtype=float), scores))
        return scores


def make_posterior(seed=0, n=12):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 20.0, size=(n, 2))
    y = np.exp(-0.5 * np.sum((x - [5.0, 6.0]) ** 2, axis=1) / 2.5**2) + 0.05 * rng.normal(size=n)
    return GPPosterior.from_data(DOMAIN, x, y, GPHyperparameters((0.2, 0.2), 0.01))


POSTERIOR = make_posterior()

STATES = {
    "centre": (np.array([10.0, 10.0]), 0.0),
    "corner": (np.array([0.0, 0.0]), 60.0),
    "far_corner": (np.array([20.0, 20.0]), 120.0),
    "small_remaining": (np.array([15.0, 4.0]), BUDGET - 2.0),
    "tiny_remaining_at_edge": (np.array([20.0, 7.0]), BUDGET - 0.6),
}


def make_scorer(start, traveled, cls=TrajectoryScorer):
    problem = PlanningProblem(DOMAIN, start, traveled, BUDGET)
    state = ObjectiveState(POSTERIOR.best_observed_value, problem.progress)
    return cls(POSTERIOR, AdaptiveEFE(), state, problem, SplineBasis(problem.horizon))


def dense_lengths(basis, control, per_segment=100_001):
    s = np.linspace(0.0, 1.0, per_segment)
    return np.array([polyline_length(basis.evaluate(control, i, s)) for i in range(basis.horizon)])


_PLANS = {}


def plan_for(name, seed=0):
    """Plan once per (state, seed) for the whole module (DE is the slow part)."""
    key = (name, seed)
    if key not in _PLANS:
        scorer = make_scorer(*STATES[name], cls=RecordingScorer)
        planner = DEPlanner()
        result = planner.plan(scorer, np.random.default_rng(seed))
        object.__setattr__(scorer, "final_population", planner.last_population)  # best first
        _PLANS[key] = scorer, result
    return _PLANS[key]


@pytest.mark.parametrize("name", STATES)
def test_de_plan_satisfies_every_constraint(name):
    scorer, result = plan_for(name)
    problem, basis = scorer.problem, scorer.basis
    assert result.via_points.shape == (3, 2)
    control = basis.control_points(problem.start, result.via_points)
    violation, lengths = constraint_violation(problem, basis, control)
    assert violation <= FEASIBILITY_TOLERANCE, (result.message, violation)
    assert result.feasible
    # independently, by dense sampling of the spline
    dense = dense_lengths(basis, control)
    assert dense[0] <= problem.max_segment_length * (1 + 1e-6) + 1e-12
    assert dense.sum() <= problem.remaining * (1 + 1e-6) + 1e-12
    s = np.linspace(0.0, 1.0, 2001)
    points = np.concatenate([basis.evaluate(control, i, s) for i in range(3)])
    assert np.all(points >= DOMAIN[:, 0] - 1e-3) and np.all(points <= DOMAIN[:, 1] + 1e-3)
    assert np.all(result.via_points >= DOMAIN[:, 0]) and np.all(result.via_points <= DOMAIN[:, 1])


@pytest.mark.parametrize("name", STATES)
def test_de_score_equals_the_scorers_score_of_the_returned_plan(name):
    scorer, result = plan_for(name)
    fresh = make_scorer(*STATES[name])
    scores = fresh.score(result.via_points[None])
    assert result.score == pytest.approx(float(scores.values[0]), rel=1e-12, abs=1e-12)
    assert result.feasible == bool(scores.feasible[0])


@pytest.mark.parametrize("name", STATES)
def test_first_segment_runs_from_the_start_to_the_first_via_point_along_the_spline(name):
    scorer, result = plan_for(name)
    problem, basis = scorer.problem, scorer.basis
    seg = result.first_segment
    assert seg.shape == (32, 2)
    np.testing.assert_allclose(seg[0], problem.start, atol=1e-12)
    np.testing.assert_allclose(seg[-1], result.via_points[0], atol=1e-12)
    control = basis.control_points(problem.start, result.via_points)
    dl1 = float(basis.segment_lengths(control)[0])
    length = polyline_length(seg)
    assert length <= dl1 + 1e-9
    assert length >= dl1 - 1e-3
    # every sample lies on the first spline segment
    s = np.linspace(0.0, 1.0, 20001)
    curve = basis.evaluate(control, 0, s)
    gaps = np.min(np.linalg.norm(seg[:, None, :] - curve[None], axis=-1), axis=1)
    assert gaps.max() < 1e-3


@pytest.mark.parametrize("name", STATES)
def test_de_plan_is_the_best_feasible_plan_it_evaluated(name):
    """Elitist DE: the returned plan beats its initial population and every other trial."""
    scorer, result = plan_for(name)
    search = scorer.calls if result.message == "de" else scorer.calls[:-1]
    initial_values, initial_feasible = search[0][1].values, search[0][1].feasible
    assert len(initial_values) >= 5 * 6  # popsize 5 x 6 parameters
    feasible_values = np.concatenate([s.values[s.feasible] for _, s in search])
    if initial_feasible.any():
        assert result.score >= initial_values[initial_feasible].max() - 1e-12
    if feasible_values.size:
        assert result.message.startswith("de") and not result.fallback
        assert result.score == pytest.approx(feasible_values.max(), abs=1e-12)
    else:  # no feasible member: the documented fallback
        assert result.message.startswith("fallback") and result.fallback
        best_member = scorer.final_population[0]
        np.testing.assert_allclose(result.via_points, straight_plan(scorer.problem, best_member[0]),
                                   atol=1e-12)
    assert result.nfev == sum(len(s.values) for _, s in search)


def test_de_beats_the_straight_plan_toward_the_posterior_mean_peak():
    scorer, result = plan_for("centre")
    xs, ys = np.meshgrid(np.linspace(0, 20, 41), np.linspace(0, 20, 41))
    grid = np.stack([xs.ravel(), ys.ravel()], axis=-1)
    peak = grid[np.argmax(POSTERIOR.predict(grid)[0])]
    straight = make_scorer(*STATES["centre"]).score(straight_plan(scorer.problem, peak)[None])
    assert result.score >= float(straight.values[0])


def test_same_seed_gives_the_identical_plan_and_other_seeds_differ():
    a = DEPlanner().plan(make_scorer(*STATES["centre"]), np.random.default_rng(7))
    b = DEPlanner().plan(make_scorer(*STATES["centre"]), np.random.default_rng(7))
    c = DEPlanner().plan(make_scorer(*STATES["centre"]), np.random.default_rng(8))
    np.testing.assert_array_equal(a.via_points, b.via_points)
    np.testing.assert_array_equal(a.first_segment, b.first_segment)
    assert a.score == b.score and a.nfev == b.nfev
    assert not np.array_equal(a.via_points, c.via_points)


@pytest.mark.parametrize("seed", range(5))
def test_de_keeps_searching_when_its_initial_population_is_all_infeasible(seed):
    """The 1e6 offset must not trip scipy's relative convergence test (std <= tol * |mean|)
    on a population of infeasible plans: the search should go on toward feasibility."""
    scorer = make_scorer(*STATES["small_remaining"], cls=RecordingScorer)
    planner = DEPlanner()
    result = planner.plan(scorer, np.random.default_rng(seed))
    population = 6 * planner.popsize
    initial = scorer.calls[0][1]
    assert len(initial.values) == population
    generations = result.nfev // population - 1
    if not initial.feasible.any():
        assert result.message.startswith("de") or generations >= planner.maxiter, (
            f"DE stopped after {generations} generation(s) with no feasible member "
            f"({result.message})")


def long_horizon_scorer(remaining: float, horizon: int = 8, cls=RecordingScorer):
    """A cycle late in a mission at ``horizon`` via-points: ``remaining`` metres left, the
    rover in the middle of the field."""
    problem = PlanningProblem(DOMAIN, np.array([9.0, 11.0]), BUDGET - remaining, BUDGET, horizon=horizon)
    state = ObjectiveState(POSTERIOR.best_observed_value, problem.progress)
    return cls(POSTERIOR, AdaptiveEFE(), state, problem, SplineBasis(horizon))


@pytest.mark.parametrize("remaining", [15.0, 5.0, 1.0])
@pytest.mark.parametrize("seed", range(2))
def test_a_population_with_no_feasible_member_is_pulled_into_the_feasible_set_not_abandoned(remaining, seed):
    """At n = 8 with 15 m left or less, no DE member is feasible in 12 generations (8
    via-points drawn in a +-15 m box are far longer than 15 m). The plan must still be DE's best feasible plan under the objective, not the
    objective-blind straight line: every member is pulled toward the rover and DE runs on."""
    scorer = long_horizon_scorer(remaining)
    result = DEPlanner().plan(scorer, np.random.default_rng(seed))
    assert "pulled toward the rover" in result.message, result.message
    assert len(scorer.calls) == 2 * 13  # two runs of 12 generations and an initial population
    assert result.feasible and not result.fallback
    feasible_values = np.concatenate([s.values[s.feasible] for _, s in scorer.calls])
    assert result.score == pytest.approx(feasible_values.max(), abs=1e-12)  # the best plan it found
    assert result.nfev == sum(len(s.values) for _, s in scorer.calls)
    restart = scorer.calls[13][1]  # the second run's initial population, as DE scored it
    assert restart.feasible.all()
    assert result.score >= restart.values[-1]  # the straight line the fallback would have been


@pytest.mark.parametrize("remaining", [15.0, 1.0])
def test_a_pulled_population_keeps_each_members_shape_at_the_largest_feasible_size(remaining):
    scorer = long_horizon_scorer(remaining)
    problem, start = scorer.problem, scorer.problem.start
    rng = np.random.default_rng(3)
    bounds = problem.search_bounds()
    population = rng.uniform(bounds[..., 0], bounds[..., 1], size=(40, 8, 2))
    assert not scorer.score(population).feasible.any()
    pulled, evaluations = DEPlanner._pulled_into_feasible_set(scorer, population)
    pulled = pulled.reshape(40, 8, 2)
    assert evaluations == 0  # no teammate: the closed form needs no scoring
    scores = scorer.score(pulled)
    assert scores.feasible.all()
    np.testing.assert_allclose(pulled[-1], straight_plan(problem, population[0, 0]), atol=1e-12)
    offsets, original = pulled[:-1] - start, population[:-1] - start
    scale = np.sum(offsets * original, axis=(1, 2)) / np.sum(original**2, axis=(1, 2))
    np.testing.assert_allclose(offsets, scale[:, None, None] * original, atol=1e-12)  # the same shape
    grown = start + 1.001 * offsets
    assert not scorer.score(grown).feasible.any()  # and as large as it may be


def test_a_cycle_with_a_feasible_member_runs_scipys_de_once():
    """The pull is only for a population with no feasible member: elsewhere DE is the paper's."""
    scorer = long_horizon_scorer(150.0, horizon=3)
    result = DEPlanner().plan(scorer, np.random.default_rng(0))
    assert result.message == "de"
    assert result.nfev == 5 * 6 * 13  # popsize x 2n members, 12 generations and the initial population


def _remaining_before_each_plan(result: dict) -> list[float]:
    budget, traveled, remaining = result["config"]["budget"], 0.0, []
    for plan in result["plans"]:
        remaining.append(budget - traveled)
        traveled += plan["step_distance"]
    return remaining


@pytest.mark.slow
def test_a_long_horizon_mission_plans_by_the_objective_to_its_last_metres():
    """At n = 8 and B = 40 m, 35 of 41 cycles were objective-blind straight lines (no DE member
    feasible). Now none is; the results count such cycles (0) and record each plan's flag."""
    from evaluation.core.config import EpisodeConfig
    from evaluation.core.mission import run_episode

    result = run_episode(EpisodeConfig(horizon=8, budget=40.0))
    assert result["fallbacks"] == sum(p["fallback"] for p in result["plans"]) == 0
    assert all(p["feasible"] for p in result["plans"])
    pulled = [r for p, r in zip(result["plans"], _remaining_before_each_plan(result)) if "pulled" in p["message"]]
    assert len(pulled) > len(result["plans"]) / 2  # the regime the fallback used to own
    assert max(pulled) > 10.0


def test_aefe_and_efe_plan_differently_where_de_used_to_fall_back():
    """With B = 10 m at n = 8 every cycle was the fallback, so aEFE and EFE drove the identical
    mission; planned by the objective, their temperatures tell them apart."""
    from evaluation.core.config import EpisodeConfig
    from evaluation.core.mission import run_episode

    paths = [run_episode(EpisodeConfig(objective=o, horizon=8, budget=10.0))["executed_path"] for o in ("aefe", "efe")]
    assert paths[0] != paths[1]
