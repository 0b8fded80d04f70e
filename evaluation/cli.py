"""The ``rover-ipp`` command line: run, sweep, sensitivity, plot, compare-planners, bench, demo.

Bad input ends with one line on stderr saying what is wrong and what is allowed, and exit
status 2, before anything is written.
"""

from __future__ import annotations

import os

# One BLAS thread: faster for the small matrices of planning, and bit-identical results
# whether a run happens here or in a sweep worker. Set before numpy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from planners import METHODS, PLANNERS  # noqa: E402
from rover_env import FieldError, ModelError  # noqa: E402
from rover_env.rendering import RenderError  # noqa: E402

from .config import (BUDGET_DIAGONALS, HASH_CHARS, MAX_HORIZON, MAX_NUM_INITIAL, WORLDS,  # noqa: E402
                     ConfigError, EpisodeConfig)
from .sensitivity import VARIANTS  # noqa: E402
from .sweep import EXECUTORS, SweepError  # noqa: E402
from .video import VIDEO_CAMERAS, VideoOptions  # noqa: E402
from .results_io import (LockedError, OutputError, directory_lock, ensure_writable_dir,  # noqa: E402
                         read_json_object, scan_results,
                         write_json_atomic, write_text_atomic)


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def _start(text: str):
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"start must be X,Y in metres, got {text!r}") from None
    return (x, y)


def _out_dir(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("the output directory must be a path, not empty (use . for this folder)")
    return Path(text)


def _joined_values(argv: list[str]) -> list[str]:
    """``--start -1,5`` as ``--start=-1,5``: argparse would take ``-1,5`` for an option."""
    out, k = [], 0
    while k < len(argv):
        if argv[k] == "--start" and k + 1 < len(argv):
            out.append(f"--start={argv[k + 1]}")
            k += 2
        else:
            out.append(argv[k])
            k += 1
    return out


def _video_size(text: str):
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"video size must be WIDTHxHEIGHT in pixels, got {text!r}") from None
    return (width, height)


def _add_video(p: argparse.ArgumentParser, camera: str) -> None:
    d = VideoOptions(Path("x.mp4"))
    p.add_argument("--camera", default=camera, help=f"video camera: {', '.join(VIDEO_CAMERAS)} (default %(default)s)")
    p.add_argument("--timelapse", type=int, default=d.timelapse,
                   help="one video frame per this many 25 Hz control periods, played at 25 frames/s "
                        "(default %(default)s: the clip runs that many times faster)")
    p.add_argument("--video-size", type=_video_size, default=(d.width, d.height),
                   help=f"pixels of the camera view, WIDTHxHEIGHT (default {d.width}x{d.height}); "
                        "the belief panel beside it is HEIGHT square")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _video_options(args, path: Path, still: Path | None = None) -> VideoOptions:
    width, height = args.video_size
    return VideoOptions(path, args.camera, args.timelapse, width, height, still).validate()


