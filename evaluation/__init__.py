"""Evaluation: episodes, sweeps, metrics, plots, studies, benchmarks and the ``rover-ipp`` CLI.

When this process is the command line (``rover-ipp`` or ``python -m evaluation.cli``), Ctrl-C
is taken here, in the first instruction of the package, before Python has even compiled the
CLI's module: one line and exit status 130, never a traceback (the CLI's ``main`` takes over
once it runs). Importing the package for anything else changes nothing.
"""

import os
import signal
import sys



def _is_the_command_line(argv: list[str]) -> bool:
    """Whether the interpreter's own command line ``argv`` (``sys.orig_argv``) runs the CLI:
    ``... -m evaluation.cli ...`` or the ``rover-ipp`` script (not a spawned worker, whose line
    is ``python -c ... --multiprocessing-fork``, nor a test)."""
    for k, arg in enumerate(argv[1:], start=1):
        if arg == "-m":
            return argv[k + 1:k + 2] == ["evaluation.cli"]
        if not arg.startswith("-"):
            return os.path.basename(arg) == "rover-ipp"
        if arg == "-c":
            return False
    return False


STARTED_AS_PROGRAM = _is_the_command_line(getattr(sys, "orig_argv", sys.argv))


def interrupted_message(command: str | None) -> str:
    """The one line a Ctrl-C of ``command`` ends with."""
    if command in ("run", "demo"):
        return f"rover-ipp: interrupted; the {command} wrote no results"
    return "rover-ipp: interrupted; finished results are kept, rerun to resume"


def _interrupted_while_starting(signum, frame) -> None:
    """Ctrl-C before the CLI's ``main`` runs: nothing is written yet."""
    command = next((a for a in sys.argv[1:] if not a.startswith("-")), None)
    sys.stderr.write(interrupted_message(command) + "\n")
    os._exit(130)


if STARTED_AS_PROGRAM:
    signal.signal(signal.SIGINT, _interrupted_while_starting)
