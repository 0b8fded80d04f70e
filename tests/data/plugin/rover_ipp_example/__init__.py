"""A third-party plug-in for rover-ipp, as a user would write one: an objective, a planner, a
world (for one rover or a team: one class keeping the world contract) and a field, found by rover-ipp through entry points (``entry_points.txt`` beside this
package). Nothing here is imported by rover-ipp itself."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from planners import Param, PlanResult
from rover_env import Arrival, WorldSpec
from rover_env.motion import sobol_points, walk_polyline


@dataclass(frozen=True)
class Greedy:
    """Greedy: the posterior mean plus a small weight of the std."""

    label = "Greedy"
    weight: Annotated[float, Param("weight of the posterior std", ge=0)] = 0.5

    def __call__(self, mean, variance, state):
        return mean + self.weight * np.sqrt(variance)

    def symbolic_parameters(self, state):
        return [self.weight]

    def symbolic_score(self, mean, variance, p):
        import casadi as ca

        return mean + p[0] * ca.sqrt(variance)


class StraightLine:
    """Drives toward the best of ``candidates`` random points within reach, scored by J."""

    label = "Straight"

    def __init__(self, candidates: Annotated[int, Param("random candidates a cycle", ge=1)] = 16):
        self.candidates = candidates

    def plan(self, scorer, rng):
        t0 = time.perf_counter()
        problem = scorer.problem
        reach = min(problem.max_segment_length, problem.remaining)
        angles = rng.uniform(0, 2 * np.pi, self.candidates)
        ends = problem.start + reach * 0.9 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        ends = np.clip(ends, problem.domain[:, 0], problem.domain[:, 1])
        plans = np.repeat(ends[:, None, :], problem.horizon, axis=1)
        scores = scorer.score(plans)
        best = int(np.argmax(np.where(scores.feasible, scores.values, -np.inf)))
        t = np.linspace(0, 1, problem.segment_samples)[:, None]
        segment = problem.start + t * (ends[best] - problem.start)
        return PlanResult(plans[best], segment, float(scores.values[best]), bool(scores.feasible[best]),
                          self.candidates, time.perf_counter() - t0, "straight")


class WindyWorld:
    """Rovers blown about: each moves exactly along its waypoints at 0.5 m/s, but reads with
    ``noise_scale`` times the sensor noise. A whole world in one class, kept to rover-ipp's
    world contract (``rover_env.MissionWorld``), for one rover or a team:
    ``rover_env.check_world(WINDY, field)`` checks it (this package's test does)."""

    segment_samples = 32
    speed = 0.5  # m/s

    def __init__(self, field, starts, budget, num_initial, sensor_noise_std, min_step_length, seed):
        self.field, self.starts, self.share = field, np.asarray(starts, dtype=float), budget
        self.domain = np.asarray(field.domain, dtype=float)
        self.rovers = len(self.starts)
        self.num_initial, self.noise, self.min_step_length = num_initial, sensor_noise_std, min_step_length
        self.rng = np.random.default_rng(seed)

    def reset(self):
        self.positions, self.distances = self.starts.copy(), np.zeros(self.rovers)
        self.clock, self.driving = 0.0, {}  # driving: rover -> (its Arrival, its segment)
        points = sobol_points(self.domain, self.num_initial, self.rng)
        return points, self.read(points)

    def read(self, points):
        return self.field(points) + self.rng.normal(0.0, self.noise, size=len(points))

    def budget_left(self, rover):
        return self.share.left(self.distances, rover)

    def committed(self, rover):
        return self.driving[rover][1] if rover in self.driving else None

    def commit(self, rover, waypoints):
        waypoints = np.clip(np.asarray(waypoints, dtype=float), self.domain[:, 0], self.domain[:, 1])
        left = self.budget_left(rover)
        end, moved, _, path = walk_polyline(self.positions[rover], waypoints, left)
        self.distances[rover] += moved
        arrival = Arrival(rover, end, float(self.read(end[None])[0]), path, moved,
                          "budget" if moved >= left else "reached", self.clock + moved / self.speed, False)
        self.driving[rover] = (arrival, path)

    def advance(self):
        rover = min(self.driving, key=lambda k: (self.driving[k][0].time, k))
        arrival, _ = self.driving.pop(rover)
        self.clock, self.positions[rover] = arrival.time, arrival.position
        return dataclasses.replace(arrival, position=arrival.position.copy(),
                                   retired=self.budget_left(rover) < self.min_step_length)

    def mission_time(self):
        return self.clock

    def physics_summary(self):
        return None

    def close(self):
        pass


def windy_world(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain,
                noise_scale: Annotated[float, Param("sensor noise factor", gt=0)] = 2.0):
    """The windy world with ``noise_scale`` times the sensor noise."""
    return WindyWorld(field, starts, budget, num_initial, sensor_noise_std * noise_scale, min_step_length, seed)


WINDY = WorldSpec(factory=windy_world, label="windy", max_rovers=4)


class Ridge:
    """A ridge along the diagonal of a square domain of ``side`` metres."""

    def __init__(self, side: Annotated[float, Param("domain side, m", gt=1)] = 20.0):
        self.domain = np.array([[0.0, side], [0.0, side]])
        self.side = side

    def __call__(self, points):
        points = np.asarray(points, dtype=float)
        return np.exp(-0.5 * ((points[..., 0] - points[..., 1]) / (0.1 * self.side)) ** 2)
