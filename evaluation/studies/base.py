"""The one interface every study keeps (:class:`Study`), and what the study commands share.

A study is one module of :mod:`evaluation.studies` holding ``STUDY = Study(...)``;
:func:`evaluation.studies.all_studies` finds it and ``rover-ipp`` registers its command, and
``rover-ipp plot`` rewrites its report, with no other file edited. So that ``rover-ipp
--help`` answers at once, a study module imports only the standard library and light modules
(this one, another study's) when it loads; its functions import what they use (numpy, the
core, the reports). This module imports only the standard library.

Besides :class:`Study`: the study commands' shared arguments and checks
(:func:`add_study_arguments`, :func:`check_study_arguments`, :func:`study_folder`,
:func:`run_then_report`) and the small command-line helpers the CLI shares with them
(:func:`out_dir`, :func:`comma_list` over :func:`evaluation.core.flags.comma_items`, :func:`read_results_folders`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..core.flags import check_flag, comma_items


def no_configs(**settings) -> list:
    """``configs`` of a study that runs no missions of its own: ``[]``."""
    return []


def holds_no_folder(directory: Path) -> bool:
    """``holds`` of a study that writes no study folder (the benchmarks, the BoTorch check)."""
    return False


def holds_modes(modes: tuple[str, ...]) -> Callable[[Path], bool]:
    """``holds`` of a study that runs in mode folders ``OUT/<mode>/missions``: whether
    ``directory`` has one of ``modes``' missions folders."""
    def holds(directory: Path) -> bool:
        return any((Path(directory) / mode / "missions").is_dir() for mode in modes)

    return holds


@dataclass(frozen=True)
class Study:
    """One study: what it runs, how it reports, and its ``rover-ipp`` command.

    * ``name``: its ``rover-ipp`` command (``horizons``, ``compare-planners``, ...), or, for a
      study without one, its module's name (``botorch_check``); ``help``: its one-line help.
    * ``configs(**settings) -> list[EpisodeConfig]``: the episodes it runs at those settings
      (each study's own keywords, e.g. ``seeds``, ``budget`` in m; defaults: the command's);
      ``[]`` for a study that runs no missions (the benchmarks time fixed ones, the BoTorch
      check fits data sets).
    * ``run(...) -> int``: runs them, into its folder ``out`` where it has one, resuming where
      finished results exist; returns how many runs failed (0 when every run finished; a
      study whose runs either finish or raise returns 0).
    * ``report(out: Path, ...) -> str``: rewrites ``outputs`` in the study folder ``out`` from
      the runs there, without rerunning any, and returns the markdown table (which the
      command prints); ValueError (one line) for a folder it cannot report. None: a study
      without a folder report.
    * ``figure(...) -> matplotlib Figure``: its figure, from what ``report`` read (``report``
      writes it as PNG); None: a study without one.
    * ``outputs``: the files ``report`` writes in ``out``, by name; ``modes``: the folders
      ``OUT/<mode>/`` it runs in, each holding its missions in ``missions/``, or ().
    * ``holds(directory: Path) -> bool``: whether ``directory`` is this study's output folder;
      when not given, computed from ``modes`` (:func:`holds_modes`; :func:`holds_no_folder`
      for a study without modes). :meth:`mode_of` tells one mode's folder.
    * ``add_arguments(parser: ArgumentParser) -> None`` and ``command(args: Namespace) ->
      int``: its command's arguments and the command itself (exit status: 0, 1 if a run
      failed; bad input raises ConfigError, one line, exit 2); both None for a study run
      some other way (``python -m evaluation.studies.botorch_check``).
    """

    name: str
    help: str
    configs: Callable[..., list]
    run: Callable[..., int]
    report: Callable[..., str] | None
    figure: Callable[..., object] | None
    outputs: tuple[str, ...] = ()
    modes: tuple[str, ...] = ()
    holds: Callable[[Path], bool] | None = None
    add_arguments: Callable[..., None] | None = None
    command: Callable[..., int] | None = None

    def __post_init__(self):
        if self.holds is None:
            object.__setattr__(self, "holds", holds_modes(self.modes) if self.modes else holds_no_folder)
        if (self.add_arguments is None) != (self.command is None):
            raise TypeError(f"study {self.name}: add_arguments and command come together (or are both None)")
        if self.outputs and self.report is None:
            raise TypeError(f"study {self.name}: outputs are what its report writes, and it has none")

    def mode_of(self, directory: Path) -> str | None:
        """The mode whose folder ``directory`` is (``OUT/<mode>`` holding ``missions/``), or None."""
        directory = Path(directory)
        return directory.name if directory.name in self.modes and (directory / "missions").is_dir() else None

    def written(self, out: Path) -> str:
        """The paths of ``outputs`` in ``out``, for the command's last line."""
        return ", ".join(str(Path(out) / name) for name in self.outputs)


