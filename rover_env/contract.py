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
* :class:`BudgetShare`: the team's budget ``B``, metres driven or Wh drawn (its ``kind``),
  shared as ``team`` (the distances sum to at most ``B``) or ``per-rover`` (each at most
  ``B / K``; an energy budget is always per rover: batteries are not shared); the loop and
  every world ask it.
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
BUDGET_KINDS = ("distance", "energy")  # metres driven, or Wh of electrical energy drawn
STATUS_NAMES = {code: name for name, code in STEP_STATUS.items()}


@dataclass(frozen=True)
class Arrival:
    """Rover ``rover`` stopped at ``position (2,)`` m at mission time ``time`` s and read
    ``value`` there (NaN: it read nothing, as after a flip); it drove ``path (M, 2)``,
    ``distance`` m, and the step ended ``status`` (a :data:`STEP_STATUS` name). ``retired``: it
    has less than ``min_step_length`` of budget left (in the budget's unit: with an energy
    budget, the energy of such a segment) and plans no more. ``energy``: the Wh the step drew
    (drive, brake and reading; 0 in a world that does not model energy); ``reading_energy``:
    the Wh of its reading alone."""

    rover: int
    position: np.ndarray
    value: float
    path: np.ndarray
    distance: float
    status: str
    time: float
    retired: bool
    energy: float = 0.0
    reading_energy: float = 0.0


@dataclass(frozen=True)
class BudgetShare:
    """The budget ``budget`` of a team of ``rovers``, shared as ``sharing``
    (:data:`BUDGET_SHARING`), in the unit of its ``kind`` (:data:`BUDGET_KINDS`): metres
    driven (``distance``) or Wh drawn (``energy``). Batteries are not shared: an energy
    budget with ``team`` sharing and more than one rover is a ValueError. Below, "distances"
    are what :meth:`usage` gives: metres or Wh."""

    budget: float
    rovers: int = 1
    sharing: str = "team"
    kind: str = "distance"

    def __post_init__(self):
        if self.sharing not in BUDGET_SHARING:
            raise ValueError(f"budget sharing must be one of {', '.join(BUDGET_SHARING)}, got {self.sharing!r}")
        if self.kind not in BUDGET_KINDS:
            raise ValueError(f"budget kind must be one of {', '.join(BUDGET_KINDS)}, got {self.kind!r}")
        if self.kind == "energy" and self.sharing == "team" and self.rovers > 1:
            raise ValueError(f"an energy budget cannot be shared by a team of {self.rovers} (batteries are not "
                             "shared); use per-rover sharing")

    @property
    def unit(self) -> str:
        """``"m"`` or ``"Wh"``."""
        return "m" if self.kind == "distance" else "Wh"

    def usage(self, world) -> np.ndarray:
        """``(K,)`` what each rover of ``world`` has spent in this budget's unit: its
        ``distances`` (m driven or committed) or its ``energies`` (Wh drawn or committed)."""
        return np.asarray(world.distances if self.kind == "distance" else world.energies, dtype=float)

    @property
    def share(self) -> float:
        """The budget one rover plans with: the team's ``B``, or ``B / K``."""
        return self.budget if self.sharing == "team" else self.budget / self.rovers

    def spent(self, distances: np.ndarray, rover: int) -> float:
        """How much of :attr:`share` rover ``rover`` has spent, given every rover's usage
        ``distances (K,)``: the team's sum, or its own."""
        return float(np.sum(distances)) if self.sharing == "team" else float(distances[rover])

    def left(self, distances: np.ndarray, rover: int) -> float:
        """What rover ``rover`` may still commit: its share less what it has spent, >= 0."""
        return max(self.share - self.spent(distances, rover), 0.0)

    def most(self, distances: np.ndarray, rover: int) -> float:
        """The most rover ``rover`` itself may have spent: its share, or the budget less its
        teammates' usage (exactly ``budget`` for a lone rover)."""
        if self.sharing == "per-rover":
            return self.share
        return self.budget - float(np.sum(distances) - distances[rover])


