"""The whole-mission, simulation, rendering and start-up benchmarks of ``rover-ipp bench``
(:mod:`evaluation.studies.bench` lists them all and runs them): a 200 m episode in each world, a
MuJoCo team's, the demo, a sweep, a sample of the field benchmark, the explore physics, offscreen
frames and the CLI's start-up. Like the study, this module imports only the standard library
when it loads; each benchmark imports what it measures."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np



def median_time(fn, repeats: int) -> float:
    import numpy as np

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_mujoco_episode(repeats: int = 3) -> dict:
    import numpy as np

    from ..core.config import EpisodeConfig
    from ..core.mission import run_episode

    factors, walls, planning = [], [], []
    for seed in range(repeats):
        result = run_episode(EpisodeConfig(objective="aefe", world="mujoco", seed=seed))
        factors.append(result["physics"]["simulated_seconds"] / result["wall_time_s"])
        walls.append(result["wall_time_s"])
        planning.append(sum(result["plan_times_s"]) / result["wall_time_s"])
    return {"realtime_factor_median": float(np.median(factors)), "wall_median_s": float(np.median(walls)),
            "planning_share_median": float(np.median(planning)), "seeds": list(range(repeats))}


def bench_team_mujoco_episode(repeats: int = 3, rovers: int = 4) -> dict:
    """A 200 m aEFE mission of ``rovers`` rovers in MuJoCo (team budget), no video: mission
    seconds per wall-clock second, planning included."""
    import numpy as np

    from ..core.config import EpisodeConfig
    from ..core.mission import run_episode

    factors, walls, planning, contacts = [], [], [], []
    for seed in range(repeats):
        result = run_episode(EpisodeConfig(objective="aefe", world="mujoco", rovers=rovers, seed=seed))
        factors.append(result["physics"]["simulated_seconds"] / result["wall_time_s"])
        walls.append(result["wall_time_s"])
        planning.append(sum(result["plan_times_s"]) / result["wall_time_s"])
        contacts.append(result["physics"]["rover_contacts"])
    return {"rovers": rovers, "realtime_factor_median": float(np.median(factors)),
            "wall_median_s": float(np.median(walls)), "planning_share_median": float(np.median(planning)),
            "rover_contacts": contacts, "seeds": list(range(repeats))}


def bench_demo() -> dict:
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "evaluation.cli", "demo", "--out", tmp, "--no-progress"],
                              capture_output=True, text=True)
        seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"the demo failed (exit status {done.returncode}): {done.stderr.strip()[-300:]}")
    return {"wall_s": seconds}


def bench_kinematic_episode(repeats: int = 3) -> dict:
    import numpy as np

    from ..core.config import EpisodeConfig
    from ..core.mission import run_episode

    times = [run_episode(EpisodeConfig(objective="aefe", seed=s))["wall_time_s"] for s in range(repeats)]
    return {"median_s": float(np.median(times)), "seeds": list(range(repeats))}


def bench_sweep(seeds: int = 20, workers: int = 2) -> dict:
    import tempfile

    from ..core.components import method_names
    from ..core.config import EpisodeConfig
    from ..runs.sweep import run_sweep

    configs = [EpisodeConfig(objective=m, seed=s) for m in method_names() for s in range(seeds)]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_sweep(configs, tmp, workers=workers, show_progress=False)
        seconds = time.perf_counter() - t0
    return {"wall_s": seconds, "runs": len(summary.ran), "failed": len(summary.failed),
            "workers": workers}


def bench_field_benchmark(workers: int = 2, seeds: int = 5) -> dict:
    """A stratified sample of the benchmark's paper part on the whole suite (``rover-ipp
    benchmark --parts paper --split all``: 7 methods x 40 fields x 5 seeds, 1,400 missions):
    the 7 methods on the first test field of each family, seed 0, on ``workers`` processes.
    The whole part's time is projected from the sample's missions, each weighted by its
    family's size x ``seeds``: their summed mission times / ``workers``."""
    import tempfile

    from ..runs.results_io import scan_results
    from ..runs.sweep import run_sweep
    from ..suite import load_suite
    from .benchmark import METHODS, paper_configs

    suite = load_suite("v1")
    sample = {}
    for field in suite.select("test"):
        sample.setdefault(field.family, field.id)
    size = {family: sum(f.family == family for f in suite.fields) for family in sample}
    family_of = {str(f.path): f.family for f in suite.fields}
    configs = paper_configs("test", 1, only=list(sample.values()))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_sweep(configs, tmp, workers=workers, show_progress=False)
        seconds = time.perf_counter() - t0
        runs = [r for _, r in scan_results(tmp)[0]]
    work = sum(r["wall_time_s"] * size[family_of[r["config"]["field"]]] * seeds for r in runs)
    return {"fields": list(sample.values()), "runs": len(summary.ran), "failed": len(summary.failed),
            "workers": workers, "wall_s": seconds, "mission_s": sum(r["wall_time_s"] for r in runs),
            "projected_missions": sum(size.values()) * seeds * len(METHODS), "projected_min": work / workers / 60}


def _scripted_segments(env, rng: np.random.Generator):
    """Yield straight 32-waypoint segments of 2-5 m from the rover's position, in the domain."""
    import numpy as np

    while True:
        position = env.physics.position()
        angle, length = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 5.0)
        target = np.clip(position + length * np.array([np.cos(angle), np.sin(angle)]), 0.5, 19.5)
        yield np.linspace(position, target, 32)


def bench_explore_physics(budget: float = 60.0, repeats: int = 3) -> dict:
    import numpy as np

    import rover_env

    factors = []
    for seed in range(repeats):
        env = rover_env.load("explore", task_kwargs={"random": seed, "budget": budget})
        timestep, segments = env.reset(), _scripted_segments(env, np.random.default_rng(seed))
        sim0, t0 = env.physics.data.time, time.perf_counter()
        while not timestep.last():
            timestep = env.step(next(segments))
        factors.append((env.physics.data.time - sim0) / (time.perf_counter() - t0))
    return {"realtime_factor_median": float(np.median(factors)), "budget_m": budget,
            "episodes": repeats}


def bench_rendering(frames: int = 20, width: int = 640, height: int = 480) -> dict:
    import rover_env
    from rover_env.rendering import CAMERAS, render_frame

    env = rover_env.load("explore", task_kwargs={"random": 0})
    env.reset()
    out = {}
    for camera in CAMERAS:
        render_frame(env.physics, camera, width, height)  # context and first upload
        seconds = median_time(lambda: render_frame(env.physics, camera, width, height), frames)
        out[camera] = {"median_s": seconds, "fps": 1.0 / seconds, "size": [width, height]}
    return out


CLI_LINES = {"help": ["--help"], "bad_budget": ["run", "--budget", "-5"],
             "unknown_objective": ["sweep", "--objectives", "nope"]}


def bench_cli_startup(repeats: int = 7) -> dict:
    """Wall-clock seconds from starting ``python -m evaluation.cli`` to its answer, for
    ``--help`` and two bad inputs (one line, exit 2), beside a bare ``python -c pass``."""
    import subprocess
    import sys

    def answer(args):
        return lambda: subprocess.run([sys.executable, *args], capture_output=True, check=False)

    out = {"python_alone_s": median_time(answer(["-c", "pass"]), repeats)}
    for name, line in CLI_LINES.items():
        seconds = median_time(answer(["-m", "evaluation.cli", *line]), repeats)
        out[name] = {"median_s": seconds, "to_python_alone": seconds / out["python_alone_s"]}
    return out
