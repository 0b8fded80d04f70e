"""The CasADi/IPOPT planner: the same objective as the numpy scorer, feasible plans, never
worse than DE when seeded from it, and solver failures that never escape."""

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from helpers import score_gradient

from planners import (CasadiPlanner, DEPlanner, GPHyperparameters, GPPosterior, ObjectiveState,
                      PlanningProblem, SplineBasis, TrajectoryScorer, make_objective)
from planners.casadi_planner import PAD
from planners.paths import FEASIBILITY_TOLERANCE, constraint_violation

DOMAIN = np.array([[0.0, 20.0], [0.0, 20.0]])
OBJECTIVES = ("aefe", "efe", "ei", "ucb", "mi", "var")


def posterior(n=25, seed=0, constant_mean=-0.6):
    """A belief with a constant prior mean ``c != 0`` (standardised units), as fits give."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 20.0, (n, 2))
    y = np.exp(-0.5 * np.sum((x - [5.0, 6.0]) ** 2, axis=1) / 2.5**2) + 0.1 * rng.normal(size=n)
    return GPPosterior.from_data(DOMAIN, x, y, GPHyperparameters((0.2, 0.3), 0.02, constant_mean))


def scorer_for(objective, post=None, start=(10.0, 10.0), traveled=60.0, horizon=3):
    post = post or posterior()
    problem = PlanningProblem(DOMAIN, np.array(start), traveled, 200.0, horizon=horizon)
    state = ObjectiveState(post.best_observed_value, problem.progress)
    return TrajectoryScorer(post, make_objective(objective), state, problem, SplineBasis(horizon))


def feasible_plans(scorer, count, seed=1):
    rng = np.random.default_rng(seed)
    bounds = scorer.problem.search_bounds()
    n = scorer.problem.horizon
    plans = rng.uniform(bounds[..., 0], bounds[..., 1], size=(40 * count * n, n, 2))
    return plans[scorer.score(plans).feasible][:count]


@pytest.fixture(scope="module")
def planner():
    return CasadiPlanner(starts=4, seed_with_de=True)


@pytest.mark.parametrize("constant_mean", (-0.6, 0.0, 1.3))
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_symbolic_objective_equals_the_numpy_score(planner, objective, constant_mean):
    scorer = scorer_for(objective, posterior(constant_mean=constant_mean))
    model = planner.model(scorer.basis, scorer.posterior.num_observations, scorer.objective)
    params = model.parameters(scorer)
    plans = feasible_plans(scorer, 12)
    assert len(plans) >= 8
    symbolic = np.array([model.objective(v, params) for v in plans])
    np.testing.assert_allclose(symbolic, scorer.score(plans).values, rtol=0, atol=1e-9)


@pytest.mark.parametrize("objective", ("aefe", "ei", "mi"))
def test_symbolic_gradient_matches_central_differences_of_the_numpy_score(planner, objective):
    scorer = scorer_for(objective)
    model = planner.model(scorer.basis, scorer.posterior.num_observations, scorer.objective)
    params = model.parameters(scorer)
    for plan in feasible_plans(scorer, 3, seed=2):
        np.testing.assert_allclose(model.gradient(plan, params), score_gradient(scorer, plan), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("seeded", (False, True))
@pytest.mark.parametrize("state", ({"start": (10.0, 10.0), "traveled": 60.0},
                                   {"start": (0.5, 19.5), "traveled": 190.0}))
def test_plans_satisfy_every_constraint_by_the_numpy_path_code(seeded, state):
    scorer = scorer_for("aefe", **state)
    result = CasadiPlanner(starts=4, seed_with_de=seeded).plan(scorer, np.random.default_rng(0))
    control = scorer.basis.control_points(scorer.problem.start, result.via_points)
    violation, _ = constraint_violation(scorer.problem, scorer.basis, control)
    assert result.feasible and violation <= FEASIBILITY_TOLERANCE, result.message
    assert result.score == pytest.approx(scorer.score(result.via_points[None]).values[0], abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_de_plus_casadi_improves_on_des_plan_on_the_same_state(seed):
    """Never below DE holds by construction (the refinement keeps DE's plan unless it beats
    it); what can fail is the refinement itself: on these states it raises DE's score by 7 to
    30% (measured), so a refinement that no longer moves the plan fails here."""
    scorer = scorer_for("aefe", post=posterior(seed=seed))
    de = DEPlanner().plan(scorer, np.random.default_rng(seed))
    refined = CasadiPlanner(starts=4, seed_with_de=True).plan(scorer, np.random.default_rng(seed))
    assert refined.score > 1.05 * de.score and "improved" in refined.message
    assert refined.score == pytest.approx(scorer.score(refined.via_points[None]).values[0], abs=1e-12)


class _DEScoredARoundingLower(DEPlanner):
    """DE whose own batched call scored its plan a rounding error below what the refinement's
    call of another size gives its unrefined copy (1e-12 relative: beyond either call's last
    bits, so the refinement's copy always looks better by rounding alone)."""

    def plan(self, scorer, rng):
        result = super().plan(scorer, rng)
        return dataclasses.replace(result, score=result.score - 1e-12 * max(1.0, abs(result.score)))


def test_de_plus_casadi_keeps_des_plan_unless_the_refinement_beats_it_by_more_than_rounding():
    # Issue 25: with no refinement (0 Newton steps, DE's plan the only start) the pool holds DE's
    # plan and its copy, which once won by the last bits, with another recorded score and message.
    scorer = scorer_for("aefe")
    de = _DEScoredARoundingLower().plan(scorer, np.random.default_rng(0))
    kept = CasadiPlanner(starts=1, seed_with_de=True, de_planner=_DEScoredARoundingLower(), max_iter=0).plan(
        scorer, np.random.default_rng(0))
    assert kept.message.endswith("; DE's plan kept") and kept.score == de.score
    np.testing.assert_array_equal(kept.via_points, de.via_points)
    refined = CasadiPlanner(starts=1, seed_with_de=True, de_planner=_DEScoredARoundingLower()).plan(
        scorer, np.random.default_rng(0))
    assert "DE's plan kept" not in refined.message and refined.score > de.score + 1e-9 * abs(de.score)


def test_the_nlp_is_built_once_per_padded_size(planner):
    fresh = CasadiPlanner(starts=2)
    for n in (5, 9, PAD):  # one padded size
        fresh.plan(scorer_for("mi", post=posterior(n)), np.random.default_rng(n))
    assert fresh.builds == 1
    fresh.plan(scorer_for("mi", post=posterior(PAD + 1)), np.random.default_rng(0))
    assert fresh.builds == 2


def test_solver_failures_never_escape_and_are_recorded():
    scorer = scorer_for("efe")
    starved = CasadiPlanner(starts=3, max_iter=1, solver="ipopt")
    result = starved.plan(scorer, np.random.default_rng(0))
    assert result.feasible and "Maximum_Iterations_Exceeded" in result.message

    def crash(*args, **kwargs):
        raise RuntimeError("solver crashed")

    for solver in ("ipopt", "newton"):
        broken = CasadiPlanner(starts=3, solver=solver)
        model = broken.model(scorer.basis, scorer.posterior.num_observations, scorer.objective)
        model.solver = crash  # every start fails: the best feasible start (or the fallback) wins
        model._batched_models[3] = crash
        result = broken.plan(scorer, np.random.default_rng(0))
        assert result.feasible and "RuntimeError x3" in result.message, solver


def test_replay_runs_every_planner_on_the_de_episodes_own_cycles():
    from evaluation.studies.compare import replay_cycles, summarise
    from evaluation.core.config import EpisodeConfig
    from evaluation.core.mission import run_episode

    config = EpisodeConfig(objective="aefe", seed=4, budget=12.0)
    records = replay_cycles(config, starts=2)
    episode = run_episode(config)  # the replay must not perturb the DE episode
    assert [r["de"]["score"] for r in records] == [p["score"] for p in episode["plans"]]
    assert all(r["casadi"]["feasible"] and r["de+casadi"]["feasible"] for r in records)
    summary = summarise(records)
    assert summary["cycles"] == len(episode["plans"])
    de = np.array([r["de"]["score"] for r in records])
    wins = np.mean(np.array([r["de+casadi"]["score"] for r in records]) > de + 1e-12)
    assert summary["de+casadi"]["wins_over_de"] == pytest.approx(wins)


def test_compare_planners_rejects_coverage_with_exit_2(tmp_path, capsys):
    from evaluation.cli import main

    assert main(["compare-planners", "--objectives", "coverage", "--out", str(tmp_path / "c")]) == 2
    assert "allowed: aefe" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_every_objective_plans_with_every_planner(objective):
    scorer = scorer_for(objective)
    for planner in (DEPlanner(), CasadiPlanner(starts=2), CasadiPlanner(starts=2, seed_with_de=True)):
        result = planner.plan(scorer, np.random.default_rng(0))
        fresh = scorer.score(result.via_points[None])
        assert result.feasible and bool(fresh.feasible[0])
        assert result.score == pytest.approx(float(fresh.values[0]), abs=1e-12)


@dataclass(frozen=True)
class FiveParameters:
    """A plug-in-like objective whose symbolic form takes more parameters than the built-ins'
    three slots: ``a mu + b s^2 + c mu s^2 + d + e s``."""

    def __call__(self, mean, variance, state):
        a, b, c, d, e = self.symbolic_parameters(state)
        return a * mean + b * variance + c * mean * variance + d + e * np.sqrt(variance)

    def symbolic_parameters(self, state):
        return [0.7, -0.4, 0.25, state.best_value, 1.1]

    def symbolic_score(self, mean, variance, p):
        import casadi as ca

        return p[0] * mean + p[1] * variance + p[2] * mean * variance + p[3] + p[4] * ca.sqrt(variance)


def test_an_objective_with_more_symbolic_parameters_than_the_slots_is_written_exactly(planner):
    post = posterior()
    problem = PlanningProblem(DOMAIN, np.array([10.0, 10.0]), 60.0, 200.0)
    scorer = TrajectoryScorer(post, FiveParameters(), ObjectiveState(post.best_observed_value, problem.progress),
                              problem, SplineBasis(3))
    model = planner.model(scorer.basis, post.num_observations, scorer.objective, scorer.state)
    params = model.parameters(scorer)
    plans = feasible_plans(scorer, 10)
    np.testing.assert_allclose([model.objective(v, params) for v in plans], scorer.score(plans).values, rtol=0, atol=1e-9)
    # the NLP's own f, at a plan whose first segment is shorter than delta: its smooth floor
    # reads delta from the parameter vector, behind the objective's block of five
    short = np.array([[10.05, 10.02], [11.0, 10.5], [12.0, 11.0]])
    control = scorer.basis.control_points(problem.start, short)
    splits = scorer.basis.slowest_points(scorer.basis.speed_polynomials(scorer.basis.velocity_coefficients(control)))
    nlp_f = model.solver.get_function("nlp_f")
    f = float(nlp_f(short.reshape(-1), np.concatenate([params, splits.reshape(-1)]))[0])
    assert scorer.basis.segment_lengths(control)[0] < problem.min_segment_length
    assert -f == pytest.approx(model.objective(short, params, smooth=True), abs=1e-6)


@pytest.mark.parametrize("horizon", [pytest.param(n, marks=pytest.mark.slow) if n >= 6 else n for n in range(2, 9)])
def test_the_symbolic_objective_equals_the_numpy_score_at_every_horizon(planner, horizon):
    """For n = 2 to 8 via-points and every objective, to 1e-9; the NLP is built once per
    (padded N, n, objective)."""
    for objective in OBJECTIVES:
        scorer = scorer_for(objective, horizon=horizon)
        model = planner.model(scorer.basis, scorer.posterior.num_observations, scorer.objective, scorer.state)
        assert model is planner.model(scorer.basis, scorer.posterior.num_observations, scorer.objective, scorer.state)
        params = model.parameters(scorer)
        plans = feasible_plans(scorer, 6)
        assert len(plans) >= 4, objective
        symbolic = np.array([model.objective(v, params) for v in plans])
        np.testing.assert_allclose(symbolic, scorer.score(plans).values, rtol=0, atol=1e-9, err_msg=objective)


@pytest.mark.parametrize("horizon", range(2, 9))
def test_every_planner_plans_feasibly_at_every_horizon(horizon):
    scorer = scorer_for("aefe", horizon=horizon)
    for planner in (DEPlanner(), CasadiPlanner(starts=2), CasadiPlanner(starts=2, seed_with_de=True),
                    CasadiPlanner(starts=2, solver="ipopt"), CasadiPlanner(starts=2, seed_with_de=True, solver="ipopt")):
        result = planner.plan(scorer, np.random.default_rng(0))
        assert result.via_points.shape == (horizon, 2)
        control = scorer.basis.control_points(scorer.problem.start, result.via_points)
        violation, _ = constraint_violation(scorer.problem, scorer.basis, control)
        assert result.feasible and violation <= FEASIBILITY_TOLERANCE, (horizon, result.message)


def test_an_infeasible_start_is_pulled_toward_the_rover_by_the_largest_feasible_factor():
    from planners.trajectory import shrink_to_feasible

    scorer = scorer_for("aefe")
    origin = scorer.problem.start
    far = np.array([[[18.0, 18.0], [19.0, 2.0], [1.0, 1.0]]])  # a first segment far past L_max = 5 m
    good = feasible_plans(scorer, 1)
    starts = np.concatenate([good, far])
    assert list(scorer.score(starts).feasible) == [True, False]
    factors = 0.8 ** np.arange(1, 16)
    restored, scored = shrink_to_feasible(scorer, starts, factors)
    np.testing.assert_array_equal(restored[0], good[0])
    t = (restored[1] - origin) / (far[0] - origin)
    k = int(np.argmin(np.abs(factors - t[0, 0])))
    np.testing.assert_allclose(t, factors[k], rtol=1e-12)  # the whole plan scaled about the rover
    assert scorer.score(restored[1:]).feasible[0]
    assert k == 0 or not scorer.score((origin + factors[k - 1] * (far - origin))).feasible[0]
    assert scored == 2 + len(factors)


@pytest.mark.parametrize("horizon", (2, 5))
def test_the_newton_refinement_raises_every_start_it_moves_and_keeps_it_feasible(horizon):
    scorer = scorer_for("aefe", horizon=horizon)
    planner = CasadiPlanner(starts=4, max_iter=3)
    model = planner.model(scorer.basis, scorer.posterior.num_observations, scorer.objective)
    starts = feasible_plans(scorer, 4, seed=3)
    bounds = scorer.problem.search_bounds()
    solutions, failures, _, note = planner._newton(scorer, model, model.parameters(scorer), starts,
                                                   bounds[..., 0].reshape(-1), bounds[..., 1].reshape(-1))
    before, after = scorer.score(starts), scorer.score(np.array(solutions))
    assert not failures and after.feasible.all()
    moved = np.any(np.array(solutions) != starts, axis=(1, 2))
    assert moved.any() and note.startswith(f"{moved.sum()} of 4 starts improved")
    assert np.all(after.values[moved] > before.values[moved]) and np.all(after.values[~moved] == before.values[~moved])
