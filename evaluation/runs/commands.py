"""The episode commands of ``rover-ipp``: ``run`` (one episode, one results JSON, optionally
filmed), ``sweep``, ``calibrate`` (the planning rates), ``components`` and ``demo``. The CLI
(:mod:`evaluation.cli`) parses their flags and calls them here, each ``command(args) -> exit
status``; bad input is a one-line ConfigError before anything is written."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from planners import OBJECTIVES, PLANNERS
from planners.calibration import cache_path, planning_rates

from ..core.components import FIELDS, WORLDS, filming_problem
from ..core.config import ConfigError, EpisodeConfig
from ..core.settings import check_at_most
from ..core.experiment import MAX_SEEDS, command_line_configs
from ..core.flags import check_flag, comma_items
from ..core.mission import run_episode
from ..reports.filming import VideoRecorder
from ..reports.video import VideoOptions
from .results_io import directory_lock, ensure_writable_dir, write_json_atomic
from .sweep import EXECUTORS, MAX_WORKERS, run_sweep


def out_folder(args, experiment_out: str | None, default: str) -> Path:
    """``--out`` if given, else the experiment file's ``out``, else ``default``."""
    return args.out if args.out is not None else Path(experiment_out or default)


def video_options(args, config, path: Path, still: Path | None = None):
    width, height = args.video_size
    camera = args.camera or ("top_down" if config.rovers > 1 else "chase")
    return VideoOptions(path, camera, args.timelapse, width, height, still).validate()


# --------------------------------------------------------------------------------------------
def mission_progress(config, enabled: bool):
    """A tqdm bar of the budget spent, and the episode's ``progress`` callback that moves it."""
    unit = "Wh" if config.budget_kind == "energy" else "m"
    bar = tqdm(total=round(config.budget, 1), desc=config.run_name, unit=unit, disable=not enabled,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} " + unit + " [{elapsed}<{remaining}]")

    def progress(traveled: float, budget: float) -> None:
        bar.update(round(traveled, 1) - bar.n)

    return bar, progress


def _unpublished(path: Path | None) -> Path | None:
    return None if path is None else path.with_name(f".{path.stem}.unpublished{os.getpid()}{path.suffix}")


def film_and_run(config, video, show_progress: bool):
    """A context manager: runs the episode (filmed if ``video``, a VideoOptions) and yields its
    result, which the with-block writes. The film and its still are made under hidden names
    beside their paths and moved there when the block ends; if the episode, its film or the
    block fails or is interrupted, they are removed: no video is left without its results."""


    @contextmanager
    def filmed():
        staged = None
        if video is not None:
            ensure_writable_dir(Path(video.path).parent, flag="--video's folder")
            staged = replace(video, path=_unpublished(video.path), still=_unpublished(video.still))
        bar, progress = mission_progress(config, show_progress)
        try:
            try:
                result = run_episode(config, progress=progress,
                                     observers=[] if staged is None else [VideoRecorder(staged)])
            except OSError as err:  # the film's VideoWriteError names the hidden file
                if staged is None or str(staged.path) not in str(err):
                    raise
                raise type(err)(f"{str(err).replace(str(staged.path), str(video.path))}; no results were "
                                "written") from None
            finally:
                bar.close()
            if staged is not None:  # the results name the files where they will be
                result["video"].update(path=str(video.path), still=None if video.still is None else str(video.still))
            yield result
            if staged is not None:
                os.replace(staged.path, video.path)
                if staged.still is not None and staged.still.exists():
                    os.replace(staged.still, video.still)
        finally:
            if staged is not None:
                for path in (staged.path, staged.still):
                    if path is not None:
                        path.unlink(missing_ok=True)

    return filmed()


def one_run_hint(configs: list) -> str:
    """What tells ``configs`` apart, as the flags that would pick one of them, e.g. ``give one
    --objective (aefe, efe, ...)``."""
    varying = []
    for name in ("objective", "planner", "world", "seed", "rovers", "budget"):
        values = list(dict.fromkeys(str(getattr(c, name)) for c in configs))
        if len(values) > 1:
            shown = ", ".join(values[:4]) + (", ..." if len(values) > 4 else "")
            varying.append(f"--{name} ({shown})")
    return "give one " + " and one ".join(varying) if varying else "its runs differ in their parameters"


def summary_line(result: dict) -> str:
    energy = f" and {result['energy']:.2f} Wh" if result.get("energy") is not None else ""
    return (f"{result['status']}, {len(result['samples'])} samples over {result['path_length']:.1f} m{energy}, "
            f"final RMSE {result['metrics']['rmse'][-1]:.3f}, regret {result['metrics']['simple_regret'][-1]:.3f}")


