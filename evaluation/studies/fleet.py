"""The team study: does a team map and find the maximum sooner in time, and at what cost in
distance? With and without teammates' fantasies.

``rover-ipp fleet`` runs the shipped experiments ``fleet`` (aEFE, 1, 2 and 4 rovers, a 200 m
team budget, fantasies on) and ``fleet_no_fantasies`` (2 and 4 rovers, off) into
``OUT/fantasies-on`` and ``OUT/fantasies-off``, and :func:`fleet_report` writes
``OUT/fleet.md`` and ``OUT/fleet.png``: the map error and the regret against mission time and
against the team's distance, mean and SEM over seeds.

Every mission records its clock beside its metrics: MuJoCo's physics time, or, in the
kinematic world, a lone rover's or a team's steps timed by the same speed model
(:func:`rover_env.motion.drive_time`), so the two compare alike.

The study's interface is :data:`STUDY` (:class:`~evaluation.studies.base.Study`). This module
imports only the standard library and light modules when it loads; its functions import the
rest.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from . import LISTED
from .base import Study, add_study_arguments, check_study_arguments, out_dir, run_then_report

if TYPE_CHECKING:
    import numpy as np

EXPERIMENTS = {"fantasies-on": "fleet", "fantasies-off": "fleet_no_fantasies"}
TIMES = (120.0, 240.0, 360.0)  # s: the report's columns
LARGEST_TEAM = 4  # rovers: the study's largest team, which its world must be able to field


def mission_configs(mode: str, seeds: int, budget: float = 200.0, world: str = "kinematic"):
    """The missions of ``mode`` (``fantasies-on`` or ``-off``): the shipped experiment's, with
    ``seeds`` seeds, a ``budget`` m team budget, in ``world``."""
    from ..core.experiment import experiment_configs, read_experiment

    return experiment_configs({**read_experiment(EXPERIMENTS[mode]), "seeds": seeds, "budget": budget,
                               "worlds": [world]})


def run_study(out: Path, seeds: int = 20, workers: int = 2, budget: float = 200.0, show_progress: bool = True,
              report=print, world: str = "kinematic") -> int:
    """Every mission of the study in ``world`` into ``out`` (resuming); returns the failures."""
    from ..runs.results_io import refuse_other_settings
    from ..runs.sweep import run_sweep

    failed = 0
    for mode in EXPERIMENTS:
        refuse_other_settings(mission_configs(mode, seeds, budget, world), out / mode / "missions", _cell)
    for mode in EXPERIMENTS:
        summary = run_sweep(mission_configs(mode, seeds, budget, world), out / mode / "missions", workers=workers,
                            show_progress=show_progress)
        failed += len(summary.failed)
        report(f"fleet {mode}: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
               f"{len(summary.failed)} failed")
    return failed


def mission_times(result: dict) -> np.ndarray:
    """Mission time (s) at each entry of ``result['metrics']``: the world's clock (MuJoCo's
    physics, or the kinematic world's speed model, alone or in a team)."""
    import numpy as np

    return np.asarray(result["metrics"]["mission_time"], dtype=float)


def _on_grid(runs: list[dict], metric: str, grid: np.ndarray, axis: str) -> np.ndarray:
    """``(R, G)``: each run's metric as a step function of ``axis`` (``time``, s, or
    ``distance``, m) on ``grid``, NaN beyond the run's end: its last mission time, or its
    :func:`~evaluation.reports.plots.reach` in distance (a value is never carried past the mission)."""
    import numpy as np

    from ..reports.plots import reach

    rows = []
    for r in runs:
        x = mission_times(r) if axis == "time" else np.asarray(r["metrics"]["path_length"], dtype=float)
        end = x[-1] if axis == "time" else reach(r)
        y = np.asarray(r["metrics"][metric], dtype=float)
        rows.append(np.where(grid <= end, y[np.clip(np.searchsorted(x, grid, side="right") - 1, 0, len(y) - 1)],
                             np.nan))
    return np.array(rows)


def _cell(config: dict) -> tuple:
    """A mission's cell of the study: the team's size and whether it plans with fantasies."""
    return config.get("rovers", 1), config.get("team_fantasies", "on")


def _groups(out: Path, seeds: int | None) -> dict:
    """``label -> runs``: ``K = 1``, ``K = 2``, ... and ``K = 2, no fantasies``, ...; a folder
    mixing runs of one cell made with other settings is refused (ValueError)."""
    from ..runs.results_io import study_cells

    groups = {}
    for mode in EXPERIMENTS:
        for (k, fantasies), runs in study_cells(out / mode / "missions", _cell, seeds).items():
            groups[f"K = {k}" + (", no fantasies" if fantasies == "off" else "")] = runs
    return dict(sorted(groups.items(), key=lambda kv: (int(kv[0].split()[2].rstrip(",")), "no" in kv[0])))


