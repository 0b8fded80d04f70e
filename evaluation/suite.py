"""The benchmark's field suite: a fixed, versioned set of fields, shipped as files.

Suite ``v1`` (``assets/fields/suite_v1/``) holds 40 fields on the 20 m x 20 m domain in four
families, each half ``train`` and half ``test``:

* ``gp-prior`` (12): draws from a zero-mean GP prior with an SE kernel, lengthscales 1.5 to
  5 m evenly spaced, on a 101 x 101 grid (``.npy``; exact draws: the kernel on a grid is the
  Kronecker product of two 1-D kernels, so a draw is ``A Z A^T`` with ``A A^T`` the 1-D one);
* ``bumps`` (12): 2 to 6 isotropic Gaussian bumps (``.json``), widths 1 to 4 m, the tallest
  of height 1 and every other at most 0.8, redrawn until the maximum is clear (the field's
  top within 1 m of the tallest bump, and the standardised field at every other bump's centre,
  its neighbours' overlap included, at most 90% of its maximum);
* ``ridges`` (10): one to three anisotropic ridges and valleys (a Gaussian across, 0.8 to 2 m
  wide, and along, 6 to 15 m long, at a random bearing; the first a ridge of height 1, the
  others of height +-0.4 to 0.9), on a 101 x 101 grid (``.npy``);
* ``crater-floors`` (6): the ``crater-ice`` field of six crater layouts (ice in the crater
  floors behind 29-35 degree walls, :func:`rover_env.terrain.crater_ice_bumps`), the ice's
  heights rotated among the four craters so that field ``k`` has its maximum in crater ``k mod
  4``, each with its own terrain file (``.npy``, 128 x 128 heights), so its high values sit where
  reaching them costs detours: every run on it plans under the slope limit on that ground.

The split alternates within each family in generation order (even index ``train``, odd
``test``), so each half spans each family's range of lengthscales and bump counts.

``manifest.json`` records, for each field, its id, family, split, file and sha256 (and its
terrain's), the parameters it was drawn with, and, in the standardised units every metric
uses, on the metrics' 100 x 100 grid: its maximum, where it is, its standard deviation and
its range (the benchmark's normalisers). :func:`load_suite` checks every file against the
manifest and refuses (:class:`SuiteError`, one line) a missing or changed one: a suite is
never changed in place; a changed suite is a new version.

``python -m evaluation.suite generate DIR`` regenerates ``v1`` into ``DIR`` (fixed seeds; the
shipped files were written by it), ``python -m evaluation.suite check`` checks the shipped
one and ``python -m evaluation.suite figure PNG`` draws it (``docs/field_suite.png``). The
manifest's own sha256 is pinned here (:data:`MANIFEST_SHA256`), so a regenerated or edited
manifest is refused too. This module imports only the standard library and
:mod:`evaluation.core.config` (for :class:`ConfigError`) when it loads.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .core.config import ConfigError
from .core.inputs import file_sha256

if TYPE_CHECKING:
    import numpy as np

SUITES_DIR = Path(__file__).resolve().parents[1] / "assets" / "fields"
SUITE_VERSIONS = ("v1",)
MANIFEST = "manifest.json"
SPLITS = ("train", "test", "all")
FAMILIES = {"gp-prior": 12, "bumps": 12, "ridges": 10, "crater-floors": 6}  # family -> fields in v1
BASE_SEED = 2026  # field k of a family draws from RandomState(BASE_SEED + 1000 * family index + k)
GRID_POINTS = 101  # nodes a side of the .npy fields: 0.2 m apart
METRIC_RESOLUTION = 100  # the episodes' default metrics grid, on which the manifest's statistics are taken
GP_LENGTHSCALES = (1.5, 5.0)  # m, the gp-prior family's range, evenly spaced
CRATER_SEEDS = (11, 12, 13, 14, 15, 16)  # the crater-floors family's layouts (not the energy study's 0)


# The sha256 of each version's manifest.json: the manifest lists every file's sha256, so this
# one pins the whole suite. A new version gets its own line; an existing one never changes.
MANIFEST_SHA256 = {"v1": "f7cb6265412d6799336452962d6bbd0a3b07054c6cdc57ada4af578d91e87329"}


class SuiteError(ConfigError):
    """A suite that cannot be used as it is (missing, changed, unknown); one line."""


@dataclass(frozen=True)
class SuiteField:
    """One field of a suite.

    Attributes:
        id: e.g. ``gp-prior-03``; family, split: as above.
        path: the field file; terrain: its terrain file, or None (the world's own ground).
        maximum: the field's largest value on the metrics grid (standardised units), at
            ``argmax`` ``(x, y)`` m; std, range: its standard deviation and max - min there.
        params: what it was drawn with.
    """

    id: str
    family: str
    split: str
    path: Path
    terrain: Path | None
    maximum: float
    argmax: tuple[float, float]
    std: float
    range: float
    params: dict

    def settings(self) -> dict:
        """The episode settings that put a run on this field (``field``, and ``terrain`` if it has one)."""
        out = {"field": str(self.path)}
        if self.terrain is not None:
            out["terrain"] = str(self.terrain)
        return out


@dataclass(frozen=True)
class Suite:
    version: str
    folder: Path
    fields: tuple[SuiteField, ...]

    def select(self, split: str) -> tuple[SuiteField, ...]:
        """The fields of ``split`` (``train``, ``test`` or ``all``), in manifest order."""
        if split not in SPLITS:
            raise SuiteError(f"unknown split {split!r}; allowed: {', '.join(SPLITS)}")
        return self.fields if split == "all" else tuple(f for f in self.fields if f.split == split)

    def by_sha256(self) -> dict[str, SuiteField]:
        """Field file sha256 -> field: how a result (whose identity records its field by the
        sha256 of its contents) is matched to the suite."""
        return {file_sha256(f.path): f for f in self.fields}


def suite_folder(version: str) -> Path:
    if version not in SUITE_VERSIONS:
        raise SuiteError(f"unknown field suite {version!r}; allowed: {', '.join(SUITE_VERSIONS)}")
    return SUITES_DIR / f"suite_{version}"


def _json_kind(value) -> str:
    """What a JSON value is, in words (for messages)."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    return {dict: "a JSON object", list: "a list", str: "a string"}.get(type(value), "a number")


FIELD_KEYS = ("id", "family", "split", "file", "sha256", "maximum", "argmax", "std", "range", "params")


def check_manifest(manifest, where: str) -> None:
    """SuiteError (one line, starting with ``where``: the suite and its manifest file) unless
    ``manifest`` is a JSON object whose ``fields`` is a non-empty list of field tables, each with
    every key :func:`load_suite` reads (:data:`FIELD_KEYS`, and ``terrain_sha256`` beside a
    ``terrain``) of its kind, ids unique, and ``std`` and ``range`` finite and > 0 (the
    benchmark divides its scores by them)."""
    if not isinstance(manifest, dict):
        raise SuiteError(f"{where} must hold a JSON object (the suite's table), not {_json_kind(manifest)}")
    if "fields" not in manifest:
        raise SuiteError(f"{where} has no 'fields' (the list of the suite's fields)")
    entries = manifest["fields"]
    if not isinstance(entries, list) or not entries:
        got = "an empty list" if entries == [] else _json_kind(entries)
        raise SuiteError(f"{where}: 'fields' must be a non-empty list of field tables, got {got}")

    def number(value) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

    first = {}  # id -> its field's position, from 1
    for k, entry in enumerate(entries, 1):
        if not isinstance(entry, dict):
            raise SuiteError(f"{where}: field {k} is not a table but {_json_kind(entry)}")
        if "id" not in entry:
            raise SuiteError(f"{where}: field {k} has no 'id'")
        ident = entry["id"]
        if not isinstance(ident, str) or not ident:
            raise SuiteError(f"{where}: field {k}'s id must be a non-empty string, got {ident!r}")
        if ident in first:
            raise SuiteError(f"{where}: field id {ident} is listed twice (fields {first[ident]} and {k})")
        first[ident] = k
        keys = [*FIELD_KEYS, *(["terrain_sha256"] if entry.get("terrain") else [])]
        for key in keys:
            if key not in entry:
                raise SuiteError(f"{where}: field {ident} has no {key!r}")
        for key in ("family", "file", "sha256", *(["terrain", "terrain_sha256"] if entry.get("terrain") else [])):
            if not isinstance(entry[key], str) or not entry[key]:
                raise SuiteError(f"{where}: field {ident}'s {key} must be a non-empty string, got {entry[key]!r}")
        if entry["split"] not in ("train", "test"):
            raise SuiteError(f"{where}: field {ident}'s split must be train or test, got {entry['split']!r}")
        if not isinstance(entry["params"], dict):
            raise SuiteError(f"{where}: field {ident}'s params must be a table, got {entry['params']!r}")
        if not number(entry["maximum"]):
            raise SuiteError(f"{where}: field {ident}'s maximum must be a finite number, got {entry['maximum']!r}")
        argmax = entry["argmax"]
        if not isinstance(argmax, list) or len(argmax) != 2 or not all(number(v) for v in argmax):
            raise SuiteError(f"{where}: field {ident}'s argmax must be [x, y], two finite numbers, got {argmax!r}")
        for key in ("std", "range"):
            if not number(entry[key]) or entry[key] <= 0:
                raise SuiteError(f"{where}: field {ident}'s {key} must be a finite number > 0 (the benchmark's "
                                 f"scores are divided by it), got {entry[key]!r}")


def load_suite(version: str = "v1", folder: Path | None = None) -> Suite:
    """The suite ``version`` (from ``folder``, default the shipped one), its manifest checked
    (:func:`check_manifest`) and every file against the manifest's sha256; SuiteError naming
    the manifest's first problem, or the first file that is missing or changed."""
    folder = Path(folder) if folder is not None else suite_folder(version)
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
    except FileNotFoundError:
        raise SuiteError(f"field suite {version}: no {MANIFEST} in {folder}") from None
    except (OSError, ValueError) as err:
        raise SuiteError(f"field suite {version}: cannot read {folder / MANIFEST} ({err})") from None
    pinned = MANIFEST_SHA256.get(version)
    if folder == suite_folder(version) and pinned is not None and file_sha256(folder / MANIFEST) != pinned:
        raise SuiteError(f"field suite {version}: {folder / MANIFEST} has changed (its sha256 is not the one "
                         "rover-ipp pins); a suite is never changed in place: restore it, or generate a new suite version")
    where = f"field suite {version}: {folder / MANIFEST}"
    if not isinstance(manifest, dict):  # refused before its suite is read; the rest once it is this suite's
        check_manifest(manifest, where)
    if manifest.get("suite") != version:
        raise SuiteError(f"field suite {version}: {folder / MANIFEST} is the manifest of suite {manifest.get('suite')!r}")
    check_manifest(manifest, where)
    fields = []
    for entry in manifest["fields"]:
        paths = {"field": folder / entry["file"]}
        if entry.get("terrain"):
            paths["terrain"] = folder / entry["terrain"]
        for kind, path in paths.items():
            if not path.is_file():
                raise SuiteError(f"field suite {version}: {entry['id']}'s {kind} file {path} is missing")
            digest = file_sha256(path)
            if digest != entry[f"{kind}_sha256" if kind == "terrain" else "sha256"]:
                raise SuiteError(
                    f"field suite {version}: {entry['id']}'s {kind} file {path.name} has changed (sha256 "
                    f"{digest[:12]}..., the manifest's {entry['sha256' if kind == 'field' else 'terrain_sha256'][:12]}...); "
                    "a suite is never changed in place: restore the file, or generate a new suite version")
        fields.append(SuiteField(entry["id"], entry["family"], entry["split"], paths["field"], paths.get("terrain"),
                                 float(entry["maximum"]), tuple(entry["argmax"]), float(entry["std"]),
                                 float(entry["range"]), dict(entry["params"])))
    return Suite(version, folder, tuple(fields))


# ---- generation (run once; the shipped files are its output) -------------------------------

def _seed(family: str, k: int) -> int:
    return BASE_SEED + 1000 * list(FAMILIES).index(family) + k


def _grid_axes():
    import numpy as np

    return np.linspace(0.0, 20.0, GRID_POINTS)


def gp_prior_grid(lengthscale: float, random) -> "np.ndarray":
    """``(101, 101)`` values of one draw of a zero-mean, unit-variance GP with the isotropic SE
    kernel of ``lengthscale`` m on the domain's grid (rows along y)."""
    import numpy as np

    xs = _grid_axes()
    k1 = np.exp(-0.5 * (xs[:, None] - xs[None, :]) ** 2 / lengthscale**2)
    values, vectors = np.linalg.eigh(k1)
    factor = vectors * np.sqrt(np.clip(values, 0.0, None))  # factor @ factor.T = k1
    return factor @ random.standard_normal((GRID_POINTS, GRID_POINTS)) @ factor.T


def bumps_spec(random) -> list[dict]:
    """2 to 6 bumps with one clear maximum (module docstring), drawn from ``random``."""
    import numpy as np

    from rover_env.fields import DEFAULT_DOMAIN, gaussian_bumps_field

    while True:
        count = random.randint(2, 7)
        centres = random.uniform(2.0, 18.0, size=(count, 2))
        sigmas = random.uniform(1.0, 4.0, size=count)
        heights = np.concatenate([[1.0], random.uniform(0.2, 0.8, size=count - 1)])
        bumps = [{"center": [round(float(x), 3), round(float(y), 3)], "sigma": round(float(s), 3),
                  "height": round(float(h), 3)} for (x, y), s, h in zip(centres, sigmas, heights)]
        field = gaussian_bumps_field(DEFAULT_DOMAIN, bumps)
        xs, ys, values = field.grid(METRIC_RESOLUTION)
        i, j = np.unravel_index(np.argmax(values), values.shape)
        top = np.array([xs[j], ys[i]])
        peaks = field(np.array([b["center"] for b in bumps]))
        if np.linalg.norm(top - bumps[0]["center"]) <= 1.0 and np.all(peaks[1:] <= 0.9 * values.max()):
            return bumps


def ridges_grid(random) -> tuple["np.ndarray", list[dict]]:
    """``(101, 101)`` values of one to three ridges and valleys (module docstring) and their
    parameters."""
    import numpy as np

    xs = _grid_axes()
    gx, gy = np.meshgrid(xs, xs)
    values = np.zeros_like(gx)
    terms = []
    for k in range(random.randint(1, 4)):
        bearing = random.uniform(0.0, np.pi)
        centre = random.uniform(3.0, 17.0, size=2)
        width, length = random.uniform(0.8, 2.0), random.uniform(6.0, 15.0)
        height = 1.0 if k == 0 else random.choice([-1.0, 1.0]) * random.uniform(0.4, 0.9)
        along = (gx - centre[0]) * np.cos(bearing) + (gy - centre[1]) * np.sin(bearing)
        across = -(gx - centre[0]) * np.sin(bearing) + (gy - centre[1]) * np.cos(bearing)
        values += height * np.exp(-0.5 * (across / width) ** 2 - 0.5 * (along / length) ** 2)
        terms.append({"kind": "ridge" if height > 0 else "valley", "centre": [round(float(c), 3) for c in centre],
                      "bearing_deg": round(float(np.degrees(bearing)), 2), "width_m": round(float(width), 3),
                      "length_m": round(float(length), 3), "height": round(float(height), 3)})
    return values, terms


def _rotated_ice(bumps: list[dict], k: int) -> list[dict]:
    """``crater_ice_bumps``' four crater bumps with their heights rotated by ``k`` (crater ``k mod
    4`` holds the tallest), the plain's frost unchanged."""
    heights = [b["height"] for b in bumps[:4]]
    heights = heights[-(k % 4):] + heights[:-(k % 4)] if k % 4 else heights
    return [{**b, "height": h} for b, h in zip(bumps[:4], heights)] + bumps[4:]


def _write_npy(path: Path, values) -> None:
    import numpy as np

    np.save(path, np.asarray(values, dtype=np.float32), allow_pickle=False)


def _statistics(field_path: Path) -> dict:
    """The manifest's statistics of a field file, on the metrics grid, standardised units."""
    import numpy as np

    from rover_env.fields import load_field

    xs, ys, values = load_field(field_path).grid(METRIC_RESOLUTION)
    i, j = np.unravel_index(np.argmax(values), values.shape)
    return {"maximum": float(values.max()), "argmax": [float(xs[j]), float(ys[i])],
            "std": float(values.std()), "range": float(values.max() - values.min())}


def generate_suite(folder: Path, version: str = "v1") -> Path:
    """Write suite ``version``'s files and manifest into ``folder`` (created); returns the
    manifest's path. Deterministic: fixed seeds (:data:`BASE_SEED`, :data:`CRATER_SEEDS`)."""
    import numpy as np

    from rover_env.terrain import crater_heights, crater_ice_bumps

    if version != "v1":
        raise SuiteError(f"unknown field suite {version!r}; allowed: v1")
    folder = Path(folder)
    if (folder / MANIFEST).exists():
        raise SuiteError(f"{folder} already holds a suite ({MANIFEST}); generate into an empty folder (a suite is "
                         "never rewritten in place)")
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for family, count in FAMILIES.items():
        for k in range(count):
            ident = f"{family}-{k + 1:02d}"
            random = np.random.RandomState(_seed(family, k))
            entry = {"id": ident, "family": family, "split": "train" if k % 2 == 0 else "test", "terrain": None}
            if family == "gp-prior":
                lengthscale = float(np.linspace(*GP_LENGTHSCALES, count)[k])
                entry["file"] = f"{ident}.npy"
                _write_npy(folder / entry["file"], gp_prior_grid(lengthscale, random))
                entry["params"] = {"seed": _seed(family, k), "lengthscale_m": round(lengthscale, 6),
                                   "kernel": "se", "grid": GRID_POINTS}
            elif family == "bumps":
                bumps = bumps_spec(random)
                entry["file"] = f"{ident}.json"
                (folder / entry["file"]).write_text(json.dumps({"domain": [[0.0, 20.0], [0.0, 20.0]], "bumps": bumps},
                                                               indent=1) + "\n")
                entry["params"] = {"seed": _seed(family, k), "bumps": len(bumps)}
            elif family == "ridges":
                values, terms = ridges_grid(random)
                entry["file"] = f"{ident}.npy"
                _write_npy(folder / entry["file"], values)
                entry["params"] = {"seed": _seed(family, k), "terms": terms, "grid": GRID_POINTS}
            else:
                layout = CRATER_SEEDS[k]
                entry["file"], entry["terrain"] = f"{ident}.json", f"{ident}-terrain.npy"
                (folder / entry["file"]).write_text(json.dumps({"domain": [[0.0, 20.0], [0.0, 20.0]],
                                                                "bumps": _rotated_ice(crater_ice_bumps(layout), k)},
                                                               indent=1) + "\n")
                _write_npy(folder / entry["terrain"], crater_heights(layout))
                entry["params"] = {"crater_layout_seed": layout}
            entry["sha256"] = file_sha256(folder / entry["file"])
            entry["terrain_sha256"] = file_sha256(folder / entry["terrain"]) if entry["terrain"] else None
            entry.update(_statistics(folder / entry["file"]))
            entries.append(entry)
    manifest = {"suite": version, "generator": "python -m evaluation.suite generate DIR",
                "domain": [[0.0, 20.0], [0.0, 20.0]], "metric_resolution": METRIC_RESOLUTION,
                "statistics": "maximum, argmax, std and range of the standardised field on the metrics grid",
                "fields": entries}
    path = folder / MANIFEST
    path.write_text(json.dumps(manifest, indent=1) + "\n")
    return path


def suite_figure(suite: Suite):
    """Every field of ``suite`` on the metrics grid, its maximum marked (a matplotlib Figure):
    one row a family, train fields framed solid and test fields dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rover_env.fields import load_field

    columns = max(FAMILIES.values())
    fig, axes = plt.subplots(len(FAMILIES), columns, figsize=(1.6 * columns, 1.75 * len(FAMILIES)))
    for row, family in enumerate(FAMILIES):
        members = [f for f in suite.fields if f.family == family]
        for col in range(columns):
            ax = axes[row, col]
            ax.set_xticks([]), ax.set_yticks([])
            if col >= len(members):
                ax.axis("off")
                continue
            field = members[col]
            xs, ys, values = load_field(field.path).grid(METRIC_RESOLUTION)
            ax.imshow(values, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis")
            ax.plot(*field.argmax, "r*", markersize=7)
            ax.set_title(f"{field.id} ({field.split})", fontsize=7)
            for spine in ax.spines.values():
                spine.set_linestyle("-" if field.split == "train" else "--")
    fig.suptitle(f"Field suite {suite.version}: {len(suite.fields)} fields (red star: the maximum)", fontsize=10)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m evaluation.suite", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="write suite v1 into DIR (fixed seeds)")
    gen.add_argument("dir", type=Path)
    sub.add_parser("check", help="check the shipped suite's files against its manifest")
    fig = sub.add_parser("figure", help="draw every field of the shipped suite into PNG")
    fig.add_argument("png", type=Path)
    args = parser.parse_args(argv)
    try:
        if args.command == "generate":
            print(generate_suite(args.dir))
        elif args.command == "figure":
            from .runs.results_io import save_figure_atomic

            print(save_figure_atomic(suite_figure(load_suite("v1")), args.png, dpi=100))
        else:
            suite = load_suite("v1")
            print(f"field suite v1: {len(suite.fields)} fields, every file matches the manifest")
    except ConfigError as err:
        print(f"python -m evaluation.suite: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
