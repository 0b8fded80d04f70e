"""``rover-ipp bench``: speed figures as JSON, medians of repeats.

* ``de_plan_cycle``: one DE plan (390 scored paths, paper settings) at N observations;
* ``casadi_plan_cycle``: one ``de+casadi`` plan at N = 60 with 8 starts, and NLP builds;
* ``team_plan_cycle``: a DE cycle at N = 60 with 3 teammates' fantasies and separation
  constraints, against a lone rover's on the same belief;
* ``energy_plan_cycle``: a DE cycle at N = 60 with an energy budget (J per Wh), on the flat,
  on a procedural terrain and on the crater terrain within the slope limit, against the
  distance budget's on the same belief;
* ``fantasy_matmul``: the scoring's dominant product ``(P n, N) x (N, N)`` in GFLOP/s as a dense
  product, its time by BLAS ``trmm`` (what the scoring runs), beside a plain square numpy
  matmul on this machine;
* ``gp_gradient``: the MAP loss + gradient, hand-written numpy against ``jax.jit(value_and_grad)``;
* ``gp_fit``: one MAP fit (:func:`planners.gp_fit.fit_gp`, constant mean) at N readings of the
  paper's field, with the screened starts (the default) and with the fixed starts only;
* ``large_belief``: at N = 500, 1,000 and 2,000 readings of the large site, for the exact and
  the sparse belief: a warm refit on the geometric schedule, the screened fit it replaces, and a
  DE planning cycle;
* ``kinematic_episode``: one 200 m aEFE episode;
* ``large_mission``: the large-mission experiment's aEFE mission (8 rovers, 1.2 km), exact and
  sparse, wall-clock seconds (skippable: about 15 minutes);
* ``sweep``: the full 7 methods x 20 seeds with 2 workers (skippable: it takes minutes);
* ``field_benchmark``: a stratified sample of the field-suite benchmark (7 methods x one test
  field of each family, 2 workers) and the whole 1,400-run benchmark's time projected from it
  (skippable);
* ``explore_physics``: the MuJoCo ``explore`` task driving scripted segments, no video:
  simulated seconds per wall-clock second;
* ``mujoco_episode``: one 200 m aEFE episode in MuJoCo, no video: mission seconds per
  wall-clock second, planning included;
* ``team_mujoco_episode``: the same for a team of 4 rovers sharing the 200 m budget;
* ``demo``: ``rover-ipp demo`` (a 200 m aEFE episode in MuJoCo filmed with the belief panel,
  figures, results) in a temporary folder, wall-clock seconds (skippable);
* ``rendering``: offscreen EGL frames at 640 x 480 from each camera, frames per second;
* ``cli_startup``: ``rover-ipp --help`` and two bad inputs answered, seconds from the start of
  the process (and as a multiple of a bare Python start).

The study's interface is :data:`STUDY` (:class:`~evaluation.studies.base.Study`). This module
imports only the standard library and light modules when it loads; each benchmark imports
what it measures.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from . import LISTED
from .base import Study, comma_list, no_configs
from .bench_worlds import (bench_cli_startup, bench_demo, bench_explore_physics, bench_field_benchmark,
                           bench_kinematic_episode, bench_mujoco_episode, bench_rendering, bench_sweep,
                           bench_team_mujoco_episode, median_time)

if TYPE_CHECKING:
    import numpy as np


def _belief(num_observations: int, seed: int = 0):
    import numpy as np

    from planners import fit_gp
    from rover_env import default_field

    field = default_field()
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 20.0, (num_observations, 2))
    values = field(points) + 0.3 * rng.normal(size=num_observations)
    return field, fit_gp(np.asarray(field.domain), points, values).posterior


def bench_de_plan_cycle(sizes=(20, 60, 150, 500), repeats: int = 21) -> dict:
    import numpy as np

    from planners import DEPlanner, PlanningProblem, TrajectoryScorer, make_objective

    out = {}
    for n in sizes:
        field, posterior = _belief(n)
        problem = PlanningProblem(np.asarray(field.domain), np.array([10.0, 10.0]), 50.0, 200.0)
        scorer = TrajectoryScorer.for_cycle(posterior, make_objective("aefe"), problem, posterior.best_observed_value)
        planner, rng = DEPlanner(), np.random.default_rng(0)
        planner.plan(scorer, rng)
        times = [planner.plan(scorer, rng).time_s for _ in range(repeats)]
        out[str(n)] = {"median_s": float(np.median(times)), "p90_s": float(np.percentile(times, 90)),
                       "scored_paths": planner.plan(scorer, rng).nfev}
    return out


def bench_casadi_plan_cycle(num_observations: int = 60, starts: int = 8, repeats: int = 9) -> dict:
    """``de+casadi`` at N observations with ``starts`` starts; NLP builds counted."""
    import numpy as np

    from planners import CasadiPlanner, DEPlanner, PlanningProblem, TrajectoryScorer, make_objective

    field, posterior = _belief(num_observations)
    problem = PlanningProblem(np.asarray(field.domain), np.array([10.0, 10.0]), 50.0, 200.0)
    scorer = TrajectoryScorer.for_cycle(posterior, make_objective("aefe"), problem, posterior.best_observed_value)
    planner, rng = CasadiPlanner(starts=starts, seed_with_de=True), np.random.default_rng(0)
    t0 = time.perf_counter()
    planner.plan(scorer, rng)  # builds the NLP for this padded size
    first = time.perf_counter() - t0
    results = [planner.plan(scorer, rng) for _ in range(repeats)]
    de = [DEPlanner().plan(scorer, np.random.default_rng(k)).score for k in range(repeats)]
    return {"num_observations": num_observations, "starts": starts,
            "median_s": float(np.median([r.time_s for r in results])),
            "p90_s": float(np.percentile([r.time_s for r in results], 90)),
            "first_call_with_build_s": first, "nlp_builds": planner.builds,
            "median_score_ratio_to_de": float(np.median([r.score for r in results]) / np.median(de))}


def bench_horizon_cycles(horizons=(2, 3, 5, 8), num_observations: int = 60, repeats: int = 5) -> dict:
    """Each planner's cycle at ``n`` via-points (N = 60, default settings): median time, and
    its median J over DE's at the same n (DE measured in the same run)."""
    import numpy as np

    from planners import PlanningProblem, TrajectoryScorer, make_objective, make_planner

    field, posterior = _belief(num_observations)
    out = {}
    for n in horizons:
        problem = PlanningProblem(np.asarray(field.domain), np.array([10.0, 10.0]), 50.0, 200.0, horizon=n)
        scorer = TrajectoryScorer.for_cycle(posterior, make_objective("aefe"), problem, posterior.best_observed_value)
        row, de_scores = {}, None
        for name in ("de", "casadi", "de+casadi"):
            planner = make_planner(name)
            planner.plan(scorer, np.random.default_rng(0))  # builds its NLP
            results = [planner.plan(scorer, np.random.default_rng(k)) for k in range(repeats)]
            scores = [r.score for r in results]
            de_scores = de_scores or scores
            row[name] = {"median_s": float(np.median([r.time_s for r in results])),
                         "median_score_ratio_to_de": float(np.median(scores) / np.median(de_scores))}
        out[str(n)] = row
    return out


