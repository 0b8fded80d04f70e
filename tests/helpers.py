"""Shared test helpers."""

import math
import os

import dm_env


def without_timings(data):
    """``data`` with every key ending in ``_s`` (wall-clock seconds) removed, recursively."""
    if isinstance(data, dict):
        return {k: without_timings(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [without_timings(v) for v in data]
    return data


EXACT_REPRODUCTION_VARIABLE = "ROVER_IPP_EXACT_REPRODUCTION"
"""Set to ``1`` and :func:`assert_reproduces` compares floats bit for bit: the machine that
recorded the result files (``tests/data``) reproduces them exactly and checks so; CI does not."""

POSITION_TOLERANCE_M = 1e-9
"""Absolute tolerance of a rerun's positions, distances and readings, and of any float not below
a key of :data:`RELATIVE_TOLERANCES`, when the rover drives the kinematic world on DE plans.
These come from the same arithmetic on every machine of this kind but for its BLAS and libm
kernels: on an AMD EPYC (family 25), against the recording machine, the readings differ by at
most 8.9e-16 and the positions not at all. So 1e-9 is last bits with a margin of a million,
while any other decision (another plan winning, another corner) moves readings by centimetres
to metres."""

CASADI_POSITION_TOLERANCE_M = 1e-8
""":data:`POSITION_TOLERANCE_M` for missions planned by a CasADi planner (``casadi``,
``de+casadi``). Their plans are IPOPT iterates (4 iterations a start, not converged optima),
whose linear solves (on BLAS) pass their last bits on from step to step. Measured on the EPYC:
up to 1.5e-9 m in the plans' via points, 1.2e-9 m in the reading positions and 6.2e-10 in the
readings (reference ``ei_casadi_kinematic_seed003``). 1e-8 m keeps a margin of 6 over that and
is still far below any different decision."""

MUJOCO_POSITION_TOLERANCE_M = 1e-5
""":data:`POSITION_TOLERANCE_M` for missions driven in the MuJoCo world, where the physics' own
last bits grow in the closed loop. On the EPYC the settled start pose differs by 2e-14 m, the
first reading's position after a drive by 3e-11 m, and after the first GP refit (L-BFGS, whose
stopping point moves with its inputs) the plans and readings by 1e-8, which the controller
drives on. Measured over whole missions (both ``aefe_de_mujoco_seed000``): reading positions
3.2e-7 m, readings 2.1e-7, tracking errors and step lengths 2.4e-7 m. 10 micrometres keeps a
margin of 30 over that; a MuJoCo mission that decides otherwise
(``12_coverage_de_mujoco-flat_seed003``'s mirror-image route) is metres off."""

RELATIVE_TOLERANCE = 1e-6
"""Relative tolerance of the metrics (RMSE, regret, distance driven at each reading) and of the
MuJoCo drive's summary (slip, distance from the rim): quantities of no fixed scale computed from
a whole belief or a whole drive. Their worst relative deviations on the EPYC: RMSE 3.4e-7 (EI
on CasADi, reference ``ei_casadi_kinematic_seed003``), rim distance 1.1e-7 (MuJoCo)."""

FIT_RELATIVE_TOLERANCE = 1e-5
"""Relative tolerance of what a GP fit found and what is scored with it: hyperparameters,
losses and means (``final_gp``, each plan's ``refit``) and each plan's objective ``score``.
L-BFGS stops where its gradient test passes, which moves with the last bits of its inputs:
refits' constant means differ by 1.4e-7, the fixed MAP fit's noise variance by 2.8e-7 (VAR
seed 1), and a plan scored with such a belief by up to 9.3e-7 of its score (EFE seed 4, plan
19: 1.8e-7 of 0.19), too close to 1e-6 to call that a tolerance. A plan's decision is its via
points, compared to the positions' tolerance; the score is its diagnostic."""

RELATIVE_TOLERANCES = {"metrics": RELATIVE_TOLERANCE, "physics": RELATIVE_TOLERANCE,
                       "final_gp": FIT_RELATIVE_TOLERANCE, "refit": FIT_RELATIVE_TOLERANCE,
                       "score": FIT_RELATIVE_TOLERANCE}
"""Keys whose floats, at any depth below them, are compared to a relative tolerance (and also
allowed the mission's absolute one, for values near zero: an EI score of 1e-6 deviates by 4e-5
of itself on CasADi, an absolute 2.5e-11); every other float to the absolute tolerance."""


def position_tolerance(config) -> float:
    """The absolute tolerance (metres, and reading units) of ``config``'s mission when rerun:
    :data:`POSITION_TOLERANCE_M`, or the looser one its world or planner was measured to need."""
    if config.world == "mujoco":
        return MUJOCO_POSITION_TOLERANCE_M
    if "casadi" in config.planner:
        return CASADI_POSITION_TOLERANCE_M
    return POSITION_TOLERANCE_M


def exact_reproduction_required() -> bool:
    """Whether :data:`EXACT_REPRODUCTION_VARIABLE` asks for bit-for-bit comparisons."""
    return os.environ.get(EXACT_REPRODUCTION_VARIABLE, "") == "1"


WHERE_MADE_KEYS = ("provenance",)
"""Keys, at any depth, that say where and with what a result was made (the CPU, the BLAS, the
library versions): they exist to differ between machines, so a rerun never compares them."""


def what_was_decided(result: dict) -> dict:
    """``result`` (parsed JSON) without what says where, when and by which release it was made:
    its :data:`WHERE_MADE_KEYS`, its wall times (keys ending in ``_s``), the package version
    in its identity and the run hash computed from that identity (a release changes the hash
    of every run, not what a run decides). What is left is what the run decided and measured."""

    def strip(data):
        if isinstance(data, dict):
            return {k: strip(v) for k, v in data.items() if k not in WHERE_MADE_KEYS and not k.endswith("_s")}
        if isinstance(data, list):
            return [strip(v) for v in data]
        return data

    kept = strip(result)
    if isinstance(kept, dict):
        kept.pop("run_hash", None)
        if isinstance(kept.get("identity"), dict):
            kept["identity"] = {k: v for k, v in kept["identity"].items() if k != "version"}
    return kept


def reproduction_differences(result, recorded, *, absolute: float = POSITION_TOLERANCE_M,
                             relative_tolerances=RELATIVE_TOLERANCES, exact: bool | None = None,
                             new_keys_allowed: bool = True, path: str = "") -> list[str]:
    """Where ``result`` does not reproduce ``recorded`` (both parsed JSON, timings removed), in
    the recorded file's order, one line each, e.g. ``"plans[12].via_points[3][0]: 6.53 vs
    recorded 13.47 (off by 6.94, tolerance absolute 1e-09)"``.

    Where the two were made is never compared (:func:`what_was_decided` strips both first: the
    provenance, the wall times, the release in the identity and its run hash). Only the keys
    ``recorded`` holds are compared (recursively), unless
    ``new_keys_allowed`` is false: then a dict holding a key the recorded one lacks differs too.
    Strings, bools, None, ints, list lengths and dict keys must be equal. A float must be within
    ``absolute`` of the recorded one, or, below a key of ``relative_tolerances``, within that
    key's fraction of it (or ``absolute``, whichever is larger). With ``exact`` (by default, when
    :func:`exact_reproduction_required`) floats must be equal bit for bit.
    """
    exact = exact_reproduction_required() if exact is None else exact
    differences: list[str] = []

    def compare(mine, theirs, where: str, relative: float | None):
        named = where or "the result"
        if isinstance(theirs, dict):
            if not isinstance(mine, dict):
                differences.append(f"{named}: {_short(mine)} vs recorded {_short(theirs)}")
                return
            if missing := [k for k in theirs if k not in mine]:
                differences.append(f"{named}: keys no longer written: {missing}")
            if not new_keys_allowed and (new := [k for k in mine if k not in theirs]):
                differences.append(f"{named}: keys not recorded: {new}")
            for key in theirs:
                if key in mine:
                    compare(mine[key], theirs[key], f"{where}.{key}" if where else key,
                            relative_tolerances.get(key, relative))
        elif isinstance(theirs, list):
            if not isinstance(mine, list):
                differences.append(f"{named}: {_short(mine)} vs recorded {_short(theirs)}")
                return
            if len(mine) != len(theirs):
                differences.append(f"{named}: {len(mine)} entries vs recorded {len(theirs)}")
            for index, (m, t) in enumerate(zip(mine, theirs)):
                compare(m, t, f"{where}[{index}]", relative)
        elif isinstance(theirs, float) and isinstance(mine, (int, float)) and not isinstance(mine, bool):
            if why := _float_difference(float(mine), theirs, absolute, relative, exact):
                differences.append(f"{named}: {mine!r} vs recorded {theirs!r} ({why})")
        elif type(mine) is not type(theirs) or mine != theirs:
            differences.append(f"{named}: {_short(mine)} vs recorded {_short(theirs)}")

    compare(what_was_decided(result), what_was_decided(recorded), path, None)
    if isinstance(recorded, dict) and isinstance(result, dict) and "run_hash" in recorded and "run_hash" in result:
        # the run hash is compared as the hash of the recorded identity at today's release
        from evaluation.core.config import EpisodeConfig

        todays = {**recorded["identity"], "version": result["identity"]["version"]}
        if EpisodeConfig.hash_of(todays) != result["run_hash"]:
            differences.append(f"{path + '.' if path else ''}run_hash: {result['run_hash']} vs the recorded "
                               f"identity's at this release, {EpisodeConfig.hash_of(todays)}")
    return differences


def assert_reproduces(result, recorded, **settings) -> None:
    """Fail, naming the first differing path, unless ``result`` reproduces ``recorded`` (as
    :func:`reproduction_differences` compares them, with the same keyword ``settings``)."""
    differences = reproduction_differences(result, recorded, **settings)
    if differences:
        more = "" if len(differences) == 1 else (f"\n({len(differences)} differences in all; the next ones:\n  "
                                                 + "\n  ".join(differences[1:6]) + ")")
        raise AssertionError(f"the result does not reproduce the recorded one: {differences[0]}{more}")


def _float_difference(value: float, recorded: float, absolute: float, relative: float | None, exact: bool) -> str:
    """Why ``value`` does not reproduce ``recorded``, or ``""`` if it does."""
    if value == recorded or (math.isnan(value) and math.isnan(recorded)):
        return ""
    deviation = abs(value - recorded)
    if exact:
        return f"off by {deviation:.3g}: not bit for bit, as an exact comparison asks"
    allowed = absolute if relative is None else max(absolute, relative * max(abs(value), abs(recorded)))
    if deviation <= allowed:  # never for a NaN or infinite deviation
        return ""
    tolerance = (f"absolute {absolute:g}" if relative is None
                 else f"relative {relative:g}, at least absolute {absolute:g}")
    return f"off by {deviation:.3g}, tolerance {tolerance}"


def _short(value) -> str:
    """``value`` for a message: scalars in full, containers by their kind and size."""
    if isinstance(value, dict):
        return f"a dict of {len(value)} keys"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return repr(value)


class ReachesEndOfEpisode:
    """Mixin for ``dm_env.test_utils.EnvironmentTestMixin`` tests: the action sequence must
    reach LAST, and the step after it must be FIRST (so the contract is really exercised)."""

    def test_action_sequence_reaches_the_end_of_an_episode(self):
        self.environment.reset()
        kinds = [self.environment.step(a).step_type for a in self.make_action_sequence()]
        self.assertIn(dm_env.StepType.LAST, kinds)
        self.assertIs(kinds[kinds.index(dm_env.StepType.LAST) + 1], dm_env.StepType.FIRST)


def kill_the_worker_on_seed_zero(config_dict):
    """A sweep task that kills its own worker process for seed 0, else runs the episode."""
    if config_dict["seed"] == 0:
        os._exit(1)
    from evaluation.runs.sweep import run_config

    return run_config(config_dict)


def kill_the_worker_on_a_killer_field(config_dict):
    """A sweep task that kills its worker for a run on a field file named ``killer*``, else runs it."""
    if "killer" in str(config_dict["field"]):
        os._exit(1)
    from evaluation.runs.sweep import run_config

    return run_config(config_dict)


def seed_back(config_dict):
    """A sweep task that returns at once: the seed it was given (for the pool's own bookkeeping)."""
    return {"status": "completed", "seed": config_dict["seed"]}


def kill_the_worker_always(config_dict):
    """A sweep task that kills its worker process before any run can finish."""
    os._exit(1)


def without_hash(stem: str) -> str:
    """A result file's stem without its ``_<run hash>`` suffix: the readable run name."""
    import re

    return re.sub(r"_[0-9a-f]{10}$", "", stem)


def run_names(directory) -> list[str]:
    """Sorted run names of the result files (``*.json``, temp files aside) in ``directory``."""
    from pathlib import Path

    from evaluation.runs.results_io import TEMP_MARKER

    return sorted(without_hash(p.stem) for p in Path(directory).glob("*.json") if TEMP_MARKER not in p.name)


def result_file(directory, run_name: str):
    """The one result file of ``run_name`` in ``directory``."""
    from pathlib import Path

    matches = [p for p in Path(directory).glob(f"{run_name}_*.json") if without_hash(p.stem) == run_name]
    assert len(matches) == 1, f"{len(matches)} files for {run_name} in {directory}"
    return matches[0]


MOVED_TO_PLANNER_PARAMS = {"de_maxiter": "maxiter", "de_popsize": "popsize"}


def todays_config(old: dict):
    """The config of a result recorded before the plug-in API, in today's layout: DE's
    ``de_maxiter`` / ``de_popsize`` are the de planner's parameters, Coverage is the coverage
    planner (``objective`` None), and the CasADi planners ran IPOPT, 4 iterations a start
    (today's defaults are the Newton solver, 2 Hessians)."""
    from evaluation.core.config import EpisodeConfig

    old = dict(old)
    planner_params = {MOVED_TO_PLANNER_PARAMS[k]: old.pop(k) for k in list(old) if k in MOVED_TO_PLANNER_PARAMS}
    if old["objective"] == "coverage":
        old["objective"], old["planner"], planner_params = None, "coverage", {}
    elif old["planner"] != "de":  # DE's settings were recorded for every planner, used by DE only
        planner_params = {"solver": "ipopt", "max_iter": 4} if "casadi" in old["planner"] else {}
    return EpisodeConfig.from_dict({**old, "planner_params": planner_params})


def todays_config_dict(old: dict) -> dict:
    """``old``'s keys that exist today, with the values today's results write for them."""
    out = {k: v for k, v in old.items() if k not in MOVED_TO_PLANNER_PARAMS}
    if out["objective"] == "coverage":
        out.update(objective=None, planner="coverage")
    return out


def installed_plugin(site, module: str, source: str, distribution: str, version: str, entry_points: str):
    """A plug-in distribution "installed" in the folder ``site`` (put it on ``PYTHONPATH``):
    ``module.py`` holding ``source``, and a ``module-version.dist-info`` naming
    ``distribution`` whose ``entry_points.txt`` is ``entry_points``. Returns ``site``."""
    (site / f"{module}.py").write_text(source)
    info = site / f"{module}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(entry_points)
    return site


def score_gradient(scorer, plan, h: float = 1e-6):
    """``(n, 2)`` central differences of the numpy scorer's J at ``plan (n, 2)`` via-points, step
    ``h`` m: what a symbolic gradient is checked against."""
    import numpy as np

    numeric = np.zeros_like(plan)
    for index in np.ndindex(plan.shape):
        up, down = plan.copy(), plan.copy()
        up[index] += h
        down[index] -= h
        numeric[index] = (scorer.score(up[None]).values[0] - scorer.score(down[None]).values[0]) / (2 * h)
    return numeric
