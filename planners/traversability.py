"""Traversability: the tilt a rover's footprint meets along a plan, and the slope limit.

The rover stands on four wheel contacts at ``p +- a u +- b v``: ``p`` its position, ``u`` the
unit heading, ``v`` its left, ``a`` half the wheelbase and ``b`` half the track
(:class:`Footprint`). The least-squares plane through the four ground heights ``h`` there
(front left, front right, rear left, rear right) has the slopes

    tan(pitch) = (h_FL + h_FR - h_RL - h_RR) / (4 a)   (along the heading, up positive)
    tan(roll)  = (h_FL + h_RL - h_FR - h_RR) / (4 b)   (across it, left side up positive)

and the chassis tilts by ``atan(sqrt(tan(pitch)^2 + tan(roll)^2))``: on a plane of gradient
``g``, ``|g|`` whatever the heading; on curved ground (a crater's rim) it depends on the
heading, as a rover's does. A plan meets the :class:`SlopeLimit` when the footprint's tilt is
at most ``max_slope_deg`` less :data:`PLANNING_MARGIN_DEG` at each of :data:`SLOPE_SAMPLES`
points of every segment (its end included), the rover facing along the spline's tangent there;
the margin covers the tilt between the check points and the rover's tracking error, so that
the path it drives keeps within ``max_slope_deg``.

Two allowances, so that a rover can always move: a rover whose start is already steeper than
the limit (at its worst heading: it slid there, or was put there) may cross ground up to that
start's tilt within :data:`ESCAPE_RADIUS` of it; and where the tangent nearly vanishes (a
cusp, where the rover turns in place) the heading is the spline's last direction, which the
sampling carries. Between samples the tilt is not checked. On the shipped crater terrain, of 1,500 random plans
around its craters, a dense check (1,200 points a segment) of the segments whose 48 samples keep
within 18 degrees finds at most 20.04 degrees on a first segment (the one driven, at most
``L_max`` long; at 24 samples: 21.8, 10 of 1,139 above 20) and 19.2 on the longer later ones
(``tests/test_traversability.py`` checks it); the default limit itself keeps a wider margin from
where the MuJoCo rover slides or stalls (``docs/traversability.md``).

The check costs nothing on ground that cannot break the limit: :func:`tilt_bounds` bounds the
footprint's tilt in each cell at any heading, only the check points in cells whose bound passes
the limit are evaluated, and a terrain none of whose cells does is skipped whole
(:meth:`SlopeLimit.binds`): the procedural dunes (12 degrees at most) never bind a 20 degree
limit.

Shapes: positions and directions ``(..., 2)`` metres; tilts ``(...)``; control points
``(..., n + 1, 2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .energy import TerrainGrid

SLOPE_SAMPLES = 48  # footprint checks a segment, at s = 1/48 .. 1
ESCAPE_RADIUS = 1.0  # m: around a start steeper than the limit, ground up to its tilt is allowed
WORST_HEADINGS = 16  # headings in [0, pi) over which the worst tilt at a point is taken
MIN_TANGENT = 1e-9  # m per unit parameter: a shorter tangent keeps the previous direction
MAX_SLOPE_LIMIT_DEG = 90.0  # a limit of 90 degrees forbids nothing
# Plans keep this far inside the limit at their check points: between them (48 a segment) the
# tilt may rise by about a degree, and a MuJoCo rover drives some centimetres off its plan.
PLANNING_MARGIN_DEG = 2.0
# m: the first segment is checked on a lane this far to either side of the spline too. A MuJoCo
# rover tracking a segment leaves it sideways by 0.16 m (median of the steps' largest
# cross-track errors in the energy study), 0.36 m (p90), 0.43 m (p95).
TRACKING_CLEARANCE = 0.4


@dataclass(frozen=True)
class Footprint:
    """Where a rover touches the ground, relative to its position: wheel contacts at
    ``+-half_length`` along the heading and ``+-half_width`` across it, metres."""

    half_length: float
    half_width: float

    def __post_init__(self):
        for name in ("half_length", "half_width"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"footprint {name} must be a finite number > 0 m, got {value!r}")


@dataclass(frozen=True)
class SlopeLimit:
    """The steepest footprint tilt a plan may meet, degrees in ``(0, 90]`` (90: no limit), for
    a rover of ``footprint``."""

    max_slope_deg: float
    footprint: Footprint

    def __post_init__(self):
        value = self.max_slope_deg
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                and 0.0 < value <= MAX_SLOPE_LIMIT_DEG):
            raise ValueError(f"the slope limit must be a number of degrees in (0, {MAX_SLOPE_LIMIT_DEG:g}] "
                             f"({MAX_SLOPE_LIMIT_DEG:g}: no limit), got {value!r}")

    @property
    def tan_limit(self) -> float:
        """``tan`` of what a plan's check points may meet: the limit less
        :data:`PLANNING_MARGIN_DEG`, or half the limit under 4 degrees (inf at 90 degrees)."""
        if self.max_slope_deg >= MAX_SLOPE_LIMIT_DEG:
            return math.inf
        return math.tan(math.radians(max(self.max_slope_deg - PLANNING_MARGIN_DEG, 0.5 * self.max_slope_deg)))

    def binds(self, terrain: TerrainGrid | None) -> bool:
        """Whether some plan on ``terrain`` could break the limit: some cell's
        :func:`tilt_bounds` is above ``tan(limit)`` (see the module docstring)."""
        return terrain is not None and float(tilt_bounds(terrain, self.footprint).max()) > self.tan_limit

    def allowed(self, problem, points) -> np.ndarray:
        """``(...)`` the ``tan(tilt)`` a plan of ``problem`` may meet at ``points (..., 2)``:
        :attr:`tan_limit`, or within :data:`ESCAPE_RADIUS` of a start steeper than that, the
        start's worst tilt (so a rover can always leave where it stands)."""
        points = np.asarray(points, dtype=float)
        allowed = np.full(points.shape[:-1], self.tan_limit)
        if problem.start_tilt > self.tan_limit:
            near = np.hypot(points[..., 0] - problem.start[0], points[..., 1] - problem.start[1]) <= ESCAPE_RADIUS
            allowed[near] = problem.start_tilt
        return allowed

    def worst_tilt(self, terrain: TerrainGrid, positions) -> np.ndarray:
        """``(...)`` the footprint's tangent of tilt at ``positions (..., 2)`` m at its worst
        of :data:`WORST_HEADINGS` headings in ``[0, pi)`` (the tilt at ``theta + pi`` is the
        same): the ground a rover cannot be sure to cross there."""
        return worst_footprint_tilt(terrain, self.footprint, positions)


