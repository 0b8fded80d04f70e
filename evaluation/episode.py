"""The receding-horizon episode: plan, execute the first segment, measure, update, replan.

One loop for every :class:`rover_env.World` (the kinematic world, the MuJoCo ``explore`` task,
a plug-in's). Budget and readings come from the world's observations (in MuJoCo: the distance
the chassis really moved, and the reading at the pose where it stopped). Each step's driven
path (the world's ``last_step_path``) is recorded beside the planned segment with its tracking
error.

The loop (:class:`Episode`) is built from small stages:

* :class:`Belief`: the GP and its update rule (condition on each reading, refit every
  ``refit_every`` readings);
* :class:`StopRules`: when an episode ends before its budget (flipped, held, idle, too long);
* observers (:class:`EpisodeObserver`): the metrics recorder, the progress callback, the
  per-cycle callback and the video, each told of beliefs, plans and steps;
* :class:`EpisodeResult`: what the results JSON holds, typed.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from planners import (ObjectiveState, PlanningProblem, SplineBasis, TrajectoryScorer, fit_gp,
                      make_objective, make_planner)
from planners.objectives import OutputCheck
from planners.paths import polyline_length
from rover_env.explore_interface import STEP_STATUS

from .components import WORLDS, build_field
from .config import ConfigError, EpisodeConfig, parse_starts
from .metrics import MapMetrics, tracking_error
from .provenance import provenance

MAX_STEPS = 100_000
MAX_IDLE_STEPS = 20  # steps in a row that move the rover less than IDLE_FRACTION of delta
IDLE_FRACTION = 0.1  # J floors every segment at delta, so it cannot tell apart steps far shorter
MAX_HELD_STEPS = 20  # steps in a row that end stuck or timed out
DRIVEN_PATH_SPACING = 0.2  # m between the driven-path points kept in the results
STATUS_NAMES = {code: name for name, code in STEP_STATUS.items()}


WORLD_METHODS = ("reset", "step", "action_spec", "last_step_path", "mission_time", "physics_summary", "close")


def make_world(config: EpisodeConfig, field, seed: int):
    """The config's :class:`rover_env.World`, seeded by ``seed``; ConfigError naming what a
    plug-in's world lacks of the contract."""
    start = config.start if config.starts is None else tuple(parse_starts(config.starts)[0].tolist())
    world = WORLDS.get(config.world).build(
        config.world_params, field=field, seed=seed, budget=config.budget, start=start,
        num_initial=config.num_initial, sensor_noise_std=config.sensor_noise_std,
        min_step_length=config.min_segment_length, terrain=config.terrain)
    missing = [name for name in WORLD_METHODS  # on the class: a property may need a reset first
               if not (hasattr(type(world), name) or name in getattr(world, "__dict__", {}))]
    if missing:
        raise ConfigError(f"world {config.world}: its factory returned a {type(world).__name__} without "
                          f"{', '.join(missing)} (see rover_env.World)")
    return world


def planned_path(scorer: TrajectoryScorer, plan, samples_per_segment: int = 16) -> np.ndarray:
    """``(K, 2)`` the whole planned path of a spline plan, metres: from the pose through every
    via-point (the fantasy path)."""
    control = scorer.basis.control_points(scorer.problem.start, plan.via_points)
    return np.vstack([scorer.basis.sample_segment(control, i, samples_per_segment)
                      for i in range(len(plan.via_points))])


def thinned(path: np.ndarray, spacing: float = DRIVEN_PATH_SPACING) -> np.ndarray:
    """``path (K, 2)`` keeping its ends and points at least ``spacing`` m apart."""
    keep, last = [0], path[0]
    for k in range(1, len(path) - 1):
        if np.linalg.norm(path[k] - last) >= spacing:
            keep.append(k)
            last = path[k]
    if len(path) > 1:
        keep.append(len(path) - 1)
    return path[keep]


def episode_seeds(seed: int) -> tuple[int, np.random.Generator]:
    """The world's seed and the planner's generator, both derived from the episode seed."""
    world_seq, planner_seq = np.random.SeedSequence(seed).spawn(2)
    return int(world_seq.generate_state(1)[0]), np.random.default_rng(planner_seq)


