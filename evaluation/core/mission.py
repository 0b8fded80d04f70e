"""The mission loop: ``K >= 1`` rovers plan, commit their first segments, measure, update one
shared belief, and replan (a lone rover is a team of one, through this same loop).

The loop (:class:`Mission`) drives any :class:`rover_env.contract.MissionWorld` by its events:
each stopped rover plans and commits its first segment; the world runs until the next rover
stops; its reading goes into the one belief (refits counted on real readings), and that rover
plans again while the others keep driving. A lone rover stops, reads and plans in turn, as in
the paper.

A rover plans with (``team_fantasies = "on"``) the readings its teammates are driving to, the
ends of their committed segments (``"plans"``: every via-point of their plans, the readings
they plan after those too), in its belief as fantasies: the GP conditioned on its own
mean there, which leaves the mean alone and shrinks the variance, as along the paper's fantasy
path; ``y_best`` comes from the real readings only. Its first segment must keep
:data:`~rover_env.fleet.SEPARATION` m from every teammate's committed segment and from every
stopped teammate (a constraint of the planning problem, so every planner meets it; from a
teammate it is already closer to, it keeps its distance); a rover with no feasible plan waits,
without a reading, until the next teammate stops. The budget it plans with is its share of the
:class:`~rover_env.contract.BudgetShare` (the team's remainder, or its own ``B / K``).

The distance recorded with each reading (``path_length`` of the samples and metrics) is the
budget spent when it arrived: every rover's distance driven or under way. Each step's driven
path is recorded beside the planned segment with its tracking error.

The loop is built from small stages:

* :class:`Belief`: the GP and its update rule (condition on each reading, refit every
  ``refit_every`` readings);
* :class:`PlanningCycles`: each cycle's planning problem and scorer, built once, here;
* :class:`StopRules`: when a rover stops before its budget (flipped, held, idle), per rover;
* observers (:class:`EpisodeObserver`): the metrics recorder, the progress callback, the
  per-cycle callback and the video, each told of beliefs, plans and steps;
* :class:`EpisodeResult`: what the results JSON holds, typed (a lone rover's file has no
  ``team``, and its plans and samples no rover or times).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from planners import PlanningProblem, SplineBasis, TrajectoryScorer, fit_gp, make_objective, make_planner
from planners.energy import TerrainGrid
from planners.traversability import (MAX_SLOPE_LIMIT_DEG, Footprint, SlopeLimit, polyline_tilts, slope_excess,
                                     tilt_degrees)
from planners.objectives import OutputCheck
from planners.paths import polyline_length
from planners.sparse_gp import fit_sparse_gp
from rover_env.contract import BudgetShare, contract_methods
from rover_env.fleet import SEPARATION
from rover_env.skid_steer import TRACK, WHEELBASE

from .components import WORLDS, build_field
from .config import DEFAULT_MAX_SLOPE_DEG, ConfigError, EpisodeConfig, filming_problem
from .metrics import MapMetrics, tracking_error
from .provenance import provenance

ENERGY_STEP_KEYS = ("step_energy", "reading_energy", "predicted_energy")  # Wh, each plan's record
MAX_STEPS = 100_000
MAX_IDLE_STEPS = 20  # steps in a row that move the rover less than IDLE_FRACTION of delta
IDLE_FRACTION = 0.1  # J floors every segment at delta, so it cannot tell apart steps far shorter
MAX_HELD_STEPS = 20  # steps in a row that end stuck or timed out
HUSKY_FOOTPRINT = Footprint(WHEELBASE / 2, TRACK / 2)  # m: the wheel contacts about the rover's centre
NO_TRAVERSABLE_PLAN = "no traversable plan"  # PlanningCycles.plan: the slope limit rules out every plan found
# Searches a cycle may run before a rover whose every plan breaks the slope limit stops: the
# planners are random and the forbidden ground is not convex, so one failed search is not proof.
SLOPE_ATTEMPTS = 3
DRIVEN_PATH_SPACING = 0.2  # m between the driven-path points kept in the results


def make_world(config: EpisodeConfig, field, seed: int, starts: np.ndarray | None = None):
    """The config's :class:`rover_env.contract.MissionWorld` of ``config.rovers`` rovers, seeded
    by ``seed``: its world's factory given the ``starts (K, 2)`` m (default the config's), the
    :class:`BudgetShare`, the world settings and, to a factory that takes them, the energy
    settings (:meth:`EpisodeConfig.energy_settings`); ConfigError naming what a plug-in's world
    lacks of the contract."""
    starts = config.team_starts(field.domain) if starts is None else starts
    component = WORLDS.get(config.world)
    energy = config.energy_settings() if "energy" in component.spec.budget_kinds else {}
    world = component.build(
        config.world_params, field=field, seed=seed, starts=starts, budget=budget_share(config),
        **config.world_settings(), **energy)
    missing = [name for name in contract_methods(component.spec) if not callable(getattr(world, name, None))]
    if missing:
        raise ConfigError(f"world {config.world}: its factory returned a {type(world).__name__} without "
                          f"{', '.join(missing)} (see rover_env.MissionWorld; rover_env.check_world checks a world, "
                          "and rover_env.LoneWorld wraps an explore dm_env world)")
    return world


def budget_share(config: EpisodeConfig) -> BudgetShare:
    """The config's :class:`BudgetShare`: its budget (m, or Wh with an energy budget), rovers,
    sharing and kind."""
    return BudgetShare(config.budget, config.rovers, config.budget_sharing, kind=config.budget_kind)


def terrain_grid(world) -> TerrainGrid | None:
    """The world's ground as the planner's :class:`~planners.energy.TerrainGrid` (its
    ``terrain()``: heights (G, G) m and their extent), or None for a world without one."""
    terrain = getattr(world, "terrain", None)
    ground = terrain() if callable(terrain) else None
    if ground is None:
        return None
    heights, extent = ground
    return TerrainGrid(np.asarray(heights, dtype=float), tuple(tuple(map(float, side)) for side in extent))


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
    (with ``refit_growth``, once the readings have also grown by that fraction; between refits
    the posterior is conditioned in closed form)."""

    def __init__(self, config: EpisodeConfig, domain: np.ndarray, points: list, values: list):
        self.config, self.domain = config, domain
        self.fixed_noise = config.sensor_noise_std**2 if config.fixed_noise else None
        self.team = config.rovers > 1  # a team's samples say which rover read them, and when
        self.samples = [{"x": p[0], "y": p[1], "value": v, "path_length": 0.0, "initial": True}
                        for p, v in zip(points, values)]
        if self.team:
            for sample in self.samples:
                sample.update(rover=None, mission_time=0.0)
        self.screened_readings = None  # the readings the last screened MAP search saw (gp_fit "warm")
        self.initial_fit = self.last_fit = self._fit(np.array(points), np.array(values), warm_start=None)
        self.posterior = self.initial_fit.posterior
        self.since_fit, self.refits = 0, 1

    def _fit(self, points, values, warm_start):
        """The MAP fit and its posterior: exact, or (``gp = "sparse"``) the sparse belief's."""
        options = dict(fixed_noise_variance=self.fixed_noise, warm_start=warm_start, mean=self.config.gp_mean,
                       starts=self.config.gp_fit, screened_readings=self.screened_readings)
        if self.config.gp == "sparse":
            fit = fit_sparse_gp(self.domain, points, values, inducing_points=self.config.inducing_points, **options)
        else:
            fit = fit_gp(self.domain, points, values, **options)
        if fit.screened:
            self.screened_readings = len(values)
        return fit

    def refit_due(self) -> bool:
        """Whether the reading just taken triggers a refit: ``refit_every`` readings since the
        last, and (``refit_growth`` g > 0) at least ``(1 + g)`` times the readings it saw."""
        if self.since_fit < self.config.refit_every:
            return False
        fitted = self.last_fit.posterior.num_observations
        return len(self.samples) >= (1.0 + self.config.refit_growth) * fitted

    @property
    def best_value(self) -> float:
        """``y_best`` for the objectives, as the ``y_best`` setting says."""
        if self.config.y_best == "reading":
            return self.posterior.best_observed_value
        return self.posterior.best_mean_at_observations

    def add(self, where: np.ndarray, value: float, traveled: float, rover: int = 0,
            mission_time: float = 0.0) -> dict | None:
        """Take rover ``rover``'s reading ``value`` at ``where (2,)`` m, the team having spent
        ``traveled`` m, at ``mission_time`` s; returns the refit's record if this reading
        triggered one, else None."""
        self.samples.append({"x": float(where[0]), "y": float(where[1]), "value": value,
                             "path_length": traveled, "initial": False})
        if self.team:
            self.samples[-1].update(rover=rover, mission_time=mission_time)
        self.since_fit += 1
        if not self.refit_due():
            self.posterior = self.posterior.condition(where[None], np.array([value]))
            return None
        points = np.array([[s["x"], s["y"]] for s in self.samples])
        values = np.array([s["value"] for s in self.samples])
        self.last_fit = self._fit(points, values, warm_start=self.posterior.hyperparameters)
        self.posterior, self.since_fit, self.refits = self.last_fit.posterior, 0, self.refits + 1
        return fit_record(self.last_fit, self.config.gp_fit == "warm")

    def summary(self) -> dict:
        """The final GP, as the results' ``final_gp``."""
        hyper, stdz = self.posterior.hyperparameters, self.posterior.standardisation
        return {"lengthscales": list(hyper.lengthscales), "noise_variance": hyper.noise_variance,
                "y_mean": stdz.mean, "y_std": stdz.std, "domain": self.domain.tolist(), "refits": self.refits,
                "constant_mean": hyper.constant_mean, "prior_mean": self.posterior.prior_mean,
                "initial_fit": fit_record(self.initial_fit, self.config.gp_fit == "warm"),
                "last_fit": fit_record(self.last_fit, self.config.gp_fit == "warm"),
                **({"inducing_points": self.posterior.num_inducing,
                    "fit_readings": self.last_fit.fit_readings} if self.config.gp == "sparse" else {})}



