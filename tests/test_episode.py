"""The receding-horizon episode in the kinematic world."""

import json

import numpy as np
import pytest

from evaluation.config import EpisodeConfig
from evaluation.episode import run_episode
from evaluation.metrics import MapMetrics
from evaluation.plots import final_posterior
from planners import METHODS
from rover_env import default_field
from tests.helpers import without_timings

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
    assert result["config"] == EpisodeConfig(objective="ei", seed=3, **SHORT).to_dict()
    assert len(result["plan_times_s"]) == len(result["plans"])
