"""What a mission records: its observers (:class:`EpisodeObserver`, told of beliefs, plans and
steps: the metrics recorder, the callbacks; the film is :mod:`evaluation.reports.filming`'s),
the log of what ran (:class:`MissionLog`) and the typed result it becomes
(:class:`EpisodeResult`: exactly what the results JSON holds), each plan's record
(:func:`plan_record`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planners import TrajectoryScorer
from planners.paths import polyline_length
from rover_env.fleet import SEPARATION

from .belief import Belief, finite_or_none
from .config import EpisodeConfig
from .metrics import MapMetrics, tracking_error
from .provenance import provenance

if TYPE_CHECKING:
    from .mission import StopRules


ENERGY_STEP_KEYS = ("step_energy", "reading_energy", "predicted_energy")  # Wh, each plan's record


DRIVEN_PATH_SPACING = 0.2  # m between the driven-path points kept in the results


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


class EpisodeObserver:
    """Told of the episode as it runs; every method does nothing unless overridden.

    ``on_belief(belief, traveled, driven, reading)``: after the first fit (``driven`` and
    ``reading`` None) and after each reading (``reading = (where (2,), value)``).
    ``on_plan(scorer, plan)``: after each planning cycle, before the plan is driven.
    ``on_step(traveled, budget)``: after each step. ``close()``: at the end, also on errors.
    ``on_rover(rover)``: before the plan or the reading of rover ``rover`` (0 alone), which the
    next call is about. ``check(config)``: when the mission is made, before anything runs
    (raise ConfigError, one line, for a config it cannot observe). ``on_start(start)``: once the
    world is reset, before the first belief (a :class:`MissionStart`). ``recorded()``: after
    the mission, what it adds to the results (``{"video": ...}``; ``{}`` by default).
    """

    def check(self, config: EpisodeConfig) -> None: ...

    def on_start(self, start: "MissionStart") -> None: ...

    def recorded(self) -> dict:
        return {}

    def on_rover(self, rover: int) -> None: ...

    def on_belief(self, belief: Belief, traveled: float, driven=None, reading=None) -> None: ...

    def on_plan(self, scorer: TrajectoryScorer, plan) -> None: ...

    def on_step(self, traveled: float, budget: float) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class MissionStart:
    """What an observer is told when a mission starts: its (validated) config, its world (reset),
    the metrics recorder (whose ``mean`` is the last belief's on its grid) and ``spent()``, the
    team's budget spent in its unit (None with a distance budget: the distance is ``traveled``)."""

    config: EpisodeConfig
    world: object
    recorder: "MetricsRecorder"
    spent: object = None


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
            video=next((o.recorded()["video"] for o in self.observers if "video" in o.recorded()), None),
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
            "score": finite_or_none(plan.score),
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
