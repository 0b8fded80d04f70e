"""A team of rovers in the kinematic world: the hard team budget, readings where each rover
stopped, the separation from teammates' segments, teammates' fantasies in the planning belief,
the speed model's clock, one-line errors, and a lone rover unchanged."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from planners import SplineBasis
from planners.paths import distance_to_polyline
from rover_env import default_field
from rover_env.fleet import SEPARATION, KinematicFleet, default_starts
from rover_env.motion import BRAKE, STRAIGHT_SPEED, TURN_RATE, drive_time

from helpers import without_timings


@pytest.fixture(scope="module")
def missions():
    """Short random team missions, both sharing modes, 2 to 4 rovers, DE and MI or aEFE."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(8):
        config = EpisodeConfig(objective=("aefe", "mi")[k % 2], rovers=int(rng.integers(2, 5)),
                               budget=float(rng.uniform(8.0, 22.0)), seed=k,
                               budget_sharing=("team", "per-rover")[k // 4], max_segment_length=float(rng.uniform(1.5, 5.0)))
        out.append((config, run_episode(config)))
    return out


def test_the_budget_is_never_exceeded_and_each_rovers_distance_is_its_steps(missions):
    for config, result in missions:
        per_rover = [r["distance"] for r in result["team"]["per_rover"]]
        assert sum(per_rover) <= config.budget + 1e-9
        if config.budget_sharing == "per-rover":
            assert max(per_rover) <= config.budget / config.rovers + 1e-9
        else:
            assert config.budget - sum(per_rover) < config.min_segment_length + 1e-9  # the team spends it
        for k, distance in enumerate(per_rover):
            steps = [p["step_distance"] for p in result["plans"] if p["rover"] == k]
            assert distance == pytest.approx(sum(steps), abs=1e-9)
        assert result["path_length"] == pytest.approx(sum(per_rover), abs=1e-12)


def test_each_reading_is_where_the_rover_that_took_it_stopped(missions):
    for config, result in missions:
        readings = [s for s in result["samples"] if not s["initial"]]
        assert len(readings) == len(result["plans"])
        for sample, plan in zip(readings, sorted(result["plans"], key=lambda p: (p["arrival"], p["rover"]))):
            assert sample["rover"] == plan["rover"] and sample["mission_time"] == plan["arrival"]
            assert [sample["x"], sample["y"]] == plan["driven_path"][-1]
        for k, rover in enumerate(result["team"]["per_rover"]):
            stops = [p["driven_path"][-1] for p in sorted(result["plans"], key=lambda p: p["arrival"]) if p["rover"] == k]
            assert rover["executed_path"][1:] == stops and rover["samples"] == len(stops)


def test_the_clock_runs_forward_and_no_step_is_faster_than_the_speed_model(missions):
    for config, result in missions:
        times = result["metrics"]["mission_time"]
        assert times[0] == 0.0 and np.all(np.diff(times) >= 0) and times[-1] == result["team"]["mission_time"]
        for k in range(config.rovers):
            steps = sorted((p for p in result["plans"] if p["rover"] == k), key=lambda p: p["time"])
            for before, after in zip(steps, steps[1:]):
                assert after["time"] >= before["arrival"] - 1e-12  # a rover drives one segment at a time
            for step in steps:
                assert step["arrival"] - step["time"] >= step["step_distance"] / STRAIGHT_SPEED - 1e-9


def test_each_drive_takes_the_speed_models_time_from_the_heading_it_left_with():
    """Two rovers' drives of known shape: each arrives at its commit time plus the closed form
    (turn, then a trapezoid), the second drive of rover 0 turning from its first's last edge."""
    fleet = KinematicFleet(default_field(), np.array([[5.0, 5.0], [15.0, 15.0]]), budget=50.0)
    fleet.reset()
    fleet.commit(0, np.array([[5.0, 8.0], [9.0, 8.0]]))  # up 3 m (a quarter turn), then 4 m east
    fleet.commit(1, np.array([[14.9, 15.0]]))  # 0.1 m west: a half turn, a triangle
    ramps = STRAIGHT_SPEED / BRAKE  # s: speeding up and braking cost this much beyond the cruise
    first, second = fleet.advance(), fleet.advance()
    assert (first.rover, second.rover) == (1, 0)
    assert first.time == pytest.approx(math.pi / TURN_RATE + 2 * math.sqrt(0.1 / BRAKE), rel=1e-12)
    assert second.time == pytest.approx(math.pi / 2 / TURN_RATE + 7.0 / STRAIGHT_SPEED + ramps, rel=1e-12)
    fleet.commit(0, np.array([[9.0, 4.0]]))  # from facing east, a quarter turn south, 4 m
    third = fleet.advance()
    assert third.time == pytest.approx(second.time + math.pi / 2 / TURN_RATE + 4.0 / STRAIGHT_SPEED + ramps,
                                       rel=1e-12)


def test_a_committed_segment_keeps_clear_of_every_teammate_driving_or_stopped(missions):
    """From every teammate's committed segment and every stopped teammate, at least the
    separation, or no closer than the rover already was."""
    basis = SplineBasis(3)
    checked = 0
    for config, result in missions:
        plans = result["plans"]
        starts = {k: np.array(p) for k, p in enumerate(result["team"]["starts"])}
        position, ordered = dict(starts), sorted(plans, key=lambda p: (p["time"], p["arrival"]))
        origin = {}
        for p in sorted(plans, key=lambda p: p["arrival"]):  # where each step started
            origin[id(p)] = position[p["rover"]]
            position[p["rover"]] = np.array(p["driven_path"][-1])
        for p in ordered:
            control = basis.control_points(origin[id(p)], np.array(p["via_points"]))
            first = basis.domain_check_points(control)[:12]
            for j in set(range(config.rovers)) - {p["rover"]}:
                driving = [q for q in plans if q["rover"] == j and q["time"] <= p["time"] < q["arrival"]]
                if driving:
                    teammate = np.array(driving[0]["driven_path"])
                else:  # stopped: where its last step before p ended, or its start
                    done = [q for q in plans if q["rover"] == j and q["arrival"] <= p["time"]]
                    teammate = np.array([max(done, key=lambda q: q["arrival"])["driven_path"][-1] if done
                                         else starts[j]])
                clearance = min(SEPARATION, float(distance_to_polyline(origin[id(p)], teammate)))
                assert distance_to_polyline(first, teammate).min() >= clearance - 1e-6
                checked += 1
    assert checked > 40


def test_teammates_readings_to_come_are_mean_valued_fantasies_in_the_planning_belief():
    """With fantasies on, a rover's planning belief holds, after the real readings, one point
    at the end of each teammate's committed segment, valued at the belief's own mean there:
    conditioning on its mean leaves the mean there unchanged. Off: the real readings only."""
    seen, samples = {"on": [], "off": []}, {}
    for fantasies in seen:
        config = EpisodeConfig(objective="mi", rovers=3, budget=10.0, team_fantasies=fantasies, seed=3)
        samples[fantasies] = run_episode(config, on_cycle=lambda scorer, plan, f=fantasies: seen[f].append(
            (scorer.posterior, np.array([s[-1] for s in scorer.problem.teammate_segments if len(s) > 1]))))["samples"]
    for mode, cycles in seen.items():
        readings = np.array([[s["x"], s["y"]] for s in samples[mode]])  # in the order they arrived
        assert any(len(ends) for _, ends in cycles)
        for posterior, ends in cycles:
            m = len(ends) if mode == "on" else 0
            real = posterior.num_observations - m
            # the real readings so far, in order, and then (on) the fantasies, nothing else
            np.testing.assert_allclose(posterior.train_points[:real], readings[:real], rtol=0, atol=1e-12)
            if m:
                np.testing.assert_allclose(posterior.train_points[-m:], ends, rtol=0, atol=1e-12)
                mean, _ = posterior.predict(ends)
                np.testing.assert_allclose(mean, posterior.observed_values[-m:], rtol=0, atol=1e-9)


def test_with_plans_every_via_point_of_each_driving_teammates_plan_is_a_fantasy():
    """``team_fantasies = "plans"``: after the real readings, each driving teammate's whole plan
    (its n via-points, the first its committed segment's end) as mean-valued fantasies."""
    cycles, horizon = [], EpisodeConfig().horizon
    config = EpisodeConfig(objective="mi", rovers=3, budget=10.0, team_fantasies="plans", seed=3)
    samples = run_episode(config, on_cycle=lambda scorer, plan: cycles.append(
        (scorer.posterior, np.array([s[-1] for s in scorer.problem.teammate_segments if len(s) > 1]))))["samples"]
    readings = np.array([[s["x"], s["y"]] for s in samples])
    assert sum(len(ends) for _, ends in cycles) > 10
    for posterior, ends in cycles:
        m = horizon * len(ends)
        real = posterior.num_observations - m
        np.testing.assert_allclose(posterior.train_points[:real], readings[:real], rtol=0, atol=1e-12)
        if m:
            fantasies = posterior.train_points[-m:].reshape(len(ends), horizon, 2)
            np.testing.assert_allclose(fantasies[:, 0], ends, rtol=0, atol=1e-12)  # each plan's first via-point
            mean, _ = posterior.predict(posterior.train_points[-m:])
            np.testing.assert_allclose(mean, posterior.observed_values[-m:], rtol=0, atol=1e-9)


def test_drive_time_is_the_speed_models_closed_form():
    straight = np.array([[0.0, 0.0], [4.5, 0.0]])
    assert drive_time(straight, 0.0) == pytest.approx(4.5 / STRAIGHT_SPEED + STRAIGHT_SPEED / BRAKE, rel=1e-12)
    assert drive_time(straight, math.pi) == pytest.approx(math.pi / TURN_RATE + 4.5 / STRAIGHT_SPEED
                                                          + STRAIGHT_SPEED / BRAKE, rel=1e-12)
    short = np.array([[1.0, 1.0], [1.0, 1.1]])  # 0.1 m: it never reaches full speed
    assert drive_time(short, math.pi / 2) == pytest.approx(2 * math.sqrt(0.1 / BRAKE), rel=1e-12)
    assert drive_time(short[:1], 0.0) == 0.0


def test_an_edge_under_a_nanometre_sets_no_turn_in_drive_time():
    # A route piece can start with an edge ~1e-15 m long, its direction rounding noise (issue
    # 25): here it points backwards, which once added a half turn (6.7 s) to the clock.
    tail = np.array([[3.0, 2.0], [6.0, 2.0]])
    noisy = np.vstack([[3.0 + 1e-15, 2.0], tail])
    assert np.linalg.norm(noisy[1] - noisy[0]) > 0.0
    assert drive_time(noisy, 0.0) == drive_time(tail, 0.0) == 3.0 / STRAIGHT_SPEED + STRAIGHT_SPEED / BRAKE
    assert drive_time(np.array([[1.0, 1.0], [1.0 + 1e-15, 1.0]]), math.pi) == 0.0


def test_the_fleet_world_cuts_a_segment_where_the_team_budget_ends():
    fleet = KinematicFleet(default_field(), np.array([[5.0, 5.0], [15.0, 15.0]]), budget=6.0)
    fleet.reset()
    fleet.commit(0, np.array([[5.0, 9.0]]))  # 4 m
    fleet.commit(1, np.array([[15.0, 10.0]]))  # 5 m asked, 2 m left to the team
    assert fleet.distances.tolist() == [4.0, 2.0] and fleet.budget_left(0) == 0.0
    first, second = fleet.advance(), fleet.advance()
    assert (first.rover, second.rover) == (1, 0)  # the shorter drive stops first
    assert second.status == "reached" and first.status == "budget" and first.retired
    np.testing.assert_allclose(first.position, [15.0, 13.0])
    with pytest.raises(ValueError, match="no rover is driving"):
        fleet.advance()


def test_rovers_arriving_within_a_nanosecond_arrive_lowest_index_first():
    # Mirror-image segments about x = 10, committed at one clock: equal in exact arithmetic,
    # rover 1's 1 ulp shorter diagonal makes its arrival 1 ulp earlier, which once let it
    # read first (issue 25).
    fleet = KinematicFleet(default_field(), np.array([[8.0, 10.0], [12.0, 10.0]]), budget=100.0)
    fleet.reset()
    fleet.commit(0, np.array([[8.0, 12.0], [6.0, 14.0]]))
    fleet.commit(1, np.array([[12.0, 12.0], [14.0, np.nextafter(14.0, 0.0)]]))
    times = [drive_time(fleet.committed(k), 0.0) for k in (0, 1)]
    assert times[1] == np.nextafter(times[0], 0.0)
    first, second = fleet.advance(), fleet.advance()
    assert (first.rover, second.rover) == (0, 1)
    assert first.time == times[0] and second.time == fleet.mission_time() == times[0]  # the clock never runs back
    # a real gap still orders by time: rover 1's mirror-image segment, 1 um shorter, ends first
    fleet.commit(0, np.array([[8.0, 8.0]]))
    fleet.commit(1, np.array([[12.0, 8.0 + 1e-6]]))
    assert fleet.advance().rover == 1


def test_default_starts_are_apart_and_inside():
    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    np.testing.assert_array_equal(default_starts(domain, 1), [[10.0, 10.0]])
    for k in range(2, 9):
        starts = default_starts(domain, k)
        gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1)[np.triu_indices(k, 1)]
        assert gaps.min() >= SEPARATION and np.all(np.abs(starts - 10.0) <= 3.0 + 1e-12)


def test_a_team_mission_is_deterministic():
    config = EpisodeConfig(objective="aefe", rovers=2, budget=8.0, seed=5, starts="4,4;16,16")
    first, second = run_episode(config), run_episode(config)
    assert without_timings(first) == without_timings(second)
    assert first["team"]["starts"] == [[4.0, 4.0], [16.0, 16.0]]


def test_a_lone_rover_is_recorded_and_hashed_as_before_teams():
    lone = EpisodeConfig(rovers=1)
    assert lone.run_hash() == EpisodeConfig().run_hash()
    assert not {"rovers", "starts", "budget_sharing", "team_fantasies"} & set(lone.to_dict())
    result = run_episode(EpisodeConfig(budget=3.0))
    assert "team" not in result and "rover" not in result["samples"][-1]


@pytest.mark.parametrize("args, message", [
    (["--rovers", "0"], "rovers must be an integer from 1 to 8, got 0"),
    (["--rovers", "9"], "rovers must be an integer from 1 to 8, got 9"),
    (["--rovers", "2", "--starts", "1,1;30,2"], "--starts: rover 2's start [30.0, 2.0] is outside the field's domain"),
    (["--rovers", "2", "--starts", "5,5;5.5,5.5"], "--starts: rovers 1 and 2 start 0.71 m apart; they must be at least 1.5 m apart"),
    (["--rovers", "3", "--starts", "5,5;9,9"], "--starts gives 2 positions for 3 rovers; give one a rover"),
    (["--rovers", "2", "--starts", "5;9"], "--starts must be 'X,Y;X,Y;...' in metres"),
    (["--budget-sharing", "per-rover"], "--budget-sharing is a team setting; it needs --rovers 2 or more"),
    (["--rovers", "2", "--world", "mujoco", "--starts", "19,19;30,2"], "--starts: rover 2's start [30.0, 2.0] is outside"),
    (["--rovers", "2", "--objective", "coverage"], "planner coverage follows its own route and plans alone"),
])
def test_bad_team_input_is_one_line_exit_2(tmp_path, capsys, args, message):
    assert main(["run", *args, "--budget", "5", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_team_missions_sweep_resume_plot_and_replay(tmp_path, capsys):
    out = tmp_path / "team"
    args = ["sweep", "--objectives", "mi", "--rovers", "2", "--seeds", "2", "--budget", "6", "--workers", "2",
            "--out", str(out), "--no-progress"]
    assert main(args) == 0
    assert main(args) == 0 and "0 ran, 2 already finished" in capsys.readouterr().out
    names = sorted(p.name for p in out.glob("*.json"))
    assert len(names) == 2 and all(n.startswith("mi_de_kinematic-2rovers_seed00") for n in names)
    assert main(["plot", str(out)]) == 0
    assert (out / "comparison.png").stat().st_size > 10_000 and len(list(out.glob("mi_de_*.png"))) == 1
    assert main(["compare-planners", "--objectives", "mi", "--rovers", "2", "--seeds", "1", "--budget", "5",
                 "--casadi-starts", "2", "--out", str(tmp_path / "replay")]) == 0
    summary = (tmp_path / "replay" / "summary.md").read_text()
    assert "| de+casadi |" in summary


def test_a_rover_stepping_less_than_a_tenth_of_delta_twenty_times_stops_alone():
    result = run_episode(EpisodeConfig(objective="mi", rovers=2, max_segment_length=0.02, budget=5.0))
    for k, rover in enumerate(result["team"]["per_rover"]):
        stop = re.fullmatch(r"stopped: the rover moved less than 0\.03 m \(a tenth of delta\) in 20 steps in a row "
                            r"\(each plan was shorter than that\), (\d+\.\d\d) m of budget left", rover["status"])
        assert stop is not None, rover["status"]
        # the team's remainder when it stopped: at least what is left at the end, at most the budget
        assert 5.0 - result["path_length"] - 0.005 <= float(stop.group(1)) <= 5.0
        assert sum(p["rover"] == k for p in result["plans"]) == 20


def test_the_separation_violation_equals_its_brute_force():
    """Bounding boxes skip only points that cannot be too close: the summed violation equals
    the distance from every check point to every teammate's polyline, computed one by one."""
    from planners import PlanningProblem
    from planners.paths import constraint_violation

    rng = np.random.default_rng(4)
    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    teammates = tuple(np.cumsum(rng.normal(0, 0.4, (32, 2)), axis=0) + rng.uniform(6, 14, 2) for _ in range(3))
    problem = PlanningProblem(domain, np.array([10.0, 10.0]), 0.0, 200.0, teammate_segments=teammates)
    alone = PlanningProblem(domain, np.array([10.0, 10.0]), 0.0, 200.0)
    basis = SplineBasis(3)
    via = rng.uniform(0.5, 19.5, (200, 3, 2))
    control = basis.control_points(problem.start, via)
    with_team, _ = constraint_violation(problem, basis, control)
    without, _ = constraint_violation(alone, basis, control)
    first = basis.domain_check_points(control)[:, :12]
    clearances = [min(SEPARATION, float(distance_to_polyline(problem.start, t))) for t in teammates]
    assert min(clearances) < SEPARATION  # one teammate passes closer to the start: it keeps that
    brute = sum(np.maximum(c - distance_to_polyline(first, t), 0.0).sum(axis=-1) for t, c in zip(teammates, clearances))
    np.testing.assert_allclose(with_team - without, brute, rtol=0, atol=1e-12)
    assert (brute > 0).sum() > 20 and (brute == 0).sum() > 20
    # A stopped teammate 0.8 m away: plans keep 0.8 m from it, not the separation.
    parked = np.array([[10.8, 10.0]])
    near = PlanningProblem(domain, np.array([10.0, 10.0]), 0.0, 200.0, teammate_segments=(parked,))
    np.testing.assert_allclose(near.teammates_in_reach[1], [0.8], rtol=0, atol=1e-12)
    with_parked, _ = constraint_violation(near, basis, control)
    brute = np.maximum(0.8 - np.linalg.norm(first - parked[0], axis=-1), 0.0).sum(axis=-1)
    np.testing.assert_allclose(with_parked - without, brute, rtol=0, atol=1e-12)
    assert (brute > 0).sum() > 5


def test_one_rover_starts_where_starts_says():
    result = run_episode(EpisodeConfig(objective="mi", starts="4.5,6", budget=3.0))
    assert result["executed_path"][0] == [4.5, 6.0]
