"""The kinematic world: dm_env conformance, the hard budget and where readings are taken."""

from __future__ import annotations

import math
import unittest

from dm_env import test_utils  # needs dm-tree, a dependency of dm-control
import numpy as np
import pytest

from rover_env.explore_interface import SEGMENT_SAMPLES
from rover_env.fields import default_field, grid_field
from rover_env.kinematic import KinematicExploreEnv
from rover_env.motion import walk_polyline
from tests.helpers import ReachesEndOfEpisode


def route_piece(route, a, b, num=SEGMENT_SAMPLES):
    """``num`` points along the polyline ``route`` between arc lengths a and b."""
    cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    t = np.linspace(a, b, num)
    return np.stack([np.interp(t, cumulative, route[:, d]) for d in range(2)], axis=-1)


ROUTE = np.array([[10.0, 10.0], [16.0, 10.0], [16.0, 16.0], [4.0, 16.0], [4.0, 4.0], [16.0, 4.0]])


class KinematicEnvironmentConformanceTest(ReachesEndOfEpisode, test_utils.EnvironmentTestMixin,
                                          unittest.TestCase):
    """dm_env's contract, over whole episodes of a 20 m budget (4 steps of 5 m, then LAST)."""

    def make_object_under_test(self):
        return KinematicExploreEnv(default_field(), budget=20.0, seed=0)

    def make_action_sequence(self):
        for k in range(11):  # two episodes and a bit: 5 m pieces of a route from the start
            k = k % 5
            yield route_piece(ROUTE, 5.0 * k, 5.0 * (k + 1))


