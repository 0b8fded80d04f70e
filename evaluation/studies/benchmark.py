"""The field-suite benchmark: every method on many fields, with a held-out split.

``rover-ipp benchmark`` runs, on the fields of a versioned suite (:mod:`evaluation.suite`;
every file checked against its manifest first, a changed one refused), up to four parts, each
one resumable sweep (local processes or Dask) into ``OUT/<part>/missions``:

* ``paper``: methods x planners x fields of ``--split`` x seeds, at the paper's settings
  (defaults: the 7 methods, DE, the test half, 5 seeds);
* ``tuning``: aEFE's schedule at :data:`AEFE_SEARCH` settings of a scrambled Sobol design
  over :data:`AEFE_BOX` plus the paper's, and EFE at the temperatures :data:`EFE_TAU2` plus the
  paper's 7, on the **train** half, ``--tune-seeds`` seeds each;
* ``tuned``: aEFE and EFE at the tuning's best settings (lowest mean score on the train half)
  on ``--split`` x seeds;
* ``teams``: aEFE with 2 and 4 rovers, teammates' fantasies on, off, and on their whole plans
  (``plans``), on ``--split`` x ``--team-seeds`` seeds (the lone rover is the ``paper`` part's
  aEFE).

Scores are normalised per field (the manifest's statistics on the metrics grid): map error
``RMSE / std(f)`` and ``regret / (max f - min f)``, at :data:`~evaluation.reports.scores.CHECKPOINT_FRACTIONS` of the
budget (50, 100, 150 and 200 m of the paper's 200 m; a mission that ended early keeps its last
map); the combined score is their mean. :func:`benchmark_report` writes ``benchmark.md`` and
``benchmark.png``: mean ranks with bootstrap 95% intervals (over fields), how often each method
is on the (RMSE, regret) Pareto front, the claims audit (each claim's share of fields, Wilson
95% interval), the tuning and the teams. ``OUT/benchmark.json`` records each part's settings as
it last ran (:func:`read_settings`; a part with results runs only at its recorded settings,
:func:`check_same_settings`) and ``OUT/tuned/tuned.json`` the tuning's choice, so that
``rover-ipp plot OUT`` reports what ran. The study's interface is :data:`STUDY`; this module
imports only the standard library and light modules when it loads.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..reports.scores import METHODS, PARTS, SETTINGS_FILE, TUNED_FILE, part_scores, read_settings, tuned_settings
from . import LISTED
from ..core.flags import comma_items
from .base import Study, add_study_arguments, check_study_arguments, comma_list, study_folder

TUNE_SEEDS = 2
TEAM_SEEDS = 3
TEAM_SIZES = (2, 4)
TEAM_FANTASIES = ("on", "off", "plans")  # the treatments of teammates' pending readings compared
# aEFE's search box: name -> (low, high, scale); the paper's values are 20, 0.6, 0.4, 10, 0.1
AEFE_BOX = {"tau2_max": (2.0, 100.0, "log"), "tau2_min": (0.05, 5.0, "log"), "p0": (0.1, 0.9, "linear"),
            "k": (2.0, 40.0, "log"), "kappa": (0.0, 0.5, "linear")}
AEFE_SEARCH = 16  # Sobol settings (seed 0), besides the paper's
EFE_TAU2 = (0.5, 1.0, 2.0, 4.0, 14.0, 28.0)  # besides the paper's 7


def method_settings(method: str, planner: str = "de") -> dict:
    """The episode settings of ``method`` (an objective, or a planner that scores none)."""
    from ..core.components import PLANNERS

    if method in PLANNERS.names() and not PLANNERS.get(method).spec.needs_objective:
        return {"objective": None, "planner": method}
    return {"objective": method, "planner": planner}


def suite_fields(version: str, split: str, only=None) -> tuple:
    """The fields of ``split`` in suite ``version`` (every file checked), only those of the ids
    ``only`` when given; SuiteError (one line) for an unknown id or an empty selection."""
    from ..suite import SuiteError, load_suite

    suite = load_suite(version)
    fields = suite.select(split)
    if only:
        known = [f.id for f in suite.fields]
        for ident in only:
            if ident not in known:
                raise SuiteError(f"unknown field {ident!r} of suite {version}; allowed: {', '.join(known)}")
        fields = tuple(f for f in fields if f.id in only)
        if not fields:
            raise SuiteError(f"none of the fields {', '.join(only)} is in the {split} half of suite {version}")
    return fields


def _runs_on(fields, seeds: int, budget: float, **settings) -> list:
    from ..core.config import EpisodeConfig

    return [EpisodeConfig(seed=seed, budget=budget, **settings, **field.settings())
            for field in fields for seed in range(seeds)]


def paper_configs(split: str = "test", seeds: int = 5, methods=METHODS, planners=("de",), version: str = "v1",
                  budget: float = 200.0, only=None) -> list:
    """Every method (at the paper's settings) x planner x field of ``split`` (of ``only``, if
    given) x seed, the longest-running method (UCB) first so that a pool's last runs are short ones."""
    fields = suite_fields(version, split, only)
    configs, seen = [], set()
    for method in sorted(methods, key=lambda m: m != "ucb"):
        for planner in planners:
            settings = method_settings(method, planner)
            if tuple(settings.items()) not in seen:
                seen.add(tuple(settings.items()))
                configs += _runs_on(fields, seeds, budget, **settings)
    return configs


