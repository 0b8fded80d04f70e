"""The sensitivity study: the paper's comparison under each choice the paper leaves open.

``rover-ipp sensitivity`` runs aEFE, EFE, EI and MI x seeds under the paper's settings and under
each variant of :data:`VARIANTS` (one setting changed from the defaults), each variant a sweep of
its own in ``OUT/<variant>/`` (:func:`run_study`); ``rover-ipp plot OUT`` then writes
``sensitivity.md`` and ``sensitivity.png`` (:func:`sensitivity_report`: :func:`sensitivity_table`,
:func:`sensitivity_plot`).

A variant is labelled by what its runs' configs say differs from the defaults, so the table
shows what was run, whatever the folder is called. The study's interface is :data:`STUDY`
(:class:`~evaluation.studies.base.Study`); this module imports only the standard library and
light modules when it loads, its functions the rest.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from . import LISTED
from ..core.flags import check_flag
from .base import Study, comma_list, out_dir, read_results_folders, study_folder

if TYPE_CHECKING:
    from ..core.config import EpisodeConfig

ASSET_FIELDS = Path(__file__).resolve().parents[2] / "assets" / "fields"
METHODS = ("aefe", "efe", "ei", "mi")
HIGH_REGRET = 0.5  # field units: a final regret above it is a run that settled on a lower peak

# variant folder -> the settings it changes from the defaults
VARIANTS = {
    "paper": {},
    "gp-mean-zero": {"gp_mean": "zero"},
    "gp-fit-fixed": {"gp_fit": "fixed"},
    "search-box-domain": {"search_box": "domain"},
    "y-best-mean": {"y_best": "mean"},
    "fixed-noise": {"fixed_noise": True},
    "refit-every-1": {"refit_every": 1},
    "start-corner": {"start": (2.0, 2.0)},
    "field-wide": {"field": str(ASSET_FIELDS / "wide_bumps.json")},
    "field-narrow": {"field": str(ASSET_FIELDS / "narrow_bumps.json")},
}


def variant_configs(settings: dict, seeds: int) -> list[EpisodeConfig]:
    """The study's runs of one variant: :data:`METHODS` x seeds ``0..seeds-1``."""
    from ..core.config import EpisodeConfig

    return [EpisodeConfig(objective=m, seed=s, **settings).validate_with_field()
            for m in METHODS for s in range(seeds)]


def variant_label(results: list[dict]) -> str:
    """What the runs' configs set differently from the defaults (``paper settings`` if
    nothing), e.g. ``gp_mean = zero``; a field or terrain file by its name."""
    from dataclasses import asdict, fields

    from ..core.config import EpisodeConfig
    from ..core.settings import COMPONENT_PARAMS, ENERGY_DEFAULTS, TEAM_DEFAULTS

    # a lone rover's record leaves the team out, a distance budget's the energy settings, an
    # exact-belief run the belief's (resolved, in the runs' world: the settings an unset value
    # resolves to, its own ground, are defaults too)
    world = results[0]["config"].get("world", "kinematic")
    resolved = EpisodeConfig(world=world).resolved()
    default = {**asdict(resolved), **TEAM_DEFAULTS, **ENERGY_DEFAULTS, **resolved.to_dict()}
    varying = {"objective", "seed", "planner", "world", *COMPONENT_PARAMS}  # the methods' own
    changed = {}
    for name in (f.name for f in fields(EpisodeConfig)):
        if name in varying:
            continue
        values = {repr(r["config"].get(name, default[name])) for r in results}
        value = results[0]["config"].get(name, default[name])
        if len(values) > 1:
            changed[name] = "mixed"
        elif value != default[name]:
            changed[name] = Path(value).stem if name in ("field", "terrain") else value
    if not changed:
        return "paper settings"
    return ", ".join(f"{k} = {v}" if not isinstance(v, list) else f"{k} = {tuple(v)}" for k, v in changed.items())


def _final(runs, metric):
    import numpy as np

    return np.array([r["metrics"][metric][-1] for r in runs])


def _pareto(points: dict[str, tuple[float, float]]) -> list[str]:
    """Methods whose (final RMSE, final regret) means no other method beats on both."""
    return [m for m, (a, b) in points.items()
            if not any(c <= a and d <= b and (c, d) != (a, b) for o, (c, d) in points.items() if o != m)]