def footprint_pitch_roll(terrain: TerrainGrid, footprint: Footprint, positions, directions):
    """``(tan_pitch, tan_roll)`` of the plane through the four wheel contacts (module docstring)."""
    positions, directions = np.asarray(positions, dtype=float), np.asarray(directions, dtype=float)
    positions, directions = np.broadcast_arrays(positions, directions)
    px, py, ux, uy = positions[..., 0], positions[..., 1], directions[..., 0], directions[..., 1]
    a, b = footprint.half_length, footprint.half_width
    ax, ay, lx, ly = a * ux, a * uy, -b * uy, b * ux  # half the wheelbase ahead, half the track to the left
    x = np.stack([px + ax + lx, px + ax - lx, px - ax + lx, px - ax - lx])  # FL FR RL RR: one lookup for all four
    y = np.stack([py + ay + ly, py + ay - ly, py - ay + ly, py - ay - ly])
    fl, fr, rl, rr = terrain.height_at_xy(x, y)
    return (fl + fr - rl - rr) / (4.0 * a), (fl + rl - fr - rr) / (4.0 * b)


def footprint_tilt(terrain: TerrainGrid, footprint: Footprint, positions, directions) -> np.ndarray:
    """``(...)`` the footprint's ``tan(tilt) = sqrt(tan^2 pitch + tan^2 roll)``
    (:func:`footprint_pitch_roll`)."""
    pitch, roll = footprint_pitch_roll(terrain, footprint, positions, directions)
    return np.sqrt(pitch * pitch + roll * roll)


def worst_footprint_tilt(terrain: TerrainGrid, footprint: Footprint, positions) -> np.ndarray:
    """``(...)`` the footprint's ``tan(tilt)`` at ``positions (..., 2)``, the worst of
    :data:`WORST_HEADINGS` headings in ``[0, pi)``."""
    positions = np.asarray(positions, dtype=float)
    angles = np.arange(WORST_HEADINGS) * math.pi / WORST_HEADINGS
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (H, 2)
    return footprint_tilt(terrain, footprint, positions[..., None, :], directions).max(axis=-1)


