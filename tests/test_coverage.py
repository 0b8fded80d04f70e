"""The lawnmower Coverage baseline."""

import numpy as np
import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from planners.coverage import lawnmower_waypoints

DOMAIN = np.array([[0.0, 20.0], [0.0, 20.0]])


def test_lawnmower_rows_have_the_paper_margin_and_spacing():
    points = lawnmower_waypoints(DOMAIN, margin=2.0, spacing=1.5)
    rows = points[::2, 1]
    np.testing.assert_allclose(rows, 2.0 + 1.5 * np.arange(11))  # 2, 3.5, ..., 17 (<= 18)
    np.testing.assert_array_equal(points[:, 1].reshape(-1, 2)[:, 0], points[:, 1].reshape(-1, 2)[:, 1])
    np.testing.assert_allclose(np.sort(np.unique(points[:, 0])), [2.0, 18.0])
    # boustrophedon: each row starts where the previous one ended
    np.testing.assert_array_equal(points[1::2, 0][:-1], points[2::2, 0])


def test_coverage_episode_drives_the_route_in_steps_of_l_max_and_samples_at_each_stop():
    result = run_episode(EpisodeConfig(objective="coverage", seed=0, budget=60.0))
    stops = np.array(result["executed_path"])
    steps = [p["first_segment"] for p in result["plans"]]
    traveled = [s["path_length"] for s in result["samples"] if not s["initial"]]
    np.testing.assert_allclose(np.diff([0.0, *traveled]), 5.0, atol=1e-9)  # min(L_max, B - l)
    assert abs(result["path_length"] - 60.0) < 1e-9 and len(result["samples"]) == 3 + 12
    # from the centre it heads for the nearest row corner, (2, 2) by symmetry of the tie-break
    route = np.vstack([np.array(s) for s in steps])
    corner_hit = np.min(np.linalg.norm(route - [2.0, 2.0], axis=1))
    assert corner_hit < 1e-9 or np.min(np.linalg.norm(route - [18.0, 2.0], axis=1)) < 1e-9
    # after the corner it runs along the first row, y = 2
    on_rows = stops[4:]
    assert np.all(np.isclose(on_rows[:, 1] % 1.5, 0.5) | np.isclose(on_rows[:, 0] % 16, 2.0))


def test_coverage_keeps_going_past_the_route_and_on_a_small_domain(tmp_path):
    import json

    long = run_episode(EpisodeConfig(objective="coverage", seed=0, budget=600.0))
    assert long["status"] == "completed" and abs(long["path_length"] - 600.0) < 1e-6
    small = tmp_path / "small.json"
    small.write_text(json.dumps({"domain": [[0, 3], [0, 3]], "bumps": [{"center": [1, 1], "sigma": 1, "height": 1}]}))
    tiny = run_episode(EpisodeConfig(objective="coverage", seed=0, budget=20.0, field=str(small)))
    assert tiny["status"] == "completed"
    assert all(0 <= s["x"] <= 3 and 0 <= s["y"] <= 3 for s in tiny["samples"])


# --------------------------------------------------------------------------------------------
# a tie between first corners is decided by a rule, not by the last bits of the start
PERTURBATIONS = [(dx, dy) for dx in (-1e-12, 1e-12) for dy in (-1e-12, 1e-12)]


def first_corner(start) -> np.ndarray:
    from planners.coverage import CoveragePlanner

    return CoveragePlanner()._build_route(DOMAIN, np.asarray(start, dtype=float))[1]


def test_corners_tied_within_a_centimetre_go_to_the_lower_left_first():
    for dx, dy in [(0.0, 0.0), *PERTURBATIONS, (0.003, 0.003), (-0.003, 0.004)]:
        np.testing.assert_array_equal(first_corner([10.0 + dx, 10.0 + dy]), [2.0, 2.0])
    # 2 cm nearer the upper right (beyond the tie): the nearest corner, as before the rule
    np.testing.assert_array_equal(first_corner([10.01, 10.01]), [18.0, 18.0])
    # tied between the upper corners only, nearer than the lower ones: the upper left, by the order
    np.testing.assert_array_equal(first_corner([10.0, 12.0]), [2.0, 18.0])
    # the upper-left rows are the lower-left rows mirrored in y, boustrophedon kept
    from planners.coverage import CoveragePlanner

    planner = CoveragePlanner()
    rows = planner._build_route(DOMAIN, np.array([10.0, 12.0]))[1:]
    expected = lawnmower_waypoints(DOMAIN) * [1, -1] + [0, 20]
    np.testing.assert_allclose(rows, expected)


def test_a_start_perturbed_by_1e_12_m_takes_the_same_route_in_the_kinematic_world():
    routes = []
    for dx, dy in PERTURBATIONS:
        result = run_episode(EpisodeConfig(objective="coverage", seed=3, budget=12.0, start=(10.0 + dx, 10.0 + dy)))
        routes.append(np.array([[s["x"], s["y"]] for s in result["samples"] if not s["initial"]]))
    for route in routes:
        np.testing.assert_allclose(route, routes[0], atol=1e-9)
    assert np.all(routes[0][0] < 10.0)  # towards the lower left: the tie's first corner


@pytest.mark.slow
def test_a_start_perturbed_by_1e_12_m_takes_the_same_route_in_mujoco():
    first_stops = []
    for dx, dy in PERTURBATIONS:
        result = run_episode(EpisodeConfig(objective="coverage", world="mujoco", terrain="flat", seed=3, budget=6.0,
                                           start=(10.0 + dx, 10.0 + dy)))
        first_stops.append(next(np.array([s["x"], s["y"]]) for s in result["samples"] if not s["initial"]))
    for stop in first_stops:  # each settles a few ulps off the centre, and still heads lower left
        assert np.linalg.norm(stop - [6.5, 6.5]) < 0.3, stop