class Belief:
    """The GP belief over the field and its update rule: the readings so far (``samples``, as
    the results record them), the posterior, and a refit every ``refit_every`` readings
    (between refits the posterior is conditioned in closed form)."""

    def __init__(self, config: EpisodeConfig, domain: np.ndarray, points: list, values: list):
        self.config, self.domain = config, domain
        self.fixed_noise = config.sensor_noise_std**2 if config.fixed_noise else None
        self.samples = [{"x": p[0], "y": p[1], "value": v, "path_length": 0.0, "initial": True}
                        for p, v in zip(points, values)]
        self.initial_fit = self.last_fit = self._fit(np.array(points), np.array(values), warm_start=None)
        self.posterior = self.initial_fit.posterior
        self.since_fit, self.refits = 0, 1

    def _fit(self, points, values, warm_start):
        return fit_gp(self.domain, points, values, fixed_noise_variance=self.fixed_noise,
                      warm_start=warm_start, mean=self.config.gp_mean, starts=self.config.gp_fit)

    @property
    def best_value(self) -> float:
        """``y_best`` for the objectives, as the ``y_best`` setting says."""
        if self.config.y_best == "reading":
            return self.posterior.best_observed_value
        return self.posterior.best_mean_at_observations

    def add(self, where: np.ndarray, value: float, traveled: float) -> dict | None:
        """Take the reading ``value`` at ``where (2,)`` m; returns the refit's record if this
        reading triggered one, else None."""
        self.samples.append({"x": float(where[0]), "y": float(where[1]), "value": value,
                             "path_length": traveled, "initial": False})
        self.since_fit += 1
        if self.since_fit < self.config.refit_every:
            self.posterior = self.posterior.condition(where[None], np.array([value]))
            return None
        points = np.array([[s["x"], s["y"]] for s in self.samples])
        values = np.array([s["value"] for s in self.samples])
        self.last_fit = self._fit(points, values, warm_start=self.posterior.hyperparameters)
        self.posterior, self.since_fit, self.refits = self.last_fit.posterior, 0, self.refits + 1
        return fit_record(self.last_fit)

    def summary(self) -> dict:
        """The final GP, as the results' ``final_gp``."""
        hyper, stdz = self.posterior.hyperparameters, self.posterior.standardisation
        return {"lengthscales": list(hyper.lengthscales), "noise_variance": hyper.noise_variance,
                "y_mean": stdz.mean, "y_std": stdz.std, "domain": self.domain.tolist(), "refits": self.refits,
                "constant_mean": hyper.constant_mean, "prior_mean": self.posterior.prior_mean,
                "initial_fit": fit_record(self.initial_fit), "last_fit": fit_record(self.last_fit)}


class StopRules:
    """When an episode ends before the world says so: after :data:`MAX_STEPS` plans, a flip,
    :data:`MAX_HELD_STEPS` steps in a row stuck or timed out, or :data:`MAX_IDLE_STEPS` steps in
    a row that moved less than :data:`IDLE_FRACTION` of the arc floor delta. Each rule's status
    says why and what was left.

    The idle rule catches a rover that cannot move (its plans end within the controller's goal
    tolerance, or it is held back) and a planner that keeps planning steps far shorter than
    delta. The objective floors every segment's length at delta, so once less than about n
    delta of budget remains it no longer depends on the lengths, and a planner that maximises it
    exactly (the CasADi planners) may step a millimetre a cycle, reading at almost the same
    place hundreds of times in the budget's last metre."""

    def __init__(self, budget: float, min_segment_length: float):
        self.budget, self.idle, self.held = budget, 0, 0
        self.idle_step = IDLE_FRACTION * min_segment_length

    def before_plan(self, num_plans: int) -> str | None:
        return f"stopped: more than {MAX_STEPS} steps" if num_plans >= MAX_STEPS else None

    def after_step(self, plans: list[dict], traveled: float) -> str | None:
        last = plans[-1]
        # Nothing builds a step of exactly delta/10.
        self.idle = self.idle + 1 if last["step_distance"] < self.idle_step else 0
        self.held = self.held + 1 if last["step_status"] in ("stuck", "timeout") else 0
        left = self.budget - traveled
        if last["step_status"] == "flipped":
            return f"flipped: the rover rolled over after {traveled:.1f} m; the episode ended there"
        if self.held >= MAX_HELD_STEPS:
            return f"stopped: {MAX_HELD_STEPS} steps in a row ended stuck or timed out, {left:.2f} m of budget left"
        if self.idle >= MAX_IDLE_STEPS:
            recent = plans[-self.idle:]
            if all(p["step_status"] == "reached" and p["planned_length"] < self.idle_step for p in recent):
                why = "each plan was shorter than that"
            elif all(p["step_status"] == "reached" for p in recent):
                why = "each plan's segment ended within the controller's goal tolerance"
            else:
                why = "it was held back"
            return (f"stopped: the rover moved less than {self.idle_step:.3g} m (a tenth of delta) in "
                    f"{MAX_IDLE_STEPS} steps in a row ({why}), {left:.2f} m of budget left")
        return None


