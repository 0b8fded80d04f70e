"""The horizon study: where do exact gradients beat evolution?

``rover-ipp horizons`` runs, for n in :data:`HORIZONS` via-points and each of :data:`PLANNERS`,
aEFE and EFE, twice: at each planner's default settings, and at equal planning time
(:data:`EQUAL_TIME_S` a cycle for every planner, counted as work, :mod:`planners.calibration`).
The missions are the shipped experiments ``horizons`` and ``horizons_equal_time``:

* missions: ``seeds`` kinematic missions each (``OUT/<mode>/missions``), for final RMSE and
  regret, RMSE at 100 m and planning time per mission;
* cycles on identical beliefs: ``compare-planners``' replays of DE missions
  (``OUT/<mode>/cycles-n<n>``), for J / J(DE) quartiles, feasibility and time per cycle.

Both resume. :func:`horizon_report` then writes ``OUT/horizons.md`` and ``OUT/horizons.png``.
The study's interface is :data:`STUDY` (:class:`~evaluation.studies.base.Study`). This module
imports only the standard library and light modules when it loads; its functions import the
rest.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from . import LISTED
from .base import Study, add_study_arguments, check_study_arguments, run_then_report
from .compare import CHALLENGERS, fallbacks_in_summary, replay_all

if TYPE_CHECKING:
    from ..core.config import EpisodeConfig

EXPERIMENTS = {"default": "horizons", "equal-time": "horizons_equal_time"}  # the shipped missions
_SHIPPED = Path(__file__).resolve().parents[1] / "experiments"  # read as TOML: no core import to load this
_DEFAULT, _EQUAL_TIME = (tomllib.loads((_SHIPPED / f"{EXPERIMENTS[mode]}.toml").read_text())
                         for mode in ("default", "equal-time"))
HORIZONS = tuple(_DEFAULT["horizon"])
PLANNERS = tuple(_DEFAULT["planners"])
OBJECTIVES = tuple(_DEFAULT["objectives"])
EQUAL_TIME_S = _EQUAL_TIME["planning_time"]  # about five DE cycles at n = 3
MODES = {"default": None, "equal-time": EQUAL_TIME_S}


def mission_configs(mode: str, seeds: int, budget: float = 200.0) -> list[EpisodeConfig]:
    """The missions of ``mode`` (its shipped experiment file), with ``seeds`` and ``budget``."""
    from ..core.experiment import experiment_configs, read_experiment

    return experiment_configs({**read_experiment(EXPERIMENTS[mode]), "seeds": seeds, "budget": budget})


def replay_configs(horizon: int, seeds: int, planning_time: float | None, budget: float = 200.0) -> list[EpisodeConfig]:
    """The DE episodes whose cycles are replayed at ``horizon`` via-points."""
    from ..core.experiment import experiment_configs

    experiment = {"objectives": list(OBJECTIVES), "planners": ["de"], "seeds": seeds, "horizon": horizon,
                  "budget": budget}
    if planning_time is not None:
        experiment["planning_time"] = planning_time
    return experiment_configs(experiment)


def run_study(out: Path, seeds: int = 20, replay_seeds: int = 5, workers: int = 2, budget: float = 200.0,
              show_progress: bool = True, report=print) -> int:
    """Every mission and replay of the study into ``out`` (resuming); returns the failures."""
    from ..runs.results_io import refuse_other_settings
    from ..runs.sweep import run_sweep

    failed = 0
    for mode in MODES:
        refuse_other_settings(mission_configs(mode, seeds, budget), out / mode / "missions", _cell)
    for mode, planning_time in MODES.items():
        summary = run_sweep(mission_configs(mode, seeds, budget), out / mode / "missions", workers=workers,
                            show_progress=show_progress)
        failed += len(summary.failed)
        report(f"horizons {mode} missions: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
               f"{len(summary.failed)} failed")
        for n in HORIZONS:
            replay_all(replay_configs(n, replay_seeds, planning_time, budget), out / mode / f"cycles-n{n}",
                       warn_as=None)  # the report warns, over the missions and the replays together
            report(f"horizons {mode} cycles at n = {n}: done")
    return failed


def _cell(config: dict) -> tuple:
    """A mission's cell of the study: planner, objective and via-points."""
    return config["planner"], config["objective"], config["horizon"]