def fleet_report(out: Path, seeds: int | None = None) -> str:
    """``fleet.md`` (returned) and ``fleet.png`` from a study folder. One line on stderr warns
    if the missions it pools were made with differing software or machines
    (:func:`~evaluation.core.provenance.provenance_warning`)."""
    import numpy as np

    from ..core.provenance import warn_if_provenance_differs
    from ..reports.plots import FALLBACK_NOTE, fallbacks_cell, mean_sem, mean_sem_cell, reached_cell
    from ..runs.results_io import figure_png, write_bytes_atomic, write_text_atomic

    groups = _groups(out, seeds)
    warn_if_provenance_differs([r for runs in groups.values() for r in runs], "rover-ipp fleet")
    worlds = sorted({r["config"]["world"] for runs in groups.values() for r in runs})
    budgets = sorted({r["config"]["budget"] for runs in groups.values() for r in runs})
    clock = ("time by the MuJoCo rover's speed model" if worlds == ["kinematic"] else "time by the physics")
    lines = [f"# Teams of rovers: one belief, one {' / '.join(f'{b:g}' for b in budgets)} m budget", "",
             f"aEFE, {', '.join(worlds)} world, mean ± SEM over seeds; {clock}.", "",
             "| team | runs | RMSE at " + " / ".join(f"{t:.0f}" for t in TIMES) + " s | regret at "
             + " / ".join(f"{t:.0f}" for t in TIMES) + " s | final RMSE | final regret | mission time [s] | "
             "team distance [m] | readings | waits | contacts | fallbacks (cycles) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    grid_t = np.array(TIMES)
    for label, runs in groups.items():
        rmse_t = [reached_cell(col) for col in _on_grid(runs, "rmse", grid_t, "time").T]
        regret_t = [reached_cell(col) for col in _on_grid(runs, "simple_regret", grid_t, "time").T]
        cells = [mean_sem_cell(*map(float, mean_sem(np.array(v, dtype=float))), fmt) for v, fmt in (
            ([r["metrics"]["rmse"][-1] for r in runs], "{:.3f}"), ([r["metrics"]["simple_regret"][-1] for r in runs], "{:.3f}"),
            ([mission_times(r)[-1] for r in runs], "{:.0f}"), ([r["path_length"] for r in runs], "{:.1f}"),
            ([len(r["samples"]) for r in runs], "{:.0f}"), ([(r.get("team") or {}).get("waits", 0) for r in runs], "{:.1f}"))]
        cells += [_contacts_cell(runs), fallbacks_cell(runs)]
        lines.append(f"| {label} | {len(runs)} | {' / '.join(rmse_t)} | {' / '.join(regret_t)} | " + " | ".join(cells) + " |")
    lines += ["", "A value at a mission time is shown only where every pooled mission lasted that long; "
              "`— (k/n reached)` counts the missions that did. " + FALLBACK_NOTE]
    text = "\n".join(lines) + "\n"
    image = figure_png(_figure(groups), dpi=110)  # rendered before anything is written
    write_text_atomic(out / "fleet.md", text)
    write_bytes_atomic(out / "fleet.png", image)
    return text


def _contacts_cell(runs: list[dict]) -> str:
    """Contacts between rovers over the runs, ``total (in N runs)``; ``-`` where the world has
    no bodies (the kinematic world) or a lone rover has none to touch."""
    counts = [(r.get("physics") or {}).get("rover_contacts") for r in runs]
    if any(c is None for c in counts):
        return "-"
    return f"{sum(counts)} (in {sum(c > 0 for c in counts)} runs)"


def _figure(groups: dict):
    """The study's figure (a matplotlib Figure) from :func:`_groups`' runs: each team's mean
    curve drawn only as far as all its missions went."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..reports.plots import mean_sem, readable_symlog

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    longest = max((mission_times(r)[-1] for runs in groups.values() for r in runs), default=1.0)
    budget = max((r["config"]["budget"] for runs in groups.values() for r in runs), default=1.0)
    for label, runs in groups.items():
        style = "--" if "no fantasies" in label else "-"
        for row, (axis, grid) in enumerate((("time", np.linspace(0.0, longest, 301)),
                                            ("distance", np.linspace(0.0, budget, 301)))):
            for col, metric in enumerate(("rmse", "simple_regret")):
                mean, sem = mean_sem(_on_grid(runs, metric, grid, axis))
                (line,) = axes[row, col].plot(grid, mean, style, label=f"{label} (n={len(runs)})")
                axes[row, col].fill_between(grid, mean - sem, mean + sem, color=line.get_color(), alpha=0.15)
    for row, xlabel in enumerate(("mission time [s]", "team distance [m]")):
        for col, title in enumerate(("Map RMSE", "Simple regret")):
            ax = axes[row, col]
            ax.set_xlabel(xlabel)
            ax.set_title(f"{title} (mean ± SEM)")
            ax.grid(alpha=0.3)
            if col == 1:
                readable_symlog(ax, 1e-2)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def study_configs(seeds: int = 20, budget: float = 200.0, world: str = "kinematic") -> list:
    """The study's missions: those of every mode, in ``world``."""
    return [c for mode in EXPERIMENTS for c in mission_configs(mode, seeds, budget, world)]


def add_arguments(parser) -> None:
    """``rover-ipp fleet``'s flags."""
    add_study_arguments(parser, None, "the team's travel budget B, m")
    parser.add_argument("--world", default="kinematic", help="the world the missions run in: kinematic or mujoco, or a "
                        "plug-in's with a fleet (default %(default)s; --out defaults to results/fleet, or "
                        "results/fleet-WORLD for another world)")


def command(args) -> int:
    """``rover-ipp fleet``: the input and the world checked, the study run (resuming), its report."""
    from ..core.components import WORLDS, team_problem
    from ..core.config import ConfigError

    check_study_arguments(args)
    if args.world not in WORLDS.names():
        raise ConfigError(f"--world: unknown world {args.world!r}; allowed: {', '.join(WORLDS.names())}")
    if team_problem(args.world, LARGEST_TEAM):
        raise ConfigError(f"--world: {team_problem(args.world, LARGEST_TEAM)}")
    if args.out is None:
        args.out = out_dir("results/fleet" if args.world == "kinematic" else f"results/fleet-{args.world}")
    return run_then_report(STUDY, args.out, args.seeds, workers=args.workers, budget=args.budget,
                           show_progress=not args.no_progress, world=args.world)


STUDY = Study(*LISTED["fleet"], configs=study_configs, run=run_study, report=fleet_report, figure=_figure,
              outputs=("fleet.md", "fleet.png"), modes=tuple(EXPERIMENTS), add_arguments=add_arguments,
              command=command)
