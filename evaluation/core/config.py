"""Episode settings: the paper's defaults, validated with one-line errors."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from planners import OBJECTIVES, PLANNERS
from planners.calibration import PlanningRates, planning_rates
from planners.sparse_gp import inducing_side_allowed
from planners.energy import ENERGY_RESERVE
from planners.registry import ComponentError
from rover_env.fields import FieldError
from rover_env.fleet import default_starts, starts_problem
from rover_env.terrain import (TERRAIN_KINDS, TerrainError, check_terrain_spec, domain_fit_problem, start_slope_problem,
                               terrain_heights)

from .components import (FIELDS, WORLDS, build_field, energy_problem, is_field_file, method_names, team_problem,
                         terrain_problem)
from .errors import ConfigError
from .inputs import file_sha256, package_version, parse_starts
from .settings import (BUDGET_DIAGONALS, COMPONENT_PARAMS, ENERGY_DEFAULTS, HASH_CHARS, MAX_ENERGY_BUDGET_WH,
                       PLANNING_TIME_WARN_S, READING_DEFAULTS, SCALING_DEFAULTS, TEAM_DEFAULTS, EpisodeSettings,
                       _world_settings)


@dataclass(frozen=True)
class EpisodeConfig(EpisodeSettings):
    """Everything that determines an episode (with the seed, its results are bit-for-bit fixed).

    Distances in metres, the sensor noise in field units. The settings, declared in
    :class:`~evaluation.core.settings.EpisodeSettings` with
    :func:`~evaluation.core.settings.setting`, are the command line's flags and the experiment files' keys, and are
    checked by :meth:`validate` from that declaration. The components (objective, planner,
    world, field) are registered names; their parameters are ``*_params`` (the defaults filled
    in by :meth:`resolved`). ``objective`` is None for a planner that scores no objective.
    """

    def __post_init__(self):
        # One identity per run: the team's starts as numbers however they were written
        # ("4,4;16,16", "4.0,4.0;16.0,16.0", " 4 , 4 ; 16 , 16 " alike), and a lone rover's one
        # position as ``start``, the run --start X,Y describes. Malformed starts are kept as given,
        # for validate() to refuse in one line. Likewise a metre setting written as an integer (an
        # experiment file's budget = 20) is the run --budget 20 describes.
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _FLOAT_SETTINGS and isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, f.name, float(value))
        if isinstance(self.start, (list, tuple)) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.start):
            object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        if self.starts is None:
            return
        try:
            starts = tuple((float(x), float(y)) for x, y in parse_starts(self.starts).tolist())
        except ConfigError:
            return
        if self.rovers == 1 and len(starts) == 1 and self.start is None and not isinstance(self.rovers, bool):
            object.__setattr__(self, "start", starts[0])
            starts = None
        object.__setattr__(self, "starts", starts)

    def __hash__(self) -> int:  # the params are dicts: hash the canonical JSON
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    def resolved(self) -> "EpisodeConfig":
        """This config with its components checked and their parameters complete (defaults
        filled in); a method name given as ``objective`` (``coverage``) becomes its planner.
        ConfigError on an unknown component or parameter."""
        try:
            objective, planner = self.objective, self.planner
            if objective is not None and objective not in OBJECTIVES and objective in PLANNERS \
                    and not PLANNERS.get(objective).spec.needs_objective:
                objective, planner = None, objective  # the method alias: --objective coverage
            planner_component = PLANNERS.get(planner)
            if not planner_component.spec.needs_objective:
                if self.objective_params:
                    raise ConfigError(f"planner {planner} scores no objective, so objective parameters "
                                      f"{sorted(self.objective_params)} have no meaning here")
                objective = None
            elif objective is None:
                raise ConfigError(f"planner {planner} needs an objective; allowed: {', '.join(OBJECTIVES.names())}")
            elif objective not in OBJECTIVES:
                raise ConfigError(f"unknown objective {objective!r}; allowed: {', '.join(method_names())}")
            values = {"objective": objective, "planner": planner,
                      "objective_params": {} if objective is None else OBJECTIVES.get(objective).resolve(self.objective_params),
                      "planner_params": planner_component.resolve(self.planner_params),
                      "world_params": WORLDS.get(self.world).resolve(self.world_params)}
            values.update(self._planning_work(planner, values["planner_params"]))
            values.update(self._energy_settings())
            if self.terrain is None:
                values["terrain"] = WORLDS.get(self.world).spec.default_terrain
            if self.plan_cost is None:
                values["plan_cost"] = self.budget_kind
            if is_field_file(self.field):
                if self.field_params:
                    raise ConfigError(f"field {self.field}: a field file takes no parameters, got {sorted(self.field_params)}")
                values["field_params"] = {}
            elif isinstance(self.field, str):
                values["field_params"] = FIELDS.get(self.field).resolve(self.field_params)
        except ComponentError as err:
            raise ConfigError(str(err)) from None
        return dataclasses.replace(self, **values)

    def _energy_settings(self) -> dict:
        """The reading's effective ``reading_time`` and ``reading_power`` (unset: their
        :data:`READING_DEFAULTS` for the budget's kind) and, with an energy budget, the
        ``energy_model``: a recorded config's coefficients are kept, else this machine's
        (:func:`evaluation.core.energy.calibrated_coefficients`), and its reading energy is the
        reading's (:func:`evaluation.core.energy.reading_energy`). A value that is not allowed
        is left as it is, for :meth:`validate` to refuse in one line."""
        kind = self.budget_kind if self.budget_kind in READING_DEFAULTS else "distance"
        values = {name: default if getattr(self, name) is None else getattr(self, name)
                  for name, default in READING_DEFAULTS[kind].items()}
        if self.budget_kind != "energy":
            if self.energy_model:
                raise ConfigError("energy_model is the model of an energy budget's planner; with budget_kind "
                                  f"{self.budget_kind!r} nothing would use it (leave it out, or give budget_kind "
                                  "= \"energy\")")
            return values
        if not all(_is_finite_number(values[name]) and values[name] >= 0 for name in READING_DEFAULTS[kind]):
            return values
        from planners.energy import EnergyModel

        from .energy import calibrated_coefficients, energy_model

        if self.energy_model:
            try:
                coefficients = EnergyModel.from_dict(self.energy_model).coefficients
            except (ValueError, TypeError) as err:
                raise ConfigError(f"energy_model (a recorded run's energy model): {err}") from None
        else:
            coefficients, _ = calibrated_coefficients()
        model = energy_model(coefficients, values["reading_time"], values["reading_power"])
        return {**values, "energy_model": model.to_dict()}

    def energy(self):
        """The :class:`planners.energy.EnergyModel` of an energy budget's (resolved) config, or
        None with a distance budget."""
        if self.budget_kind != "energy":
            return None
        from planners.energy import EnergyModel

        return EnergyModel.from_dict(self.resolved().energy_model)

    def energy_settings(self) -> dict:
        """The energy settings by the keywords a world's factory takes them as
        (:data:`rover_env.contract.ENERGY_KEYWORDS`): the energy model (an EnergyModel, None with a distance
        budget), the reading's time (s) and power (W), of the resolved config."""
        config = self.resolved()
        return {"energy_model": config.energy(), "reading_time": config.reading_time,
                "reading_power": config.reading_power}

    def _planning_work(self, planner: str, params: dict) -> dict:
        """``planning_time`` as the planner's parameters, at this machine's rates (recorded in
        ``planning_rates``; those of a recorded config are kept, so it resolves alike anywhere)."""
        spec = PLANNERS.get(planner).spec
        if self.planning_time is None or not spec.needs_objective:
            return {"planning_rates": {}}  # a planner that scores nothing takes no time to plan
        rule = spec.planning_params
        if rule is None:
            raise ConfigError(f"planner {planner} declares no planning-time rule (its spec's planning_params); "
                              "leave --planning-time out")
        if not (isinstance(self.planning_time, (int, float)) and not isinstance(self.planning_time, bool)
                and math.isfinite(self.planning_time) and self.planning_time > 0):
            raise ConfigError(f"planning_time must be a finite number > 0, got {self.planning_time!r}")
        if self.planning_rates:
            from planners.calibration import rates_problem

            problem = rates_problem(self.planning_rates)
            if problem is not None:
                raise ConfigError(f"planning_rates (a recorded run's rates): {problem}")
        rates = PlanningRates(**self.planning_rates) if self.planning_rates else planning_rates(self.horizon)
        # The rule reads the planner's other parameters at their given or default values, never
        # its own earlier output (a resolved config resolves to itself).
        try:
            ruled = rule(float(self.planning_time), self.horizon, rates, params).keys()
            given = {k: v for k, v in self.planner_params.items() if k not in ruled}
            work = rule(float(self.planning_time), self.horizon, rates, PLANNERS.get(planner).resolve(given))
        except ValueError as err:
            raise ConfigError(f"--planning-time with planner {planner}: {err}") from None
        clash = sorted(k for k in work if k in self.planner_params and self.planner_params[k] != work[k])
        if clash:
            raise ConfigError(f"--planning-time sets {', '.join(clash)} of planner {planner}; give one or the other")
        try:  # the work must be within the planner's bounds too (CasADi's starts: memory)
            PLANNERS.get(planner).resolve({**params, **work})
        except ComponentError as err:
            raise ConfigError(f"--planning-time {self.planning_time:g} s buys more work than planner {planner} "
                              f"allows at this machine's rates: {err}") from None
        return {"planner_params": {**params, **work}, "planning_rates": dataclasses.asdict(rates)}

    def validate(self) -> "EpisodeConfig":
        """The :meth:`resolved` config, or ConfigError on the first bad setting."""
        for parameter, _ in self.settings():
            if parameter.name == "starts":  # numbers by now, or refused by _check_team in one line
                continue
            try:
                parameter.check(getattr(self, parameter.name))
            except ComponentError as err:
                raise ConfigError(str(err)) from None
        config = self.resolved()
        if not isinstance(config.terrain, str) or (config.terrain not in TERRAIN_KINDS
                                                    and not config.terrain.endswith(".npy")):
            raise ConfigError(f"terrain must be {', '.join(TERRAIN_KINDS)} or a .npy file, got {config.terrain!r}")
        if config.terrain != WORLDS.get(config.world).spec.default_terrain:
            problem = terrain_problem(config.world)
            if problem is not None:
                raise ConfigError(problem)
        if config.plan_cost == "energy" and config.budget_kind != "energy":
            raise ConfigError("--plan-cost energy divides EFE by a plan's predicted Wh, which only an energy budget "
                              "has; give --budget-kind energy, or --plan-cost distance")
        if config.gp not in PLANNERS.get(config.planner).spec.beliefs:
            raise ConfigError(f"--gp {config.gp} with planner {config.planner}: it plans on the "
                              f"{' or '.join(PLANNERS.get(config.planner).spec.beliefs)} belief only (it reads "
                              "that posterior's arrays, as the CasADi NLP the exact GP's Cholesky factor); use "
                              "--planner de, or --gp exact")
        if config.gp == "sparse" and not inducing_side_allowed(config.inducing_points):
            raise ConfigError(f"--inducing-points {config.inducing_points}: the sparse belief's grid needs a square "
                              "number (side x side, 2 to 50 a side: 4, 9, ..., 400, ..., 2500)")
        if PLANNERS.get(config.planner).spec.needs_symbolic:
            from planners.casadi_planner import symbolic_objective_problem

            problem = symbolic_objective_problem(OBJECTIVES.get(config.objective).factory)
            if problem is not None:
                raise ConfigError(f"planner {config.planner}: {problem}")
        if config.start is not None and (
            len(config.start) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in config.start)
        ):
            raise ConfigError(f"start must be two finite numbers X,Y in metres, got {config.start}")
        config._check_team()
        config._check_budget()
        return config

    def _check_budget(self) -> None:
        """The budget in its kind's unit: a distance budget at least delta m; an energy budget
        a rover's own (a team shares no battery), within the Husky's battery
        (:data:`MAX_ENERGY_BUDGET_WH` a rover) and at least what a rover can plan with
        (:meth:`least_energy_share`: the world's reserve and the cheapest plan). Energy settings
        (an energy budget, a reading that takes time or power) only for a world whose factory
        takes them (:func:`energy_problem`)."""
        if self.budget_kind == "energy" or self.reading_time > 0 or self.reading_power > 0:
            problem = energy_problem(self.world)
            if problem is not None:
                raise ConfigError(problem)
        if self.budget_kind == "distance":
            if self.budget < self.min_segment_length:
                raise ConfigError(f"budget {self.budget} m is shorter than the arc floor delta = "
                                  f"{self.min_segment_length} m: no step fits in it")
            return
        if self.rovers > 1 and self.budget_sharing == "team":
            raise ConfigError("--budget-kind energy with --budget-sharing team: batteries are not shared; use "
                              f"--budget-sharing per-rover (each of the {self.rovers} rovers then has budget / "
                              f"{self.rovers} Wh)")
        share = self.budget / self.rovers
        given = f"budget {self.budget:.12g} Wh" + (f" ({share:.12g} Wh a rover)" if self.rovers > 1 else "")
        if share > MAX_ENERGY_BUDGET_WH:
            most = f"; give at most {MAX_ENERGY_BUDGET_WH * self.rovers:g} Wh for {self.rovers} rovers" \
                if self.rovers > 1 else ""
            raise ConfigError(f"{given} is more than the Husky's battery holds ({MAX_ENERGY_BUDGET_WH:g} Wh: "
                              f"24 V, 20 Ah){most}")
        least, reserve, plan = self.least_energy_share()
        if share < least:
            reading = f"a {self.reading_time:g} s reading" if self.reading_time > 0 else "no reading"
            kept = (f"the {self.world} world's reserve, {reserve:.3g} Wh (a brake from its top speed and {reading}), "
                    "and " if reserve > 0 else f"(the {self.world} world keeps no reserve) ")
            raise ConfigError(
                f"{given} is less than the least a rover can plan with, {least:.3g} Wh: {kept}the cheapest plan, "
                f"{plan:.3g} Wh (a straight delta = {self.min_segment_length:g} m first segment and "
                f"{self.horizon - 1} more that go nowhere, each with its stop and reading, and the planner's "
                f"{ENERGY_RESERVE:.0%} margin): no plan fits in it")

    def least_energy_share(self) -> tuple[float, float, float]:
        """``(least, reserve, plan)`` Wh of an energy budget's share: the world's reserve
        (its spec's ``energy_reserve``) and the cheapest plan
        (:meth:`~planners.energy.EnergyModel.least_plan`), and their sum, the least share with
        which a rover plans at all (the mission's retirement rule, before its first plan)."""
        spec = WORLDS.get(self.world).spec
        reserve = 0.0 if spec.energy_reserve is None else float(spec.energy_reserve(self.reading_time, self.reading_power))
        plan = self.energy().least_plan(self.min_segment_length, self.horizon)
        return reserve + plan, reserve, plan

    def _check_team(self) -> None:
        """The team settings that need no field: a start count equal to the rovers, settings
        that mean something only for a team, planners and worlds that can run one."""
        if self.rovers > 1 and self.start is not None:  # else a team would record a start it never used
            raise ConfigError("--start is for one rover; give a team's starts with --starts")
        if self.starts is not None:
            starts = parse_starts(self.starts)
            if len(starts) != self.rovers:
                raise ConfigError(f"--starts gives {len(starts)} position{'s' if len(starts) != 1 else ''} for "
                                  f"{self.rovers} rover{'s' if self.rovers != 1 else ''}; give one a rover")
            if self.rovers == 1 and self.start is not None:
                raise ConfigError("give the start once: --start or --starts, not both")
        if self.rovers == 1:
            for name, default in TEAM_DEFAULTS.items():
                if name != "starts" and getattr(self, name) != default:
                    raise ConfigError(f"--{name.replace('_', '-')} is a team setting; it needs --rovers 2 or more")
            return
        if not PLANNERS.get(self.planner).spec.needs_objective:
            raise ConfigError(f"planner {self.planner} follows its own route and plans alone; use --rovers 1")
        problem = team_problem(self.world, self.rovers)
        if problem is not None:
            raise ConfigError(problem)

    def team_starts(self, domain: np.ndarray) -> np.ndarray:
        """``(K, 2)`` the rovers' start positions, m (``starts``, or the default spread), checked
        against ``domain``: ConfigError if one is outside it or two are closer than the
        separation."""
        starts = parse_starts(self.starts) if self.starts is not None else default_starts(domain, self.rovers)
        if self.rovers == 1 and self.starts is None and self.start is not None:
            starts = np.asarray(self.start, dtype=float)[None]
        problem = starts_problem(starts, domain)
        if problem is not None:
            raise ConfigError(f"--starts: {problem}")
        return starts

    def world_settings(self) -> dict:
        """The settings the world consumes (declared with ``world``), by the keywords its
        factory takes them as: ``{"num_initial": 3, "min_step_length": 0.3, ...}``."""
        return {keyword: getattr(self, name) for keyword, name in _world_settings()}

    def validate_with_field(self) -> "EpisodeConfig":
        """:meth:`validate`, then build the field (FieldError if bad) and the terrain
        (ConfigError if bad), and check the start is inside the field's domain and, on a terrain
        file, on ground the rover can stand on (:func:`rover_env.terrain.start_slope_problem`)."""
        self = self.validate()
        field = build_field(self.field, self.field_params)
        try:
            check_terrain_spec(self.terrain)
        except TerrainError as err:
            raise ConfigError(str(err)) from None
        if self.start is not None and not field.contains(np.asarray(self.start)):
            raise ConfigError(
                f"start {list(self.start)} is outside the field's domain {field.domain.tolist()} m"
            )
        starts = (self.team_starts(field.domain) if self.rovers > 1 or self.starts is not None
                  else np.asarray([field.domain.mean(axis=1) if self.start is None else self.start], dtype=float))
        if self.terrain not in ("procedural", "flat"):  # craters or a file: the dunes are at most 12 degrees
            heights = terrain_heights(self.terrain, np.random.RandomState(0))  # craters or a file: no draw
            for k, start in enumerate(starts):
                problem = start_slope_problem(heights, start, "the start" if len(starts) == 1 else f"rover {k + 1}'s start")
                if problem is not None:
                    raise ConfigError(f"terrain {self.terrain}: {problem}")
        sides = np.diff(field.domain, axis=1).ravel()
        if sides.min() < self.min_segment_length:
            raise ConfigError(f"the field's domain {field.domain.tolist()} m has a side shorter than the arc "
                              f"floor delta = {self.min_segment_length} m: no useful step fits in it")
        domain_problem = WORLDS.get(self.world).spec.domain_problem
        problem = None if domain_problem is None else domain_problem(field.domain)
        terrain = self.resolved().terrain
        if problem is None and terrain != "flat" and WORLDS.get(self.world).spec.terrain:
            problem = domain_fit_problem(field.domain, terrain)
        if problem is not None:
            raise ConfigError(problem)
        return self

    def warnings(self) -> list[str]:
        """One-line warnings about settings that are allowed but probably not meant (a budget
        of more than :data:`BUDGET_DIAGONALS` diagonals of the field's domain, a planning time of
        more than :data:`PLANNING_TIME_WARN_S` a cycle). An energy budget's travel is what its
        energy drives on the flat in straight ``L_max`` steps, each with its reading, by the
        energy model."""
        domain = build_field(self.field, self.field_params).domain
        diagonal = float(np.hypot(*np.diff(domain, axis=1).ravel()))
        out = []
        # An energy budget's travel: what its energy drives on the flat in straight L_max steps,
        # each with its start, stop and reading, by the energy model.
        travel = self.budget if self.budget_kind == "distance" else \
            self.budget / self.energy().floor(self.max_segment_length) * self.max_segment_length
        if travel > BUDGET_DIAGONALS * diagonal:
            given = f"{self.budget:g} m" if self.budget_kind == "distance" else \
                f"{self.budget:g} Wh (about {travel:.0f} m of driving, by the energy model)"
            out.append(f"budget {given} is more than {BUDGET_DIAGONALS} diagonals of the field's domain "
                       f"({BUDGET_DIAGONALS * diagonal:.0f} m): the GP grows with every reading, so such a "
                       "run may take hours")
        if self.planning_time is not None and self.planning_time > PLANNING_TIME_WARN_S \
                and PLANNERS.get(self.planner).spec.needs_objective:
            cycles = max(1, math.ceil(travel / self.max_segment_length))
            out.append(f"planning time {self.planning_time:g} s a cycle is more than {PLANNING_TIME_WARN_S:g} s: "
                       f"the mission plans at least {cycles} cycles (budget / max-segment-length), so it takes "
                       f"at least {_duration(cycles * self.planning_time)}")
        return out

    def identity(self) -> dict:
        """Everything that determines this run's results: every setting, the field and terrain
        files by the sha256 of their contents (not their paths), the package version, and for a
        run that uses plug-in components, each one's distribution and version
        (:meth:`plugin_versions`; absent for built-in runs, whose hashes stay as they were)."""
        config = self.resolved()
        data = config.to_dict()
        if is_field_file(data["field"]):
            data["field"] = {"sha256": file_sha256(data["field"], "field", FieldError)}
        if data["terrain"] not in TERRAIN_KINDS:
            data["terrain"] = {"sha256": file_sha256(data["terrain"], "terrain", ConfigError)}
        identity = {"config": data, "version": package_version()}
        plugins = config.plugin_versions()
        if plugins:
            identity["plugins"] = plugins
        return identity

    def plugin_versions(self) -> dict[str, str]:
        """``"KIND NAME" -> "DISTRIBUTION VERSION"`` for each plug-in component (one registered
        through an entry point) this config uses, e.g. ``{"objective greedy": "rover-ipp-example
        0.1"}``: a changed plug-in changes the run hash, so a sweep redoes its runs."""
        out = {}
        for kind, registry in COMPONENT_PARAMS.values():
            name = getattr(self, kind)
            if name is None or (kind == "field" and is_field_file(name)):
                continue
            distribution = registry.get(name).distribution
            if distribution is not None:
                out[f"{kind} {name}"] = " ".join(distribution)
        return out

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
        for name in (*COMPONENT_PARAMS, "planning_rates"):
            data[name] = dict(getattr(self, name))
        data["start"] = None if self.start is None else list(self.start)
        if isinstance(self.starts, tuple):
            data["starts"] = [list(pair) for pair in self.starts]
        if self.rovers == 1:  # a lone rover's record (and hash) is what it was before teams
            for name, default in TEAM_DEFAULTS.items():
                if data[name] == default:
                    del data[name]
        if self.budget_kind == "distance":  # and a distance run's what it was before energy budgets
            for name, default in ENERGY_DEFAULTS.items():
                if data[name] is None or data[name] == default:
                    del data[name]
        if self.gp == "exact":
            del data["inducing_points"]
        for name, default in SCALING_DEFAULTS.items():
            if data[name] == default:
                del data[name]
        return data

    @classmethod
    def from_dict(cls, data: dict) -> "EpisodeConfig":
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        if values.get("start") is not None:
            values["start"] = tuple(values["start"])
        for name in COMPONENT_PARAMS:
            if name in values and not isinstance(values[name], dict):
                raise ConfigError(f"{name} must be a table of NAME = VALUE, got {values[name]!r}")
        return cls(**values)

    @property
    def run_name(self) -> str:
        """``<objective>_<planner>_<world>_seed<S>`` (``<planner>_<world>_seed<S>`` for a planner
        that scores no objective); a terrain other than the world's own is named after the
        world (``mujoco-flat``, ``kinematic-craters``, ``mujoco-<file stem>``), a team after its
        size (``kinematic-8rovers``), the sparse belief after the planner (``de-sparse400``)."""
        world, config = self.world, self.resolved()
        if config.terrain != WORLDS.get(self.world).spec.default_terrain:
            world += "-" + Path(config.terrain).stem.replace("_", "-")
        if self.rovers > 1:
            world += f"-{self.rovers}rovers"
        head = f"{config.objective}_{config.planner}" if config.objective else config.planner
        if config.gp == "sparse":
            head += f"-sparse{config.inducing_points}"
        return f"{head}_{world}_seed{self.seed:03d}"


def _is_finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _duration(seconds: float) -> str:
    """``seconds`` in words: ``7 min``, ``2.5 h``."""
    return f"{seconds / 60:.0f} min" if seconds < 3600 else f"{seconds / 3600:.1f} h"


_FLOAT_SETTINGS = {p.name for p, _ in EpisodeConfig.settings() if p.type is float}
