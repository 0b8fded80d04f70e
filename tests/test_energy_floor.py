"""The least energy budget and the reserve (issue 35, items 2 and 3): a budget is refused unless
it holds the world's reserve and the cheapest plan, and the refusal says so; the MuJoCo reserve
keeps a brake from the speed the rover drives at (not five seconds of the worst case) and the
reading; a run that can plan nothing says so; and ``plot`` tables such a run with "—"."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.config import EpisodeConfig
from rover_env.energy import (BRAKE_DECELERATION, BRAKE_MARGIN_PERIODS, HUSKY_DRIVETRAIN, WH, WHEEL_SPEED_MARGIN,
                              held_side_power_bound)
from rover_env.rover import BRAKE_LIMIT, CONTROL_PERIOD, MAX_RIM_SPEED, read_model, stop_speed_bound

READING_TIME, READING_POWER = 2.0, 20.0  # an energy budget's default reading


@pytest.fixture(scope="module")
def reserve():
    return read_model().energy_reserve(READING_TIME, READING_POWER)


def test_the_brake_is_allowed_the_time_its_speed_needs_and_never_more_than_the_limit(reserve):
    assert reserve.brake_time(0.0) == pytest.approx(BRAKE_MARGIN_PERIODS * CONTROL_PERIOD, abs=1e-12)
    # 0.9 m/s at 0.9 m/s^2: 1 s, 25 periods, and the 2 of the margin
    assert reserve.brake_time(0.9) == pytest.approx((25 + BRAKE_MARGIN_PERIODS) * CONTROL_PERIOD, abs=1e-12)
    assert reserve.brake_time(100.0) == pytest.approx(BRAKE_LIMIT, abs=1e-12)
    speeds = np.linspace(0.0, 6.0, 301)
    times = np.array([reserve.brake_time(v) for v in speeds])
    below_limit = speeds / BRAKE_DECELERATION < BRAKE_LIMIT - BRAKE_MARGIN_PERIODS * CONTROL_PERIOD
    assert np.all(np.diff(times) >= 0) and np.all(times[below_limit] >= speeds[below_limit] / BRAKE_DECELERATION)
    # what the brake may draw: the held rover's power bound (two sides and the avionics) over it
    held = HUSKY_DRIVETRAIN.avionics_power + 2 * held_side_power_bound(
        HUSKY_DRIVETRAIN, 60.0, 60.0, WHEEL_SPEED_MARGIN * 6.057)
    assert reserve.brake_power == pytest.approx(held, rel=1e-9)
    assert reserve.brake(0.9) == pytest.approx(held * (reserve.brake_time(0.9) + CONTROL_PERIOD), rel=1e-12)
    assert reserve.reading == pytest.approx((held + READING_POWER) * READING_TIME, rel=1e-12)


def test_the_planners_reserve_is_the_brake_from_top_speed_and_it_scales_with_the_reading(reserve):
    top = WHEEL_SPEED_MARGIN * 6.057 * 0.1651  # m/s: the wheels' bound at the rim
    assert reserve.top_speed == pytest.approx(top, rel=1e-6)
    assert reserve.total == pytest.approx(reserve.period + reserve.brake(top) + reserve.reading, rel=1e-12)
    worst_case_brake = reserve.brake_power * (BRAKE_LIMIT + CONTROL_PERIOD)  # what it kept before: 5 s of it
    assert reserve.brake(top) < 0.5 * worst_case_brake
    assert reserve.total / WH < 0.36  # from 0.53 Wh
    bare = read_model().energy_reserve(0.0, 0.0)
    assert bare.total == pytest.approx(reserve.total - reserve.reading, rel=1e-12)
    # the speed bound after a period: the margin times the faster of now and the command
    assert stop_speed_bound(0.3, 0.45, -0.2) == pytest.approx(WHEEL_SPEED_MARGIN * 0.45)
    assert stop_speed_bound(0.5, 0.1, 0.1) == pytest.approx(WHEEL_SPEED_MARGIN * 0.5)
    assert stop_speed_bound(0.0, 3.0, 0.0) == pytest.approx(WHEEL_SPEED_MARGIN * MAX_RIM_SPEED)


def test_a_budget_below_the_reserve_and_the_cheapest_plan_is_refused_in_one_line(tmp_path, capsys):
    least, kept, plan = EpisodeConfig(world="mujoco", budget_kind="energy").validate().least_energy_share()
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("earlier results")
    for budget in (0.5, 0.7 * least):
        status = main(["run", "--world", "mujoco", "--budget-kind", "energy", "--budget", f"{budget:.6f}",
                       "--out", str(out)])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and "Traceback" not in err
        assert f"the least a rover can plan with, {least:.3g} Wh: the mujoco world's reserve, {kept:.3g} Wh" in err
        assert f"the cheapest plan, {plan:.3g} Wh" in err
    assert [p.name for p in out.iterdir()] == ["keep.txt"] and (out / "keep.txt").read_text() == "earlier results"


@pytest.mark.slow
def test_a_mujoco_energy_mission_spends_all_but_its_reserve_and_the_cheapest_plan():
    """1.5 Wh: the rover drives until less than its reserve and one cheapest plan is left (with
    the old five-second reserve, 0.79 to 0.97 Wh were spent), and never more than its budget."""
    from evaluation.core.mission import run_episode

    config = EpisodeConfig(world="mujoco", budget_kind="energy", budget=1.5, seed=2).validate()
    least, kept, plan = config.least_energy_share()
    result = run_episode(config)
    steps = [p["step_energy"] for p in result["plans"]]
    assert result["status"] == "completed" and result["energy"] <= 1.5
    assert result["energy"] >= 1.5 - least - max(steps)  # it retired once less than least was left
    assert result["energy"] > 1.0
    assert result["physics"]["energy_reserve"] == pytest.approx(kept, rel=1e-12)


def unreserved_mujoco_world(field, seed, **settings):
    """The MuJoCo world, declared without its reserve: a budget that holds the cheapest plan but
    not the reserve passes the settings check, and its rover cannot plan."""
    from evaluation.core.components import mujoco_world

    return mujoco_world(field, seed, **settings)


@pytest.fixture
def unreserved():
    from evaluation.core.components import WORLDS
    from rover_env.contract import BUDGET_KINDS

    WORLDS.register("mujoco-unreserved", factory=unreserved_mujoco_world, terrain=True, budget_kinds=BUDGET_KINDS)
    yield "mujoco-unreserved"
    WORLDS._components.pop("mujoco-unreserved")


def test_a_run_that_plans_nothing_says_so_and_plot_tables_it_with_dashes(tmp_path, capsys, unreserved):
    from evaluation.core.mission import run_episode

    least, kept, plan = EpisodeConfig(world=unreserved, budget_kind="energy").validate().least_energy_share()
    assert kept == 0.0 and least == plan
    budget = 1.2 * plan  # holds the plan, not the world's 0.35 Wh reserve
    nothing = run_episode(EpisodeConfig(world=unreserved, budget_kind="energy", budget=budget))
    assert nothing["plans"] == [] and nothing["path_length"] == 0.0
    reserve = nothing["physics"]["energy_reserve"]
    assert nothing["status"] == (f"planned nothing: {budget:.3g} Wh left is less than {plan + reserve:.3g} Wh, the "
                                 f"cheapest plan's {plan:.3g} Wh and the world's reserve of {reserve:.3g} Wh")
    planned = run_episode(EpisodeConfig(world="kinematic", budget_kind="energy", budget=budget))
    assert planned["plans"] and planned["status"] == "completed"
    out = tmp_path / "runs"
    out.mkdir()
    for name, result in (("nothing", nothing), ("planned", planned)):
        (out / f"{name}.json").write_text(json.dumps(result))
    capsys.readouterr()
    assert main(["plot", str(out), "--no-run-figure"]) == 0
    worlds = (out / "worlds.md").read_text()
    steps = len(planned["plans"])
    mean_step = np.mean([p["step_distance"] for p in planned["plans"]])
    assert f"| mean step [m] | {mean_step:.2f} (one run) | — | — |" in worlds
    worst = max(p["tracking_error"]["cross_track_max_m"] for p in planned["plans"])
    assert f"| cross-track error, worst step [m] | {worst:.2f} (one run) | — | — |" in worlds
    assert f"- seed 0: {nothing['status']}" in worlds and steps >= 1
    assert math.isfinite(planned["metrics"]["rmse"][-1])
