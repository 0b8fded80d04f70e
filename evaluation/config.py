"""Episode settings: the paper's defaults, validated with one-line errors."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields
from importlib import metadata
from pathlib import Path

import numpy as np

from planners import METHODS, PLANNERS
from planners.gp import GP_FITS, GP_MEANS
from planners.paths import SEARCH_BOXES
from rover_env import FieldError, load_field
from rover_env.terrain import TERRAIN_KINDS, TerrainError, check_terrain_spec, domain_fit_problem

WORLDS = ("kinematic", "mujoco")
HASH_CHARS = 10  # of the run hash in result file names: 40 bits
MAX_HORIZON = 8  # via-points: DE's 390 evaluations spread over 2n dimensions
MAX_NUM_INITIAL = 500  # seed readings: the GP's cost grows as N^3
BUDGET_DIAGONALS = 50  # a budget of more domain diagonals than this is warned about
Y_BESTS = ("reading", "mean")  # y_best: the best noisy reading, or the GP mean's best at the readings


class ConfigError(ValueError):
    """A setting outside what is allowed; the message is one line saying both."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that determines an episode (with the seed, its results are bit-for-bit fixed).

    Distances in metres, the sensor noise in field units.
    """

    objective: str = "aefe"
    planner: str = "de"
    world: str = "kinematic"
    seed: int = 0
    terrain: str = "procedural"  # the mujoco world's ground: procedural, flat or a .npy file
    budget: float = 200.0
    field: str = "default"
    start: tuple[float, float] | None = None  # None: the domain's centre
    max_segment_length: float = 5.0
    horizon: int = 3
    min_segment_length: float = 0.3
    num_initial: int = 3
    sensor_noise_std: float = 0.3
    refit_every: int = 5
    fixed_noise: bool = False
    gp_mean: str = "constant"  # the GP's prior mean: SingleTaskGP's fitted constant, or zero
    gp_fit: str = "screened"  # the MAP search: fixed and screened starts, or the fixed ones only
    search_box: str = "feasible"  # the optimisers' box per via-point: see PlanningProblem
    y_best: str = "reading"  # the objectives' y_best: the best reading, or max GP mean at readings
    de_maxiter: int = 12
    de_popsize: int = 5
    metric_resolution: int = 100

    def validate(self) -> "EpisodeConfig":
        """Return self, or raise :class:`ConfigError` on the first bad setting."""
        if self.objective not in METHODS:
            raise ConfigError(f"unknown objective {self.objective!r}; allowed: {', '.join(METHODS)}")
        if self.planner not in PLANNERS:
            raise ConfigError(f"unknown planner {self.planner!r}; allowed: {', '.join(PLANNERS)}")
        if self.world not in WORLDS:
            raise ConfigError(f"unknown world {self.world!r}; allowed: {', '.join(WORLDS)}")
        if not isinstance(self.terrain, str) or not self.terrain:
            raise ConfigError(f"terrain must be {' or '.join(TERRAIN_KINDS)} or a .npy file, got {self.terrain!r}")
        if self.world == "kinematic" and self.terrain != "procedural":
            raise ConfigError("terrain is a setting of the mujoco world; the kinematic world has "
                              "no ground to set (use --world mujoco or leave --terrain out)")
        for name, allowed in (("gp_mean", GP_MEANS), ("gp_fit", GP_FITS), ("search_box", SEARCH_BOXES), ("y_best", Y_BESTS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"unknown {name} {getattr(self, name)!r}; allowed: {', '.join(allowed)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed}")
        _positive("budget", self.budget, "m")
        _positive("max_segment_length (L_max)", self.max_segment_length, "m")
        _positive("min_segment_length (delta)", self.min_segment_length, "m")
        _positive("sensor_noise_std", self.sensor_noise_std, "")
        if self.budget < self.min_segment_length:
            raise ConfigError(f"budget {self.budget} m is shorter than the arc floor delta = "
                              f"{self.min_segment_length} m: no step fits in it")
        for name, low in (("horizon", 1), ("num_initial", 1), ("refit_every", 1),
                          ("de_maxiter", 1), ("de_popsize", 1), ("metric_resolution", 2)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value}")
        for name, high in (("horizon", MAX_HORIZON), ("num_initial", MAX_NUM_INITIAL)):
            if getattr(self, name) > high:
                raise ConfigError(f"{name} must be at most {high}, got {getattr(self, name)}")
        if self.start is not None and (
            len(self.start) != 2 or not all(math.isfinite(v) for v in self.start)
        ):
            raise ConfigError(f"start must be two finite numbers X,Y in metres, got {self.start}")
        return self

    def validate_with_field(self) -> "EpisodeConfig":
        """:meth:`validate`, then load the field (FieldError if bad) and the terrain
        (ConfigError if bad), and check the start is inside the field's domain."""
        self.validate()
        field = load_field(self.field)
        try:
            check_terrain_spec(self.terrain)
        except TerrainError as err:
            raise ConfigError(str(err)) from None
        if self.start is not None and not field.contains(np.asarray(self.start)):
            raise ConfigError(
                f"start {list(self.start)} is outside the field's domain {field.domain.tolist()} m"
            )
        sides = np.diff(field.domain, axis=1).ravel()
        if sides.min() < self.min_segment_length:
            raise ConfigError(f"the field's domain {field.domain.tolist()} m has a side shorter than the arc "
                              f"floor delta = {self.min_segment_length} m: no useful step fits in it")
        if self.world == "mujoco":
            problem = domain_fit_problem(field.domain)
            if problem is not None:
                raise ConfigError(problem)
        return self

    def warnings(self) -> list[str]:
        """One-line warnings about settings that are allowed but probably not meant (a budget
        of more than :data:`BUDGET_DIAGONALS` diagonals of the field's domain)."""
        domain = load_field(self.field).domain
        diagonal = float(np.hypot(*np.diff(domain, axis=1).ravel()))
        if self.budget > BUDGET_DIAGONALS * diagonal:
            return [f"budget {self.budget:g} m is more than {BUDGET_DIAGONALS} diagonals of the field's domain "
                    f"({BUDGET_DIAGONALS * diagonal:.0f} m): the GP grows with every reading, so such a "
                    "run may take hours"]
        return []

    def identity(self) -> dict:
        """Everything that determines this run's results: every setting, the field and terrain
        files by the sha256 of their contents (not their paths), and the package version."""
        data = self.to_dict()
        if data["field"] != "default":
            data["field"] = {"sha256": file_sha256(data["field"], "field", FieldError)}
        if data["terrain"] not in TERRAIN_KINDS:
            data["terrain"] = {"sha256": file_sha256(data["terrain"], "terrain", ConfigError)}
        return {"config": data, "version": package_version()}

    def run_hash(self) -> str:
        """sha256 of the canonical JSON of :meth:`identity`, hex."""
        return self.hash_of(self.identity())

    @staticmethod
    def hash_of(identity: dict) -> str:
        text = json.dumps(identity, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()

    def result_name(self, run_hash: str | None = None) -> str:
        """``<run_name>_<first HASH_CHARS of the run hash>``: the stem of this run's files."""
        return f"{self.run_name}_{(run_hash or self.run_hash())[:HASH_CHARS]}"

    def to_dict(self) -> dict:
        data = asdict(self)
        data["start"] = None if self.start is None else list(self.start)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> "EpisodeConfig":
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        if values.get("start") is not None:
            values["start"] = tuple(values["start"])
        return cls(**values)

    @property
    def run_name(self) -> str:
        """``<objective>_<planner>_<world>_seed<S>``; a terrain other than the procedural one
        is named after the world (``mujoco-flat``, ``mujoco-<file stem>``)."""
        world = self.world
        if self.terrain != "procedural":
            world += "-" + Path(self.terrain).stem.replace("_", "-")
        return f"{self.objective}_{self.planner}_{world}_seed{self.seed:03d}"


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


def _positive(name: str, value, unit: str) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0{(' ' + unit) if unit else ''}, got {value}")