def variant_summary(results: list[dict]) -> dict:
    """Per method: final RMSE and regret and RMSE at 100 m (mean, SEM; the last NaN unless every
    run reached 100 m, ``rmse_100_cell`` the table's cell), the fallback cycles' cell; the Pareto
    set; the paired aEFE - EFE differences (same seeds); and the paper's claims, each True or
    False ("aEFE maps best at 100 m" is False unless every run of every method reached it)."""
    import numpy as np

    from ..reports.plots import curves_on_grid, fallbacks_cell, mean_sem, reached_cell

    by_method = {m: sorted((r for r in results if r["config"]["objective"] == m), key=lambda r: r["config"]["seed"])
                 for m in METHODS}
    by_method = {m: runs for m, runs in by_method.items() if runs}
    stats = {}
    for m, runs in by_method.items():
        at_100 = curves_on_grid(runs, "rmse", np.array([100.0]))[:, 0]
        stats[m] = {"runs": len(runs), "high_regret": int(np.sum(_final(runs, "simple_regret") > HIGH_REGRET)),
                    **{k: tuple(map(float, mean_sem(v))) for k, v in
                       (("rmse", _final(runs, "rmse")), ("regret", _final(runs, "simple_regret")), ("rmse_100", at_100))},
                    "rmse_100_cell": reached_cell(at_100), "fallbacks_cell": fallbacks_cell(runs)}
    summary = {"label": variant_label(results), "methods": stats,
               "pareto": _pareto({m: (s["rmse"][0], s["regret"][0]) for m, s in stats.items()})}
    if {"aefe", "efe"} <= by_method.keys():
        seeds = {r["config"]["seed"] for r in by_method["aefe"]} & {r["config"]["seed"] for r in by_method["efe"]}
        pick = lambda m: [r for r in by_method[m] if r["config"]["seed"] in seeds]  # noqa: E731
        summary["aefe_minus_efe"] = {
            k: tuple(map(float, mean_sem(_final(pick("aefe"), metric) - _final(pick("efe"), metric))))
            for k, metric in (("rmse", "rmse"), ("regret", "simple_regret"))}
        summary["paired_seeds"] = len(seeds)
    if set(METHODS) <= stats.keys():
        s = stats
        d = summary["aefe_minus_efe"]
        best = lambda key: min(v[key][0] for v in s.values())  # noqa: E731
        summary["claims"] = {
            "aEFE is on the Pareto front": "aefe" in summary["pareto"],
            "aEFE's final map beats EFE's": d["rmse"][0] < 0,
            "aEFE's final regret beats EFE's": d["regret"][0] < 0,
            "aEFE maps best at 100 m": s["aefe"]["rmse_100"][0] == best("rmse_100"),
            "MI maps best": s["mi"]["rmse"][0] == best("rmse"),
            "MI's regret is the worst": s["mi"]["regret"][0] == max(v["regret"][0] for v in s.values()),
            "EI: better regret, worse map than MI": (s["ei"]["regret"][0] < s["mi"]["regret"][0]
                                                     and s["ei"]["rmse"][0] > s["mi"]["rmse"][0]),
        }
    return summary


def _ms(pair) -> str:
    from ..reports.plots import mean_sem_cell

    return mean_sem_cell(*pair)


