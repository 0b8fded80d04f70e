"""The ``rover-ipp`` command line: run, sweep, sensitivity, plot, compare-planners, horizons, fleet,
calibrate, bench, components, demo.

Bad input ends with one line on stderr, ``rover-ipp <command>: error: <message>``, saying what
is wrong and what is allowed in the names the user typed (flags, or an experiment file's keys),
and exit status 2, before anything is written. A plug-in component that fails ends the command with one
line naming it, and exit status 1 (``--debug``, anywhere on the line, adds the traceback).
Ctrl-C ends it with one line and exit status 130, from the first instruction on (the package's
``__init__`` takes it until :func:`main` runs). This module imports only the standard library
when it loads, and each command loads what it needs, so ``rover-ipp --help`` answers at once.
"""

from __future__ import annotations

import os
import signal
import sys


from . import STARTED_AS_PROGRAM, interrupted_message


def _command_of(argv: list[str]) -> str | None:
    """The command word of a command line (its first argument that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


# One BLAS thread: faster for the small matrices of planning, and bit-identical results
# whether a run happens here or in a sweep worker. Set before numpy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{self.prog}: error: {message}")


def error_line(command: str | None, message: str) -> str:
    """The one line of a user error: ``rover-ipp <command>: error: <message>`` (``rover-ipp:
    error: ...`` before a command is known); a message that already carries a ``rover-ipp``
    prefix (argparse's, plot's) is given this one instead."""
    prefix = f"rover-ipp {command}" if command in COMMANDS else "rover-ipp"
    for old in (f"{prefix}: error: ", f"{prefix}: ", "rover-ipp: error: ", "rover-ipp: "):
        if message.startswith(old):
            message = message[len(old):]
            break
    return f"{prefix}: error: {message}"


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


def _add_video(p: argparse.ArgumentParser) -> None:
    from rover_env.cameras import offscreen_size

    from .reports.video import VIDEO_CAMERAS, VideoOptions

    d = VideoOptions(Path("x.mp4"))
    p.add_argument("--camera", default=None, help=f"video camera: {', '.join(VIDEO_CAMERAS)} (default chase for one "
                                                  "rover, top_down for a team; a team's chase camera follows rover 1)")
    p.add_argument("--timelapse", type=int, default=d.timelapse,
                   help="one video frame per this many 25 Hz control periods, played at 25 frames/s "
                        "(default %(default)s: the clip runs that many times faster)")
    p.add_argument("--video-size", type=_video_size, default=(d.width, d.height),
                   help=f"pixels of the camera view, WIDTHxHEIGHT, multiples of 16 from 64 to "
                        f"{'x'.join(map(str, offscreen_size()))} (default {d.width}x{d.height}); "
                        "the belief panel beside it is HEIGHT square")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _video_options(args, config, path: Path, still: Path | None = None):
    from .reports.video import VideoOptions

    width, height = args.video_size
    camera = args.camera or ("top_down" if config.rovers > 1 else "chase")
    return VideoOptions(path, camera, args.timelapse, width, height, still).validate()


PARAM_FLAGS = {"objective_params": "--objective-param", "planner_params": "--planner-param",
               "world_params": "--world-param", "field_params": "--field-param"}


def _setting_type(parameter):
    return {int: int, float: float, str: str}[parameter.type]


def _add_settings(p: argparse.ArgumentParser, sweep: bool = False, defaults: dict | None = None,
                  planners: bool = True) -> None:
    """The episode settings as flags, from :meth:`EpisodeConfig.settings` (one declaration),
    for ``run``, ``sweep``, ``compare-planners`` and ``demo``.

    Every flag defaults to None ("not given"), so that an experiment file's values hold unless
    a flag is given beside it; the help states the real default. ``sweep``: the components and
    seeds as comma lists and a count (``--objectives``, ``--seeds``), else one of each
    (``--objective``, ``--seed``). ``defaults``: the command's own experiment defaults (e.g.
    ``{"worlds": ["mujoco"]}``); ``planners``: whether the planner can be chosen."""
    from planners import PLANNERS

    from .core.components import WORLDS, method_names
    from .core.config import COMPONENT_PARAMS, EpisodeConfig
    from .core.experiment import SHIPPED

    d, defaults = EpisodeConfig(), dict(defaults or {})
    p.set_defaults(settings_sweep=sweep, settings_defaults=defaults)

    def default_of(key: str, single: str) -> str:
        value = defaults.get(key, single)
        return value if isinstance(value, (str, int)) else ",".join(map(str, value))

    objectives = ", ".join(method_names())
    if sweep:
        p.add_argument("--objectives", default=None, help=f"'all' or a comma list of methods: {objectives} "
                       f"(default {default_of('objectives', 'all')})")
        if planners:
            p.add_argument("--planners", default=None, help=f"comma list of planners: {', '.join(PLANNERS.names())} "
                           f"(default {default_of('planners', d.planner)})")
        p.add_argument("--world", dest="worlds", default=None, help=f"comma list of worlds: "
                       f"{', '.join(WORLDS.names())} (default {default_of('worlds', d.world)})")
        p.add_argument("--seeds", type=int, default=None, help=f"seeds 0..S-1 (default {default_of('seeds', 20)})")
    else:
        p.add_argument("--objective", default=None, help=f"the method: {objectives} "
                       f"(default {default_of('objectives', d.objective)})")
        if planners:
            p.add_argument("--planner", default=None, help=f"planner: {', '.join(PLANNERS.names())} "
                           f"(default {default_of('planners', d.planner)})")
        p.add_argument("--world", default=None, help=f"world: {', '.join(WORLDS.names())} "
                       f"(default {default_of('worlds', d.world)})")
        p.add_argument("--seed", type=int, default=None, help=f"episode seed >= 0 (default {default_of('seeds', 0)})")
    p.add_argument("--config", default=None, help="an experiment TOML file, or the name of a shipped one ("
                   f"{', '.join(SHIPPED)}); flags given beside it override its values; its relative paths (out, "
                   "a field or terrain file) are from the file's folder")
    p.add_argument("--start", type=_start, default=None, help="start X,Y in m (default: domain centre)")
    for parameter, flag in EpisodeConfig.settings():
        if flag is None:
            continue
        allowed = "" if parameter.type is str and not parameter.spec.choices else f"; {parameter.allowed()}"
        text = f"{parameter.spec.help}{allowed} (default {parameter.default})"
        if parameter.type is bool:
            p.add_argument(flag, dest=parameter.name, action="store_const", const=True, default=None,
                           help=parameter.spec.help)
        else:
            p.add_argument(flag, dest=parameter.name, type=_setting_type(parameter), default=None,
                           help=text.replace("%", "%%"))
    for key, flag in PARAM_FLAGS.items():
        kind = COMPONENT_PARAMS[key][0]
        p.add_argument(flag, dest=key, default=None, metavar="NAME=VALUE,...",
                       help=f"parameters of the {kind}{'s' if sweep else ''} (rover-ipp components lists them)"
                            + (f"; {kind.upper()}.NAME=VALUE gives one to that {kind} alone" if sweep else ""))


def _read_config(spec: str) -> dict:
    """The ``--config`` experiment, its relative paths (``out``, a field file, a terrain file)
    taken from the file's folder, not the current directory; a shipped experiment's ``out`` is
    the current directory's (``results/...``)."""
    from .core.components import is_field_file
    from .core.experiment import SHIPPED, read_experiment

    data = read_experiment(spec)
    if spec in SHIPPED:
        return data
    folder = Path(spec).parent
    is_path = {"out": lambda v: True, "field": is_field_file, "terrain": lambda v: v.endswith(".npy")}
    for key, test in is_path.items():
        if key in data:
            near = [str(folder / v) if isinstance(v, str) and test(v) else v
                    for v in (data[key] if isinstance(data[key], list) else [data[key]])]
            data[key] = near if isinstance(data[key], list) else near[0]
    return data