def _add_settings(p: argparse.ArgumentParser, sweep: bool = False) -> None:
    d = EpisodeConfig()
    if sweep:
        p.add_argument("--planners", default=d.planner, help=f"comma list of optimisers: {', '.join(PLANNERS)} "
                       "(default %(default)s)")
        p.add_argument("--world", default=d.world, help=f"{' or '.join(WORLDS)}, or a comma list of both "
                       "(default %(default)s)")
    else:
        p.add_argument("--planner", default=d.planner, help=f"optimiser: {', '.join(PLANNERS)} (default %(default)s)")
        p.add_argument("--world", default=d.world, help=f"world: {', '.join(WORLDS)} (default %(default)s)")
    p.add_argument("--terrain", default=d.terrain, help="mujoco ground: procedural, flat or a .npy file of "
                   "128 x 128 heights in metres (default %(default)s)")
    p.add_argument("--budget", type=float, default=d.budget, help="travel budget B, m; more than "
                   f"{BUDGET_DIAGONALS} diagonals of the domain is warned about (default %(default)s)")
    p.add_argument("--field", default=d.field, help="'default', a .json bump file or a .npy grid; each "
                   "side of its domain at least delta, and inside [[0, 20], [0, 20]] m for the mujoco world")
    p.add_argument("--start", type=_start, default=None, help="start X,Y in m (default: domain centre)")
    p.add_argument("--max-segment-length", type=float, default=d.max_segment_length,
                   help="L_max, cap on the first segment, m (default %(default)s)")
    p.add_argument("--horizon", type=int, default=d.horizon, help=f"via-points n, 1 to {MAX_HORIZON} (default %(default)s)")
    p.add_argument("--min-segment-length", type=float, default=d.min_segment_length,
                   help="arc floor delta, m (default %(default)s)")
    p.add_argument("--num-initial", type=int, default=d.num_initial,
                   help=f"Sobol seed readings N0, 1 to {MAX_NUM_INITIAL} (default %(default)s)")
    p.add_argument("--sensor-noise", type=float, default=d.sensor_noise_std, help="sigma_n (default %(default)s)")
    p.add_argument("--refit-every", type=int, default=d.refit_every, help="refit the GP every k readings (default %(default)s)")
    p.add_argument("--fixed-noise", action="store_true", help="fix the GP noise to sigma_n^2 instead of fitting it")
    p.add_argument("--gp-mean", default=d.gp_mean, help="the GP's prior mean: constant (fitted, as BoTorch's "
                   "SingleTaskGP) or zero (the readings' mean) (default %(default)s)")
    p.add_argument("--gp-fit", default=d.gp_fit, help="the MAP search: screened (fixed starts and the best "
                   "of 32 screened points) or fixed (the warm start, the priors' mode and one more) "
                   "(default %(default)s)")
    p.add_argument("--search-box", default=d.search_box, help="the optimisers' box per via-point: feasible "
                   "(the smallest box holding every feasible plan) or domain (the whole domain, the "
                   "paper's literal [0, 20]^2) (default %(default)s)")
    p.add_argument("--y-best", default=d.y_best, help="y_best of EFE, aEFE and EI: reading (the best noisy "
                   "reading) or mean (the GP mean's maximum at the readings) (default %(default)s)")
    p.add_argument("--de-maxiter", type=int, default=d.de_maxiter, help="DE generations (default %(default)s)")
    p.add_argument("--de-popsize", type=int, default=d.de_popsize, help="DE popsize multiplier (default %(default)s)")


def _config(args, objective: str, seed: int, planner: str | None = None,
            world: str | None = None, terrain: str | None = None) -> EpisodeConfig:
    config = EpisodeConfig(
        objective=objective, planner=planner or args.planner, world=world or args.world, seed=seed,
        terrain=terrain or args.terrain, budget=args.budget,
        field=args.field, start=args.start, max_segment_length=args.max_segment_length,
        horizon=args.horizon, min_segment_length=args.min_segment_length,
        num_initial=args.num_initial, sensor_noise_std=args.sensor_noise,
        refit_every=args.refit_every, fixed_noise=args.fixed_noise, gp_mean=args.gp_mean, gp_fit=args.gp_fit,
        search_box=args.search_box, y_best=args.y_best, de_maxiter=args.de_maxiter, de_popsize=args.de_popsize,
    ).validate_with_field()
    for warning in config.warnings():
        if warning not in _WARNED:
            _WARNED.add(warning)
            print(f"rover-ipp: warning: {warning}", file=sys.stderr)
    return config


