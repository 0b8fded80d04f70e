"""The field-suite benchmark's scores and statistics (:mod:`evaluation.studies.benchmark` runs
it, :mod:`evaluation.reports.benchmark` reports it; both read them here): a run's normalised
scores at the checkpoints of its budget, a part's scores by arm, field and seed, the complete
cells, per-field means and ranks, bootstrap and Wilson intervals, the Pareto front, the paper's
claims, each part's recorded settings and the tuning's choice.

Like the study, this module imports only the standard library when it loads (``rover-ipp
benchmark --help`` stays quick): each function loads numpy and the project's heavier modules
when it runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

METHODS = ("aefe", "efe", "ei", "ucb", "mi", "var", "coverage")
PARTS = ("paper", "tuning", "tuned", "teams")
CHECKPOINT_FRACTIONS = (0.25, 0.5, 0.75, 1.0)  # of the budget: m of path (a team's distance for a team)
REACHED = 1e-6  # m: a last reading within this beyond a checkpoint counts as at it (the budget's rounding)
BOOTSTRAP_REPLICATES = 2000
BOOTSTRAP_SEED = 0
SETTINGS_FILE = "benchmark.json"


def _params_of(config: dict) -> dict:
    return dict(config.get("objective_params") or {})


def arm_of(config: dict, part: str) -> str:
    """The row a run belongs to: its method (``paper``), its objective and changed parameters
    (``tuning``, ``tuned``: ``aefe`` for the paper's, ``aefe tau2_max=31.2 ...``), its team
    (``teams``: ``aefe K=2 fantasies on``)."""
    from ..core.components import method_of
    from ..core.config import EpisodeConfig

    method = method_of(config)
    if part in ("tuning", "tuned"):
        return " ".join([method, *(f"{k}={v:g}" for k, v in changed_params(config).items())])
    if part == "teams":
        return f"{method} K={config.get('rovers', 1)} fantasies {config.get('team_fantasies', EpisodeConfig().team_fantasies)}"
    planner = config.get("planner", "de")
    return method if planner in ("de", method) else f"{method} ({planner})"


def _default_params(objective: str) -> dict:
    from planners import OBJECTIVES

    return OBJECTIVES.get(objective).resolve({})


def checkpoints(budget: float) -> tuple[float, ...]:
    """The path lengths (m) the scores are read at: :data:`CHECKPOINT_FRACTIONS` of ``budget``."""
    return tuple(budget * f for f in CHECKPOINT_FRACTIONS)


def run_scores(result: dict, field) -> dict:
    """A run's normalised scores at :func:`checkpoints` of its budget: ``rmse``, ``regret`` and
    their mean ``score``, each ``(len(CHECKPOINT_FRACTIONS),)``: the map after the last reading
    at or before each (within :data:`REACHED`); a checkpoint beyond where a mission that ended
    early stopped keeps its last map (it will not read again), and ``ended_early`` says so."""
    import numpy as np

    from .plots import X_AXES

    lengths = np.asarray(result["metrics"][X_AXES["distance"][0]], dtype=float)
    marks = np.array(checkpoints(float(result["config"]["budget"]))) + REACHED
    index = np.clip(np.searchsorted(lengths, marks, side="right") - 1, 0, len(lengths) - 1)
    rmse = np.asarray(result["metrics"]["rmse"], dtype=float)[index] / field.std
    regret = np.asarray(result["metrics"]["simple_regret"], dtype=float)[index] / field.range
    return {"rmse": rmse, "regret": regret, "score": 0.5 * (rmse + regret),
            "ended_early": not str(result.get("status", "")).startswith("completed")}


def changed_params(config: dict) -> dict:
    """The objective parameters of a result's ``config`` that differ from the objective's defaults."""
    if not config.get("objective"):
        return {}
    defaults = _default_params(config["objective"])
    return {k: v for k, v in _params_of(config).items() if defaults.get(k) != v}


def part_scores(results: list[dict], suite, part: str, keep=None) -> tuple[dict, dict]:
    """``(scores, params)`` of a part's results: ``scores`` is ``arm -> field id -> seed ->
    run_scores``, ``params`` ``arm -> changed_params``. Each result is matched to the suite by
    its identity's field sha256 (and terrain's): a run on a field the suite does not hold, or
    on another ground than the field's, is a ValueError (one line); ``keep(config, field)``
    picks the runs to read. The runs of one arm and field must share every setting but the
    seed, and the version (a folder mixing two invocations, say two budgets, is refused, never
    pooled)."""
    from ..core.inputs import file_sha256

    by_sha = suite.by_sha256()
    terrains = {f.id: None if f.terrain is None else file_sha256(f.terrain) for f in suite.fields}
    out: dict = {}
    params: dict = {}
    seen: dict = {}
    for r in results:
        recorded = (r.get("identity") or {}).get("config") or {}
        sha = (recorded.get("field") or {}).get("sha256") if isinstance(recorded.get("field"), dict) else None
        field = by_sha.get(sha)
        if field is None:
            raise ValueError(f"{part}: a run ({r['config'].get('field')}, seed {r['config']['seed']}) is not on a field "
                             f"of field suite {suite.version} (its field file's sha256 is not in the manifest)")
        terrain = recorded.get("terrain")
        got = terrain.get("sha256") if isinstance(terrain, dict) else None
        if terrains[field.id] != got:
            raise ValueError(f"{part}: a run on {field.id} (seed {r['config']['seed']}) drove on other ground than "
                             f"the suite gives that field")
        if keep is not None and not keep(r["config"], field):
            continue
        arm = arm_of(r["config"], part)
        setting = json.dumps({**{k: v for k, v in recorded.items() if k not in ("seed", "field", "terrain")},
                              "version": r["identity"].get("version")}, sort_keys=True)
        if seen.setdefault((arm, field.id), setting) != setting:
            raise ValueError(f"{part}: {arm} on {field.id} has runs of two settings or versions (another budget, "
                             "another rover-ipp?); move the older runs away or use another --out")
        scores = run_scores(r, field)
        if part == "teams":
            scores["near_teammate"] = near_teammate_share(r)
        out.setdefault(arm, {}).setdefault(field.id, {})[r["config"]["seed"]] = scores
        params[arm] = changed_params(r["config"])
    return out, params


NEAR = 1.0  # m: a reading this close to one a teammate took earlier measures nearly the same ground


def near_teammate_share(result: dict) -> float:
    """The share of a team's readings (after the initial ones) taken within :data:`NEAR` m of
    an earlier reading by another rover: how much the rovers' readings overlap."""
    import numpy as np

    samples = [s for s in result["samples"] if not s.get("initial")]
    if not samples:
        return 0.0
    points = np.array([[s["x"], s["y"]] for s in samples])
    rovers = np.array([s.get("rover", 0) for s in samples])
    order = np.argsort([s.get("mission_time", k) for k, s in enumerate(samples)], kind="stable")
    points, rovers = points[order], rovers[order]
    near = 0
    for k in range(1, len(points)):
        others = rovers[:k] != rovers[k]
        if others.any() and np.min(np.linalg.norm(points[:k][others] - points[k], axis=1)) <= NEAR:
            near += 1
    return near / len(points)