def sensitivity_table(variants: dict[str, list[dict]], warn_as: str = "rover-ipp plot") -> str:
    """Markdown: one section a variant (folder name: results), then the claims across them. One
    line on stderr, ``WARN_AS: warning: ...``, warns if the runs it pools were made with
    differing software or machines (:func:`~evaluation.core.provenance.provenance_warning`)."""
    from planners import OBJECTIVES

    from ..core.provenance import warn_if_provenance_differs
    from ..reports.plots import FALLBACK_NOTE, REACHED_NOTE

    warn_if_provenance_differs([r for runs in variants.values() for r in runs], warn_as)
    summaries = {name: variant_summary(runs) for name, runs in variants.items()}
    lines = ["# Sensitivity of the paper's comparison", "",
             "Mean ± SEM over seeds; regret is simple regret; the Pareto set is over the final RMSE "
             "and regret means; aEFE − EFE is paired by seed (negative: aEFE better).", ""]
    claims = []
    for name, s in summaries.items():
        lines += [f"## {s['label']} (`{name}`)", "",
                  f"| method | runs | final RMSE | final regret | runs with final regret > {HIGH_REGRET} "
                  "| RMSE at 100 m | fallbacks (cycles) |", "|---|---|---|---|---|---|---|"]
        for m, v in s["methods"].items():
            lines.append(f"| {OBJECTIVES.label(m)} | {v['runs']} | {_ms(v['rmse'])} | {_ms(v['regret'])} "
                         f"| {v['high_regret']} | {v['rmse_100_cell']} | {v['fallbacks_cell']} |")
        lines += ["", REACHED_NOTE + " " + FALLBACK_NOTE, "",
                  "Pareto set: " + ", ".join(OBJECTIVES.label(m) for m in s["pareto"]) + "."]
        if "aefe_minus_efe" in s:
            d = s["aefe_minus_efe"]
            lines.append(f"aEFE − EFE over {s['paired_seeds']} paired seeds: RMSE {_ms(d['rmse'])}, "
                         f"regret {_ms(d['regret'])}.")
        lines.append("")
        if "claims" in s:
            claims.append((s["label"], s["claims"]))
    if claims:
        names = list(claims[0][1])
        lines += ["## The paper's claims under each setting", "",
                  "| setting | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for label, c in claims:
            lines.append(f"| {label} | " + " | ".join("yes" if c[n] else "no" for n in names) + " |")
        lines += ["", "| claim | holds in |", "|---|---|"]
        for n in names:
            lines.append(f"| {n} | {sum(c[n] for _, c in claims)} of {len(claims)} settings |")
        lines.append("")
    return "\n".join(lines)


def sensitivity_figure(variants: dict[str, list[dict]], path: Path) -> Path:
    """:func:`sensitivity_plot` written to ``path`` as PNG, atomically (OutputError if it cannot)."""
    from ..runs.results_io import save_figure_atomic

    return save_figure_atomic(sensitivity_plot(variants), path, dpi=120)


def sensitivity_plot(variants: dict[str, list[dict]]):
    """One panel a variant: each method's final RMSE against final regret, mean ± SEM (a
    matplotlib Figure)."""
    import matplotlib.pyplot as plt

    from planners import OBJECTIVES

    from ..reports.plots import readable_symlog

    summaries = [variant_summary(runs) for runs in variants.values()]
    cols = min(5, len(summaries))
    rows = -(-len(summaries) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False, sharex=True, sharey=True)
    for ax, s in zip(axes.flat, summaries):
        for m, v in s["methods"].items():
            ax.errorbar(v["rmse"][0], v["regret"][0], xerr=v["rmse"][1], yerr=v["regret"][1], fmt="o",
                        ms=4, capsize=2, label=OBJECTIVES.label(m))
        ax.set_title(s["label"], fontsize=8)
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(summaries):]:
        ax.set_visible(False)
    for ax in axes.flat[:len(summaries)]:  # once every panel holds its data (the y axes are shared)
        readable_symlog(ax, 1e-2)
    for ax in axes[-1]:
        ax.set_xlabel("final RMSE")
    for ax in axes[:, 0]:
        ax.set_ylabel("final simple regret")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def study_configs(seeds: int = 20, budget: float | None = None, variants=None) -> list[EpisodeConfig]:
    """The runs of each of ``variants`` (names of :data:`VARIANTS`, default all), in order, with
    ``budget`` m (default the episode default) for every variant."""
    return [c for configs in _plan(variants or list(VARIANTS), seeds, budget).values() for c in configs]


def _plan(names: list[str], seeds: int, budget: float | None) -> dict[str, list[EpisodeConfig]]:
    return {name: variant_configs({**VARIANTS[name], **({} if budget is None else {"budget": budget})}, seeds)
            for name in names}