class PlanningCycles:
    """Each planning cycle of a mission, built in one place: the objective, the planner, the
    spline basis and the objective's output check (once per mission), and per cycle the
    :class:`~planners.paths.PlanningProblem` of rover ``k`` (its pose, its share of the budget,
    its teammates' segments to keep clear of) and its scorer."""

    def __init__(self, config: EpisodeConfig, domain: np.ndarray):
        self.config, self.domain = config, np.asarray(domain, dtype=float)
        self.objective = None if config.objective is None else make_objective(config.objective, config.objective_params)
        self.output_check = None if self.objective is None else OutputCheck(config.objective)
        self.planner = make_planner(config.planner, config.planner_params)
        if not callable(getattr(self.planner, "plan", None)):
            raise ConfigError(f"planner {config.planner}: its factory returned a {type(self.planner).__name__} "
                              "without plan(scorer, rng) (see planners.Planner)")
        self.basis = SplineBasis(config.horizon)
        self.share = budget_share(config)
        self.energy = config.energy()  # None with a distance budget
        # The least budget a plan needs, in the budget's unit: delta m, or the energy of the
        # cheapest plan (EnergyModel.least_plan): with less, no plan is feasible and the rover retires.
        self.floor = config.min_segment_length if self.energy is None else (
            self.energy.least_plan(config.min_segment_length, config.horizon))
        self.unit = "m" if self.energy is None else "Wh"
        self.plans_energy = config.plan_cost == "energy"  # EFE per Wh; else per metre (with an energy budget too)
        self.slope_limit = slope_limit(config.max_slope)
        self._terrain = None  # the world's ground, read once (the energies climb it, the slope limit holds on it)
        self._steep = None
        self.intents: dict[int, np.ndarray] = {}  # rover -> the via-points (n, 2) m of the plan it is driving

    def planned_share(self, world) -> float:
        """The share a rover plans with, in the budget's unit: its share, less (an energy
        budget) the Wh its world keeps back and stops it before spending
        (``world.energy_reserve``)."""
        return self.share.share if self.energy is None else self.share.share - world.energy_reserve

    def too_little_left(self, world, k: int) -> bool:
        """Whether rover ``k`` has less of its share left than the least a plan needs
        (:attr:`floor`), the world's reserve kept back."""
        left = world.budget_left(k)
        return (left if self.energy is None else left - world.energy_reserve) < self.floor

    def retired_status(self, world, k: int, planned: bool) -> str:
        """The status of rover ``k``, retired with too little left (:meth:`too_little_left`):
        ``completed`` once it has planned; else ``planned nothing: ...``, saying what it had
        and what the least plan needs."""
        if planned:
            return "completed"
        left, reserve = world.budget_left(k), 0.0 if self.energy is None else world.energy_reserve
        kept = f" and the world's reserve of {reserve:.3g} {self.unit}" if reserve > 0 else ""
        return (f"planned nothing: {left:.3g} {self.unit} left is less than {self.floor + reserve:.3g} {self.unit}, "
                f"the cheapest plan's {self.floor:.3g} {self.unit}{kept}")

    def spent(self, world, k: int) -> float:
        """Rover ``k``'s share spent, in the budget's unit (:meth:`BudgetShare.spent`)."""
        return self.share.spent(self.share.usage(world), k)

    def terrain(self, world) -> TerrainGrid | None:
        """The world's ground as a :class:`TerrainGrid` (None without one), read once."""
        if self._terrain is None:
            self._terrain = (terrain_grid(world),)
        return self._terrain[0]

    def steep_ground(self, world) -> bool:
        """Whether the world's ground can break the default slope limit
        (:data:`~evaluation.core.config.DEFAULT_MAX_SLOPE_DEG`) or this mission's, the smaller: then
        each step records the footprint's steepest tilt along its driven path (``max_tilt_deg``);
        on the dunes and the flat no path can, and the results are what they were."""
        if self._steep is None:
            shown = slope_limit(min(DEFAULT_MAX_SLOPE_DEG, self.config.max_slope))
            self._steep = shown.binds(self.terrain(world))
        return self._steep

    def scorer(self, belief: "Belief", world, k: int) -> TrajectoryScorer:
        """Rover ``k``'s cycle now: its problem, and the belief it plans with (with its driving
        teammates' readings as fantasies, ``team_fantasies = "on"``). The problem holds the
        rover's heading, the ground and the slope limit; with an energy budget planned per Wh
        (``plan_cost = "energy"``) the energy model too. An energy budget planned per metre
        (``plan_cost = "distance"``) plans in metres: those driven, and as many more as the
        energy left drives (:meth:`metres_for`)."""
        config = self.config
        segments = {j: world.committed(j) for j in range(world.rovers) if j != k}
        driving = tuple(segment for segment in segments.values() if segment is not None)
        parked = tuple(world.positions[j][None].copy() for j, segment in segments.items() if segment is None)
        spent, share = self.spent(world, k), self.planned_share(world)
        if self.energy is not None and not self.plans_energy:
            spent = float(world.distances[k])
            share = spent + self.metres_for(max(share - self.spent(world, k), 0.0))
        problem = PlanningProblem(
            self.domain, world.positions[k].copy(), spent, share,
            config.max_segment_length, config.horizon, config.min_segment_length, config.search_box,
            world.segment_samples, teammate_segments=driving + parked, separation=SEPARATION,
            energy=self.energy if self.plans_energy else None,
            heading=float(world.headings[k]) if hasattr(world, "headings") else None,  # a plug-in's may have none
            terrain=self.terrain(world), slope_limit=self.slope_limit)
        posterior = belief.posterior
        if driving and config.team_fantasies == "on":
            ends = np.array([segment[-1] for segment in driving])
            posterior = posterior.condition(ends, posterior.predict(ends)[0])
        elif driving and config.team_fantasies == "plans":
            ends = np.concatenate([self.intents.get(j, segment[-1][None]) for j, segment in segments.items()
                                   if segment is not None])
            posterior = posterior.condition(ends, posterior.predict(ends)[0])
        scorer = TrajectoryScorer.for_cycle(posterior, self.objective, problem, belief.best_value,
                                            config.sensor_noise_std, self.basis, self.output_check)
        scorer.check_output()
        return scorer

    def metres_for(self, energy_wh: float) -> float:
        """The metres ``energy_wh`` drives on the flat in straight ``L_max`` steps, each with its
        start, stop and reading, by the energy model: what a per-metre planner plans with."""
        length = self.config.max_segment_length
        return energy_wh / self.energy.floor(length) * length

    def plan(self, scorer: TrajectoryScorer, rng: np.random.Generator):
        """The plan of this cycle; None when a teammate's segment rules out every plan the
        planner found (the rover then waits for the next teammate to stop);
        :data:`NO_TRAVERSABLE_PLAN` when :data:`SLOPE_ATTEMPTS` searches in a row each end on a
        plan that breaks the slope limit and no teammate is in the way (the rover then stops:
        the ground around it is too steep for any plan the planner finds). A plan that breaks
        the slope limit is never returned."""
        problem = scorer.problem
        for attempt in range(SLOPE_ATTEMPTS):
            plan = self.planner.plan(scorer, rng)
            if plan.feasible or not problem.slope_binds or not _breaks_slopes(scorer, plan):
                break
        else:  # every search ended on a plan that breaks the slope limit
            if problem.teammate_segments and _clear_alone(scorer, plan, slope_limit=None):
                return None  # a teammate's segment may yet move out of the way: wait
            return NO_TRAVERSABLE_PLAN
        if not plan.feasible and problem.teammate_segments and _clear_alone(scorer, plan):
            return None
        return plan

    def predicted_energy(self, scorer: TrajectoryScorer, plan) -> float | None:
        """Wh the energy model predicts for ``plan``'s first segment and its reading, as the
        planner predicts it (the spline's first segment, from the rover's heading, on the
        ground); the driven polyline's for a planner that scores no objective. None without an
        energy budget."""
        if self.energy is None:
            return None
        problem = scorer.problem
        if scorer.objective is None or not self.plans_energy:
            return float(self.energy.path_energy(plan.first_segment, problem.heading, problem.terrain))
        control = scorer.basis.control_points(problem.start, plan.via_points)
        return float(self.energy.segment_energies(scorer.basis, control, problem.heading, problem.terrain)[0])


