"""``rover-ipp plot``: a folder of results drawn and tabulated (the comparison figure, the
final and along-the-path tables, the worlds table, a single-run figure), or a study's folder
handed to its study's report. Every check comes first, then every figure and table is rendered,
and only then written, each atomically; bad input is one line (ConfigError)."""

from __future__ import annotations

from pathlib import Path

from ..core.config import ConfigError
from ..core.provenance import warn_if_provenance_differs
from ..runs.results_io import OutputError, ensure_writable_dir, figure_png, write_bytes_atomic, write_text_atomic
from ..studies import all_studies
from ..studies.base import read_results_folders
from .plots import X_AXES, along_table, axis_problem, comparison_plot, field_problem, final_table, run_plot
from .worlds_table import world_table


def plot_command(args) -> int:
    try:
        return plot_folder(args)
    except OutputError as err:  # a full disk, a read-only folder: one line, nothing half-written
        raise ConfigError(f"rover-ipp plot: error: {err}") from None


def study_holding(directory: Path):
    """``(study, mode)``: the study whose folder ``directory`` is (mode None), or one of whose
    modes' folder it is; ``(None, None)`` if none's. Modes first: a mode's folder holds
    missions, which would make it a folder of sweeps."""
    studies = all_studies()
    for study in studies:
        mode = study.mode_of(directory)
        if mode is not None:
            return study, mode
    return next(((study, None) for study in studies if study.holds(directory)), (None, None))


def plot_study(directory: Path, study, mode: str | None) -> int:
    """A study's report rewritten from its folder (its runs are not rerun)."""
    if mode is not None:
        raise ConfigError(f"rover-ipp plot: error: {directory} is one mode of a {study.name} study: plot the study's "
                         f"folder {directory.parent} (its {study.name} report), or {directory / 'missions'} (these "
                         "missions alone)")
    try:
        text = study.report(directory)
    except ValueError as err:  # a study folder mixing runs made with other settings, or none
        raise ConfigError(f"rover-ipp plot: error: {err}") from None
    print(text, end="")
    print(f"{study.name} -> {study.written(directory)}")
    return 0


def plot_folder(args) -> int:
    """``plot``: every check first (the folder, the --run, the field of the single-run figure),
    then every figure and table rendered, and only then written, each atomically. A study's
    folder (its Study ``holds`` it: a sensitivity study's is a folder of sweeps) is its report's."""
    directory = args.directory
    if not directory.is_dir():
        raise ConfigError(f"rover-ipp plot: error: {directory} is not a directory of results")
    if args.x not in X_AXES:
        raise ConfigError(f"rover-ipp plot: error: unknown --x {args.x!r}; allowed: {', '.join(X_AXES)}")
    study, mode = study_holding(directory)
    if study is not None:
        for flag, given in (("--x", args.x != "distance"), ("--run", args.run is not None),
                            ("--no-run-figure", args.no_run_figure)):
            if given:
                raise ConfigError(f"rover-ipp plot: error: {flag} is for a folder of results; {directory} is a "
                                 f"{study.name} study's, whose report draws its own figures")
        return plot_study(directory, study, mode)
    found, _, older = read_results_folders(directory)  # its own; its folders' are the sensitivity study's if it has none
    if not found:
        raise ConfigError(f"rover-ipp plot: error: no results JSON files in {directory}"
                         + (f" but {len(older)} of an older rover-ipp" if older else ""))
    results = [data for _, data in found]
    names = [path.stem for path, _ in found]
    problem = axis_problem(results, args.x, names)
    if problem is not None:
        raise ConfigError(f"rover-ipp plot: error: --x {args.x}: {problem}")
    chosen = None
    if args.run is not None:  # a file stem, or a prefix of one (a run name without the hash)
        matching = [n for n in names if n == args.run] or [n for n in names if n.startswith(args.run)]
        if not matching:
            raise ConfigError(f"rover-ipp plot: error: no run named {args.run!r} in {directory}")
        if len(matching) > 1:
            raise ConfigError(f"rover-ipp plot: error: --run {args.run!r} matches {len(matching)} runs in {directory}: "
                             f"{', '.join(matching)}; give one of these")
        chosen = matching[0]
    if not args.no_run_figure:
        chosen = chosen or next((n for n, r in zip(names, results) if r["config"].get("objective") == "aefe"), names[0])
        single = results[names.index(chosen)]
        why = field_problem(single)
        if why is not None:
            field = Path(single["config"]["field"])
            where = "" if field.is_absolute() else f" (read from {Path.cwd()})"
            raise ConfigError(f"rover-ipp plot: error: the field {field}{where} of run {chosen}: {why}; its single-run "
                             "figure cannot draw the field it ran on, so nothing was written (--no-run-figure writes "
                             "the comparison figure and tables, from the recorded metrics)")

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