# --------------------------------------------------------------------------------------------
# What the study commands (and the CLI) share.

def out_dir(text: str) -> Path:
    """``--out`` as a path (argparse type): an empty one is refused."""
    if not text.strip():
        import argparse

        raise argparse.ArgumentTypeError("the output directory must be a path, not empty (use . for this folder)")
    return Path(text)


def comma_list(text: str, allowed, what: str, flag: str | None = None) -> list[str]:
    """``all`` or a comma list (:func:`comma_items`) of names of ``allowed``, given as ``flag``
    (default ``--<what>s``); ConfigError on another name, an empty item or a repeat."""
    from ..core.config import ConfigError

    names = list(allowed) if text == "all" else comma_items(text, flag or f"--{what}s")
    for name in names:
        if name not in allowed:
            raise ConfigError(f"unknown {what} {name!r}; allowed: a comma list of {', '.join(allowed)}")
    return names


def add_study_arguments(parser, out: Path | None, budget_help: str) -> None:
    """A study command's --seeds, --budget, --workers, --out and --no-progress."""
    from ..core.config import EpisodeConfig

    parser.add_argument("--seeds", type=int, default=20, help="missions a setting (default %(default)s)")
    parser.add_argument("--budget", type=float, default=EpisodeConfig().budget, help=f"{budget_help} "
                        "(default %(default)s)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    parser.add_argument("--out", type=out_dir, default=out, help="output directory" + (
        " (default %(default)s)" if out is not None else ""))
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def check_study_arguments(args, counts=("seeds", "workers")) -> None:
    """ConfigError (one line) on a count below 1 or a bad budget."""
    from ..core.config import ConfigError, EpisodeConfig
    from ..core.settings import check_at_most
    from ..core.experiment import MAX_SEEDS
    from ..runs.sweep import MAX_WORKERS

    for name in counts:
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        limit, why = (MAX_WORKERS, "each a process of a few hundred MB") if name == "workers" else \
            (MAX_SEEDS, "each mission's config is held in memory")
        check_at_most(f"--{name.replace('_', '-')}", getattr(args, name), limit, why)
    check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "budget"), "--budget", args.budget)
    EpisodeConfig(budget=args.budget).validate()


def measurement_study(measure, table, shipped_file, keeps: str):
    """``(run, add_arguments, command)`` of a study that measures the rover and may keep the
    measurement as a file the package ships (``calibrate-rover``, ``slope-limits``):
    ``measure``, ``"module:function"`` whose ``function() -> dict`` (JSON-ready) measures,
    ``table(measurement) -> str`` (markdown), ``shipped_file``, ``"module:NAME"`` of the shipped
    file's path (both imported when the study runs, so that loading a study's module imports
    nothing heavy), and what ``--write`` keeps it as (its help). The command prints the table and
    the JSON, writes the JSON to ``--out`` if given and, with ``--write``, to the shipped file;
    a ``--out`` folder it cannot write is refused before anything is measured."""
    def named(spec: str):
        import importlib

        module, _, name = spec.partition(":")
        return getattr(importlib.import_module(module), name)

    def run(out: Path | None = None, write: bool = False, report=print) -> int:
        import json

        from ..runs.results_io import write_json_atomic

        measurement = named(measure)()
        report(table(measurement))
        report(json.dumps(measurement, indent=2))
        for path in ([out] if out is not None else []) + ([Path(named(shipped_file))] if write else []):
            write_json_atomic(path, measurement)
        return 0

    def add_arguments(parser) -> None:
        parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
        parser.add_argument("--write", action="store_true", help=f"keep it as {keeps}")

    def command(args) -> int:
        from ..runs.results_io import ensure_writable_dir

        if args.out is not None:
            ensure_writable_dir(args.out.parent, flag="--out's folder")
        return run(args.out, args.write)

    return run, add_arguments, command


def study_folder(out: Path) -> None:
    """A study writes into folders below ``out``: check ``out`` itself first, so a refusal
    names what the user gave (OutputError)."""
    from ..runs.results_io import ensure_writable_dir

    ensure_writable_dir(out)