def _split_params(text: str) -> tuple[list[str], dict[str, list[str]]]:
    """The items of a ``--*-param`` value: those for every component (``tau2=5``) and those for
    one (``aefe.tau2=5``: NAME.PARAM=VALUE; a parameter's name has no dot, a component's may)."""
    general, named = [], {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, sep, value = item.partition("=")
        name, dot, param = key.strip().rpartition(".")
        if dot and sep and name:
            named.setdefault(name, []).append(f"{param}={value}")
        else:
            general.append(item)
    return general, named


def _check_flag(parameter, flag: str, value) -> None:
    """``value`` given as ``flag`` checked against the setting ``parameter``: the one-line
    error names the flag the user typed (``--sensor-noise``), not the setting."""
    import dataclasses

    from planners import ComponentError

    from .core.config import ConfigError

    try:
        dataclasses.replace(parameter, name=flag).check(value)
    except ComponentError as err:
        raise ConfigError(str(err)) from None


def _experiment(args) -> tuple[dict, str]:
    """The experiment the command line describes: the command's defaults, then the
    ``--config`` file's values, then every flag given; and where it came from (for messages).

    What was given (a flag, or a key of the file) is told from what a default fills in: an
    objective given for a planner that scores none, a ``--*-param`` (or a file's parameter
    table) for a component that does not run, and a broken plug-in asked for by name are each
    a one-line ConfigError."""
    from planners import OBJECTIVES, PLANNERS, ComponentError, parse_params

    from .core.components import FIELDS, WORLDS, is_field_file, method_names
    from .core.config import COMPONENT_PARAMS, ConfigError, EpisodeConfig

    sweep = args.settings_sweep
    experiment = {**({"objectives": "all", "seeds": 20} if sweep else {}), **args.settings_defaults}
    if args.config is not None and not args.config.strip():
        raise ConfigError("--config must be an experiment TOML file or the name of a shipped one, not empty")
    given: dict[str, str] = {}  # key -> the flag, or the file, that gave it
    data = _read_config(args.config) if args.config is not None else {}
    experiment.update(data)
    given.update({key: args.config for key in data})
    where = f"experiment {args.config}" if args.config else "experiment"
    if sweep:
        lists = {"objectives": ("--objectives", args.objectives), "worlds": ("--world", args.worlds),
                 "planners": ("--planners", getattr(args, "planners", None))}
        for key, (flag, text) in lists.items():
            if text is not None:
                experiment[key] = "all" if text == "all" else [v.strip() for v in text.split(",") if v.strip()] or [text]
                given[key] = flag
        if args.seeds is not None:
            experiment["seeds"] = args.seeds
    else:
        for key, value, allowed, what in (("objectives", args.objective, method_names(), "objective"),
                                          ("planners", getattr(args, "planner", None), PLANNERS.names(), "planner"),
                                          ("worlds", args.world, WORLDS.names(), "world")):
            if value is not None:
                _check_loaded(key, [value])
                if value not in allowed:
                    raise ConfigError(f"unknown {what} {value!r}; allowed: {', '.join(allowed)}")
                experiment[key] = [value]
                given[key] = f"--{what}"
        if args.seed is not None:
            if args.seed < 0:
                raise ConfigError(f"--seed must be an integer >= 0, got {args.seed}")
            experiment["seeds"] = [args.seed]
    for parameter, flag in EpisodeConfig.settings():
        value = getattr(args, parameter.name) if flag is not None else None
        if value is not None:
            if parameter.name != "starts":  # parsed, and refused as --starts, by the config
                _check_flag(parameter, flag, value)
            experiment[parameter.name] = value
            given[parameter.name] = flag
    if args.start is not None:
        experiment["start"] = list(args.start)
    d = EpisodeConfig()

    def listed(key: str, default: str, every: list[str]) -> list:
        value = experiment.get(key, [default])
        return every if value == "all" else value if isinstance(value, list) else [value]

    def said(key: str, names: list[str]) -> str:  # how the user gave ``key``, for messages
        source = given[key]
        return f"{source} {','.join(names)}" if source.startswith("--") else f"{key} {names} in {source}"

    methods = listed("objectives", d.objective, method_names())
    planners = listed("planners", d.planner, PLANNERS.names())
    for key in ("objectives", "planners", "worlds", "field"):
        _check_loaded(key, listed(key, getattr(d, key.rstrip("s"), None) or "", []))

    def scores(name) -> bool | None:  # None: not a planner (an objective, or unknown)
        return PLANNERS.get(name).spec.needs_objective if isinstance(name, str) and name in PLANNERS.names() else None

    blind = [p for p in dict.fromkeys([*planners, *methods]) if scores(p) is False]
    scoring = [p for p in planners if scores(p)]
    objectives = [m for m in methods if isinstance(m, str) and m in OBJECTIVES.names()]
    blind_planners = [p for p in planners if scores(p) is False]
    if blind_planners and objectives and "objectives" in given:
        what = said("objectives", objectives)
        if scoring:
            raise ConfigError(f"{blind_planners[0]} scores no objective: {what} would not be used with it; to run "
                              f"{blind_planners[0]} beside the objectives, list it among the objectives, not the "
                              "planners")
        raise ConfigError(f"{blind_planners[0]} scores no objective: {what} would not be used; drop "
                          f"{'them' if len(objectives) > 1 else 'it'} or pick a planner that scores")
    applies_to = {  # the components each --*-param flag and each parameter table sets, as they run
        "objective_params": objectives if scoring else [],
        "planner_params": [*planners, *(m for m in methods if scores(m) is False and m not in OBJECTIVES.names())],
        "world_params": listed("worlds", d.world, WORLDS.names()),
        "field_params": listed("field", d.field, FIELDS.names()),
    }
    for key, (kind, registry) in COMPONENT_PARAMS.items():
        names = [n for n in dict.fromkeys(applies_to[key]) if isinstance(n, str)]
        for name in data.get(key, {}) if isinstance(data.get(key), dict) else ():
            if name not in names and name in registry.names():
                runs = f"the {kind}s run are {', '.join(names)}" if names else \
                    f"no {kind} runs ({', '.join(blind) or 'no planner'} scores none)"
                raise ConfigError(f"experiment {args.config}: [{key}.{name}] would not be used: {runs}")
        text = getattr(args, key)
        if text is None:
            continue
        flag = PARAM_FLAGS[key]
        if not names and key != "objective_params":
            continue  # no world or field at all: the experiment's own check says so
        if not names:
            raise ConfigError(f"{', '.join(blind)} scores no objective: {flag} {text} would not be used; drop it "
                              "or pick a planner that scores")
        general, named = _split_params(text)
        for name, items in named.items():
            if name not in names:
                raise ConfigError(f"{flag} {name}.{items[0]}: {kind} {name} is not among the {kind}s run "
                                  f"({', '.join(names)})")
        tables = experiment.setdefault(key, {})
        for name in names:
            items = general + named.get(name, [])
            if not items:
                continue
            if key == "field_params" and is_field_file(name):
                raise ConfigError(f"--field-param: field {name} is a file, and a field file takes no parameters")
            try:
                tables.setdefault(name, {}).update(parse_params(",".join(items), registry.get(name)))
            except ComponentError as err:
                hint = f" (give a parameter to one {kind} as NAME.PARAM=VALUE)" if general and len(names) > 1 else ""
                raise ConfigError(f"{flag}: {err}{hint}") from None
    return experiment, where


def _check_loaded(key: str, names: list) -> None:
    """ComponentError (one line, why) if one of the components ``names`` of the experiment's
    ``key`` (objectives, planners, worlds, field) is a plug-in that failed to load."""
    from planners import OBJECTIVES, PLANNERS

    from .core.components import FIELDS, WORLDS, is_field_file, method_names
    from planners import ComponentError

    registries = {"objectives": (OBJECTIVES, PLANNERS), "planners": (PLANNERS,), "worlds": (WORLDS,),
                  "field": (FIELDS,)}[key]
    known = method_names() if key == "objectives" else registries[0].names()
    for name in names:
        if not isinstance(name, str) or name in known or (key == "field" and is_field_file(name)):
            continue
        for registry in registries:
            failure = registry.failure(name)
            if failure is not None:
                raise ComponentError(failure)


def _configs(args) -> tuple[list, str | None]:
    """The validated runs the command line asks for (each warning printed once), and the
    experiment file's output directory (None if it names none)."""
    from .core.experiment import experiment_configs

    if not getattr(args, "no_progress", False):  # a long field build says so first
        from rover_env.fields import set_build_notices

        set_build_notices(lambda line: print(line, file=sys.stderr, flush=True))
    experiment, where = _experiment(args)
    notice = ""  # every run's settings are checked before the first starts: seconds for a large study
    if getattr(args, "settings_sweep", False) and not getattr(args, "no_progress", False) and sys.stderr.isatty():
        runs = _about_runs(experiment)
        if runs >= CHECK_NOTICE_RUNS:  # a status line on the terminal, erased when the check ends
            notice = f"{args.command}: checking the settings of about {runs} runs..."
            sys.stderr.write(notice)
            sys.stderr.flush()
    try:
        configs = experiment_configs(experiment, where)
    finally:
        if notice:  # a refusal after it is still one line
            sys.stderr.write("\r" + " " * len(notice) + "\r")
            sys.stderr.flush()
    from planners import plugin_warnings

    plugin_warnings.release()  # before the runs begin, once every input is checked
    for config in configs:
        for warning in config.warnings():
            if warning not in _WARNED:
                _WARNED.add(warning)
                print(f"rover-ipp: warning: {warning}", file=sys.stderr)
    return configs, experiment.get("out")


_WARNED: set[str] = set()  # each warning once per process
CHECK_NOTICE_RUNS = 100  # a study of this many runs or more says, on a terminal, that it checks them


def _about_runs(experiment: dict) -> int:
    """Methods x planners x worlds x seeds of an experiment, before any is checked (its
    settings' grids left out): the size a long check announces."""
    from planners import PLANNERS

    from .core.components import WORLDS, method_names

    runs = 1
    for key, names in (("objectives", method_names), ("planners", PLANNERS.names), ("worlds", WORLDS.names)):
        value = experiment.get(key)
        runs *= len(names()) if value == "all" else len(value) if isinstance(value, list) else 1
    seeds = experiment.get("seeds", 1)
    return runs * (seeds if isinstance(seeds, int) else len(seeds) if isinstance(seeds, list) else 1)


def _out(args, experiment_out: str | None, default: str) -> Path:
    """``--out`` if given, else the experiment file's ``out``, else ``default``."""
    return args.out if args.out is not None else Path(experiment_out or default)


COMMAND_HELP = {
    "run": "one episode, one results JSON",
    "sweep": "every objective x planner x world x seed, on local processes or a Dask cluster, resumable",
    "sensitivity": "aEFE, EFE, EI and MI x seeds under the paper's settings and under each open choice "
                   "changed, one sweep a variant in OUT/<variant>",
    "plot": "comparison figure, final table and a single-run figure; sensitivity.md for a directory of "
            "sensitivity variants",
    "bench": "speed figures as JSON (medians)",
    "compare-planners": "DE, casadi and de+casadi on the identical beliefs of DE episodes' planning cycles",
    "horizons": "the horizon study: DE, casadi and de+casadi at n = 2, 3, 5, 8 via-points, at default "
                "settings and at equal planning time; writes horizons.md",
    "fleet": "the team study: aEFE with 1, 2 and 4 rovers sharing one belief and budget, teammates' "
             "fantasies on and off; writes fleet.md",
    "calibrate": "measure what a second of planning buys on this machine (for --planning-time) and keep it "
                 "in the rates file",
    "components": "every registered objective, planner, world and field (plug-ins included) with its "
                  "parameters and their defaults",
    "demo": "one aEFE episode in MuJoCo: video, figures and results JSON",
}


def build_parser(commands=None) -> argparse.ArgumentParser:
    """The command-line parser. Every command is listed; the arguments are declared of the
    ``commands`` named (each command's declarations load the modules they need), of every
    command when it is None."""
    parser = _Parser(prog="rover-ipp", description="Informative path planning by Expected Free Energy.",
                     epilog="--debug, anywhere on the line: the traceback of a failing component too. "
                            "rover-ipp COMMAND --help: the command's settings.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, text in COMMAND_HELP.items():
        p = sub.add_parser(name, help=text, description=text)
        if commands is None or name in commands:
            _DECLARE[name](p)
    return parser


def _declare_run(run) -> None:
    run.add_argument("--out", type=_out_dir, default=None, help="output directory (default: the experiment "
                     "file's out, else results/run)")
    run.add_argument("--figure", action="store_true", help="also write the single-run figure")
    run.add_argument("--video", type=Path, default=None, help="film the episode to this .mp4 (mujoco world)")
    _add_settings(run)
    _add_video(run)


def _declare_sweep(sweep) -> None:
    from .runs.sweep import EXECUTORS

    sweep.add_argument("--workers", type=int, default=2, help="worker processes, local pool or local "
                       "Dask cluster (default %(default)s)")
    sweep.add_argument("--executor", default="local", help=f"{' or '.join(EXECUTORS)} (default %(default)s)")
    sweep.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. "
                       "tcp://10.0.0.5:8786 (with --executor dask; default: start a local cluster)")
    sweep.add_argument("--out", type=_out_dir, default=None, help="output directory (default: the experiment "
                       "file's out, else results/sweep)")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_settings(sweep, sweep=True)


def _declare_sensitivity(sens) -> None:
    from .core.config import EpisodeConfig
    from .studies.sensitivity import VARIANTS

    sens.add_argument("--variants", default="all", help="'all' or a comma list of "
                      f"{', '.join(VARIANTS)} (default %(default)s)")
    sens.add_argument("--seeds", type=int, default=20, help="seeds 0..S-1 (default %(default)s)")
    sens.add_argument("--budget", type=float, default=EpisodeConfig().budget,
                      help="travel budget B, m, for every variant (default %(default)s)")
    sens.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    sens.add_argument("--out", type=_out_dir, default=Path("results/sensitivity"), help="output directory (default %(default)s)")
    sens.add_argument("--no-progress", action="store_true", help="no progress bar")


def _declare_plot(plot) -> None:
    plot.add_argument("directory", type=Path, help="a directory of results JSON files, of variant "
                      "directories written by rover-ipp sensitivity, or a horizons, fleet or compare-planners "
                      "output folder (its report is rewritten)")
    plot.add_argument("--run", default=None, help="the run of the single-run figure: its file name without .json, "
                      "or a prefix of it (such as the run name) that only one run has (default: the first aefe run)")
    plot.add_argument("--no-run-figure", action="store_true", help="no single-run figure: only the comparison "
                      "figure and tables, from the recorded metrics (they need no field file)")


def _declare_bench(bench) -> None:
    bench.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    bench.add_argument("--only", default=None, help="comma list of benchmarks to run (default: all)")
    bench.add_argument("--skip-slow", action="store_true", help="leave out the demo and the 7 x 20 sweep (minutes each)")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar (on stderr; stdout holds the JSON)")


def _declare_compare(compare) -> None:
    compare.add_argument("--casadi-starts", type=int, default=8, help="the challengers' CasADi starts a cycle "
                         "(default %(default)s)")
    compare.add_argument("--out", type=_out_dir, default=Path("results/compare"), help="output directory (default %(default)s)")
    compare.add_argument("--no-progress", action="store_true", help="no progress bar (on stderr)")
    _add_settings(compare, sweep=True, defaults={"objectives": ["aefe", "efe"], "seeds": 5, "planners": ["de"]},
                  planners=False)


def _declare_horizons(horizons) -> None:
    horizons.add_argument("--replay-seeds", type=int, default=5, help="DE missions replayed per cycle a setting "
                          "(default %(default)s)")
    _add_study_arguments(horizons, Path("results/horizons"), "travel budget B, m")


def _declare_fleet(fleet) -> None:
    _add_study_arguments(fleet, None, "the team's travel budget B, m")
    fleet.add_argument("--world", default="kinematic", help="the world the missions run in: kinematic or mujoco, or a "
                       "plug-in's with a fleet (default %(default)s; --out defaults to results/fleet, or "
                       "results/fleet-WORLD for another world)")


def _declare_calibrate(calibrate) -> None:
    calibrate.add_argument("--horizons", default="2,3,5,8", help="comma list of via-point counts (default %(default)s)")


def _declare_components(components) -> None:
    components.add_argument("--kind", default=None, help="only this kind: objective, planner, world or field")


def _declare_demo(demo) -> None:
    demo.add_argument("--out", type=_out_dir, default=Path("results/demo"), help="output directory (default %(default)s)")
    _add_settings(demo, defaults={"objectives": ["aefe"], "worlds": ["mujoco"]})
    _add_video(demo)


_DECLARE = {"run": _declare_run, "sweep": _declare_sweep, "sensitivity": _declare_sensitivity, "plot": _declare_plot,
            "bench": _declare_bench, "compare-planners": _declare_compare, "horizons": _declare_horizons,
            "fleet": _declare_fleet, "calibrate": _declare_calibrate, "components": _declare_components,
            "demo": _declare_demo}


# --------------------------------------------------------------------------------------------
def _mission_progress(config, enabled: bool):
    """A tqdm bar of the budget spent, and the episode's ``progress`` callback that moves it."""
    from tqdm import tqdm

    bar = tqdm(total=round(config.budget, 1), desc=config.run_name, unit="m", disable=not enabled,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} m [{elapsed}<{remaining}]")

    def progress(traveled: float, budget: float) -> None:
        bar.update(round(traveled, 1) - bar.n)

    return bar, progress


def _unpublished(path: Path | None) -> Path | None:
    return None if path is None else path.with_name(f".{path.stem}.unpublished{os.getpid()}{path.suffix}")


def _film_and_run(config, video, show_progress: bool):
    """A context manager: runs the episode (filmed if ``video``, a VideoOptions) and yields its
    result, which the with-block writes. The film and its still are made under hidden names
    beside their paths and moved there when the block ends; if the episode, its film or the
    block fails or is interrupted, they are removed: no video is left without its results."""
    from contextlib import contextmanager
    from dataclasses import replace

    from .runs.results_io import ensure_writable_dir
    from .core.mission import run_episode

    @contextmanager
    def filmed():
        staged = None
        if video is not None:
            ensure_writable_dir(Path(video.path).parent, flag="--video's folder")
            staged = replace(video, path=_unpublished(video.path), still=_unpublished(video.still))
        bar, progress = _mission_progress(config, show_progress)
        try:
            try:
                result = run_episode(config, progress=progress, video=staged)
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


def _summary_line(result: dict) -> str:
    return (f"{result['status']}, {len(result['samples'])} samples over {result['path_length']:.1f} m, "
            f"final RMSE {result['metrics']['rmse'][-1]:.3f}, regret {result['metrics']['simple_regret'][-1]:.3f}")


def _cmd_run(args) -> int:
    from .core.config import ConfigError, filming_problem
    from .runs.results_io import directory_lock, ensure_writable_dir, write_json_atomic

    configs, experiment_out = _configs(args)
    if len(configs) != 1:
        raise ConfigError(f"{'experiment ' + args.config if args.config else 'run'} describes {len(configs)} runs; "
                          "run takes one (use sweep for more, or give --seed, --objective, ...)")
    config = configs[0]
    args.out = _out(args, experiment_out, "results/run")
    video = _video_options(args, config, args.video or Path("unused.mp4"))  # checked even without --video
    if args.video is None:
        video = None
    if video is not None and filming_problem(config.world):
        raise ConfigError(f"--video: {filming_problem(config.world)}")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        name = config.result_name()
        with _film_and_run(config, video, not args.no_progress) as result:
            path = out / f"{name}.json"
            write_json_atomic(path, result)
        print(f"{config.run_name}: {_summary_line(result)} -> {path}")
        if video is not None:
            print(f"video -> {video.path} ({result['video']['frames']} frames)")
        if args.figure:
            from .reports.plots import run_figure

            print(f"figure -> {run_figure(result, out / f'{name}.png')}")
    return 0


def _comma_list(text: str, allowed, what: str) -> list[str]:
    from .core.config import ConfigError
    names = list(allowed) if text == "all" else [v.strip() for v in text.split(",") if v.strip()]
    for name in names or [text]:
        if name not in allowed:
            raise ConfigError(f"unknown {what} {name!r}; allowed: a comma list of {', '.join(allowed)}")
    return list(dict.fromkeys(names))


def _cmd_sweep(args) -> int:
    from .core.config import ConfigError
    from .runs.sweep import EXECUTORS
    from .runs.sweep import run_sweep

    if args.seeds is not None and args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from .core.config import check_at_most
    from .runs.sweep import MAX_WORKERS

    check_at_most("--workers", args.workers, MAX_WORKERS, "each a process of a few hundred MB")
    if args.seeds is not None:
        from .core.experiment import MAX_SEEDS

        check_at_most("--seeds", args.seeds, MAX_SEEDS, "each run's config is held in memory")
    if args.executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {args.executor!r}; allowed: {', '.join(EXECUTORS)}")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    configs, experiment_out = _configs(args)
    args.out = _out(args, experiment_out, "results/sweep")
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


def _add_study_arguments(parser, out: Path, budget_help: str) -> None:
    """A study command's --seeds, --budget, --workers, --out and --no-progress."""
    from .core.config import EpisodeConfig
    parser.add_argument("--seeds", type=int, default=20, help="missions a setting (default %(default)s)")
    parser.add_argument("--budget", type=float, default=EpisodeConfig().budget, help=f"{budget_help} "
                        "(default %(default)s)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    parser.add_argument("--out", type=_out_dir, default=out, help="output directory" + (
        " (default %(default)s)" if out is not None else ""))
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check_study_arguments(args, counts=("seeds", "workers")) -> None:
    """ConfigError (one line) on a count below 1 or a bad budget."""
    from .core.config import ConfigError, EpisodeConfig
    from .core.config import check_at_most
    from .core.experiment import MAX_SEEDS
    from .runs.sweep import MAX_WORKERS

    for name in counts:
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        limit, why = (MAX_WORKERS, "each a process of a few hundred MB") if name == "workers" else \
            (MAX_SEEDS, "each mission's config is held in memory")
        check_at_most(f"--{name.replace('_', '-')}", getattr(args, name), limit, why)
    _check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "budget"), "--budget", args.budget)
    EpisodeConfig(budget=args.budget).validate()