def run_command(args) -> int:
    configs, experiment_out = command_line_configs(args)
    if len(configs) != 1:
        raise ConfigError(f"{'experiment ' + args.config if args.config else 'run'} describes {len(configs)} runs; "
                          f"run takes one: {one_run_hint(configs)} (or use sweep for all of them)")
    config = configs[0]
    args.out = out_folder(args, experiment_out, "results/run")
    video = video_options(args, config, args.video or Path("unused.mp4"))  # checked even without --video
    if args.video is None:
        video = None
    problem = None if video is None else filming_problem(config.world)
    if problem:
        raise ConfigError(f"--video: {problem}")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        name = config.result_name()
        with film_and_run(config, video, not args.no_progress) as result:
            path = out / f"{name}.json"
            write_json_atomic(path, result)
        print(f"{config.run_name}: {summary_line(result)} -> {path}")
        if video is not None:
            print(f"video -> {video.path} ({result['video']['frames']} frames)")
        if args.figure:
            from ..reports.plots import run_figure  # matplotlib loads only when a figure is drawn

            print(f"figure -> {run_figure(result, out / f'{name}.png')}")
    return 0


def sweep_command(args) -> int:
    if args.seeds is not None and args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")

    check_at_most("--workers", args.workers, MAX_WORKERS, "each a process of a few hundred MB")
    if args.seeds is not None:
        check_at_most("--seeds", args.seeds, MAX_SEEDS, "each run's config is held in memory")
    if args.executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {args.executor!r}; allowed: {', '.join(EXECUTORS)}")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    configs, experiment_out = command_line_configs(args)
    args.out = out_folder(args, experiment_out, "results/sweep")
    summary = run_sweep(configs, args.out, workers=args.workers, show_progress=not args.no_progress,
                        executor=args.executor, scheduler=args.scheduler)
    died = summary.rerun_after_worker_died
    retried = f", {died} rerun after their worker died" if died else ""
    print(f"sweep: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
          f"{len(summary.failed)} failed{retried} -> {args.out}")
    for name, status in summary.ended_early.items():
        print(f"ended early: {name}: {status}", file=sys.stderr)
    for name, why in summary.failed.items():
        print(f"failed: {name}: {why}", file=sys.stderr)
    return 1 if summary.failed else 0


def calibrate_command(args) -> int:

    items = comma_items(args.horizons, "--horizons", "integers")  # an empty item or a repeat: one line
    try:
        horizons = [int(h) for h in items]
    except ValueError:
        raise ConfigError(f"--horizons must be a comma list of integers, got {args.horizons!r}") from None
    for n in horizons:
        check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "horizon"), "--horizons", n)
    for n in horizons:
        rates = planning_rates(n, remeasure=True)
        print(f"n = {n}: {rates.plans_per_second:.0f} scored plans a second; a CasADi start costs "
              f"{rates.plans_per_start:.0f} of them (an IPOPT start {rates.plans_per_ipopt_start:.0f})")
    print(f"rates -> {cache_path()}")
    return 0


def components_command(args) -> int:
    registries = {"objective": OBJECTIVES, "planner": PLANNERS, "world": WORLDS, "field": FIELDS}
    kinds = [args.kind] if args.kind else list(registries)
    for kind in kinds:
        if kind not in registries:
            raise ConfigError(f"unknown kind {kind!r}; allowed: {', '.join(registries)}")
    for kind in kinds:
        print(f"{kind}s:")
        for name in registries[kind].names():
            component = registries[kind].get(name)
            doc = (component.factory.__doc__ or "").strip().splitlines()
            print(f"  {name} ({component.label}){': ' + doc[0] if doc else ''}")
            for p in component.parameters:
                print(f"      {p.name} = {p.default!r}: {p.spec.help + '; ' if p.spec.help else ''}{p.allowed()}")
    return 0


def demo_command(args) -> int:
    configs, _ = command_line_configs(args)
    if len(configs) != 1:
        raise ConfigError(f"experiment {args.config} describes {len(configs)} runs; demo films one")
    config = configs[0]
    problem = filming_problem(config.world)
    if problem:
        raise ConfigError(f"demo films its mission: {problem}")
    name = config.result_name()
    video = video_options(args, config, args.out / f"{name}.mp4", still=args.out / f"{name}_frame.png")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        with film_and_run(config, video, not args.no_progress) as result:
            json_path = out / f"{name}.json"
            write_json_atomic(json_path, result)
        from ..reports.plots import run_figure  # matplotlib loads only when a figure is drawn

        figure = run_figure(result, out / f"{name}.png")
    print(f"demo: {config.run_name}: {summary_line(result)}; {result['physics']['simulated_seconds']:.0f} s "
          f"of driving in {result['wall_time_s']:.0f} s")
    print(f"results -> {json_path}\nfigure  -> {figure}\nvideo   -> {video.path} "
          f"({result['video']['frames']} frames)\nframe   -> {video.still}")
    return 0
