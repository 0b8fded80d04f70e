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
import tomllib
from pathlib import Path

from planners import OBJECTIVES, PLANNERS

from .components import WORLDS, method_names
from .config import COMPONENT_PARAMS, ConfigError, EpisodeConfig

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