def _study_folder(out: Path) -> None:
    """A study writes into folders below ``out``: check ``out`` itself first, so a refusal
    names what the user gave (OutputError)."""
    from .runs.results_io import ensure_writable_dir

    ensure_writable_dir(out)


def _cmd_horizons(args) -> int:
    from .core.config import ConfigError
    from .studies.horizons import horizon_report, run_study

    _check_study_arguments(args, ("seeds", "replay_seeds", "workers"))
    _study_folder(args.out)
    try:
        failed = run_study(args.out, args.seeds, args.replay_seeds, args.workers, args.budget, not args.no_progress)
        print(horizon_report(args.out, args.seeds), end="")
    except ValueError as err:  # a folder holding another study's missions
        raise ConfigError(str(err)) from None
    print(f"horizons -> {args.out / 'horizons.md'}, {args.out / 'horizons.png'}")
    return 1 if failed else 0


def _cmd_fleet(args) -> int:
    from .core.components import WORLDS
    from .core.config import ConfigError, team_problem
    from .studies.fleet import fleet_report, run_study

    _check_study_arguments(args)
    if args.world not in WORLDS.names():
        raise ConfigError(f"--world: unknown world {args.world!r}; allowed: {', '.join(WORLDS.names())}")
    if team_problem(args.world, 4):  # the study's largest team
        raise ConfigError(f"--world: {team_problem(args.world, 4)}")
    if args.out is None:
        args.out = _out_dir("results/fleet" if args.world == "kinematic" else f"results/fleet-{args.world}")
    _study_folder(args.out)
    try:
        failed = run_study(args.out, args.seeds, args.workers, args.budget, not args.no_progress, world=args.world)
        print(fleet_report(args.out, args.seeds), end="")
    except ValueError as err:  # a folder holding another study's missions
        raise ConfigError(str(err)) from None
    print(f"fleet -> {args.out / 'fleet.md'}, {args.out / 'fleet.png'}")
    return 1 if failed else 0


