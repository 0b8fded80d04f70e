"""A team of rovers in one world, driving at the same time: the fleet interface and the
kinematic fleet.

The rovers share one field and one sensor model. A fleet is driven by events: ``commit(k,
waypoints)`` sends rover ``k`` along a segment from the current mission time; ``advance()``
runs the world until the next rover stops and returns its :class:`Arrival` (where it stopped,
its reading there, what it drove, when). The other rovers keep driving meanwhile.

The budget is hard for the team: in ``team`` sharing the sum of all rovers' distances never
exceeds ``B`` (a committed segment is cut where the team's budget ends, counting every
teammate's committed distance as spent); in ``per-rover`` sharing each rover's distance never
exceeds ``B / K``. A rover retires when it stops with less than ``min_step_length`` of its
budget left.

The kinematic fleet moves each rover exactly along its waypoints and times the drive with a
speed model of the MuJoCo Husky under the heading-and-speed controller
(:func:`drive_time`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .kinematic import SENSOR_NOISE_STD, sobol_points, walk_polyline

MAX_ROVERS = 8
SEPARATION = 1.5  # m: a planned segment's distance from every teammate's committed segment, at least
BUDGET_SHARING = ("team", "per-rover")
# The speed model, from the MuJoCo rover's measured behaviour (README, "The closed loop in MuJoCo"):
STRAIGHT_SPEED = 0.45  # m/s: the controller's speed law on a straight line (look-ahead 0.6 m)
TURN_RATE = 0.47  # rad/s: turning in place with full opposite rim speeds
BRAKE = 0.8  # m/s^2: the controller's acceleration and braking limit


def drive_time(path: np.ndarray, heading: float) -> float:
    """Seconds the MuJoCo rover takes to drive ``path (M, 2)`` m from rest, facing ``heading``
    rad: it turns in place toward the path's first direction at :data:`TURN_RATE`, then drives
    its length at :data:`STRAIGHT_SPEED`, speeding up and braking at :data:`BRAKE` (a
    trapezoid, or a triangle on a short segment). Turns along the path cost no extra time."""
    edges = np.diff(np.asarray(path, dtype=float), axis=0)
    lengths = np.linalg.norm(edges, axis=1)
    length = float(lengths.sum())
    if length <= 0.0:
        return 0.0
    first = edges[int(np.argmax(lengths > 0))]
    turn = abs(math.remainder(math.atan2(first[1], first[0]) - heading, math.tau))
    ramp = STRAIGHT_SPEED**2 / BRAKE  # the distance spent speeding up and braking
    drive = (length / STRAIGHT_SPEED + STRAIGHT_SPEED / BRAKE if length >= ramp
             else 2.0 * math.sqrt(length / BRAKE))
    return turn / TURN_RATE + drive


def default_starts(domain: np.ndarray, rovers: int, radius: float = 3.0) -> np.ndarray:
    """``(K, 2)`` start positions, m: the domain's centre for one rover; else ``K`` points evenly
    on a circle of ``radius`` about it, the first toward +x (8 rovers are 2.3 m apart)."""
    centre = np.asarray(domain, dtype=float).mean(axis=1)
    if rovers == 1:
        return centre[None]
    angles = np.arange(rovers) * math.tau / rovers
    return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


@dataclass(frozen=True)
class Arrival:
    """Rover ``rover`` stopped at ``position (2,)`` m at mission time ``time`` s and read
    ``value`` there; it drove ``path (M, 2)``, ``distance`` m, and the step ended ``status``
    (a :data:`rover_env.explore_interface.STEP_STATUS` name). ``retired``: it has less than
    ``min_step_length`` of budget left and plans no more."""

    rover: int
    position: np.ndarray
    value: float
    path: np.ndarray
    distance: float
    status: str
    time: float
    retired: bool


@runtime_checkable
class FleetWorld(Protocol):
    """What the team's loop needs of a world (see the module docstring):

    * ``reset() -> (initial_positions (N0, 2), initial_values (N0,))``: the rovers at their
      starts, the seed readings taken (free of travel);
    * ``positions`` (``(K, 2)`` m), ``headings`` (``(K,)`` rad), ``distances`` (``(K,)`` m driven
      or committed), ``budget_left(k)`` (m rover ``k`` may still drive);
    * ``commit(k, waypoints (W, 2))``: rover ``k`` drives this segment from now (it must be
      stopped); ``committed(k)``: the segment it is driving, or None;
    * ``advance() -> Arrival``: the next rover to stop; ``mission_time()`` s; ``close()``.
    """

    positions: np.ndarray
    headings: np.ndarray
    distances: np.ndarray

    def reset(self) -> tuple[np.ndarray, np.ndarray]: ...

    def budget_left(self, rover: int) -> float: ...

    def committed(self, rover: int) -> np.ndarray | None: ...

    def commit(self, rover: int, waypoints: np.ndarray) -> None: ...

    def advance(self) -> Arrival: ...

    def mission_time(self) -> float: ...

    def close(self) -> None: ...


class KinematicFleet:
    """``K`` rovers in the kinematic world, timed by :func:`drive_time`.

    Args:
        field: the hidden field; ``starts (K, 2)`` m inside its domain.
        budget: ``B``, m; ``sharing``: ``"team"`` (the rovers' distances sum to at most ``B``)
            or ``"per-rover"`` (each at most ``B / K``).
        num_initial, sensor_noise_std, min_step_length, seed: as
            :class:`~rover_env.kinematic.KinematicExploreEnv`'s.
    """

    def __init__(self, field, starts: np.ndarray, budget: float = 200.0, sharing: str = "team",
                 num_initial: int = 3, sensor_noise_std: float = SENSOR_NOISE_STD,
                 min_step_length: float = 0.3, seed: int = 0):
        self.field = field
        self.domain = np.asarray(field.domain, dtype=float)
        self.starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        if sharing not in BUDGET_SHARING:
            raise ValueError(f"budget sharing must be one of {', '.join(BUDGET_SHARING)}, got {sharing!r}")
        self.budget, self.sharing = float(budget), sharing
        self.num_initial, self.sensor_noise_std = num_initial, sensor_noise_std
        self.min_step_length = min_step_length
        self._rng = np.random.default_rng(seed)

    @property
    def rovers(self) -> int:
        return len(self.starts)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        k = self.rovers
        self.positions = self.starts.copy()
        self.headings = np.zeros(k)
        self.distances = np.zeros(k)
        self._clock = 0.0
        self._driving: dict[int, Arrival] = {}  # rover -> where and when its drive ends
        self._headings_after: dict[int, float] = {}  # rover -> its heading once there
        initial = sobol_points(self.domain, self.num_initial, self._rng)
        return initial, self._read(initial)

    def budget_left(self, rover: int) -> float:
        """Metres rover ``rover`` may still commit: the team's remainder or its share's."""
        if self.sharing == "team":
            return max(self.budget - float(self.distances.sum()), 0.0)
        return max(self.budget / self.rovers - float(self.distances[rover]), 0.0)

    def committed(self, rover: int) -> np.ndarray | None:
        """``(M, 2)`` the segment rover ``rover`` is driving, m, or None when it is stopped."""
        drive = self._driving.get(rover)
        return None if drive is None else drive.path

    def commit(self, rover: int, waypoints: np.ndarray) -> None:
        if rover in self._driving:
            raise ValueError(f"rover {rover} is still driving its last segment")
        waypoints = np.clip(np.asarray(waypoints, dtype=float), self.domain[:, 0], self.domain[:, 1])
        end, moved, heading, path = walk_polyline(self.positions[rover], waypoints, self.budget_left(rover))
        status = "budget" if moved >= self.budget_left(rover) and not np.allclose(end, waypoints[-1]) else "reached"
        arrive = self._clock + drive_time(path, self.headings[rover])
        self.distances[rover] += moved
        self._headings_after[rover] = self.headings[rover] if heading is None else heading
        value = float(self._read(end[None])[0])  # drawn now: the order of the draws is the commits'
        self._driving[rover] = Arrival(rover=rover, position=end, value=value, path=path, distance=moved,
                                       status=status, time=arrive, retired=False)

    def advance(self) -> Arrival:
        if not self._driving:
            raise ValueError("no rover is driving")
        rover = min(self._driving, key=lambda k: (self._driving[k].time, k))
        arrival = self._driving.pop(rover)
        self._clock = arrival.time
        self.positions[rover], self.headings[rover] = arrival.position, self._headings_after.pop(rover)
        return dataclasses.replace(arrival, position=arrival.position.copy(),
                                   retired=self.budget_left(rover) < self.min_step_length)

    def mission_time(self) -> float:
        return self._clock

    def close(self) -> None:
        pass

    def _read(self, points: np.ndarray) -> np.ndarray:
        return self.field(points) + self._rng.normal(0.0, self.sensor_noise_std, size=len(points))