@runtime_checkable
class MissionWorld(Protocol):
    """What the mission loop needs of a world of ``K`` rovers (see the module docstring):

    * ``reset() -> (initial_positions (N0, 2), initial_values (N0,))``: the rovers at their
      starts, the seed readings taken (free of travel);
    * ``rovers`` (K), ``segment_samples`` (the waypoints a committed segment has);
      ``positions`` (``(K, 2)`` m), ``headings`` (``(K,)`` rad, 0 along +x),
      ``distances`` (``(K,)`` m driven or committed), ``energies`` (``(K,)`` Wh drawn or,
      in a world that commits energy ahead as the kinematic one does, committed; zeros in a
      world without an energy model), ``budget_left(k)`` (what rover ``k`` may commit now, in
      the budget's unit: :class:`BudgetShare`);
    * ``commit(k, waypoints (W, 2))``: rover ``k`` drives this segment from now (it must be
      stopped); ``committed(k)``: the segment it is driving, or None;
    * ``advance() -> Arrival``: the next rover to stop; ``mission_time()`` s since the reset;
    * ``terrain()``: ``(heights (G, G) m, ((x0, x1), (y0, y1)) m)``, the ground a planner may
      use (rows along +y, the extent of the grid's outer nodes), or None for flat ground;
      ``energy_reserve``: the Wh of each rover's share the world keeps back and stops it
      before spending (MuJoCo: a whole brake and the reading; 0 in the kinematic world), which
      the planner leaves out of the energy it plans with;
    * ``physics_summary()``: a JSON-ready dict of what the physics did, or None; ``close()``:
      free what the world holds (models, GL contexts), at once.

    A world that can be filmed (``WorldSpec.filmable``) also has ``environment``: the
    dm-control Environment a video renders.
    """

    rovers: int
    segment_samples: int
    positions: np.ndarray
    headings: np.ndarray
    distances: np.ndarray
    energies: np.ndarray

    def reset(self) -> tuple[np.ndarray, np.ndarray]: ...

    def budget_left(self, rover: int) -> float: ...

    def committed(self, rover: int) -> np.ndarray | None: ...

    def commit(self, rover: int, waypoints: np.ndarray) -> None: ...

    def advance(self) -> Arrival: ...

    def mission_time(self) -> float: ...

    def terrain(self) -> tuple[np.ndarray, tuple] | None: ...

    def physics_summary(self) -> dict | None: ...

    def close(self) -> None: ...


CONTRACT_METHODS = ("reset", "budget_left", "committed", "commit", "advance", "mission_time", "physics_summary",
                    "close")
CONTRACT_ATTRIBUTES = ("positions", "distances")  # (K, 2) and (K,)
# What a world that declares energy budgets (WorldSpec.budget_kinds) keeps besides: the planner
# predicts a segment's energy from the rover's heading and the ground.
ENERGY_CONTRACT_METHODS = ("terrain",)
ENERGY_CONTRACT_ATTRIBUTES = ("headings", "energies")  # (K,) each
# and energy_reserve: the Wh of its share a rover's world keeps back (for a brake and the reading)
# and never lets it commit


def contract_methods(spec: "WorldSpec") -> tuple[str, ...]:
    """The methods a world of ``spec`` must have: :data:`CONTRACT_METHODS`, and
    :data:`ENERGY_CONTRACT_METHODS` where it declares energy budgets."""
    return CONTRACT_METHODS + (ENERGY_CONTRACT_METHODS if "energy" in spec.budget_kinds else ())


def contract_attributes(spec: "WorldSpec") -> tuple[str, ...]:
    """The per-rover arrays a world of ``spec`` holds after its reset: positions and distances,
    and headings and energies where it declares energy budgets."""
    return CONTRACT_ATTRIBUTES + (ENERGY_CONTRACT_ATTRIBUTES if "energy" in spec.budget_kinds else ())


