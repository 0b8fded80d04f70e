"""The one world contract the mission loop drives, what a world declares it can do, how a
team shares its budget, and the checker a world's author runs in their tests.

A mission is ``K >= 1`` rovers in one world; a lone rover is a team of one. The loop
(:mod:`evaluation.core.mission`) drives every world through :class:`MissionWorld`, events
first: ``commit(k, waypoints)`` sends stopped rover ``k`` along a segment from the current
mission time, ``advance()`` runs the world until the next rover stops and returns its
:class:`Arrival` (where it stopped, its reading there, what it drove, when); the other rovers
keep driving meanwhile.

* :class:`WorldSpec`: a world's factory and its capabilities, declared where it is
  registered (teams, terrain, filming, the domains it can hold).
* :class:`BudgetShare`: the team's budget ``B`` shared as ``team`` (the distances sum to at most
  ``B``) or ``per-rover`` (each at most ``B / K``); the loop and every world ask it.
* :class:`LoneWorld`: any ``explore`` dm_env world (:class:`rover_env.World`: the kinematic
  task, the MuJoCo task, a plug-in's) as a :class:`MissionWorld` of one rover.
* :func:`check_world`: builds a world from its spec and checks it keeps the contract.

The dm_env tasks stay as they are for dm-control and Gymnasium users
(``rover_env.load("explore")``, ``load("fleet_explore")``); this contract is the loop's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from .explore_interface import STEP_STATUS

BUDGET_SHARING = ("team", "per-rover")
STATUS_NAMES = {code: name for name, code in STEP_STATUS.items()}


@dataclass(frozen=True)
class Arrival:
    """Rover ``rover`` stopped at ``position (2,)`` m at mission time ``time`` s and read
    ``value`` there (NaN: it read nothing, as after a flip); it drove ``path (M, 2)``,
    ``distance`` m, and the step ended ``status`` (a :data:`STEP_STATUS` name). ``retired``: it
    has less than ``min_step_length`` of budget left and plans no more."""

    rover: int
    position: np.ndarray
    value: float
    path: np.ndarray
    distance: float
    status: str
    time: float
    retired: bool


@dataclass(frozen=True)
class BudgetShare:
    """The budget ``budget`` m of a team of ``rovers``, shared as ``sharing``
    (:data:`BUDGET_SHARING`)."""

    budget: float
    rovers: int = 1
    sharing: str = "team"

    def __post_init__(self):
        if self.sharing not in BUDGET_SHARING:
            raise ValueError(f"budget sharing must be one of {', '.join(BUDGET_SHARING)}, got {self.sharing!r}")

    @property
    def share(self) -> float:
        """The budget one rover plans with, m: the team's ``B``, or ``B / K``."""
        return self.budget if self.sharing == "team" else self.budget / self.rovers

    def spent(self, distances: np.ndarray, rover: int) -> float:
        """Metres of :attr:`share` rover ``rover`` has spent, given every rover's ``distances
        (K,)`` m: the team's sum, or its own."""
        return float(np.sum(distances)) if self.sharing == "team" else float(distances[rover])

    def left(self, distances: np.ndarray, rover: int) -> float:
        """Metres rover ``rover`` may still commit: its share less what it has spent, >= 0."""
        return max(self.share - self.spent(distances, rover), 0.0)

    def most(self, distances: np.ndarray, rover: int) -> float:
        """The largest distance rover ``rover`` itself may have driven, m: its share, or the
        budget less its teammates' distances (exactly ``budget`` for a lone rover)."""
        if self.sharing == "per-rover":
            return self.share
        return self.budget - float(np.sum(distances) - distances[rover])


@runtime_checkable
class MissionWorld(Protocol):
    """What the mission loop needs of a world of ``K`` rovers (see the module docstring):

    * ``reset() -> (initial_positions (N0, 2), initial_values (N0,))``: the rovers at their
      starts, the seed readings taken (free of travel);
    * ``rovers`` (K), ``segment_samples`` (the waypoints a committed segment has);
      ``positions`` (``(K, 2)`` m), ``distances`` (``(K,)`` m driven or committed),
      ``budget_left(k)`` (m rover ``k`` may commit now);
    * ``commit(k, waypoints (W, 2))``: rover ``k`` drives this segment from now (it must be
      stopped); ``committed(k)``: the segment it is driving, or None;
    * ``advance() -> Arrival``: the next rover to stop; ``mission_time()`` s since the reset;
    * ``physics_summary()``: a JSON-ready dict of what the physics did, or None; ``close()``:
      free what the world holds (models, GL contexts), at once.

    A world that can be filmed (``WorldSpec.filmable``) also has ``environment``: the
    dm-control Environment a video renders.
    """

    rovers: int
    segment_samples: int
    positions: np.ndarray
    distances: np.ndarray

    def reset(self) -> tuple[np.ndarray, np.ndarray]: ...

    def budget_left(self, rover: int) -> float: ...

    def committed(self, rover: int) -> np.ndarray | None: ...

    def commit(self, rover: int, waypoints: np.ndarray) -> None: ...

    def advance(self) -> Arrival: ...

    def mission_time(self) -> float: ...

    def physics_summary(self) -> dict | None: ...

    def close(self) -> None: ...


