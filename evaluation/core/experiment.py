"""Experiments as data: which methods, planners, worlds, seeds and settings to run.

An experiment is a TOML file (``rover-ipp sweep --config FILE``) or the command line's flags;
both become the same dict and :func:`experiment_configs` expands it. Keys:

* ``objectives``: ``"all"`` or a list of methods (objectives, or planners that score none such
  as ``coverage``); ``planners``, ``worlds``: lists; ``seeds``: a count S (seeds 0..S-1) or a
  list of seeds, at most :data:`MAX_SEEDS` (100 000);
* any episode setting of :class:`~evaluation.core.config.EpisodeConfig` by its name (``budget``,
  ``gp_mean``, ...); a list is a grid over its values (``start`` is a grid when it is a list
  of pairs);
* ``[objective_params.NAME]``, ``[planner_params.NAME]``, ``[world_params.NAME]``,
  ``[field_params.NAME]``: parameters of the component NAME, a list again a grid;
* ``out``: the default output directory.

Each name, seed and grid value is given once (a repeat is refused, not dropped), and a file
holds at least one key besides ``out`` (an empty one would run every default).

Every combination is one run (a planner that scores no objective runs once per world, seed
and settings, whatever the objectives), at most :data:`MAX_RUNS` (a million) in all. ``terrain`` applies to the worlds that have a ground.
The experiments shipped with rover-ipp (:data:`SHIPPED`) are found by name
(``--config comparison``).
"""

from __future__ import annotations

import itertools
import json
import sys
import tomllib
from pathlib import Path

from planners import OBJECTIVES, PLANNERS, ComponentError, parse_params, plugin_warnings
from rover_env.fields import set_build_notices

from .components import FIELDS, WORLDS, is_field_file, method_names
from .config import ConfigError, EpisodeConfig
from .settings import COMPONENT_PARAMS
from .flags import check_flag, comma_items

EXPERIMENTS_DIR = Path(__file__).resolve().parents[1] / "experiments"  # evaluation/experiments
SHIPPED = {p.stem: p for p in sorted(EXPERIMENTS_DIR.glob("*.toml"))}
LIST_KEYS = ("objectives", "planners", "worlds", "seeds")
MAX_SEEDS = 100_000  # a count S of seeds (0..S-1): each run's config is built, validated and held in memory
MAX_RUNS = 1_000_000  # runs an experiment may describe: each a config of a few KB in memory, checked in ~30 ms


def setting_names() -> list[str]:
    return [p.name for p, _ in EpisodeConfig.settings() if p.name != "seed"] + ["start"]


def read_experiment(spec: str | Path) -> dict:
    """The experiment in the TOML file ``spec`` (or the shipped one of that name), checked for
    unknown keys; ConfigError with one line naming the file."""
    path = SHIPPED[str(spec)] if str(spec) in SHIPPED else Path(spec)  # a bare name is a shipped one
    if path.is_dir():
        raise ConfigError(f"experiment {spec}: is a directory, not a TOML file")
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"experiment {spec}: no such file; shipped experiments: {', '.join(SHIPPED)}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"experiment {spec}: cannot read it ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"experiment {spec}: not valid TOML ({err})") from None
    allowed = [*LIST_KEYS, *setting_names(), *COMPONENT_PARAMS, "out"]
    for key in data:
        if key not in allowed:
            raise ConfigError(f"experiment {spec}: unknown key {key!r}; allowed: {', '.join(allowed)}")
    for key in COMPONENT_PARAMS:
        tables = data.get(key, {})
        if not isinstance(tables, dict) or not all(isinstance(t, dict) for t in tables.values()):
            raise ConfigError(f"experiment {spec}: {key} must be tables [{key}.NAME] of parameters")
    if "out" in data and (not isinstance(data["out"], str) or not data["out"].strip()):
        raise ConfigError(f"experiment {spec}: out must be a directory path, got {data['out']!r}")
    if not any(key != "out" and (key not in COMPONENT_PARAMS or any(data[key].values())) for key in data):
        raise ConfigError(f"experiment {spec}: holds no settings (it would run every default); give objectives, "
                          "planners, worlds, seeds or an episode setting")
    return data


def _names(value, allowed: list[str], what: str) -> list[str]:
    if value == "all":
        return list(allowed)
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{what}s must be 'all' or a list of names; allowed: {', '.join(allowed)}")
    for name in names:
        if name not in allowed:
            raise ConfigError(f"unknown {what} {name!r}; allowed: a comma list of {', '.join(allowed)}")
    _once(names, f"{what}s")
    return list(names)


