"""The receding-horizon episode in the kinematic world."""

import json

import numpy as np
import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from evaluation.core.metrics import MapMetrics
from evaluation.reports.plots import final_posterior
from evaluation.core.components import method_names

METHODS = method_names()
from rover_env import default_field
from tests.helpers import without_timings
from planners.gp_fit import fit_gp

SHORT = dict(budget=30.0)


@pytest.fixture(scope="module")
def short_runs():
    return {m: run_episode(EpisodeConfig(objective=m, seed=3, **SHORT)) for m in METHODS}


@pytest.mark.parametrize("method", METHODS)
def test_budget_is_hard_and_spent(short_runs, method):
    result = short_runs[method]
    budget, delta = result["config"]["budget"], result["config"]["min_segment_length"]
    lengths = [s["path_length"] for s in result["samples"]]
    assert result["status"] == "completed"
    assert result["path_length"] <= budget
    assert all(b >= a for a, b in zip(lengths, lengths[1:]))
    assert budget - result["path_length"] < delta  # it stopped only once no useful step was left
    # The path really driven is as long as the budget says: sum of the stop-to-stop chords can
    # only be shorter than what was driven along the (curved) segments.
    stops = np.array(result["executed_path"])
    chords = np.linalg.norm(np.diff(stops, axis=0), axis=1).sum()
    assert chords <= result["path_length"] + 1e-9


@pytest.mark.parametrize("method", METHODS)
def test_samples_are_taken_where_the_rover_stopped(short_runs, method):
    result = short_runs[method]
    measured = np.array([[s["x"], s["y"]] for s in result["samples"] if not s["initial"]])
    np.testing.assert_array_equal(measured, np.array(result["executed_path"])[1:])
    assert sum(s["initial"] for s in result["samples"]) == result["config"]["num_initial"]


def test_every_de_plan_was_feasible(short_runs):
    for method in ("aefe", "ucb", "var"):
        assert all(p["feasible"] for p in short_runs[method]["plans"])


def test_recorded_metrics_match_the_final_belief_refit_from_scratch(short_runs):
    result = short_runs["aefe"]
    posterior = final_posterior(result)  # a fresh Cholesky on all samples
    rmse, regret = MapMetrics(default_field(), result["config"]["metric_resolution"]).evaluate(posterior)
    assert rmse == pytest.approx(result["metrics"]["rmse"][-1], abs=1e-9)
    assert regret == pytest.approx(result["metrics"]["simple_regret"][-1], abs=1e-9)
    assert len(result["metrics"]["rmse"]) == len(result["samples"]) - result["config"]["num_initial"] + 1


def test_same_seed_same_results_bit_for_bit():
    config = EpisodeConfig(objective="aefe", seed=7, **SHORT)
    first, second = run_episode(config), run_episode(config)
    assert json.dumps(without_timings(first)) == json.dumps(without_timings(second))
    other = run_episode(EpisodeConfig(objective="aefe", seed=8, **SHORT))
    assert other["samples"] != first["samples"]


def test_results_hold_the_documented_fields(short_runs):
    result = short_runs["ei"]
    assert {"config", "samples", "metrics", "path_length", "plan_times_s", "status"} <= result.keys()
    assert set(result["samples"][0]) == {"x", "y", "value", "path_length", "initial"}
    assert {"path_length", "rmse", "simple_regret"} <= result["metrics"].keys()
    assert result["config"] == EpisodeConfig(objective="ei", seed=3, **SHORT).validate().to_dict()
    assert result["config"]["planner_params"] == {"maxiter": 12, "popsize": 5}  # recorded in full
    assert len(result["plan_times_s"]) == len(result["plans"])


