"""The kinematic world and the MuJoCo explore task offer the same dm_env interface."""

import numpy as np

import rover_env
from rover_env import KinematicExploreEnv, default_field


def test_explore_specs_equal_the_kinematic_worlds():
    kinematic = KinematicExploreEnv(default_field(), budget=20.0, seed=0)
    mujoco = rover_env.load("explore", task_kwargs={"random": 0, "budget": 20.0, "terrain": "flat"})
    assert mujoco.action_spec() == kinematic.action_spec()
    assert mujoco.observation_spec() == kinematic.observation_spec()
    first_k, first_m = kinematic.reset(), mujoco.reset()
    assert list(first_k.observation) == list(first_m.observation)
    # One straight 3 m segment: both end near its end, having read there.
    for env, first in ((kinematic, first_k), (mujoco, first_m)):
        start = first.observation["position"]
        target = start + np.array([3.0, 0.0])
        step = env.step(np.linspace(start, target, 32))
        assert step.observation["measurement_valid"][0] == 1.0
        np.testing.assert_allclose(step.observation["position"], target, atol=0.1)
        assert abs(step.observation["traveled_distance"][0] - 3.0) < 0.15
