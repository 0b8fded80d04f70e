"""The mission's film: :class:`VideoRecorder`, the :class:`~evaluation.core.mission.Mission`
observer that films a mission through :class:`~evaluation.reports.video.EpisodeVideo`. The core
does not film: the CLI (or a caller of :func:`~evaluation.core.mission.run_episode`) passes one
among the mission's observers."""

from __future__ import annotations

import numpy as np

from ..core.components import filming_problem
from ..core.config import ConfigError
from ..core.planning import planned_path
from ..core.recording import EpisodeObserver, MissionStart
from .video import EpisodeVideo, VideoOptions


class VideoRecorder(EpisodeObserver):
    """Films a mission (:class:`~evaluation.reports.video.EpisodeVideo`), a lone rover's or a team's, as the
    :class:`~evaluation.core.mission.Mission` observer the CLI passes it: ``options`` a
    :class:`~evaluation.reports.video.VideoOptions`. The belief panel's mean is the metrics recorder's; its bar shows the
    budget spent (the distance, or an energy budget's Wh); the panel marks the ground steeper
    than the mission's slope limit. It checks, before the mission runs, that the options are
    valid and that the world can be filmed (its spec's ``filmable``)."""

    def __init__(self, options: VideoOptions):
        self.options, self.film, self.rover, self.start = options, None, 0, None

    def check(self, config) -> None:
        self.options.validate()
        problem = filming_problem(config.world)
        if problem is not None:
            raise ConfigError(problem)

    def on_start(self, start: MissionStart) -> None:
        self.start = start

    def on_rover(self, rover):
        self.rover = rover

    def on_belief(self, belief, traveled, driven=None, reading=None):
        start, recorder = self.start, self.start.recorder
        image = recorder.metrics.as_image(recorder.mean)
        if self.film is None:
            truth = recorder.metrics.truth
            self.film = EpisodeVideo(start.world.environment, self.options, recorder.metrics.xs, recorder.metrics.ys,
                                     (float(truth.min()), float(truth.max())), start.config.budget, image,
                                     np.array([[s["x"], s["y"]] for s in belief.samples]),
                                     unit="m" if start.spent is None else "Wh", max_slope=start.config.max_slope)
        else:
            spent = traveled if start.spent is None else start.spent()
            self.film.show_belief(image, belief.posterior.train_points, driven, spent, reading=reading,
                                  rover=self.rover)

    def on_plan(self, scorer, plan):  # a planner that scores nothing shows the segment it drives
        self.film.show_plan(plan.first_segment if scorer.objective is None else planned_path(scorer, plan),
                            rover=self.rover)

    def recorded(self) -> dict:
        """What was filmed, as the results' ``video`` (nothing before the first frame)."""
        if self.film is None:
            return {}
        options = self.options
        return {"video": {"path": str(options.path), "frames": self.film.frames, "camera": options.camera,
                          "timelapse": options.timelapse,
                          "still": None if options.still is None else str(options.still)}}

    def close(self):
        if self.film is not None:
            self.film.close()