def aefe_search() -> list[dict]:
    """The tuning's aEFE settings: the paper's (``{}``) then :data:`AEFE_SEARCH` points of a
    scrambled Sobol design (seed 0) over :data:`AEFE_BOX`, each value to 4 significant digits."""
    import numpy as np
    import scipy.stats

    unit = scipy.stats.qmc.Sobol(len(AEFE_BOX), scramble=True, rng=0).random(AEFE_SEARCH)
    out = [{}]
    for row in unit:
        setting = {}
        for u, (name, (low, high, scale)) in zip(row, AEFE_BOX.items()):
            value = np.exp(np.log(low) + u * np.log(high / low)) if scale == "log" else low + u * (high - low)
            setting[name] = float(f"{value:.4g}")
        out.append(setting)
    return out


def efe_search() -> list[dict]:
    """The tuning's EFE settings: the paper's (``{}``) then each temperature of :data:`EFE_TAU2`."""
    return [{}] + [{"tau2": t} for t in EFE_TAU2]


def tuning_configs(seeds: int = TUNE_SEEDS, version: str = "v1", budget: float = 200.0, only=None) -> list:
    """aEFE at :func:`aefe_search`'s settings and EFE at :func:`efe_search`'s, DE, on the train
    half (its fields among ``only``, if given) x ``seeds`` seeds."""
    fields = suite_fields(version, "train", only)
    configs = []
    for objective, search in (("aefe", aefe_search()), ("efe", efe_search())):
        for params in search:
            configs += _runs_on(fields, seeds, budget, objective=objective, objective_params=params)
    return configs


def tuned_configs(tuned: dict, split: str = "test", seeds: int = 5, version: str = "v1",
                  budget: float = 200.0, only=None) -> list:
    """aEFE and EFE at ``tuned`` (objective -> parameters) on ``split`` (``only``) x ``seeds``."""
    fields = suite_fields(version, split, only)
    return [c for objective, params in tuned.items()
            for c in _runs_on(fields, seeds, budget, objective=objective, objective_params=params)]


def team_configs(split: str = "test", seeds: int = TEAM_SEEDS, version: str = "v1", budget: float = 200.0,
                 only=None) -> list:
    """aEFE with :data:`TEAM_SIZES` rovers, teammates' fantasies on, off and their whole plans
    (:data:`TEAM_FANTASIES`), on ``split``
    (``only``) x ``seeds``."""
    fields = suite_fields(version, split, only)
    return [c for rovers in TEAM_SIZES for fantasies in TEAM_FANTASIES
            for c in _runs_on(fields, seeds, budget, objective="aefe", rovers=rovers, team_fantasies=fantasies)]


