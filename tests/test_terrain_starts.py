"""A start the rover cannot stand on is refused before anything runs: a user terrain with a
cliff under the start used to be accepted, and the rover began its mission 1.9 m away."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import rover_env
from rover_env import terrain as T


def cliff_heights(edge_x: float = 10.2) -> np.ndarray:
    """Flat at 0, then a vertical 2 m wall at ``x = edge_x``: a cliff across the field."""
    xs, _ = T.grid_axes()
    heights = np.zeros((T.GRID, T.GRID))
    heights[:, xs > edge_x] = T.ELEVATION_RANGE
    return heights


def test_cell_slopes_are_the_closed_form_slope_of_a_plane():
    """A plane rising 0.3 m a metre along x and 0.4 along y slopes atan(0.5) in every cell."""
    xs, ys = T.grid_axes()
    gx, gy = np.meshgrid(xs, ys)
    plane = 0.3 * (gx - xs[0]) + 0.4 * (gy - ys[0])
    np.testing.assert_allclose(T.cell_slopes_deg(plane), math.degrees(math.atan(0.5)), rtol=1e-12)
    assert T.max_slope_deg(plane) == pytest.approx(math.degrees(math.atan(0.5)), rel=1e-12)


def test_a_cliff_under_the_start_is_a_problem_and_a_start_clear_of_it_is_not():
    heights = cliff_heights()
    problem = T.start_slope_problem(heights, (10.0, 10.0))
    assert problem is not None and "slopes 8" in problem and f"at most {T.STANDING_SLOPE_DEG:g}" in problem
    assert T.start_slope_problem(heights, (10.2 - T.FOOTPRINT_RADIUS_M - 0.5, 10.0)) is None
    assert T.start_slope_problem(T.ramp_heights(T.MAX_SLOPE_DEG, start_x=5.0), (10.0, 10.0)) is None


@pytest.mark.parametrize("start", [None, "--start 10,10"])
def test_the_cli_refuses_a_terrain_with_a_cliff_under_the_start_in_one_line(tmp_path, start):
    """The default start (the domain's centre, 10, 10) and a given one alike."""
    terrain = tmp_path / "cliff.npy"
    np.save(terrain, cliff_heights())
    out = tmp_path / "out"
    args = ["run", "--world", "mujoco", "--terrain", str(terrain), "--budget", "3", "--out", str(out)]
    args += start.split() if start else []
    done = subprocess.run([sys.executable, "-m", "evaluation.cli", *args], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "under the start [10.0, 10.0] m slopes" in lines[0], done.stderr
    assert not out.exists() or not any(out.iterdir())


def test_the_standing_slope_is_one_the_husky_settles_on_and_a_steeper_one_it_slides_down():
    """The limit is physics: put on a ramp of STANDING_SLOPE_DEG, across the slope (its worse
    side), the settled rover stays within 0.2 m of where it was put; at 25 degrees it slides
    more than 0.5 m."""
    drifts = {}
    for slope in (T.STANDING_SLOPE_DEG, 25.0):
        start = (9.0 + 1.0 / math.tan(math.radians(slope)), 10.0)  # mid-ramp: 1 m up a 2 m rise
        env = rover_env.load("drive", task_kwargs={"time_limit": 60.0, "random": 0, "start": start, "yaw": math.pi / 2,
                                                   "terrain": T.ramp_heights(slope, start_x=9.0)})
        env.reset()
        for _ in range(50):  # 2 s at rest, wheels held
            env.step([0.0, 0.0])
        drifts[slope] = float(np.linalg.norm(env.physics.position() - start))
    assert drifts[T.STANDING_SLOPE_DEG] < 0.2, drifts
    assert drifts[25.0] > 0.5, drifts
