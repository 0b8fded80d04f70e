"""The kinematic world and the MuJoCo explore task offer the same dm_env interface: the one the
explore interface documents, written out here, and observations that are what their specs say."""

import numpy as np

import rover_env
from rover_env import KinematicExploreEnv, default_field

NUM_INITIAL = 3  # the worlds' default seed readings
# The explore interface as rover_env.explore_interface documents it: every observation a float64
# array of this shape, in this order; the action 32 waypoints (x, y) in the field's domain.
OBSERVATIONS = {"position": (2,), "heading": (1,), "measurement": (1,), "measurement_position": (2,),
                "measurement_valid": (1,), "initial_positions": (NUM_INITIAL, 2), "initial_values": (NUM_INITIAL,),
                "traveled_distance": (1,), "remaining_budget": (1,), "step_distance": (1,), "step_status": (1,)}


def test_explore_specs_equal_the_kinematic_worlds():
    kinematic = KinematicExploreEnv(default_field(), budget=20.0, seed=0)
    mujoco = rover_env.load("explore", task_kwargs={"random": 0, "budget": 20.0, "terrain": "flat"})
    domain = np.asarray(default_field().domain, dtype=float)
    for env in (kinematic, mujoco):
        action = env.action_spec()
        assert action.shape == (32, 2) and action.dtype == np.float64
        np.testing.assert_array_equal(np.broadcast_to(action.minimum, (32, 2)), np.broadcast_to(domain[:, 0], (32, 2)))
        np.testing.assert_array_equal(np.broadcast_to(action.maximum, (32, 2)), np.broadcast_to(domain[:, 1], (32, 2)))
        spec = env.observation_spec()
        assert {name: (s.shape, s.dtype) for name, s in spec.items()} == {
            name: (shape, np.float64) for name, shape in OBSERVATIONS.items()}
        assert list(spec) == list(OBSERVATIONS)
    first_k, first_m = kinematic.reset(), mujoco.reset()
    for first in (first_k, first_m):  # what each world returns is what the spec says
        assert list(first.observation) == list(OBSERVATIONS)
        for name, value in first.observation.items():
            assert np.asarray(value).shape == OBSERVATIONS[name] and np.asarray(value).dtype == np.float64, name
    # One straight 3 m segment: both end near its end, having read there.
    for env, first in ((kinematic, first_k), (mujoco, first_m)):
        start = first.observation["position"]
        target = start + np.array([3.0, 0.0])
        step = env.step(np.linspace(start, target, 32))
        assert step.observation["measurement_valid"][0] == 1.0
        np.testing.assert_allclose(step.observation["position"], target, atol=0.1)
        assert abs(step.observation["traveled_distance"][0] - 3.0) < 0.15