# ---- the study ------------------------------------------------------------------------------

def _share_results(configs: list, source: Path, target: Path) -> int:
    """Copy into ``target`` the finished results of ``configs`` that ``source`` holds (the same
    run in two parts, e.g. the paper's aEFE on the train half in ``tuning``); returns how many."""
    import shutil

    from ..runs.sweep import is_finished, result_path

    copied = 0
    if not source.is_dir():
        return 0
    target.mkdir(parents=True, exist_ok=True)
    for config in configs:
        run_hash = config.run_hash()
        if is_finished(source, config, run_hash) and not is_finished(target, config, run_hash):
            shutil.copyfile(result_path(source, config, run_hash), result_path(target, config, run_hash))
            copied += 1
    return copied


def choose_tuned(out: Path, version: str, seeds: int, budget: float, only=None) -> dict:
    """The tuning part's choice (:func:`tuned_settings`) from ``out/tuning/missions``, once every
    setting of the search has run on every train field and seed; written to
    ``out/tuned/tuned.json``. ValueError (one line) if the tuning is missing or incomplete."""
    from ..runs.results_io import scan_results, write_json_atomic
    from ..suite import load_suite

    folder = Path(out) / "tuning" / "missions"
    wanted = {c.run_hash() for c in tuning_configs(seeds, version, budget, only)}
    have = {r["run_hash"] for _, r in scan_results(folder)[0]} if folder.is_dir() else set()
    if not wanted <= have:
        raise ValueError(f"the tuned part needs the whole tuning ({len(wanted)} missions; {len(wanted & have)} in "
                         f"{folder}); run --parts tuning first")
    results = [r for _, r in scan_results(folder)[0] if r["run_hash"] in wanted]
    tuned = tuned_settings(*part_scores(results, load_suite(version), "tuning"))
    (Path(out) / "tuned").mkdir(parents=True, exist_ok=True)
    write_json_atomic(Path(out) / "tuned" / TUNED_FILE, tuned)
    return tuned


def run_study(out: Path, seeds: int = 5, split: str = "test", methods=METHODS, planners=("de",), parts=PARTS,
              version: str = "v1", tune_seeds: int = TUNE_SEEDS, team_seeds: int = TEAM_SEEDS, budget: float = 200.0,
              workers: int = 2, executor: str = "local", scheduler: str | None = None, show_progress: bool = True,
              report=print, fields=None) -> int:
    """Every part of ``parts`` into ``out/<part>/missions`` (resuming), on the fields of
    ``split`` (those of the ids ``fields`` only, if given); returns the failures. ``tuned``
    needs the whole ``tuning`` (run before it, here or earlier; :func:`choose_tuned`). Each
    part's settings are written to ``out/benchmark.json`` before its runs, for the report.

    The rule that keeps ``benchmark.json`` describing the missions beside it: a part whose
    missions folder already holds results runs only at the settings recorded for it there;
    other settings are a ValueError naming both (:func:`check_same_settings`), before anything
    is written. ``out`` is held with the lock a sweep takes
    (:func:`~evaluation.runs.results_io.directory_lock`) while the parts run, so a live sweep or
    benchmark writing there refuses this one (LockedError), and this one refuses them."""
    from ..runs.results_io import directory_lock, write_json_atomic
    from ..runs.sweep import run_sweep
    from ..suite import load_suite

    load_suite(version)  # every file checked against the manifest before anything runs
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = {"split": split, "fields": list(fields) if fields else None, "budget": budget}
    asked = {"paper": {**common, "seeds": seeds, "methods": list(methods), "planners": list(planners)},
             "tuning": {**common, "split": "train", "seeds": tune_seeds}, "tuned": {**common, "seeds": seeds},
             "teams": {**common, "seeds": team_seeds}}
    failed = 0
    with directory_lock(out):
        settings = read_settings(out)
        if settings["parts"] and settings.get("suite") != version:
            raise ValueError(f"{out} holds a benchmark of field suite {settings.get('suite')}, not {version}; "
                             "use another --out")
        check_same_settings(out, settings, {part: asked[part] for part in parts})

        def sweep(part: str, configs: list) -> None:
            nonlocal failed
            settings["suite"] = version
            settings["parts"][part] = asked[part]
            write_json_atomic(out / SETTINGS_FILE, settings)  # before the runs: the report says what was asked
            shared = sum(_share_results(configs, out / other / "missions", out / part / "missions")
                         for other in PARTS if other != part)
            summary = run_sweep(configs, out / part / "missions", workers=workers, show_progress=show_progress,
                                executor=executor, scheduler=scheduler)
            failed += len(summary.failed)
            report(f"benchmark {part}: {len(summary.ran)} ran, {len(summary.skipped)} already finished"
                   f"{f' ({shared} of them from another part)' if shared else ''}, {len(summary.failed)} failed")

        if "paper" in parts:
            sweep("paper", paper_configs(split, seeds, methods, planners, version, budget, fields))
        if "tuning" in parts:
            sweep("tuning", tuning_configs(tune_seeds, version, budget, fields))
        if "tuned" in parts:
            tuned = choose_tuned(out, version, tune_seeds, budget, fields)
            sweep("tuned", tuned_configs(tuned, split, seeds, version, budget, fields))
        if "teams" in parts:
            sweep("teams", team_configs(split, team_seeds, version, budget, fields))
    return failed