def _cmd_calibrate(args) -> int:
    from .core.config import ConfigError, EpisodeConfig
    from planners.calibration import cache_path, planning_rates

    try:
        horizons = [int(h) for h in args.horizons.split(",")]
    except ValueError:
        raise ConfigError(f"--horizons must be a comma list of integers, got {args.horizons!r}") from None
    for n in horizons:
        _check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "horizon"), "--horizons", n)
    for n in horizons:
        rates = planning_rates(n, remeasure=True)
        print(f"n = {n}: {rates.plans_per_second:.0f} scored plans a second; a CasADi start costs "
              f"{rates.plans_per_start:.0f} of them (an IPOPT start {rates.plans_per_ipopt_start:.0f})")
    print(f"rates -> {cache_path()}")
    return 0


def _cmd_components(args) -> int:
    from planners import OBJECTIVES, PLANNERS

    from .core.components import FIELDS, WORLDS
    from .core.config import ConfigError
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


def _cmd_sensitivity(args) -> int:
    from .core.config import ConfigError, EpisodeConfig
    from .studies.sensitivity import VARIANTS, variant_configs
    from .runs.sweep import run_sweep

    names = _comma_list(args.variants, VARIANTS, "variant")
    _check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "budget"), "--budget", args.budget)
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from .core.config import check_at_most
    from .core.experiment import MAX_SEEDS
    from .runs.sweep import MAX_WORKERS

    check_at_most("--seeds", args.seeds, MAX_SEEDS, "each run's config is held in memory")
    check_at_most("--workers", args.workers, MAX_WORKERS, "each a process of a few hundred MB")
    plan = {name: variant_configs({**VARIANTS[name], "budget": args.budget}, args.seeds) for name in names}
    _study_folder(args.out)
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
    from .runs.results_io import ensure_writable_dir, figure_png, write_bytes_atomic, write_text_atomic
    from .studies.sensitivity import VARIANTS
    from .studies.sensitivity import sensitivity_plot, sensitivity_table

    order = list(VARIANTS)
    runs = {d.name: variants[d] for d in sorted(
        variants, key=lambda d: (order.index(d.name) if d.name in order else len(order), d.name))}
    ensure_writable_dir(directory)
    table = sensitivity_table(runs)
    figure = directory / "sensitivity.png"
    image = figure_png(sensitivity_plot(runs), dpi=120)  # rendered before anything is written
    write_text_atomic(directory / "sensitivity.md", table)
    write_bytes_atomic(figure, image)
    print(table, end="")
    print(f"sensitivity -> {directory / 'sensitivity.md'}, {figure}")
    return 0


