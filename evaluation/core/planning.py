"""Each planning cycle of a mission, built in one place (:class:`PlanningCycles`): the
objective, the planner, the spline basis and the output check once per mission; per cycle the
rover's :class:`~planners.paths.PlanningProblem` (pose, share of the budget, teammates' segments,
the ground and the slope limit) and its scorer; and the plan, searched again while it breaks the
slope limit. The rover's footprint (:data:`HUSKY_FOOTPRINT`) and the slope limit it holds."""

from __future__ import annotations

import dataclasses

import numpy as np

from planners import PlanningProblem, SplineBasis, TrajectoryScorer, make_objective, make_planner
from planners.energy import TerrainGrid
from planners.objectives import OutputCheck
from planners.traversability import MAX_SLOPE_LIMIT_DEG, Footprint, SlopeLimit, slope_excess
from rover_env.contract import BudgetShare
from rover_env.fleet import SEPARATION
from rover_env.husky import TRACK, WHEELBASE

from .belief import Belief
from .config import ConfigError, EpisodeConfig
from .settings import DEFAULT_MAX_SLOPE_DEG


HUSKY_FOOTPRINT = Footprint(WHEELBASE / 2, TRACK / 2)  # m: the wheel contacts about the rover's centre


NO_TRAVERSABLE_PLAN = "no traversable plan"  # PlanningCycles.plan: the slope limit rules out every plan found


# Searches a cycle may run before a rover whose every plan breaks the slope limit stops: the
# planners are random and the forbidden ground is not convex, so one failed search is not proof.
SLOPE_ATTEMPTS = 3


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