def bench_team_plan_cycle(num_observations: int = 60, teammates: int = 3, repeats: int = 21) -> dict:
    """A DE cycle at N = 60 for a rover with ``teammates`` driving: its belief conditioned on
    their segments' ends (mean-valued fantasies) and its first segment kept 1.5 m from their
    segments, against a lone rover's cycle on the same belief (same rng draws)."""
    import numpy as np

    from planners import DEPlanner, PlanningProblem, TrajectoryScorer, make_objective
    from rover_env.fleet import SEPARATION

    field, posterior = _belief(num_observations)
    angles = np.arange(teammates) * 2 * np.pi / teammates
    segments = tuple(np.linspace(10.0 + 4.0 * np.array([np.cos(a), np.sin(a)]),
                                 10.0 + 7.0 * np.array([np.cos(a), np.sin(a)]), 32) for a in angles)
    times = {}
    for name, team in (("lone", ()), ("team", segments)):
        problem = PlanningProblem(np.asarray(field.domain), np.array([10.0, 10.0]), 50.0, 200.0,
                                  teammate_segments=team, separation=SEPARATION)
        def cycle(k, problem=problem, team=team):
            belief = posterior
            if team:  # the fantasies are part of the cycle's cost
                ends = np.array([s[-1] for s in team])
                belief = belief.condition(ends, belief.predict(ends)[0])
            scorer = TrajectoryScorer.for_cycle(belief, make_objective("aefe"), problem, posterior.best_observed_value)
            return DEPlanner().plan(scorer, np.random.default_rng(k))

        cycle(0)
        times[name] = []
        for k in range(repeats):
            t0 = time.perf_counter()
            cycle(k)
            times[name].append(time.perf_counter() - t0)
    lone, team = float(np.median(times["lone"])), float(np.median(times["team"]))
    return {"num_observations": num_observations, "teammates": teammates, "lone_median_s": lone,
            "team_median_s": team, "ratio": team / lone}


