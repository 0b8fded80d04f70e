"""Planning time as counted work: what a cycle of ``T`` seconds buys each planner.

Planners are compared at equal planning time (``--planning-time T``) without timing anything
inside a run, so runs stay deterministic: the work a second buys is measured once per machine
and horizon (:func:`measure_rates`), kept in a cache file, and each planner's rule
(``planning_params(seconds, horizon, rates, params)``, declared in its registered spec) turns ``T`` into its own
parameters: DE's generations, CasADi's starts. The effective parameters and the rates are
recorded in the results' ``config``.

Rates (:class:`PlanningRates`), measured on a synthetic belief of :data:`CALIBRATION_N`
readings: ``plans_per_second``, plans DE scores a second in its default cycle (scipy's
bookkeeping included); ``plans_per_start``, the cost of one CasADi start (its share of the
batched Newton refinement, and its scoring) in those plans; ``plans_per_ipopt_start``, the same
for one IPOPT solve (``solver=ipopt``). Rates without the IPOPT figure (measured before it was
added) are measured anew. A mission's beliefs grow past and stay below that N, so equal time
is equal on average, not in every cycle.

The cache file (:func:`cache_path`; the directory ``$ROVER_IPP_CACHE``, else
``~/.cache/rover-ipp``) is a JSON object of horizon -> rates. A damaged one (not JSON, not an
object, or an entry with a key missing or unknown, or a rate that is not a finite number > 0)
is set aside whole as ``planning_rates.json.damaged`` (``.damaged.1``, ... if that is taken),
so nothing in it is lost, with one warning line on stderr naming the file and what is wrong;
its sound entries are kept in a fresh file and the damaged ones measured anew when asked for.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .rates import RATE_NAMES, PlanningRates  # noqa: F401  (PlanningRates: this module's API too)

CALIBRATION_N = 60
CACHE_ENV = "ROVER_IPP_CACHE"  # a directory for the rates file (default ~/.cache/rover-ipp)


def cache_path() -> Path:
    root = os.environ.get(CACHE_ENV) or os.path.join(os.path.expanduser("~"), ".cache", "rover-ipp")
    return Path(root) / "planning_rates.json"


def measure_rates(horizon: int, repeats: int = 5) -> PlanningRates:
    """Measure :class:`PlanningRates` at ``horizon`` via-points (medians of ``repeats``)."""
    # the planners load CasADi and SciPy's optimisers: only a measurement needs them, not a
    # config reading its cached rates
    from .casadi_planner import CasadiPlanner
    from .de import DEPlanner
    from .gp import GPHyperparameters, GPPosterior
    from .objectives import AdaptiveEFE
    from .paths import PlanningProblem
    from .trajectory import TrajectoryScorer

    rng = np.random.default_rng(0)
    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    points = rng.uniform(0.0, 20.0, (CALIBRATION_N, 2))
    values = np.exp(-0.5 * np.sum((points - [14.0, 6.0]) ** 2, axis=1) / 9.0) + 0.05 * rng.normal(size=CALIBRATION_N)
    posterior = GPPosterior.from_data(domain, points, values, GPHyperparameters((0.2, 0.2), 0.02, 0.0))
    problem = PlanningProblem(domain, np.array([10.0, 10.0]), 50.0, 200.0, horizon=horizon)
    scorer = TrajectoryScorer.for_cycle(posterior, AdaptiveEFE(), problem, posterior.best_observed_value)
    de = DEPlanner()
    de.plan(scorer, np.random.default_rng(0))
    cycles = [de.plan(scorer, np.random.default_rng(k)) for k in range(repeats)]
    plans_per_second = float(np.median([c.nfev / c.time_s for c in cycles]))
    per_start = {}
    for solver in ("newton", "ipopt"):
        planner = CasadiPlanner(starts=4, solver=solver)
        planner.plan(scorer, np.random.default_rng(0))  # builds the NLP
        per_start[solver] = float(np.median([planner.plan(scorer, np.random.default_rng(k)).time_s / planner.starts
                                             for k in range(repeats)])) * plans_per_second
    return PlanningRates(plans_per_second, per_start["newton"], per_start["ipopt"])


def rates_problem(entry) -> str | None:
    """What is wrong with ``entry`` as :class:`PlanningRates` (a cache entry, or the
    ``planning_rates`` a run recorded), or None if nothing is: it must be an object of
    :data:`RATE_NAMES`, each a finite number > 0 (``plans_per_ipopt_start`` may be missing
    or null: rates measured before it was added, which are measured anew)."""
    if not isinstance(entry, dict):
        return f"must be an object of {', '.join(RATE_NAMES)}, got {json.dumps(entry)[:60]}"
    unknown = [k for k in entry if k not in RATE_NAMES]
    if unknown:
        return f"unknown key {unknown[0]!r}; allowed: {', '.join(RATE_NAMES)}"
    for name in RATE_NAMES:
        value = entry.get(name)
        if value is None and name == "plans_per_ipopt_start":
            continue
        if name not in entry:
            return f"{name} is missing"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            return f"{name} must be a finite number > 0, got {value!r}"
    return None


def _read_cache(path: Path) -> tuple[dict, str | None]:
    """The cache file's sound entries, and what is wrong with it (None if nothing)."""
    try:
        data = path.read_bytes()
    except OSError:  # none yet, or unreadable: measured (and written, if it can be) anew
        return {}, None
    try:
        cached = json.loads(data.decode("utf-8"))
    except ValueError as err:  # UnicodeDecodeError is one too
        return {}, f"not valid JSON ({err})"
    if not isinstance(cached, dict):
        kind = {list: "an array", str: "a string", bool: "true or false", type(None): "null"}.get(type(cached), "a number")
        return {}, f"must be a JSON object of horizon -> rates, got {kind}"
    sound, problem = {}, None
    for key, entry in cached.items():
        why = (None if key.isascii() and key.isdigit() and int(key) >= 1 else "is not a horizon (an integer >= 1)") \
            or rates_problem(entry)
        if why is None:
            sound[key] = entry
        elif problem is None:
            problem = f"entry {key!r}: {why}"
    return sound, problem


