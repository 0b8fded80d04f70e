"""The receding-horizon episode: plan, execute the first segment, measure, update, replan.

One loop for every world with the ``explore`` interface (:mod:`rover_env.explore_interface`):
the kinematic world and the MuJoCo ``explore`` task. Budget and readings come from the world's
observations (in MuJoCo: the distance the chassis really moved, and the reading at the pose
where it stopped). Each step's driven path (the world's ``last_step_path``) is recorded beside
the planned segment with its tracking error.
"""

from __future__ import annotations

import time

import numpy as np

from planners import (ObjectiveState, PlanningProblem, SplineBasis, TrajectoryScorer, fit_gp,
                      make_objective, make_planner)
from planners.de import DEPlanner
from planners.paths import polyline_length
from rover_env import KinematicExploreEnv, load_field
from rover_env.explore_interface import STEP_STATUS

from .config import ConfigError, EpisodeConfig
from .metrics import MapMetrics, tracking_error

MAX_STEPS = 100_000
MAX_IDLE_STEPS = 20  # steps in a row that move the rover less than a millimetre
MAX_HELD_STEPS = 20  # steps in a row that end stuck or timed out
DRIVEN_PATH_SPACING = 0.2  # m between the driven-path points kept in the results
STATUS_NAMES = {code: name for name, code in STEP_STATUS.items()}


def make_world(config: EpisodeConfig, field, seed: int):
    """The config's world with the ``explore`` interface, seeded by ``seed``."""
    settings = dict(budget=config.budget, start=config.start, num_initial=config.num_initial,
                    sensor_noise_std=config.sensor_noise_std, min_step_length=config.min_segment_length)
    if config.world == "kinematic":
        return KinematicExploreEnv(field, seed=seed, **settings)
    import rover_env

    return rover_env.load("explore", task_kwargs={"field": field, "terrain": config.terrain,
                                                  "random": seed, **settings})


def step_path_of(env) -> np.ndarray:
    """``(K, 2)`` the path the rover moved along in the world's last step, metres."""
    return (env.task if hasattr(env, "task") else env).last_step_path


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


def run_episode(config: EpisodeConfig, progress=None, on_cycle=None, video=None) -> dict:
    """Run one episode and return its results (JSON-ready).

    Args:
        config: the settings (validated here).
        progress: optional callable ``progress(traveled_m, budget_m)`` after each step.
        on_cycle: optional callable ``on_cycle(scorer, plan)`` after each planning cycle, with
            the cycle's scorer (belief, pose, budget) and the plan that will be executed.
        video: optional :class:`evaluation.video.VideoOptions` to film the episode (the
            ``mujoco`` world only); filming does not change the results.
    """
    config.validate()
    if video is not None:
        video.validate()
        if config.world != "mujoco":
            raise ConfigError(f"a video needs the mujoco world, not {config.world!r} (add --world mujoco)")
    t_start = time.perf_counter()
    identity = config.identity()
    field = load_field(config.field)
    domain = np.asarray(field.domain, dtype=float)
    world_seed, planner_rng = episode_seeds(config.seed)
    env = make_world(config, field, world_seed)
    try:
        result = _run(config, field, domain, env, planner_rng, progress, on_cycle, video, t_start)
        return {"run_hash": EpisodeConfig.hash_of(identity), "identity": identity, **result}
    finally:
        if hasattr(env, "physics"):
            env.physics.free()  # the MuJoCo model, data and any GL context, now