class EpisodeObserver:
    """Told of the episode as it runs; every method does nothing unless overridden.

    ``on_belief(belief, traveled, driven, reading)``: after the first fit (``driven`` and
    ``reading`` None) and after each reading (``reading = (where (2,), value)``).
    ``on_plan(scorer, plan)``: after each planning cycle, before the plan is driven.
    ``on_step(traveled, budget)``: after each step. ``close()``: at the end, also on errors.
    ``on_rover(rover)``: in a team's mission (:mod:`evaluation.fleet`), before the plan or the
    reading of rover ``rover``, which the next call is about.
    """

    def on_rover(self, rover: int) -> None: ...

    def on_belief(self, belief: Belief, traveled: float, driven=None, reading=None) -> None: ...

    def on_plan(self, scorer: TrajectoryScorer, plan) -> None: ...

    def on_step(self, traveled: float, budget: float) -> None: ...

    def close(self) -> None: ...


class MetricsRecorder(EpisodeObserver):
    """The map errors (RMSE, simple regret) after every belief, against the path length and
    the mission time (``clock()``, seconds: the world's :meth:`~rover_env.World.mission_time`)."""

    def __init__(self, metrics: MapMetrics, clock):
        self.metrics, self.clock = metrics, clock
        self.history = {"path_length": [], "rmse": [], "simple_regret": [], "num_observations": [],
                        "mission_time": []}
        self.mean = None  # the last belief's mean on the metric grid

    def on_belief(self, belief, traveled, driven=None, reading=None):
        self.mean = self.metrics.posterior_mean(belief.posterior)
        rmse, regret = self.metrics.scores(self.mean)
        for key, value in (("path_length", traveled), ("rmse", rmse), ("simple_regret", regret),
                           ("num_observations", belief.posterior.num_observations),
                           ("mission_time", float(self.clock()))):
            self.history[key].append(value)


class Callbacks(EpisodeObserver):
    """The ``progress`` and ``on_cycle`` callbacks of :func:`run_episode`."""

    def __init__(self, progress=None, on_cycle=None):
        self.progress, self.on_cycle = progress, on_cycle

    def on_plan(self, scorer, plan):
        if self.on_cycle is not None:
            self.on_cycle(scorer, plan)

    def on_step(self, traveled, budget):
        if self.progress is not None:
            self.progress(traveled, budget)


class VideoRecorder(EpisodeObserver):
    """Films the episode, or a team's mission (:class:`evaluation.video.EpisodeVideo`), with
    the belief panel beside it; the panel's mean is the metrics recorder's."""

    def __init__(self, world, options, recorder: MetricsRecorder, budget: float):
        self.world, self.options, self.recorder, self.budget = world, options, recorder, budget
        self.film, self.rover = None, 0

    def on_rover(self, rover):
        self.rover = rover

    def on_belief(self, belief, traveled, driven=None, reading=None):
        image = self.recorder.metrics.as_image(self.recorder.mean)
        if self.film is None:
            from .video import EpisodeVideo

            truth = self.recorder.metrics.truth
            self.film = EpisodeVideo(self.world.environment, self.options, self.recorder.metrics.xs,
                                     self.recorder.metrics.ys, (float(truth.min()), float(truth.max())),
                                     self.budget, image, np.array([[s["x"], s["y"]] for s in belief.samples]))
        else:
            self.film.show_belief(image, belief.posterior.train_points, driven, traveled, reading=reading,
                                  rover=self.rover)

    def on_plan(self, scorer, plan):  # a planner that scores nothing shows the segment it drives
        self.film.show_plan(plan.first_segment if scorer.objective is None else planned_path(scorer, plan),
                            rover=self.rover)

    def record(self) -> dict | None:
        """What was filmed, as the results' ``video``, or None."""
        if self.film is None:
            return None
        options = self.options
        return {"path": str(options.path), "frames": self.film.frames, "camera": options.camera,
                "timelapse": options.timelapse, "still": None if options.still is None else str(options.still)}

    def close(self):
        if self.film is not None:
            self.film.close()