STUDY_MODES = {"horizons": ("default", "equal-time"), "fleet": ("fantasies-on", "fantasies-off")}


def _study_kind(directory: Path) -> str | None:
    """``horizons``, ``fleet`` or ``compare-planners`` for such a command's output folder
    (``horizons-mode``/``fleet-mode`` for one mode's folder inside a study), else None."""
    for kind, modes in STUDY_MODES.items():
        if any((directory / mode / "missions").is_dir() for mode in modes):
            return kind
        if directory.name in modes and (directory / "missions").is_dir():
            return f"{kind}-mode"
    if next(directory.glob("replay_*.json"), None) is not None:
        return "compare-planners"
    return None


def _plot_study(directory: Path, kind: str) -> int:
    """A study command's report rewritten from its folder (its runs are not rerun)."""
    if kind.endswith("-mode"):
        raise UsageError(f"rover-ipp plot: error: {directory} is one mode of a {kind[:-5]} study: plot the study's "
                         f"folder {directory.parent} (its {kind[:-5]} report), or {directory / 'missions'} (these "
                         "missions alone)")
    from .studies.compare import compare_report
    from .studies.fleet import fleet_report
    from .studies.horizons import horizon_report

    report, written = {"horizons": (horizon_report, ("horizons.md", "horizons.png")),
                       "fleet": (fleet_report, ("fleet.md", "fleet.png")),
                       "compare-planners": (compare_report, ("summary.md", "summary.json"))}[kind]
    try:
        text = report(directory)
    except ValueError as err:  # a study folder mixing runs made with other settings, or none
        raise UsageError(f"rover-ipp plot: error: {err}") from None
    print(text, end="")
    print(f"{kind} -> " + ", ".join(str(directory / name) for name in written))
    return 0


