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


from . import STARTED_AS_PROGRAM, Terminated, interrupt, interrupt_taken, interrupted_message, quiet_interrupts


def _command_of(argv: list[str]) -> str | None:
    """The command word of a command line (its first argument that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


# One BLAS thread: faster for the small matrices of planning, and bit-identical results
# whether a run happens here or in a sweep worker. Set before numpy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
from pathlib import Path  # noqa: E402


def _out_dir(text: str) -> Path:
    """``--out`` as a path (:func:`evaluation.studies.base.out_dir`, shared with the studies)."""
    from .studies.base import out_dir  # loaded once a command's flags are read, not for --help

    return out_dir(text)


def _add_settings(p: argparse.ArgumentParser, **options) -> None:
    """:func:`evaluation.studies.base.add_episode_settings` (shared with compare-planners)."""
    from .studies.base import add_episode_settings  # the settings' declarations: not for --help

    add_episode_settings(p, **options)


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

        own = {name: (text, _DECLARE[name], _run_command(name)) for name, text in COMMAND_HELP.items()}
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


# Each command of the CLI's own, as "module:attr": loaded when it runs (gymnasium's entry points),
# so that parsing a command line loads nothing it does not run.
_RUN = {"run": "evaluation.runs.commands:run_command", "sweep": "evaluation.runs.commands:sweep_command",
        "plot": "evaluation.reports.plot_command:plot_command",
        "calibrate": "evaluation.runs.commands:calibrate_command",
        "components": "evaluation.runs.commands:components_command", "demo": "evaluation.runs.commands:demo_command"}


def _loaded(entry: str):
    """The object ``"module:attr"`` names, its module imported now."""
    module, _, attr = entry.partition(":")
    return getattr(importlib.import_module(module), attr)


def _run_command(name: str):
    """The command ``name``'s ``command(args) -> exit status``, loaded when called."""
    return lambda args: _loaded(_RUN[name])(args)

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
    previous = signal.signal(signal.SIGINT, interrupt) if in_main_thread else None
    previous_term = signal.signal(signal.SIGTERM, interrupt) if in_main_thread else None
    previous_hook, sys.unraisablehook = sys.unraisablehook, quiet_interrupts
    from planners import plugin_warnings

    try:
        plugin_warnings.hold()  # a broken plug-in's warning, unless the command fails for asking for it
        args = build_parser([command]).parse_args(argv)
        status = _commands()[args.command][2](args)
        plugin_warnings.release()
        return status
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated)
        interrupt_taken()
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
        interrupt_taken()
        sys.unraisablehook = previous_hook
        plugin_warnings.discard()  # warnings held past an interruption are not kept for later
        if in_main_thread:
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, previous_term)


if __name__ == "__main__":
    sys.exit(main())