_SAMPLE_BASES: dict = {}  # horizon -> (position rows, tangent rows); ("stacked", horizon) -> both in one


def slope_sample_bases(basis) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (n, S, n + 1), tangents (n, S, n + 1))``: rows mapping control points to
    each segment's positions ``x(s)`` and tangents ``x'(s)`` at ``s = k / S``, ``k = 1..S``
    (``S`` = :data:`SLOPE_SAMPLES`)."""
    if basis.horizon not in _SAMPLE_BASES:
        s = np.arange(1, SLOPE_SAMPLES + 1) / SLOPE_SAMPLES
        positions, tangents = basis.position_basis(s), basis.velocity_basis(s)
        for rows in (positions, tangents):
            rows.setflags(write=False)
        _SAMPLE_BASES[basis.horizon] = (positions, tangents)
    return _SAMPLE_BASES[basis.horizon]


def plan_samples(basis, control, heading: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (..., n S, 2), directions (..., n S, 2))``: the footprint's check points
    along every segment of the splines through ``control (..., n + 1, 2)`` and the unit
    headings there (the tangent's direction; where it is shorter than :data:`MIN_TANGENT`, the
    direction before it, or ``heading`` rad, or +x, at the plan's start)."""
    position_rows, tangent_rows = slope_sample_bases(basis)
    control = np.asarray(control, dtype=float)
    flat = lambda rows: (rows.reshape(-1, rows.shape[-1]) @ control)  # (..., n S, 2)
    positions, tangents = flat(position_rows), flat(tangent_rows)
    speed = np.hypot(tangents[..., 0], tangents[..., 1])
    moving = speed >= MIN_TANGENT
    directions = np.where(moving[..., None], tangents / np.where(moving, speed, 1.0)[..., None], np.nan)
    if not moving.all():  # carry the last direction forward (rare: a cusp sampled exactly, a plan of one point)
        first = np.array([1.0, 0.0]) if heading is None else np.array([math.cos(heading), math.sin(heading)])
        last = np.broadcast_to(first, directions.shape[:-2] + (2,)).copy()
        for k in range(directions.shape[-2]):
            column = directions[..., k, :]
            still = ~moving[..., k]
            column[still] = last[still]
            last = column
    return positions, directions


_TILT_BOUNDS: dict = {}  # (terrain fingerprint, footprint) -> (G_y - 1, G_x - 1) bounds, a few kept