def bench_energy_plan_cycle(num_observations: int = 60, repeats: int = 21) -> dict:
    """A DE cycle at N = 60 with an energy budget (J per Wh; the energy model's segments, on the
    flat and on a procedural terrain's heights) against the same cycle with a distance budget
    (J per metre), on one belief with the same rng draws: medians and their ratios. The energy
    model is the shipped fit; 5 of a 20 Wh budget spent, the rover facing +x. ``energy_slope``:
    the same on the crater terrain with the default slope limit (binding there), the rover 1.5 m
    outside the richest crater's rim; ``energy_slope_plain``: at the domain's centre, on the
    plain between the craters."""
    import numpy as np

    from planners import DEPlanner, PlanningProblem, TerrainGrid, TrajectoryScorer, make_objective
    from rover_env.terrain import EXTENT, crater_heights, crater_layout, procedural_heights

    from ..core.settings import DEFAULT_MAX_SLOPE_DEG
    from ..core.energy import calibrated_coefficients, energy_model
    from ..core.planning import slope_limit

    field, posterior = _belief(num_observations)
    model = energy_model(calibrated_coefficients()[0], 2.0, 20.0)
    ground = TerrainGrid(procedural_heights(np.random.RandomState(0)), (EXTENT, EXTENT))
    domain, start = np.asarray(field.domain), np.array([10.0, 10.0])
    problems = {"distance": PlanningProblem(domain, start, 50.0, 200.0),
                "energy_flat": PlanningProblem(domain, start, 5.0, 20.0, energy=model, heading=0.0),
                "energy_terrain": PlanningProblem(domain, start, 5.0, 20.0, energy=model, heading=0.0, terrain=ground)}
    crater = crater_layout()[0]
    near = np.array(crater.centre) + np.array([crater.radius + 1.5, 0.0])
    craters = TerrainGrid(crater_heights(), (EXTENT, EXTENT))
    problems["energy_slope"] = PlanningProblem(domain, near, 5.0, 20.0, energy=model, heading=0.0, terrain=craters,
                                               slope_limit=slope_limit(DEFAULT_MAX_SLOPE_DEG))
    problems["energy_slope_plain"] = PlanningProblem(domain, start, 5.0, 20.0, energy=model, heading=0.0,
                                                     terrain=craters, slope_limit=slope_limit(DEFAULT_MAX_SLOPE_DEG))
    assert problems["energy_slope"].slope_binds
    out = {"num_observations": num_observations}
    scorers = {name: TrajectoryScorer.for_cycle(posterior, make_objective("aefe"), problem,
                                                posterior.best_observed_value) for name, problem in problems.items()}
    for scorer in scorers.values():
        DEPlanner().plan(scorer, np.random.default_rng(0))
    plans = {name: [] for name in problems}
    for k in range(repeats):  # interleaved, so that a busy spell of the machine falls on every case alike
        for name, scorer in scorers.items():
            plans[name].append(DEPlanner().plan(scorer, np.random.default_rng(k)))
    for name, cycles in plans.items():
        out[f"{name}_median_s"] = float(np.median([plan.time_s for plan in cycles]))
        out[f"{name}_per_path_us"] = float(np.median([1e6 * plan.time_s / plan.nfev for plan in cycles]))
    for name in ("energy_flat", "energy_terrain", "energy_slope", "energy_slope_plain"):  # per scored path too
        out[f"{name}_ratio"] = out[f"{name}_median_s"] / out["distance_median_s"]
        out[f"{name}_per_path_ratio"] = out[f"{name}_per_path_us"] / out["distance_per_path_us"]
    return out


def bench_fantasy_matmul(sizes=(60, 500), queries: int = 90, repeats: int = 201) -> dict:
    import numpy as np

    from planners.gp import times_lower_transposed

    out = {}
    rng = np.random.default_rng(0)
    for n in sizes:
        cross, inv = rng.normal(size=(queries, n)), np.tril(rng.normal(size=(n, n)))
        seconds = median_time(lambda: cross @ inv.T, repeats)
        triangular = median_time(lambda: times_lower_transposed(cross, inv), repeats)
        out[str(n)] = {"median_s": seconds, "gflops": 2.0 * queries * n * n / seconds / 1e9,
                       "trmm_median_s": triangular}
    a, b = rng.normal(size=(1024, 1024)), rng.normal(size=(1024, 1024))
    seconds = median_time(lambda: a @ b, 15)
    out["numpy_matmul_1024"] = {"median_s": seconds, "gflops": 2.0 * 1024**3 / seconds / 1e9}
    return out


