"""Procedural Mars terrain for the MuJoCo world's 128 x 128 heightfield.

The heightfield covers world ``x, y in [-3, 23]`` m: the 20 m x 20 m planning domain plus a 3 m
margin. ``heights[i, j]`` (metres) is the ground at ``x = xs[j], y = ys[i]``: rows run along
+y and columns along +x, as MuJoCo lays out ``hfield_data``.

Each episode draws, from the task's random state, a few smooth dunes (sinusoidal ridges of
6-14 m wavelength) and a few craters (bowls of 1.5-3 m radius with raised rims), then scales
the relief so that its steepest slope, measured by finite differences on the grid, is
``MAX_SLOPE_DEG`` = 12 degrees. A Husky climbs that with margin in Mars gravity (the physics
tests drive one up a 12 degree ramp). The lowest point is at height 0 and MuJoCo's
normalised data is ``heights / ELEVATION_RANGE`` (in [0, 1]; the relief never exceeds the
range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fields import bilinear

GRID = 128
EXTENT = (-3.0, 23.0)  # metres, both axes
MARGIN = 3.0  # metres of terrain around the planning area
PLANNING_AREA = ((EXTENT[0] + MARGIN, EXTENT[1] - MARGIN),) * 2  # [[0, 20], [0, 20]] m
ELEVATION_RANGE = 2.0  # metres: hfield size[2]
MAX_SLOPE_DEG = 12.0


def grid_axes() -> tuple[np.ndarray, np.ndarray]:
    """``(xs (128,), ys (128,))`` world coordinates of the heightfield's columns and rows, m."""
    axis = np.linspace(EXTENT[0], EXTENT[1], GRID)
    return axis, axis.copy()


SPACING = (EXTENT[1] - EXTENT[0]) / (GRID - 1)  # metres between grid nodes


def cell_slopes_deg(heights: np.ndarray) -> np.ndarray:
    """``(127, 127)`` each grid cell's steepest slope in degrees: of any triangle the cell can
    be split into. A cell's triangles have gradients made of one x-edge and one y-edge
    difference; the maximum over the four corner pairings bounds both diagonal splits."""
    dx = np.diff(heights, axis=1) / SPACING  # (128, 127): along x, per row
    dy = np.diff(heights, axis=0) / SPACING  # (127, 128): along y, per column
    steepest = np.zeros((GRID - 1, GRID - 1))
    for row in (slice(None, -1), slice(1, None)):
        for col in (slice(None, -1), slice(1, None)):
            steepest = np.maximum(steepest, np.sqrt(dx[row, :] ** 2 + dy[:, col] ** 2))
    return np.degrees(np.arctan(steepest))


def max_slope_deg(heights: np.ndarray) -> float:
    """Steepest slope in degrees of any triangle the grid's cells can be split into."""
    return float(cell_slopes_deg(heights).max())


# Measured (MuJoCo, Mars gravity, wheel-ground friction 1): settled on a 20 degree ramp the
# Husky stays within 0.16 m of where it was put, facing up the slope or across it; on 25
# degrees across the slope it slides 1.4 m, and on a cliff it ends 1.9 m away.
STANDING_SLOPE_DEG = 20.0
FOOTPRINT_RADIUS_M = 0.6  # the chassis' half-diagonal (0.49 x 0.29 m half-sides) and a margin


def start_slope_problem(heights: np.ndarray, start, label: str = "the start") -> str | None:
    """Why a rover cannot start at ``start (2,)`` m on ``heights (128, 128)`` m, or None: the
    steepest cell within :data:`FOOTPRINT_RADIUS_M` of it is steeper than
    :data:`STANDING_SLOPE_DEG`, so the rover would slide or fall away before the mission began."""
    xs, ys = grid_axes()
    cx, cy = np.meshgrid(xs[:-1] + SPACING / 2, ys[:-1] + SPACING / 2)
    start = np.asarray(start, dtype=float)
    under = np.hypot(cx - start[0], cy - start[1]) <= FOOTPRINT_RADIUS_M + SPACING / np.sqrt(2)
    steepest = float(cell_slopes_deg(heights)[under].max())
    if steepest <= STANDING_SLOPE_DEG:
        return None
    return (f"the ground under {label} {start.tolist()} m slopes {steepest:.0f} degrees (its steepest within "
            f"{FOOTPRINT_RADIUS_M} m); a rover stands on at most {STANDING_SLOPE_DEG:g}: choose another start "
            "or terrain")