def complete_cells(scores: dict, arms) -> list[tuple[str, int]]:
    """The (field, seed) cells every arm of ``arms`` ran, sorted."""
    cells = None
    for arm in arms:
        have = {(f, s) for f, seeds in scores.get(arm, {}).items() for s in seeds}
        cells = have if cells is None else cells & have
    return sorted(cells or ())


def per_field(scores: dict, arms, key: str, checkpoint: int, cells) -> tuple[list[str], "np.ndarray"]:
    """``(field ids, (fields, arms) array)``: each arm's seed-mean of ``key`` at ``checkpoint``
    over the complete ``cells``."""
    import numpy as np

    fields = sorted({f for f, _ in cells})
    table = np.array([[np.mean([scores[arm][f][s][key][checkpoint] for g, s in cells if g == f]) for arm in arms]
                      for f in fields])
    return fields, table.reshape(len(fields), len(arms))


def field_ranks(scores: dict, arms, key: str, checkpoint: int, cells) -> "np.ndarray":
    """``(fields, arms)``: each arm's rank (1 best, ties averaged) by ``key`` at ``checkpoint``
    in each (field, seed) cell, averaged over the field's seeds."""
    import numpy as np
    import scipy.stats

    fields = sorted({f for f, _ in cells})
    out = np.zeros((len(fields), len(arms)))
    for i, f in enumerate(fields):
        seeds = [s for g, s in cells if g == f]
        ranks = [scipy.stats.rankdata([scores[arm][f][s][key][checkpoint] for arm in arms]) for s in seeds]
        out[i] = np.mean(ranks, axis=0)
    return out