_WARNED: set[str] = set()  # each warning once per process


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rover-ipp", description="Informative path planning by Expected Free Energy.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="one episode, one results JSON")
    run.add_argument("--objective", default="aefe", help=f"one of {', '.join(METHODS)} (default %(default)s)")
    run.add_argument("--seed", type=int, default=0, help="episode seed >= 0 (default %(default)s)")
    run.add_argument("--out", type=_out_dir, default=Path("results/run"), help="output directory (default %(default)s)")
    run.add_argument("--figure", action="store_true", help="also write the single-run figure")
    run.add_argument("--video", type=Path, default=None, help="film the episode to this .mp4 (mujoco world)")
    _add_settings(run)
    _add_video(run, camera="chase")

    sweep = sub.add_parser("sweep", help="every objective x planner x world x seed, on local processes "
                           "or a Dask cluster, resumable")
    sweep.add_argument("--objectives", default="all", help=f"'all' or a comma list of {', '.join(METHODS)}")
    sweep.add_argument("--seeds", type=int, default=20, help="seeds 0..S-1 (default %(default)s)")
    sweep.add_argument("--workers", type=int, default=2, help="worker processes, local pool or local "
                       "Dask cluster (default %(default)s)")
    sweep.add_argument("--executor", default="local", help=f"{' or '.join(EXECUTORS)} (default %(default)s)")
    sweep.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. "
                       "tcp://10.0.0.5:8786 (with --executor dask; default: start a local cluster)")
    sweep.add_argument("--out", type=_out_dir, default=Path("results/sweep"), help="output directory (default %(default)s)")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_settings(sweep, sweep=True)

    sens = sub.add_parser("sensitivity", help="aEFE, EFE, EI and MI x seeds under the paper's settings and "
                          "under each open choice changed, one sweep a variant in OUT/<variant>")
    sens.add_argument("--variants", default="all", help="'all' or a comma list of "
                      f"{', '.join(VARIANTS)} (default %(default)s)")
    sens.add_argument("--seeds", type=int, default=20, help="seeds 0..S-1 (default %(default)s)")
    sens.add_argument("--budget", type=float, default=EpisodeConfig().budget,
                      help="travel budget B, m, for every variant (default %(default)s)")
    sens.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    sens.add_argument("--out", type=_out_dir, default=Path("results/sensitivity"), help="output directory (default %(default)s)")
    sens.add_argument("--no-progress", action="store_true", help="no progress bar")

    plot = sub.add_parser("plot", help="comparison figure, final table and a single-run figure; "
                          "sensitivity.md for a directory of sensitivity variants")
    plot.add_argument("directory", type=Path, help="a directory of results JSON files, or of variant "
                      "directories written by rover-ipp sensitivity")
    plot.add_argument("--run", default=None, help="run name for the single-run figure "
                      "(default: the first aefe run)")

    bench = sub.add_parser("bench", help="speed figures as JSON (medians)")
    bench.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    bench.add_argument("--only", default=None, help="comma list of benchmarks to run (default: all)")
    bench.add_argument("--skip-slow", action="store_true", help="leave out the demo and the 7 x 20 sweep (minutes each)")

    compare = sub.add_parser("compare-planners", help="DE, casadi and de+casadi on the identical "
                             "beliefs of DE episodes' planning cycles")
    compare.add_argument("--objectives", default="aefe,efe", help="comma list (default %(default)s)")
    compare.add_argument("--seeds", type=int, default=5, help="seeds 0..S-1 (default %(default)s)")
    compare.add_argument("--starts", type=int, default=8, help="CasADi starts (default %(default)s)")
    compare.add_argument("--budget", type=float, default=EpisodeConfig().budget, help="travel budget B, m")
    compare.add_argument("--out", type=_out_dir, default=Path("results/compare"), help="output directory (default %(default)s)")

    demo = sub.add_parser("demo", help="one aEFE episode in MuJoCo: video, figures and results JSON")
    demo.add_argument("--out", type=_out_dir, default=Path("results/demo"), help="output directory (default %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="episode seed (default %(default)s)")
    demo.add_argument("--budget", type=float, default=EpisodeConfig().budget, help="travel budget B, m (default %(default)s)")
    _add_video(demo, camera="chase")
    return parser


# --------------------------------------------------------------------------------------------
def _mission_progress(config: EpisodeConfig, enabled: bool):
    """A tqdm bar of the budget spent, and the episode's ``progress`` callback that moves it."""
    from tqdm import tqdm

    bar = tqdm(total=round(config.budget, 1), desc=config.run_name, unit="m", disable=not enabled,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} m [{elapsed}<{remaining}]")

    def progress(traveled: float, budget: float) -> None:
        bar.update(round(traveled, 1) - bar.n)

    return bar, progress


def _film_and_run(config: EpisodeConfig, video: VideoOptions | None, show_progress: bool) -> dict:
    from .episode import run_episode

    if video is not None:
        ensure_writable_dir(Path(video.path).parent)
    bar, progress = _mission_progress(config, show_progress)
    try:
        return run_episode(config, progress=progress, video=video)
    finally:
        bar.close()


def _summary_line(result: dict) -> str:
    return (f"{result['status']}, {len(result['samples'])} samples over {result['path_length']:.1f} m, "
            f"final RMSE {result['metrics']['rmse'][-1]:.3f}, regret {result['metrics']['simple_regret'][-1]:.3f}")


def _cmd_run(args) -> int:
    from .plots import run_figure

    config = _config(args, args.objective, args.seed)
    video = _video_options(args, args.video or Path("unused.mp4"))  # checked even without --video
    if args.video is None:
        video = None
    if video is not None and config.world != "mujoco":
        raise ConfigError(f"--video needs --world mujoco (the {config.world} world has nothing to film)")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        name = config.result_name()
        result = _film_and_run(config, video, not args.no_progress)
        path = out / f"{name}.json"
        write_json_atomic(path, result)
        print(f"{config.run_name}: {_summary_line(result)} -> {path}")
        if video is not None:
            print(f"video -> {video.path} ({result['video']['frames']} frames)")
        if args.figure:
            print(f"figure -> {run_figure(result, out / f'{name}.png')}")
    return 0


def _comma_list(text: str, allowed, what: str) -> list[str]:
    names = list(allowed) if text == "all" else [v.strip() for v in text.split(",") if v.strip()]
    for name in names or [text]:
        if name not in allowed:
            raise ConfigError(f"unknown {what} {name!r}; allowed: a comma list of {', '.join(allowed)}")
    return list(dict.fromkeys(names))


def _cmd_sweep(args) -> int:
    from .sweep import run_sweep

    objectives = _comma_list(args.objectives, METHODS, "objective")
    planners = _comma_list(args.planners, PLANNERS, "planner")
    worlds = _comma_list(args.world, WORLDS, "world")
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {args.executor!r}; allowed: {', '.join(EXECUTORS)}")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    # Coverage ignores the planner: one run per world and seed, under the first planner's name.
    # --terrain is the mujoco world's; beside it, the kinematic runs keep their (no) ground.
    def terrain(world: str) -> str:
        return args.terrain if world == "mujoco" or "mujoco" not in worlds else "procedural"

    configs = list({c.run_name: c for c in (
        _config(args, objective, seed, planners[0] if objective == "coverage" else planner, world,
                terrain(world))
        for objective in objectives for planner in planners for world in worlds
        for seed in range(args.seeds))}.values())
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


def _cmd_sensitivity(args) -> int:
    from .sensitivity import variant_configs
    from .sweep import run_sweep

    names = _comma_list(args.variants, VARIANTS, "variant")
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    plan = {name: variant_configs({**VARIANTS[name], "budget": args.budget}, args.seeds) for name in names}
    failed = 0
    for name, configs in plan.items():
        summary = run_sweep(configs, args.out / name, workers=args.workers, show_progress=not args.no_progress)
        failed += len(summary.failed)
        print(f"sensitivity {name}: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
              f"{len(summary.failed)} failed -> {args.out / name}")
        for run, why in summary.failed.items():
            print(f"failed: {name}/{run}: {why}", file=sys.stderr)
    return 1 if failed else 0


def _plot_sensitivity(directory: Path, variants: dict[Path, list[dict]]) -> int:
    from .sensitivity import sensitivity_figure, sensitivity_table

    order = list(VARIANTS)
    runs = {d.name: variants[d] for d in sorted(
        variants, key=lambda d: (order.index(d.name) if d.name in order else len(order), d.name))}
    ensure_writable_dir(directory)
    table = sensitivity_table(runs)
    write_text_atomic(directory / "sensitivity.md", table)
    figure = sensitivity_figure(runs, directory / "sensitivity.png")
    print(table, end="")
    print(f"sensitivity -> {directory / 'sensitivity.md'}, {figure}")
    return 0


def _cmd_plot(args) -> int:
    from .plots import along_table, comparison_figure, final_table, run_figure, world_table

    if not args.directory.is_dir():
        raise UsageError(f"rover-ipp plot: {args.directory} is not a directory of results")
    scans = {folder: scan_results(folder) for folder in
             [args.directory, *(d for d in args.directory.iterdir() if d.is_dir())]}
    for _, invalid in scans.values():
        for path, why in invalid:
            print(f"rover-ipp plot: skipped {path}: {why}", file=sys.stderr)
    found = scans.pop(args.directory)[0]
    variants = {d: [data for _, data in valid] for d, (valid, _) in scans.items() if valid}
    if not found and variants:
        return _plot_sensitivity(args.directory, variants)
    if not found:
        raise UsageError(f"rover-ipp plot: no results JSON files in {args.directory}")
    results = [data for _, data in found]
    names = [path.stem for path, _ in found]
    if args.run is not None:  # a file stem, or a run name without the hash
        matching = [n for n, r in zip(names, results) if args.run in (n, EpisodeConfig.from_dict(r["config"]).run_name)]
        if not matching:
            raise UsageError(f"rover-ipp plot: no run named {args.run!r} in {args.directory}")
        args.run = matching[0]
    ensure_writable_dir(args.directory)
    figure = comparison_figure(results, args.directory / "comparison.png")
    table = final_table(results) + "\n" + along_table(results)
    write_text_atomic(args.directory / "comparison.md", table)
    chosen = args.run or next((n for n, r in zip(names, results) if r["config"]["objective"] == "aefe"), names[0])
    single = run_figure(results[names.index(chosen)], args.directory / f"{chosen}.png")
    print(table, end="")
    print(f"figures -> {figure}, {single}; table -> {args.directory / 'comparison.md'}")
    worlds = world_table(results)
    if worlds:
        write_text_atomic(args.directory / "worlds.md", worlds)
        print(f"kinematic vs MuJoCo -> {args.directory / 'worlds.md'}")
    return 0


def _cmd_bench(args) -> int:
    from .bench import BENCHMARKS, SLOW_BENCHMARKS, run_benchmarks

    names = None if args.only is None else _comma_list(args.only, BENCHMARKS, "benchmark")
    if args.out is not None:
        ensure_writable_dir(args.out.parent)
    results = run_benchmarks(names, skip=SLOW_BENCHMARKS if args.skip_slow else ())
    text = json.dumps(results, indent=2)
    print(text)
    if args.out is not None:
        write_json_atomic(args.out, results)
    return 0


def _cmd_compare(args) -> int:
    from .compare import replay_cycles, replay_problem, summarise, summary_table

    names = [o.strip() for o in args.objectives.split(",")]
    allowed = [m for m in METHODS if m != "coverage"]
    for name in names:
        if name not in allowed:
            raise ConfigError(f"unknown objective {name!r} for compare-planners; allowed: {', '.join(allowed)}")
    if args.seeds < 1 or args.starts < 1:
        raise ConfigError("--seeds and --starts must be >= 1")
    configs = [EpisodeConfig(objective=n, seed=s, budget=args.budget).validate() for n in names for s in range(args.seeds)]
    out = ensure_writable_dir(args.out)
    every = []
    for config in configs:
        run_hash = EpisodeConfig.hash_of({**config.identity(), "starts": args.starts})
        path = out / f"replay_{config.objective}_seed{config.seed:03d}_{run_hash[:HASH_CHARS]}.json"
        data = read_json_object(path)
        if replay_problem(data, config, run_hash) is not None:
            data = {"config": config.to_dict(), "starts": args.starts, "run_hash": run_hash,
                    "cycles": replay_cycles(config, starts=args.starts)}
            write_json_atomic(path, data)
        every += data["cycles"]
        print(f"{path.name}: {len(data['cycles'])} cycles")
    summary = summarise(every)
    write_json_atomic(out / "summary.json", summary)
    table = summary_table(summary)
    write_text_atomic(out / "summary.md", table)
    print(table, end="")
    return 0


def _cmd_demo(args) -> int:
    from .plots import run_figure

    config = EpisodeConfig(objective="aefe", world="mujoco", seed=args.seed,
                           budget=args.budget).validate_with_field()
    name = config.result_name()
    video = _video_options(args, args.out / f"{name}.mp4", still=args.out / f"{name}_frame.png")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        result = _film_and_run(config, video, not args.no_progress)
        json_path = out / f"{name}.json"
        write_json_atomic(json_path, result)
        figure = run_figure(result, out / f"{name}.png")
    print(f"demo: {config.run_name}: {_summary_line(result)}; {result['physics']['simulated_seconds']:.0f} s "
          f"of driving in {result['wall_time_s']:.0f} s")
    print(f"results -> {json_path}\nfigure  -> {figure}\nvideo   -> {video.path} "
          f"({result['video']['frames']} frames)\nframe   -> {video.still}")
    return 0


COMMANDS = {"run": _cmd_run, "sweep": _cmd_sweep, "sensitivity": _cmd_sensitivity, "plot": _cmd_plot, "bench": _cmd_bench,
            "compare-planners": _cmd_compare, "demo": _cmd_demo}


def main(argv=None) -> int:
    args = None
    try:
        args = build_parser().parse_args(_joined_values(sys.argv[1:] if argv is None else list(argv)))
        return COMMANDS[args.command](args)
    except (UsageError, ConfigError, FieldError, OutputError, LockedError, SweepError, RenderError,
            ModelError) as err:
        print(f"rover-ipp: error: {err}" if not str(err).startswith("rover-ipp") else str(err), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args is not None and args.command in ("run", "demo"):
            print(f"rover-ipp: interrupted; the {args.command} wrote no results", file=sys.stderr)
        else:
            print("rover-ipp: interrupted; finished results are kept, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
