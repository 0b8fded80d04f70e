"""The Husky A200 this testbed models: its geometry and its shipped calibration, the facts every
world, the controller and the planners' footprint read (measured by :mod:`rover_env.skid_steer`,
which writes the shipped files)."""

from __future__ import annotations

import json
from pathlib import Path

TRACK = 0.5708  # m: the wheels' lateral spacing (husky.xml, husky_description)
WHEELBASE = 0.512  # m: front to rear axle (husky.xml, husky_description)
CALIBRATION_FILE = Path(__file__).resolve().parent.parent / "assets" / "husky_calibration.json"
SLOPES_FILE = Path(__file__).resolve().parent.parent / "assets" / "husky_slopes.json"


def shipped_calibration(path: Path = CALIBRATION_FILE) -> dict:
    """The calibration the package ships (written by ``rover-ipp calibrate-rover --write``)."""
    return json.loads(Path(path).read_text())


def shipped_slope_limits(path: Path = SLOPES_FILE) -> dict:
    """The slope measurement the package ships (written by ``rover-ipp slope-limits --write``)."""
    return json.loads(Path(path).read_text())
