"""Results files: one JSON per run, written atomically (temp file, fsync, rename)."""

from __future__ import annotations

import json
import os
from pathlib import Path

TEMP_MARKER = ".tmp-"


class OutputError(OSError):
    """An output location that cannot be written; the message says which and why."""


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and check that a file can be written in it."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f"{TEMP_MARKER}probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise OutputError(f"output directory {path} cannot be written: {err.strerror or err}") from None
    return path


def write_json_atomic(path: Path, data) -> None:
    """Write ``data`` as JSON to ``path`` so that readers see the old file or the whole new one."""
    write_text_atomic(path, json.dumps(data, indent=1, allow_nan=False))


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file, fsync, rename); OutputError if it
    cannot be written."""
    path = Path(path)
    temp = path.with_name(f"{path.name}{TEMP_MARKER}{os.getpid()}")
    try:
        with open(temp, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, path)
    except OSError as err:
        temp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def write_png_atomic(path: Path, image) -> None:
    """Write ``image (H, W, 3)`` uint8 as PNG to ``path`` atomically; OutputError if it cannot."""
    import matplotlib.image

    path = Path(path)
    temp = path.with_name(f"{path.name}{TEMP_MARKER}{os.getpid()}")
    try:
        matplotlib.image.imsave(temp, image, format="png")
        os.replace(temp, path)
    except OSError as err:
        temp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None


def read_json_object(path: Path) -> dict | None:
    """A JSON object from ``path``, or None if missing, partial or not an object."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def read_result(path: Path) -> dict | None:
    """A results dict, or None if the file is missing, partial or not a result."""
    data = read_json_object(path)
    if data is None or not {"config", "status", "metrics"} <= data.keys():
        return None
    return data


def result_files(directory: Path) -> list[Path]:
    """Finished results in ``directory``, sorted by name (temp files excluded)."""
    return sorted(p for p in Path(directory).glob("*.json") if TEMP_MARKER not in p.name
                  and read_result(p) is not None)