def test_the_default_belief_has_the_fitted_constant_mean_and_records_its_fits(short_runs):
    result = short_runs["aefe"]
    gp, config = result["final_gp"], result["config"]
    assert config["gp_mean"] == "constant" and config["gp_fit"] == "screened"
    points = np.array([[s["x"], s["y"]] for s in result["samples"]])
    values = np.array([s["value"] for s in result["samples"]])
    refits = [p["refit"] for p in result["plans"] if p["refit"] is not None]
    assert len(refits) == gp["refits"] - 1 >= 1
    last = refits[-1]
    assert gp["last_fit"] == last and gp["constant_mean"] == last["constant_mean"] != 0.0
    # the last refit, redone from its readings: the same constant and loss (its warm start only
    # adds a start, so a cold fit reaches the same MAP here)
    fit = fit_gp(np.array(gp["domain"]), points[:last["num_observations"]], values[:last["num_observations"]])
    assert fit.loss == pytest.approx(last["loss"], abs=1e-6)
    assert fit.posterior.constant_mean == pytest.approx(gp["constant_mean"], abs=1e-5)
    assert list(fit.at_bounds) == last["at_bounds"]
    assert gp["prior_mean"] == pytest.approx(gp["constant_mean"] * gp["y_std"] + gp["y_mean"], abs=1e-12)
    initial = fit_gp(np.array(gp["domain"]), points[:config["num_initial"]], values[:config["num_initial"]])
    assert gp["initial_fit"]["num_observations"] == config["num_initial"]
    assert gp["initial_fit"]["loss"] == pytest.approx(initial.loss, abs=1e-9)


def test_zero_mean_runs_record_no_constant():
    result = run_episode(EpisodeConfig(objective="ei", seed=3, gp_mean="zero", **SHORT))
    assert result["final_gp"]["constant_mean"] == 0.0
    assert all(p["refit"] is None or p["refit"]["constant_mean"] == 0.0 for p in result["plans"])


def test_y_best_mean_scores_against_the_best_posterior_mean_at_the_readings():
    seen = []

    def on_cycle(scorer, plan):
        post = scorer.posterior
        seen.append((scorer.state.best_value, float(post.predict(post.train_points)[0].max()),
                     post.best_observed_value))

    run_episode(EpisodeConfig(objective="efe", seed=3, y_best="mean", **SHORT), on_cycle=on_cycle)
    assert len(seen) > 5
    for best, mean_max, reading_max in seen:
        assert best == pytest.approx(mean_max, abs=1e-12)
    assert any(abs(best - reading) > 1e-3 for best, _, reading in seen)


def test_domain_search_box_spans_the_domain_and_keeps_plans_feasible():
    boxes = []

    def on_cycle(scorer, plan):
        boxes.append(scorer.problem.search_bounds())
        assert plan.feasible

    result = run_episode(EpisodeConfig(objective="aefe", seed=3, search_box="domain", **SHORT), on_cycle=on_cycle)
    domain = np.array(result["final_gp"]["domain"])
    for box in boxes:
        np.testing.assert_array_equal(box, np.broadcast_to(domain, box.shape))
    assert result["status"] == "completed" and result["path_length"] <= SHORT["budget"]
    tight = run_episode(EpisodeConfig(objective="aefe", seed=3, **SHORT))
    assert tight["samples"] != result["samples"]


def test_twenty_steps_shorter_than_a_tenth_of_delta_end_the_episode():
    """L_max = 2 cm: every step is shorter than delta / 10 = 3 cm, which the objective (its
    lengths floored at delta) cannot tell from standing still; twenty of them end the mission."""
    result = run_episode(EpisodeConfig(objective="mi", max_segment_length=0.02, budget=5.0))
    assert len(result["plans"]) == 20
    assert result["status"] == (f"stopped: the rover moved less than 0.03 m (a tenth of delta) in 20 steps in a "
                                f"row (each plan was shorter than that), {5.0 - result['path_length']:.2f} m of "
                                f"budget left")
    assert all(0 < p["step_distance"] <= 0.02 + 1e-12 for p in result["plans"])
    # a step of a tenth of delta or more resets the count: delta = 0.15 m makes 2 cm steps idle
    # no longer (0.015 m), and the mission spends its budget
    spent = run_episode(EpisodeConfig(objective="mi", max_segment_length=0.02, min_segment_length=0.15, budget=0.5))
    assert spent["status"] == "completed" and len(spent["plans"]) > 20