def slope_limit(max_slope_deg: float) -> SlopeLimit | None:
    """The planners' :class:`~planners.traversability.SlopeLimit` of ``max_slope_deg`` for the
    Husky's footprint (its wheel contacts: half the wheelbase by half the track, m), or None at
    :data:`~planners.traversability.MAX_SLOPE_LIMIT_DEG` (no limit)."""
    if max_slope_deg >= MAX_SLOPE_LIMIT_DEG:
        return None
    return SlopeLimit(float(max_slope_deg), HUSKY_FOOTPRINT)


def _breaks_slopes(scorer: TrajectoryScorer, plan) -> bool:
    """Whether ``plan`` breaks its problem's slope limit (whatever else it breaks)."""
    control = scorer.basis.control_points(scorer.problem.start, plan.via_points)
    return bool(slope_excess(scorer.problem, scorer.basis, control) > 0.0)


def _clear_alone(scorer: TrajectoryScorer, plan, **without) -> bool:
    """Whether ``plan``, infeasible, would be feasible without its teammates' segments (and
    the problem's fields in ``without``, e.g. ``slope_limit=None``)."""
    alone = dataclasses.replace(scorer.problem, teammate_segments=(), **without)
    return bool(dataclasses.replace(scorer, problem=alone).score(plan.via_points[None]).feasible[0])


