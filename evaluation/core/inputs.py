"""What a run is given, as it is recorded: its input files by content (:func:`file_sha256`, and
whether a recorded one still holds it, :func:`recorded_file_problem`), a team's starts written
as text (:func:`parse_starts`), and the release that ran it (:func:`package_version`)."""

from __future__ import annotations

import hashlib
from importlib import metadata

import numpy as np

from .errors import ConfigError


def parse_starts(text) -> np.ndarray:
    """``(K, 2)`` start positions, m, from ``'X,Y;X,Y;...'`` (or from pairs of numbers, as
    recorded); ConfigError if malformed."""
    try:
        if isinstance(text, str):
            starts = np.array([[float(v) for v in pair.split(",")] for pair in text.split(";")], dtype=float)
        elif isinstance(text, (list, tuple)) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for pair in text for v in pair):
            starts = np.array(text, dtype=float)
        else:
            starts = None
    except (ValueError, TypeError):
        starts = None
    if starts is None or starts.ndim != 2 or starts.shape[1] != 2 or not np.all(np.isfinite(starts)):
        raise ConfigError(f"--starts must be 'X,Y;X,Y;...' in metres, one pair a rover, got {text!r}")
    return starts


def recorded_file_problem(result: dict, name: str) -> str | None:
    """Why the input file a result's setting ``name`` (``field``, ``terrain``) names cannot be
    trusted now, in a few words (``"no such file"``, ``"its content changed since the run"``,
    ``"the run recorded no sha256 of it"``), or None if its content still has the sha256 the
    run's identity recorded. A figure drawn from the file as it is now needs this check."""
    recorded = ((result.get("identity") or {}).get("config") or {}).get(name)
    if not isinstance(recorded, dict) or not isinstance(recorded.get("sha256"), str):
        return "the run recorded no sha256 of it"
    try:
        now = file_sha256(result["config"][name], name)
    except Exception as err:  # ConfigError: one line naming the file and why
        return str(err).split(": ", 1)[-1]
    return None if now == recorded["sha256"] else "its content changed since the run (its sha256 differs)"


def file_sha256(path, what: str = "file", error=None) -> str:
    """sha256 of a file's contents, hex; ``error`` (default ConfigError) with one line naming
    ``what`` and ``path`` if it cannot be read."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError as err:
        why = "no such file" if isinstance(err, FileNotFoundError) else f"cannot read it ({err.strerror or err})"
        raise (error or ConfigError)(f"{what} {path}: {why}") from None
    return digest.hexdigest()


def package_version() -> str:
    """The installed rover-ipp's version ("unknown" when run from a tree that is not installed)."""
    try:
        return metadata.version("rover-ipp")
    except metadata.PackageNotFoundError:
        return "unknown"