# ------------------------------------------------------------------------------------------
# walk_polyline
def test_walk_polyline_cuts_at_the_distance_by_hand():
    start, waypoints = np.array([0.0, 0.0]), np.array([[3.0, 0.0], [3.0, 4.0]])
    end, moved, heading, path = walk_polyline(start, waypoints, 5.0)
    np.testing.assert_allclose(end, [3.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(path, [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]], atol=1e-12)
    assert moved == 5.0 and heading == pytest.approx(math.pi / 2)
    end, moved, heading, _ = walk_polyline(start, waypoints, 10.0)
    np.testing.assert_allclose(end, [3.0, 4.0])
    assert moved == pytest.approx(7.0) and heading == pytest.approx(math.pi / 2)
    end, moved, heading, _ = walk_polyline(start, waypoints, 3.0)
    np.testing.assert_allclose(end, [3.0, 0.0], atol=1e-12)
    assert moved == 3.0 and heading == pytest.approx(0.0)


def test_walk_polyline_skips_zero_length_edges_and_reports_no_heading_without_motion():
    start = np.array([1.0, 1.0])
    end, moved, heading, path = walk_polyline(start, np.array([[1.0, 1.0], [1.0, 1.0]]), 4.0)
    np.testing.assert_array_equal(end, start)
    np.testing.assert_array_equal(path, [start])
    assert moved == 0.0 and heading is None
    end, moved, heading, _ = walk_polyline(start, np.array([[1.0, 1.0], [0.0, 1.0], [0.0, 1.0]]), 4.0)
    np.testing.assert_allclose(end, [0.0, 1.0])
    assert moved == pytest.approx(1.0) and heading == pytest.approx(math.pi)


def test_walk_polyline_skips_edges_under_a_nanometre_and_takes_no_heading_from_them():
    # ~1e-15 m edges pointing backwards, their direction rounding noise (issue 25): the heading
    # of the last motion, the next step's turn, is the real edge's.
    start = np.array([3.0 + 1e-15, 2.0])
    end, moved, heading, path = walk_polyline(start, np.array([[3.0, 2.0], [6.0, 2.0], [6.0 - 1e-15, 2.0]]), 10.0)
    assert heading == 0.0 and moved == 3.0
    np.testing.assert_array_equal(path, [start, [6.0, 2.0]])
    np.testing.assert_array_equal(end, [6.0, 2.0])


def test_walk_polyline_stops_exactly_at_the_budget_on_random_polylines():
    rng = np.random.default_rng(0)
    for _ in range(50):
        start = rng.uniform(0, 20, size=2)
        waypoints = rng.uniform(0, 20, size=(rng.integers(1, 8), 2))
        route = np.vstack([start, waypoints])
        total = float(np.sum(np.linalg.norm(np.diff(route, axis=0), axis=1)))
        limit = rng.uniform(0.0, 1.5 * total)
        end, moved, _, path = walk_polyline(start, waypoints, limit)
        assert moved == pytest.approx(min(limit, total), abs=1e-12)
        np.testing.assert_allclose(end, route_piece(route, 0.0, min(limit, total), 2)[-1], atol=1e-9)
        # the walked path: from the start along the route, as long as the move, ending at the end
        np.testing.assert_array_equal(path[0], start)
        np.testing.assert_array_equal(path[-1], end)
        assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(moved, abs=1e-9)
        np.testing.assert_array_equal(path[1:-1], route[1:len(path) - 1])


# ------------------------------------------------------------------------------------------
# the environment
def _random_action(rng, domain):
    return rng.uniform(domain[:, 0], domain[:, 1], size=(SEGMENT_SAMPLES, 2))


def test_traveled_never_exceeds_the_budget_under_random_waypoints():
    rng = np.random.default_rng(1)
    env = KinematicExploreEnv(default_field(), budget=60.0, seed=1)
    timestep = env.reset()
    steps, total = 0, 0.0
    while not timestep.last():
        before = timestep.observation["position"].copy()
        action = _random_action(rng, env.domain)
        timestep = env.step(action)
        obs = timestep.observation
        traveled = float(obs["traveled_distance"][0])
        total += float(obs["step_distance"][0])
        assert traveled <= 60.0
        assert traveled == pytest.approx(total, abs=1e-9)
        assert float(obs["remaining_budget"][0]) == pytest.approx(60.0 - traveled, abs=1e-12)
        # the world moves exactly as walk_polyline says, from where the rover was
        end, moved, _, _ = walk_polyline(before, action, 60.0 - (traveled - obs["step_distance"][0]))
        np.testing.assert_allclose(obs["position"], end, atol=1e-9)
        assert moved == pytest.approx(float(obs["step_distance"][0]), abs=1e-9)
        steps += 1
        assert steps < 100
    assert env.traveled_distance == pytest.approx(60.0, abs=1e-9)
    assert float(timestep.observation["remaining_budget"][0]) < env.min_step_length


def x_field():
    """A field equal to x, affinely: a steep, known gradient."""
    xs = np.linspace(0.0, 20.0, 11)
    return grid_field(np.tile(xs, (5, 1)))


def test_measurement_is_taken_at_the_stopped_position():
    field = x_field()
    env = KinematicExploreEnv(field, budget=12.0, start=[2.0, 10.0], sensor_noise_std=1e-9, seed=2)
    env.reset()
    action = np.linspace([3.0, 10.0], [18.0, 10.0], SEGMENT_SAMPLES)  # 16 m of commanded travel
    timestep = env.step(action)
    obs = timestep.observation
    # cut at 12 m: x = 14, not at the commanded end x = 18
    np.testing.assert_allclose(obs["position"], [14.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(obs["measurement_position"], obs["position"], atol=0)
    assert obs["measurement_valid"][0] == 1.0
    expected = float(field(np.array([14.0, 10.0])))
    assert obs["measurement"][0] == pytest.approx(expected, abs=1e-7)
    assert expected != pytest.approx(float(field(np.array([18.0, 10.0]))), abs=0.1)
    assert timestep.reward == obs["measurement"][0]
    assert timestep.last()
    assert obs["heading"][0] == pytest.approx(0.0)


def test_measurements_follow_the_rover_over_several_steps():
    field = x_field()
    env = KinematicExploreEnv(field, budget=40.0, sensor_noise_std=1e-9, seed=3)
    first = env.reset()
    assert first.observation["measurement_valid"][0] == 0.0
    np.testing.assert_allclose(first.observation["initial_values"],
                               field(first.observation["initial_positions"]), atol=1e-7)
    position = first.observation["position"]
    for target in ([15.0, 10.0], [15.0, 3.0], [1.0, 3.0]):
        timestep = env.step(np.linspace(position, target, SEGMENT_SAMPLES))
        assert timestep.mid() and timestep.discount == 1.0
        obs = timestep.observation
        position = obs["position"]
        np.testing.assert_allclose(obs["position"], target, atol=1e-9)
        assert obs["measurement"][0] == pytest.approx(float(field(np.array(target))), abs=1e-7)


def test_initial_readings_lie_in_the_domain_and_are_noisy_field_values():
    env = KinematicExploreEnv(default_field(), num_initial=8, sensor_noise_std=0.3, seed=4)
    obs = env.reset().observation
    assert obs["initial_positions"].shape == (8, 2)
    assert np.all(env.field.contains(obs["initial_positions"]))
    residual = obs["initial_values"] - env.field(obs["initial_positions"])
    assert 0.0 < np.abs(residual).max() < 5 * 0.3


def test_same_seed_gives_the_same_observations():
    rng = np.random.default_rng(5)
    actions = [_random_action(rng, np.array([[0.0, 20.0], [0.0, 20.0]])) for _ in range(6)]

    def run(seed):
        env = KinematicExploreEnv(default_field(), budget=80.0, seed=seed)
        out = [env.reset().observation]
        out += [env.step(a).observation for a in actions]
        return out

    a, b, c = run(9), run(9), run(10)
    for oa, ob in zip(a, b):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key], err_msg=key)
    assert not np.array_equal(a[0]["initial_positions"], c[0]["initial_positions"])
    assert not np.array_equal(a[1]["measurement"], c[1]["measurement"])


@pytest.mark.parametrize(
    "action",
    [
        np.zeros((SEGMENT_SAMPLES - 1, 2)) + 5.0,
        np.zeros((SEGMENT_SAMPLES, 3)) + 5.0,
        np.full((SEGMENT_SAMPLES, 2), np.nan),
        np.full((SEGMENT_SAMPLES, 2), 25.0),
        np.full((SEGMENT_SAMPLES, 2), -0.5),
        "not an action",
    ],
    ids=["short", "three_columns", "nan", "beyond_max", "below_min", "string"],
)
def test_invalid_actions_raise_value_error_naming_segment_waypoints(action):
    env = KinematicExploreEnv(default_field(), budget=20.0, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="segment_waypoints"):
        env.step(action)
    # a rejected action leaves the rover where it was
    assert env.traveled_distance == 0.0


def test_invalid_construction_raises_value_error():
    with pytest.raises(ValueError, match="budget"):
        KinematicExploreEnv(default_field(), budget=0.0)
    with pytest.raises(ValueError, match="outside the domain"):
        KinematicExploreEnv(default_field(), start=[21.0, 3.0])