def bootstrap_interval(per_field_values: "np.ndarray", replicates: int = BOOTSTRAP_REPLICATES,
                       seed: int = BOOTSTRAP_SEED) -> tuple["np.ndarray", "np.ndarray"]:
    """The 2.5% and 97.5% percentiles of the mean over fields (axis 0) of ``(fields, ...)``
    values, resampling fields with replacement (``replicates`` times, a fixed seed)."""
    import numpy as np

    values = np.asarray(per_field_values, dtype=float)
    random = np.random.default_rng(seed)
    picks = random.integers(0, len(values), size=(replicates, len(values)))
    means = values[picks].mean(axis=1)
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score 95% interval of a share ``successes / trials``."""
    if trials == 0:
        return float("nan"), float("nan")
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * (p * (1 - p) / trials + z * z / (4 * trials * trials)) ** 0.5 / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def pareto_front(points: "np.ndarray") -> "np.ndarray":
    """``(arms,)`` bools: which of ``points: (arms, 2)`` (lower is better in both) no other
    point dominates (as good in both and better in one)."""
    import numpy as np

    points = np.asarray(points, dtype=float)
    le = np.all(points[None, :, :] <= points[:, None, :], axis=2)  # [i, j]: j as good as i in both
    lt = np.any(points[None, :, :] < points[:, None, :], axis=2)
    dominated = (le & lt).any(axis=1)
    return ~dominated


def _median_split(values: "np.ndarray") -> tuple["np.ndarray", "np.ndarray"]:
    """``(below, above)``: each arm's value below / above the arms' median (per field, axis 1)."""
    import numpy as np

    median = np.median(values, axis=1, keepdims=True)
    return values < median, values > median


def paper_claims(arms: list[str], rmse: "np.ndarray", regret: "np.ndarray") -> dict:
    """Each claim -> ``(fields,)`` bools, from the per-field seed means ``(fields, arms)`` of
    the final normalised RMSE and regret. The paper's claims (its comparison section and
    abstract) and those of this project's comparison study (``docs/studies.md``), each made
    testable on one field as written in :data:`CLAIMS`."""
    import numpy as np

    col = {a: k for k, a in enumerate(arms)}
    front = np.array([pareto_front(np.stack([rmse[i], regret[i]], axis=1)) for i in range(len(rmse))])
    low_rmse, high_rmse = _median_split(rmse)
    low_regret, high_regret = _median_split(regret)
    score = 0.5 * (rmse + regret)
    c = lambda name: col[name]  # noqa: E731
    out = {}
    if {"aefe", "efe"} <= col.keys():
        out["aEFE is on the Pareto front"] = front[:, c("aefe")]
        out["aEFE is the only method on the Pareto front"] = front[:, c("aefe")] & (front.sum(axis=1) == 1)
        out["aEFE maps better than EFE at the end of the budget"] = rmse[:, c("aefe")] < rmse[:, c("efe")]
        out["aEFE's final regret is lower than EFE's"] = regret[:, c("aefe")] < regret[:, c("efe")]
    if {"ei", "ucb"} <= col.keys():
        out["EI and UCB: good at finding the maximum, poor maps"] = np.all(
            [low_regret[:, c(m)] & high_rmse[:, c(m)] for m in ("ei", "ucb")], axis=0)
    if {"mi", "var"} <= col.keys():
        out["MI and VAR: good maps, poor at finding the maximum"] = np.all(
            [low_rmse[:, c(m)] & high_regret[:, c(m)] for m in ("mi", "var")], axis=0)
    if "coverage" in col:
        out["Coverage fails at both"] = high_rmse[:, c("coverage")] & high_regret[:, c("coverage")]
    if {"aefe", "mi", "var"} <= col.keys():
        out["aEFE outperforms the information-theoretic baselines (MI, VAR)"] = (
            (score[:, c("aefe")] < score[:, c("mi")]) & (score[:, c("aefe")] < score[:, c("var")]))
    if "mi" in col:
        out["MI maps best (ours)"] = rmse.argmin(axis=1) == c("mi")
    if "efe" in col:
        out["EFE finds the maximum best (ours)"] = regret.argmin(axis=1) == c("efe")
    if "ucb" in col:
        out["UCB maps worst (ours)"] = rmse.argmax(axis=1) == c("ucb")
    return out


CLAIMS = {
    "aEFE is on the Pareto front": "no other method is as good in both final RMSE and final regret and better in one",
    "aEFE is the only method on the Pareto front": "the paper: aEFE is the only method that jointly minimised both",
    "aEFE maps better than EFE at the end of the budget": "final RMSE, aEFE below EFE",
    "aEFE's final regret is lower than EFE's": "final regret, aEFE below EFE",
    "EI and UCB: good at finding the maximum, poor maps": "both below the methods' median regret and above their "
                                                         "median RMSE",
    "MI and VAR: good maps, poor at finding the maximum": "both below the median RMSE and above the median regret",
    "Coverage fails at both": "above the median in both",
    "aEFE outperforms the information-theoretic baselines (MI, VAR)": "the abstract; aEFE's combined score below "
                                                                      "MI's and VAR's",
    "MI maps best (ours)": "docs/studies.md, the paper's field: MI's final RMSE the lowest of the methods",
    "EFE finds the maximum best (ours)": "docs/studies.md: EFE's final regret the lowest",
    "UCB maps worst (ours)": "docs/studies.md: UCB's final RMSE the highest",
}


def read_settings(out: Path) -> dict:
    """``OUT/benchmark.json``: ``{"suite": version, "parts": {part: its settings}}``, each
    part's as it was last run (``split``, ``fields``, ``seeds``, ``budget``; the paper part's
    ``methods`` and ``planners``); ``{}`` parts if the folder has none."""
    path = Path(out) / SETTINGS_FILE
    if not path.is_file():
        return {"suite": "v1", "parts": {}}
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or not isinstance(data.get("parts"), dict):
        raise ValueError(f"{path} is not a benchmark's settings file (no 'parts'); move it away or use another --out")
    return data


def part_keep(settings: dict, suite, seeds: int | None = None):
    """``keep(config, field)`` for :func:`part_scores`: the runs a part's ``settings`` describe
    (its split's fields, or those of ``fields``; seeds below its count, and below ``seeds``;
    its budget; the paper part's methods and planners)."""
    from ..core.components import method_of

    split = settings["split"]
    ids = {f.id for f in suite.select(split)}
    if settings.get("fields"):
        ids &= set(settings["fields"])
    limit = min(settings["seeds"], seeds) if seeds is not None else settings["seeds"]
    methods, planners = settings.get("methods"), settings.get("planners")

    def keep(config: dict, field) -> bool:
        if field.id not in ids or config["seed"] >= limit or config["budget"] != settings["budget"]:
            return False
        if methods is not None and method_of(config) not in methods:
            return False
        return planners is None or not config.get("objective") or config.get("planner") in planners

    return keep


def tuned_settings(tuning: dict, params: dict) -> dict:
    """objective -> the parameters (``params[arm]``, those changed from the defaults) of its arm
    with the lowest final combined score, the mean over fields of its seed means, over the
    (field, seed) cells every one of its arms ran."""
    import numpy as np

    out = {}
    for objective in ("aefe", "efe"):
        arms = [a for a in tuning if a.split(" ")[0] == objective]
        cells = complete_cells(tuning, arms)
        if not arms or not cells:
            continue
        _, table = per_field(tuning, arms, "score", -1, cells)
        out[objective] = dict(params[arms[int(np.argmin(table.mean(axis=0)))]])
    return out


TUNED_FILE = "tuned.json"  # OUT/tuned/: the settings the tuned part runs, as the tuning chose them
