"""Where the parts meet: the registries of worlds and fields (objectives and planners are
:mod:`planners`'), and what a *method* is.

* A **world** is a :class:`rover_env.contract.WorldSpec`: its factory, called
  ``factory(field, seed, starts=(K, 2), budget=BudgetShare, <world settings>, **params)``
  (the world settings are those :class:`~evaluation.core.config.EpisodeConfig` declares with
  ``world``: ``num_initial``, ``sensor_noise_std``, ``min_step_length``, ``terrain``; a factory
  that takes the energy keywords ``energy_model``, ``reading_time``, ``reading_power`` is given
  them too, and only such a world runs an energy budget), which
  returns a :class:`rover_env.contract.MissionWorld` of ``K`` rovers; and its declared
  capabilities (``max_rovers``, ``terrain``, ``filmable``, ``domain_problem``). A plug-in's
  entry point names its ``WorldSpec`` (or a bare factory: a lone rover's world with no
  terrain). ``rover_env.check_world(spec, field)`` checks one against the contract.
* A **field** factory is called ``factory(**params)`` and returns a :class:`rover_env.Field`
  (standardised here as the built-in fields are).
* A **method** is what a figure's row is: the objective's name, or, for a planner that scores
  no objective (its spec's ``needs_objective = False``, like the lawnmower), the planner's name.
"""

from __future__ import annotations

from planners import OBJECTIVES, PLANNERS
from planners.registry import ComponentError, Registry
from rover_env.contract import BUDGET_KINDS, WORLD_FACTORY_KEYWORDS, WorldSpec
from rover_env.fields import FieldError, as_scalar_field, default_field, large_site_field, load_field
from rover_env.fleet import MAX_ROVERS
from rover_env.terrain import crater_ice_field, domain_fit_problem


WORLDS = Registry("world", "rover_ipp.worlds", context=WORLD_FACTORY_KEYWORDS, spec_type=WorldSpec)
FIELDS = Registry("field", "rover_ipp.fields")
FIELD_FILE_SUFFIXES = (".json", ".npy")


@WORLDS.register("kinematic", label="kinematic", max_rovers=MAX_ROVERS, budget_kinds=BUDGET_KINDS, terrain=True,
                 default_terrain="flat")
def kinematic_world(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain,
                    energy_model=None, reading_time=0.0, reading_power=0.0):
    """The rovers move exactly along the waypoints: no physics; the speed model's clock (and
    each reading's ``reading_time``); the energy model's energy, climbing ``terrain`` (flat
    unless set: the MuJoCo world's terrains, drawn from the same seed)."""
    from rover_env.fleet import KinematicFleet

    return KinematicFleet(field, starts, budget=budget, num_initial=num_initial, sensor_noise_std=sensor_noise_std,
                          min_step_length=min_step_length, seed=seed, energy_model=energy_model,
                          reading_time=reading_time, reading_power=reading_power, ground=terrain_grid_of(terrain, seed))


def terrain_grid_of(spec, seed: int):
    """The ground ``spec`` names (``procedural``, drawn from the world's ``seed`` as the MuJoCo
    task draws it; ``craters``; a ``.npy`` file) as the planners'
    :class:`~planners.energy.TerrainGrid` on :data:`rover_env.terrain.EXTENT`, or None for
    ``flat``."""
    import numpy as np

    from planners.energy import TerrainGrid
    from rover_env.terrain import EXTENT, terrain_heights

    if spec is None or spec == "flat":
        return None
    return TerrainGrid(terrain_heights(spec, np.random.RandomState(seed)), (EXTENT, EXTENT))


def mujoco_energy_reserve(reading_time: float, reading_power: float) -> float:
    """Wh the MuJoCo world keeps back of each Husky's energy share (a brake from its top speed,
    the control period it may begin in, and the reading): :func:`rover_env.rover.reserve_wh`."""
    from rover_env.rover import reserve_wh  # MuJoCo loads only when an energy budget is checked

    return reserve_wh(float(reading_time), float(reading_power))


@WORLDS.register("mujoco", label="MuJoCo", max_rovers=MAX_ROVERS, terrain=True, filmable=True,
                 domain_problem=domain_fit_problem, budget_kinds=BUDGET_KINDS, energy_reserve=mujoco_energy_reserve)
def mujoco_world(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain,
                 energy_model=None, reading_time=0.0, reading_power=0.0):
    """Skid-steer Huskies in MuJoCo, on ``terrain``, each driven by the heading-and-speed
    controller: the ``explore`` task for one rover, ``fleet_explore`` for a team; the energy
    each draws measured by the physics."""
    from rover_env.contract import LoneWorld
    from rover_env.rover import ExploreWorld, load

    settings = {"field": field, "terrain": terrain, "random": seed, "num_initial": num_initial,
                "sensor_noise_std": sensor_noise_std, "min_step_length": min_step_length,
                "energy_model": energy_model, "reading_time": reading_time, "reading_power": reading_power}
    if len(starts) == 1:
        return LoneWorld(ExploreWorld(load("explore", task_kwargs={**settings, "budget": budget.budget,
                                                                    "budget_kind": budget.kind,
                                                                    "start": starts[0]})))
    from rover_env.fleet_explore import MujocoFleet

    return MujocoFleet(load("fleet_explore", task_kwargs={**settings, "rovers": len(starts), "starts": starts,
                                                          "budget": budget}))


