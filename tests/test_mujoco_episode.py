"""The episode loop in the MuJoCo ``explore`` task: every planner, the real traversed distance as
the budget, readings at the stopped pose, the planned and the driven path with its tracking
error, and bit-for-bit determinism."""

import json
import math

import numpy as np
import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from evaluation.core.recording import thinned
from evaluation.core.metrics import tracking_error
from planners.paths import distance_to_polyline
from evaluation.core.components import method_names

METHODS = method_names()
PLANNERS = ("de", "casadi", "de+casadi")  # the optimisers
from rover_env import default_field
from rover_env.controller import A_BRAKE, GOAL_GAIN, GOAL_TOLERANCE
from rover_env.rover import CONTROL_PERIOD
from tests.helpers import without_timings

BUDGET = 12.0
NOISE = 1e-6  # readings equal the field at the stopped pose to ~1e-6


def mujoco_config(planner="de", **changes):
    settings = dict(objective="aefe", planner=planner, world="mujoco", seed=3, budget=BUDGET,
                    sensor_noise_std=NOISE, fixed_noise=True)
    return EpisodeConfig(**{**settings, **changes})


@pytest.fixture(scope="module")
def runs_and_segments():
    """Each planner's short mission, and the full first segments it planned (32 points each;
    the results keep every 4th)."""
    runs, segments = {}, {}
    for name in PLANNERS:
        segments[name] = []
        runs[name] = run_episode(mujoco_config(name),
                                 on_cycle=lambda scorer, plan, name=name: segments[name].append(plan.first_segment))
    return runs, segments


@pytest.fixture(scope="module")
def runs(runs_and_segments):
    return runs_and_segments[0]


@pytest.mark.parametrize("planner", PLANNERS)
def test_budget_is_the_distance_really_driven_and_never_exceeded(runs, planner):
    result = runs[planner]
    assert result["status"] == "completed"
    assert result["path_length"] <= BUDGET
    assert BUDGET - result["path_length"] < result["config"]["min_segment_length"]
    steps = [p["step_distance"] for p in result["plans"]]
    assert math.isclose(sum(steps), result["path_length"], rel_tol=1e-12)
    # the distance is the chassis' own integral: at least the stop-to-stop chords, and at
    # least the 25 Hz trace's chords (a polyline through points of a curve is never longer)
    for plan in result["plans"]:
        driven = np.array(plan["driven_path"])
        assert np.linalg.norm(np.diff(driven, axis=0), axis=1).sum() <= plan["step_distance"] + 1e-9
    # slip is what the rims rolled beyond the chassis' distance; skid steering scrubs
    physics = result["physics"]
    assert physics["rim_distance"] > result["path_length"]
    assert physics["slip"] == pytest.approx(physics["rim_distance"] / result["path_length"] - 1)
    assert physics["simulated_seconds"] > result["path_length"] / 1.0  # never faster than 1 m/s


@pytest.mark.parametrize("planner", PLANNERS)
def test_readings_are_taken_at_the_pose_where_the_rover_stopped(runs, planner):
    result = runs[planner]
    field = default_field()
    readings = [s for s in result["samples"] if not s["initial"]]
    stops = np.array(result["executed_path"])[1:]
    assert len(readings) == len(result["plans"]) == len(stops)
    for sample, stop, plan in zip(readings, stops, result["plans"]):
        np.testing.assert_array_equal([sample["x"], sample["y"]], stop)
        assert plan["driven_path"][-1] == stop.tolist()
        assert abs(sample["value"] - float(field(stop))) < 10 * NOISE