def bench_gp_gradient(sizes=(20, 50, 100, 200), repeats: int = 51) -> dict:
    import numpy as np

    from planners.gp import normalise
    from planners.gp_fit import negative_log_posterior
    from planners.gp_jax import value_and_grad_jit

    jitted = value_and_grad_jit()
    out = {}
    for n in sizes:
        field, posterior = _belief(n)
        inputs = normalise(posterior.train_points, posterior.domain)
        targets = np.asarray(posterior.train_targets)
        theta = posterior.hyperparameters.to_log()
        jax_call = lambda: [np.asarray(v) for v in jitted(theta, inputs, targets)]  # noqa: E731
        t0 = time.perf_counter()
        jax_call()  # compiles for this N: every refit at a new N pays this once
        compile_s = time.perf_counter() - t0
        out[str(n)] = {
            "jax_first_call_s": compile_s,
            "numpy_s": median_time(lambda: negative_log_posterior(theta, inputs, targets), repeats),
            "jax_s": median_time(jax_call, repeats),
        }
    return out


def bench_gp_fit(sizes=(60, 300), repeats: int = 7) -> dict:
    import numpy as np

    from planners import fit_gp
    from rover_env import default_field

    field, rng = default_field(), np.random.default_rng(0)
    out = {}
    for n in sizes:
        points = rng.uniform(0.0, 20.0, (n, 2))
        values = field(points) + 0.3 * rng.normal(size=n)
        domain = np.asarray(field.domain)
        out[str(n)] = {f"{starts}_median_s": median_time(lambda: fit_gp(domain, points, values, starts=starts), repeats)
                       for starts in ("screened", "fixed")}
    return out


def _large_site_readings(num_observations: int, seed: int = 0):
    """``num_observations`` noisy readings uniform over the large-mission site (the
    ``large-bumps`` field, 60 m x 60 m): ``(field, points (N, 2) m, values (N,))``."""
    import numpy as np

    from rover_env.fields import large_site_field

    field, rng = large_site_field(), np.random.default_rng(seed)
    points = rng.uniform(0.0, 60.0, (num_observations, 2))
    return field, points, field(points) + 0.3 * rng.normal(size=num_observations)


def bench_large_belief(sizes=(500, 1000, 2000), growth: float = 0.1, repeats: int = 3) -> dict:
    """At N readings of the large site, for the exact and the sparse belief (400 inducing
    points): the refit a ``--gp-fit warm --refit-growth 0.1`` mission makes (warm-started from
    a fixed-starts fit of the first N / 1.1 readings, fresh), the full screened fit it replaces
    (once), and a DE
    planning cycle (390 plans; mid-mission, 600 of 1,200 m driven, L_max 1 m) on the fitted belief."""
    import numpy as np

    from planners import DEPlanner, PlanningProblem, TrajectoryScorer, fit_gp, make_objective
    from planners.sparse_gp import fit_sparse_gp

    out = {}
    for n in sizes:
        field, points, values = _large_site_readings(n)
        domain, before = np.asarray(field.domain), int(round(n / (1.0 + growth)))
        row = {}
        for belief, fit in (("exact", fit_gp), ("sparse", fit_sparse_gp)):
            warm = fit(domain, points[:before], values[:before], starts="fixed").posterior.hyperparameters

            def refit(fit=fit, warm=warm):  # as if the last screened search saw the first N / 1.1
                return fit(domain, points, values, warm_start=warm, starts="warm", screened_readings=before)

            fitted = refit()
            t0 = time.perf_counter()
            fit(domain, points, values, warm_start=warm)
            screened_s = time.perf_counter() - t0
            problem = PlanningProblem(domain, np.array([30.0, 30.0]), 600.0, 1200.0, max_segment_length=1.0)
            scorer = TrajectoryScorer.for_cycle(fitted.posterior, make_objective("aefe"), problem,
                                                fitted.posterior.best_observed_value)
            planner, rng = DEPlanner(), np.random.default_rng(0)
            planner.plan(scorer, rng)
            row[belief] = {"refit_median_s": median_time(refit, repeats), "refit_nfev": fitted.nfev,
                           "refit_screened": fitted.screened, "screened_fit_s": screened_s,
                           "de_cycle_median_s": float(np.median([planner.plan(scorer, rng).time_s
                                                                 for _ in range(2 * repeats + 1)]))}
        out[str(n)] = row
    return out


