"""A team's mission: several rovers sharing one GP belief and one budget, driving at once.

The loop is driven by the world's events (:class:`rover_env.fleet.FleetWorld`): each rover
that is stopped plans and commits its first segment; the world then runs until the next rover
stops, its reading goes into the one shared belief (refits counted on real readings, as for a
lone rover), and that rover plans again while the others keep driving.

A rover plans with (``team_fantasies = "on"``) the readings its teammates are driving to, the
ends of their committed segments, in its belief as fantasies: the GP conditioned on its own
mean there, which leaves the mean alone and shrinks the variance, as along the paper's fantasy
path; ``y_best`` comes from the real readings only. Its first segment must keep
:data:`~rover_env.fleet.SEPARATION` m from every teammate's committed segment and from every
stopped teammate (a constraint of the planning problem, so every planner meets it; from a
teammate it is already closer to, it keeps its distance); a rover with no feasible plan waits,
without a reading, until the next teammate stops. The budget it plans with is the team's remainder
(``team``) or its own share's (``per-rover``).

The team's distance recorded with each reading (``path_length`` of the samples and metrics) is
the budget spent when it arrived: every rover's distance driven or under way. A rover that
steps less than a tenth of delta twenty times in a row stops, as a lone rover would.

``K = 1`` is the lone rover's loop (:class:`evaluation.episode.Episode`), not this one.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from planners import ObjectiveState, PlanningProblem, SplineBasis, TrajectoryScorer, make_objective, make_planner
from planners.objectives import OutputCheck
from rover_env.explore_interface import SEGMENT_SAMPLES, STEP_STATUS
from rover_env.fleet import SEPARATION

from .components import WORLDS
from .config import EpisodeConfig
from .episode import (IDLE_FRACTION, MAX_HELD_STEPS, MAX_IDLE_STEPS, MAX_STEPS, Belief, Episode, EpisodeResult,
                      MetricsRecorder, VideoRecorder, plan_record)
from .metrics import MapMetrics


class FleetEpisode(Episode):
    """One team mission of ``config`` (``rovers >= 2``): :class:`~evaluation.episode.Episode`
    with the team's world and loop; :meth:`run` returns its
    :class:`~evaluation.episode.EpisodeResult`, with ``team`` filled in."""

    def __init__(self, config: EpisodeConfig, video=None, observers=()):
        super().__init__(config, video, observers)
        if self.config.rovers < 2:
            raise ValueError("a fleet episode needs rovers >= 2; one rover runs evaluation.episode.Episode")

    def _make_world(self, field, seed: int):
        """The config's :class:`rover_env.fleet.FleetWorld`: its world's ``fleet`` factory."""
        config = self.config
        component = WORLDS.get(config.world)
        terrain = {"terrain": config.terrain} if getattr(component.factory, "has_terrain", False) else {}
        return component.factory.fleet(
            field, seed, starts=config.team_starts(field.domain), budget=config.budget,
            sharing=config.budget_sharing, num_initial=config.num_initial, sensor_noise_std=config.sensor_noise_std,
            min_step_length=config.min_segment_length, **terrain, **component.resolve(config.world_params))

    def _run(self, world, field, planner_rng, identity, t_start) -> EpisodeResult:
        config, rovers = self.config, self.config.rovers
        starts = config.team_starts(field.domain)
        domain = np.asarray(field.domain, dtype=float)
        objective = make_objective(config.objective, config.objective_params)
        output_check = OutputCheck(config.objective)  # the objective's first output, once per mission
        planner = make_planner(config.planner, config.planner_params)
        basis = SplineBasis(config.horizon)
        share = config.budget if config.budget_sharing == "team" else config.budget / rovers
        recorder = MetricsRecorder(MapMetrics(field, config.metric_resolution), world.mission_time)
        observers = [recorder, *self.extra_observers]
        if self.video is not None:
            observers.append(VideoRecorder(world, self.video, recorder, config.budget))

        initial_positions, initial_values = world.reset()
        belief = Belief(config, domain, initial_positions.tolist(), initial_values.tolist())
        for sample in belief.samples:
            sample.update(rover=None, mission_time=0.0)
        for observer in observers:
            observer.on_belief(belief, 0.0)

        plans, executed, in_flight = [], [], {}  # in_flight: rover -> its committed plan's record
        paths = [[starts[k].tolist()] for k in range(rovers)]
        status_of = ["driving"] * rovers
        idle = [0] * rovers  # steps in a row shorter than a tenth of delta, per rover (StopRules' rules)
        held = [0] * rovers  # steps in a row that ended stuck or timed out
        idle_step = IDLE_FRACTION * config.min_segment_length
        ready, waiting, short, waits, status = list(range(rovers)), [], [], 0, "completed"
        try:
            while True:
                for k in sorted(ready):
                    if world.budget_left(k) < config.min_segment_length:
                        if any(world.committed(j) is not None for j in range(rovers)):
                            short.append(k)  # a teammate's claim may yet fall (MuJoCo's allotments)
                        else:
                            status_of[k] = "completed"
                        continue
                    if len(plans) >= MAX_STEPS:
                        status = f"stopped: more than {MAX_STEPS} steps"
                        break
                    driving = tuple(world.committed(j) for j in range(rovers) if j != k and world.committed(j) is not None)
                    parked = tuple(world.positions[j][None].copy() for j in range(rovers)
                                   if j != k and world.committed(j) is None)
                    teammates = driving + parked
                    traveled = float(world.distances.sum()) if config.budget_sharing == "team" else float(world.distances[k])
                    problem = PlanningProblem(
                        domain, world.positions[k].copy(), traveled, share, config.max_segment_length, config.horizon,
                        config.min_segment_length, config.search_box, SEGMENT_SAMPLES,
                        teammate_segments=teammates, separation=SEPARATION)
                    state = ObjectiveState(belief.best_value, problem.progress, config.sensor_noise_std)
                    posterior = belief.posterior
                    if driving and config.team_fantasies == "on":
                        ends = np.array([segment[-1] for segment in driving])
                        posterior = posterior.condition(ends, posterior.predict(ends)[0])
                    scorer = TrajectoryScorer(posterior, objective, state, problem, basis, output_check)
                    scorer.check_output()
                    plan = planner.plan(scorer, planner_rng)
                    if not plan.feasible and teammates and _clear_alone(scorer, plan):
                        waiting.append(k)  # no segment keeps clear of the teammates: wait
                        waits += 1
                        continue
                    for observer in observers:
                        observer.on_rover(k)
                        observer.on_plan(scorer, plan)
                    world.commit(k, plan.first_segment)
                    in_flight[k] = {"rover": k, "time": world.mission_time(), "plan": plan}
                    plans.append(in_flight[k])
                ready = []
                if status != "completed" or all(world.committed(k) is None for k in range(rovers)):
                    for k in short:
                        status_of[k] = "completed"
                    break
                arrival = world.advance()
                k = arrival.rover
                record = in_flight.pop(k)
                record["step"] = plan_record(record["plan"], arrival.path, {
                    "step_distance": np.array([arrival.distance]), "step_status": np.array([STEP_STATUS[arrival.status]])})
                record["arrival"] = arrival.time
                paths[k].append(arrival.position.tolist())
                executed.append(arrival.position.tolist())
                team_distance = float(world.distances.sum())
                if arrival.status != "flipped":
                    record["step"]["refit"] = belief.add(arrival.position, arrival.value, team_distance)
                    belief.samples[-1].update(rover=k, mission_time=arrival.time)
                    for observer in observers:
                        observer.on_rover(k)
                        observer.on_belief(belief, team_distance, arrival.path, (arrival.position, arrival.value))
                for observer in observers:
                    observer.on_step(team_distance, config.budget)
                # Nothing builds a step of exactly delta/10.
                idle[k] = idle[k] + 1 if arrival.distance < idle_step else 0
                held[k] = held[k] + 1 if arrival.status in ("stuck", "timeout") else 0
                if arrival.status == "flipped":
                    status_of[k] = f"flipped: it rolled over after {world.distances[k]:.1f} m and plans no more"
                elif held[k] >= MAX_HELD_STEPS:
                    status_of[k] = f"stopped: {MAX_HELD_STEPS} steps in a row ended stuck or timed out"
                elif arrival.retired:
                    status_of[k] = "completed"
                elif idle[k] >= MAX_IDLE_STEPS:
                    status_of[k] = (f"stopped: it moved less than {idle_step:.3g} m (a tenth of delta) in "
                                    f"{MAX_IDLE_STEPS} steps in a row")
                else:
                    ready.append(k)
                ready += waiting + short
                waiting, short = [], []
        finally:
            for observer in observers:
                observer.close()

        for k in waiting:
            status_of[k] = "waiting: no segment clear of its teammates"
        if waiting and status == "completed":
            status = (f"stopped: rovers {', '.join(str(k + 1) for k in waiting)} had no segment clear of their "
                      f"teammates and no teammate was driving")
        steps = [dict(p["step"], rover=p["rover"], time=p["time"], arrival=p["arrival"]) for p in plans if "step" in p]
        team_distance = float(world.distances.sum())
        physics = world.physics_summary()
        team = {"rovers": rovers, "starts": starts.tolist(), "budget_sharing": config.budget_sharing,
                "team_fantasies": config.team_fantasies, "separation": SEPARATION, "mission_time": world.mission_time(),
                "waits": waits, "rover_contacts": None if physics is None else physics["rover_contacts"],
                "per_rover": [{"distance": float(world.distances[k]), "status": status_of[k],
                               "samples": sum(1 for s in belief.samples if s.get("rover") == k),
                               "executed_path": paths[k]} for k in range(rovers)]}
        return EpisodeResult(
            run_hash=EpisodeConfig.hash_of(identity), identity=identity, config=config.to_dict(),
            status=status, path_length=team_distance, samples=belief.samples, metrics=recorder.history,
            executed_path=executed, plans=steps, plan_times_s=[p["plan"].time_s for p in plans if "step" in p],
            final_gp=belief.summary(),
            physics=physics, video=next((o.record() for o in observers if isinstance(o, VideoRecorder)), None),
            wall_time_s=time.perf_counter() - t_start, team=team, fallbacks=sum(s["fallback"] for s in steps))


def _clear_alone(scorer: TrajectoryScorer, plan) -> bool:
    """Whether ``plan``, infeasible, would be feasible without its teammates' segments: the
    separation alone rules it out."""
    alone = dataclasses.replace(scorer.problem, teammate_segments=())
    return bool(dataclasses.replace(scorer, problem=alone).score(plan.via_points[None]).feasible[0])