def _older_ones(valid: list, older: list) -> list:
    """``valid`` results (path, data) less those of an older rover-ipp, which go to ``older``
    as (path, why) (:func:`~evaluation.reports.plots.older_version`)."""
    from .reports.plots import older_version

    kept = []
    for path, data in valid:
        why = older_version(data)
        (older.append((path, why)) if why else kept.append((path, data)))
    return kept


def _cmd_plot(args) -> int:
    from .runs.results_io import OutputError

    try:
        return _plot(args)
    except OutputError as err:  # a full disk, a read-only folder: one line, nothing half-written
        raise UsageError(f"rover-ipp plot: error: {err}") from None


def _plot(args) -> int:
    """``plot``: every check first (the folder, the --run, the field of the single-run figure),
    then every figure and table rendered, and only then written, each atomically."""
    from .reports.plots import (along_table, comparison_plot, field_problem, final_table, run_plot,
                        world_table)
    from .runs.results_io import ensure_writable_dir, figure_png, scan_results, write_bytes_atomic, write_text_atomic

    directory = args.directory
    if not directory.is_dir():
        raise UsageError(f"rover-ipp plot: error: {directory} is not a directory of results")
    kind = _study_kind(directory)
    if kind is not None:
        return _plot_study(directory, kind)
    scans = {folder: scan_results(folder) for folder in
             [directory, *(d for d in directory.iterdir() if d.is_dir())]}
    for _, invalid in scans.values():
        for path, why in invalid:
            print(f"rover-ipp plot: skipped {path}: {why}", file=sys.stderr)
    older: list = []
    found = _older_ones(scans.pop(directory)[0], older)
    variants = {d: [data for _, data in kept] for d, (valid, _) in scans.items()
                if (kept := _older_ones(valid, older))}
    if older:
        path, why = older[0]
        print(f"rover-ipp plot: note: skipped {len(older)} result{'s' if len(older) > 1 else ''} of an older "
              f"rover-ipp ({path.name}: {why}{', ...' if len(older) > 1 else ''}); rerun "
              f"{'them' if len(older) > 1 else 'it'} with this version to include {'them' if len(older) > 1 else 'it'}",
              file=sys.stderr)
    if not found and variants:
        return _plot_sensitivity(directory, variants)
    if not found:
        raise UsageError(f"rover-ipp plot: error: no results JSON files in {directory}"
                         + (f" but {len(older)} of an older rover-ipp" if older else ""))
    results = [data for _, data in found]
    names = [path.stem for path, _ in found]
    chosen = None
    if args.run is not None:  # a file stem, or a prefix of one (a run name without the hash)
        matching = [n for n in names if n == args.run] or [n for n in names if n.startswith(args.run)]
        if not matching:
            raise UsageError(f"rover-ipp plot: error: no run named {args.run!r} in {directory}")
        if len(matching) > 1:
            raise UsageError(f"rover-ipp plot: error: --run {args.run!r} matches {len(matching)} runs in {directory}: "
                             f"{', '.join(matching)}; give one of these")
        chosen = matching[0]
    if not args.no_run_figure:
        chosen = chosen or next((n for n, r in zip(names, results) if r["config"].get("objective") == "aefe"), names[0])
        single = results[names.index(chosen)]
        why = field_problem(single)
        if why is not None:
            field = Path(single["config"]["field"])
            where = "" if field.is_absolute() else f" (read from {Path.cwd()})"
            raise UsageError(f"rover-ipp plot: error: the field {field}{where} of run {chosen}: {why}; its single-run "
                             "figure cannot draw the field it ran on, so nothing was written (--no-run-figure writes "
                             "the comparison figure and tables, from the recorded metrics)")
    from .core.provenance import warn_if_provenance_differs

    warn_if_provenance_differs(results, "rover-ipp plot")  # one line if they were made differently
    ensure_writable_dir(directory)
    table = final_table(results) + "\n" + along_table(results)
    worlds = world_table(results)
    figure = directory / "comparison.png"
    outputs = {figure: figure_png(comparison_plot(results), dpi=130)}  # rendered before anything is written
    if not args.no_run_figure:
        outputs[directory / f"{chosen}.png"] = figure_png(run_plot(results[names.index(chosen)]), dpi=110)
    outputs[directory / "comparison.md"] = table
    if worlds:
        outputs[directory / "worlds.md"] = worlds
    for path, content in outputs.items():
        (write_text_atomic if isinstance(content, str) else write_bytes_atomic)(path, content)
    print(table, end="")
    single = f", {directory / f'{chosen}.png'}" if not args.no_run_figure else ""
    print(f"figures -> {figure}{single}; table -> {directory / 'comparison.md'}")
    if worlds:
        print(f"kinematic vs MuJoCo -> {directory / 'worlds.md'}")
    return 0