CONTRACT_METHODS = ("reset", "budget_left", "committed", "commit", "advance", "mission_time", "physics_summary",
                    "close")


@dataclass(frozen=True)
class WorldSpec:
    """A world: its factory and what it can do, as gymnasium's ``EnvSpec`` declares an
    environment's.

    ``factory(field, seed, *, starts (K, 2), budget: BudgetShare, num_initial, sensor_noise_std,
    min_step_length, terrain, **params) -> MissionWorld``, ``params`` the world's own
    (declared in its signature).

    Attributes:
        label: its name in figures and tables (None: the registered name).
        max_rovers: the most rovers one mission may have (1: a lone rover only).
        terrain: whether it has ground that ``terrain`` sets (else ``terrain`` must be left at
            its default).
        filmable: whether its world has an ``environment`` to film.
        domain_problem: ``domain_problem(domain (2, 2)) -> str | None``, why it cannot hold a
            field's domain (None: any domain).
    """

    factory: Callable
    label: str | None = None
    max_rovers: int = 1
    terrain: bool = False
    filmable: bool = False
    domain_problem: Callable | None = None


class LoneWorld:
    """An ``explore`` dm_env world (:class:`rover_env.World`) as a :class:`MissionWorld` of one
    rover: ``commit`` keeps the segment, ``advance`` steps the world with it. The world's
    observations give the position, the distance and the reading; its ``last_step_path`` the
    path driven; a LAST step retires the rover."""

    rovers = 1

    def __init__(self, world):
        self.world = world
        self.segment_samples = int(world.action_spec().shape[0])
        self._segment = None

    @property
    def environment(self):
        """The dm-control Environment of a world that can be filmed."""
        return self.world.environment

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        self._observe(self.world.reset().observation)
        self._segment = None
        return self._observation["initial_positions"], self._observation["initial_values"]

    def _observe(self, observation) -> None:
        self._observation = observation
        self.positions = observation["position"][None].copy()
        self.distances = observation["traveled_distance"].copy()

    def budget_left(self, rover: int = 0) -> float:
        return float(self._observation["remaining_budget"][0])

    def committed(self, rover: int = 0) -> np.ndarray | None:
        return self._segment

    def commit(self, rover: int, waypoints: np.ndarray) -> None:
        if self._segment is not None:
            raise ValueError("the rover is still driving its last segment")
        self._segment = np.asarray(waypoints, dtype=float)

    def advance(self) -> Arrival:
        if self._segment is None:
            raise ValueError("no rover is driving")
        timestep = self.world.step(self._segment)
        self._segment = None
        obs = timestep.observation
        self._observe(obs)
        read = obs["measurement_valid"][0] > 0
        return Arrival(rover=0, position=(obs["measurement_position"] if read else obs["position"]).copy(),
                       value=float(obs["measurement"][0]) if read else float("nan"),
                       path=self.world.last_step_path, distance=float(obs["step_distance"][0]),
                       status=STATUS_NAMES[int(obs["step_status"][0])], time=float(self.world.mission_time()),
                       retired=bool(timestep.last()))

    def mission_time(self) -> float:
        return float(self.world.mission_time())

    def physics_summary(self) -> dict | None:
        return self.world.physics_summary(float(self.distances[0]))

    def close(self) -> None:
        self.world.close()


class WorldContractError(AssertionError):
    """A world that does not keep :class:`MissionWorld`'s contract; the message says where."""


def check_world(spec: WorldSpec, field, params: dict | None = None, seed: int = 0, budget: float = 6.0,
                steps: int = 4) -> None:
    """Build the world of ``spec`` on ``field`` (with its own ``params``) for one rover, and for
    two when it declares teams, drive each rover a few short segments and check every part of
    the contract: shapes, the seed readings, that each arrival is where the rover now is and
    inside the domain, that the budget is hard (``budget_left`` starts within it and the team's
    distance never exceeds it), that the clock does not step back, that
    ``physics_summary`` is JSON-ready, that ``environment`` exists where ``filmable`` says so.
    Raises :class:`WorldContractError` naming the first broken promise."""
    if not isinstance(spec, WorldSpec):
        raise WorldContractError(f"check_world takes the world's WorldSpec, got a {type(spec).__name__}")
    domain = np.asarray(field.domain, dtype=float)
    centre = domain.mean(axis=1)
    for rovers in sorted({1, min(2, spec.max_rovers)}):
        starts = centre[None] + np.array([[-1.0, 0.0], [1.0, 0.0]])[:rovers] if rovers > 1 else centre[None]
        share = BudgetShare(budget, rovers, "team")
        world = spec.factory(field, seed, starts=starts, budget=share, num_initial=3, sensor_noise_std=0.1,
                             min_step_length=0.3, terrain="flat" if spec.terrain else "procedural",
                             **(params or {}))
        try:
            _check_one(spec, world, field, starts, budget, steps)
        finally:
            if callable(getattr(world, "close", None)):
                world.close()