class StopRules:
    """When a rover stops before its budget is spent, each rover on its own: after a flip,
    :data:`MAX_HELD_STEPS` steps in a row stuck or timed out, or :data:`MAX_IDLE_STEPS` steps in
    a row that moved less than :data:`IDLE_FRACTION` of the arc floor delta; and it completes
    once the world retires it. Each status says why and what was left (``status[k]``:
    ``"driving"`` until then).

    The idle rule catches a rover that cannot move (its plans end within the controller's goal
    tolerance, or it is held back) and a planner that keeps planning steps far shorter than
    delta. The objective floors every segment's length at delta, so once less than about n
    delta of budget remains it no longer depends on the lengths, and a planner that maximises it
    exactly (the CasADi planners) may step a millimetre a cycle, reading at almost the same
    place hundreds of times in the budget's last metre."""

    def __init__(self, rovers: int, min_segment_length: float, unit: str = "m"):
        self.idle_step, self.unit = IDLE_FRACTION * min_segment_length, unit
        self.recent = [[] for _ in range(rovers)]  # each rover's steps in a row shorter than idle_step
        self.held = [0] * rovers
        self.status = ["driving"] * rovers
        self.ended = "the episode ended there" if rovers == 1 else "it plans no more"

    def after_arrival(self, k: int, step: dict, retired: bool, driven: float, left: float) -> str | None:
        """Rover ``k``'s status after its step ``step`` (its plan record), having driven
        ``driven`` m with ``left`` of its share left (m, or Wh: ``unit``); None while it plans on."""
        # Nothing builds a step of exactly delta/10.
        self.recent[k] = self.recent[k] + [step] if step["step_distance"] < self.idle_step else []
        self.held[k] = self.held[k] + 1 if step["step_status"] in ("stuck", "timeout") else 0
        status, recent = None, self.recent[k]
        if step["step_status"] == "flipped":
            status = f"flipped: the rover rolled over after {driven:.1f} m; {self.ended}"
        elif self.held[k] >= MAX_HELD_STEPS:
            status = f"stopped: {MAX_HELD_STEPS} steps in a row ended stuck or timed out, {left:.2f} {self.unit} of budget left"
        elif len(recent) >= MAX_IDLE_STEPS:
            if all(p["step_status"] == "reached" and p["planned_length"] < self.idle_step for p in recent):
                why = "each plan was shorter than that"
            elif all(p["step_status"] == "reached" for p in recent):
                why = "each plan's segment ended within the controller's goal tolerance"
            else:
                why = "it was held back"
            status = (f"stopped: the rover moved less than {self.idle_step:.3g} m (a tenth of delta) in "
                      f"{MAX_IDLE_STEPS} steps in a row ({why}), {left:.2f} {self.unit} of budget left")
        elif retired:
            status = "completed"
        self.status[k] = status or "driving"
        return status


