"""Where a result was made: the software and machine recorded in every results file.

An episode is fixed bit for bit by its config and seed on one machine, but another numpy, BLAS
kernel or CPU can change its numbers in the last digits, and a planner's path with them. So
every result written holds a ``provenance`` block (:func:`provenance`): the versions of Python
and of the numerical packages, numpy's BLAS (library, version, kernel) and the CPU model. It is
kept out of the run identity, so results stay comparable (and a sweep resumes) across machines;
instead, whatever pools results (``rover-ipp plot``, the studies' reports) says in one line when
they were made differently (:func:`provenance_warning`).
"""

from __future__ import annotations

import copy
import functools
import importlib
import platform
import sys
from collections import Counter
from importlib import metadata
from pathlib import Path

PACKAGES = ("numpy", "scipy", "mujoco", "dm-control", "casadi", "jax")  # distributions, by metadata
BLAS_KEYS = ("internal_api", "version", "architecture")  # of threadpoolctl's record of numpy's BLAS
FIELDS = ("python", *PACKAGES, *(f"blas.{key}" for key in BLAS_KEYS), "cpu")  # compared when pooling
UNKNOWN = "unknown"


def provenance() -> dict:
    """This process's provenance: ``python``, each of :data:`PACKAGES`' version, ``blas``
    (``internal_api``, ``version``, ``architecture``) and ``cpu``; ``"unknown"`` for what cannot
    be told. Measured once per process; each call returns a fresh copy, so a caller that edits
    its result's block leaves the others' alone."""
    return copy.deepcopy(_measured())


@functools.cache
def _measured() -> dict:
    return {"python": platform.python_version(), **{name: distribution_version(name) for name in PACKAGES},
            "blas": numpy_blas(), "cpu": cpu_model()}


def distribution_version(name: str) -> str:
    """The installed version of distribution ``name``, read from its metadata (nothing is
    imported), or ``"unknown"``."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return UNKNOWN


def numpy_blas() -> dict:
    """numpy's BLAS as threadpoolctl sees it: the library (``internal_api``, e.g. openblas), its
    ``version`` and the ``architecture`` its kernels were chosen for (e.g. Haswell; None for a
    library that does not say). Of the BLAS libraries loaded, the one shipped in numpy's folder
    (``numpy.libs``), else the first."""
    importlib.import_module("numpy")  # loads numpy's BLAS, so threadpoolctl finds it
    try:
        import threadpoolctl

        loaded = [info for info in threadpoolctl.threadpool_info() if info.get("user_api") == "blas"]
    except Exception:  # threadpoolctl missing or unable to inspect the process
        loaded = []
    if not loaded:
        return {key: UNKNOWN for key in BLAS_KEYS}
    info = next((i for i in loaded if any(part.startswith("numpy") for part in Path(i.get("filepath", "")).parts)),
                loaded[0])
    return {key: info.get(key) for key in BLAS_KEYS}


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The first processor's ``model name (family F, model M)`` from ``cpuinfo``; where that
    file or its model name is missing, :func:`platform.processor` (or the machine type)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        text = ""
    first = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            if first:  # a blank line ends the first processor's block
                break
            continue
        first.setdefault(key.strip(), value.strip())
    if first.get("model name"):
        return f"{first['model name']} (family {first.get('cpu family', '?')}, model {first.get('model', '?')})"
    return platform.processor() or platform.machine() or UNKNOWN


def _compared(block) -> dict | None:
    """``block`` (a result's provenance) as ``field -> value`` over :data:`FIELDS`, or None if
    the result has none."""
    if not isinstance(block, dict):
        return None
    out = {}
    for name in FIELDS:
        value = block
        for key in name.split("."):
            value = value.get(key, UNKNOWN) if isinstance(value, dict) else UNKNOWN
        out[name] = str(value)
    return out


def _counted(values) -> str:
    """``2.4.6 (3 runs) / 2.3.0 (1 run)``: each value with how many runs had it, most first."""
    return " / ".join(f"{value} ({n} run{'s' if n != 1 else ''})" for value, n in Counter(values).most_common())


def provenance_warning(results) -> str | None:
    """One line saying in which provenance fields ``results`` (result dicts) differ, with each
    value and how many runs had it, or None if they agree. Results without a provenance block
    (written before it was recorded) count as ``unknown``: a pool mixing them with recorded ones
    is named so, and the fields are compared over the recorded ones."""
    results = list(results)
    blocks = [_compared(r.get("provenance")) if isinstance(r, dict) else None for r in results]
    recorded = [b for b in blocks if b is not None]
    parts = []
    if recorded and len(recorded) < len(blocks):
        parts.append("provenance " + _counted(["recorded" if b is not None else UNKNOWN for b in blocks]))
    for name in FIELDS:
        values = [b[name] for b in recorded]
        if len(set(values)) > 1:
            parts.append(f"{name} {_counted(values)}")
    if not parts:
        return None
    return f"pooling {len(results)} runs made with differing software or machines: " + "; ".join(parts)


def warn_if_provenance_differs(results, command: str) -> str | None:
    """Print :func:`provenance_warning` of ``results`` on stderr as ``COMMAND: warning: ...``
    (if there is one) and return it."""
    line = provenance_warning(results)
    if line is not None:
        print(f"{command}: warning: {line}", file=sys.stderr)
    return line
