"""The world: the hidden field, the kinematic world and (later) the MuJoCo rover tasks."""

from .explore_interface import SEGMENT_SAMPLES, explore_action_spec, explore_observation_spec
from .fields import FieldError, ScalarField, default_field, gaussian_bumps_field, grid_field, load_field
from .kinematic import KinematicExploreEnv, sobol_points

__all__ = [
    "FieldError", "KinematicExploreEnv", "SEGMENT_SAMPLES", "ScalarField", "default_field",
    "explore_action_spec", "explore_observation_spec", "gaussian_bumps_field", "grid_field",
    "load_field", "sobol_points",
]
