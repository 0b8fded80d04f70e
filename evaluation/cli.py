"""The ``rover-ipp`` command line: run, sweep, sensitivity, plot, compare-planners, horizons, fleet,
calibrate, bench, components, demo.

Bad input ends with one line on stderr, ``rover-ipp <command>: error: <message>``, saying what
is wrong and what is allowed in the names the user typed (flags, or an experiment file's keys),
and exit status 2, before anything is written. A plug-in component that fails ends the command with one
line naming it, and exit status 1 (``--debug``, anywhere on the line, adds the traceback).
Ctrl-C ends it with one line and exit status 130, from the first instruction on (the package's
``__init__`` takes it until :func:`main` runs); SIGTERM, once :func:`main` runs, the same way
with exit status 143. This module imports only the standard library
when it loads, and each command loads what it needs, so ``rover-ipp --help`` answers at once.

The commands of the studies (sensitivity, bench, compare-planners, horizons, fleet) are their
:class:`~evaluation.studies.base.Study`'s, registered as found (:func:`_commands`, listed after
``sweep``, a study's module loaded when its command runs); ``plot`` on a study's folder
rewrites that study's report.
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
from pathlib import Path  # noqa: E402


def _out_dir(text: str) -> Path:
    """``--out`` as a path (:func:`evaluation.studies.base.out_dir`, shared with the studies)."""
    from .studies.base import out_dir

    return out_dir(text)


def _check_flag(parameter, flag: str, value) -> None:
    """:func:`evaluation.studies.base.check_flag` (shared with the studies): ConfigError naming
    ``flag`` if ``value`` is not allowed for the setting ``parameter``."""
    from .studies.base import check_flag

    check_flag(parameter, flag, value)


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{self.prog}: error: {message}")


def error_line(command: str | None, message: str) -> str:
    """The one line of a user error: ``rover-ipp <command>: error: <message>`` (``rover-ipp:
    error: ...`` before a command is known); a message that already carries a ``rover-ipp``
    prefix (argparse's, plot's) is given this one instead."""
    prefix = f"rover-ipp {command}" if command in _commands() else "rover-ipp"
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


def _split_params(text: str, flag: str) -> tuple[list[str], dict[str, list[str]]]:
    """The items of a ``--*-param`` value given as ``flag``: those for every component
    (``tau2=5``) and those for one (``aefe.tau2=5``: NAME.PARAM=VALUE; a parameter's name has no
    dot, a component's may); an empty item (``tau2=5,,beta=1``) is a ConfigError."""
    from .core.config import ConfigError

    general, named = [], {}
    items = [t.strip() for t in text.split(",")]
    if "" in items:
        raise ConfigError(f"{flag}: empty item in {text!r} (give NAME=VALUE pairs separated by single commas)")
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, param = key.strip().rpartition(".")
        if dot and sep and name:
            named.setdefault(name, []).append(f"{param}={value}")
        else:
            general.append(item)
    return general, named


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
    from .studies.base import comma_items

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
                experiment[key] = "all" if text == "all" else comma_items(text, flag)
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
        general, named = _split_params(text, flag)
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


COMMAND_HELP = {  # the CLI's own commands; a study's help is its Study's
    "run": "one episode, one results JSON",
    "sweep": "every objective x planner x world x seed, on local processes or a Dask cluster, resumable",
    "plot": "comparison figure, final table and a single-run figure; sensitivity.md for a directory of "
            "sensitivity variants",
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
    for name, (text, declare, _) in _commands().items():
        p = sub.add_parser(name, help=text, description=text)
        if commands is None or name in commands:
            declare(p)
    return parser


_COMMANDS: dict = {}


def _commands() -> dict:
    """Every command, ``name -> (help, declare(parser), command(args) -> exit status)``: the
    CLI's own, with each study's after ``sweep`` (:func:`evaluation.studies.study_commands`;
    its module, and its Study's ``add_arguments`` and ``command``, loaded when called). Found
    once a process."""
    if not _COMMANDS:
        from .studies import study_commands

        def of_study(module: str, part: str):
            def call(value):
                from .studies import study_of

                return getattr(study_of(module), part)(value)

            return call

        own = {name: (text, _DECLARE[name], _RUN[name]) for name, text in COMMAND_HELP.items()}
        studies = {name: (text, of_study(module, "add_arguments"), of_study(module, "command"))
                   for name, (module, text) in study_commands().items()}
        first = ("run", "sweep")
        _COMMANDS.update({**{n: own[n] for n in first}, **studies,
                          **{n: c for n, c in own.items() if n not in first}})
    return _COMMANDS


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


def _declare_plot(plot) -> None:
    plot.add_argument("directory", type=Path, help="a directory of results JSON files, of variant "
                      "directories written by rover-ipp sensitivity, or a horizons, fleet or compare-planners "
                      "output folder (its report is rewritten)")
    plot.add_argument("--run", default=None, help="the run of the single-run figure: its file name without .json, "
                      "or a prefix of it (such as the run name) that only one run has (default: the first aefe run)")
    plot.add_argument("--no-run-figure", action="store_true", help="no single-run figure: only the comparison "
                      "figure and tables, from the recorded metrics (they need no field file)")
    plot.add_argument("--x", default="distance", help="the figures' x axis: distance (the path length, m) or "
                      "energy (the Wh drawn: runs with an energy budget, or in the mujoco world) "
                      "(default %(default)s)")


def _declare_calibrate(calibrate) -> None:
    calibrate.add_argument("--horizons", default="2,3,5,8", help="comma list of via-point counts (default %(default)s)")


def _declare_components(components) -> None:
    components.add_argument("--kind", default=None, help="only this kind: objective, planner, world or field")


def _declare_demo(demo) -> None:
    demo.add_argument("--out", type=_out_dir, default=Path("results/demo"), help="output directory (default %(default)s)")
    _add_settings(demo, defaults={"objectives": ["aefe"], "worlds": ["mujoco"]})
    _add_video(demo)


_DECLARE = {"run": _declare_run, "sweep": _declare_sweep, "plot": _declare_plot, "calibrate": _declare_calibrate,
            "components": _declare_components, "demo": _declare_demo}


# --------------------------------------------------------------------------------------------
def _mission_progress(config, enabled: bool):
    """A tqdm bar of the budget spent, and the episode's ``progress`` callback that moves it."""
    from tqdm import tqdm

    unit = "Wh" if config.budget_kind == "energy" else "m"
    bar = tqdm(total=round(config.budget, 1), desc=config.run_name, unit=unit, disable=not enabled,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} " + unit + " [{elapsed}<{remaining}]")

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


def _one_run_hint(configs: list) -> str:
    """What tells ``configs`` apart, as the flags that would pick one of them, e.g. ``give one
    --objective (aefe, efe, ...)``."""
    varying = []
    for name in ("objective", "planner", "world", "seed", "rovers", "budget"):
        values = list(dict.fromkeys(str(getattr(c, name)) for c in configs))
        if len(values) > 1:
            shown = ", ".join(values[:4]) + (", ..." if len(values) > 4 else "")
            varying.append(f"--{name} ({shown})")
    return "give one " + " and one ".join(varying) if varying else "its runs differ in their parameters"


def _summary_line(result: dict) -> str:
    energy = f" and {result['energy']:.2f} Wh" if result.get("energy") is not None else ""
    return (f"{result['status']}, {len(result['samples'])} samples over {result['path_length']:.1f} m{energy}, "
            f"final RMSE {result['metrics']['rmse'][-1]:.3f}, regret {result['metrics']['simple_regret'][-1]:.3f}")


def _cmd_run(args) -> int:
    from .core.config import ConfigError, filming_problem
    from .runs.results_io import directory_lock, ensure_writable_dir, write_json_atomic

    configs, experiment_out = _configs(args)
    if len(configs) != 1:
        raise ConfigError(f"{'experiment ' + args.config if args.config else 'run'} describes {len(configs)} runs; "
                          f"run takes one: {_one_run_hint(configs)} (or use sweep for all of them)")
    config = configs[0]
    args.out = _out(args, experiment_out, "results/run")
    video = _video_options(args, config, args.video or Path("unused.mp4"))  # checked even without --video
    if args.video is None:
        video = None
    problem = None if video is None else filming_problem(config.world)
    if problem:
        raise ConfigError(f"--video: {problem}")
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


def _cmd_calibrate(args) -> int:
    from .core.config import ConfigError, EpisodeConfig
    from planners.calibration import cache_path, planning_rates

    from .studies.base import comma_items

    items = comma_items(args.horizons, "--horizons", "integers")  # an empty item or a repeat: one line
    try:
        horizons = [int(h) for h in items]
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


def _cmd_plot(args) -> int:
    from .runs.results_io import OutputError

    try:
        return _plot(args)
    except OutputError as err:  # a full disk, a read-only folder: one line, nothing half-written
        raise UsageError(f"rover-ipp plot: error: {err}") from None


def _study_holding(directory: Path):
    """``(study, mode)``: the study whose folder ``directory`` is (mode None), or one of whose
    modes' folder it is; ``(None, None)`` if none's. Modes first: a mode's folder holds
    missions, which would make it a folder of sweeps."""
    from .studies import all_studies

    studies = all_studies()
    for study in studies:
        mode = study.mode_of(directory)
        if mode is not None:
            return study, mode
    return next(((study, None) for study in studies if study.holds(directory)), (None, None))


def _plot_study(directory: Path, study, mode: str | None) -> int:
    """A study's report rewritten from its folder (its runs are not rerun)."""
    if mode is not None:
        raise UsageError(f"rover-ipp plot: error: {directory} is one mode of a {study.name} study: plot the study's "
                         f"folder {directory.parent} (its {study.name} report), or {directory / 'missions'} (these "
                         "missions alone)")
    try:
        text = study.report(directory)
    except ValueError as err:  # a study folder mixing runs made with other settings, or none
        raise UsageError(f"rover-ipp plot: error: {err}") from None
    print(text, end="")
    print(f"{study.name} -> {study.written(directory)}")
    return 0


def _plot(args) -> int:
    """``plot``: every check first (the folder, the --run, the field of the single-run figure),
    then every figure and table rendered, and only then written, each atomically. A study's
    folder (its Study ``holds`` it: a sensitivity study's is a folder of sweeps) is its report's."""
    from .reports.plots import (X_AXES, along_table, axis_problem, comparison_plot, field_problem, final_table,
                                run_plot, world_table)
    from .runs.results_io import ensure_writable_dir, figure_png, write_bytes_atomic, write_text_atomic
    from .studies.base import read_results_folders

    directory = args.directory
    if not directory.is_dir():
        raise UsageError(f"rover-ipp plot: error: {directory} is not a directory of results")
    if args.x not in X_AXES:
        raise UsageError(f"rover-ipp plot: error: unknown --x {args.x!r}; allowed: {', '.join(X_AXES)}")
    study, mode = _study_holding(directory)
    if study is not None:
        for flag, given in (("--x", args.x != "distance"), ("--run", args.run is not None),
                            ("--no-run-figure", args.no_run_figure)):
            if given:
                raise UsageError(f"rover-ipp plot: error: {flag} is for a folder of results; {directory} is a "
                                 f"{study.name} study's, whose report draws its own figures")
        return _plot_study(directory, study, mode)
    found, _, older = read_results_folders(directory)  # its own; its folders' are the sensitivity study's if it has none
    if not found:
        raise UsageError(f"rover-ipp plot: error: no results JSON files in {directory}"
                         + (f" but {len(older)} of an older rover-ipp" if older else ""))
    results = [data for _, data in found]
    names = [path.stem for path, _ in found]
    problem = axis_problem(results, args.x, names)
    if problem is not None:
        raise UsageError(f"rover-ipp plot: error: --x {args.x}: {problem}")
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
    outputs = {figure: figure_png(comparison_plot(results, args.x), dpi=130)}  # rendered before anything is written
    if not args.no_run_figure:
        outputs[directory / f"{chosen}.png"] = figure_png(run_plot(results[names.index(chosen)], x=args.x), dpi=110)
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


def _cmd_demo(args) -> int:
    from .core.config import ConfigError, filming_problem
    from .reports.plots import run_figure
    from .runs.results_io import directory_lock, ensure_writable_dir, write_json_atomic

    configs, _ = _configs(args)
    if len(configs) != 1:
        raise ConfigError(f"experiment {args.config} describes {len(configs)} runs; demo films one")
    config = configs[0]
    problem = filming_problem(config.world)
    if problem:
        raise ConfigError(f"demo films its mission: {problem}")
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


_RUN = {"run": _cmd_run, "sweep": _cmd_sweep, "plot": _cmd_plot, "calibrate": _cmd_calibrate,
        "components": _cmd_components, "demo": _cmd_demo}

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


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``, a scheduler's stop), taken as a Ctrl-C is: the command stops its
    workers, keeps what is finished and ends with the same line, exit status 143 (128 + 15)."""


def _terminated(signum, frame) -> None:
    raise Terminated()


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    import threading

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = _joined_values([a for a in argv if a != "--debug"])
    command = _command_of(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler) if in_main_thread else None
    previous_term = signal.signal(signal.SIGTERM, _terminated) if in_main_thread else None
    from planners import plugin_warnings

    try:
        plugin_warnings.hold()  # a broken plug-in's warning, unless the command fails for asking for it
        args = build_parser([command]).parse_args(argv)
        status = _commands()[args.command][2](args)
        plugin_warnings.release()
        return status
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated)
        status = 128 + (signal.SIGTERM if isinstance(err, Terminated) else signal.SIGINT)
        print(interrupted_message(command), file=sys.stderr)
        if STARTED_AS_PROGRAM:  # the last word: no library's exit handler may add a traceback after it
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
        return status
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
            signal.signal(signal.SIGTERM, previous_term)


if __name__ == "__main__":
    sys.exit(main())