def _run(config, field, domain, env, planner_rng, progress, on_cycle, video, t_start) -> dict:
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
    start_time = env.physics.data.time if hasattr(env, "physics") else 0.0
    points = [p.tolist() for p in obs["initial_positions"]]
    values = obs["initial_values"].tolist()
    samples = [{"x": p[0], "y": p[1], "value": v, "path_length": 0.0, "initial": True}
               for p, v in zip(points, values)]
    fit = fit_gp(domain, np.array(points), np.array(values), fixed_noise_variance=fixed_noise,
                 mean=config.gp_mean, starts=config.gp_fit)
    posterior, since_fit, refits, initial_fit = fit.posterior, 0, 1, fit
    history = {"path_length": [], "rmse": [], "simple_regret": [], "num_observations": []}

    def record(traveled: float) -> np.ndarray:
        """Append the belief's errors; return its mean on the metric grid."""
        mean = metrics.posterior_mean(posterior)
        rmse, regret = metrics.scores(mean)
        history["path_length"].append(traveled)
        history["rmse"].append(rmse)
        history["simple_regret"].append(regret)
        history["num_observations"].append(posterior.num_observations)
        return mean

    mean = record(0.0)
    film = None
    if video is not None:
        from .video import EpisodeVideo

        film = EpisodeVideo(env, video, metrics.xs, metrics.ys,
                            (float(metrics.truth.min()), float(metrics.truth.max())), config.budget,
                            metrics.as_image(mean), np.array(points))
    try:
        plans, plan_times, executed = [], [], [obs["position"].tolist()]
        status, idle, held = "completed", 0, 0
        while not timestep.last():
            if len(plans) >= MAX_STEPS:
                status = f"stopped: more than {MAX_STEPS} steps"
                break
            traveled = float(obs["traveled_distance"][0])
            problem = PlanningProblem(
                domain, obs["position"].copy(), traveled, config.budget, config.max_segment_length,
                config.horizon, config.min_segment_length, config.search_box,
            )
            best_value = (posterior.best_observed_value if config.y_best == "reading"
                          else posterior.best_mean_at_observations)
            state = ObjectiveState(best_value, problem.progress, config.sensor_noise_std)
            scorer = TrajectoryScorer(posterior, objective, state, problem, basis)
            plan = planner.plan(scorer, planner_rng)
            if on_cycle is not None:
                on_cycle(scorer, plan)
            if film is not None:  # Coverage has no fantasy path: show the segment it drives
                film.show_plan(plan.first_segment if objective is None else planned_path(scorer, plan))
            timestep = env.step(plan.first_segment)
            obs = timestep.observation
            driven = step_path_of(env)
            step_status = STATUS_NAMES[int(obs["step_status"][0])]
            plan_times.append(plan.time_s)
            plans.append({"via_points": plan.via_points.tolist(),
                          "first_segment": plan.first_segment[::4].tolist() + [plan.first_segment[-1].tolist()],
                          "score": _finite_or_none(plan.score),
                          "feasible": plan.feasible, "nfev": plan.nfev, "message": plan.message,
                          "planned_length": polyline_length(plan.first_segment),
                          "driven_path": thinned(driven).tolist(),
                          "step_distance": float(obs["step_distance"][0]),
                          "step_status": step_status,
                          "tracking_error": tracking_error(plan.first_segment, driven)})
            plans[-1]["refit"] = None
            executed.append(obs["position"].tolist())
            traveled = float(obs["traveled_distance"][0])
            idle = idle + 1 if obs["step_distance"][0] < 1e-3 else 0
            held = held + 1 if step_status in ("stuck", "timeout") else 0
            if obs["measurement_valid"][0] > 0:
                where, value = obs["measurement_position"].copy(), float(obs["measurement"][0])
                samples.append({"x": float(where[0]), "y": float(where[1]), "value": value,
                                "path_length": traveled, "initial": False})
                since_fit += 1
                if since_fit >= config.refit_every:
                    all_points = np.array([[s["x"], s["y"]] for s in samples])
                    all_values = np.array([s["value"] for s in samples])
                    fit = fit_gp(domain, all_points, all_values, fixed_noise_variance=fixed_noise,
                                 warm_start=posterior.hyperparameters, mean=config.gp_mean, starts=config.gp_fit)
                    posterior, since_fit, refits = fit.posterior, 0, refits + 1
                    plans[-1]["refit"] = _fit_record(fit)
                else:
                    posterior = posterior.condition(where[None], np.array([value]))
                mean = record(traveled)
                if film is not None:
                    film.show_belief(metrics.as_image(mean), posterior.train_points, driven, traveled,
                                     reading=(where, value))
            if progress is not None:
                progress(traveled, config.budget)
            if step_status == "flipped":
                status = f"flipped: the rover rolled over after {traveled:.1f} m; the episode ended there"
                break
            if held >= MAX_HELD_STEPS:
                status = (f"stopped: {MAX_HELD_STEPS} steps in a row ended stuck or timed out, "
                          f"{config.budget - traveled:.2f} m of budget left")
                break
            if idle >= MAX_IDLE_STEPS:
                why = ("each plan's segment ended within the controller's goal tolerance"
                       if all(p["step_status"] == "reached" for p in plans[-idle:]) else "it was held back")
                status = (f"stopped: the rover moved less than 1 mm in {MAX_IDLE_STEPS} steps in a row "
                          f"({why}), {config.budget - traveled:.2f} m of budget left")
                break
    finally:
        if film is not None:
            film.close()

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
            "constant_mean": hyper.constant_mean, "prior_mean": posterior.prior_mean,
            "initial_fit": _fit_record(initial_fit), "last_fit": _fit_record(fit),
        },
        "physics": _physics_summary(env, float(obs["traveled_distance"][0]), start_time),
        "video": None if film is None else {
            "path": str(video.path), "frames": film.frames, "camera": video.camera,
            "timelapse": video.timelapse, "still": None if video.still is None else str(video.still)},
        "wall_time_s": time.perf_counter() - t_start,
    }


def _fit_record(fit) -> dict:
    """A refit as the results record it: its MAP loss, the readings it saw, its constant mean
    (standardised units) and the hyperparameters that ended on a bound."""
    return {"num_observations": fit.posterior.num_observations, "loss": fit.loss,
            "constant_mean": fit.posterior.constant_mean, "at_bounds": list(fit.at_bounds)}


def _physics_summary(env, traveled: float, start_time: float):
    """The MuJoCo world's mission time (s, from the reset), the distance the rims rolled (m) and
    the slip (rim distance over chassis distance, minus 1); None for the kinematic world."""
    if not hasattr(env, "physics"):
        return None
    rim = env.physics.rim_distance()
    return {"simulated_seconds": float(env.physics.data.time - start_time), "rim_distance": rim,
            "slip": rim / traveled - 1.0 if traveled > 0 else 0.0}


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None