def tilt_bounds(terrain: TerrainGrid, footprint: Footprint) -> np.ndarray:
    """``(G_y - 1, G_x - 1)``: for each cell of ``terrain``, a bound on ``tan`` of the footprint's
    tilt at any point of the cell and any heading. ``tan(pitch) = u . g1`` and ``tan(roll) = v .
    g2``, ``g1`` and ``g2`` means of the surface's gradient along the wheels' lines, so both lie
    in the set of gradients within the footprint's reach (its half-diagonal) of the cell. The
    bilinear surface's gradient there lies in the box of its x-edge and y-edge differences over
    the cells of that reach; with ``c`` the box's centre and ``d`` its half-diagonal,
    ``tan(tilt)^2 <= (|u . c| + d)^2 + (|v . c| + d)^2 <= (|c| + sqrt(2) d)^2``. The bound is the
    smaller of ``|c| + sqrt(2) d`` and ``sqrt(2)`` times the steepest gradient there (both hold;
    the first is the gradient itself on a plane). Beyond the grid the ground is clamped: its
    gradient there has a zero component, which the edge cells' boxes take in. Cells whose bound
    keeps within the limit need no check: the check's answer there is 0 exactly."""
    key = (terrain.fingerprint, footprint)
    if key not in _TILT_BOUNDS:
        h, (dx, dy) = terrain.heights, terrain.spacing
        gx, gy = np.diff(h, axis=1) / dx, np.diff(h, axis=0) / dy  # a cell's x-edges are rows i, i + 1 of gx
        ranges = [np.minimum(gx[:-1], gx[1:]), np.maximum(gx[:-1], gx[1:]),
                  np.minimum(gy[:, :-1], gy[:, 1:]), np.maximum(gy[:, :-1], gy[:, 1:]), terrain.cell_steepest]
        reach = math.hypot(footprint.half_length, footprint.half_width)
        cells_x, cells_y = int(math.ceil(reach / dx)), int(math.ceil(reach / dy))
        shape = ranges[0].shape
        filtered = []
        for k, values in enumerate(ranges):
            padded = np.pad(values, ((cells_y, cells_y), (cells_x, cells_x)), mode="edge")
            ring = np.ones(padded.shape, dtype=bool)
            ring[cells_y:cells_y + shape[0], cells_x:cells_x + shape[1]] = False
            pick = np.minimum if k in (0, 2) else np.maximum
            padded[ring] = pick(padded[ring], 0.0)  # the clamped ground beyond: a component 0
            out = padded[:shape[0], :shape[1]].copy()
            for i in range(2 * cells_y + 1):  # over a box of cells holding the reach
                for j in range(2 * cells_x + 1):
                    pick(out, padded[i:i + shape[0], j:j + shape[1]], out=out)
            filtered.append(out)
        gx_lo, gx_hi, gy_lo, gy_hi, steepest = filtered
        centre = np.hypot(0.5 * (gx_lo + gx_hi), 0.5 * (gy_lo + gy_hi))
        spread = 0.5 * np.hypot(gx_hi - gx_lo, gy_hi - gy_lo)
        bound = np.minimum(centre + math.sqrt(2.0) * spread, math.sqrt(2.0) * steepest)
        bound.setflags(write=False)
        if len(_TILT_BOUNDS) >= 4:
            _TILT_BOUNDS.pop(next(iter(_TILT_BOUNDS)))
        _TILT_BOUNDS[key] = bound
    return _TILT_BOUNDS[key]


def slope_excess(problem, basis, control) -> np.ndarray:
    """``(...,)`` how far the plans through ``control (..., n + 1, 2)`` break ``problem``'s
    slope limit: the sum over the check points of ``max(tan(tilt) - allowed, 0)`` (0: within
    it; :meth:`SlopeLimit.allowed`). The check points: :data:`SLOPE_SAMPLES` a segment on the
    spline, and on the first segment (the one the rover drives next) the same points shifted
    :data:`TRACKING_CLEARANCE` m to either side, facing the same way: the lane a MuJoCo rover
    keeps to while it tracks the segment (which a rover leaving a steep start need not keep to
    within the escape radius). Only the points in cells whose :func:`tilt_bounds` could
    exceed the limit are evaluated; the others' terms are 0 exactly (the sum equals the full
    check's up to rounding)."""
    limit, terrain = problem.slope_limit, problem.terrain
    control = np.asarray(control, dtype=float)
    rows = _stacked_rows(basis)  # the positions of every segment, then the first segment's tangents
    both = rows @ control  # (..., n S + S, 2)
    count = both.shape[-2] - SLOPE_SAMPLES
    positions, first = both[..., :count, :], both[..., count:, :]
    speed = np.sqrt(np.einsum("...i,...i->...", first, first))
    cusp = not np.all(speed >= MIN_TANGENT)
    if cusp:  # a cusp sampled exactly: the direction before it, as plan_samples carries it
        carried = plan_samples(basis, control, problem.heading)[1]
        first = carried[..., :SLOPE_SAMPLES, :]
    else:
        first = first / speed[..., None]
    side = TRACKING_CLEARANCE * np.stack([-first[..., 1], first[..., 0]], axis=-1)
    lane = positions[..., :SLOPE_SAMPLES, :]
    points = np.concatenate([positions, lane + side, lane - side], axis=-2)  # (..., n S + 2 S, 2)
    (x0, y0), (dx, dy) = terrain.origin, terrain.spacing
    bounds = tilt_bounds(terrain, limit.footprint)
    rows_, cols_ = bounds.shape
    j = np.clip((points[..., 0] - x0) * (1.0 / dx), 0.0, cols_ - 1).astype(np.intp)  # floor: non-negative
    i = np.clip((points[..., 1] - y0) * (1.0 / dy), 0.0, rows_ - 1).astype(np.intp)
    steep = bounds.ravel()[i * cols_ + j] > limit.tan_limit
    excess = np.zeros(points.shape[:-1])
    if steep.any():
        where = np.nonzero(steep)
        some = points[where]
        column = where[-1]
        directions = np.empty_like(some)
        on_lane = column >= count
        if on_lane.any():  # a lane point faces as its spline point does
            batch = tuple(w[on_lane] for w in where[:-1])
            directions[on_lane] = first[batch + ((column[on_lane] - count) % SLOPE_SAMPLES,)]
        spline = ~on_lane
        if spline.any():
            spline_where = tuple(w[spline] for w in where)
            if cusp:
                directions[spline] = carried[spline_where]
            else:
                tangent_rows = slope_sample_bases(basis)[1]
                picked = tangent_rows.reshape(-1, tangent_rows.shape[-1])[spline_where[-1]]
                tangents = np.einsum("mk,mkd->md", picked,
                                     control[spline_where[:-1]] if control.ndim > 2 else control[None])
                directions[spline] = tangents / np.sqrt(np.einsum("md,md->m", tangents, tangents))[:, None]
        tilt = footprint_tilt(terrain, limit.footprint, some, directions)
        allowed = limit.allowed(problem, some)
        if problem.start_tilt > limit.tan_limit:  # leaving a steep start: the lane is not held near it
            allowed[on_lane & (allowed > limit.tan_limit)] = np.inf
        excess[where] = np.maximum(tilt - allowed, 0.0)
    return excess.sum(axis=-1)


