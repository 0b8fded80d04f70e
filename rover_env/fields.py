"""The hidden scalar field the rover measures: the world's ground truth.

Every field is a function of position ``points: (..., 2) array, metres`` on an axis-aligned
rectangular domain, standardised to zero mean and unit variance over that domain (computed on a
``STANDARDISATION_GRID x STANDARDISATION_GRID`` grid of cell centres), so that scores and errors
are comparable across fields.

Three sources, one class:

* the paper's default, :func:`default_field`: two Gaussian bumps on the 20 m x 20 m domain,
* a JSON file ``{"domain": [[x0, x1], [y0, y1]], "bumps": [{"center": [x, y], "sigma": s,
  "height": h}, ...]}``,
* a ``.npy`` grid of shape ``(rows, cols)`` covering the default domain, row ``i`` at
  ``y = y0 + i * (y1 - y0) / (rows - 1)`` and column ``j`` at ``x = x0 + j * (x1 - x0) / (cols -
  1)``; values between grid nodes by bilinear interpolation.

Any object with the :class:`Field` interface (a plug-in's field) becomes a
:class:`ScalarField`, standardised the same way, through :func:`as_scalar_field`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

import numpy as np

DEFAULT_DOMAIN = ((0.0, 20.0), (0.0, 20.0))
STANDARDISATION_GRID = 256
RELATIVE_VARIATION = 1e-9  # a std below this times max(1, |mean|) is rounding, not a field
CHUNK_ELEMENTS = 1 << 20  # point-bump pairs evaluated at once: 8 MiB a temporary
NPY_MAGIC = b"\x93NUMPY"  # the first bytes of every .npy file
NOTICE_BUMPS = 200  # a bump field this large takes a second or more to standardise: said first
CACHED_FILES = 8  # field files kept built (by path and modification), so a run builds each once
# A bump's sigma, m: at least one cell of the standardisation grid (the domain's longer side /
# STANDARDISATION_GRID), which must resolve it: sampled at spacing h, a Gaussian of sigma >= h sums
# to its integral within 1e-8, and its square within 1e-3, wherever it sits, so the field's mean and
# std (its scale) hold the bump; at sigma = h / 2 the square's sum varies by 70% with the bump's
# place, and a narrower bump between grid points is missed (sigma 1e-300 divided by zero). At most
# MAX_BUMP_WIDTH_SIDES times the longer side: wider, it varies over the domain by less than 1e-16
# of its height (diagonal^2 / (2 sigma^2)), below the rounding of its values: a constant, which the
# standardisation removes (sigma 1e300 overflowed).
MAX_BUMP_WIDTH_SIDES = 1e8
# A bump's centre at most BUMP_REACH_SIGMAS sigma from the domain: farther, exp(-d^2 / (2 sigma^2))
# is below float64's smallest number (about exp(-745)), so the bump is 0 all over the domain (a
# centre at 1e160 m overflowed).
BUMP_REACH_SIGMAS = 40.0

# The paper's field: peaks at (5, 6) m and (5, 16) m. Unequal heights make the global maximum
# unique (at the (5, 6) bump); the bumps are 10 m apart, so the other bump pulls the global
# maximum only to (5, 6.019) m.
DEFAULT_BUMPS = (
    {"center": (5.0, 6.0), "sigma": 2.5, "height": 1.0},
    {"center": (5.0, 16.0), "sigma": 3.0, "height": 0.7},
)


class FieldError(ValueError):
    """A field specification that cannot be used; the message says what is allowed."""


_notices: list = [None]  # the callable that is told, in one line, before a long build (or None)
_built_files: dict = {}  # (path, size, mtime_ns, inode) -> ScalarField
_built_default: list = []


def set_build_notices(callback: Callable[[str], None] | None) -> None:
    """Have ``callback(line)`` told before a field build that takes long (a bump file of
    :data:`NOTICE_BUMPS` or more bumps), e.g. ``building field big.json (20000 bumps)...``;
    None (the default) for silence. The CLI sets it when its progress display is on."""
    _notices[0] = callback


@runtime_checkable
class Field(Protocol):
    """A scalar field: ``domain``, ``(2, 2)`` ``[[x_min, x_max], [y_min, y_max]]`` metres, and
    its values at ``points: (..., 2)`` metres as ``(...)`` (any units: they are standardised)."""

    domain: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class ScalarField:
    """A standardised scalar field on a rectangular domain.

    Attributes:
        domain: ``(2, 2)`` array ``[[x_min, x_max], [y_min, y_max]]``, metres.
        raw: the unstandardised field, ``(..., 2) -> (...)``.
        offset, scale: standardisation, ``f(x) = (raw(x) - offset) / scale``.
        description: where the field came from, for the results' config.
    """

    domain: np.ndarray
    raw: Callable[[np.ndarray], np.ndarray]
    offset: float
    scale: float
    description: str

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Field values at ``points: (..., 2)`` metres; returns ``(...)``, standardised units."""
        points = np.asarray(points, dtype=float)
        return (self.raw(points) - self.offset) / self.scale

    def grid(self, resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Values on a ``resolution x resolution`` grid including the domain edges.

        Returns ``(xs (r,), ys (r,), values (r, r))`` with ``values[i, j] = f(xs[j], ys[i])``.
        """
        xs = np.linspace(self.domain[0, 0], self.domain[0, 1], resolution)
        ys = np.linspace(self.domain[1, 0], self.domain[1, 1], resolution)
        gx, gy = np.meshgrid(xs, ys)
        return xs, ys, self(np.stack([gx, gy], axis=-1))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each of ``points: (..., 2)`` lies inside the closed domain."""
        points = np.asarray(points, dtype=float)
        lo, hi = self.domain[:, 0], self.domain[:, 1]
        return np.all((points >= lo) & (points <= hi), axis=-1)


def _standardised(domain: np.ndarray, raw, description: str) -> ScalarField:
    """Wrap ``raw`` with the mean and population std over the domain's cell centres."""
    n = STANDARDISATION_GRID
    xs = domain[0, 0] + (np.arange(n) + 0.5) * (domain[0, 1] - domain[0, 0]) / n
    ys = domain[1, 0] + (np.arange(n) + 0.5) * (domain[1, 1] - domain[1, 0]) / n
    gx, gy = np.meshgrid(xs, ys)
    values = raw(np.stack([gx, gy], axis=-1))
    with np.errstate(over="ignore", invalid="ignore"):
        mean, scale = float(values.mean()), float(values.std())
    if not (math.isfinite(mean) and math.isfinite(scale)):
        raise FieldError(f"field {description}: its values are too large to standardise "
                         f"(up to {float(np.abs(values).max()):.3g}); scale them to below 1e150")
    if scale <= RELATIVE_VARIATION * max(1.0, abs(mean)):
        raise FieldError(f"field {description} is constant over its domain (it varies by {scale:.3g} "
                         f"around {mean:.6g}, within rounding); it needs variation")
    return ScalarField(domain, raw, mean, scale, description)


def as_scalar_field(field, description: str) -> ScalarField:
    """``field`` (with the :class:`Field` interface) as a standardised :class:`ScalarField`;
    FieldError with one line if its domain or its values are unusable."""
    if isinstance(field, ScalarField):
        return field
    if not callable(field) or not hasattr(field, "domain"):
        raise FieldError(f"field {description}: expected an object with a 'domain' and values at points "
                         f"(the Field interface), got {type(field).__name__}")
    domain = _check_domain(field.domain, description)

    def raw(points: np.ndarray) -> np.ndarray:
        values = np.asarray(field(points), dtype=float)
        if values.shape != points.shape[:-1]:
            raise FieldError(f"field {description}: values at points of shape {points.shape} must have "
                             f"shape {points.shape[:-1]}, got {values.shape}")
        return values

    return _standardised(domain, raw, description)


def _all_numbers(value) -> bool:
    """Whether ``value`` is a real number, or nested lists, tuples or numeric arrays of them
    (not strings, which NumPy would convert, nor booleans)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    if isinstance(value, (list, tuple)):
        return all(_all_numbers(v) for v in value)
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_domain(domain, source: str) -> np.ndarray:
    form = f"field {source}: 'domain' must be [[x_min, x_max], [y_min, y_max]] of finite numbers"
    if not _all_numbers(domain):
        raise FieldError(f"{form} (JSON numbers, not strings or booleans), got {domain!r}")
    try:
        domain = np.asarray(domain, dtype=float)
    except (TypeError, ValueError):
        domain = None
    if domain is None or domain.shape != (2, 2) or not np.all(np.isfinite(domain)):
        raise FieldError(form)
    if np.any(domain[:, 1] <= domain[:, 0]):
        raise FieldError(
            f"field {source}: domain {domain.tolist()} is empty; each max must exceed its min"
        )
    domain.setflags(write=False)
    return domain


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def gaussian_bumps_field(domain, bumps, description: str = "bumps") -> ScalarField:
    """Sum of isotropic Gaussian bumps ``h * exp(-|x - c|^2 / (2 s^2))``, standardised.

    Args:
        domain: ``[[x_min, x_max], [y_min, y_max]]``, metres.
        bumps: sequence of ``{"center": (x, y) m, "sigma": s > 0 m, "height": h}``; ``s`` from one
            cell of the standardisation grid to :data:`MAX_BUMP_WIDTH_SIDES` times the domain's
            longer side, the centre within :data:`BUMP_REACH_SIGMAS` ``s`` of the domain.
    """
    domain = _check_domain(domain, description)
    if not isinstance(bumps, (list, tuple)) or not bumps:
        raise FieldError(f"field {description}: 'bumps' must be a non-empty list")
    centers, sigmas, heights = [], [], []
    form = "{'center': [x, y], 'sigma': s > 0, 'height': h} with numbers"
    longest = float(np.max(domain[:, 1] - domain[:, 0]))
    narrowest, widest = longest / STANDARDISATION_GRID, MAX_BUMP_WIDTH_SIDES * longest
    for k, bump in enumerate(bumps):
        if not isinstance(bump, dict) or set(bump) != {"center", "sigma", "height"}:
            raise FieldError(f"field {description}: bump {k} must be exactly {form}")
        raw_center = bump["center"]
        if not (isinstance(raw_center, (list, tuple)) and all(_is_number(v) for v in raw_center)
                and _is_number(bump["sigma"]) and _is_number(bump["height"])):
            raise FieldError(f"field {description}: bump {k} must be {form} (JSON numbers, not strings or booleans)")
        center = np.asarray(raw_center, dtype=float)
        sigma, height = float(bump["sigma"]), float(bump["height"])
        if center.shape != (2,) or not (np.all(np.isfinite(center)) and math.isfinite(height)):
            raise FieldError(f"field {description}: bump {k} needs a finite 2-D center and height")
        if not (math.isfinite(sigma) and narrowest <= sigma <= widest):
            raise FieldError(f"field {description}: bump {k} sigma must be from {narrowest:.15g} to {widest:.15g} m "
                             f"(from one cell of the {STANDARDISATION_GRID} x {STANDARDISATION_GRID} grid the field "
                             f"is standardised on, which must resolve it, to {MAX_BUMP_WIDTH_SIDES:g} times the "
                             f"domain's longer side, beyond which it is a constant over the domain), got {sigma}")
        reach = float(np.hypot(*np.maximum(np.maximum(domain[:, 0] - center, center - domain[:, 1]), 0.0)))
        if reach > BUMP_REACH_SIGMAS * sigma:
            raise FieldError(f"field {description}: bump {k}'s center is {reach:.3g} m from the domain, more than "
                             f"{BUMP_REACH_SIGMAS:g} sigma ({BUMP_REACH_SIGMAS * sigma:.3g} m): it is 0 all over the "
                             f"domain (exp(-d^2 / (2 sigma^2)) underflows); move it within {BUMP_REACH_SIGMAS:g} "
                             "sigma of the domain, or leave it out")
        centers.append(center), sigmas.append(sigma), heights.append(height)
    centers, sigmas, heights = np.array(centers), np.array(sigmas), np.array(heights)
    if len(centers) >= NOTICE_BUMPS and _notices[0] is not None:
        _notices[0](f"building field {description} ({len(centers)} bumps)...")

    def raw(points: np.ndarray) -> np.ndarray:
        # in chunks of points, so that memory stays about CHUNK_ELEMENTS floats whatever the
        # number of bumps
        flat = np.asarray(points, dtype=float).reshape(-1, 2)
        out = np.empty(len(flat))
        step = max(1, CHUNK_ELEMENTS // len(centers))
        for k in range(0, len(flat), step):
            d2 = np.sum((flat[k:k + step, None, :] - centers) ** 2, axis=-1)
            out[k:k + step] = np.exp(-0.5 * d2 / sigmas**2) @ heights
        return out.reshape(np.shape(points)[:-1])

    return _standardised(domain, raw, description)


def grid_field(values, domain=DEFAULT_DOMAIN, description: str = "grid") -> ScalarField:
    """Bilinear interpolation of ``values: (rows, cols)`` spanning ``domain`` edge to edge."""
    domain = _check_domain(domain, description)
    values = np.asarray(values)
    real = np.issubdtype(values.dtype, np.integer) or np.issubdtype(values.dtype, np.floating)
    if values.ndim != 2 or min(values.shape) < 2 or not real or values.dtype == bool:
        raise FieldError(
            f"field {description}: a grid must be a 2-D array of real numbers of at least 2 x 2, "
            f"got shape {values.shape} and dtype {values.dtype}"
        )
    values = values.astype(float)
    if not np.all(np.isfinite(values)):
        raise FieldError(f"field {description}: the grid holds NaN or infinite values")
    rows, cols = values.shape
    origin = (domain[0, 0], domain[1, 0])
    spacing = ((domain[0, 1] - origin[0]) / (cols - 1), (domain[1, 1] - origin[1]) / (rows - 1))
    return _standardised(domain, lambda points: bilinear(values, origin, spacing, points), description)


def bilinear(values: np.ndarray, origin, spacing, points: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a grid at ``points: (..., 2)`` (clamped to the grid).

    ``values[i, j]`` sits at ``(origin[0] + j * spacing[0], origin[1] + i * spacing[1])``:
    rows along y, columns along x.
    """
    points = np.asarray(points, dtype=float)
    rows, cols = values.shape
    u = np.clip((points[..., 0] - origin[0]) / spacing[0], 0.0, cols - 1)
    v = np.clip((points[..., 1] - origin[1]) / spacing[1], 0.0, rows - 1)
    j = np.minimum(np.floor(u).astype(int), cols - 2)
    i = np.minimum(np.floor(v).astype(int), rows - 2)
    fu, fv = u - j, v - i
    return (values[i, j] * (1 - fu) * (1 - fv) + values[i, j + 1] * fu * (1 - fv)
            + values[i + 1, j] * (1 - fu) * fv + values[i + 1, j + 1] * fu * fv)


def default_field() -> ScalarField:
    """The paper's two-bump field on the 20 m x 20 m domain (built once per process: a field
    is immutable, so every caller shares it)."""
    if not _built_default:
        _built_default.append(gaussian_bumps_field(DEFAULT_DOMAIN, DEFAULT_BUMPS, description="default"))
    return _built_default[0]


LARGE_SITE_FIELD = Path(__file__).resolve().parent.parent / "assets" / "fields" / "large_bumps.json"


def large_site_field() -> ScalarField:
    """The ``large-bumps`` field: six Gaussian bumps (one a dip) on a 60 m x 60 m site
    (``assets/fields/large_bumps.json``), the large-mission experiment's."""
    return load_field(LARGE_SITE_FIELD)


def load_field(spec: str | Path | None) -> ScalarField:
    """A field from ``"default"`` (or None), a ``.json`` bump file or a ``.npy`` grid file.

    A file's field is built (standardised: :data:`STANDARDISATION_GRID` squared points, each
    against every bump) once and shared until the file changes (its size, modification time
    or inode): checking a run's settings, its warnings and the episode ask for it three times.

    Raises:
        FieldError: one line naming the field and what is allowed.
    """
    if spec is None or str(spec) == "default":
        return default_field()
    path = Path(spec)
    if path.suffix not in (".json", ".npy"):
        raise FieldError(f"field {path}: expected 'default', a .json bump file or a .npy grid")
    if path.is_dir():
        raise FieldError(f"field {path}: is a directory, not a file")
    if not path.is_file():
        raise FieldError(f"field {path}: no such file")
    try:
        stat = path.stat()
        key = (str(path.resolve()), str(path), stat.st_size, stat.st_mtime_ns, stat.st_ino)
    except OSError as err:
        raise FieldError(f"field {path}: cannot be read ({err.strerror or err})") from None
    if key not in _built_files:
        field = _read_field_file(path)
        while len(_built_files) >= CACHED_FILES:
            _built_files.pop(next(iter(_built_files)))
        _built_files[key] = field
    return _built_files[key]


def _read_field_file(path: Path) -> ScalarField:
    if path.suffix == ".npy":
        try:
            with open(path, "rb") as handle:
                magic = handle.read(len(NPY_MAGIC))
        except OSError as err:
            raise FieldError(f"field {path}: cannot be read ({err.strerror or err})") from None
        if magic != NPY_MAGIC:
            raise FieldError(f"field {path} is not a NumPy .npy file (it lacks the .npy header; write the grid "
                             "with numpy.save)")
        try:
            values = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise FieldError(f"field {path}: not a readable .npy array ({err})") from None
        return grid_field(values, DEFAULT_DOMAIN, description=str(path))
    def unique_keys(pairs: list) -> dict:
        seen = set()
        for key, _ in pairs:
            if key in seen:
                raise FieldError(f"field {path}: the key {key!r} is given twice in one object; give each key once")
            seen.add(key)
        return dict(pairs)

    try:
        spec_dict = json.loads(path.read_text(), object_pairs_hook=unique_keys)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FieldError(f"field {path}: not valid JSON ({err})") from None
    if not isinstance(spec_dict, dict) or set(spec_dict) != {"domain", "bumps"}:
        raise FieldError(
            f"field {path}: expected an object with exactly the keys 'domain' and 'bumps'"
        )
    return gaussian_bumps_field(spec_dict["domain"], spec_dict["bumps"], description=str(path))
