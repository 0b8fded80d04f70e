"""The receding-horizon episode: plan, execute the first segment, measure, update, replan.

One loop for every world with the ``explore`` interface (:mod:`rover_env.explore_interface`).
"""

from __future__ import annotations

import time

import numpy as np

from planners import (ObjectiveState, PlanningProblem, SplineBasis, TrajectoryScorer, fit_gp,
                      make_objective, make_planner)
from planners.de import DEPlanner
from rover_env import KinematicExploreEnv, load_field

from .config import EpisodeConfig
from .metrics import MapMetrics

MAX_STEPS = 100_000
MAX_IDLE_STEPS = 20  # steps in a row that move the rover less than a millimetre


def make_world(config: EpisodeConfig, field, seed: int):
    return KinematicExploreEnv(
        field, budget=config.budget, start=config.start, num_initial=config.num_initial,
        sensor_noise_std=config.sensor_noise_std, min_step_length=config.min_segment_length,
        seed=seed,
    )


def episode_seeds(seed: int) -> tuple[int, np.random.Generator]:
    """The world's seed and the planner's generator, both derived from the episode seed."""
    world_seq, planner_seq = np.random.SeedSequence(seed).spawn(2)
    return int(world_seq.generate_state(1)[0]), np.random.default_rng(planner_seq)


def run_episode(config: EpisodeConfig, progress=None, on_cycle=None) -> dict:
    """Run one episode and return its results (JSON-ready).

    Args:
        config: the settings (validated here).
        progress: optional callable ``progress(traveled_m, budget_m)`` after each step.
        on_cycle: optional callable ``on_cycle(scorer, plan)`` after each planning cycle, with
            the cycle's scorer (belief, pose, budget) and the plan that will be executed.
    """
    config.validate()
    t_start = time.perf_counter()
    field = load_field(config.field)
    domain = np.asarray(field.domain, dtype=float)
    world_seed, planner_rng = episode_seeds(config.seed)
    env = make_world(config, field, world_seed)
    objective = None if config.objective == "coverage" else make_objective(config.objective)
    planner = make_planner(config.planner, config.objective)
    de = planner if isinstance(planner, DEPlanner) else getattr(planner, "de", None)
    if de is not None:
        de.maxiter, de.popsize = config.de_maxiter, config.de_popsize
    basis = SplineBasis(config.horizon)
    metrics = MapMetrics(field, config.metric_resolution)
    fixed_noise = config.sensor_noise_std**2 if config.fixed_noise else None

    timestep = env.reset()
    obs = timestep.observation
    points = [p.tolist() for p in obs["initial_positions"]]
    values = obs["initial_values"].tolist()
    samples = [{"x": p[0], "y": p[1], "value": v, "path_length": 0.0, "initial": True}
               for p, v in zip(points, values)]
    fit = fit_gp(domain, np.array(points), np.array(values), fixed_noise_variance=fixed_noise)
    posterior, since_fit, refits = fit.posterior, 0, 1
    history = {"path_length": [], "rmse": [], "simple_regret": [], "num_observations": []}

    def record(traveled: float) -> None:
        rmse, regret = metrics.evaluate(posterior)
        history["path_length"].append(traveled)
        history["rmse"].append(rmse)
        history["simple_regret"].append(regret)
        history["num_observations"].append(posterior.num_observations)

    record(0.0)
    plans, plan_times, executed = [], [], [obs["position"].tolist()]
    status, idle = "completed", 0
    while not timestep.last():
        if len(plans) >= MAX_STEPS:
            status = f"stopped: more than {MAX_STEPS} steps"
            break
        traveled = float(obs["traveled_distance"][0])
        problem = PlanningProblem(
            domain, obs["position"].copy(), traveled, config.budget, config.max_segment_length,
            config.horizon, config.min_segment_length,
        )
        state = ObjectiveState(posterior.best_observed_value, problem.progress, config.sensor_noise_std)
        scorer = TrajectoryScorer(posterior, objective, state, problem, basis)
        plan = planner.plan(scorer, planner_rng)
        if on_cycle is not None:
            on_cycle(scorer, plan)
        timestep = env.step(plan.first_segment)
        obs = timestep.observation
        plan_times.append(plan.time_s)
        plans.append({"via_points": plan.via_points.tolist(),
                      "first_segment": plan.first_segment[::4].tolist() + [plan.first_segment[-1].tolist()],
                      "score": _finite_or_none(plan.score),
                      "feasible": plan.feasible, "nfev": plan.nfev, "message": plan.message})
        executed.append(obs["position"].tolist())
        traveled = float(obs["traveled_distance"][0])
        idle = idle + 1 if obs["step_distance"][0] < 1e-3 else 0
        if obs["measurement_valid"][0] > 0:
            where, value = obs["measurement_position"].copy(), float(obs["measurement"][0])
            samples.append({"x": float(where[0]), "y": float(where[1]), "value": value,
                            "path_length": traveled, "initial": False})
            since_fit += 1
            if since_fit >= config.refit_every:
                all_points = np.array([[s["x"], s["y"]] for s in samples])
                all_values = np.array([s["value"] for s in samples])
                fit = fit_gp(domain, all_points, all_values, fixed_noise_variance=fixed_noise,
                             warm_start=posterior.hyperparameters)
                posterior, since_fit, refits = fit.posterior, 0, refits + 1
            else:
                posterior = posterior.condition(where[None], np.array([value]))
            record(traveled)
        if progress is not None:
            progress(traveled, config.budget)
        if idle >= MAX_IDLE_STEPS:
            status = f"stopped: the rover moved less than 1 mm in {MAX_IDLE_STEPS} steps in a row"
            break

    hyper, stdz = posterior.hyperparameters, posterior.standardisation
    return {
        "config": config.to_dict(),
        "status": status,
        "path_length": float(obs["traveled_distance"][0]),
        "samples": samples,
        "metrics": history,
        "executed_path": executed,
        "plans": plans,
        "plan_times_s": plan_times,
        "final_gp": {
            "lengthscales": list(hyper.lengthscales), "noise_variance": hyper.noise_variance,
            "y_mean": stdz.mean, "y_std": stdz.std, "domain": domain.tolist(), "refits": refits,
        },
        "wall_time_s": time.perf_counter() - t_start,
    }


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None