def _once(values: list, what: str) -> None:
    """ConfigError if a value of the list ``values`` (the key ``what``) is given twice (3 and
    3.0 alike): a repeat was once dropped silently."""
    def same(value):  # a hashable stand-in, equal for equal values
        if isinstance(value, list):
            return "list", tuple(same(v) for v in value)
        if isinstance(value, dict):
            return "table", tuple(sorted((k, same(v)) for k, v in value.items()))
        return ("bool", value) if isinstance(value, bool) else value

    seen = set()
    for value in values:
        if same(value) in seen:
            raise ConfigError(f"{what}: {value} is given twice")
        seen.add(same(value))


def _seeds(value) -> list[int]:
    too_many = f"seeds must be a count from 1 to {MAX_SEEDS} or a list of at most {MAX_SEEDS} seeds >= 0 " \
               "(each run's config is held in memory), got "
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ConfigError(f"seeds must be a count >= 1 or a list of seeds >= 0, got {value}")
        if value > MAX_SEEDS:
            raise ConfigError(f"{too_many}{value}")
        return list(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value):
        _once(value, "seeds")
        seeds = list(value)
        if len(seeds) > MAX_SEEDS:
            raise ConfigError(f"{too_many}a list of {len(seeds)}")
        return seeds
    raise ConfigError(f"seeds must be a count >= 1 or a list of seeds >= 0, got {value!r}")


def _grid(values: dict, pairs: tuple[str, ...] = ()) -> list[dict]:
    """Every combination of ``values`` (a list is a grid; for a key in ``pairs``, a list of
    lists is)."""
    axes = []
    for key, value in values.items():
        is_grid = _is_grid(key, value, pairs)
        if is_grid and not value:
            raise ConfigError(f"{key}: an empty list of values")
        axes.append([(key, v) for v in value] if is_grid else [(key, value)])
    return [dict(combo) for combo in itertools.product(*axes)]


def _is_grid(key: str, value, pairs: tuple[str, ...] = ()) -> bool:
    return isinstance(value, list) and (key not in pairs or (value and all(isinstance(v, list) for v in value)))


def _grid_size(values, pairs: tuple[str, ...] = ()) -> int:
    """How many combinations :func:`_grid` makes of ``values``, without making them."""
    size = 1
    for key, value in (values.items() if isinstance(values, dict) else ()):
        size *= max(len(value), 1) if _is_grid(key, value, pairs) else 1
    return size


def experiment_configs(experiment: dict, where: str = "experiment") -> list[EpisodeConfig]:
    """Every run of ``experiment`` (see the module docstring), validated with its field;
    ConfigError (prefixed with ``where``) on the first bad value."""
    try:
        return _expand(experiment)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}" if where != "experiment" else str(err)) from None


def _expand(experiment: dict) -> list[EpisodeConfig]:
    default = EpisodeConfig()
    methods = _names(experiment.get("objectives", [default.objective]), method_names(), "objective")
    planners = _names(experiment.get("planners", [default.planner]), PLANNERS.names(), "planner")
    worlds = _names(experiment.get("worlds", [default.world]), WORLDS.names(), "world")
    seeds = _seeds(experiment.get("seeds", 1))
    settings = {k: v for k, v in experiment.items() if k in setting_names()}
    for value in ([settings["start"]] if "start" in settings else []):
        if value is not None and not isinstance(value, list):
            raise ConfigError(f"start must be [X, Y] in metres (or a list of them), got {value!r}")
    params = {k: experiment.get(k, {}) for k in COMPONENT_PARAMS}
    for key, (kind, registry) in COMPONENT_PARAMS.items():
        for name in params[key]:
            if name not in registry.names():
                raise ConfigError(f"{key}: unknown {kind} {name!r}; allowed: {', '.join(registry.names())}")
    runs = len(methods) * len(planners) * len(worlds) * len(seeds) * _grid_size(settings, ("start",))
    for tables in params.values():
        runs *= max([_grid_size(table) for table in tables.values()], default=1)
    if runs > MAX_RUNS:
        raise ConfigError(f"the experiment describes up to {runs} runs (methods x planners x worlds x seeds x the "
                          f"settings' grids); at most {MAX_RUNS} allowed, each run's config is held in memory: "
                          "give fewer seeds or shorter lists")
    for key, value in settings.items():  # a grid's values, each once
        if _is_grid(key, value, ("start",)):
            _once(value, key)
    for key, tables in params.items():
        for name, table in tables.items():
            for param, value in table.items():
                if isinstance(value, list):
                    _once(value, f"[{key}.{name}] {param}")
    configs = {}
    for method, planner, world in itertools.product(methods, planners, worlds):
        if method in PLANNERS.names() and method not in OBJECTIVES.names():
            objective, planner = None, method  # a method that is a planner (coverage)
        else:
            objective = method
        if not PLANNERS.get(planner).spec.needs_objective:
            objective = None
        has_terrain = WORLDS.get(world).spec.terrain
        for values in _grid(settings, pairs=("start",)):
            if not has_terrain and "terrain" in values and any(WORLDS.get(w).spec.terrain for w in worlds):
                values = {**values, "terrain": None}  # the ground is the other worlds' setting: this one's own
            if isinstance(values.get("start"), list):
                values["start"] = tuple(values["start"])
            field = values.get("field", default.field)
            grids = [_grid(params["objective_params"].get(objective, {})) if objective else [{}],
                     _grid(params["planner_params"].get(planner, {})), _grid(params["world_params"].get(world, {})),
                     _grid(params["field_params"].get(field, {}))]
            for op, pp, wp, fp in itertools.product(*grids):
                for seed in seeds:
                    config = EpisodeConfig(objective=objective, planner=planner, world=world, seed=seed,
                                           objective_params=op, planner_params=pp, world_params=wp,
                                           field_params=fp, **values).validate_with_field()
                    configs.setdefault(json.dumps(config.to_dict(), sort_keys=True), config)
    return list(configs.values())