def check_same_settings(out: Path, settings: dict, asked: dict) -> None:
    """ValueError (one line) if a part of ``asked`` (part -> the settings it is to run at)
    already has results in ``out/<part>/missions`` and ``settings`` (:func:`read_settings`)
    records other settings for it: both are named, the keys that differ only. Rerunning it would
    rewrite ``benchmark.json`` before its first mission ran, and an interrupt then left a
    folder whose report found no missions. Lists are compared as sets (``--fields`` in another
    order is the same benchmark); a part recorded without results yet may change."""
    def same(value):
        return sorted(value) if isinstance(value, list) else value

    def text(values: dict, keys: list) -> str:
        def shown(value):
            if value is None:
                return "all"
            if isinstance(value, list):
                return ",".join(str(v) for v in value)
            return f"{value:g}" if isinstance(value, float) else str(value)

        return ", ".join(f"{key} {shown(values.get(key))}" for key in keys)

    for part, wanted in asked.items():
        before = settings["parts"].get(part)
        folder = Path(out) / part / "missions"
        if not isinstance(before, dict) or not (folder.is_dir() and any(folder.glob("*.json"))):
            continue
        keys = [k for k in dict.fromkeys([*wanted, *before]) if same(before.get(k)) != same(wanted.get(k))]
        if keys:
            raise ValueError(f"{out} holds another benchmark: its {part} part ran with {text(before, keys)}, not "
                             f"{text(wanted, keys)}; rerun with its settings to resume it, or give another --out")


def add_arguments(parser) -> None:
    """``rover-ipp benchmark``'s flags."""
    from ..runs.sweep import EXECUTORS

    add_study_arguments(parser, Path("results/benchmark"), "the travel budget B, m")
    parser.set_defaults(seeds=5)
    parser.add_argument("--suite", default="v1", help="the field suite (default %(default)s)")
    parser.add_argument("--split", default="test", help="the fields: train, test or all (default %(default)s)")
    parser.add_argument("--fields", default=None, help="a comma list of the suite's field ids (e.g. bumps-02,"
                        "ridges-04): only those of the split (default: every field of the split)")
    parser.add_argument("--methods", default="all", help="'all' or a comma list of " + ", ".join(METHODS)
                        + " (default all)")
    parser.add_argument("--planners", default="de", help="comma list of planners for the methods that take one: "
                        "de, casadi, de+casadi (default %(default)s)")
    parser.add_argument("--parts", default="all", help="'all' or a comma list of " + ", ".join(PARTS)
                        + " (default all)")
    parser.add_argument("--tune-seeds", type=int, default=TUNE_SEEDS, help="seeds a tuning setting, train half "
                        "(default %(default)s)")
    parser.add_argument("--team-seeds", type=int, default=TEAM_SEEDS, help="seeds a team arm (default %(default)s)")
    parser.add_argument("--executor", default="local", choices=EXECUTORS, help="local processes or dask "
                        "(default %(default)s)")
    parser.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (with --executor "
                        "dask; default: start a local cluster)")


