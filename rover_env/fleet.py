"""Rovers in the kinematic world, as the mission loop drives them (a lone rover is a team of
one), and what every team shares: starts, colours, the separation.

The rovers share one field and one sensor model. :class:`KinematicFleet` keeps the world
contract :class:`rover_env.contract.MissionWorld`: ``commit(k, waypoints)`` sends rover ``k``
along a segment from the current mission time; ``advance()`` runs the world until the next
rover stops and returns its :class:`~rover_env.contract.Arrival`. The other rovers keep
driving meanwhile.

The budget is hard for the team (:class:`~rover_env.contract.BudgetShare`): in ``team`` sharing the sum of all rovers' distances never
exceeds ``B`` (a committed segment is cut where the team's budget ends, counting every
teammate's committed distance as spent); in ``per-rover`` sharing each rover's distance never
exceeds ``B / K``. A rover retires when it stops with less than ``min_step_length`` of its
budget left.

With an energy model (``energy_model.path_energy(path (M, 2) m, heading rad, ground) -> Wh``,
the planners' ``EnergyModel``, taken as this world's truth on its ground) each commit's
energy is the model's energy of the path walked from the rover's heading, reading included,
committed with the segment as its distance is. With an energy budget (``kind="energy"``,
always per rover) a segment is cut where the rover's energy runs out: the walked path's
energy never falls as it grows, so the cut is the longest prefix whose energy fits, found by
bisection on its length; and a rover retires once less than
``energy_model.floor(min_step_length)`` Wh is left. Each reading adds ``reading_time`` s to
the clock.

The kinematic fleet moves each rover exactly along its waypoints and times the drive with a
speed model of the MuJoCo Husky under the heading-and-speed controller
(:func:`rover_env.motion.drive_time`, the lone kinematic rover's clock too).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .contract import Arrival, BudgetShare
from .energy import check_reading, reading_energy, retirement_floor
from .explore_interface import SEGMENT_SAMPLES
from .motion import SENSOR_NOISE_STD, drive_time, read, sobol_points, walk_polyline

MAX_ROVERS = 8
# Each rover's colour in the scene, the videos and the figures: matplotlib's tab10, RGB in [0, 1].
ROVER_COLOURS = ((0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
                 (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498))
SEPARATION = 1.5  # m: a planned segment's distance from every teammate's committed segment, at least
# Arrivals within this of the earliest are simultaneous, and the lowest rover index arrives
# first: two rovers committed at one clock with mirror-image segments of one length arrive at
# times equal in exact arithmetic but computed from different coordinates, and their last bits
# must not pick whose reading enters the shared belief first.
ARRIVAL_TIE_S = 1e-9  # s
# The energy cut's bisection stops once its bracket on the prefix's length is this narrow; the
# prefix kept is the bracket's lower end, whose energy fits.
ENERGY_CUT_TOLERANCE = 1e-9  # m


def default_starts(domain: np.ndarray, rovers: int, radius: float = 3.0) -> np.ndarray:
    """``(K, 2)`` start positions, m: the domain's centre for one rover; else ``K`` points evenly
    on a circle of ``radius`` about it, the first toward +x (8 rovers are 2.3 m apart)."""
    centre = np.asarray(domain, dtype=float).mean(axis=1)
    if rovers == 1:
        return centre[None]
    angles = np.arange(rovers) * math.tau / rovers
    return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def starts_problem(starts: np.ndarray, domain: np.ndarray) -> str | None:
    """Why ``starts (K, 2)`` m cannot start a team in ``domain`` (a start outside it, two
    closer than :data:`SEPARATION`), as one line; None when they can."""
    starts, domain = np.asarray(starts, dtype=float).reshape(-1, 2), np.asarray(domain, dtype=float)
    for k, point in enumerate(starts):
        if np.any(point < domain[:, 0]) or np.any(point > domain[:, 1]):
            return f"rover {k + 1}'s start {point.tolist()} is outside the field's domain {domain.tolist()} m"
    for a in range(len(starts)):
        for b in range(a + 1, len(starts)):
            gap = float(np.linalg.norm(starts[a] - starts[b]))
            if gap < SEPARATION:
                return f"rovers {a + 1} and {b + 1} start {gap:.2f} m apart; they must be at least {SEPARATION} m apart"
    return None


class KinematicFleet:
    """``K >= 1`` rovers in the kinematic world, timed by :func:`drive_time`: each moves exactly
    along its waypoints, and a segment longer than what its rover may commit is cut there.

    Args:
        field: the hidden field; ``starts (K, 2)`` m inside its domain.
        budget: ``B``, m, or a whole :class:`~rover_env.contract.BudgetShare`; ``sharing``:
            ``"team"`` (the rovers' distances sum to at most ``B``) or ``"per-rover"`` (each at
            most ``B / K``), for a ``budget`` in metres.
        num_initial, sensor_noise_std, min_step_length, seed: as
            :class:`~rover_env.kinematic.KinematicExploreEnv`'s.
        energy_model: ``path_energy(path, heading, terrain) -> Wh`` and ``floor(delta) -> Wh``
            (duck-typed), this world's energy (required by an energy budget); None: no
            energy (the energies stay 0).
        reading_time: s each reading adds to the clock; reading_power: W it draws (for
            :attr:`~rover_env.contract.Arrival.reading_energy` when the model has no
            ``reading_energy`` of its own).
        ground: the terrain the rovers drive on, or None (flat): an object with ``heights (G,
            G)`` m and ``extent ((x0, x1), (y0, y1))`` m, which :meth:`terrain` reports, and
            what ``energy_model.path_energy`` climbs (the planners' ``TerrainGrid``,
            duck-typed). The rovers follow their waypoints on it exactly, whatever its slopes.
    """

    segment_samples = SEGMENT_SAMPLES
    energy_reserve = 0.0  # Wh: the energy model's energy is exact here, and a commit is cut where it runs out

    def __init__(self, field, starts: np.ndarray, budget: float | BudgetShare = 200.0, sharing: str = "team",
                 num_initial: int = 3, sensor_noise_std: float = SENSOR_NOISE_STD,
                 min_step_length: float = 0.3, seed: int = 0, energy_model=None, reading_time: float = 0.0,
                 reading_power: float = 0.0, ground=None):
        self.field = field
        self.domain = np.asarray(field.domain, dtype=float)
        self.starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        self.share = budget if isinstance(budget, BudgetShare) else BudgetShare(float(budget), len(self.starts), sharing)
        if self.share.rovers != len(self.starts):
            raise ValueError(f"the budget is shared by {self.share.rovers} rovers, but {len(self.starts)} start")
        if self.share.kind == "energy" and energy_model is None:
            raise ValueError("an energy budget in the kinematic world needs an energy model (energy_model)")
        check_reading(reading_time, reading_power)
        self.budget = self.share.budget
        self.num_initial, self.sensor_noise_std = num_initial, sensor_noise_std
        self.min_step_length = min_step_length
        self.energy_model, self.reading_time = energy_model, float(reading_time)
        self.reading_energy = (0.0 if energy_model is None else
                               float(getattr(energy_model, "reading_energy", reading_energy(reading_time, reading_power))))
        self._rng = np.random.default_rng(seed)
        self.ground = ground

    @property
    def sharing(self) -> str:
        return self.share.sharing

    @property
    def rovers(self) -> int:
        return len(self.starts)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        k = self.rovers
        self.positions = self.starts.copy()
        self.headings = np.zeros(k)
        self.distances = np.zeros(k)
        self.energies = np.zeros(k)
        self._clock = 0.0
        self._driving: dict[int, Arrival] = {}  # rover -> where and when its drive ends
        self._headings_after: dict[int, float] = {}  # rover -> its heading once there
        initial = sobol_points(self.domain, self.num_initial, self._rng)
        return initial, self._read(initial)

    def budget_left(self, rover: int) -> float:
        """What rover ``rover`` may still commit, in the budget's unit: the team's remainder or
        its share's (m), or its share's energy (Wh)."""
        return self.share.left(self.share.usage(self), rover)

    @property
    def retire_floor(self) -> float:
        """The budget left below which a stopped rover retires: ``min_step_length`` m, or
        ``energy_model.floor(min_step_length)`` Wh."""
        return retirement_floor(self.share.kind, self.min_step_length, self.energy_model)

    def terrain(self) -> tuple[np.ndarray, tuple] | None:
        """``(heights (G, G) m, ((x0, x1), (y0, y1)) m)`` of the ground, or None (flat)."""
        if self.ground is None:
            return None
        return np.array(self.ground.heights, dtype=float), tuple(tuple(side) for side in self.ground.extent)

    def committed(self, rover: int) -> np.ndarray | None:
        """``(M, 2)`` the segment rover ``rover`` is driving, m, or None when it is stopped."""
        drive = self._driving.get(rover)
        return None if drive is None else drive.path

    def commit(self, rover: int, waypoints: np.ndarray) -> None:
        if rover in self._driving:
            raise ValueError(f"rover {rover} is still driving its last segment")
        waypoints = np.clip(np.asarray(waypoints, dtype=float), self.domain[:, 0], self.domain[:, 1])
        start, facing = self.positions[rover], self.headings[rover]
        energy = 0.0
        if self.share.kind == "distance":
            left = self.budget_left(rover)
            end, moved, heading, path = walk_polyline(start, waypoints, left)
            status = "budget" if moved >= left and not np.allclose(end, waypoints[-1]) else "reached"
            if self.energy_model is not None:
                energy = float(self.energy_model.path_energy(path, facing, self.ground))
        else:
            end, moved, heading, path, energy = self._walk_within_energy(start, facing, waypoints,
                                                                         self.budget_left(rover))
            status = "reached" if np.allclose(end, waypoints[-1]) else "budget"
        arrive = self._clock + drive_time(path, facing) + self.reading_time
        if self.share.kind == "distance":
            # the cut's last bit never overspends
            self.distances[rover] = min(self.distances[rover] + moved, self.share.most(self.distances, rover))
            self.energies[rover] += energy
        else:
            most = self.share.most(self.energies, rover)
            energy = min(energy, most - self.energies[rover])
            self.distances[rover] += moved
            self.energies[rover] = min(self.energies[rover] + energy, most)
        self._headings_after[rover] = facing if heading is None else heading
        value = float(self._read(end[None])[0])  # drawn now: the order of the draws is the commits'
        self._driving[rover] = Arrival(rover=rover, position=end, value=value, path=path, distance=moved,
                                       status=status, time=arrive, retired=False, energy=energy,
                                       reading_energy=min(self.reading_energy, energy))

    def _walk_within_energy(self, start: np.ndarray, heading: float, waypoints: np.ndarray, left: float):
        """Walk ``waypoints (W, 2)`` from ``start`` facing ``heading`` rad as far as ``left`` Wh
        allows: ``(end, moved m, heading or None, path (M, 2), energy Wh)``. The whole walk if
        its energy fits; else the longest prefix that fits (bisection on its length); a rover
        without energy even to read where it stands stays there and spends what it has."""
        model = self.energy_model
        end, moved, heading_after, path = walk_polyline(start, waypoints, math.inf)
        energy = float(model.path_energy(path, heading, self.ground))
        if energy <= left:
            return end, moved, heading_after, path, energy
        standing = float(model.path_energy(start[None], heading, self.ground))
        if standing > left:
            return start.copy(), 0.0, None, start[None].copy(), left
        low, high, kept = 0.0, moved, (start.copy(), 0.0, None, start[None].copy(), standing)
        while high - low > ENERGY_CUT_TOLERANCE:
            middle = 0.5 * (low + high)
            walked = walk_polyline(start, waypoints, middle)
            energy = float(model.path_energy(walked[3], heading, self.ground))
            if energy <= left:
                low, kept = middle, (*walked, energy)
            else:
                high = middle
        return kept

    def advance(self) -> Arrival:
        """The next rover to stop; arrivals within :data:`ARRIVAL_TIE_S` of the earliest are
        simultaneous, and the lowest rover index among them stops first."""
        if not self._driving:
            raise ValueError("no rover is driving")
        earliest = min(drive.time for drive in self._driving.values())
        rover = min(k for k, drive in self._driving.items() if drive.time <= earliest + ARRIVAL_TIE_S)
        arrival = self._driving.pop(rover)
        self._clock = max(self._clock, arrival.time)  # after a tie, the other rover's ulp-earlier time: no step back
        self.positions[rover], self.headings[rover] = arrival.position, self._headings_after.pop(rover)
        # The cut leaves ~0 m, far below delta; coverage landing on delta is computed identically on every CPU.
        return dataclasses.replace(arrival, position=arrival.position.copy(), time=self._clock,
                                   retired=self.budget_left(rover) < self.retire_floor)

    def mission_time(self) -> float:
        return self._clock

    def physics_summary(self) -> None:
        return None  # no bodies, no physics

    def close(self) -> None:
        pass

    def _read(self, points: np.ndarray) -> np.ndarray:
        return read(self.field, points, self._rng, self.sensor_noise_std)