def _check_one(spec: WorldSpec, world, field, starts: np.ndarray, budget: float, steps: int) -> None:
    rovers, domain = len(starts), np.asarray(field.domain, dtype=float)
    where = f"world {type(world).__name__} with {rovers} rover{'s' if rovers > 1 else ''}"

    def expect(ok, what):
        if not ok:
            raise WorldContractError(f"{where}: {what}")

    missing = [m for m in CONTRACT_METHODS if not callable(getattr(world, m, None))]
    expect(not missing, f"lacks {', '.join(missing)} (see rover_env.MissionWorld)")
    expect(not spec.filmable or hasattr(world, "environment"), "is declared filmable but has no environment")
    points, values = world.reset()
    points, values = np.asarray(points, dtype=float), np.asarray(values, dtype=float)
    expect(points.shape == (3, 2) and values.shape == (3,), f"reset gave seed readings of shapes {points.shape} "
           f"and {values.shape}, not (3, 2) and (3,)")
    expect(np.all(np.isfinite(values)), "a seed reading is not finite")
    expect(int(world.rovers) == rovers, f"has rovers = {world.rovers}")
    expect(np.shape(world.positions) == (rovers, 2), f"positions have shape {np.shape(world.positions)}")
    expect(np.allclose(world.positions, starts, atol=0.2), "the rovers do not start at their starts")
    samples = int(world.segment_samples)
    clock, left = world.mission_time(), [world.budget_left(k) for k in range(rovers)]
    expect(clock == 0.0 or abs(clock) < 1e-9, f"mission_time after reset is {clock}, not 0")
    expect(all(0 < b <= budget + 1e-9 for b in left), f"budget_left after reset is {left}, not in (0, {budget}]")
    arrivals = 0
    for step in range(steps * rovers):
        for k in range(rovers):
            if world.committed(k) is None and world.budget_left(k) >= 0.3:
                angle = 2.0 * math.pi * (step + 0.5 * k) / steps
                end = np.clip(world.positions[k] + 1.2 * np.array([math.cos(angle), math.sin(angle)]),
                              domain[:, 0], domain[:, 1])
                segment = world.positions[k] + np.linspace(0.0, 1.0, samples)[:, None] * (end - world.positions[k])
                world.commit(k, segment)
                expect(world.committed(k) is not None, f"committed({k}) is None after commit")
        if all(world.committed(k) is None for k in range(rovers)):
            break
        arrival = world.advance()
        arrivals += 1
        expect(isinstance(arrival, Arrival), f"advance returned a {type(arrival).__name__}, not an Arrival")
        k = arrival.rover
        expect(world.committed(k) is None, f"rover {k} arrived but still has a committed segment")
        expect(arrival.status in STEP_STATUS, f"arrival status {arrival.status!r} is not one of {', '.join(STEP_STATUS)}")
        expect(np.allclose(arrival.position, world.positions[k], atol=1e-6),
               f"rover {k} arrived at {np.round(arrival.position, 3).tolist()} but is at "
               f"{np.round(world.positions[k], 3).tolist()}")
        expect(np.all(arrival.position >= domain[:, 0] - 0.5) and np.all(arrival.position <= domain[:, 1] + 0.5),
               f"rover {k} arrived outside the domain")
        expect(arrival.status == "flipped" or np.isfinite(arrival.value), "an arrival read a value that is not finite")
        path = np.asarray(arrival.path, dtype=float)
        expect(path.ndim == 2 and path.shape[1] == 2 and len(path) >= 1, f"arrival path has shape {path.shape}")
        expect(arrival.distance >= 0.0, f"arrival distance {arrival.distance} < 0")
        expect(arrival.time >= clock - 1e-9, f"the clock stepped back from {clock} to {arrival.time} s")
        clock = arrival.time
        expect(float(np.sum(world.distances)) <= budget + 0.05, f"the rovers drove {np.sum(world.distances):.3f} m "
               f"of a {budget} m budget")
    expect(arrivals > 0, "no rover arrived anywhere")
    summary = world.physics_summary()
    try:
        json.dumps(summary, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise WorldContractError(f"{where}: physics_summary() is not JSON-ready: {err}") from None