def budget_warnings(version: str, split: str, only, budget: float, parts) -> list[str]:
    """The warnings ``rover-ipp run`` gives about ``budget`` (:meth:`~evaluation.core.config.
    EpisodeConfig.warnings`: more than 50 diagonals of a field's domain), each once, on the
    fields ``parts`` run on (``split``'s, and the train half's for the tuning; of ``only``)."""
    from ..core.config import EpisodeConfig

    splits = ([split] if {"paper", "tuned", "teams"} & set(parts) else []) + (["train"] if "tuning" in parts else [])
    fields = {f.id: f for half in splits for f in suite_fields(version, half, only)}
    return list(dict.fromkeys(w for f in fields.values() for w in EpisodeConfig(budget=budget, **f.settings()).warnings()))


def command(args) -> int:
    """``rover-ipp benchmark``: the input and the suite checked, the parts run (resuming), the report."""
    from ..core.config import ConfigError
    from ..suite import SPLITS

    if args.seeds is None:
        args.seeds = 5
    check_study_arguments(args, counts=("seeds", "workers", "tune_seeds", "team_seeds"))
    if args.split not in SPLITS:
        raise ConfigError(f"--split must be one of {', '.join(SPLITS)}, got {args.split!r}")
    methods = comma_list(args.methods, METHODS, "method")
    planners = comma_list(args.planners, ("de", "casadi", "de+casadi"), "planner")
    parts = comma_list(args.parts, PARTS, "part")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    only = None if args.fields is None else comma_items(args.fields, "--fields")
    suite_fields(args.suite, args.split, only)
    if {"tuning", "tuned"} & set(parts) and only:
        try:
            suite_fields(args.suite, "train", only)
        except ConfigError:
            raise ConfigError(f"--fields: none of {', '.join(only)} is a train field, and the tuning runs on the train "
                              "half; add one, or give --parts paper,teams") from None
    for warning in budget_warnings(args.suite, args.split, only, args.budget, parts):
        print(f"rover-ipp: warning: {warning}", file=sys.stderr)
    study_folder(args.out)
    try:
        failed = run_study(args.out, args.seeds, args.split, methods, planners, parts, args.suite, args.tune_seeds,
                           args.team_seeds, args.budget, args.workers, args.executor, args.scheduler,
                           not args.no_progress, fields=only)
        print(benchmark_report(args.out), end="")
    except ValueError as err:
        raise ConfigError(str(err)) from None
    print(f"benchmark -> {STUDY.written(args.out)}")
    return 1 if failed else 0


def study_configs(seeds: int = 5, split: str = "test", version: str = "v1", budget: float = 200.0) -> list:
    """The study's missions that need no earlier results: the paper part, the tuning and the teams."""
    return (paper_configs(split, seeds, version=version, budget=budget) + tuning_configs(version=version, budget=budget)
            + team_configs(split, version=version, budget=budget))


def benchmark_report(out: Path, seeds: int | None = None) -> str:
    """``benchmark.md`` (returned) and ``benchmark.png`` from a benchmark folder, of the seeds
    below ``seeds`` only if given (:func:`evaluation.reports.benchmark.write_report`)."""
    from ..reports.benchmark import write_report

    return write_report(Path(out), seeds)


def benchmark_figure(out: Path):
    """The report's figure (a matplotlib Figure) from a benchmark folder."""
    from ..reports.benchmark import read_benchmark, report_figure

    return report_figure(read_benchmark(Path(out)))


STUDY = Study(*LISTED["benchmark"], configs=study_configs, run=run_study, report=benchmark_report,
              figure=benchmark_figure, outputs=("benchmark.md", "benchmark.png"), modes=PARTS,
              add_arguments=add_arguments, command=command)
