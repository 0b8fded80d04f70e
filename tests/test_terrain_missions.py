"""Terrain in the missions: the crater terrain and its field, the slope limit held along every
path driven (a lone rover and a team), the limit deciding plans, and a rover walled in by
slopes stopping without breaking it. Kinematic world: the rover drives its plan exactly, so
the driven path is the planned one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.settings import DEFAULT_MAX_SLOPE_DEG
from evaluation.core.mission import run_episode
from rover_env.terrain import (CRATER_FLOOR, cell_slopes_deg, crater_heights, crater_ice_bumps, crater_ice_field,
                               crater_layout, grid_axes, start_slope_problem)


def craters_config(**changes) -> EpisodeConfig:
    settings = dict(objective="efe", world="kinematic", terrain="craters", field="crater-ice", budget_kind="energy",
                    budget=6.0, seed=2)
    return EpisodeConfig(**{**settings, **changes}).validate_with_field()


def test_the_crater_terrain_is_one_layout_a_seed_with_walls_of_25_to_35_degrees():
    assert np.array_equal(crater_heights(0), crater_heights(0))
    assert not np.allclose(crater_heights(0), crater_heights(1))
    heights = crater_heights()
    slopes = cell_slopes_deg(heights)
    xs, ys = grid_axes()
    cx, cy = np.meshgrid(xs[:-1] + (xs[1] - xs[0]) / 2, ys[:-1] + (ys[1] - ys[0]) / 2)
    for crater in crater_layout():
        r = np.hypot(cx - crater.centre[0], cy - crater.centre[1]) / crater.radius
        assert 25.0 <= slopes[(r > CRATER_FLOOR) & (r < 1.05)].max() <= 35.0  # the walls
        bearing = np.arctan2(cy - crater.centre[1], cx - crater.centre[0]) - crater.breach
        off_breach = np.abs(np.arctan2(np.sin(bearing), np.cos(bearing))) > 1.0
        assert slopes[(r < 0.4) & off_breach].max() < 8.0  # the floor, where the breach's ramp does not reach
        gx, gy = np.meshgrid(xs, ys)
        around = np.hypot(gx - crater.centre[0], gy - crater.centre[1]) / crater.radius < 1.3
        lowest = np.unravel_index(np.argmin(np.where(around, heights, np.inf)), heights.shape)
        assert math.hypot(xs[lowest[1]] - crater.centre[0], ys[lowest[0]] - crater.centre[1]) < (CRATER_FLOOR + 0.1) * crater.radius  # the swells tilt the floor
    assert start_slope_problem(heights, (10.0, 10.0)) is None  # the default start stands on the plain


def test_the_ice_lies_in_the_crater_floors_its_maximum_in_the_first():
    field, bumps = crater_ice_field(), crater_ice_bumps()
    grid = np.stack(np.meshgrid(np.linspace(0, 20, 401), np.linspace(0, 20, 401)), axis=-1)
    values = field(grid)
    best = grid[np.unravel_index(np.argmax(values), values.shape)]
    first = crater_layout()[0]
    assert np.linalg.norm(best - np.array(first.centre)) < 0.1  # the bumps are 10 m apart: next to no pull
    for crater, bump in zip(crater_layout(), bumps):
        assert bump["center"] == list(crater.centre)


@pytest.fixture(scope="module")
def limited_and_free():
    return run_episode(craters_config()), run_episode(craters_config(max_slope=90.0))


def test_every_path_driven_keeps_the_limit_and_without_it_the_same_mission_breaks_it(limited_and_free):
    limited, free = limited_and_free
    tilts = [p["max_tilt_deg"] for p in limited["plans"]]
    assert tilts and max(tilts) <= DEFAULT_MAX_SLOPE_DEG
    assert all(p["feasible"] for p in limited["plans"])
    assert max(p["max_tilt_deg"] for p in free["plans"]) > DEFAULT_MAX_SLOPE_DEG  # the limit decided something
    assert limited["config"]["max_slope"] == DEFAULT_MAX_SLOPE_DEG and free["config"]["max_slope"] == 90.0


def test_the_per_metre_arm_plans_the_metres_its_energy_left_drives_and_stops_at_the_battery():
    from evaluation.core.components import WORLDS
    from evaluation.core.belief import Belief
    from evaluation.core.planning import PlanningCycles, budget_share

    result = run_episode(craters_config(plan_cost="distance", max_slope=90.0))
    assert result["config"]["plan_cost"] == "distance" and result["energy"] <= 6.0 + 1e-12
    assert result["status"] == "completed"
    # one cycle by hand, after a step: the problem is in metres, driven and to come
    for plan_cost in ("distance", "energy"):
        config = craters_config(plan_cost=plan_cost)
        field = crater_ice_field()
        world = WORLDS.get("kinematic").factory(field, 0, starts=np.array([[10.0, 10.0]]), budget=budget_share(config),
                                                 **config.world_settings(), **config.energy_settings())
        points, values = world.reset()
        cycles = PlanningCycles(config, field.domain)
        world.commit(0, np.array([[10.0, 10.0], [12.0, 11.0]]))
        world.advance()
        problem = cycles.scorer(Belief(config, field.domain, points.tolist(), values.tolist()), world, 0).problem
        left = 6.0 - float(world.energies[0])
        if plan_cost == "distance":
            assert problem.energy is None and problem.traveled == pytest.approx(math.hypot(2.0, 1.0))
            model = config.energy()
            assert problem.remaining == pytest.approx(left / model.floor(5.0) * 5.0, rel=1e-12)
        else:
            assert problem.energy == config.energy() and problem.remaining == pytest.approx(left, rel=1e-12)


def test_a_team_keeps_the_limit_rover_by_rover():
    result = run_episode(craters_config(rovers=2, budget=8.0, budget_sharing="per-rover"))
    per_rover = {k: [] for k in range(2)}
    for plan in result["plans"]:
        per_rover[plan["rover"]].append(plan["max_tilt_deg"])
    assert all(tilts and max(tilts) <= DEFAULT_MAX_SLOPE_DEG for tilts in per_rover.values())


def test_a_rover_walled_in_by_slopes_stops_without_breaking_the_limit(tmp_path):
    xs, ys = grid_axes()
    radius = np.hypot(*(np.stack(np.meshgrid(xs, ys)) - 10.0))
    np.save(tmp_path / "pit.npy", np.clip((radius - 1.5) * math.tan(math.radians(40.0)), 0.0, 1.5))  # 40 degree walls
    config = EpisodeConfig(objective="aefe", terrain=str(tmp_path / "pit.npy"), budget=40.0, seed=1).validate_with_field()
    result = run_episode(config)
    assert max(p["max_tilt_deg"] for p in result["plans"]) <= DEFAULT_MAX_SLOPE_DEG
    assert all(p["feasible"] for p in result["plans"])
    assert np.all(np.hypot(*(np.array(result["executed_path"]) - 10.0).T) < 1.5)  # never on the wall
    free = run_episode(dataclasses.replace(config, max_slope=90.0))  # without the limit it climbs out
    assert np.hypot(*(np.array(free["executed_path"]) - 10.0).T).max() > 2.0


class StraightDownTheWall:
    """A planner (a plug-in, registered for the test) that plans the straight line toward the
    richest crater's floor every cycle, reporting it as scored: its plan breaks the limit once
    the rover stands at the wall."""

    def __init__(self):
        self.calls = 0

    def plan(self, scorer, rng):
        from planners import PlanResult
        from planners.paths import straight_plan

        self.calls += 1
        problem = scorer.problem
        via_points = straight_plan(problem, np.array(crater_layout()[0].centre), scorer.basis)
        control = scorer.basis.control_points(problem.start, via_points)
        scores = scorer.score(via_points[None])
        return PlanResult(via_points, scorer.basis.sample_segment(control, 0, problem.segment_samples),
                          float(scores.values[0]), bool(scores.feasible[0]), 1, 0.0, "straight")


def test_a_rover_whose_planner_finds_only_slope_breaking_plans_stops_and_never_drives_one():
    from planners import PLANNERS

    made = []
    PLANNERS.register("wallward", factory=lambda: made.append(StraightDownTheWall()) or made[-1])
    try:
        crater = crater_layout()[0]
        bearing = crater.breach + math.pi  # toward the steep wall, opposite the breach
        start = np.array(crater.centre) + (crater.radius + 1.2) * np.array([math.cos(bearing), math.sin(bearing)])
        result = run_episode(EpisodeConfig(objective="aefe", planner="wallward", terrain="craters", field="crater-ice",
                                           start=tuple(start), budget=30.0, seed=0).validate_with_field())
    finally:
        PLANNERS._components.pop("wallward")
    assert result["status"].startswith("stopped: no plan found keeps within the 20 degree slope limit")
    assert all(p["feasible"] for p in result["plans"])  # the breaking plans were refused, not driven
    assert max((p["max_tilt_deg"] for p in result["plans"]), default=0.0) <= DEFAULT_MAX_SLOPE_DEG
    assert made[0].calls == len(result["plans"]) + 3  # the driven plans, then three refused searches