def run_then_report(study: Study, out: Path, seeds: int, **settings) -> int:
    """A study command's work once its input is checked: ``study.run(out, seeds=seeds,
    **settings)``, then its report of the missions of those seeds printed, then where it went;
    exit status 1 if a run failed. A folder holding another study's missions is a ConfigError."""
    from ..core.config import ConfigError

    study_folder(out)
    try:
        failed = study.run(out, seeds=seeds, **settings)
        print(study.report(out, seeds), end="")
    except ValueError as err:  # a folder holding another study's missions
        raise ConfigError(str(err)) from None
    print(f"{study.name} -> {study.written(out)}")
    return 1 if failed else 0


def read_results_folders(directory: Path, prog: str = "rover-ipp plot"):
    """The results of ``directory`` and of each folder in it, as ``rover-ipp plot`` reads
    them: ``(found, variants, older)``, ``found`` the (path, result) pairs of ``directory``
    itself, ``variants`` ``folder -> [result, ...]`` for each folder holding some, ``older``
    the (path, why) of results of an older rover-ipp, left out. On stderr, one line a file
    that is not a result (``PROG: skipped PATH: why``) and one note for the older ones."""
    from ..reports.plots import older_version
    from ..runs.results_io import scan_results

    def kept(valid: list, older: list) -> list:
        out = []
        for path, data in valid:
            why = older_version(data)
            (older.append((path, why)) if why else out.append((path, data)))
        return out

    scans = {folder: scan_results(folder) for folder in
             [directory, *(d for d in directory.iterdir() if d.is_dir())]}
    for _, invalid in scans.values():
        for path, why in invalid:
            print(f"{prog}: skipped {path}: {why}", file=sys.stderr)
    older: list = []
    found = kept(scans.pop(directory)[0], older)
    variants = {d: [data for _, data in runs] for d, (valid, _) in scans.items() if (runs := kept(valid, older))}
    if older:
        path, why = older[0]
        print(f"{prog}: note: skipped {len(older)} result{'s' if len(older) > 1 else ''} of an older "
              f"rover-ipp ({path.name}: {why}{', ...' if len(older) > 1 else ''}); rerun "
              f"{'them' if len(older) > 1 else 'it'} with this version to include {'them' if len(older) > 1 else 'it'}",
              file=sys.stderr)
    return found, variants, older


# ---- the episode settings as flags (run, sweep, demo, compare-planners) --------------------------

def start_position(text: str):
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"start must be X,Y in metres, got {text!r}") from None
    return (x, y)


def setting_type(parameter):
    return {int: int, float: float, str: str}[parameter.type]


def add_episode_settings(p: argparse.ArgumentParser, sweep: bool = False, defaults: dict | None = None,
                         planners: bool = True) -> None:
    """The episode settings as flags, from :meth:`EpisodeConfig.settings` (one declaration),
    for ``run``, ``sweep``, ``compare-planners`` and ``demo``.

    Every flag defaults to None ("not given"), so that an experiment file's values hold unless
    a flag is given beside it; the help states the real default. ``sweep``: the components and
    seeds as comma lists and a count (``--objectives``, ``--seeds``), else one of each
    (``--objective``, ``--seed``). ``defaults``: the command's own experiment defaults (e.g.
    ``{"worlds": ["mujoco"]}``); ``planners``: whether the planner can be chosen."""
    # the settings' declarations load numpy and the planners: only when a command's flags are
    # declared, not when the CLI starts or a study's module loads
    from planners import PLANNERS

    from ..core.components import WORLDS, method_names
    from ..core.config import EpisodeConfig
    from ..core.settings import COMPONENT_PARAMS
    from ..core.experiment import PARAM_FLAGS, SHIPPED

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
    p.add_argument("--start", type=start_position, default=None, help="start X,Y in m (default: domain centre)")
    for parameter, flag in EpisodeConfig.settings():
        if flag is None:
            continue
        allowed = "" if parameter.type is str and not parameter.spec.choices else f"; {parameter.allowed()}"
        text = f"{parameter.spec.help}{allowed} (default {parameter.default})"
        if parameter.type is bool:
            p.add_argument(flag, dest=parameter.name, action="store_const", const=True, default=None,
                           help=parameter.spec.help)
        else:
            p.add_argument(flag, dest=parameter.name, type=setting_type(parameter), default=None,
                           help=text.replace("%", "%%"))
    for key, flag in PARAM_FLAGS.items():
        kind = COMPONENT_PARAMS[key][0]
        p.add_argument(flag, dest=key, default=None, metavar="NAME=VALUE,...",
                       help=f"parameters of the {kind}{'s' if sweep else ''} (rover-ipp components lists them)"
                            + (f"; {kind.upper()}.NAME=VALUE gives one to that {kind} alone" if sweep else ""))
