"""The planner's energy model: the predicted electrical energy of one drive segment, Wh.

``E = c . f + e_r``: ``c`` the coefficients (Wh per unit) of the features ``f`` of
:data:`ENERGY_FEATURES` and ``e_r`` the energy of the reading taken at the segment's end.

* ``segments`` (1): one start and stop a segment.
* ``length`` (m): the path's length.
* ``turning`` (rad): the total absolute change of the path's heading, with the turn from the
  rover's yaw ``heading`` to the path's first direction (none with ``heading=None``); a
  skid-steer rover scrubs its tyres through every radian.
* ``climb``, ``descent`` (m): the summed rises and falls of the ground along the path
  (:class:`TerrainGrid`; both 0 without one).

Two forms of the same features:

* :meth:`EnergyModel.polyline_features`, of a walked polyline (the kinematic world's truth and
  the calibration's regressors): exact ``|.|`` and ``max(., 0)``. Edges shorter than
  :data:`MIN_EDGE` are skipped; each edge's heights are sampled at half the grid's spacing.
* :meth:`EnergyModel.spline_features`, of every segment of a batch of spline plans (what the
  planners predict and CasADi writes symbolically, to the same numbers): ``length`` is the
  spline's arc length (:meth:`planners.paths.SplineBasis.segment_lengths`); ``turning`` sums
  the angles between the tangents ``x'(s)`` at :data:`TURNING_INTERVALS` + 1 equally spaced
  parameters ``s`` of each segment (and, on the first, the angle from ``heading`` to
  ``x'(0)``); ``climb`` and ``descent`` sum the height steps between :data:`HEIGHT_INTERVALS`
  + 1 equally spaced parameters. The angles between consecutive tangents are exact as long as
  the heading turns one way, by less than pi, between two samples, so a near-cusp (the speed
  nearly 0, the heading turning through ~pi in a sliver of the parameter) is still counted as
  the ~pi it is. A Gauss-Legendre rule on the curvature ``|x' x x''| / |x'|^2`` is not: its
  integrand is then a spike narrower than the nodes' spacing (on 300 random plans, 16 nodes
  miss the turning by up to 45 rad, the tangent angles by at most 3e-3 rad), and an optimiser
  would find the plans whose turns it misses.

The spline form is smooth so that CasADi's derivatives are exact and its numbers equal numpy's:
``|a| ~ a tanh(a / TURN_EPS)`` for every angle (0 at 0, never above ``|a|``, below it by at
most ``0.28 TURN_EPS``, and by under ``1e-4 |a|`` once ``|a| > 5 TURN_EPS``) and ``max(d, 0)
~ (d + sqrt(d^2 + HEIGHT_EPS^2)) / 2`` for every height step (never below ``max(d, 0)``, above
it by at most ``HEIGHT_EPS / 2``: at most ``HEIGHT_INTERVALS * HEIGHT_EPS / 2`` = 0.8 mm of
climb a segment on level ground).

Shapes: ``control (..., n + 1, 2)`` metres; spline features ``(..., n, 5)``; energies Wh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

ENERGY_FEATURES = ("segments", "length", "turning", "climb", "descent")  # units: 1, m, rad, m, m
FEATURE_UNITS = ("1", "m", "rad", "m", "m")
SEGMENTS, LENGTH, TURNING, CLIMB, DESCENT = range(len(ENERGY_FEATURES))

TURNING_INTERVALS = 16  # tangent samples a spline segment, less one
HEIGHT_INTERVALS = 16  # height samples a spline segment, less one
TURN_EPS = 1e-3  # rad: the smooth |angle|'s scale
HEIGHT_EPS = 1e-4  # m: the smooth max(height step, 0)'s scale
MIN_EDGE = 1e-9  # m: polyline edges shorter than this have no heading and are skipped

# The planners' reserve on the predicted energy: a plan is feasible when
# sum_i E_i (1 + ENERGY_RESERVE) <= the energy left, so no plan counts on the last 9% of it.
# The prediction's error (a median 15% a segment on the calibrated rover, both ways) is what it
# covers, summed over a plan's n segments, where errors partly cancel; only the first segment is driven
# before the next plan checks again, and the world's own hard stop, not this reserve, is what
# keeps the measured energy within the budget.
ENERGY_RESERVE = 0.10


def smooth_abs(values, eps: float = TURN_EPS):
    """``values * tanh(values / eps)``: a smooth ``|values|``, 0 at 0, within ``0.28 eps`` below."""
    return values * np.tanh(values / eps)


def smooth_positive(values, eps: float = HEIGHT_EPS):
    """``(values + sqrt(values^2 + eps^2)) / 2``: a smooth ``max(values, 0)``, at most ``eps / 2`` above."""
    return 0.5 * (values + np.sqrt(values * values + eps * eps))


def _angle_between(a: np.ndarray, b: np.ndarray, no_direction: float = 0.0) -> np.ndarray:
    """``(...)`` the signed angle from vectors ``a (..., 2)`` to ``b (..., 2)`` in ``(-pi, pi]``,
    rad: ``atan2(a x b, a . b + no_direction)``. A small ``no_direction`` leaves every angle
    between vectors whose product of lengths is well above it as it is, and makes the angle of
    vanishing vectors (a spline plan shrunk to a point, whose tangents are rounding noise) 0."""
    return np.arctan2(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
                      a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + no_direction)


def _problem(where: str, why: str) -> ValueError:
    return ValueError(f"{where}: {why}")


@dataclass(frozen=True, eq=False)
class TerrainGrid:
    """The ground heights a planner may use: a grid, interpolated bilinearly.

    Attributes:
        heights: ``(G_y, G_x)`` metres; ``heights[i, j]`` is the ground at ``x = x0 + j (x1 -
            x0) / (G_x - 1)``, ``y = y0 + i (y1 - y0) / (G_y - 1)``: rows along +y, columns
            along +x (``rover_env.terrain``'s layout). At least 2 x 2, finite.
        extent: ``((x0, x1), (y0, y1))`` metres of the grid's outer nodes (MuJoCo: ``(-3,
            23)`` both). Points outside are clamped to the grid's edge.
    """

    heights: np.ndarray
    extent: tuple

    def __post_init__(self):
        heights = np.array(self.heights, dtype=float)
        if heights.ndim != 2 or min(heights.shape) < 2:
            raise _problem("terrain", f"heights must be a (G_y, G_x) grid with G >= 2, got shape {heights.shape}")
        if not np.all(np.isfinite(heights)):
            raise _problem("terrain", "heights must be finite")
        extent = np.asarray(self.extent, dtype=float)
        if extent.shape != (2, 2) or not np.all(np.isfinite(extent)) or np.any(extent[:, 1] <= extent[:, 0]):
            raise _problem("terrain", f"extent must be ((x0, x1), (y0, y1)) with x0 < x1 and y0 < y1, "
                                      f"got {self.extent!r}")
        heights.setflags(write=False)
        object.__setattr__(self, "heights", heights)
        object.__setattr__(self, "extent", tuple(tuple(float(v) for v in axis) for axis in extent))

    @property
    def origin(self) -> tuple[float, float]:
        """``(x0, y0)`` metres: the node ``heights[0, 0]``."""
        return self.extent[0][0], self.extent[1][0]

    @property
    def spacing(self) -> tuple[float, float]:
        """``(dx, dy)`` metres between grid nodes."""
        (x0, x1), (y0, y1) = self.extent
        return (x1 - x0) / (self.heights.shape[1] - 1), (y1 - y0) / (self.heights.shape[0] - 1)

    def height_at(self, points) -> np.ndarray:
        """``(...)`` the ground at ``points (..., 2)`` metres, bilinear, metres (the same
        arithmetic as ``rover_env.fields.bilinear``, so the same numbers as the world's)."""
        points = np.asarray(points, dtype=float)
        return self.height_at_xy(points[..., 0], points[..., 1])

    def height_at_xy(self, x, y) -> np.ndarray:
        """``(...)`` :meth:`height_at` of the points ``(x, y)``, given as two arrays of one shape."""
        values, (x0, y0), (dx, dy) = self.heights, self.origin, self.spacing
        rows, cols = values.shape
        u = np.clip((x - x0) / dx, 0.0, cols - 1)
        v = np.clip((y - y0) / dy, 0.0, rows - 1)
        j = np.minimum(np.floor(u).astype(int), cols - 2)
        i = np.minimum(np.floor(v).astype(int), rows - 2)
        fu, fv = u - j, v - i
        flat, corner = values.ravel(), i * cols + j  # values[i, j], gathered from the flat grid
        return (flat[corner] * (1 - fu) * (1 - fv) + flat[corner + 1] * fu * (1 - fv)
                + flat[corner + cols] * (1 - fu) * fv + flat[corner + cols + 1] * fu * fv)

    @cached_property
    def cell_steepest(self) -> np.ndarray:
        """``(G_y - 1, G_x - 1)``: each cell's steepest gradient ``|grad h|`` of the bilinear
        surface (m per m). Within a cell the gradient is affine in each coordinate, so its
        largest norm is at a corner: one x-edge and one y-edge difference."""
        h, (dx, dy) = self.heights, self.spacing
        gx, gy = np.diff(h, axis=1) / dx, np.diff(h, axis=0) / dy  # (G_y, G_x - 1), (G_y - 1, G_x)
        steepest = np.max([np.hypot(gx[a:gx.shape[0] - 1 + a], gy[:, b:gy.shape[1] - 1 + b])
                           for a in (0, 1) for b in (0, 1)], axis=0)
        steepest.setflags(write=False)
        return steepest

    @cached_property
    def max_slope(self) -> float:
        """The steepest gradient ``|grad h|`` of the bilinear surface (m per m): its Lipschitz
        constant, so ``|h(a) - h(b)| <= max_slope |a - b|`` (the largest :attr:`cell_steepest`)."""
        return float(self.cell_steepest.max())

    @cached_property
    def fingerprint(self) -> tuple:
        """A hashable key equal for equal grids (shape, extent and every height's bits)."""
        return (self.heights.shape, self.extent, hash(self.heights.tobytes()))


def _finite_nonnegative(value, what: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise _problem("energy model", f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(number) or number < 0.0:
        raise _problem("energy model", f"{what} must be finite and >= 0, got {value!r}")
    return number


@dataclass(frozen=True)
class EnergyModel:
    """Predicted electrical energy of one drive segment, Wh:
    ``E = coefficients . features + reading_energy`` (the reading at the segment's end).

    Attributes:
        coefficients: Wh per unit of each :data:`ENERGY_FEATURES` entry (Wh, Wh/m, Wh/rad,
            Wh/m, Wh/m); all finite and >= 0, the per-metre one > 0 (a rover that drove for
            free would have no energy budget to plan).
        reading_energy: Wh a reading (``reading_time * (reading_power + avionics) / 3600``).
    """

    coefficients: tuple[float, ...]
    reading_energy: float = 0.0
    _array: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        values = self.coefficients
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) != len(ENERGY_FEATURES):
            raise _problem("energy model", f"coefficients must be {len(ENERGY_FEATURES)} numbers, one per feature "
                                           f"({', '.join(ENERGY_FEATURES)}), got {values!r}")
        coefficients = tuple(_finite_nonnegative(v, f"the {name} coefficient")
                             for v, name in zip(values, ENERGY_FEATURES))
        if coefficients[LENGTH] <= 0.0:
            raise _problem("energy model", f"the length coefficient must be > 0 Wh/m, got {values[LENGTH]!r}")
        object.__setattr__(self, "coefficients", coefficients)
        object.__setattr__(self, "reading_energy", _finite_nonnegative(self.reading_energy, "reading_energy (Wh)"))
        array = np.array(coefficients)
        array.setflags(write=False)
        object.__setattr__(self, "_array", array)

    # ------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """``{"features": [...], "coefficients": [...], "reading_energy": Wh}``, JSON-ready."""
        return {"features": list(ENERGY_FEATURES), "coefficients": list(self.coefficients),
                "reading_energy": self.reading_energy}

    @classmethod
    def from_dict(cls, data: dict) -> "EnergyModel":
        """The model :meth:`to_dict` wrote. ``features``, if given, must be
        :data:`ENERGY_FEATURES` in order; unknown keys are refused (a one-line ValueError)."""
        if not isinstance(data, dict):
            raise _problem("energy model", f"expected a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - {"features", "coefficients", "reading_energy"})
        if unknown:
            raise _problem("energy model", f"unknown keys {', '.join(map(str, unknown))}; expected features, "
                                           "coefficients, reading_energy")
        if "coefficients" not in data:
            raise _problem("energy model", "coefficients missing")
        features = data.get("features", list(ENERGY_FEATURES))
        if isinstance(features, str) or list(features) != list(ENERGY_FEATURES):
            raise _problem("energy model", f"features must be {', '.join(ENERGY_FEATURES)}, got {features!r}")
        coefficients = data["coefficients"]
        if isinstance(coefficients, (list, tuple)):
            coefficients = tuple(coefficients)
        return cls(coefficients, data.get("reading_energy", 0.0))

    # ------------------------------------------------------------------------------------
    def polyline_features(self, path, heading: float | None, terrain: TerrainGrid | None = None) -> np.ndarray:
        """``(5,)`` the features of the polyline ``path (M, 2)`` metres driven from yaw
        ``heading`` (rad; None: no initial turn) on ``terrain`` (None: flat), exactly.

        ``segments`` is 1 if the path moves at all (an edge of at least :data:`MIN_EDGE`),
        else 0. ``turning``: the angles between consecutive edges (shorter ones skipped) and
        from ``heading`` to the first edge. ``climb``/``descent``: the height steps between
        points every half grid spacing along each edge (its ends included).
        """
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        edges = np.diff(path, axis=0)
        edge_lengths = np.hypot(edges[:, 0], edges[:, 1])
        kept = edges[edge_lengths >= MIN_EDGE]
        features = np.zeros(len(ENERGY_FEATURES))
        if len(kept) == 0:
            return features
        features[SEGMENTS] = 1.0
        features[LENGTH] = edge_lengths.sum()
        turning = np.abs(_angle_between(kept[:-1], kept[1:])).sum()
        if heading is not None:
            turning += abs(float(_angle_between(np.array([math.cos(heading), math.sin(heading)]), kept[0])))
        features[TURNING] = turning
        if terrain is not None:
            step = 0.5 * min(terrain.spacing)
            pieces = np.maximum(np.ceil(edge_lengths / step).astype(int), 1)  # (M - 1,)
            edge_of = np.repeat(np.arange(len(edges)), pieces)
            fraction = (np.arange(len(edge_of)) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / pieces[edge_of]
            points = np.vstack([path[:-1][edge_of] + fraction[:, None] * edges[edge_of], path[-1:]])
            steps = np.diff(terrain.height_at(points))
            features[CLIMB] = np.maximum(steps, 0.0).sum()
            features[DESCENT] = np.maximum(-steps, 0.0).sum()
        return features

    def path_energy(self, path, heading: float | None, terrain: TerrainGrid | None = None) -> float:
        """Wh to drive the polyline ``path (M, 2)`` from yaw ``heading`` and take the reading
        at its end: :meth:`polyline_features` priced, plus ``reading_energy``."""
        return float(self._array @ self.polyline_features(path, heading, terrain)) + self.reading_energy

    # ------------------------------------------------------------------------------------
    def spline_features(self, basis, control, heading: float | None, terrain: TerrainGrid | None = None,
                        lengths: np.ndarray | None = None) -> np.ndarray:
        """``(..., n, 5)`` the features of every segment of the splines through ``control
        (..., n + 1, 2)`` metres (``basis`` a :class:`planners.paths.SplineBasis`), the first
        segment turning from ``heading`` (rad; None: no initial turn), on ``terrain`` (None:
        flat); see the module docstring. ``lengths (..., n)``: the segments' arc lengths if
        already computed (``basis.segment_lengths(control)``)."""
        control = np.asarray(control, dtype=float)
        if lengths is None:
            lengths = basis.segment_lengths(control)
        features = np.zeros(lengths.shape + (len(ENERGY_FEATURES),))
        features[..., SEGMENTS] = 1.0
        features[..., LENGTH] = lengths
        features[..., TURNING] = self._spline_turning(basis, control, heading)
        if terrain is not None:
            climb, descent = self._spline_climb(basis, control, terrain)
            features[..., CLIMB], features[..., DESCENT] = climb, descent
        return features

    def segment_energies(self, basis, control, heading: float | None, terrain: TerrainGrid | None = None,
                         lengths: np.ndarray | None = None) -> np.ndarray:
        """``(..., n)`` Wh: each segment's :meth:`spline_features` priced, plus its reading."""
        return self.spline_features(basis, control, heading, terrain, lengths) @ self._array + self.reading_energy

    @staticmethod
    def _spline_turning(basis, control, heading) -> np.ndarray:
        """``(..., n)`` rad: smooth absolute angles between consecutive tangent samples, and
        on the first segment from ``heading`` to ``x'(0)``. A tangent shorter than
        :data:`MIN_EDGE` (m per unit parameter) has next to no direction: its angles are
        ``atan2(cross, dot + MIN_EDGE^2)`` (from the unit heading, ``dot + MIN_EDGE``)."""
        tangents = tangent_samples(basis, control)  # (..., n, K + 1, 2)
        turning = smooth_abs(_angle_between(tangents[..., :-1, :], tangents[..., 1:, :], MIN_EDGE**2)).sum(axis=-1)
        if heading is not None:
            towards = np.array([math.cos(heading), math.sin(heading)])
            turning[..., 0] += smooth_abs(_angle_between(towards, tangents[..., 0, 0, :], MIN_EDGE))
        return turning

    @staticmethod
    def _spline_climb(basis, control, terrain: TerrainGrid) -> tuple[np.ndarray, np.ndarray]:
        """``(climb (..., n), descent (..., n))`` m: smooth sums of the height steps between
        the :data:`HEIGHT_INTERVALS` + 1 samples of each segment."""
        rows = height_sample_basis(basis)  # (n, S, n + 1)
        positions = (rows.reshape(-1, rows.shape[-1]) @ control).reshape(control.shape[:-2] + rows.shape[:2] + (2,))
        heights = terrain.height_at(positions)
        steps = np.diff(heights, axis=-1)
        # sum smooth_positive(+-d) = (sum sqrt(d^2 + eps^2) +- sum d) / 2, and sum d telescopes
        travel = np.sqrt(steps * steps + HEIGHT_EPS * HEIGHT_EPS).sum(axis=-1)
        net = heights[..., -1] - heights[..., 0]
        return 0.5 * (travel + net), 0.5 * (travel - net)

    # ------------------------------------------------------------------------------------
    @property
    def fixed_energy(self) -> float:
        """Wh every segment costs whatever its shape: its start and stop and its reading."""
        return self.coefficients[SEGMENTS] + self.reading_energy

    def floor(self, min_segment_length: float) -> float:
        """Wh of a straight ``min_segment_length``-metre segment on the flat, no turn, and its
        reading: the objective's floor, as ``delta`` is per metre."""
        return self.fixed_energy + self.coefficients[LENGTH] * min_segment_length

    def least_plan(self, min_segment_length: float, horizon: int) -> float:
        """Wh the cheapest plan of ``horizon`` segments needs: a straight
        ``min_segment_length``-metre first segment on the flat and ``horizon - 1`` more that go
        nowhere, each with its start, stop and reading, and the planner's margin
        (:data:`ENERGY_RESERVE`). With less left no plan is feasible."""
        return (self.floor(min_segment_length) + (horizon - 1) * self.fixed_energy) * (1.0 + ENERGY_RESERVE)

    def reach(self, energy_wh: float) -> float:
        """The longest segment (m) that ``energy_wh`` pays for: every other feature costs 0 or
        more, so ``(energy - fixed_energy) / per-metre coefficient``, at least 0."""
        return max(energy_wh - self.fixed_energy, 0.0) / self.coefficients[LENGTH]


def tangent_samples(basis, control) -> np.ndarray:
    """``(..., n, TURNING_INTERVALS + 1, 2)``: ``x'(s)`` of every segment at ``s = k / K``."""
    rows = tangent_sample_basis(basis)  # (n, K + 1, n + 1)
    control = np.asarray(control, dtype=float)
    return (rows.reshape(-1, rows.shape[-1]) @ control).reshape(control.shape[:-2] + rows.shape[:2] + (2,))


_SAMPLE_BASES: dict = {}  # (kind, horizon) -> rows; the spline's matrices depend on its horizon alone


def tangent_sample_basis(basis) -> np.ndarray:
    """``(n, TURNING_INTERVALS + 1, n + 1)``: rows mapping control points to each segment's
    tangents ``x'(s) = b_0 + b_1 s + b_2 s^2`` at ``s = k / TURNING_INTERVALS``."""
    key = ("tangent", basis.horizon)
    if key not in _SAMPLE_BASES:
        _SAMPLE_BASES[key] = _read_only(basis.velocity_basis(np.linspace(0.0, 1.0, TURNING_INTERVALS + 1)))
    return _SAMPLE_BASES[key]


def height_sample_basis(basis) -> np.ndarray:
    """``(n, HEIGHT_INTERVALS + 1, n + 1)``: rows mapping control points to each segment's
    height samples (at ``s = k / HEIGHT_INTERVALS``)."""
    key = ("height", basis.horizon)
    if key not in _SAMPLE_BASES:
        _SAMPLE_BASES[key] = _read_only(basis.position_basis(np.linspace(0.0, 1.0, HEIGHT_INTERVALS + 1)))
    return _SAMPLE_BASES[key]


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


__all__ = [
    "ENERGY_FEATURES", "ENERGY_RESERVE", "EnergyModel", "TerrainGrid", "smooth_abs", "smooth_positive",
    "tangent_samples", "tangent_sample_basis", "height_sample_basis",
]
