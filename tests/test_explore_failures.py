"""The explore task when a step goes wrong: a flipped rover ends the episode, a blocked one is
reported stuck; neither crashes, and the reason is in the observation."""

import math

import numpy as np

import rover_env
from rover_env.explore_interface import STEP_STATUS
from rover_env.terrain import GRID, grid_axes


def test_a_flipped_rover_ends_the_episode_without_a_reading():
    env = rover_env.load("explore", task_kwargs={"random": 0, "budget": 50.0, "terrain": "flat"})
    first = env.reset()
    physics = env.physics
    with physics.reset_context():  # upside down: 180 degrees about x, resting on its top
        physics.data.qpos[0:3] = [10.0, 10.0, 0.2]
        physics.data.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]
    assert physics.upright() < 0
    start = physics.position()
    step = env.step(np.linspace(start, start + [3.0, 0.0], 32))
    assert step.last() and step.discount == 0.0
    assert step.observation["step_status"][0] == STEP_STATUS["flipped"]
    assert step.observation["measurement_valid"][0] == 0.0
    assert step.reward == 0.0
    assert env.step(first.observation["position"][None].repeat(32, axis=0)).first()  # resets


def test_a_rover_driving_into_a_cliff_is_reported_stuck_and_still_reads_where_it_stopped():
    xs, _ = grid_axes()
    cliff = np.where(xs >= 11.5, 2.0, 0.0)[None].repeat(GRID, axis=0)  # a 2 m wall at x = 11.5
    env = rover_env.load("explore", task_kwargs={"random": 0, "budget": 50.0, "terrain": cliff,
                                                  "sensor_noise_std": 1e-9})
    first = env.reset()
    start = first.observation["position"]
    step = env.step(np.linspace(start, start + [4.0, 0.0], 32))
    obs = step.observation
    assert obs["step_status"][0] == STEP_STATUS["stuck"]
    assert not step.last()
    assert obs["position"][0] < 11.5 - 0.49  # the chassis' front half is 0.49 m long
    assert obs["measurement_valid"][0] == 1.0
    field = env.task.field
    assert math.isclose(obs["measurement"][0], float(field(obs["measurement_position"])), abs_tol=1e-6)
