"""Evaluation: episodes, sweeps, metrics, plots, studies, benchmarks and the ``rover-ipp`` CLI.

When this process is the command line (``rover-ipp`` or ``python -m evaluation.cli``), Ctrl-C
is taken here, in the first instruction of the package, before Python has even compiled the
CLI's module: one line and exit status 130, never a traceback (the CLI's ``main`` takes over
once it runs). Importing the package for anything else changes nothing.
"""

import _thread
import os
import signal
import sys
import threading
import time

REDELIVER_S = 1.0  # s: an interrupt not taken by then is delivered to the main thread again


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


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``, a scheduler's stop), taken as a Ctrl-C is: the command stops its
    workers, keeps what is finished and ends with the same line, exit status 143 (128 + 15)."""


_pending: list[int] = []  # the signal of an interrupt raised but not yet taken


def interrupt(signum, frame) -> None:
    """The CLI's SIGINT and SIGTERM handler: KeyboardInterrupt (:class:`Terminated` for SIGTERM)
    in the main thread, delivered again every :data:`REDELIVER_S` until it is taken
    (:func:`interrupt_taken`). Python swallows an exception raised inside a weakref callback or a
    ``__del__``, and a library's bare ``except:`` does too: a Ctrl-C that arrived while a module
    loaded (a module lock's callback) was lost in about 1 of 4 tries, and the run went on to
    finish, exit status 0."""
    if not _pending:
        _pending.append(signum)
        threading.Thread(target=_deliver_again, args=(signum,), daemon=True).start()
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def quiet_interrupts(unraisable) -> None:
    """``sys.unraisablehook`` while the CLI runs: an interrupt Python swallowed in a weakref
    callback or ``__del__`` is not printed (it is delivered again, :func:`interrupt`); anything
    else is, as by default."""
    if not isinstance(unraisable.exc_value, KeyboardInterrupt):
        sys.__unraisablehook__(unraisable)


def interrupt_taken() -> None:
    """The interrupt under way is being handled (its clean-up has begun, or the CLI's last line
    is written): it is not delivered again."""
    _pending.clear()


def _deliver_again(signum: int) -> None:
    while True:
        time.sleep(REDELIVER_S)
        if not _pending:
            return
        _thread.interrupt_main(signum)