def _set_aside(path: Path) -> Path | None:
    """Rename the damaged cache ``path`` to the first free ``<name>.damaged[.k]``; None if it
    cannot be renamed."""
    for k in range(1000):
        aside = path.with_name(f"{path.name}.damaged" + (f".{k}" if k else ""))
        if not aside.exists():
            try:
                os.rename(path, aside)
            except OSError:
                return None
            return aside
    return None


def planning_rates(horizon: int, remeasure: bool = False) -> PlanningRates:
    """This machine's rates at ``horizon``: from the cache file, else measured and cached (so
    every run of a sweep, and its resume, converts time to work alike). A damaged cache is set
    aside with one warning line on stderr (see the module docstring)."""
    path = cache_path()
    cached, problem = _read_cache(path)
    writable = True
    if problem is not None:
        aside = _set_aside(path)
        writable = aside is not None  # never written over: what it holds is kept
        kept = f"set aside as {aside.name}" if writable else "it could not be set aside, so it is left as it is"
        print(f"rover-ipp: warning: planning-rates cache {path}: {problem}; {kept}, and the rates it lacks "
              "are measured anew", file=sys.stderr)
    key = str(horizon)
    entry = cached.get(key)
    complete = entry is not None and entry.get("plans_per_ipopt_start") is not None
    if remeasure or not complete:
        cached[key] = asdict(measure_rates(horizon))
    if writable and (remeasure or not complete or problem is not None):
        _write_cache(path, cached)
    return PlanningRates(**cached[key])


def _write_cache(path: Path, cached: dict) -> None:
    """Write ``cached`` to ``path`` atomically; nothing if it cannot be (measured again next time)."""
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(cached, indent=1))
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
