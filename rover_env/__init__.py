"""The world: the hidden field, the kinematic world and the MuJoCo rover tasks.

Importing it selects MuJoCo's EGL renderer (``MUJOCO_GL=egl``) when no display is set and the
variable is not already chosen; Mesa's software EGL renders on CPU-only machines.
"""

import os
import sys

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

# dm-control loads the GL backend named by MUJOCO_GL on import and fails outright if it cannot.
# The physics needs no GL: on failure, load it without a renderer and keep the error for a
# one-line RenderError when a frame is asked for.
_gl_error = None
try:
    import dm_control._render  # noqa: F401
except Exception as err:  # ImportError, RuntimeError, AttributeError from PyOpenGL
    _gl_error = (os.environ.get("MUJOCO_GL", ""), err)
    for _name in [m for m in sys.modules if m.startswith("dm_control._render")]:
        del sys.modules[_name]
    os.environ["MUJOCO_GL"] = "disable"
    import dm_control._render  # noqa: F401

from .explore_interface import SEGMENT_SAMPLES, World, explore_action_spec, explore_observation_spec
from .fields import Field, FieldError, ScalarField, as_scalar_field, default_field, gaussian_bumps_field, grid_field, load_field
from .kinematic import KinematicExploreEnv, sobol_points
from .rover import SUITE, Drive, Explore, ExploreWorld, ModelError, Physics, load
from .fleet_explore import FleetExplore, FleetPhysics, MujocoFleet
from . import rendering as _rendering

if _gl_error is not None:
    _rendering.GL_STARTUP_ERROR.append(_gl_error)

__all__ = [
    "Drive", "Explore", "ExploreWorld", "FleetExplore", "FleetPhysics", "MujocoFleet", "Field", "FieldError", "as_scalar_field", "KinematicExploreEnv", "ModelError", "Physics", "SUITE", "load", "SEGMENT_SAMPLES", "ScalarField", "default_field",
    "explore_action_spec", "explore_observation_spec", "gaussian_bumps_field", "grid_field",
    "load_field", "sobol_points", "World",
]