def run_study(out: Path, variants=None, seeds: int = 20, budget: float | None = None, workers: int = 2,
              show_progress: bool = True, report=print) -> int:
    """Each of ``variants`` (default all) a sweep of its own into ``out/<variant>`` (resuming),
    every run checked first; ``report(line)`` told of each variant, each failure one line on
    stderr; returns the failures."""
    from ..runs.sweep import run_sweep

    plan = _plan(list(variants or VARIANTS), seeds, budget)
    study_folder(out)
    failed = 0
    for name, configs in plan.items():
        summary = run_sweep(configs, out / name, workers=workers, show_progress=show_progress)
        failed += len(summary.failed)
        report(f"sensitivity {name}: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
               f"{len(summary.failed)} failed -> {out / name}")
        for run, why in summary.failed.items():
            print(f"failed: {name}/{run}: {why}", file=sys.stderr)
    return failed


def sensitivity_report(out: Path, warn_as: str = "rover-ipp plot") -> str:
    """``sensitivity.md`` (returned) and ``sensitivity.png`` from the variant folders of ``out``
    (nothing is rerun), read as ``rover-ipp plot`` reads results (what is not a result of this
    version is skipped, one line on stderr each, ``WARN_AS: ...``); a variant is a folder
    holding results, in :data:`VARIANTS`' order, then by name. ValueError if none holds any."""
    from ..runs.results_io import ensure_writable_dir, figure_png, write_bytes_atomic, write_text_atomic

    out = Path(out)
    _, folders, older = read_results_folders(out, warn_as)
    if not folders:
        raise ValueError(f"no results JSON files in {out}" + (f" but {len(older)} of an older rover-ipp" if older else ""))
    order = list(VARIANTS)
    runs = {d.name: folders[d] for d in sorted(
        folders, key=lambda d: (order.index(d.name) if d.name in order else len(order), d.name))}
    ensure_writable_dir(out)
    table = sensitivity_table(runs, warn_as)
    image = figure_png(sensitivity_plot(runs), dpi=120)  # rendered before anything is written
    write_text_atomic(out / "sensitivity.md", table)
    write_bytes_atomic(out / "sensitivity.png", image)
    return table


def holds(directory: Path) -> bool:
    """A sensitivity folder: a folder of variant sweeps, that is results JSON in a folder of it
    and no result of this version of its own (``rover-ipp plot`` tabulates the variants)."""
    directory = Path(directory)
    if not directory.is_dir() or not any(next(d.glob("*.json"), None) is not None
                                         for d in directory.iterdir() if d.is_dir()):
        return False
    if next(directory.glob("*.json"), None) is None:
        return True
    from ..reports.plots import older_version
    from ..runs.results_io import scan_results

    return not any(older_version(data) is None for _, data in scan_results(directory)[0])


def add_arguments(parser) -> None:
    """``rover-ipp sensitivity``'s flags."""
    from ..core.config import EpisodeConfig

    parser.add_argument("--variants", default="all", help="'all' or a comma list of "
                        f"{', '.join(VARIANTS)} (default %(default)s)")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..S-1 (default %(default)s)")
    parser.add_argument("--budget", type=float, default=EpisodeConfig().budget,
                        help="travel budget B, m, for every variant (default %(default)s)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default %(default)s)")
    parser.add_argument("--out", type=out_dir, default=Path("results/sensitivity"),
                        help="output directory (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def command(args) -> int:
    """``rover-ipp sensitivity``: every input checked, then each variant's sweep."""
    from ..core.config import ConfigError, EpisodeConfig
    from ..core.settings import check_at_most
    from ..core.experiment import MAX_SEEDS
    from ..runs.sweep import MAX_WORKERS

    names = comma_list(args.variants, VARIANTS, "variant")
    check_flag(next(p for p, _ in EpisodeConfig.settings() if p.name == "budget"), "--budget", args.budget)
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    check_at_most("--seeds", args.seeds, MAX_SEEDS, "each run's config is held in memory")
    check_at_most("--workers", args.workers, MAX_WORKERS, "each a process of a few hundred MB")
    failed = run_study(args.out, names, args.seeds, args.budget, args.workers, not args.no_progress)
    return 1 if failed else 0


STUDY = Study(*LISTED["sensitivity"], configs=study_configs, run=run_study, report=sensitivity_report,
              figure=sensitivity_plot, outputs=("sensitivity.md", "sensitivity.png"), holds=holds,
              add_arguments=add_arguments, command=command)