def procedural_heights(random: np.random.RandomState, num_dunes: int = 3,
                       num_craters: int = 3) -> np.ndarray:
    """``(128, 128)`` heights in metres: dunes and craters, slope-bounded, minimum at 0."""
    xs, ys = grid_axes()
    gx, gy = np.meshgrid(xs, ys)
    heights = np.zeros_like(gx)
    for _ in range(num_dunes):
        angle = random.uniform(0.0, math.pi)
        wavelength = random.uniform(6.0, 14.0)
        along = gx * math.cos(angle) + gy * math.sin(angle)
        heights += random.uniform(0.5, 1.0) * np.sin(2 * math.pi * along / wavelength + random.uniform(0, 2 * math.pi))
    for _ in range(num_craters):
        cx, cy = random.uniform(0.0, 20.0, size=2)
        radius = random.uniform(1.5, 3.0)
        depth = random.uniform(0.5, 1.0)
        r = np.hypot(gx - cx, gy - cy) / radius
        heights += depth * (-np.clip(1.0 - r**2, 0.0, None) + 0.35 * np.exp(-((r - 1.0) / 0.3) ** 2))
    return bounded(heights, MAX_SLOPE_DEG)


def bounded(heights: np.ndarray, slope_deg: float) -> np.ndarray:
    """``heights`` rescaled to steepest slope ``slope_deg`` (never steeper), shifted to min 0."""
    heights = heights - heights.min()
    steepest = max_slope_deg(heights)
    if steepest > 0.0:
        heights = heights * (math.tan(math.radians(slope_deg)) / math.tan(math.radians(steepest)))
    if heights.max() > ELEVATION_RANGE:
        heights = heights * (ELEVATION_RANGE / heights.max())
    return heights


def ramp_heights(slope_deg: float, start_x: float = 8.0) -> np.ndarray:
    """A ramp rising along +x at ``slope_deg`` from ``x = start_x``: flat before it, a plateau
    at the elevation range after it."""
    xs, ys = grid_axes()
    profile = np.clip((xs - start_x) * math.tan(math.radians(slope_deg)), 0.0, ELEVATION_RANGE)
    return np.broadcast_to(profile, (GRID, GRID)).copy()


# The crater terrain: a Mars-like plain of low swells with craters whose inner walls reach
# 25-35 degrees at the rim, ejecta around them and a few boulders. One layout a seed; the
# ``craters`` terrain is seed CRATER_SEED's, and the ``crater-ice`` field lives in its floors.
CRATER_SEED = 0
LAYOUT_RESTART = 2000  # draws after which a layout starts over (its first craters may leave no room)
CRATER_COUNT = 4
CRATER_RADII = (2.6, 3.6)  # m: the rim crest's radius
CRATER_WALL_DEG = (26.0, 31.0)  # the inner wall's steepest slope, half way down it
BREACH_HALF_WIDTH = 0.5  # rad: each crater's wall is breached, gently, over about +-30 degrees of one bearing
CRATER_FLOOR = 0.55  # of the radius: the flat floor; the wall falls from the rim to it as a smoothstep
BREACH_RUN = 0.9  # of the radius: the breach's ramp runs from the rim over this far, straight
CRATER_RIM_SHARE = 0.35  # of the wall's drop, the part the rim stands above the plain
CRATER_CLEAR_OF_CENTRE = 2.5  # m: every rim keeps this far from the domain's centre (the default start)
BOULDERS = (6, 10)  # how many, at least and at most
BOULDER_SIZES = (0.25, 0.4)  # m: a boulder's Gaussian sigma; its height gives it a 20-30 degree flank