def horizon_report(out: Path, seeds: int | None = None) -> str:
    """``horizons.md`` (returned) and ``horizons.png`` from a study folder; the missions of
    seeds below ``seeds`` only, when given (so both modes compare the same seeds). One line on
    stderr warns if the missions and replays it pools were made with differing software or
    machines (:func:`~evaluation.core.provenance.provenance_warning`)."""
    import numpy as np

    from ..core.provenance import warn_if_provenance_differs
    from ..reports.plots import (FALLBACK_NOTE, REACHED_NOTE, curves_on_grid, fallbacks_cell, mean_sem,
                                 mean_sem_cell, reached_cell)
    from ..runs.results_io import figure_png, read_json_object, study_cells, write_bytes_atomic, write_text_atomic

    lines = ["# DE against CasADi across planning horizons", ""]
    pooled = []  # every mission and replay read, for the provenance warning
    ratios = {}  # (mode, planner, n) -> median J / J(DE) per cycle
    finals = {}  # (mode, planner, objective, n) -> (rmse mean, sem)
    for mode, planning_time in MODES.items():
        title = "default settings" if planning_time is None else f"equal planning time, {planning_time * 1e3:.0f} ms a cycle"
        lines += [f"## {title}", "", "Per cycle, on the identical beliefs of DE missions (aEFE and EFE pooled):", "",
                  "| n | planner | J / J(DE), quartiles | beats DE | feasible | time median | fallbacks (cycles) |",
                  "|---|---|---|---|---|---|---|"]
        for n in HORIZONS:
            summary = read_json_object(out / mode / f"cycles-n{n}" / "summary.json")
            if summary is None:
                continue
            replays = (read_json_object(p) for p in sorted((out / mode / f"cycles-n{n}").glob("replay_*.json")))
            pooled += [r for r in replays if r is not None]
            lines.append(f"| {n} | de | 1 | - | {summary['de']['feasible']:.0%} | {summary['de']['time_median_s'] * 1e3:.0f} ms "
                         f"| {fallbacks_in_summary(summary, 'de')} |")
            for name in CHALLENGERS:
                e = summary[name]
                q = e["ratio_to_de_quartiles"]
                ratios[(mode, name, n)] = q[1] if q else float("nan")
                quart = " / ".join(f"{v:.2f}" for v in q) if q else "n/a"
                lines.append(f"| {n} | {name} | {quart} | {e['wins_over_de']:.0%} | {e['feasible']:.0%} "
                             f"| {e['time_median_s'] * 1e3:.0f} ms | {fallbacks_in_summary(summary, name)} |")
        groups = study_cells(out / mode / "missions", _cell, seeds)
        pooled += [r for runs in groups.values() for r in runs]
        lines += ["", "Per mission (kinematic, mean ± SEM over seeds):", "",
                  "| objective | n | planner | runs | final RMSE | final regret | RMSE at 100 m | planning time [s] "
                  "| fallbacks (cycles) |", "|---|---|---|---|---|---|---|---|---|"]
        for objective in OBJECTIVES:
            for n in HORIZONS:
                for planner in PLANNERS:
                    runs = groups.get((planner, objective, n), [])
                    if not runs:
                        continue
                    cells = []
                    for values in ([r["metrics"]["rmse"][-1] for r in runs], [r["metrics"]["simple_regret"][-1] for r in runs],
                                   [sum(r["plan_times_s"]) for r in runs]):
                        m, s = map(float, mean_sem(np.asarray(values, dtype=float)))
                        cells.append((m, s))
                    at_100 = reached_cell(curves_on_grid(runs, "rmse", np.array([100.0]))[:, 0])
                    finals[(mode, planner, objective, n)] = cells[0]
                    lines.append(f"| {objective} | {n} | {planner} | {len(runs)} | {mean_sem_cell(*cells[0])} | "
                                 f"{mean_sem_cell(*cells[1])} | {at_100} | {mean_sem_cell(*cells[2], '{:.1f}')} "
                                 f"| {fallbacks_cell(runs)} |")
        lines += ["", REACHED_NOTE + " " + FALLBACK_NOTE + " Per cycle: the cycles whose plan was a fallback, "
                  "of those replayed.", ""]
    warn_if_provenance_differs(pooled, "rover-ipp horizons")
    text = "\n".join(lines) + "\n"
    image = figure_png(_figure(ratios, finals), dpi=110)  # rendered before anything is written
    write_text_atomic(out / "horizons.md", text)
    write_bytes_atomic(out / "horizons.png", image)
    return text