def _cmd_bench(args) -> int:
    from .runs.results_io import ensure_writable_dir, write_json_atomic
    from .studies.bench import BENCHMARKS, SLOW_BENCHMARKS, run_benchmarks

    names = None if args.only is None else _comma_list(args.only, BENCHMARKS, "benchmark")
    if args.out is not None:
        ensure_writable_dir(args.out.parent, flag="--out's folder")
    results = run_benchmarks(names, skip=SLOW_BENCHMARKS if args.skip_slow else (), progress=not args.no_progress)
    text = json.dumps(results, indent=2)
    print(text)
    if args.out is not None:
        write_json_atomic(args.out, results)
    return 0


def _cmd_compare(args) -> int:
    from planners import OBJECTIVES
    from planners.casadi_planner import symbolic_objective_problem

    from .studies.compare import replay_all, summary_table
    from .core.config import ConfigError

    if args.casadi_starts < 1:
        raise ConfigError(f"--casadi-starts must be >= 1, got {args.casadi_starts}")
    from planners.casadi_planner import MAX_STARTS

    from .core.config import check_at_most

    check_at_most("--casadi-starts", args.casadi_starts, MAX_STARTS, "memory grows as starts x readings")
    configs, _ = _configs(args)
    for config in configs:
        if config.objective is None:
            raise ConfigError(f"compare-planners replays the cycles of a scored objective; planner {config.planner} "
                              f"scores none; allowed: {', '.join(OBJECTIVES.names())}")
        problem = symbolic_objective_problem(OBJECTIVES.get(config.objective).factory)
        if problem is not None:
            raise ConfigError(f"compare-planners: {problem}")
    _study_folder(args.out)  # before the bar, so a refusal is one line
    from tqdm import tqdm

    with tqdm(total=len(configs), desc="compare-planners", unit="replay", disable=args.no_progress,
              file=sys.stderr) as bar:
        def report(line: str) -> None:
            tqdm.write(line, file=sys.stdout)
            bar.update()

        summary = replay_all(configs, args.out, args.casadi_starts, report=report)
    print(summary_table(summary), end="")
    return 0


