"""Results files: one JSON per run, written atomically (temp file, fsync, rename)."""

from __future__ import annotations

import json
import math
import os
import socket
from contextlib import contextmanager
from pathlib import Path

TEMP_MARKER = ".tmp-"
LOCK_NAME = ".rover-ipp.lock"


class LockedError(OSError):
    """An output folder another live rover-ipp process is writing into; one line."""


class OutputError(OSError):
    """An output location that cannot be written; the message says which and why."""


def ensure_writable_dir(path: Path, flag: str = "--out") -> Path:
    """Create ``path`` if needed and check that a file can be written in it. OutputError with
    one line if it cannot: ``"--out X is a file, not a folder"`` (``flag`` names the option
    the user gave), or ``"--out X/Y: X is a file, not a folder"`` when a folder above it is."""
    path = Path(path)
    for above in (path, *path.parents):
        if above.exists() or above.is_symlink():
            if not above.is_dir():
                where = "" if above == path else f": {above} is a file, not a folder"
                raise OutputError(f"{flag} {path}{where or ' is a file, not a folder'}")
            break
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
    """Write ``text`` to ``path`` atomically (:func:`write_bytes_atomic`, UTF-8)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file, fsync, rename); OutputError if it
    cannot be written, and then no file of that name is left half-written."""
    path = Path(path)
    temp = path.with_name(f"{path.name}{TEMP_MARKER}{os.getpid()}")
    try:
        with open(temp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, path)
    except OSError as err:
        temp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def figure_png(fig, dpi: int) -> bytes:
    """A matplotlib figure as PNG bytes (rendered in memory, so nothing is written yet); the
    figure is closed."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buffer.getvalue()


def save_figure_atomic(fig, path: Path, dpi: int) -> Path:
    """Render ``fig`` as PNG at ``dpi`` and write it to ``path`` atomically (OutputError if it
    cannot be written); the figure is closed. Returns ``path``."""
    write_bytes_atomic(path, figure_png(fig, dpi))
    return Path(path)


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


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(value, length: int | None = None) -> bool:
    return (isinstance(value, list) and all(_is_number(v) for v in value)
            and (length is None or len(value) == length))


SAMPLE_KEYS = ("x", "y", "value", "path_length")
PLAN_KEYS = ("via_points", "first_segment", "feasible", "planned_length", "driven_path", "step_distance",
             "step_status", "tracking_error")
FINAL_GP_KEYS = ("lengthscales", "noise_variance", "y_mean", "y_std", "domain", "refits")


def result_problem(data) -> str | None:
    """What makes ``data`` not a results file that resume, ``plot`` and ``compare-planners`` can
    use, in a few words, or None if it is one. The one schema check of results."""
    from ..core.config import ConfigError, EpisodeConfig

    if not isinstance(data, dict):
        return "not a JSON object"
    kinds = {"config": dict, "status": str, "samples": list, "metrics": dict, "executed_path": list,
             "plans": list, "plan_times_s": list, "final_gp": dict}
    for key, kind in kinds.items():
        if not isinstance(data.get(key), kind):
            return f"{key!r} is missing or not a {'JSON object' if kind is dict else kind.__name__}"
    if not _is_number(data.get("path_length")):
        return "'path_length' is missing or not a finite number"
    try:
        EpisodeConfig.from_dict(data["config"]).validate()
    except (ConfigError, TypeError, ValueError) as err:
        return f"its config is not valid ({str(err).splitlines()[0] if str(err) else type(err).__name__})"
    metrics = data["metrics"]
    series = [metrics.get(k) for k in ("path_length", "rmse", "simple_regret", "num_observations")]
    if not all(_numbers(v) for v in series) or not series[0] or len({len(v) for v in series}) != 1:
        return "'metrics' needs path_length, rmse, simple_regret and num_observations: equal, non-empty lists of numbers"
    if not data["samples"] or not all(isinstance(s, dict) and all(_is_number(s.get(k)) for k in SAMPLE_KEYS)
                                      and isinstance(s.get("initial"), bool) for s in data["samples"]):
        return "'samples' must be a non-empty list of {x, y, value, path_length, initial}"
    if not all(isinstance(p, dict) and all(k in p for k in PLAN_KEYS) for p in data["plans"]):
        return f"each plan needs {', '.join(PLAN_KEYS)}"
    if len(data["plan_times_s"]) != len(data["plans"]) or not _numbers(data["plan_times_s"]):
        return "'plan_times_s' must hold one number per plan"
    gp = data["final_gp"]
    if not all(k in gp for k in FINAL_GP_KEYS) or not _numbers(gp["lengthscales"], 2) \
            or not _is_number(gp["noise_variance"]) or not _is_number(gp["y_std"]):
        return f"'final_gp' needs {', '.join(FINAL_GP_KEYS)}"
    return None


def read_result(path: Path) -> dict | None:
    """A results dict, or None if the file is missing, partial or fails :func:`result_problem`."""
    data = read_json_object(path)
    if data is None or result_problem(data) is not None:
        return None
    return data


def scan_results(directory: Path) -> tuple[list[tuple[Path, dict]], list[tuple[Path, str]]]:
    """One pass over the ``*.json`` files of ``directory`` (temp files aside), sorted by name:
    ``(valid results as (path, data), the others as (path, why))``."""
    valid, invalid = [], []
    for path in sorted(Path(directory).glob("*.json")):
        if TEMP_MARKER in path.name:
            continue
        data = read_json_object(path)
        why = "not a readable JSON object" if data is None else result_problem(data)
        if why is None:
            valid.append((path, data))
        else:
            invalid.append((path, why))
    return valid, invalid


@contextmanager
def directory_lock(directory: Path):
    """Hold ``DIRECTORY/.rover-ipp.lock`` (this process's PID and host) while the block runs.

    A lock whose holder is gone (a killed sweep: its PID no longer runs on this host) is stale
    and taken over. Raises :class:`LockedError` if a live process holds it.
    """
    path = Path(directory) / LOCK_NAME
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = read_json_object(path) or {}
            if _alive(holder):
                raise LockedError(f"another rover-ipp (PID {holder['pid']} on {holder['host']}) is writing "
                                  f"into {directory}; wait for it, or delete {path} if it is gone") from None
            path.unlink(missing_ok=True)  # stale
            continue
        except OSError as err:
            raise OutputError(f"cannot lock {directory}: {err.strerror or err}") from None
        with os.fdopen(fd, "w") as handle:
            json.dump(me, handle)
        break
    else:
        raise LockedError(f"cannot take the lock {path}; another process keeps replacing it")
    try:
        yield path
    finally:
        if read_json_object(path) == me:
            path.unlink(missing_ok=True)


def _alive(holder: dict) -> bool:
    """Whether the lock's holder is a running process (on another host: assumed so)."""
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def refuse_other_settings(configs: list, directory: Path, cell) -> None:
    """ValueError if ``directory`` holds a run of one of ``configs``' cells (``cell(config
    dict)``, a tuple) and seeds made with other settings or another version: a study writing
    beside it could not tell the two apart."""
    if not Path(directory).is_dir():
        return
    wanted = {}
    for config in configs:
        resolved = config.resolved()
        wanted[(*cell(resolved.to_dict()), resolved.seed)] = resolved.run_hash()
    for path, r in scan_results(directory)[0]:
        key = (*cell(r["config"]), r["config"]["seed"])
        if key in wanted and r["run_hash"] != wanted[key]:
            raise ValueError(f"{directory} holds {Path(path).name}, a run of {' / '.join(map(str, key[:-1]))} / seed "
                             f"{key[-1]} made with other settings; move it away or use another --out")


def study_cells(directory: Path, cell, seeds: int | None = None) -> dict:
    """``cell -> runs`` of a study's folder (seeds below ``seeds`` only, when given). Runs of one
    cell must share every setting but the seed, and the version: a folder that mixes two (an
    older study's results, say) is refused with a ValueError, never pooled."""
    groups, settings = {}, {}
    for path, r in scan_results(directory)[0]:
        c = r["config"]
        if seeds is not None and c["seed"] >= seeds:
            continue
        key = cell(c)
        rest = json.dumps({**{k: v for k, v in c.items() if k != "seed"},
                           "version": (r.get("identity") or {}).get("version")}, sort_keys=True)
        if settings.setdefault(key, (rest, path))[0] != rest:
            raise ValueError(f"{directory} mixes runs of {' / '.join(map(str, key))} made with other settings "
                             f"({settings[key][1].name} and {Path(path).name}); use one folder a study")
        groups.setdefault(key, []).append(r)
    return groups