@dataclass(frozen=True)
class Crater:
    """One crater: its centre (x, y) m, rim radius m, the depth of its floor below the plain
    m, the height of its rim above it m, and the bearing of its breach (rad): a sector of the
    wall degraded to a straight ramp from rim to floor, about 12 degrees, the one way in."""

    centre: tuple[float, float]
    radius: float
    depth: float
    rim: float
    breach: float  # rad: the bearing from the centre of the wall's gentle sector (a way in)


def crater_layout(seed: int = CRATER_SEED) -> tuple[Crater, ...]:
    """:data:`CRATER_COUNT` craters drawn from ``seed``: centres in the planning area, rims at
    least 1.5 m inside it, apart from each other by 2 m and clear of its centre by
    :data:`CRATER_CLEAR_OF_CENTRE`; each inner wall's steepest slope (at the rim) uniform in
    :data:`CRATER_WALL_DEG`, which sets its depth: the smoothstep's steepest slope is ``1.5
    (rim + depth) / ((1 - CRATER_FLOOR) R)``."""
    random = np.random.RandomState(seed)
    (x0, x1), _ = PLANNING_AREA
    centre_of_area = np.array([(x0 + x1) / 2] * 2)
    craters: list[Crater] = []
    draws = 0
    while len(craters) < CRATER_COUNT:
        if draws == LAYOUT_RESTART:  # the craters placed leave no room: start over (same stream)
            craters, draws = [], 0
        draws += 1
        radius = random.uniform(*CRATER_RADII)
        centre = random.uniform(x0 + radius + 1.5, x1 - radius - 1.5, size=2)
        if np.linalg.norm(centre - centre_of_area) < radius + CRATER_CLEAR_OF_CENTRE:
            continue
        if any(np.linalg.norm(centre - np.array(c.centre)) < radius + c.radius + 2.0 for c in craters):
            continue
        drop = math.tan(math.radians(random.uniform(*CRATER_WALL_DEG))) * (1 - CRATER_FLOOR) * radius / 1.5
        craters.append(Crater((float(centre[0]), float(centre[1])), float(radius),
                              float(drop * (1 - CRATER_RIM_SHARE)), float(drop * CRATER_RIM_SHARE),
                              float(random.uniform(-math.pi, math.pi))))
    return tuple(craters)


def crater_heights(seed: int = CRATER_SEED) -> np.ndarray:
    """``(128, 128)`` heights in metres of the crater terrain of ``seed``
    (:func:`crater_layout`), minimum at 0: low swells (under 4 degrees), each crater's bowl inside
    its rim (``r`` the distance over its radius: a flat floor to :data:`CRATER_FLOOR`, then a
    smoothstep wall up to the rim) and
    an outer flank falling from the rim over half a radius, a breach (the wall blended into a
    straight ramp over about +-30 degrees of one bearing), ejecta (a rough blanket out to two
    radii) and 6-10 boulders on the plain."""
    random = np.random.RandomState(seed + 1_000_003)  # its own stream: the layout is the layout's
    xs, ys = grid_axes()
    gx, gy = np.meshgrid(xs, ys)
    heights = np.zeros_like(gx)
    for _ in range(2):  # swells
        angle, wavelength = random.uniform(0.0, math.pi), random.uniform(12.0, 20.0)
        along = gx * math.cos(angle) + gy * math.sin(angle)
        heights += 0.15 * np.sin(2 * math.pi * along / wavelength + random.uniform(0, 2 * math.pi))
    coarse = random.uniform(-1.0, 1.0, size=(27, 27))  # ejecta roughness, a 1 m lattice
    roughness = bilinear(coarse, (EXTENT[0], EXTENT[0]), (1.0, 1.0), np.stack([gx, gy], axis=-1))
    for crater in crater_layout(seed):
        r = np.hypot(gx - crater.centre[0], gy - crater.centre[1]) / crater.radius
        wall = np.clip((r - CRATER_FLOOR) / (1.0 - CRATER_FLOOR), 0.0, 1.0)
        bowl = crater.rim - (crater.rim + crater.depth) * (1.0 - wall * wall * (3.0 - 2.0 * wall))
        ramp = crater.rim - (crater.rim + crater.depth) * np.clip((1.0 - r) / BREACH_RUN, 0.0, 1.0)
        bearing = np.arctan2(gy - crater.centre[1], gx - crater.centre[0]) - crater.breach
        sector = np.exp(-((np.arctan2(np.sin(bearing), np.cos(bearing)) / BREACH_HALF_WIDTH) ** 2))
        bowl = (1.0 - sector) * bowl + sector * ramp
        flank = crater.rim * np.exp(-(((r - 1.0) / 0.5) ** 2))
        heights += np.where(r <= 1.0, bowl, flank)
        heights += 0.04 * roughness * np.clip(2.0 - r, 0.0, 1.0) * (r > 1.0)
    craters = crater_layout(seed)
    for _ in range(random.randint(BOULDERS[0], BOULDERS[1] + 1)):
        sigma = random.uniform(*BOULDER_SIZES)
        centre = random.uniform(1.0, 19.0, size=2)
        slope = math.tan(math.radians(random.uniform(20.0, 30.0)))
        if any(np.linalg.norm(centre - np.array(c.centre)) < c.radius + 1.5 for c in craters) or \
                np.linalg.norm(centre - 10.0) < 2.0:
            continue  # boulders lie on the plain, not on a crater's wall nor at the default start
        heights += slope * sigma * math.sqrt(math.e) * np.exp(
            -((gx - centre[0]) ** 2 + (gy - centre[1]) ** 2) / (2 * sigma**2))
    return heights - heights.min()