def _cmd_demo(args) -> int:
    from .core.config import ConfigError, filming_problem
    from .reports.plots import run_figure
    from .runs.results_io import directory_lock, ensure_writable_dir, write_json_atomic

    configs, _ = _configs(args)
    if len(configs) != 1:
        raise ConfigError(f"experiment {args.config} describes {len(configs)} runs; demo films one")
    config = configs[0]
    if filming_problem(config.world):
        raise ConfigError(f"demo films its mission: {filming_problem(config.world)}")
    name = config.result_name()
    video = _video_options(args, config, args.out / f"{name}.mp4", still=args.out / f"{name}_frame.png")
    out = ensure_writable_dir(args.out)
    with directory_lock(out):
        with _film_and_run(config, video, not args.no_progress) as result:
            json_path = out / f"{name}.json"
            write_json_atomic(json_path, result)
        figure = run_figure(result, out / f"{name}.png")
    print(f"demo: {config.run_name}: {_summary_line(result)}; {result['physics']['simulated_seconds']:.0f} s "
          f"of driving in {result['wall_time_s']:.0f} s")
    print(f"results -> {json_path}\nfigure  -> {figure}\nvideo   -> {video.path} "
          f"({result['video']['frames']} frames)\nframe   -> {video.still}")
    return 0


def settings_reference() -> str:
    """``docs/settings.md``: every episode setting's flag, default, allowed values and meaning,
    from their one declaration (:meth:`EpisodeConfig.settings`); ``make docs`` writes it and a
    test fails when the file is stale."""
    from .core.config import EpisodeConfig

    rows = ["# Episode settings", "",
            "Generated from `EpisodeConfig`'s declarations by `make docs` (a test fails when this file is "
            "stale). `run`, `sweep`, `compare-planners` and `demo` take each as a flag, an experiment file as "
            "a key; every result records them in `config`. `rover-ipp COMMAND --help` says the same.", "",
            "| flag | experiment key | default | allowed | meaning |", "|---|---|---|---|---|"]
    for parameter, flag in EpisodeConfig.settings():
        allowed = parameter.allowed() + (" or unset" if parameter.optional else "")
        rows.append(f"| {flag or '(experiment file only)'} | `{parameter.name}` | `{parameter.default!r}` | "
                    f"{allowed} | {parameter.spec.help.replace('|', '/')} |")
    rows += ["", "Besides these: `--objective(s)`, `--planner(s)`, `--world`, `--seed(s)`, `--start X,Y`, "
             "`--config FILE`, and the components' parameters `--objective-param`, `--planner-param`, "
             "`--world-param`, `--field-param NAME=VALUE,...` (`rover-ipp components` lists them; in a "
             "sweep, `--objective-param aefe.tau2_max=10` gives a parameter to one component alone). An "
             "experiment file's relative paths (`out`, a field or terrain file) are from the file's folder (a "
             "shipped experiment's `out` from the current directory); `--out` on the command line is from the "
             "current directory.", ""]
    return "\n".join(rows)


COMMANDS = {"run": _cmd_run, "sweep": _cmd_sweep, "components": _cmd_components, "calibrate": _cmd_calibrate,
            "horizons": _cmd_horizons, "fleet": _cmd_fleet, "sensitivity": _cmd_sensitivity, "plot": _cmd_plot,
            "bench": _cmd_bench, "compare-planners": _cmd_compare, "demo": _cmd_demo}

# The errors that mean bad input (one line, exit 2), by module: a module not loaded yet cannot
# have raised its error, so none is imported just to be caught.
USER_ERRORS = {"evaluation.core.config": ("ConfigError",), "planners.registry": ("ComponentError",),
               "rover_env.fields": ("FieldError",), "evaluation.runs.results_io": ("OutputError", "LockedError"),
               "evaluation.runs.sweep": ("SweepError",), "rover_env.rendering": ("RenderError", "VideoWriteError"),
               "rover_env.rover": ("ModelError",)}
OUR_PACKAGES = ("planners", "rover_env", "evaluation")
REGISTRIES = {"planners.objectives": "OBJECTIVES", "planners.result": "PLANNERS",
              "evaluation.core.components": ("WORLDS", "FIELDS")}


def _user_errors() -> tuple[type, ...]:
    loaded = [(sys.modules[m], names) for m, names in USER_ERRORS.items() if m in sys.modules]
    return (UsageError, *(getattr(module, name) for module, names in loaded for name in names))


def failed_plugin(err: BaseException):
    """The plug-in component (a registered component whose factory lives outside rover-ipp's
    packages) in whose code ``err`` was raised, innermost first; None if no plug-in's code is
    on the traceback."""
    plugins = {}
    for module_name, names in REGISTRIES.items():
        module = sys.modules.get(module_name)
        for name in (names,) if isinstance(names, str) else names:
            for component in (getattr(module, name).loaded() if module else ()):
                package = component.factory.__module__.split(".")[0]
                if package not in OUR_PACKAGES:
                    plugins.setdefault(package, []).append(component)
    frames, tb = [], err.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame.f_globals.get("__name__", ""))
        tb = tb.tb_next
    for frame_module in reversed(frames):
        candidates = plugins.get(frame_module.split(".")[0], [])
        exact = [c for c in candidates if c.factory.__module__ == frame_module]
        if exact or candidates:
            return (exact or candidates)[0]
    return None


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    import threading

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = _joined_values([a for a in argv if a != "--debug"])
    command = _command_of(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler) if in_main_thread else None
    from planners import plugin_warnings

    try:
        plugin_warnings.hold()  # a broken plug-in's warning, unless the command fails for asking for it
        args = build_parser([command]).parse_args(argv)
        status = COMMANDS[args.command](args)
        plugin_warnings.release()
        return status
    except KeyboardInterrupt:
        print(interrupted_message(command), file=sys.stderr)
        if STARTED_AS_PROGRAM:  # the last word: no library's exit handler may add a traceback after it
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        return 130
    except Exception as err:
        if isinstance(err, _user_errors()):
            plugin_warnings.release(error=str(err))
            print(error_line(command, str(err)), file=sys.stderr)
            return 2
        plugin_warnings.release()
        plugin = failed_plugin(err)
        if plugin is None:
            raise  # rover-ipp's own failure: a bug, with its traceback
        if debug:
            import traceback

            traceback.print_exc()
        cause = (str(err).strip().splitlines() or [""])[0]
        print(error_line(command, "") + f"plug-in {plugin.kind} {plugin.name!r} ({plugin.factory.__module__}) failed: "
              f"{type(err).__name__}{': ' + cause if cause else ''}"
              f"{'' if debug else ' (rerun with --debug for the traceback)'}", file=sys.stderr)
        return 1
    finally:
        plugin_warnings.discard()  # warnings held past an interruption are not kept for later
        if in_main_thread:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    sys.exit(main())