def bench_large_mission() -> dict:
    """The large-mission experiment's aEFE mission (seed 0; 8 rovers, 1.2 km, the large site),
    with the exact and the sparse belief: wall-clock seconds, readings and refits."""
    from ..core.experiment import experiment_configs, read_experiment
    from ..core.mission import run_episode

    experiment = {**read_experiment("large_mission"), "objectives": ["aefe"], "seeds": [0]}
    out = {}
    for belief in ("exact", "sparse"):
        config = experiment_configs({**experiment, "gp": belief})[0]
        result = run_episode(config)
        out[belief] = {"wall_s": result["wall_time_s"], "readings": len(result["samples"]),
                       "refits": result["final_gp"]["refits"], "final_rmse": result["metrics"]["rmse"][-1]}
    return out


BENCHMARKS = {
    "cli_startup": bench_cli_startup,
    "de_plan_cycle": bench_de_plan_cycle,
    "casadi_plan_cycle": bench_casadi_plan_cycle,
    "horizon_cycles": bench_horizon_cycles,
    "team_plan_cycle": bench_team_plan_cycle,
    "energy_plan_cycle": bench_energy_plan_cycle,
    "fantasy_matmul": bench_fantasy_matmul,
    "gp_gradient": bench_gp_gradient,
    "gp_fit": bench_gp_fit,
    "large_belief": bench_large_belief,
    "kinematic_episode": bench_kinematic_episode,
    "large_mission": bench_large_mission,
    "explore_physics": bench_explore_physics,
    "mujoco_episode": bench_mujoco_episode,
    "team_mujoco_episode": bench_team_mujoco_episode,
    "rendering": bench_rendering,
    "demo": bench_demo,
    "sweep": bench_sweep,
    "field_benchmark": bench_field_benchmark,
}
SLOW_BENCHMARKS = ("demo", "sweep", "field_benchmark", "large_mission")  # minutes each


def run_benchmarks(names=None, skip=(), progress: bool = False) -> dict:
    """The benchmarks ``names`` (default: all) less ``skip``, as a JSON-ready dict; with
    ``progress``, a bar over them on stderr naming the one running (stdout stays the JSON's)."""
    from tqdm import tqdm

    todo = [name for name in (names or BENCHMARKS) if name not in skip]
    results = {}
    with tqdm(todo, desc="bench", unit="benchmark", disable=not progress, file=sys.stderr) as bar:
        for name in bar:
            bar.set_postfix_str(name, refresh=True)
            results[name] = BENCHMARKS[name]()
    return results


def run_study(out: Path | None = None, names=None, skip=(), progress: bool = False, report=print) -> int:
    """The benchmarks ``names`` (default all) less ``skip``: their JSON told to ``report``
    (printed), and written to ``out`` too if given; returns 0 (a benchmark finishes or raises)."""
    import json

    from ..runs.results_io import write_json_atomic

    results = run_benchmarks(names, skip=skip, progress=progress)
    report(json.dumps(results, indent=2))
    if out is not None:
        write_json_atomic(out, results)
    return 0


def add_arguments(parser) -> None:
    """``rover-ipp bench``'s flags."""
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--only", default=None, help="comma list of benchmarks to run (default: all)")
    parser.add_argument("--skip-slow", action="store_true", help="leave out the demo, the 7 x 20 sweep, the field "
                        "benchmark's sample and the large mission (minutes each)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (on stderr; stdout holds the JSON)")


def command(args) -> int:
    """``rover-ipp bench``: the names and the folder of ``--out`` checked, then the benchmarks."""
    from ..runs.results_io import ensure_writable_dir

    names = None if args.only is None else comma_list(args.only, BENCHMARKS, "benchmark", flag="--only")
    if args.out is not None:
        ensure_writable_dir(args.out.parent, flag="--out's folder")
    return run_study(args.out, names, SLOW_BENCHMARKS if args.skip_slow else (), not args.no_progress)


STUDY = Study(*LISTED["bench"], configs=no_configs, run=run_study, report=None, figure=None,
              add_arguments=add_arguments, command=command)