@pytest.mark.parametrize("planner", PLANNERS)
def test_each_step_records_its_plan_driven_path_and_tracking_error(runs_and_segments, planner):
    result, segments = runs_and_segments[0][planner], runs_and_segments[1][planner]
    starts = np.array(result["executed_path"])[:-1]
    assert len(segments) == len(result["plans"])
    for plan, start, planned in zip(result["plans"], starts, segments):
        driven = np.array(plan["driven_path"])
        np.testing.assert_array_equal(plan["first_segment"][-1], planned[-1])
        assert plan["planned_length"] == pytest.approx(np.linalg.norm(np.diff(planned, axis=0), axis=1).sum())
        assert plan["feasible"] and plan["step_status"] in ("reached", "budget")
        np.testing.assert_array_equal(driven[0], start)  # the trace starts where the step did
        error = plan["tracking_error"]
        assert error["end_error_m"] == pytest.approx(np.linalg.norm(driven[-1] - planned[-1]), abs=1e-12)
        # the kept points are a subset of the 25 Hz trace the maximum was taken over
        cross = distance_to_polyline(driven, planned)
        assert cross.max() <= error["cross_track_max_m"] + 1e-12
        assert 0.0 <= error["cross_track_mean_m"] <= error["cross_track_max_m"]
        if plan["step_status"] == "reached":
            # the controller's goal tolerance, and what the rover rolls on from there at the speed
            # it approaches with (GOAL_GAIN x the tolerance): a control period, then its brake
            approach = GOAL_GAIN * GOAL_TOLERANCE
            assert error["end_error_m"] <= GOAL_TOLERANCE + approach * CONTROL_PERIOD + approach**2 / (2 * A_BRAKE)
    errors = [p["tracking_error"]["cross_track_max_m"] for p in result["plans"]]
    assert max(errors) > 0.01  # a real rover does not follow a spline exactly


@pytest.mark.parametrize("objective", METHODS)
def test_every_objective_drives_the_mujoco_rover_within_its_budget(objective):
    result = run_episode(mujoco_config("de", objective=objective, budget=4.0))
    assert result["status"] == "completed" and result["plans"]
    assert 4.0 - result["path_length"] < result["config"]["min_segment_length"]
    assert result["path_length"] <= 4.0
    stops = np.array(result["executed_path"])[1:]
    readings = np.array([[s["x"], s["y"]] for s in result["samples"] if not s["initial"]])
    np.testing.assert_array_equal(readings, stops)


def test_kinematic_world_tracks_its_plans_exactly():
    result = run_episode(EpisodeConfig(objective="aefe", seed=3, budget=BUDGET))
    for plan in result["plans"]:
        error = plan["tracking_error"]
        assert error["cross_track_max_m"] < 1e-9 and error["end_error_m"] < 1e-9
        assert plan["step_distance"] == pytest.approx(plan["planned_length"], abs=1e-9)
    assert result["physics"] is None


def test_same_seed_same_mujoco_results_bit_for_bit(runs):
    again = run_episode(mujoco_config("de"))
    assert json.dumps(without_timings(again)) == json.dumps(without_timings(runs["de"]))
    assert run_episode(mujoco_config("de", seed=4))["samples"] != runs["de"]["samples"]


def test_mission_time_is_a_whole_number_of_control_periods(runs):
    seconds = runs["de"]["physics"]["simulated_seconds"]
    assert abs(seconds / CONTROL_PERIOD - round(seconds / CONTROL_PERIOD)) < 1e-6
    times = np.array(runs["de"]["metrics"]["mission_time"])  # the physics' clock at each belief
    assert times[0] == 0.0 and times[-1] == seconds and np.all(np.diff(times) > 0)


# --------------------------------------------------------------------------------------------
def test_tracking_error_of_a_parallel_path_is_its_offset():
    planned = np.stack([np.linspace(0.0, 4.0, 9), np.zeros(9)], axis=1)
    driven = np.stack([np.linspace(0.0, 3.0, 31), np.full(31, 0.25)], axis=1)
    driven[0, 1] = 0.0  # it starts on the plan
    error = tracking_error(planned, driven)
    assert error["cross_track_max_m"] == pytest.approx(0.25)
    assert error["cross_track_mean_m"] == pytest.approx(0.25 * 30 / 31)
    assert error["end_error_m"] == pytest.approx(math.hypot(1.0, 0.25))