def crater_ice_bumps(seed: int = CRATER_SEED) -> list[dict]:
    """The ``crater-ice`` field's Gaussian bumps (:func:`rover_env.fields.gaussian_bumps_field`
    form): water ice in each crater's cold floor (``sigma`` 0.35 of its radius, heights 1.0,
    0.75, 0.55, 0.4 in the layout's order, so the maximum sits in the first crater's floor),
    and a broad, faint frost on the plain (height 0.25, ``sigma`` 4 m) far from them all and
    at least 5 m from the area's centre (the default start)."""
    craters = crater_layout(seed)
    bumps = [{"center": list(c.centre), "sigma": 0.35 * c.radius, "height": h}
             for c, h in zip(craters, (1.0, 0.75, 0.55, 0.4))]
    (x0, x1), (y0, y1) = PLANNING_AREA
    candidates = np.stack(np.meshgrid(np.linspace(x0 + 3, x1 - 3, 15), np.linspace(y0 + 3, y1 - 3, 15)), -1).reshape(-1, 2)
    gaps = np.min([np.linalg.norm(candidates - np.array(c.centre), axis=1) - c.radius for c in craters], axis=0)
    gaps[np.linalg.norm(candidates - [(x0 + x1) / 2, (y0 + y1) / 2], axis=1) < 5.0] = -np.inf  # not at the start
    bumps.append({"center": candidates[int(np.argmax(gaps))].tolist(), "sigma": 4.0, "height": 0.25})
    return bumps


def crater_ice_field():
    """The ``crater-ice`` field on ``[[0, 20], [0, 20]]`` m: :func:`crater_ice_bumps`, which
    live with the ``craters`` terrain (the information is behind its slopes)."""
    from .fields import DEFAULT_DOMAIN, gaussian_bumps_field

    return gaussian_bumps_field(DEFAULT_DOMAIN, crater_ice_bumps(), description="crater-ice")


TERRAIN_KINDS = ("procedural", "craters", "flat")


def terrain_heights(spec, random: np.random.RandomState) -> np.ndarray:
    """Heights for ``spec``: ``"procedural"`` (drawn from ``random``), ``"craters"``
    (:func:`crater_heights`), ``"flat"``, a ``.npy`` path or a ``(128, 128)`` array, metres."""
    if isinstance(spec, (str, Path)):
        if spec == "procedural":
            return procedural_heights(random)
        if spec == "craters":
            return crater_heights()
        if spec == "flat":
            return np.zeros((GRID, GRID))
        return load_terrain_file(spec)
    return np.asarray(spec, dtype=float)