def _figure(ratios: dict, finals: dict):
    """The study's figure (a matplotlib Figure) from :func:`horizon_report`'s ``ratios``
    (mode, planner, n) -> median J / J(DE) a cycle, and ``finals`` (mode, planner, objective,
    n) -> (final RMSE mean, SEM)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    styles = {"default": "-", "equal-time": "--"}
    for mode, style in styles.items():
        for name, colour in zip(CHALLENGERS, ("tab:orange", "tab:green")):
            ys = [ratios.get((mode, name, n), np.nan) for n in HORIZONS]
            axes[0].plot(HORIZONS, ys, style, marker="o", color=colour, label=f"{name}, {mode}")
        for ax, objective in zip(axes[1:], OBJECTIVES):
            for planner, colour in zip(PLANNERS, ("tab:blue", "tab:orange", "tab:green")):
                cells = [finals.get((mode, planner, objective, n), (np.nan, np.nan)) for n in HORIZONS]
                ax.errorbar(HORIZONS, [c[0] for c in cells], yerr=[c[1] for c in cells], fmt=style, marker="o",
                            color=colour, capsize=2, label=f"{planner}, {mode}")
    axes[0].axhline(1.0, color="grey", lw=0.8)
    axes[0].set_title("per cycle: median J / J(DE) on identical beliefs")
    for ax, objective in zip(axes[1:], OBJECTIVES):
        ax.set_title(f"{objective}: final map RMSE (mean ± SEM)")
    for ax in axes:
        ax.set_xlabel("via-points n")
        ax.set_xticks(HORIZONS)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def study_configs(seeds: int = 20, replay_seeds: int = 5, budget: float = 200.0) -> list[EpisodeConfig]:
    """The study's episodes: the missions of every mode, then the DE episodes replayed."""
    missions = [c for mode in MODES for c in mission_configs(mode, seeds, budget)]
    return missions + [c for planning_time in MODES.values() for n in HORIZONS
                       for c in replay_configs(n, replay_seeds, planning_time, budget)]


def add_arguments(parser) -> None:
    """``rover-ipp horizons``' flags."""
    parser.add_argument("--replay-seeds", type=int, default=5, help="DE missions replayed per cycle a setting "
                        "(default %(default)s)")
    add_study_arguments(parser, Path("results/horizons"), "travel budget B, m")


def command(args) -> int:
    """``rover-ipp horizons``: the input checked, the study run (resuming), its report."""
    check_study_arguments(args, ("seeds", "replay_seeds", "workers"))
    return run_then_report(STUDY, args.out, args.seeds, replay_seeds=args.replay_seeds, workers=args.workers,
                           budget=args.budget, show_progress=not args.no_progress)


STUDY = Study(*LISTED["horizons"], configs=study_configs, run=run_study, report=horizon_report, figure=_figure,
              outputs=("horizons.md", "horizons.png"), modes=tuple(MODES), add_arguments=add_arguments,
              command=command)
