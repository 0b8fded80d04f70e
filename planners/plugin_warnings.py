"""Warnings about plug-ins that failed to load, held while a command starts.

The CLI holds them (:func:`hold`) until it knows whether the command failed because it asked
for that very plug-in: then its one error line says so alone. This module imports nothing, so
the CLI can hold warnings without loading the registries.
"""

from __future__ import annotations

import sys

_held: list[tuple[str | None, str]] | None = None  # while held: (the load failure, its warning line)


def warn(line: str, failure: str | None = None) -> None:
    """Print the warning ``line`` on stderr, or hold it with the load ``failure`` it is about."""
    if _held is None:
        print(line, file=sys.stderr)
    else:
        _held.append((failure, line))


def hold() -> None:
    """Hold the warnings until :func:`release`."""
    global _held
    if _held is None:
        _held = []


def release(error: str | None = None) -> None:
    """Print the held warnings on stderr, less that of the plug-in whose load failure is the
    message ``error``; warnings from then on are printed at once."""
    global _held
    for failure, line in _held or ():
        if failure is None or failure != error:
            print(line, file=sys.stderr)
    _held = None


def discard() -> None:
    """Forget the held warnings (an interrupted command: they are not kept for the next)."""
    global _held
    _held = None
