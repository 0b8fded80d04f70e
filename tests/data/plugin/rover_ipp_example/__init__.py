"""A third-party plug-in for rover-ipp, as a user would write one: an objective, a planner, a
world (with a fleet, for teams) and a field, found by rover-ipp through entry points (``entry_points.txt`` beside this
package). Nothing here is imported by rover-ipp itself."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from planners import Param, PlanResult
from rover_env import KinematicExploreEnv
from rover_env.fleet import KinematicFleet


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


def windy_world(field, seed, *, budget, start, num_initial, sensor_noise_std, min_step_length,
                terrain="procedural", noise_scale: Annotated[float, Param("sensor noise factor", gt=0)] = 2.0):
    """The kinematic world with ``noise_scale`` times the sensor noise."""
    return KinematicExploreEnv(field, budget=budget, start=start, num_initial=num_initial,
                               sensor_noise_std=sensor_noise_std * noise_scale,
                               min_step_length=min_step_length, seed=seed)


def windy_fleet(field, seed, *, starts, budget, sharing, num_initial, sensor_noise_std, min_step_length,
                noise_scale: float = 2.0):
    """A team in the windy world: the kinematic fleet with ``noise_scale`` times the sensor noise."""
    return KinematicFleet(field, starts, budget=budget, sharing=sharing, num_initial=num_initial,
                          sensor_noise_std=sensor_noise_std * noise_scale, min_step_length=min_step_length, seed=seed)


windy_world.fleet = windy_fleet


class Ridge:
    """A ridge along the diagonal of a square domain of ``side`` metres."""

    def __init__(self, side: Annotated[float, Param("domain side, m", gt=1)] = 20.0):
        self.domain = np.array([[0.0, side], [0.0, side]])
        self.side = side

    def __call__(self, points):
        points = np.asarray(points, dtype=float)
        return np.exp(-0.5 * ((points[..., 0] - points[..., 1]) / (0.1 * self.side)) ** 2)