# ---- the experiment the command line describes ----------------------------------------------
# What ``run``, ``sweep``, ``demo`` and ``compare-planners`` are asked for, resolved from their
# flags and an experiment file (the CLI only parses and dispatches: evaluation.cli).

PARAM_FLAGS = {"objective_params": "--objective-param", "planner_params": "--planner-param",
               "world_params": "--world-param", "field_params": "--field-param"}


def read_config_file(spec: str) -> dict:
    """The ``--config`` experiment, its relative paths (``out``, a field file, a terrain file)
    taken from the file's folder, not the current directory; a shipped experiment's ``out`` is
    the current directory's (``results/...``)."""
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


def split_component_params(text: str, flag: str) -> tuple[list[str], dict[str, list[str]]]:
    """The items of a ``--*-param`` value given as ``flag``: those for every component
    (``tau2=5``) and those for one (``aefe.tau2=5``: NAME.PARAM=VALUE; a parameter's name has no
    dot, a component's may); an empty item (``tau2=5,,beta=1``) is a ConfigError."""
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


def command_line_experiment(args) -> tuple[dict, str]:
    """The experiment the command line describes: the command's defaults, then the
    ``--config`` file's values, then every flag given; and where it came from (for messages).

    What was given (a flag, or a key of the file) is told from what a default fills in: an
    objective given for a planner that scores none, a ``--*-param`` (or a file's parameter
    table) for a component that does not run, and a broken plug-in asked for by name are each
    a one-line ConfigError."""
    sweep = args.settings_sweep
    experiment = {**({"objectives": "all", "seeds": 20} if sweep else {}), **args.settings_defaults}
    if args.config is not None and not args.config.strip():
        raise ConfigError("--config must be an experiment TOML file or the name of a shipped one, not empty")
    given: dict[str, str] = {}  # key -> the flag, or the file, that gave it
    data = read_config_file(args.config) if args.config is not None else {}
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
                check_loaded(key, [value])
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
                check_flag(parameter, flag, value)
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
        check_loaded(key, listed(key, getattr(d, key.rstrip("s"), None) or "", []))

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
        general, named = split_component_params(text, flag)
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


def check_loaded(key: str, names: list) -> None:
    """ComponentError (one line, why) if one of the components ``names`` of the experiment's
    ``key`` (objectives, planners, worlds, field) is a plug-in that failed to load."""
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


def command_line_configs(args) -> tuple[list, str | None]:
    """The validated runs the command line asks for (each warning printed once), and the
    experiment file's output directory (None if it names none)."""
    if not getattr(args, "no_progress", False):  # a long field build says so first
        set_build_notices(lambda line: print(line, file=sys.stderr, flush=True))
    experiment, where = command_line_experiment(args)
    notice = ""  # every run's settings are checked before the first starts: seconds for a large study
    if getattr(args, "settings_sweep", False) and not getattr(args, "no_progress", False) and sys.stderr.isatty():
        runs = runs_about(experiment)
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
    plugin_warnings.release()  # before the runs begin, once every input is checked
    for config in configs:
        for warning in config.warnings():
            if warning not in _WARNED:
                _WARNED.add(warning)
                print(f"rover-ipp: warning: {warning}", file=sys.stderr)
    return configs, experiment.get("out")


_WARNED: set[str] = set()  # each warning once per process
CHECK_NOTICE_RUNS = 100  # a study of this many runs or more says, on a terminal, that it checks them


def runs_about(experiment: dict) -> int:
    """Methods x planners x worlds x seeds of an experiment, before any is checked (its
    settings' grids left out): the size a long check announces."""
    runs = 1
    for key, names in (("objectives", method_names), ("planners", PLANNERS.names), ("worlds", WORLDS.names)):
        value = experiment.get(key)
        runs *= len(names()) if value == "all" else len(value) if isinstance(value, list) else 1
    seeds = experiment.get("seeds", 1)
    return runs * (seeds if isinstance(seeds, int) else len(seeds) if isinstance(seeds, list) else 1)