def test_distance_to_polyline_against_brute_force():
    rng = np.random.default_rng(0)
    polyline, points = rng.uniform(0, 10, (7, 2)), rng.uniform(-2, 12, (50, 2))
    dense = np.vstack([a + np.linspace(0, 1, 20001)[:, None] * (b - a) for a, b in zip(polyline[:-1], polyline[1:])])
    brute = np.linalg.norm(points[:, None] - dense[None], axis=2).min(axis=1)
    np.testing.assert_allclose(distance_to_polyline(points, polyline), brute, atol=1e-3)
    assert np.all(distance_to_polyline(points, polyline) <= brute + 1e-12)


def test_thinned_keeps_the_ends_and_spaces_the_rest():
    path = np.stack([np.linspace(0, 1, 101), np.zeros(101)], axis=1)
    kept = thinned(path, spacing=0.195)
    np.testing.assert_array_equal(kept[[0, -1]], path[[0, -1]])
    np.testing.assert_allclose(kept[:, 0], [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])


def test_plans_shorter_than_the_goal_tolerance_leave_the_rover_in_place_and_end_the_episode():
    result = run_episode(mujoco_config("de", max_segment_length=0.05, budget=5.0))
    assert result["status"].startswith("stopped: the rover moved less than 0.03 m (a tenth of delta) in 20 "
                                       "steps in a row (each plan's segment ended within the controller's "
                                       "goal tolerance)")
    assert result["status"].endswith(f"{5.0 - result['path_length']:.2f} m of budget left")
    assert all(p["step_status"] == "reached" for p in result["plans"])
    assert all(p["planned_length"] <= 0.05 + 1e-9 for p in result["plans"])
    still = [p["step_distance"] for p in result["plans"][-20:]]
    assert max(still) < 1e-3 and len(result["samples"]) == 3 + len(result["plans"])


def test_world_table_gives_means_sems_and_differences_of_methods_run_in_both_worlds(runs):
    from evaluation.reports.worlds_table import world_table

    kinematic = [run_episode(EpisodeConfig(objective="aefe", seed=s, budget=BUDGET, sensor_noise_std=NOISE,
                                           fixed_noise=True)) for s in (3, 4)]
    mujoco = [runs["de"], run_episode(mujoco_config("de", seed=4))]
    table = world_table(kinematic + mujoco + [runs["casadi"]])  # casadi ran in MuJoCo only
    assert table.startswith("**aEFE**: 2 kinematic and 2 MuJoCo runs") and "casadi" not in table

    def mean_sem(values):
        return np.mean(values), np.std(values, ddof=1) / np.sqrt(len(values))

    (mk, sk), (mm, sm) = (mean_sem([r["metrics"]["rmse"][-1] for r in group]) for group in (kinematic, mujoco))
    assert (f"| final RMSE | {mk:.3f} ± {sk:.3f} | {mm:.3f} ± {sm:.3f} | {mm - mk:.3f} ± "
            f"{np.hypot(sk, sm):.3f} |") in table
    (ms, ss) = mean_sem([r["physics"]["slip"] for r in mujoco])
    assert f"| wheel slip (rim / chassis - 1) | 0.00 ± 0.00 | {ms:.2f} ± {ss:.2f} |" in table
    assert "MuJoCo episodes that ended early: 0." in table


def test_a_rover_walled_in_stops_after_twenty_stuck_steps(tmp_path):
    from rover_env.terrain import grid_axes

    xs, ys = grid_axes()
    radius = np.hypot(*(np.stack(np.meshgrid(xs, ys)) - 10.0))
    np.save(tmp_path / "pit.npy", np.where((radius > 1.0) & (radius < 2.0), 2.0, 0.0))  # a 2 m wall
    # no slope limit: the planner plans into the wall, and the physics holds the rover back
    result = run_episode(mujoco_config("de", budget=60.0, terrain=str(tmp_path / "pit.npy"), max_slope=90.0))
    left = 60.0 - result["path_length"]
    assert result["status"] == f"stopped: 20 steps in a row ended stuck or timed out, {left:.2f} m of budget left"
    assert [p["step_status"] for p in result["plans"][-20:]] == ["stuck"] * 20
    assert np.all(np.hypot(*(np.array(result["executed_path"]) - 10.0).T) < 1.5)  # never got out
