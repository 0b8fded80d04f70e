"""The slope map: the ground a rover may not cross, drawn under the paths of figures and videos.

A point is *forbidden* when the rover's footprint there (:data:`evaluation.core.planning.HUSKY_FOOTPRINT`,
its four wheel contacts) tilts by more than the slope limit at its worst heading
(:func:`planners.traversability.worst_footprint_tilt`): the ground a plan may not be sure to
cross. A run without a limit (``max_slope`` 90) is shown the ground steeper than the default
limit (:data:`evaluation.core.config.DEFAULT_MAX_SLOPE_DEG`) instead, labelled as such: the
studies compare such a limit-free run against the limited one. Flat ground has no map.

The footprint spans about 0.4 m each way, so on a crater's wall the forbidden band lies inside
the rim (where the ground's own slope is steepest, the outer wheels already stand on the rim's
crest), and it is narrower than the ground's steepest cells.

Shapes: a map's grid ``xs (R,)``, ``ys (R,)`` metres; its tilts and mask ``(R, R)``, rows along +y
(``imshow(..., origin="lower", extent=map.extent)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.energy import TerrainGrid
from planners.traversability import MAX_SLOPE_LIMIT_DEG, tilt_degrees, worst_footprint_tilt
from rover_env.terrain import TERRAIN_KINDS

from ..core.components import terrain_grid_of
from ..core.inputs import recorded_file_problem
from ..core.settings import DEFAULT_MAX_SLOPE_DEG
from ..core.mission import episode_seeds
from ..core.planning import HUSKY_FOOTPRINT

SLOPE_MAP_RESOLUTION = 200  # grid points a side (0.1 m on the 20 m domain, half the terrain's 0.2 m cells)
FORBIDDEN_RGBA = (0.86, 0.08, 0.08, 0.45)  # the overlay's red, semi-transparent
FORBIDDEN_EDGE = "#8b0000"  # its outline, dark red
SLOPE_CONTOUR_STEP_DEG = 10.0  # the faint slope contours: every 10 degrees of footprint tilt


@dataclass(frozen=True)
class SlopeMap:
    """The footprint's worst-heading tilt on a grid over a field's domain, and what is forbidden.

    Attributes:
        xs, ys: ``(R,)`` the grid's axes, metres.
        tilt_deg: ``(R, R)`` the footprint's tilt at its worst heading, degrees; rows along +y.
        limit_deg: the tilt above which ground is forbidden, degrees.
        limited: whether the run had that limit; False when it had none and ``limit_deg`` is the
            default limit, shown for comparison.
    """

    xs: np.ndarray
    ys: np.ndarray
    tilt_deg: np.ndarray
    limit_deg: float
    limited: bool

    @property
    def forbidden(self) -> np.ndarray:
        """``(R, R)`` bool: the footprint tilts by more than ``limit_deg`` at its worst heading."""
        return self.tilt_deg > self.limit_deg

    @property
    def any_forbidden(self) -> bool:
        """Whether any grid point is forbidden (else a figure draws nothing)."""
        return bool(self.forbidden.any())

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, x1, y0, y1)`` metres, as ``imshow`` takes it."""
        return float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1])

    @property
    def label(self) -> str:
        """The legend's words: ``steeper than 20°``, and for a limit-free run that this is the
        default limit, not the run's."""
        steeper = f"steeper than {self.limit_deg:g}°"
        return steeper if self.limited else f"{steeper} (the default limit; this run had none)"