def filming(config: EpisodeConfig, video) -> None:
    """ConfigError unless ``video`` (VideoOptions or None) is valid and ``config``'s world can
    be filmed."""
    if video is None:
        return
    video.validate()
    if not getattr(WORLDS.get(config.world).factory, "filmable", False):
        raise ConfigError(f"a video needs the mujoco world (one that can be filmed), not "
                          f"{config.world!r} (add --world mujoco)")


@dataclass
class EpisodeResult:
    """One episode's results: exactly what its JSON file holds (:meth:`to_json`).

    ``samples``: every reading (position m, value, path length m, whether a seed reading);
    ``metrics``: RMSE and regret after each belief against path length and mission time; ``plans``: each cycle's
    plan, what was driven and the refit it triggered; ``final_gp``: the last belief and fits;
    ``physics``: the world's :meth:`~rover_env.World.physics_summary`; ``video``: what was
    filmed, or None; ``provenance``: the software and machine that made it
    (:func:`evaluation.provenance.provenance`; not part of ``identity``, so results stay
    comparable across machines).
    """

    run_hash: str
    identity: dict
    config: dict
    status: str
    path_length: float
    samples: list
    metrics: dict
    executed_path: list
    plans: list
    plan_times_s: list
    final_gp: dict
    physics: dict | None
    video: dict | None
    wall_time_s: float
    fallbacks: int = 0  # cycles whose plan ignored the objective (PlanResult.fallback)
    team: dict | None = None  # a team's mission (evaluation.fleet): per-rover paths, distances, status
    provenance: dict = dataclasses.field(default_factory=provenance)

    def to_json(self) -> dict:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if data["team"] is None:  # a lone rover's file is what it was before teams
            del data["team"]
        return data


def run_episode(config: EpisodeConfig, progress=None, on_cycle=None, video=None) -> dict:
    """Run one episode and return its results as JSON-ready data (:class:`EpisodeResult`).

    Args:
        config: the settings (validated here).
        progress: optional callable ``progress(traveled_m, budget_m)`` after each step.
        on_cycle: optional callable ``on_cycle(scorer, plan)`` after each planning cycle, with
            the cycle's scorer (belief, pose, budget) and the plan that will be executed.
        video: optional :class:`evaluation.video.VideoOptions` to film the episode (a world
            that can be filmed only); filming does not change the results.
    """
    if config.rovers > 1:
        from .fleet import FleetEpisode

        return FleetEpisode(config, video=video, observers=[Callbacks(progress, on_cycle)]).run().to_json()
    return Episode(config, video=video, observers=[Callbacks(progress, on_cycle)]).run().to_json()


