"""The paper's proportional heading-and-speed controller for a skid-steer rover.

It tracks a commanded segment given as waypoints (a sampled plan curve):

* look-ahead: the target is the point ``LOOKAHEAD`` metres further along the polyline than the
  rover's projection onto it (the projection only moves forward);
* heading: yaw rate ``omega = HEADING_GAIN * e`` with ``e`` the wrapped angle to the target
  (within ``BEHIND_TIE_RAD`` of straight behind, ``e = +pi``: a tie turns left);
* speed: ``v = min(V_MAX, GOAL_GAIN * d_goal) * max(cos e, 0)``: it slows near the goal and
  turns in place when facing away; and ``v <= omega * d_target / (2 |sin e|)``, the speed at
  which the proportional turn rate follows the pure-pursuit arc through the target (curvature
  ``2 sin e / d``). That law trades speed for tracking: with ``d`` at most the 0.6 m
  look-ahead it allows ``HEADING_GAIN * d / 2 = 0.45`` m/s on a straight line, rising to
  0.71 m/s at 90 degrees, so the rover never drives at ``V_MAX`` here. Without it a rover
  facing away from a near goal drives wide arcs, or circles the goal when it lies inside its
  turning circle. A pure-pursuit turn rate at full speed instead is quicker but tracks no
  better (docs/mujoco.md, "Controller");
* wheels: ``v -+ omega * EFFECTIVE_TRACK / 2`` (the track measured by ``rover-ipp
  calibrate-rover``, :mod:`rover_env.skid_steer`), scaled together so neither exceeds ``V_MAX``
  (1.0 m/s, the Husky's top speed) nor ``sqrt(2 A_BRAKE (budget_left - BUDGET_MARGIN))``, so
  the rover can always stop within the travel budget it has left.

It reports the goal reached once within ``GOAL_TOLERANCE`` = 0.10 m of the last waypoint; the
task then brakes to a stop (speed below 0.02 m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .husky import shipped_calibration

V_MAX = 1.0  # m/s
LOOKAHEAD = 0.6  # m
HEADING_GAIN = 1.5  # 1/s
GOAL_GAIN = 1.2  # 1/s
GOAL_TOLERANCE = 0.10  # m
A_BRAKE = 0.8  # m/s^2, well inside what the wheels achieve on Mars gravity
BUDGET_MARGIN = 0.03  # m
# Skid steering scrubs: the rims turn the rover as if its 0.5708 m track were chi ~ 1.96 times
# wider. The controller steers with the effective track measured by `rover-ipp calibrate-rover`
# (least squares over the flat turns), kept in the calibration file the package ships.
EFFECTIVE_TRACK = shipped_calibration()["effective_track"]  # m
# A target straight behind gives a heading error of +-pi whose sign is the last bit of the pose
# (or of the target); within this of straight behind the rover turns left (counter-clockwise,
# error +pi), so no rounding picks the direction of a turn in place.
BEHIND_TIE_RAD = 1e-6  # rad


@dataclass(frozen=True)
class WheelCommand:
    """Left and right rim speeds in m/s, and whether the goal is reached."""

    left: float
    right: float
    reached: bool


class HeadingSpeedController:
    """Tracks one segment; call :meth:`reset` with its waypoints, then :meth:`command`."""

    def reset(self, start: np.ndarray, waypoints: np.ndarray) -> None:
        points = np.vstack([np.asarray(start, dtype=float)[None], np.asarray(waypoints, dtype=float)])
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
        self.points = points[keep]
        self.cumulative = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))])
        self.length = float(self.cumulative[-1])
        self.progress = 0.0

    def _project(self, position: np.ndarray) -> float:
        """Arc length of the nearest polyline point at or after the current progress."""
        if len(self.points) < 2:
            return 0.0
        a, b = self.points[:-1], self.points[1:]
        edge = b - a
        t = np.clip(np.einsum("kd,kd->k", position - a, edge) / np.maximum(np.einsum("kd,kd->k", edge, edge), 1e-18), 0, 1)
        foot = a + t[:, None] * edge
        s = self.cumulative[:-1] + t * (self.cumulative[1:] - self.cumulative[:-1])
        distance = np.linalg.norm(position - foot, axis=1)
        distance[s < self.progress - 1e-9] = np.inf  # never backwards
        if not np.isfinite(distance).any():
            return self.progress
        # Legs that retrace each other (coverage's rows, along x) tie exactly; argmin keeps the earlier leg.
        return float(s[np.argmin(distance)])

    def point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        return np.array([np.interp(s, self.cumulative, self.points[:, d]) for d in range(2)])

    def command(self, position: np.ndarray, yaw: float, budget_left: float) -> WheelCommand:
        """Wheel speeds for the rover at ``position (2,)`` m, ``yaw`` rad."""
        goal = self.points[-1]
        to_goal = float(np.linalg.norm(goal - position))
        self.progress = max(self.progress, self._project(position))
        if to_goal < GOAL_TOLERANCE or self.length == 0.0:
            return WheelCommand(0.0, 0.0, True)
        target = self.point_at(self.progress + LOOKAHEAD)
        if np.linalg.norm(target - position) < 1e-6:
            target = goal
        bearing = math.atan2(target[1] - position[1], target[0] - position[0])
        error = math.atan2(math.sin(bearing - yaw), math.cos(bearing - yaw))
        if abs(error) > math.pi - BEHIND_TIE_RAD:  # straight behind: a tie, and a tie turns left
            error = math.pi
        remaining_path = max(self.length - self.progress, to_goal)
        budget_speed = math.sqrt(2.0 * A_BRAKE * max(budget_left - BUDGET_MARGIN, 0.0))
        speed = min(V_MAX, GOAL_GAIN * remaining_path) * max(math.cos(error), 0.0)
        omega = HEADING_GAIN * error
        if abs(math.sin(error)) > 1e-9:  # no faster than the arc that passes through the target
            speed = min(speed, abs(omega) * float(np.linalg.norm(target - position)) / (2.0 * abs(math.sin(error))))
        left = speed - omega * EFFECTIVE_TRACK / 2.0
        right = speed + omega * EFFECTIVE_TRACK / 2.0
        # Neither rim faster than V_MAX, nor than the speed that can still stop within the
        # budget (a turning rover's chassis moves too).
        cap = min(V_MAX, budget_speed)
        if cap <= 0.0:
            return WheelCommand(0.0, 0.0, False)
        scale = max(abs(left), abs(right), cap) / cap
        return WheelCommand(left / scale, right / scale, False)