# What the mission loop gives every world's factory itself (WorldSpec.factory), not as the
# world's own parameters: the field, the seed, the starts, the budget, the world settings, and
# the energy keywords (given only to a world whose factory takes them).
ENERGY_KEYWORDS = ("energy_model", "reading_time", "reading_power")
WORLD_FACTORY_KEYWORDS = ("field", "seed", "starts", "budget", "num_initial", "sensor_noise_std", "min_step_length",
                          "terrain", *ENERGY_KEYWORDS)


@dataclass(frozen=True)
class WorldSpec:
    """A world: its factory and what it can do, as gymnasium's ``EnvSpec`` declares an
    environment's.

    ``factory(field, seed, *, starts (K, 2), budget: BudgetShare, num_initial, sensor_noise_std,
    min_step_length, terrain, energy_model=None, reading_time=0.0, reading_power=0.0,
    **params) -> MissionWorld``, ``params`` the world's own (declared in its signature);
    ``energy_model`` has ``path_energy(path (M, 2) m, heading rad, terrain) -> Wh`` and
    ``floor(delta m) -> Wh`` (a planners' ``EnergyModel``, duck-typed), ``reading_time`` s and
    ``reading_power`` W what each reading costs.

    Attributes:
        label: its name in figures and tables (None: the registered name).
        max_rovers: the most rovers one mission may have (1: a lone rover only).
        terrain: whether it has ground that ``terrain`` sets (else ``terrain`` must be left at
            its default).
        default_terrain: the ground it stands on when ``terrain`` is unset: ``"procedural"``
            (the MuJoCo world's dunes, and what a world without ground is given), or another
            terrain kind (the kinematic world's is ``"flat"``).
        filmable: whether its world has an ``environment`` to film.
        domain_problem: ``domain_problem(domain (2, 2)) -> str | None``, why it cannot hold a
            field's domain (None: any domain).
        budget_kinds: the budgets it keeps hard (:data:`BUDGET_KINDS`): ``("distance",)``, or
            with ``"energy"`` a world whose factory takes the energy keywords and that keeps
            :data:`ENERGY_CONTRACT_METHODS` and :data:`ENERGY_CONTRACT_ATTRIBUTES`.
        energy_reserve: ``energy_reserve(reading_time s, reading_power W) -> Wh``, what its
            world keeps back of each rover's energy share (its ``energy_reserve`` attribute),
            known before the world is built so that a budget too small for it is refused
            up front (None: it keeps nothing back).
    """

    factory: Callable
    label: str | None = None
    max_rovers: int = 1
    terrain: bool = False
    default_terrain: str = "procedural"
    filmable: bool = False
    domain_problem: Callable | None = None
    budget_kinds: tuple[str, ...] = ("distance",)
    energy_reserve: Callable | None = None

    def __post_init__(self):
        unknown = [kind for kind in self.budget_kinds if kind not in BUDGET_KINDS]
        if unknown or "distance" not in self.budget_kinds:
            raise ValueError(f"a world's budget_kinds are distance and, optionally, energy; got {self.budget_kinds!r}")


class LoneWorld:
    """An ``explore`` dm_env world (:class:`rover_env.World`) as a :class:`MissionWorld` of one
    rover: ``commit`` keeps the segment, ``advance`` steps the world with it. The world's
    observations give the position, the heading, the distance, the budget left (in the
    task's budget unit) and the reading; its ``last_step_path`` the path driven; a LAST step
    retires the rover. A world that models energy also has ``energy()`` (Wh drawn) and
    ``last_step_energy`` (``(step, reading)`` Wh), one with ground ``terrain()``; without
    them the energies are 0 and the terrain None."""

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

    @property
    def energy_reserve(self) -> float:
        """Wh of the rover's share its world keeps back (0 for a world without one)."""
        return float(getattr(self.world, "energy_reserve", 0.0))

    def _observe(self, observation) -> None:
        self._observation = observation
        self.positions = observation["position"][None].copy()
        self.headings = np.asarray(observation["heading"], dtype=float).reshape(1).copy()
        self.distances = observation["traveled_distance"].copy()
        energy = getattr(self.world, "energy", None)
        self.energies = np.array([float(energy()) if callable(energy) else 0.0])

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
        energy, reading = getattr(self.world, "last_step_energy", (0.0, 0.0))
        return Arrival(rover=0, position=(obs["measurement_position"] if read else obs["position"]).copy(),
                       value=float(obs["measurement"][0]) if read else float("nan"),
                       path=self.world.last_step_path, distance=float(obs["step_distance"][0]),
                       status=STATUS_NAMES[int(obs["step_status"][0])], time=float(self.world.mission_time()),
                       retired=bool(timestep.last()), energy=float(energy), reading_energy=float(reading))

    def mission_time(self) -> float:
        return float(self.world.mission_time())

    def terrain(self) -> tuple[np.ndarray, tuple] | None:
        terrain = getattr(self.world, "terrain", None)
        return terrain() if callable(terrain) else None

    def physics_summary(self) -> dict | None:
        return self.world.physics_summary(float(self.distances[0]))

    def close(self) -> None:
        self.world.close()


