"""The MuJoCo rover measured as a skid-steer vehicle: its turn rate, its effective track and its
top speed, on flat ground.

A skid-steer rover with rim speeds ``v_l, v_r`` (m/s) turns at ``omega = (v_r - v_l) / (chi W)``
and drives at ``v = (v_l + v_r) / 2`` (the instantaneous-centre-of-rotation model of Mandow et
al. 2007, symmetric case): ``W`` is its track (0.5708 m) and ``chi >= 1`` the effective-track
multiplier, 1 for an ideal differential drive and larger the more its wheels scrub sideways.
:func:`measure_turn` drives the rover at fixed rim speeds until it turns steadily and fits
``omega`` and ``v`` to its pose trace (:func:`steady_motion`); :func:`skid_steer_figures` does
so in place, at :data:`TURN_RADII` and straight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TRACK = 0.5708  # m: the wheels' lateral spacing (husky.xml, husky_description)
TURN_RADII = (0.5, 1.0, 2.0)  # m: the ideal differential drive's radius for each measured turn


@dataclass(frozen=True)
class Turn:
    """A steady motion at rim speeds ``left`` and ``right`` (m/s): the chassis' yaw rate
    (rad/s, positive anticlockwise), its speed (m/s), its turn radius ``speed / |yaw_rate|``
    (m; inf straight) and the effective-track multiplier ``chi`` (None when the rims do not
    differ, as straight)."""

    left: float
    right: float
    yaw_rate: float
    speed: float

    @property
    def radius(self) -> float:
        return self.speed / abs(self.yaw_rate) if self.yaw_rate != 0 else math.inf

    @property
    def chi(self) -> float | None:
        return effective_track_multiplier(self.left, self.right, self.yaw_rate)


def effective_track_multiplier(left: float, right: float, yaw_rate: float, track: float = TRACK) -> float | None:
    """``chi = (v_r - v_l) / (omega W)`` of rim speeds ``left``, ``right`` (m/s) turning the
    chassis at ``yaw_rate`` rad/s; None when the rims are equal or it does not turn."""
    if left == right or yaw_rate == 0:
        return None
    return (right - left) / (yaw_rate * track)


def rim_speeds_for_radius(radius: float, top: float = 1.0, track: float = TRACK) -> tuple[float, float]:
    """``(left, right)`` m/s that turn an ideal differential drive (``chi = 1``) anticlockwise
    on a circle of ``radius`` m, the faster rim at ``top`` m/s."""
    inner, outer = radius - track / 2.0, radius + track / 2.0
    return top * inner / outer, top


def steady_motion(times: np.ndarray, positions: np.ndarray, yaws: np.ndarray) -> tuple[float, float]:
    """``(yaw rate rad/s, speed m/s)`` of a pose trace: ``times (T,)`` s, ``positions (T, 2)`` m,
    ``yaws (T,)`` rad (wrapped). The yaw rate is the least-squares slope of the unwrapped yaw; the
    speed, the path length over the elapsed time."""
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    rate = float(np.polyfit(times, np.unwrap(np.asarray(yaws, dtype=float)), 1)[0])
    length = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())
    return rate, length / float(times[-1] - times[0])


def measure_turn(left: float, right: float, spin_up: float = 2.0, seconds: float = 4.0, physics=None) -> Turn:
    """Drive the MuJoCo rover on flat ground (Mars gravity) at rim speeds ``left``, ``right``
    m/s: ``spin_up`` s to reach a steady turn, then ``seconds`` s measured (poses every
    control period) by :func:`steady_motion`. ``physics``: a :class:`rover_env.rover.Physics`
    to reuse (default: a new one, freed afterwards)."""
    from .rover import CONTROL_PERIOD, read_model
    from .terrain import GRID

    own = physics is None
    physics = read_model() if own else physics
    try:
        physics.set_terrain(np.zeros((GRID, GRID)))
        physics.place_rover(np.array([10.0, 10.0]), 0.0)
        physics.settle()
        physics.set_rim_speeds(left, right)
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        for _ in range(int(round(spin_up / CONTROL_PERIOD))):
            physics.step(substeps)
        times, positions, yaws = [], [], []
        for _ in range(int(round(seconds / CONTROL_PERIOD)) + 1):
            times.append(float(physics.data.time))
            positions.append(physics.position())
            yaws.append(physics.yaw())
            physics.step(substeps)
        rate, speed = steady_motion(np.array(times), np.array(positions), np.array(yaws))
        return Turn(left, right, rate, speed)
    finally:
        if own:
            physics.free()


def skid_steer_figures(radii=TURN_RADII) -> dict:
    """The rover's skid-steer figures on flat ground: ``in_place`` (rims at -1 and +1 m/s),
    each of ``radii`` (the faster rim at 1 m/s) and ``straight`` (both at 1 m/s), each with its
    rims, yaw rate, speed, radius and chi; and ``top_speed``, m/s."""
    from .rover import read_model

    physics = read_model()
    try:
        turns = {"in_place": measure_turn(-1.0, 1.0, physics=physics)}
        turns.update({f"radius_{r:g}_m": measure_turn(*rim_speeds_for_radius(r), physics=physics) for r in radii})
        turns["straight"] = measure_turn(1.0, 1.0, physics=physics)
    finally:
        physics.free()
    out = {name: {"left": t.left, "right": t.right, "yaw_rate": t.yaw_rate, "speed": t.speed,
                  "radius": None if math.isinf(t.radius) else t.radius, "chi": t.chi} for name, t in turns.items()}
    out["top_speed"] = turns["straight"].speed
    return out
