"""The episode's settings, declared once (:class:`EpisodeSettings`): each one's default, its
``--help``, its flag, whether a world consumes it and the values it allows (:func:`setting`),
and the limits and defaults they are declared with. :class:`~evaluation.core.config.EpisodeConfig`
is these settings with their resolution, validation and identity."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, fields

from planners import OBJECTIVES, PLANNERS
from planners.gp import GP_BELIEFS, GP_FITS, GP_MEANS, NOISE_BOUNDS
from planners.paths import SEARCH_BOXES
from planners.registry import PLAIN_TYPES, Param, Parameter
from planners.traversability import MAX_SLOPE_LIMIT_DEG
from rover_env.contract import BUDGET_KINDS, BUDGET_SHARING
from rover_env.fleet import MAX_ROVERS, SEPARATION

from .components import FIELDS, WORLDS
from .errors import ConfigError

HASH_CHARS = 10  # of the run hash in result file names: 40 bits
MAX_HORIZON = 8  # via-points: DE's 390 evaluations spread over 2n dimensions
MAX_NUM_INITIAL = 500  # seed readings: the GP's cost grows as N^3
# The map metrics' grid of R x R points holds about 7 float64 arrays of R^2 and the grid-to-readings
# kernel matrix, R^2 x (2 to 3) x N float64 while it grows: 1 GB at R = 1000 and N = 33 (measured),
# about 2.5 GB at N = 100, four times that at R = 2000. 1000 (2 cm on the 20 m field) keeps a run,
# and each worker of a sweep, within a few GB.
MAX_METRIC_RESOLUTION = 1000
BUDGET_DIAGONALS = 50  # a budget of more domain diagonals than this is warned about
# Planning time a cycle, s: more is warned about (a mission plans at least budget / L_max cycles,
# 40 at the defaults, so 60 s a cycle is most of an hour); more than the maximum is refused (40
# cycles of an hour: days for one run, and counted as work it outgrows every planner's bounds).
PLANNING_TIME_WARN_S = 60.0
MAX_PLANNING_TIME_S = 3600.0
# An energy budget is Wh the rover draws from its battery, each rover its own: at most the Husky's
# 24 V, 20 Ah battery (480 Wh: about 8 h standing by, 3 h of typical use).
MAX_ENERGY_BUDGET_WH = 480.0
# The reading's defaults by budget kind: none with a distance budget (the paper's instant reading),
# with an energy budget the rover stands READING_TIME s drawing READING_POWER W for its sensor (on
# top of the avionics), so that a reading costs energy as a metre does.
READING_DEFAULTS = {"distance": {"reading_time": 0.0, "reading_power": 0.0},
                    "energy": {"reading_time": 2.0, "reading_power": 20.0}}
# The MuJoCo world simulates each reading's standing still: 300 s of physics a reading, several
# seconds of wall time, is as long as a reading may take. A sensor drawing more than 1 kW would
# empty the 480 Wh battery in half an hour of readings.
MAX_READING_TIME_S = 300.0
MAX_READING_POWER_W = 1000.0
# The sensor noise sigma_n, in field units (every field is standardised to unit std over its domain).
# At least MIN_SENSOR_NOISE: above the float64 rounding of every reading (a standardised field lies
# within sqrt(65535) ~ 256 of its mean on its 256 x 256 standardisation grid, and rounding there is
# below 1e-13); a smaller noise is not in the readings, and MI's and EFE's log(1 + s^2 / sigma_n^2)
# would count information no float64 reading holds (at 1e-300 it was infinite). At most
# MAX_SENSOR_NOISE, sqrt(10) rounded down: the GP's likelihood holds a noise variance of at most
# NOISE_BOUNDS[1] = 10 times its unit signal variance, so a sensor whose noise variance is more than
# 10 times the field's gives readings that are more noise than the belief can hold (1e20 "completed"
# with an RMSE of 3e19, 1e200 overflowed).
MIN_SENSOR_NOISE = 1e-12
MAX_SENSOR_NOISE = math.floor(math.sqrt(NOISE_BOUNDS[1]) * 100) / 100  # 3.16
# The settings a distance run records only where they differ from these: its record (and hash) is
# what it was before energy budgets.
ENERGY_DEFAULTS = {"budget_kind": "distance", **READING_DEFAULTS["distance"], "energy_model": {}}
# The slope limit's default, degrees: the MuJoCo Husky on Mars gravity stands on 20 degrees and
# climbs it at speed; it slides or stalls from about 25-30 degrees (docs/traversability.md).
DEFAULT_MAX_SLOPE_DEG = 20.0
PLAN_COSTS = ("distance", "energy")
TEAM_FANTASIES = ("on", "off", "plans")
TEAM_DEFAULTS = {"rovers": 1, "starts": None, "budget_sharing": "team", "team_fantasies": "on"}
# Settings of large missions: a run at these (the exact belief, a refit every refit_every
# readings) is recorded, and hashed, as it was before them; the exact belief has no inducing points.
SCALING_DEFAULTS = {"refit_growth": 0.0, "gp": "exact"}
Y_BESTS = ("reading", "mean")  # y_best: the best noisy reading, or the GP mean's best at the readings
COMPONENT_PARAMS = {"objective_params": ("objective", OBJECTIVES), "planner_params": ("planner", PLANNERS),
                    "world_params": ("world", WORLDS), "field_params": ("field", FIELDS)}


def check_at_most(flag: str, value: int, limit: int, why: str) -> None:
    """ConfigError (one line) if the count ``value`` given as ``flag`` is above ``limit`` (its
    lower bound, 1, is checked beside it); ``why``: what the bound protects."""
    if value > limit:
        raise ConfigError(f"{flag} must be from 1 to {limit} ({why}), got {value}")


def setting(default, help: str, flag: str | None = "", world: str | bool = False, **allowed):
    """A declared episode setting: its default, its ``--help`` text, its CLI flag (``""``: the
    name with dashes; None: not on the command line), whether the world consumes it (``world``:
    True, or the keyword the world's factory takes it as; every world's factory is then given
    it, :meth:`EpisodeConfig.world_settings`) and the values it allows (``gt``, ``ge``, ``le``,
    ``choices``: see :class:`planners.registry.Param`)."""
    return dataclasses.field(default=default, metadata={"param": Param(help, **allowed), "flag": flag,
                                                        "world": world})


def world_setting_names() -> tuple[str, ...]:
    """The keywords the settings a world consumes are given to its factory as."""
    return tuple(name for name, _ in _world_settings())


def _world_settings() -> list[tuple[str, str]]:
    """``(factory keyword, setting)`` of each setting declared with ``world``."""
    return [(f.name if f.metadata["world"] is True else f.metadata["world"], f.name)
            for f in fields(EpisodeSettings) if f.metadata.get("world")]


@dataclass(frozen=True)
class EpisodeSettings:
    """Every setting of an episode, declared once: the fields of
    :class:`~evaluation.core.config.EpisodeConfig` (see it). Those declared with
    :func:`setting` are the command line's flags and the experiment files' keys."""


    objective: str | None = "aefe"
    planner: str = "de"
    world: str = "kinematic"
    seed: int = setting(0, "episode seed", flag=None, ge=0)
    terrain: str | None = setting(None, "the ground: procedural (dunes drawn from the seed), craters (crater walls of "
                                  "29-35 degrees, the crater-ice field's), flat or a .npy file of 128 x 128 heights "
                                  "in metres; unset: the world's own (mujoco: procedural, kinematic: flat)",
                                  world=True)
    budget: float = setting(200.0, f"the budget B: m of travel (more than {BUDGET_DIAGONALS} diagonals of the "
                            "domain is warned about), or with --budget-kind energy Wh of the battery (at most "
                            f"{MAX_ENERGY_BUDGET_WH:g} Wh a rover, the Husky's battery)", gt=0)
    budget_kind: str = setting("distance", "what the budget limits: distance (m driven) or energy (Wh each rover "
                               "draws, measured by the MuJoCo physics, predicted by the energy model in the "
                               "kinematic world; per rover: a team needs --budget-sharing per-rover)",
                               choices=BUDGET_KINDS)
    reading_time: float | None = setting(None, "s the rover stands still for each reading; unset: "
                                         f"{READING_DEFAULTS['distance']['reading_time']:g} with a distance budget, "
                                         f"{READING_DEFAULTS['energy']['reading_time']:g} with an energy budget",
                                         ge=0, le=MAX_READING_TIME_S)
    reading_power: float | None = setting(None, "W the sensor draws while reading, on top of the avionics; unset: "
                                          f"{READING_DEFAULTS['distance']['reading_power']:g} with a distance budget, "
                                          f"{READING_DEFAULTS['energy']['reading_power']:g} with an energy budget",
                                          ge=0, le=MAX_READING_POWER_W)
    field: str = setting("default", "a registered field ('default', or a plug-in's), a .json bump file or a "
                         ".npy grid; each side of its domain at least delta, and inside [[0, 20], [0, 20]] m "
                         "for the mujoco world")
    start: tuple[float, float] | None = None  # None: the domain's centre
    max_segment_length: float = setting(5.0, "L_max, cap on the first segment, m", gt=0)
    horizon: int = setting(3, "via-points n", ge=1, le=MAX_HORIZON)
    min_segment_length: float = setting(0.3, "arc floor delta, m", world="min_step_length", gt=0)
    num_initial: int = setting(3, "Sobol seed readings N0", world=True, ge=1, le=MAX_NUM_INITIAL)
    sensor_noise_std: float = setting(0.3, "sigma_n, field units (the field's std is 1): from above the float64 "
                                      "rounding of the readings to sqrt(10) rounded down, the most noise the GP's "
                                      "likelihood holds (a noise variance 10 times its signal's)", flag="--sensor-noise",
                                      world=True, ge=MIN_SENSOR_NOISE, le=MAX_SENSOR_NOISE)
    refit_every: int = setting(5, "refit the GP every k readings", ge=1)
    refit_growth: float = setting(0.0, "refit only once the readings have also grown by this fraction since the "
                                  "last refit: 0.1 refits at about a tenth more readings each time (a geometric "
                                  "schedule, O(log N) refits), 0 every refit-every readings", ge=0, le=10)
    fixed_noise: bool = setting(False, "fix the GP noise to sigma_n^2 instead of fitting it")
    gp_mean: str = setting("constant", "the GP's prior mean: constant (fitted, as BoTorch's SingleTaskGP) or "
                           "zero (the readings' mean)", choices=GP_MEANS)
    gp_fit: str = setting("screened", "the MAP search: screened (fixed starts and the best of 64 screened "
                          "points), fixed (the warm start, the priors' mode and one more) or warm (the warm "
                          "start alone while it is fresh, the screened search where it is stale: "
                          "docs/scaling.md)", choices=GP_FITS)
    gp: str = setting("exact", "the belief: exact (BoTorch's SingleTaskGP) or sparse (FITC on a grid of "
                      "--inducing-points, hyperparameters MAP-fitted on at most 500 of the readings; de and "
                      "coverage only: docs/scaling.md)", choices=GP_BELIEFS)
    inducing_points: int = setting(400, "M, the sparse belief's inducing points: a sqrt(M) x sqrt(M) grid over the "
                                   "domain, a square number from 4 to 2500 (with --gp sparse)", ge=4, le=2500)
    max_slope: float = setting(DEFAULT_MAX_SLOPE_DEG, "the steepest tilt of the rover's footprint a plan may meet "
                               "on the terrain, degrees (pitch along the path and roll across it, every planner; "
                               f"{MAX_SLOPE_LIMIT_DEG:g}: no limit); the default keeps a margin from where the "
                               "MuJoCo Husky slides or stalls (docs/traversability.md)", gt=0, le=MAX_SLOPE_LIMIT_DEG)
    plan_cost: str | None = setting(None, "what the planner divides a plan's EFE by: energy (its predicted Wh: EFE "
                                    "per joule; needs --budget-kind energy) or distance (its metres: EFE per metre, "
                                    "the paper's; with an energy budget it plans the metres the energy left drives "
                                    "on the flat); unset: the budget's kind", choices=PLAN_COSTS)
    search_box: str = setting("feasible", "the optimisers' box per via-point: feasible (the smallest box "
                              "holding every feasible plan) or domain (the whole domain, the paper's literal "
                              "[0, 20]^2)", choices=SEARCH_BOXES)
    y_best: str = setting("reading", "y_best of EFE, aEFE and EI: reading (the best noisy reading) or mean "
                          "(the GP mean's maximum at the readings)", choices=Y_BESTS)
    metric_resolution: int = setting(100, "grid points a side of the map metrics, R (an R x R grid: memory grows as "
                                     "R^2 x the readings, about 2.5 GB at R = 1000 and 100 readings)", flag=None,
                                     ge=2, le=MAX_METRIC_RESOLUTION)
    planning_time: float | None = setting(None, "seconds of planning a cycle, for every planner alike, counted as "
                                          "work (DE's generations, CasADi's starts) at this machine's measured rates; "
                                          f"more than {PLANNING_TIME_WARN_S:g} s is warned about (a mission plans at "
                                          "least budget / max-segment-length cycles), more than "
                                          f"{MAX_PLANNING_TIME_S:g} s refused; unset: each planner's own settings",
                                          gt=0, le=MAX_PLANNING_TIME_S)
    planning_rates: dict = dataclasses.field(default_factory=dict)  # filled in with planning_time
    # Filled in with budget_kind = "energy": the energy model the planner predicts with (and the
    # kinematic world measures with), as planners.energy.EnergyModel.to_dict() writes it.
    energy_model: dict = dataclasses.field(default_factory=dict)
    rovers: int = setting(1, "rovers in the team, sharing one belief and one budget (1 to "
                          f"{MAX_ROVERS}; 1: a lone rover, as before)", ge=1, le=MAX_ROVERS)
    # Given as text 'X,Y;X,Y;...', held (and recorded, and hashed) as numbers: ((x, y), ...) in metres.
    starts: tuple[tuple[float, float], ...] | None = setting(
        None, "the rovers' start positions 'X,Y;X,Y;...' in metres, one a rover, inside the domain and at least "
        f"{SEPARATION} m apart; unset: the domain's centre for one rover, else evenly on a circle of 3 m about it; "
        "one position for one rover is the same run as --start X,Y")
    budget_sharing: str = setting("team", "team: the rovers' distances sum to at most the budget; per-rover: each "
                                  "drives at most budget / rovers", choices=BUDGET_SHARING)
    team_fantasies: str = setting("on", "on: a rover plans with the readings its teammates are driving to as "
                                  "mean-valued fantasies in its belief; plans: with every via-point of their plans "
                                  "(the reading they drive to and those they plan after it); off: without them",
                                  choices=TEAM_FANTASIES)
    objective_params: dict = dataclasses.field(default_factory=dict)
    planner_params: dict = dataclasses.field(default_factory=dict)
    world_params: dict = dataclasses.field(default_factory=dict)
    field_params: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def settings(cls) -> list[tuple[Parameter, str | None]]:
        """The declared settings, each as a :class:`~planners.registry.Parameter` with its CLI
        flag (None: not on the command line)."""
        hints = typing.get_type_hints(cls)
        out = []
        for f in fields(cls):
            if "param" in f.metadata:
                flag = f.metadata["flag"]
                hint, optional = hints[f.name], False
                if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint):
                    (hint,), optional = [a for a in typing.get_args(hint) if a is not type(None)], True
                if hint not in PLAIN_TYPES:  # starts: given as text, held as numbers
                    hint = str
                out.append((Parameter(f.name, hint, f.default, f.metadata["param"], optional),
                            "--" + f.name.replace("_", "-") if flag == "" else flag))
        return out
