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
(:func:`out_dir`, :func:`comma_items`, :func:`comma_list`, :func:`check_flag`, :func:`read_results_folders`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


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


def comma_items(text: str, flag: str, what: str = "names") -> list[str]:
    """The items of the comma list ``text`` given as ``flag``: ``what`` (names) separated by
    single commas (spaces around one are dropped), each once. The one parser of the command
    line's lists: an empty list (``--fields=``), an empty item (``aefe,``, ``kinematic,,mujoco``)
    or an item given twice is a one-line ConfigError naming ``flag`` and the item."""
    from ..core.config import ConfigError

    items = [v.strip() for v in text.split(",")]
    if not text.strip():
        raise ConfigError(f"{flag} is empty (give {what} separated by single commas)")
    if "" in items:
        raise ConfigError(f"{flag}: empty item in {text!r} (give {what} separated by single commas)")
    seen = set()
    for item in items:
        if item in seen:
            raise ConfigError(f"{flag}: {item} is given twice")
        seen.add(item)
    return items


def comma_list(text: str, allowed, what: str, flag: str | None = None) -> list[str]:
    """``all`` or a comma list (:func:`comma_items`) of names of ``allowed``, given as ``flag``
    (default ``--<what>s``); ConfigError on another name, an empty item or a repeat."""
    from ..core.config import ConfigError

    names = list(allowed) if text == "all" else comma_items(text, flag or f"--{what}s")
    for name in names:
        if name not in allowed:
            raise ConfigError(f"unknown {what} {name!r}; allowed: a comma list of {', '.join(allowed)}")
    return names


def check_flag(parameter, flag: str, value) -> None:
    """``value`` given as ``flag`` checked against the setting ``parameter``: the one-line
    error names the flag the user typed (``--sensor-noise``), not the setting."""
    import dataclasses

    from planners import ComponentError

    from ..core.config import ConfigError

    try:
        dataclasses.replace(parameter, name=flag).check(value)
    except ComponentError as err:
        raise ConfigError(str(err)) from None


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
    from ..core.config import ConfigError, EpisodeConfig, check_at_most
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