def domain_fit_problem(domain, terrain: str | None = None) -> str | None:
    """Why a terrain cannot hold a field on ``domain`` (``[[x0, x1], [y0, y1]]`` m), or None:
    the 128 x 128 heightfield (0.20 m a cell) covers the planning area [[0, 20], [0, 20]] m plus
    a 3 m margin, and the field's domain must lie inside that planning area. ``terrain``: the
    terrain's name in the message (None: the MuJoCo world's, whatever it is)."""
    domain = np.asarray(domain, dtype=float)
    area = np.asarray(PLANNING_AREA)
    if np.all(domain[:, 0] >= area[:, 0]) and np.all(domain[:, 1] <= area[:, 1]):
        return None
    whose = "the mujoco world's terrain" if terrain is None else f"the {Path(str(terrain)).name} terrain"
    instead = "use the kinematic world" if terrain is None else "use the flat terrain"
    return (f"{whose} (128 x 128 cells of {SPACING:.2f} m) holds field domains inside "
            f"{area.tolist()} m (plus a {MARGIN:g} m margin); this field's domain is {domain.tolist()} m: "
            f"{instead}, or a field inside that area")


class TerrainError(ValueError):
    """A terrain specification that cannot be used; the message says what is allowed."""


def check_terrain_spec(spec: str) -> str:
    """``spec`` if it names a terrain (``procedural``, ``craters``, ``flat`` or a ``.npy`` file of
    ``(128, 128)`` heights in ``[0, ELEVATION_RANGE]`` m), else a one-line TerrainError."""
    if spec not in TERRAIN_KINDS:
        load_terrain_file(spec)
    return spec


def load_terrain_file(path) -> np.ndarray:
    """``(128, 128)`` heights in metres from a ``.npy`` file (rows along +y), or TerrainError."""
    allowed = f"'procedural', 'craters', 'flat' or a .npy file of {GRID} x {GRID} heights in [0, {ELEVATION_RANGE}] m"
    if not str(path).endswith(".npy"):
        raise TerrainError(f"terrain {path!s}: expected {allowed}")
    try:
        heights = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise TerrainError(f"terrain {path!s}: cannot read it ({type(err).__name__}); expected {allowed}") from None
    real = np.issubdtype(heights.dtype, np.integer) or np.issubdtype(heights.dtype, np.floating)
    if heights.shape != (GRID, GRID):
        why = f"its shape is {heights.shape}"
    elif not real or heights.dtype == bool:
        why = f"its dtype is {heights.dtype}, not real numbers"
    elif not np.all(np.isfinite(heights)):
        why = "it holds NaN or infinite heights"
    elif heights.min() < 0.0 or heights.max() > ELEVATION_RANGE:
        why = f"its heights span [{heights.min():.3g}, {heights.max():.3g}] m"
    else:
        return heights.astype(float)
    raise TerrainError(f"terrain {path!s}: {why}; expected {allowed}")


def height_at(heights: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Ground height at world ``points: (..., 2)`` by bilinear interpolation, metres."""
    return bilinear(heights, (EXTENT[0], EXTENT[0]), (SPACING, SPACING), points)


def albedo_texture(size: int = 512, seed: int = 7) -> np.ndarray:
    """``(size, size, 3)`` uint8 Mars-like albedo: multi-octave value noise mapped from dark
    basalt to bright dust, with fine speckle. Procedural (fixed seed), nothing downloaded."""
    random = np.random.RandomState(seed)
    noise = np.zeros((size, size))
    for octave, weight in ((4, 1.0), (8, 0.5), (16, 0.3), (32, 0.2), (64, 0.12)):
        coarse = random.uniform(-1.0, 1.0, size=(octave + 1, octave + 1))
        axis = np.linspace(0.0, octave, size)
        noise += weight * bilinear(coarse, (0.0, 0.0), (1.0, 1.0), np.stack(np.meshgrid(axis, axis), axis=-1))
    noise = (noise - noise.min()) / (noise.max() - noise.min())
    noise = np.clip(0.75 * noise + 0.25 * random.uniform(0.0, 1.0, size=(size, size)) ** 2, 0.0, 1.0)
    dark, bright = np.array([0.36, 0.2, 0.13]), np.array([0.86, 0.56, 0.36])
    rgb = dark + noise[..., None] * (bright - dark)
    return (255.0 * rgb).astype(np.uint8)