class Episode:
    """One receding-horizon episode of ``config``, with extra ``observers`` and an optional
    ``video``; :meth:`run` returns its :class:`EpisodeResult`."""

    def __init__(self, config: EpisodeConfig, video=None, observers=()):
        self.config = config.validate()
        filming(self.config, video)
        self.video, self.extra_observers = video, list(observers)

    def run(self) -> EpisodeResult:
        config, t_start = self.config, time.perf_counter()
        identity = config.identity()
        field = build_field(config.field, config.field_params)
        world_seed, planner_rng = episode_seeds(config.seed)
        world = self._make_world(field, world_seed)
        try:
            return self._run(world, field, planner_rng, identity, t_start)
        finally:
            world.close()

    def _make_world(self, field, seed: int):
        return make_world(self.config, field, seed)

    def _run(self, world, field, planner_rng, identity, t_start) -> EpisodeResult:
        config = self.config
        domain = np.asarray(field.domain, dtype=float)
        objective = None if config.objective is None else make_objective(config.objective, config.objective_params)
        output_check = None if objective is None else OutputCheck(config.objective)  # once per episode
        planner = make_planner(config.planner, config.planner_params)
        if not callable(getattr(planner, "plan", None)):
            raise ConfigError(f"planner {config.planner}: its factory returned a {type(planner).__name__} "
                              "without plan(scorer, rng) (see planners.Planner)")
        basis = SplineBasis(config.horizon)
        waypoints = int(world.action_spec().shape[0])
        recorder = MetricsRecorder(MapMetrics(field, config.metric_resolution), world.mission_time)
        observers = [recorder, *self.extra_observers]
        if self.video is not None:
            observers.append(VideoRecorder(world, self.video, recorder, config.budget))

        timestep = world.reset()
        obs = timestep.observation
        belief = Belief(config, domain, [p.tolist() for p in obs["initial_positions"]],
                        obs["initial_values"].tolist())
        stop = StopRules(config.budget, config.min_segment_length)
        plans, plan_times, executed, status = [], [], [obs["position"].tolist()], "completed"
        try:
            for observer in observers:
                observer.on_belief(belief, 0.0)
            while not timestep.last():
                ended = stop.before_plan(len(plans))
                if ended:
                    status = ended
                    break
                problem = PlanningProblem(
                    domain, obs["position"].copy(), float(obs["traveled_distance"][0]), config.budget,
                    config.max_segment_length, config.horizon, config.min_segment_length, config.search_box,
                    waypoints,
                )
                state = ObjectiveState(belief.best_value, problem.progress, config.sensor_noise_std)
                scorer = TrajectoryScorer(belief.posterior, objective, state, problem, basis, output_check)
                scorer.check_output()
                plan = planner.plan(scorer, planner_rng)
                for observer in observers:
                    observer.on_plan(scorer, plan)
                timestep = world.step(plan.first_segment)
                obs = timestep.observation
                driven = world.last_step_path
                plan_times.append(plan.time_s)
                plans.append(plan_record(plan, driven, obs))
                executed.append(obs["position"].tolist())
                traveled = float(obs["traveled_distance"][0])
                if obs["measurement_valid"][0] > 0:
                    where, value = obs["measurement_position"].copy(), float(obs["measurement"][0])
                    plans[-1]["refit"] = belief.add(where, value, traveled)
                    for observer in observers:
                        observer.on_belief(belief, traveled, driven, (where, value))
                for observer in observers:
                    observer.on_step(traveled, config.budget)
                ended = stop.after_step(plans, traveled)
                if ended:
                    status = ended
                    break
        finally:
            for observer in observers:
                observer.close()

        traveled = float(obs["traveled_distance"][0])
        film = next((o.record() for o in observers if isinstance(o, VideoRecorder)), None)
        return EpisodeResult(
            run_hash=EpisodeConfig.hash_of(identity), identity=identity, config=config.to_dict(),
            status=status, path_length=traveled, samples=belief.samples, metrics=recorder.history,
            executed_path=executed, plans=plans, plan_times_s=plan_times, final_gp=belief.summary(),
            physics=world.physics_summary(traveled), video=film, wall_time_s=time.perf_counter() - t_start,
            fallbacks=sum(p["fallback"] for p in plans),
        )


def plan_record(plan, driven: np.ndarray, obs) -> dict:
    """A planning cycle as the results record it: the plan, what the world did with it, and
    (set by the loop) the refit its reading triggered."""
    return {"via_points": plan.via_points.tolist(),
            "first_segment": plan.first_segment[::4].tolist() + [plan.first_segment[-1].tolist()],
            "score": _finite_or_none(plan.score),
            "feasible": plan.feasible, "nfev": plan.nfev, "message": plan.message,
            "fallback": bool(plan.fallback),
            "planned_length": polyline_length(plan.first_segment),
            "driven_path": thinned(driven).tolist(),
            "step_distance": float(obs["step_distance"][0]),
            "step_status": STATUS_NAMES[int(obs["step_status"][0])],
            "tracking_error": tracking_error(plan.first_segment, driven),
            "refit": None}


def fit_record(fit) -> dict:
    """A refit as the results record it: its MAP loss, the readings it saw, its constant mean
    (standardised units) and the hyperparameters that ended on a bound."""
    return {"num_observations": fit.posterior.num_observations, "loss": fit.loss,
            "constant_mean": fit.posterior.constant_mean, "at_bounds": list(fit.at_bounds)}


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None
