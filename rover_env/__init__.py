"""The world: the hidden field, the kinematic world and the MuJoCo rover tasks.

Importing the package is cheap: each name below loads its module on first use (PEP 562), so
a command that only parses its arguments never loads MuJoCo. The first module that loads
dm-control selects MuJoCo's EGL renderer (``MUJOCO_GL=egl``) when no display is set and the
variable is not already chosen (:mod:`rover_env._gl`); Mesa's software EGL renders on CPU-only
machines.
"""

import importlib

_WHERE = {  # public name -> the module that defines it
    **dict.fromkeys(("SEGMENT_SAMPLES", "World", "explore_action_spec", "explore_observation_spec"),
                    "explore_interface"),
    **dict.fromkeys(("Field", "FieldError", "ScalarField", "as_scalar_field", "default_field",
                     "gaussian_bumps_field", "grid_field", "load_field"), "fields"),
    "KinematicExploreEnv": "kinematic",
    **dict.fromkeys(("SENSOR_NOISE_STD", "drive_time", "sobol_points", "walk_polyline"), "motion"),
    **dict.fromkeys(("TRACK", "WHEELBASE", "shipped_calibration", "shipped_slope_limits"), "husky"),
    **dict.fromkeys(("Arrival", "BUDGET_KINDS", "BudgetShare", "LoneWorld", "MissionWorld", "WorldContractError",
                     "WorldSpec", "check_world"), "contract"),
    **dict.fromkeys(("BATTERY_WH", "DriveTrain", "EnergyReserve", "HUSKY_DRIVETRAIN"), "energy"),
    "KinematicFleet": "fleet",
    **dict.fromkeys(("SUITE", "Drive", "Explore", "ExploreWorld", "ModelError", "Physics", "load"), "rover"),
    **dict.fromkeys(("FleetExplore", "FleetPhysics", "MujocoFleet"), "fleet_explore"),
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    """PEP 562: load ``name``'s module on first use, and keep the name here."""
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    return globals()[name]


__dir__ = lambda: sorted({*globals(), *__all__})  # noqa: E731  (the lazy names too)