class EpisodeObserver:
    """Told of the episode as it runs; every method does nothing unless overridden.

    ``on_belief(belief, traveled, driven, reading)``: after the first fit (``driven`` and
    ``reading`` None) and after each reading (``reading = (where (2,), value)``).
    ``on_plan(scorer, plan)``: after each planning cycle, before the plan is driven.
    ``on_step(traveled, budget)``: after each step. ``close()``: at the end, also on errors.
    ``on_rover(rover)``: before the plan or the reading of rover ``rover`` (0 alone), which the
    next call is about.
    """

    def on_rover(self, rover: int) -> None: ...

    def on_belief(self, belief: Belief, traveled: float, driven=None, reading=None) -> None: ...

    def on_plan(self, scorer: TrajectoryScorer, plan) -> None: ...

    def on_step(self, traveled: float, budget: float) -> None: ...

    def close(self) -> None: ...


class MetricsRecorder(EpisodeObserver):
    """The map errors (RMSE, simple regret) after every belief, against the path length, the
    mission time (``clock()``, seconds: the world's :meth:`~rover_env.World.mission_time`) and,
    given ``energy()`` (Wh the team has drawn), the energy (``history["energy"]``)."""

    def __init__(self, metrics: MapMetrics, clock, energy=None):
        self.metrics, self.clock, self.energy = metrics, clock, energy
        self.history = {"path_length": [], "rmse": [], "simple_regret": [], "num_observations": [],
                        "mission_time": []}
        if energy is not None:
            self.history["energy"] = []
        self.mean = None  # the last belief's mean on the metric grid

    def on_belief(self, belief, traveled, driven=None, reading=None):
        self.mean = self.metrics.posterior_mean(belief.posterior)
        rmse, regret = self.metrics.scores(self.mean)
        for key, value in (("path_length", traveled), ("rmse", rmse), ("simple_regret", regret),
                           ("num_observations", belief.posterior.num_observations),
                           ("mission_time", float(self.clock()))):
            self.history[key].append(value)
        if self.energy is not None:
            self.history["energy"].append(float(self.energy()))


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
    """Films the episode, or a team's mission (:class:`evaluation.reports.video.EpisodeVideo`), with
    the belief panel beside it; the panel's mean is the metrics recorder's. Its bar shows the
    budget spent: the distance, or ``spent()`` (an energy budget's Wh) when given; the panel marks
    the ground steeper than ``max_slope`` degrees (the mission's slope limit)."""

    def __init__(self, world, options, recorder: MetricsRecorder, budget: float, spent=None,
                 max_slope: float | None = None):
        self.world, self.options, self.recorder, self.budget, self.spent = world, options, recorder, budget, spent
        self.film, self.rover, self.max_slope = None, 0, max_slope

    def on_rover(self, rover):
        self.rover = rover

    def on_belief(self, belief, traveled, driven=None, reading=None):
        image = self.recorder.metrics.as_image(self.recorder.mean)
        if self.film is None:
            from ..reports.video import EpisodeVideo

            truth = self.recorder.metrics.truth
            self.film = EpisodeVideo(self.world.environment, self.options, self.recorder.metrics.xs,
                                     self.recorder.metrics.ys, (float(truth.min()), float(truth.max())),
                                     self.budget, image, np.array([[s["x"], s["y"]] for s in belief.samples]),
                                     unit="m" if self.spent is None else "Wh", max_slope=self.max_slope)
        else:
            spent = traveled if self.spent is None else self.spent()
            self.film.show_belief(image, belief.posterior.train_points, driven, spent, reading=reading,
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
    be filmed (its spec's ``filmable``)."""
    if video is None:
        return
    video.validate()
    problem = filming_problem(config.world)
    if problem is not None:
        raise ConfigError(problem)


@dataclass
class EpisodeResult:
    """One episode's results: exactly what its JSON file holds (:meth:`to_json`).

    ``samples``: every reading (position m, value, path length m, whether a seed reading);
    ``metrics``: RMSE and regret after each belief against path length and mission time; ``plans``: each cycle's
    plan, what was driven and the refit it triggered; ``final_gp``: the last belief and fits;
    ``physics``: the world's :meth:`~rover_env.World.physics_summary`; ``video``: what was
    filmed, or None; ``provenance``: the software and machine that made it
    (:func:`evaluation.core.provenance.provenance`; not part of ``identity``, so results stay
    comparable across machines). Where energy was measured (an energy budget, or a world whose
    physics reports it) ``energy`` is the team's Wh, the metrics hold the Wh drawn at each
    belief (``energy``), each plan its step's Wh (``step_energy``, ``reading_energy``,
    ``predicted_energy``) and a team's ``per_rover`` each rover's (``energy``).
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
    team: dict | None = None  # a team's mission: per-rover paths, distances, status; None alone
    energy: float | None = None  # Wh the team drew, where it was measured (MissionLog.result); else None
    provenance: dict = dataclasses.field(default_factory=provenance)

    def to_json(self) -> dict:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if data["team"] is None:  # a lone rover's file is what it was before teams
            del data["team"]
        if data["energy"] is None:  # and one that measured no energy what it was before energy budgets
            del data["energy"]
        return data



def run_episode(config: EpisodeConfig, progress=None, on_cycle=None, video=None) -> dict:
    """Run one mission (one rover or a team) and return its results as JSON-ready data
    (:class:`EpisodeResult`).

    Args:
        config: the settings (validated here).
        progress: optional callable ``progress(traveled_m, budget_m)`` after each step.
        on_cycle: optional callable ``on_cycle(scorer, plan)`` after each planning cycle, with
            the cycle's scorer (belief, pose, budget) and the plan that will be executed.
        video: optional :class:`evaluation.reports.video.VideoOptions` to film the mission (a world
            that can be filmed only); filming does not change the results.
    """
    return Mission(config, video=video, observers=[Callbacks(progress, on_cycle)]).run().to_json()


class Mission:
    """One receding-horizon mission of ``config`` (``config.rovers >= 1``), with extra
    ``observers`` and an optional ``video``; :meth:`run` returns its :class:`EpisodeResult`."""

    def __init__(self, config: EpisodeConfig, video=None, observers=()):
        self.config = config.validate()
        filming(self.config, video)
        self.video, self.extra_observers = video, list(observers)

    def run(self) -> EpisodeResult:
        config, t_start = self.config, time.perf_counter()
        identity = config.identity()
        field = build_field(config.field, config.field_params)
        world_seed, planner_rng = episode_seeds(config.seed)
        starts = config.team_starts(field.domain)
        world = make_world(config, field, world_seed, starts)
        try:
            log = self._run(world, field, planner_rng, starts)
            return log.result(config, identity, world, time.perf_counter() - t_start)
        finally:
            world.close()

    def _run(self, world, field, rng, starts: np.ndarray) -> "MissionLog":
        config, rovers = self.config, self.config.rovers
        cycles = PlanningCycles(config, field.domain)
        seeds = world.reset()
        drawn = (lambda: float(np.sum(world.energies))) if hasattr(world, "energies") else None  # Wh, the team's
        recorder = MetricsRecorder(MapMetrics(field, config.metric_resolution), world.mission_time, drawn)
        observers = [recorder, *self.extra_observers]
        if self.video is not None:
            spent = None if cycles.energy is None else (lambda: float(np.sum(cycles.share.usage(world))))
            observers.append(VideoRecorder(world, self.video, recorder, config.budget, spent, config.max_slope))
        belief = Belief(config, cycles.domain, *(np.asarray(a).tolist() for a in seeds))
        log = MissionLog(belief, recorder, observers, world.positions, starts)
        stops = StopRules(rovers, config.min_segment_length, cycles.unit)
        in_flight, ready, waiting, short = {}, list(range(rovers)), [], []  # in_flight: rover -> its plan's record
        try:
            for observer in observers:
                observer.on_belief(belief, 0.0)
            while True:
                for k in sorted(ready):
                    if cycles.too_little_left(world, k):
                        if any(world.committed(j) is not None for j in range(rovers)):
                            short.append(k)  # a teammate's claim may yet fall (MuJoCo's allotments)
                        else:
                            stops.status[k] = cycles.retired_status(world, k, log.planned(k))
                        continue
                    if len(log.plans) >= MAX_STEPS:
                        log.status = f"stopped: more than {MAX_STEPS} steps"
                        break
                    scorer = cycles.scorer(belief, world, k)
                    plan = cycles.plan(scorer, rng)
                    if plan is None:  # no segment keeps clear of the teammates: wait
                        waiting.append(k)
                        log.waits += 1
                        continue
                    if plan is NO_TRAVERSABLE_PLAN:
                        stops.status[k] = (f"stopped: no plan found keeps within the {config.max_slope:g} degree "
                                           f"slope limit from {np.round(world.positions[k], 2).tolist()} m; "
                                           f"{stops.ended}")
                        continue
                    for observer in observers:
                        observer.on_rover(k)
                        observer.on_plan(scorer, plan)
                    predicted = cycles.predicted_energy(scorer, plan)
                    world.commit(k, plan.first_segment)
                    cycles.intents[k] = np.asarray(plan.via_points, dtype=float)
                    in_flight[k] = {"rover": k, "time": world.mission_time(), "plan": plan, "predicted": predicted}
                    log.plans.append(in_flight[k])
                ready = []
                if log.status != "completed" or all(world.committed(k) is None for k in range(rovers)):
                    for k in short:
                        stops.status[k] = cycles.retired_status(world, k, log.planned(k))
                    break
                arrival = world.advance()
                k, record = arrival.rover, in_flight.pop(arrival.rover)
                cycles.intents.pop(k, None)
                record.update(step=plan_record(record["plan"], arrival, record["predicted"]), arrival=arrival.time)
                if cycles.steep_ground(world):  # the footprint's steepest tilt along the path driven, degrees
                    record["step"]["max_tilt_deg"] = float(tilt_degrees(polyline_tilts(
                        cycles.terrain(world), HUSKY_FOOTPRINT, arrival.path).max()))
                log.paths[k].append(arrival.position.tolist())
                log.arrivals.append(arrival.position.tolist())
                team_distance = float(np.sum(world.distances))
                if np.isfinite(arrival.value):  # a flipped rover reads nothing
                    record["step"]["refit"] = belief.add(arrival.position, arrival.value, team_distance, k, arrival.time)
                    for observer in observers:
                        observer.on_rover(k)
                        observer.on_belief(belief, team_distance, arrival.path, (arrival.position, arrival.value))
                for observer in observers:
                    observer.on_step(float(np.sum(cycles.share.usage(world))), config.budget)
                left = cycles.share.share - cycles.spent(world, k)
                if stops.after_arrival(k, record["step"], arrival.retired, float(world.distances[k]), left) is None:
                    ready.append(k)
                ready += waiting + short
                waiting, short = [], []
        finally:
            for observer in observers:
                observer.close()
        log.finish(stops, waiting)
        return log


class MissionLog:
    """What a mission recorded as it ran (plans, paths, waits, its status) and the
    :class:`EpisodeResult` it becomes."""

    def __init__(self, belief: Belief, recorder: MetricsRecorder, observers: list, positions: np.ndarray,
                 starts: np.ndarray):
        self.belief, self.recorder, self.observers, self.starts = belief, recorder, observers, starts
        self.plans, self.arrivals, self.waits, self.status = [], [], 0, "completed"
        # each rover's stops: where it stood after the reset (a lone rover), or its start (a team's), first
        self.paths = [[p.tolist()] for p in np.asarray(positions if len(starts) == 1 else starts)]
        self.rover_status: list[str] = []

    def planned(self, k: int) -> bool:
        """Whether rover ``k`` has planned a step."""
        return any(p["rover"] == k for p in self.plans)

    def finish(self, stops: StopRules, waiting: list) -> None:
        """Each rover's status once the loop ended, and the mission's: a mission no rover of
        which planned a step has the first rover's ``planned nothing`` status."""
        for k in waiting:
            stops.status[k] = "waiting: no segment clear of its teammates"
        self.rover_status = list(stops.status)
        if waiting and self.status == "completed":
            self.status = (f"stopped: rovers {', '.join(str(k + 1) for k in waiting)} had no segment clear of their "
                           f"teammates and no teammate was driving")
        if len(stops.status) == 1 and self.status == "completed" and stops.status[0] not in ("completed", "driving"):
            self.status = stops.status[0]  # a lone rover's stop is its mission's
        if not self.plans and self.status == "completed" and stops.status[0].startswith("planned nothing"):
            self.status = stops.status[0] if len(stops.status) == 1 else f"no rover planned (rover 1: {stops.status[0]})"

    def result(self, config: EpisodeConfig, identity: dict, world, wall_time_s: float) -> "EpisodeResult":
        lone = config.rovers == 1
        steps = [p for p in self.plans if "step" in p]
        physics, distances = world.physics_summary(), np.asarray(world.distances, dtype=float)
        # Energy is recorded where it was measured: an energy budget's run (in the kinematic world
        # the energy model is the truth) and a world whose physics reports it (MuJoCo's); a
        # distance run in the kinematic world records what it did before energy budgets.
        measured = hasattr(world, "energies") and (config.budget_kind == "energy" or "energy" in (physics or {}))
        energies = np.asarray(world.energies, dtype=float) if measured else None
        if not measured:
            for p in steps:
                for key in ENERGY_STEP_KEYS:
                    p["step"].pop(key, None)
            self.recorder.history.pop("energy", None)
        records = [p["step"] if lone else dict(p["step"], rover=p["rover"], time=p["time"], arrival=p["arrival"])
                   for p in steps]
        team = None if lone else {
            "rovers": config.rovers, "starts": np.asarray(self.starts).tolist(), "budget_sharing": config.budget_sharing,
            "team_fantasies": config.team_fantasies, "separation": SEPARATION, "mission_time": world.mission_time(),
            "waits": self.waits, "rover_contacts": None if physics is None else physics["rover_contacts"],
            "per_rover": [{"distance": float(distances[k]), **({} if energies is None else {"energy": float(energies[k])}),
                           "status": self.rover_status[k],
                           "samples": sum(1 for s in self.belief.samples if s.get("rover") == k),
                           "executed_path": self.paths[k]} for k in range(config.rovers)]}
        return EpisodeResult(
            run_hash=EpisodeConfig.hash_of(identity), identity=identity, config=config.to_dict(), status=self.status,
            path_length=float(distances.sum()), samples=self.belief.samples, metrics=self.recorder.history,
            executed_path=self.paths[0] if lone else self.arrivals, plans=records,
            plan_times_s=[p["plan"].time_s for p in steps], final_gp=self.belief.summary(), physics=physics,
            video=next((o.record() for o in self.observers if isinstance(o, VideoRecorder)), None),
            wall_time_s=wall_time_s, fallbacks=sum(r["fallback"] for r in records), team=team,
            energy=None if energies is None else float(energies.sum()))


def plan_record(plan, arrival, predicted_energy: float | None = None) -> dict:
    """A planning cycle as the results record it: the plan, what the world did with it (its
    :class:`~rover_env.contract.Arrival`), (set by the loop) the refit its reading triggered,
    and the energy: Wh the step drew (``step_energy``: drive, brake and reading), its reading
    alone (``reading_energy``) and the planner's prediction of both (``predicted_energy``, None
    without an energy budget); :meth:`MissionLog.result` keeps these where energy was measured."""
    return {"via_points": plan.via_points.tolist(),
            "first_segment": plan.first_segment[::4].tolist() + [plan.first_segment[-1].tolist()],
            "score": _finite_or_none(plan.score),
            "feasible": plan.feasible, "nfev": plan.nfev, "message": plan.message,
            "fallback": bool(plan.fallback),
            "planned_length": polyline_length(plan.first_segment),
            "driven_path": thinned(arrival.path).tolist(),
            "step_distance": float(arrival.distance),
            "step_status": arrival.status,
            "tracking_error": tracking_error(plan.first_segment, arrival.path),
            "refit": None,
            "step_energy": float(getattr(arrival, "energy", 0.0)),
            "reading_energy": float(getattr(arrival, "reading_energy", 0.0)),
            "predicted_energy": predicted_energy}


def fit_record(fit, warm: bool = False) -> dict:
    """A refit as the results record it: its MAP loss, the readings it saw, its constant mean
    (standardised units) and the hyperparameters that ended on a bound; with ``gp_fit = "warm"``
    (``warm``) also whether it ran the screened search (the warm start was stale); the sparse
    belief's also ``fit_readings``, the readings its MAP loss and evaluations are of."""
    record = {"num_observations": fit.posterior.num_observations, "loss": fit.loss,
              "constant_mean": fit.posterior.constant_mean, "at_bounds": list(fit.at_bounds)}
    if warm:
        record["screened"] = fit.screened
    if fit.fit_readings is not None:
        record["fit_readings"] = fit.fit_readings
    return record


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None
