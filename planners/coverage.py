"""The lawnmower Coverage baseline: a fixed boustrophedon route, sampled every step.

Rows run along x at ``y = y_min + margin + k * spacing`` (``k = 0, 1, ...`` while inside
``y_max - margin``), alternating direction, between ``x_min + margin`` and ``x_max - margin``
(2 m margin, 1.5 m row spacing: 11 rows of 16 m on the default domain). The rover first drives
from its start to the row corner nearest to it (corners within 1 cm of the nearest are tied; a
tie goes to the lower left, then the upper left, lower right, upper right), then follows the
rows; after the last row it turns back along the rows, as often as the budget lasts (a domain
narrower than two margins gets one row along its middle). Each step advances ``min(L_max, B - l)`` metres along the route
and measures where it stops, so Coverage samples every 5 m of route (the same per-step cap as
every other method); it uses no objective and no optimiser.

With a binding slope limit (:attr:`~planners.paths.PlanningProblem.slope_binds`) the route is
terrain-blind but the rover is not: a step stops where its piece of route first meets ground
steeper than the limit (:func:`traversable_prefix`, checked every 5 cm as a world checks a
driven path), and once the rover stands within ``delta`` of such ground on its route the plan
is infeasible: the mission then stops the rover (no traversable plan).
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np

from .paths import densify_polyline, polyline_length, resample_polyline
from .registry import Param
from .result import PLANNERS, PlanResult
from .trajectory import TrajectoryScorer


CORNER_TIE_M = 0.01  # first corners this close to the nearest one are tied (1 cm: far above any last bit)
# The mirror images of the rows, in the order that breaks a tie: (sx, sy) flips x and y; the
# rows as built start at the lower-left corner (x_min + margin, y_min + margin), so a tie goes to
# the lower left, then the upper left, the lower right and the upper right.
MIRROR_ORDER = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def lawnmower_waypoints(domain: np.ndarray, margin: float = 2.0, spacing: float = 1.5) -> np.ndarray:
    """``(2 * rows, 2)`` row end points of the boustrophedon, metres."""
    (x0, x1), (y0, y1) = np.asarray(domain, dtype=float)
    rows = np.arange(y0 + margin, y1 - margin + 1e-9, spacing)
    if len(rows) == 0:  # a domain narrower than two margins: one row along its middle
        rows = np.array([0.5 * (y0 + y1)])
    if x1 - x0 <= 2 * margin:
        margin = 0.25 * (x1 - x0)
    points = []
    for k, y in enumerate(rows):
        xs = (x0 + margin, x1 - margin) if k % 2 == 0 else (x1 - margin, x0 + margin)
        points += [(xs[0], y), (xs[1], y)]
    return np.array(points)


@PLANNERS.register("coverage", label="Coverage", needs_objective=False)
class CoveragePlanner:
    """Follows :func:`lawnmower_waypoints`; keeps its own cursor along the route. Scores
    nothing: the method is called ``coverage``, whatever the objective."""

    def __init__(self, margin: Annotated[float, Param("distance of the rows from the domain's edge, m", ge=0)] = 2.0,
                 spacing: Annotated[float, Param("distance between rows, m", gt=0)] = 1.5):
        self.margin = margin
        self.spacing = spacing
        self._route: np.ndarray | None = None
        self._cursor = 0.0

    def reset(self) -> None:
        self._route, self._cursor = None, 0.0

    def _build_route(self, domain: np.ndarray, start: np.ndarray) -> np.ndarray:
        """The route from ``start``: the mirror image of the rows whose first corner is nearest,
        corners within :data:`CORNER_TIE_M` of the nearest counting as tied (from the centre of
        a square domain all four are equally near, and a MuJoCo rover settles a few ulps off
        it); a tie goes to the first in :data:`MIRROR_ORDER`."""
        rows = lawnmower_waypoints(domain, self.margin, self.spacing)
        (x0, x1), (y0, y1) = np.asarray(domain, dtype=float)
        variants = [rows * [sx, sy] + [x0 + x1 if sx < 0 else 0.0, y0 + y1 if sy < 0 else 0.0]
                    for sx, sy in MIRROR_ORDER]
        distances = [float(np.linalg.norm(r[0] - start)) for r in variants]
        nearest = min(distances)
        rows = next(r for r, d in zip(variants, distances) if d <= nearest + CORNER_TIE_M)
        self._rows = rows
        return np.vstack([start, rows])

    def plan(self, scorer: TrajectoryScorer, rng: np.random.Generator) -> PlanResult:
        t0 = time.perf_counter()
        problem = scorer.problem
        if self._route is None:
            self._route = self._build_route(problem.domain, problem.start)
            self._cursor = 0.0
        step = problem.first_segment_reach  # min(L_max, B - l), in metres with an energy budget too
        segment = self._route_piece(self._cursor, self._cursor + step)
        segment[0] = problem.start  # start from where the rover really is
        feasible, message = True, "lawnmower"
        if problem.slope_binds:
            whole = polyline_length(segment)
            segment, feasible = traversable_prefix(problem, segment)
            step -= whole - polyline_length(segment)  # the route resumes where the rover stops short
            if not feasible:
                message = "lawnmower: its route meets ground steeper than the slope limit"
        self._cursor += step
        return PlanResult(
            via_points=segment[[-1]].repeat(problem.horizon, axis=0),
            first_segment=_as_waypoints(segment, problem.segment_samples),
            score=float("nan"), feasible=feasible, nfev=0,
            time_s=time.perf_counter() - t0, message=message,
        )

    def _route_piece(self, a: float, b: float) -> np.ndarray:
        cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._route, axis=0), axis=1))])
        while cumulative[-1] < b and len(self._rows) > 1:  # past the last row: back along the rows
            self._rows = self._rows[::-1]
            self._route = np.vstack([self._route, self._rows[1:]])
            cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._route, axis=0), axis=1))])
        route = self._route
        b = min(b, cumulative[-1])
        inside = (cumulative > a) & (cumulative < b)
        ends = [np.array([np.interp(t, cumulative, route[:, d]) for d in range(2)]) for t in (a, b)]
        return np.vstack([ends[0], route[inside], ends[1]])


def traversable_prefix(problem, segment: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(prefix (M, 2), feasible)``: the polyline ``segment (K, 2)`` m up to the first of its
    :func:`~planners.traversability.polyline_samples` (every 5 cm, facing along it, as a driven
    path is checked) where the footprint's tilt breaks ``problem``'s slope limit (the start's
    own tilt allowed within the escape radius, as for every plan), and whether that prefix is
    at least ``delta`` long (a step worth driving)."""
    from .traversability import footprint_tilt, polyline_samples

    limit = problem.slope_limit
    points, directions = polyline_samples(segment)
    if len(points) == 0:
        return np.asarray(segment, dtype=float)[:1].repeat(2, axis=0), False
    bad = np.flatnonzero(footprint_tilt(problem.terrain, limit.footprint, points, directions)
                         > limit.allowed(problem, points))
    if len(bad) == 0:
        return segment, True
    prefix = points[: max(int(bad[0]), 1)]
    if len(prefix) < 2:
        prefix = points[:1].repeat(2, axis=0)
    return prefix, polyline_length(prefix) >= problem.min_segment_length


def _as_waypoints(segment: np.ndarray, num: int) -> np.ndarray:
    """``(num, 2)`` waypoints tracing ``segment``: every vertex kept when they fit, else points
    equally spaced along it (only with a step longer than ~15 rows, where corners get cut)."""
    return densify_polyline(segment, num) if len(segment) <= num else resample_polyline(segment, num)


__all__ = ["CoveragePlanner", "lawnmower_waypoints"]