class LinearEnergy:
    """An energy model for :func:`check_world`: ``constant`` Wh a segment (its reading
    included) plus ``per_metre`` Wh a metre of path, whatever the heading and the ground."""

    def __init__(self, constant: float = 0.01, per_metre: float = 0.05):
        self.constant, self.per_metre = constant, per_metre

    def path_energy(self, path, heading, terrain=None) -> float:
        return self.constant + self.per_metre * float(np.linalg.norm(np.diff(np.asarray(path, dtype=float), axis=0),
                                                                     axis=1).sum())

    def floor(self, min_segment_length: float) -> float:
        return self.constant + self.per_metre * min_segment_length


class WorldContractError(AssertionError):
    """A world that does not keep :class:`MissionWorld`'s contract; the message says where."""


def check_world(spec: WorldSpec, field, params: dict | None = None, seed: int = 0, budget: float = 6.0,
                steps: int = 4, energy_model=None, energy_budget: float = 0.5) -> None:
    """Build the world of ``spec`` on ``field`` (with its own ``params``) for one rover, and for
    two when it declares teams, drive each rover a few short segments and check every part of
    the contract: shapes, the seed readings, that each arrival is where the rover now is and
    inside the domain, that the budget is hard (``budget_left`` starts within it and the team's
    distance never exceeds it), that the energies never fall and each arrival's energy is at
    least its reading's, that ``terrain()`` is a square grid and its extent, that the clock does
    not step back, that ``physics_summary`` is JSON-ready, that ``environment`` exists where
    ``filmable`` says so. A world that declares energy budgets (``spec.budget_kinds``) is
    checked the same again with an energy budget of ``energy_budget`` Wh per rover
    (``per-rover`` sharing; the factory given ``energy_model``, default
    :class:`LinearEnergy`, and a 1 s reading at 20 W), which no rover's energy may exceed, and
    its headings, energies and ``terrain()`` too. Raises :class:`WorldContractError` naming
    the first broken promise."""
    if not isinstance(spec, WorldSpec):
        raise WorldContractError(f"check_world takes the world's WorldSpec, got a {type(spec).__name__}")
    domain = np.asarray(field.domain, dtype=float)
    centre = domain.mean(axis=1)
    kinds = [("distance", budget, {})]
    if "energy" in spec.budget_kinds:
        energy_model = LinearEnergy() if energy_model is None else energy_model
        kinds.append(("energy", energy_budget, {"energy_model": energy_model, "reading_time": 1.0,
                                                "reading_power": 20.0}))
    for kind, amount, energy_settings in kinds:
        for rovers in sorted({1, min(2, spec.max_rovers)}):
            starts = centre[None] + np.array([[-1.0, 0.0], [1.0, 0.0]])[:rovers] if rovers > 1 else centre[None]
            share = BudgetShare(amount * (rovers if kind == "energy" else 1), rovers,
                                "per-rover" if kind == "energy" else "team", kind)
            world = spec.factory(field, seed, starts=starts, budget=share, num_initial=3, sensor_noise_std=0.1,
                                 min_step_length=0.3, terrain="flat" if spec.terrain else "procedural",
                                 **energy_settings, **(params or {}))
            try:
                _check_one(spec, world, field, starts, share, steps)
            finally:
                if callable(getattr(world, "close", None)):
                    world.close()


