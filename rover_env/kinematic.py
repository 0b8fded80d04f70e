"""The kinematic world: the rover moves exactly along the commanded waypoints.

The rovers are :class:`rover_env.fleet.KinematicFleet` (the world the mission loop drives, one
rover or a team); :class:`KinematicExploreEnv` is one rover of it as a ``dm_env.Environment``
with the ``explore`` interface of :mod:`rover_env.explore_interface`, the one the MuJoCo
``explore`` task provides. The budget is hard: a segment longer than the remaining budget is
cut where the budget ends. The clock is a speed model of the MuJoCo Husky under the
heading-and-speed controller (:func:`rover_env.motion.drive_time`).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import dm_env
import numpy as np

from .explore_interface import (STEP_STATUS, explore_action_spec, explore_observation_spec,
                                validate_action)
from .fields import ScalarField
from .fleet import KinematicFleet
from .motion import SENSOR_NOISE_STD

class KinematicExploreEnv(dm_env.Environment):
    """IPP in a kinematic world: the dm_env view of a :class:`~rover_env.fleet.KinematicFleet`
    of one rover (the world the mission loop drives), for dm-control and Gymnasium users.

    Args:
        field: the hidden field (ground truth).
        budget: travel budget ``B``, metres (> 0).
        start: ``(2,)`` start position in the domain, metres; default the domain's centre.
        num_initial: ``N0`` scrambled-Sobol seed readings, free of travel.
        sensor_noise_std: ``sigma_n`` of the readings, field units.
        min_step_length: the episode ends once less budget than this remains, metres.
        seed: seeds the Sobol scramble and the sensor noise.
    """

    def __init__(self, field: ScalarField, budget: float = 200.0, start=None, num_initial: int = 3,
                 sensor_noise_std: float = SENSOR_NOISE_STD, min_step_length: float = 0.3,
                 seed: int = 0):
        if not (math.isfinite(budget) and budget > 0):
            raise ValueError(f"budget must be a finite number > 0 m, got {budget}")
        self.field = field
        self.domain = np.asarray(field.domain, dtype=float)
        self.budget = float(budget)
        self.start = self.domain.mean(axis=1) if start is None else np.asarray(start, dtype=float)
        if not field.contains(self.start):
            raise ValueError(f"start {self.start.tolist()} is outside the domain {self.domain.tolist()}")
        self.num_initial, self.min_step_length = num_initial, min_step_length
        self._rover = KinematicFleet(field, self.start[None], budget=self.budget, num_initial=num_initial,
                                     sensor_noise_std=sensor_noise_std, min_step_length=min_step_length, seed=seed)
        self._action_spec = explore_action_spec(self.domain)
        self._observation_spec = explore_observation_spec(num_initial)
        self._needs_reset = True

    # dm_env API ----------------------------------------------------------------------------
    def action_spec(self):
        return self._action_spec

    def observation_spec(self):
        return self._observation_spec

    def reset(self) -> dm_env.TimeStep:
        self._initial_positions, self._initial_values = self._rover.reset()
        self._needs_reset = False
        self._status, self._step_path = STEP_STATUS["reached"], self.start[None].copy()
        return dm_env.restart(self._observation(0.0, self.start, False, 0.0))

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        self._rover.commit(0, validate_action(self._action_spec, action))
        arrival = self._rover.advance()
        self._status, self._step_path = STEP_STATUS[arrival.status], arrival.path
        observation = self._observation(arrival.value, arrival.position, True, arrival.distance)
        if arrival.retired:
            self._needs_reset = True
            return dm_env.termination(arrival.value, observation)
        return dm_env.transition(arrival.value, observation)

    # helpers --------------------------------------------------------------------------------
    @property
    def traveled_distance(self) -> float:
        return float(self._rover.distances[0])

    @property
    def last_step_path(self) -> np.ndarray:
        """``(K, 2)`` the polyline the rover moved along in the last step, m (start, the
        waypoints it passed, where it stopped); at reset, the start only. The MuJoCo task has
        the same property."""
        return self._step_path.copy()

    def mission_time(self) -> float:
        """Seconds since the reset, each step timed by :func:`drive_time` (from rest, facing
        the direction of the last motion)."""
        return self._rover.mission_time()

    def physics_summary(self, traveled: float) -> None:
        return None

    def close(self) -> None:
        pass

    def _observation(self, value, where, valid, moved):
        rover, traveled = self._rover, float(self._rover.distances[0])
        return OrderedDict(
            position=rover.positions[0].copy(),
            heading=np.array([rover.headings[0]]),
            measurement=np.array([value]),
            measurement_position=np.array(where, dtype=float),
            measurement_valid=np.array([1.0 if valid else 0.0]),
            initial_positions=self._initial_positions.copy(),
            initial_values=self._initial_values.copy(),
            traveled_distance=np.array([traveled]),
            remaining_budget=np.array([self.budget - traveled]),
            step_distance=np.array([moved]),
            step_status=np.array([float(self._status)]),
        )
