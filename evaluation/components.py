"""Where the parts meet: the registries of worlds and fields (objectives and planners are
:mod:`planners`'), and what a *method* is.

* A **world** factory is called ``factory(field, seed, budget=..., start=..., num_initial=...,
  sensor_noise_std=..., min_step_length=..., terrain=..., **params)`` and returns a
  :class:`rover_env.World`. Optional attributes: ``has_terrain`` (it takes ``--terrain``),
  ``filmable`` (it has an ``environment`` to film), ``domain_problem(domain) -> str | None``
  (why it cannot hold a field's domain) and ``fleet(field, seed, starts=..., budget=...,
  sharing=..., num_initial=..., sensor_noise_std=..., min_step_length=..., **params)`` (and
  ``terrain=...`` for a world with terrain; ``params`` the world's own, as its factory takes
  them), a factory of its :class:`rover_env.fleet.FleetWorld` for teams of rovers.
* A **field** factory is called ``factory(**params)`` and returns a :class:`rover_env.Field`
  (standardised here as the built-in fields are).
* A **method** is what a figure's row is: the objective's name, or, for a planner that scores
  no objective (``needs_objective = False``, like the lawnmower), the planner's name.
"""

from __future__ import annotations

from planners import OBJECTIVES, PLANNERS, needs_objective
from planners.registry import ComponentError, Registry
from rover_env.fields import FieldError, as_scalar_field, default_field, load_field
from rover_env.terrain import domain_fit_problem

WORLD_CONTEXT = ("field", "seed", "budget", "start", "num_initial", "sensor_noise_std", "min_step_length",
                 "terrain")
WORLDS = Registry("world", "rover_ipp.worlds", context=WORLD_CONTEXT)
FIELDS = Registry("field", "rover_ipp.fields")
FIELD_FILE_SUFFIXES = (".json", ".npy")


@WORLDS.register("kinematic", label="kinematic")
def kinematic_world(field, seed, *, budget, start, num_initial, sensor_noise_std, min_step_length,
                    terrain="procedural"):
    """The rover moves exactly along the waypoints: no physics; the speed model's clock."""
    from rover_env.kinematic import KinematicExploreEnv

    return KinematicExploreEnv(field, budget=budget, start=start, num_initial=num_initial,
                               sensor_noise_std=sensor_noise_std, min_step_length=min_step_length, seed=seed)


@WORLDS.register("mujoco", label="MuJoCo")
def mujoco_world(field, seed, *, budget, start, num_initial, sensor_noise_std, min_step_length,
                 terrain="procedural"):
    """The skid-steer rover in MuJoCo, on ``terrain``, driven by the heading-and-speed controller."""
    from rover_env.rover import ExploreWorld, load

    environment = load("explore", task_kwargs={
        "field": field, "terrain": terrain, "random": seed, "budget": budget, "start": start,
        "num_initial": num_initial, "sensor_noise_std": sensor_noise_std, "min_step_length": min_step_length})
    return ExploreWorld(environment)


def kinematic_fleet(field, seed, *, starts, budget, sharing, num_initial, sensor_noise_std, min_step_length):
    """A team in the kinematic world, timed by the MuJoCo rover's speed model."""
    from rover_env.fleet import KinematicFleet

    return KinematicFleet(field, starts, budget=budget, sharing=sharing, num_initial=num_initial,
                          sensor_noise_std=sensor_noise_std, min_step_length=min_step_length, seed=seed)


def mujoco_fleet(field, seed, *, starts, budget, sharing, num_initial, sensor_noise_std, min_step_length,
                 terrain="procedural"):
    """A team of Huskies in MuJoCo (the ``fleet_explore`` task), on ``terrain``."""
    from rover_env.fleet_explore import MujocoFleet
    from rover_env.rover import load

    environment = load("fleet_explore", task_kwargs={
        "field": field, "terrain": terrain, "random": seed, "rovers": len(starts), "starts": starts,
        "budget": budget, "sharing": sharing, "num_initial": num_initial, "sensor_noise_std": sensor_noise_std,
        "min_step_length": min_step_length})
    return MujocoFleet(environment)


kinematic_world.has_terrain, kinematic_world.filmable = False, False
kinematic_world.fleet = kinematic_fleet
mujoco_world.has_terrain, mujoco_world.filmable = True, True
mujoco_world.domain_problem = domain_fit_problem
mujoco_world.fleet = mujoco_fleet

FIELDS.register("default", label="default", factory=default_field)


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
    return OBJECTIVES.names() + [p for p in PLANNERS.names() if not needs_objective(PLANNERS.get(p).factory)]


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
