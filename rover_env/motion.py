"""How a rover moves and what it draws, as every world shares it: the speed model of the MuJoCo
Husky under the heading-and-speed controller (:func:`drive_time`), the walk along a polyline the
kinematic world's rovers make (:func:`walk_polyline`), the Sobol seed readings' places
(:func:`sobol_points`) and the sensor's default noise."""

from __future__ import annotations

import math

import numpy as np

from .husky import shipped_calibration

SENSOR_NOISE_STD = 0.3
# The speed model, from the MuJoCo rover's measured behaviour (docs/mujoco.md, "The closed loop in MuJoCo"):
STRAIGHT_SPEED = 0.45  # m/s: the controller's speed law on a straight line (look-ahead 0.6 m)
# rad/s: turning in place with full opposite rim speeds, as rover-ipp calibrate-rover measured
# the calibrated rover (1.80 rad/s; 0.47 before its calibration, issue 21)
TURN_RATE = shipped_calibration()["flat"]["in_place"]["yaw_rate"]
BRAKE = 0.8  # m/s^2: the controller's acceleration and braking limit
# Edges under 1 nm are skipped, as the controller's reset drops them (HeadingSpeedController.reset
# keeps only edges longer than 1e-9 m): coverage's route pieces can start with an edge ~1e-15 m
# long whose direction is rounding noise, and it must not set the turn in place (up to 6.7 s).
ZERO_EDGE_M = 1e-9  # m


def drive_time(path: np.ndarray, heading: float) -> float:
    """Seconds the MuJoCo rover takes to drive ``path (M, 2)`` m from rest, facing ``heading``
    rad: it turns in place toward the path's first direction at :data:`TURN_RATE`, then drives
    its length at :data:`STRAIGHT_SPEED`, speeding up and braking at :data:`BRAKE` (a
    trapezoid, or a triangle on a short segment). Turns along the path cost no extra time.
    Edges of at most :data:`ZERO_EDGE_M` are skipped."""
    edges = np.diff(np.asarray(path, dtype=float), axis=0)
    lengths = np.linalg.norm(edges, axis=1)
    kept = lengths > ZERO_EDGE_M
    length = float(np.where(kept, lengths, 0.0).sum())  # zeroed in place: the sum's order is kept
    if not kept.any():
        return 0.0
    first = edges[int(np.argmax(kept))]
    turn = abs(math.remainder(math.atan2(first[1], first[0]) - heading, math.tau))
    ramp = STRAIGHT_SPEED**2 / BRAKE  # the distance spent speeding up and braking
    drive = (length / STRAIGHT_SPEED + STRAIGHT_SPEED / BRAKE if length >= ramp
             else 2.0 * math.sqrt(length / BRAKE))
    return turn / TURN_RATE + drive


def sobol_points(domain: np.ndarray, num: int, rng: np.random.Generator) -> np.ndarray:
    """``(num, 2)`` scrambled-Sobol points in ``domain``, metres (the first of a 2^m draw)."""
    from scipy.stats import qmc  # SciPy's stats load slowly: only when seed readings are drawn

    sampler = qmc.Sobol(d=2, scramble=True, rng=rng)
    unit = sampler.random_base2(max(math.ceil(math.log2(max(num, 1))), 0))[:num]
    return qmc.scale(unit, domain[:, 0], domain[:, 1])


def walk_polyline(start: np.ndarray, waypoints: np.ndarray, max_distance: float):
    """Move from ``start`` through ``waypoints: (K, 2)``, stopping after ``max_distance`` m.

    Returns ``(end (2,), distance moved, heading of the last motion or None, path (M, 2))``,
    ``path`` the polyline walked: the start, the waypoints passed, the end. Edges of at most
    :data:`ZERO_EDGE_M` are skipped (no motion, no heading).
    """
    points = np.vstack([start, waypoints])
    edges = np.diff(points, axis=0)
    lengths = np.linalg.norm(edges, axis=1)
    position, moved, heading = points[0].copy(), 0.0, None
    path = [position]
    for edge, length, target in zip(edges, lengths, points[1:]):
        if length <= ZERO_EDGE_M:
            continue
        heading = math.atan2(edge[1], edge[0])
        if moved + length >= max_distance:
            position = position + edge * ((max_distance - moved) / length)
            return position, max_distance, heading, np.array([*path, position])
        position, moved = target.copy(), moved + length
        path.append(position)
    return position, moved, heading, np.array(path)


def read(field, points: np.ndarray, rng, sigma: float) -> np.ndarray:
    """``(P,)`` readings of ``field`` at ``points (P, 2)`` m: the field's values plus Gaussian noise
    of standard deviation ``sigma`` (field units) drawn from ``rng`` (a numpy Generator, or the
    RandomState a dm-control task draws from). The one reading every world takes."""
    return field(points) + rng.normal(0.0, sigma, size=len(points))
