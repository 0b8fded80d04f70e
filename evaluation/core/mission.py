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

The loop is built from small stages, each in its own module:

* :class:`~evaluation.core.belief.Belief`: the GP and its update rule (condition on each
  reading, refit every ``refit_every`` readings);
* :class:`~evaluation.core.planning.PlanningCycles`: each cycle's planning problem and scorer,
  built once;
* :class:`StopRules` (here): when a rover stops before its budget (flipped, held, idle), per rover;
* observers (:class:`~evaluation.core.recording.EpisodeObserver`): the metrics recorder, the
  progress callback, the per-cycle callback and (given by the CLI) the video, each told of
  beliefs, plans and steps;
* :class:`~evaluation.core.recording.MissionLog` and the
  :class:`~evaluation.core.recording.EpisodeResult` it becomes: what the results JSON holds,
  typed (a lone rover's file has no ``team``, and its plans and samples no rover or times).
"""

from __future__ import annotations

import time

import numpy as np

from planners.traversability import polyline_tilts, tilt_degrees
from rover_env.contract import contract_methods

from .belief import Belief
from .components import WORLDS, build_field
from .config import ConfigError, EpisodeConfig
from .metrics import MapMetrics
from .planning import HUSKY_FOOTPRINT, NO_TRAVERSABLE_PLAN, PlanningCycles, budget_share
from .recording import Callbacks, EpisodeResult, MetricsRecorder, MissionLog, MissionStart, plan_record

MAX_STEPS = 100_000
MAX_IDLE_STEPS = 20  # steps in a row that move the rover less than IDLE_FRACTION of delta
IDLE_FRACTION = 0.1  # J floors every segment at delta, so it cannot tell apart steps far shorter
MAX_HELD_STEPS = 20  # steps in a row that end stuck or timed out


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


def episode_seeds(seed: int) -> tuple[int, np.random.Generator]:
    """The world's seed and the planner's generator, both derived from the episode seed."""
    world_seq, planner_seq = np.random.SeedSequence(seed).spawn(2)
    return int(world_seq.generate_state(1)[0]), np.random.default_rng(planner_seq)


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


def run_episode(config: EpisodeConfig, progress=None, on_cycle=None, observers=()) -> dict:
    """Run one mission (one rover or a team) and return its results as JSON-ready data
    (:class:`EpisodeResult`).

    Args:
        config: the settings (validated here).
        progress: optional callable ``progress(traveled_m, budget_m)`` after each step.
        on_cycle: optional callable ``on_cycle(scorer, plan)`` after each planning cycle, with
            the cycle's scorer (belief, pose, budget) and the plan that will be executed.
        observers: more :class:`EpisodeObserver` (e.g. :class:`evaluation.reports.filming.VideoRecorder`,
            which films the mission; observing does not change the results).
    """
    return Mission(config, observers=[Callbacks(progress, on_cycle), *observers]).run().to_json()


class Mission:
    """One receding-horizon mission of ``config`` (``config.rovers >= 1``), with extra
    ``observers`` (each checks the config first); :meth:`run` returns its :class:`EpisodeResult`."""

    def __init__(self, config: EpisodeConfig, observers=()):
        self.config = config.validate()
        self.extra_observers = list(observers)
        for observer in self.extra_observers:
            observer.check(self.config)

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
        spent = None if cycles.energy is None else (lambda: float(np.sum(cycles.share.usage(world))))
        for observer in observers:
            observer.on_start(MissionStart(config, world, recorder, spent))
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