# What each world can do, read from its spec (WorldSpec): one line saying why it cannot, or None.

def terrain_problem(world: str) -> str | None:
    """Why the world called ``world`` takes no ``terrain`` (its spec's ``terrain``), as one
    line; None when it does."""
    if WORLDS.get(world).spec.terrain:
        return None
    grounded = [w for w in WORLDS.names() if WORLDS.get(w).spec.terrain]
    return (f"terrain is a setting of the {' and '.join(grounded) or 'no'} world{'s' if len(grounded) > 1 else ''}; "
            f"the {world} world has no ground to "
            f"set ({'use --world ' + grounded[0] + ' or ' if grounded else ''}leave --terrain out)")


def energy_problem(world: str) -> str | None:
    """Why the world called ``world`` cannot run an energy budget or a reading that takes time
    or power (its spec declares no energy budgets: ``WorldSpec.budget_kinds``), as one line;
    None when it can."""
    if "energy" in WORLDS.get(world).spec.budget_kinds:
        return None
    able = [w for w in WORLDS.names() if "energy" in WORLDS.get(w).spec.budget_kinds]
    return (f"the {world} world measures no energy (it declares no energy budgets): an energy budget, "
            f"--reading-time and --reading-power need the {' or '.join(able) or 'no'} world")


def filming_problem(world: str) -> str | None:
    """Why the world called ``world`` cannot be filmed (its spec's ``filmable``), as one line;
    None when it can."""
    if WORLDS.get(world).spec.filmable:
        return None
    filmable = [w for w in WORLDS.names() if WORLDS.get(w).spec.filmable]
    return (f"the {world} world cannot be filmed (it has no scene to render); a video needs the "
            f"{' or '.join(filmable) or 'no'} world" + (f" (add --world {filmable[0]})" if filmable else ""))


def team_problem(world: str, rovers: int) -> str | None:
    """Why the world called ``world`` cannot hold ``rovers`` rovers (its spec's
    ``max_rovers``), as one line; None when it can."""
    most = WORLDS.get(world).spec.max_rovers
    if rovers <= most:
        return None
    teams = [w for w in WORLDS.names() if WORLDS.get(w).spec.max_rovers >= rovers]
    held = "a lone rover only" if most == 1 else f"at most {most} rovers"
    return (f"the {world} world holds {held}, not {rovers}" +
            (f"; use --world {' or '.join(teams)}" if teams else ""))


FIELDS.register("default", label="default", factory=default_field)
FIELDS.register("crater-ice", label="crater ice", factory=crater_ice_field)
FIELDS.register("large-bumps", label="large site", factory=large_site_field)


def is_field_file(spec: str) -> bool:
    """Whether ``spec`` names a field file (``.json`` bumps, ``.npy`` grid) rather than a
    registered field."""
    return str(spec).endswith(FIELD_FILE_SUFFIXES)


def build_field(spec: str, params: dict | None = None):
    """The :class:`~rover_env.fields.ScalarField` of a registered field's name (with
    ``params``) or of a field file; FieldError with one line when it cannot be built."""
    if is_field_file(spec) or spec is None:
        if params:
            raise FieldError(f"field {spec}: a field file takes no parameters, got {sorted(params)}")
        return load_field(spec)
    try:
        component = FIELDS.get(spec)
    except ComponentError as err:
        raise FieldError(f"{err}; or a .json bump file or a .npy grid") from None
    try:
        field = component.build(params)
    except (ComponentError, FieldError):
        raise
    except Exception as err:  # a plug-in's own failure, as one line
        raise FieldError(f"field {spec}: {type(err).__name__}: {err}") from None
    return as_scalar_field(field, spec)


def method_names() -> list[str]:
    """Every method: the objectives, then the planners that score no objective."""
    return OBJECTIVES.names() + [p for p in PLANNERS.names() if not PLANNERS.get(p).spec.needs_objective]


def method_of(config: dict) -> str:
    """The method of a result's ``config``: its objective, or its objective-free planner."""
    return config.get("objective") or config["planner"]


def method_label(config: dict) -> str:
    """A row label: the method's label, the planner in brackets when it is not DE and the
    method is an objective, the world in square brackets when it is not the kinematic one."""
    objective = config.get("objective")
    label = OBJECTIVES.label(objective) if objective else PLANNERS.label(config["planner"])
    if objective and config.get("planner", "de") != "de":
        label += f" ({config['planner']})"
    if config.get("world", "kinematic") != "kinematic":
        label += f" [{config['world']}]"
    return label


def method_labels_in_order() -> list[str]:
    """The labels of :func:`method_names`, in that order (the figures' and tables' order)."""
    return [method_label({"objective": m, "planner": "de"}) if m in OBJECTIVES.names()
            else method_label({"objective": None, "planner": m}) for m in method_names()]
