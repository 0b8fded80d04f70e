"""The world: the hidden field, the kinematic world and the MuJoCo rover tasks.

Importing it selects MuJoCo's EGL renderer (``MUJOCO_GL=egl``) when no display is set and the
variable is not already chosen; Mesa's software EGL renders on CPU-only machines.
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from .explore_interface import SEGMENT_SAMPLES, explore_action_spec, explore_observation_spec
from .fields import FieldError, ScalarField, default_field, gaussian_bumps_field, grid_field, load_field
from .kinematic import KinematicExploreEnv, sobol_points
from .rover import SUITE, Drive, Explore, ModelError, Physics, load

__all__ = [
    "Drive", "Explore", "FieldError", "KinematicExploreEnv", "ModelError", "Physics", "SUITE", "load", "SEGMENT_SAMPLES", "ScalarField", "default_field",
    "explore_action_spec", "explore_observation_spec", "gaussian_bumps_field", "grid_field",
    "load_field", "sobol_points",
]