def _check_one(spec: WorldSpec, world, field, starts: np.ndarray, share: BudgetShare, steps: int) -> None:
    rovers, domain = len(starts), np.asarray(field.domain, dtype=float)
    where = f"world {type(world).__name__} with {rovers} rover{'s' if rovers > 1 else ''}"
    if share.kind == "energy":
        where += " on an energy budget"
    budget = share.budget

    def expect(ok, what):
        if not ok:
            raise WorldContractError(f"{where}: {what}")

    energetic = "energy" in spec.budget_kinds
    missing = [m for m in contract_methods(spec) if not callable(getattr(world, m, None))]
    expect(not missing, f"lacks {', '.join(missing)} (see rover_env.MissionWorld)")
    expect(not spec.filmable or hasattr(world, "environment"), "is declared filmable but has no environment")
    points, values = world.reset()
    missing = [a for a in contract_attributes(spec) if not hasattr(world, a)]
    expect(not missing, f"lacks {', '.join(missing)} after reset (see rover_env.MissionWorld)")
    for name in contract_attributes(spec)[1:]:
        value = np.asarray(getattr(world, name), dtype=float)
        expect(value.shape == (rovers,) and np.all(np.isfinite(value)), f"{name} are {value!r}, not {rovers} finite "
               "numbers")
    expect(not energetic or np.all(np.asarray(world.energies) >= 0.0), "an energy is negative")
    reserve = float(getattr(world, "energy_reserve", math.nan)) if energetic else 0.0
    expect(math.isfinite(reserve) and reserve >= 0.0, f"energy_reserve is {reserve}, not a finite number of Wh >= 0")
    ground = world.terrain() if energetic else None
    if ground is not None:
        heights, extent = ground
        heights, extent = np.asarray(heights, dtype=float), np.asarray(extent, dtype=float)
        expect(heights.ndim == 2 and heights.shape[0] == heights.shape[1] >= 2 and np.all(np.isfinite(heights)),
               f"terrain() heights have shape {heights.shape}, not a finite square grid")
        expect(extent.shape == (2, 2) and np.all(extent[:, 1] > extent[:, 0]),
               f"terrain() extent is {extent.tolist()}, not ((x0, x1), (y0, y1)) with x0 < x1 and y0 < y1")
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
    energies = np.array(world.energies if energetic else np.zeros(rovers), dtype=float)
    retired = [False] * rovers
    floor = 0.3 if share.kind == "distance" else 0.0  # an energy budget's floor is the world's: it retires the rover
    for step in range(steps * rovers):
        for k in range(rovers):
            if world.committed(k) is None and not retired[k] and world.budget_left(k) >= floor:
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
        retired[k] = retired[k] or arrival.retired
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
        expect(math.isfinite(arrival.energy) and 0.0 <= arrival.reading_energy <= arrival.energy + 1e-12,
               f"arrival energy {arrival.energy} Wh with reading energy {arrival.reading_energy} Wh: not "
               "0 <= reading <= step")
        now = np.array(world.energies, dtype=float) if energetic else energies
        expect(np.all(now >= energies - 1e-12), f"the energies fell from {energies.tolist()} to {now.tolist()} Wh")
        energies = now
        if share.kind == "distance":
            expect(float(np.sum(world.distances)) <= budget + 0.05, f"the rovers drove {np.sum(world.distances):.3f} "
                   f"m of a {budget} m budget")
        else:
            expect(np.all(now <= share.share + 1e-9), f"the rovers drew {np.round(now, 4).tolist()} Wh of "
                   f"{share.share} Wh each")
    expect(arrivals > 0, "no rover arrived anywhere")
    summary = world.physics_summary()
    try:
        json.dumps(summary, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise WorldContractError(f"{where}: physics_summary() is not JSON-ready: {err}") from None
