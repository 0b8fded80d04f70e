"""Episode videos: the rover driving in MuJoCo beside the planner's live belief.

Each frame is the 3-D view (:class:`rover_env.rendering.ExploreVideo`: the chase or top-down
camera, the trail, the readings, the planned path in orange) and, to its right, a belief panel:
the GP posterior mean over the domain, the readings, the planned path through the via-points
(the fantasy path), the driven trail, the rover, and a bar of the budget spent. A team's video
draws every rover, its trail and its fantasy path in the rover's colour, in both views, over
the one shared belief; its default camera is the top-down one, which sees the whole team. Ground
steeper than the slope limit (:mod:`evaluation.reports.slope_map`, computed once an episode) is
red under the paths, as in the run figure. The panel is
drawn by matplotlib once per reading; between readings only the rover and the newest trail are
stamped onto it, so a frame costs little more than the 3-D render.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rover_env.cameras import CAMERAS, VIDEO_FPS, WORLD_XML, offscreen_size

VIDEO_CAMERAS = (*CAMERAS, "both")


@dataclass(frozen=True)
class VideoOptions:
    """How to film an episode.

    Attributes:
        path: the mp4 file to write.
        camera: ``top_down``, ``chase`` or ``both`` (side by side).
        timelapse: one frame per ``timelapse`` control periods (25 Hz), played at 25 frames/s,
            so the clip runs about ``timelapse`` times faster than the mission (a reading adds
            one frame).
        width, height: pixels of each camera view, multiples of 16 from 64 to the offscreen
            framebuffer's size (``<visual><global offwidth offheight>`` of
            ``assets/mars_world.xml``: 1280 x 960); the belief panel is ``height`` square.
        still: if set, the last frame is also saved here as PNG.
    """

    path: Path
    camera: str = "chase"
    timelapse: int = 24
    width: int = 640
    height: int = 480
    still: Path | None = None

    def validate(self) -> "VideoOptions":
        from ..core.config import ConfigError  # the CLI's parser reads this module's cameras

        if self.camera not in VIDEO_CAMERAS:
            raise ConfigError(f"unknown camera {self.camera!r}; allowed: {', '.join(VIDEO_CAMERAS)}")
        if not isinstance(self.timelapse, int) or self.timelapse < 1:
            raise ConfigError(f"timelapse must be an integer >= 1 (control periods per frame), got {self.timelapse}")
        limits = offscreen_size()
        for name, limit in zip(("width", "height"), limits):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 64 <= value <= limit or value % 16:
                raise ConfigError(f"video {name} must be a multiple of 16 from 64 to {limit} pixels (the offscreen "
                                  f"framebuffer of {WORLD_XML.name} is {limits[0]} x {limits[1]}), got {value}")
        if Path(self.path).suffix != ".mp4":
            raise ConfigError(f"video path must end in .mp4, got {self.path}")
        for path in (self.path, self.still):
            if path is not None and Path(path).is_dir():
                raise ConfigError(f"video output {path} is a directory; give a file path")
        if self.still is not None and Path(self.still).suffix != ".png":
            raise ConfigError(f"still frame path must end in .png, got {self.still}")
        return self


class BeliefPanel:
    """A ``size x size`` RGB image of the belief, redrawn by :meth:`update`, stamped per frame.

    Args:
        grid_x, grid_y: ``(R,)`` axes of the mean grid, metres; value_range: colour limits.
        rovers: how many rovers' trails, plans and markers; one rover's are white, orange and
            red, a team's in each rover's colour (:data:`rover_env.fleet.ROVER_COLOURS`).
        slope: the forbidden ground (:class:`~evaluation.reports.slope_map.SlopeMap`, or None),
            drawn once in red under the paths and named in the title's second line; nothing
            where it has none.
    """

    def __init__(self, grid_x: np.ndarray, grid_y: np.ndarray, value_range: tuple[float, float],
                 size: int, budget: float, rovers: int = 1, unit: str = "m", slope=None):
        import matplotlib  # the panel's drawing loads matplotlib (Agg), not the video options

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from rover_env.fleet import ROVER_COLOURS

        self.size, self.budget, self.unit = size, budget, unit  # unit: the budget's, m or Wh
        dpi = 100
        self.figure = plt.figure(figsize=(size / dpi, size / dpi), dpi=dpi)
        self.axes = self.figure.add_axes((0.11, 0.13, 0.78, 0.76))
        extent = (grid_x[0], grid_x[-1], grid_y[0], grid_y[-1])
        self.image = self.axes.imshow(np.zeros((len(grid_y), len(grid_x))), origin="lower",
                                      extent=extent, cmap="viridis", vmin=value_range[0],
                                      vmax=value_range[1], interpolation="bilinear")
        if rovers == 1:
            trail_colours, plan_colours, self.marker_colours = ["white"], ["#ff7300"], [(230, 20, 20)]
        else:
            plan_colours = [ROVER_COLOURS[k] for k in range(rovers)]
            trail_colours = [tuple(0.5 + 0.5 * c for c in colour) for colour in plan_colours]
            self.marker_colours = [tuple(int(round(255 * c)) for c in colour) for colour in plan_colours]
        self.trail_colours = [tuple(int(round(255 * c)) for c in matplotlib.colors.to_rgb(t)) for t in trail_colours]
        self.trail_lines = [self.axes.plot([], [], color=c, lw=1.0, alpha=0.9)[0] for c in trail_colours]
        self.plan_lines = [self.axes.plot([], [], color=c, lw=2.0)[0] for c in plan_colours]
        self.samples = self.axes.scatter([], [], s=9, c="black", edgecolors="white", linewidths=0.5)
        self.axes.set_xlim(extent[:2])
        self.axes.set_ylim(extent[2:])
        self.axes.tick_params(labelsize=7)
        self.axes.set_xlabel("x [m]", fontsize=7, labelpad=1)
        self.axes.set_ylabel("y [m]", fontsize=7, labelpad=1)
        self.title = self.axes.set_title("", fontsize=8)
        from .slope_map import draw_slope_map

        forbidden = draw_slope_map(self.axes, slope, contours=False)
        self._slope_note = "" if forbidden is None else f"\nred: {forbidden.get_label()}"
        self.bar_axes = self.figure.add_axes((0.11, 0.025, 0.78, 0.025))
        self.bar_axes.set_xlim(0.0, 1.0)
        self.bar_axes.set_xticks([]), self.bar_axes.set_yticks([])
        self.bar = self.bar_axes.barh([0.5], [0.0], height=1.0, color="#ff7300")[0]
        self._base = np.zeros((size, size, 3), dtype=np.uint8)
        self._recent: list[list[np.ndarray]] = [[] for _ in range(rovers)]

    def update(self, mean: np.ndarray, samples: np.ndarray, plans: list, trails: list, traveled: float) -> None:
        """Redraw with ``mean (R, R)``, ``samples (N, 2)`` and, a rover each, ``plans`` and
        ``trails`` (``(K, 2)`` and ``(T, 2)`` arrays, m)."""
        self.image.set_data(mean)
        self.samples.set_offsets(samples.reshape(-1, 2))
        for line, plan in zip(self.plan_lines, plans):
            line.set_data(plan[:, 0], plan[:, 1]) if len(plan) else line.set_data([], [])
        for line, trail in zip(self.trail_lines, trails):
            if len(trail):
                line.set_data(trail[:, 0], trail[:, 1])
        self.bar.set_width(min(traveled / self.budget, 1.0))
        team = "" if len(plans) == 1 else f"{len(plans)} rovers, "
        self.title.set_text(f"GP mean: {team}{len(samples)} readings, {traveled:.1f} / {self.budget:.0f} {self.unit}"
                            f"{self._slope_note}")
        self.figure.canvas.draw()
        rgba = np.asarray(self.figure.canvas.buffer_rgba())
        self._base = np.ascontiguousarray(rgba[: self.size, : self.size, :3])
        self._recent = [[trail[-1]] if len(trail) else [] for trail in trails]  # the stamped trails go on from here

    def pixels(self, points: np.ndarray) -> np.ndarray:
        """``(M, 2)`` integer (row, column) of world ``points (M, 2)`` in the panel."""
        display = self.axes.transData.transform(np.asarray(points, dtype=float).reshape(-1, 2))
        return np.stack([np.floor(self.size - display[:, 1]), np.floor(display[:, 0])], axis=1).astype(int)

    def frame(self, positions: np.ndarray) -> np.ndarray:
        """The panel with each rover's trail since the last :meth:`update` and each rover at
        ``positions (K, 2)``."""
        image = self._base.copy()
        for recent, position, colour in zip(self._recent, positions, self.trail_colours):
            recent.append(np.asarray(position, dtype=float).copy())
            if len(recent) > 1:
                _stamp(image, self.pixels(_dense(np.array(recent))), 0, colour)
        for position, colour in zip(positions, self.marker_colours):
            _stamp(image, self.pixels(np.asarray(position)[None]), 3, colour)
        return image

    def close(self) -> None:
        import matplotlib.pyplot as plt

        plt.close(self.figure)


def _dense(points: np.ndarray, spacing: float = 0.05) -> np.ndarray:
    """Points along the polyline ``points (K, 2)`` at most ``spacing`` m apart."""
    edges = np.diff(points, axis=0)
    counts = np.maximum(np.ceil(np.linalg.norm(edges, axis=1) / spacing).astype(int), 1)
    edge = np.repeat(np.arange(len(edges)), counts)
    fraction = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + 1) / counts[edge]
    return np.vstack([points[:1], points[edge] + edges[edge] * fraction[:, None]])


def _stamp(image: np.ndarray, pixels: np.ndarray, radius: int, color) -> None:
    """Paint squares of half-width ``radius`` at ``pixels (M, 2)`` (row, column), clipped."""
    rows, cols = image.shape[:2]
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            r, c = pixels[:, 0] + dr, pixels[:, 1] + dc
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            image[r[inside], c[inside]] = color


def environment_slope_map(env, grid_x, grid_y, max_slope: float | None = None):
    """The :class:`~evaluation.reports.slope_map.SlopeMap` of a MuJoCo environment's ground
    (``env.physics.terrain_grid()``) over the panel's grid ``grid_x (R,)``, ``grid_y (R,)`` m,
    for a limit of ``max_slope`` degrees (None: the default limit, as the run's config has it
    unless set), or None on flat ground or a physics without a terrain."""
    from planners.energy import TerrainGrid

    from ..core.settings import DEFAULT_MAX_SLOPE_DEG
    from .slope_map import slope_map

    terrain_grid = getattr(env.physics, "terrain_grid", None)
    if not callable(terrain_grid):
        return None
    heights, extent = terrain_grid()
    domain = [[float(grid_x[0]), float(grid_x[-1])], [float(grid_y[0]), float(grid_y[-1])]]
    return slope_map(TerrainGrid(heights, extent), DEFAULT_MAX_SLOPE_DEG if max_slope is None else max_slope, domain)


class EpisodeVideo:
    """Films one MuJoCo ``explore`` episode, or a ``fleet_explore`` team's mission, with the
    live belief (see the module docstring).

    Built after the first fit (``mean (R, R)`` on the ``grid_y x grid_x`` grid, the seed
    readings ``samples (N0, 2)``; ``max_slope`` the run's slope limit, degrees, whose forbidden
    ground the panel shows, computed here once: None, the default limit); then the episode
    calls :meth:`show_plan` after each planning cycle and :meth:`show_belief` after each
    reading, each naming its rover (0 alone), and each redraws the belief panel.
    """

    def __init__(self, env, options: VideoOptions, grid_x, grid_y, value_range, budget: float,
                 mean: np.ndarray, samples: np.ndarray, unit: str = "m", max_slope: float | None = None):
        self.options = options
        starts = env.physics.positions()
        slope = environment_slope_map(env, grid_x, grid_y, max_slope)  # once an episode: the ground does not move
        self.panel = BeliefPanel(grid_x, grid_y, value_range, options.height, budget, rovers=len(starts), unit=unit,
                                 slope=slope)
        self._mean, self._samples = mean, np.asarray(samples, dtype=float)
        self._plans = [np.empty((0, 2)) for _ in starts]
        self._trails: list[list[np.ndarray]] = [[start] for start in starts]
        self._traveled = 0.0
        self.video = None
        self._handling = sys.exc_info()[1]  # an exception being handled as filming began: not a failure of it
        try:
            self._redraw()
            from rover_env.rendering import ExploreVideo

            self.video = ExploreVideo(env, options.path, options.camera, options.width,
                                      options.height, every=options.timelapse,
                                      side_panel=self._side_panel, panel_width=options.height)
        except BaseException:
            self.panel.close()
            raise

    def _side_panel(self, physics) -> np.ndarray:
        return self.panel.frame(physics.positions())

    def _redraw(self) -> None:
        self.panel.update(self._mean, self._samples, self._plans, [np.array(t) for t in self._trails], self._traveled)

    def show_plan(self, plan_path: np.ndarray, rover: int = 0) -> None:
        """The path rover ``rover`` now intends, ``(K, 2)`` metres (pose through every
        via-point: its fantasy path)."""
        self._plans[rover] = np.asarray(plan_path, dtype=float)
        self.video.set_plan(self._plans[rover], rover)
        self._redraw()

    def show_belief(self, mean: np.ndarray, samples: np.ndarray, driven: np.ndarray,
                    traveled: float, reading=None, rover: int = 0) -> None:
        """Redraw the panel with the posterior ``mean (R, R)`` and the readings ``samples (N, 2)``;
        ``driven (K, 2)`` is the path of rover ``rover``'s last step and ``traveled`` the
        (team's) distance; ``reading`` ``(position (2,), value)`` adds its marker and a frame."""
        self._mean, self._samples, self._traveled = mean, np.asarray(samples, dtype=float), traveled
        self._trails[rover].extend(np.asarray(driven, dtype=float)[1:])
        self._redraw()
        if reading is not None:
            self.video.add_sample(*reading)

    @property
    def frames(self) -> int:
        return self.video.frames if self.video is not None else 0

    def close(self) -> None:
        """Finish the mp4 (and write the still PNG, if asked for). A close while an exception
        raised after filming began is on its way out (the episode failed: a planner's error, a
        render that failed, Ctrl-C; the episode closes its observers in a ``finally``) is a
        :meth:`discard`: a failed episode leaves no video and no still."""
        failing = sys.exc_info()[1]
        if failing is not None and failing is not self._handling:
            self.discard()
            return
        try:
            if self.video is not None:
                self.video.close()
                if self.options.still is not None and self.video.last_frame is not None:
                    from ..runs.results_io import write_png_atomic

                    write_png_atomic(self.options.still, self.video.last_frame)
        finally:
            self.panel.close()

    def discard(self) -> None:
        """Stop filming and remove the partial mp4 (files already at the video's and the still's
        paths are left as they were)."""
        try:
            if self.video is not None:
                self.video.discard()
        finally:
            self.panel.close()


__all__ = ["BeliefPanel", "EpisodeVideo", "environment_slope_map", "VIDEO_CAMERAS", "VIDEO_FPS", "VideoOptions"]