def _stacked_rows(basis) -> np.ndarray:
    """``(n S + S, n + 1)``: :func:`slope_sample_bases`' position rows, then the first
    segment's tangent rows."""
    key = ("stacked", basis.horizon)
    if key not in _SAMPLE_BASES:
        positions, tangents = slope_sample_bases(basis)
        rows = np.concatenate([positions.reshape(-1, positions.shape[-1]), tangents[0]])
        rows.setflags(write=False)
        _SAMPLE_BASES[key] = rows
    return _SAMPLE_BASES[key]


def polyline_samples(path, spacing: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """``(points (M, 2), directions (M, 2))``: points every ``spacing`` m or less along each edge
    of the polyline ``path (K, 2)`` m longer than 1 nm, its ends included (a vertex comes once
    for each edge it ends, facing along it), and the unit direction of the edge each lies on;
    both empty for a path with no such edge. The ``t`` of an edge of ``m`` pieces are ``k (1 / m)``
    and 1, as ``np.linspace(0, 1, m + 1)`` computes them."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    edges = np.diff(path, axis=0)
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    keep = lengths > 1e-9
    starts, edges, lengths = path[:-1][keep], edges[keep], lengths[keep]
    pieces = np.maximum(np.ceil(lengths / spacing), 1).astype(int)
    edge_of = np.repeat(np.arange(len(edges)), pieces + 1)
    k = np.arange(len(edge_of)) - np.repeat(np.cumsum(pieces + 1) - (pieces + 1), pieces + 1)
    t = k * (1.0 / pieces)[edge_of]
    t[k == pieces[edge_of]] = 1.0
    return starts[edge_of] + t[:, None] * edges[edge_of], (edges / lengths[:, None])[edge_of]


def polyline_tilts(terrain: TerrainGrid, footprint: Footprint, path, spacing: float = 0.05) -> np.ndarray:
    """``(M,)`` the footprint's ``tan(tilt)`` at the :func:`polyline_samples` of the polyline
    ``path (K, 2)`` m, facing along each edge: what a driven path is checked against. A path
    with no edge longer than 1 nm gives the worst tilt at its point."""
    points, directions = polyline_samples(path, spacing)
    if len(points) == 0:
        return worst_footprint_tilt(terrain, footprint, np.asarray(path, dtype=float).reshape(-1, 2)[:1])
    return footprint_tilt(terrain, footprint, points, directions)


def tilt_degrees(tangents) -> np.ndarray:
    """Tilt angles in degrees from their tangents."""
    return np.degrees(np.arctan(np.asarray(tangents, dtype=float)))


__all__ = [
    "ESCAPE_RADIUS", "Footprint", "SLOPE_SAMPLES", "SlopeLimit", "TRACKING_CLEARANCE", "footprint_pitch_roll",
    "footprint_tilt", "plan_samples",
    "polyline_samples", "polyline_tilts", "slope_excess", "slope_sample_bases", "tilt_degrees", "worst_footprint_tilt",
]