def slope_map(terrain: TerrainGrid | None, max_slope_deg: float, domain,
              resolution: int = SLOPE_MAP_RESOLUTION) -> SlopeMap | None:
    """The :class:`SlopeMap` of ``terrain`` on ``resolution x resolution`` points spanning
    ``domain`` (``[[x0, x1], [y0, y1]]`` m) for a limit of ``max_slope_deg`` degrees (90: no
    limit, and the default limit is shown), or None on flat ground (``terrain`` None, or every
    height equal)."""
    if not (isinstance(max_slope_deg, (int, float)) and math.isfinite(max_slope_deg)
            and 0.0 < max_slope_deg <= MAX_SLOPE_LIMIT_DEG):
        raise ValueError(f"max_slope must be a number of degrees in (0, {MAX_SLOPE_LIMIT_DEG:g}], got {max_slope_deg!r}")
    if not isinstance(resolution, int) or resolution < 2:
        raise ValueError(f"slope map resolution must be an integer >= 2 points a side, got {resolution!r}")
    if terrain is None or np.ptp(terrain.heights) == 0.0:
        return None
    (x0, x1), (y0, y1) = np.asarray(domain, dtype=float)
    xs, ys = np.linspace(x0, x1, resolution), np.linspace(y0, y1, resolution)
    points = np.stack(np.meshgrid(xs, ys), axis=-1)  # (R, R, 2), rows along +y
    tilt = tilt_degrees(worst_footprint_tilt(terrain, HUSKY_FOOTPRINT, points))
    limited = max_slope_deg < MAX_SLOPE_LIMIT_DEG
    return SlopeMap(xs, ys, tilt, float(max_slope_deg if limited else DEFAULT_MAX_SLOPE_DEG), limited)


def config_terrain(config: dict) -> TerrainGrid | None:
    """The ground a result's ``config`` ran on, as a :class:`~planners.energy.TerrainGrid`
    (its ``terrain``: ``procedural`` drawn, as the worlds draw it, from the world's seed that
    the episode's ``seed`` gives (:func:`evaluation.core.mission.episode_seeds`), ``craters``, or
    a ``.npy`` file; on ``rover_env.terrain.EXTENT`` both ways), or None: flat, or a config
    without a terrain (an older version's). A terrain file that cannot be read raises
    TerrainError (one line)."""
    return terrain_grid_of(config.get("terrain"), episode_seeds(config["seed"])[0])


def terrain_file_problem(result: dict) -> str | None:
    """Why a result's terrain file cannot be trusted now (``"no such file"``, ``"its content
    changed since the run"``), or None (a named terrain, or the file still has the recorded
    sha256): the slope map is drawn from it, as the field is (``plots.field_problem``)."""
    spec = result["config"].get("terrain")
    return None if spec is None or spec in TERRAIN_KINDS else recorded_file_problem(result, "terrain")


def result_slope_map(result: dict, domain, resolution: int = SLOPE_MAP_RESOLUTION) -> SlopeMap | None:
    """:func:`slope_map` of the terrain and ``max_slope`` a result's config records (None: flat
    ground; a config without ``max_slope`` had the default limit)."""
    config = result["config"]
    return slope_map(config_terrain(config), float(config.get("max_slope", DEFAULT_MAX_SLOPE_DEG)), domain, resolution)


def draw_slope_map(ax, slope: SlopeMap | None, contours: bool = True, contour_colour: str = "0.35"):
    """Draw the forbidden ground of ``slope`` on ``ax`` (a semi-transparent red image of its
    extent outlined in dark red, under the lines drawn on it) and, if ``contours``, faint contours of the footprint's
    tilt every :data:`SLOPE_CONTOUR_STEP_DEG` degrees; nothing where there is no forbidden
    ground. Returns the legend's handle (a red patch labelled :attr:`SlopeMap.label`), or None."""
    from matplotlib.patches import Patch

    if slope is None or not slope.any_forbidden:
        return None
    overlay = np.zeros(slope.forbidden.shape + (4,))
    overlay[slope.forbidden] = FORBIDDEN_RGBA
    ax.imshow(overlay, origin="lower", extent=slope.extent, interpolation="nearest", zorder=1.5)
    ax.contour(slope.xs, slope.ys, slope.tilt_deg, levels=[slope.limit_deg], colors=[FORBIDDEN_EDGE],
               linewidths=0.6, zorder=1.6)  # its edge, legible over any colour map
    if contours:
        levels = np.arange(SLOPE_CONTOUR_STEP_DEG, slope.tilt_deg.max(), SLOPE_CONTOUR_STEP_DEG)
        if len(levels):
            ax.contour(slope.xs, slope.ys, slope.tilt_deg, levels=levels, colors=contour_colour,
                       linewidths=0.4, alpha=0.5, zorder=1.6)
    return Patch(facecolor=FORBIDDEN_RGBA, edgecolor=FORBIDDEN_EDGE, label=slope.label)


__all__ = ["SlopeMap", "slope_map", "config_terrain", "result_slope_map", "terrain_file_problem", "draw_slope_map"]
