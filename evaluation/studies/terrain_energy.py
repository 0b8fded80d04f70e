"""The energy study: on the ``craters`` terrain with the ``crater-ice`` field, does an energy-
and terrain-aware EFE planner map more per watt-hour than today's per-metre one?

``rover-ipp energy`` runs aEFE and EFE on one battery of ``--budget`` Wh (an energy budget, the
same for every arm; the world stops the rover when it is spent) in three arms:

* ``per-metre``: today's planner, EFE per metre, planning the metres the energy left drives on
  the flat (``plan_cost = "distance"``), no slope limit;
* ``per-Wh``: EFE per joule (per Wh: ``plan_cost = "energy"``), no slope limit;
* ``per-Wh, slope limit``: EFE per joule within the default slope limit (``max_slope``,
  20 degrees).

in the kinematic world (the calibrated energy model is its energy; ``--seeds`` seeds) and in
MuJoCo (the physics measures it; ``--mujoco-seeds``), into ``OUT/kinematic/missions`` and
``OUT/mujoco/missions``. :func:`energy_report` writes ``OUT/energy.md`` and ``OUT/energy.png``:
RMSE and regret against the energy spent, the readings, the distance, flips and stalls, slope
violations (steps whose driven path's footprint tilt passed the default limit), the energy
model's error over the missions, and paired differences between the arms, seed by seed.

The study's interface is :data:`STUDY` (:class:`~evaluation.studies.base.Study`). This module
imports only the standard library and light modules when it loads.
"""

from __future__ import annotations

from pathlib import Path

from . import LISTED
from .base import Study, add_study_arguments, check_study_arguments, comma_list, run_then_report

WORLDS = ("kinematic", "mujoco")
METHODS = ("aefe", "efe")
# arm -> (plan_cost, max_slope), in the report's order
ARMS = {"per-metre": ("distance", 90.0), "per-Wh": ("energy", 90.0), "per-Wh, slope limit": ("energy", None)}
BUDGET_WH = 15.0
FRACTIONS = (1 / 3, 2 / 3)  # of the battery: the report's columns at equal energy
PAIRS = (("per-Wh, slope limit", "per-metre"), ("per-Wh, slope limit", "per-Wh"), ("per-Wh", "per-metre"))


def mission_configs(world: str, seeds: int, budget: float = BUDGET_WH) -> list:
    """The missions in ``world``: each method, arm and seed on the crater terrain."""
    from ..core.config import EpisodeConfig
    from ..core.settings import DEFAULT_MAX_SLOPE_DEG

    configs = []
    for method in METHODS:
        for plan_cost, max_slope in ARMS.values():
            for seed in range(seeds):
                configs.append(EpisodeConfig(
                    objective=method, world=world, seed=seed, terrain="craters", field="crater-ice",
                    budget=budget, budget_kind="energy", plan_cost=plan_cost,
                    max_slope=DEFAULT_MAX_SLOPE_DEG if max_slope is None else max_slope).validate_with_field())
    return configs


def study_configs(seeds: int = 20, budget: float = BUDGET_WH, mujoco_seeds: int = 10, worlds=WORLDS) -> list:
    """Every mission of the study."""
    return [c for world in worlds for c in mission_configs(world, seeds if world == "kinematic" else mujoco_seeds,
                                                             budget)]


def arm_of(config: dict) -> str:
    """The arm of a mission's config."""
    from ..core.settings import DEFAULT_MAX_SLOPE_DEG

    plan_cost, max_slope = config.get("plan_cost"), config.get("max_slope", DEFAULT_MAX_SLOPE_DEG)
    for arm, (cost, slope) in ARMS.items():
        if cost == plan_cost and (slope if slope is not None else DEFAULT_MAX_SLOPE_DEG) == max_slope:
            return arm
    raise ValueError(f"a mission of plan_cost {plan_cost!r} and max_slope {max_slope!r} is of no arm of the "
                     "energy study")


def _cell(config: dict) -> tuple:
    return config["objective"], arm_of(config)


def run_study(out: Path, seeds: int = 20, workers: int = 2, budget: float = BUDGET_WH, mujoco_seeds: int = 10,
              worlds=WORLDS, show_progress: bool = True, report=print) -> int:
    """Every mission into ``out/<world>/missions`` (resuming); returns the failures."""
    from ..runs.results_io import refuse_other_settings
    from ..runs.sweep import run_sweep

    plans = {world: mission_configs(world, seeds if world == "kinematic" else mujoco_seeds, budget) for world in worlds}
    for world, configs in plans.items():
        refuse_other_settings(configs, out / world / "missions", _cell)
    failed = 0
    for world, configs in plans.items():
        summary = run_sweep(configs, out / world / "missions", workers=workers, show_progress=show_progress)
        failed += len(summary.failed)
        report(f"energy {world}: {len(summary.ran)} ran, {len(summary.skipped)} already finished, "
               f"{len(summary.failed)} failed")
    return failed


# --------------------------------------------------------------------------------------------
def mission_figures(result: dict, limit_deg: float) -> dict:
    """One mission's figures: final RMSE and regret, readings, distance (m), energy (Wh),
    flips, stalls (steps stuck or timed out), slope violations (steps whose driven path's
    footprint tilt passed ``limit_deg``) and the steepest tilt driven (degrees), and each
    step's relative error of the predicted energy (where a prediction and a step's energy
    exist)."""
    plans = result["plans"]
    statuses = [p["step_status"] for p in plans]
    tilts = [p.get("max_tilt_deg", 0.0) for p in plans]
    errors = [abs(p["predicted_energy"] - p["step_energy"]) / p["step_energy"] for p in plans
              if p.get("predicted_energy") is not None and p.get("step_energy", 0.0) > 0
              and p["step_status"] in ("reached", "budget")]
    return {"rmse": result["metrics"]["rmse"][-1], "regret": result["metrics"]["simple_regret"][-1],
            "readings": len(result["samples"]), "distance": result["path_length"], "energy": result["energy"],
            "flips": statuses.count("flipped"), "stalls": statuses.count("stuck") + statuses.count("timeout"),
            "violations": sum(t > limit_deg for t in tilts), "steepest": max(tilts, default=0.0),
            "errors": errors}


def metric_at_energy(result: dict, metric: str, energy):
    """``metric`` (``rmse`` or ``simple_regret``) once the mission had spent ``energy`` Wh (a
    number, or an array of them: then an array): its last value at or before it. A mission
    that ended before (its battery spent to within a step's floor, or a rover stopped) keeps
    its last map: the value carries on."""
    import numpy as np

    spent = np.asarray(result["metrics"]["energy"], dtype=float)
    k = np.maximum(np.searchsorted(spent, energy, side="right") - 1, 0)
    values = np.asarray(result["metrics"][metric], dtype=float)[k]
    return float(values) if np.ndim(values) == 0 else values


def _groups(out: Path, seeds: int | None) -> dict:
    """``world -> {(method, arm): runs}`` of the study folder."""
    from ..runs.results_io import study_cells

    groups = {}
    for world in WORLDS:
        folder = out / world / "missions"
        if folder.is_dir():
            groups[world] = study_cells(folder, _cell, seeds if world == "kinematic" else None)
    if not groups:
        raise ValueError(f"{out} holds no missions of the energy study (OUT/kinematic/missions or OUT/mujoco/missions)")
    return groups


def energy_report(out: Path, seeds: int | None = None) -> str:
    """``energy.md`` (returned) and ``energy.png`` from a study folder."""
    import numpy as np

    from ..core.settings import DEFAULT_MAX_SLOPE_DEG
    from ..core.provenance import warn_if_provenance_differs
    from ..reports.plots import mean_sem, mean_sem_cell
    from ..runs.results_io import figure_png, write_bytes_atomic, write_text_atomic

    groups = _groups(out, seeds)
    every = [r for cells in groups.values() for runs in cells.values() for r in runs]
    warn_if_provenance_differs(every, "rover-ipp energy")
    budget = max(r["config"]["budget"] for r in every)
    limit = DEFAULT_MAX_SLOPE_DEG
    cell = lambda values, fmt="{:.3f}": mean_sem_cell(*map(float, mean_sem(np.array(values, dtype=float))), fmt)
    lines = ["# Energy and terrain: EFE per metre against EFE per Wh, on craters", "",
             f"One battery of {budget:g} Wh for every arm (an energy budget: the world stops the rover when it is "
             "spent), the `craters` terrain and the `crater-ice` field (its maxima in the crater floors, behind walls "
             f"of 29-35 degrees with one gentle breach each). Arms: **per-metre** (today's planner: EFE per metre, "
             "planning the metres the energy left drives on the flat, no slope limit), **per-Wh** (EFE per Wh of the "
             f"calibrated energy model, no slope limit), **per-Wh, slope limit** (the same within {limit:g} degrees). "
             "The per-metre arm plans without the per-Wh arms' 10% reserve on the predicted energy: it predicts none. "
             "Mean ± SEM over seeds; a violation is a step whose driven path's footprint tilt passed "
             f"{limit:g} degrees; stalls are steps that ended stuck or timed out; the model error is the energy "
             "model's relative error on each step's energy (drive and reading) against what the world measured: in the "
             "kinematic world the model is the world's energy, so only the spline against the polyline driven "
             "differs there.", ""]
    for world, cells in groups.items():
        at = [budget * f for f in FRACTIONS]
        lines += [f"## {world}", "",
                  "| method | arm | runs | RMSE at " + " / ".join(f"{e:.0f}" for e in at) + " Wh | final RMSE | "
                  "regret at " + " / ".join(f"{e:.0f}" for e in at) + " Wh | final regret | readings | distance [m] | "
                  "energy [Wh] | flips | stalls | slope violations (runs) | steepest [deg] | model error median / p90 |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for (method, arm), runs in sorted(cells.items(), key=lambda kv: (METHODS.index(kv[0][0]), list(ARMS).index(kv[0][1]))):
            figures = [mission_figures(r, limit) for r in runs]
            column = lambda key: [f[key] for f in figures]
            rmse_at = " / ".join(cell([metric_at_energy(r, "rmse", e) for r in runs]) for e in at)
            regret_at = " / ".join(cell([metric_at_energy(r, "simple_regret", e) for r in runs]) for e in at)
            errors = np.concatenate([f["errors"] for f in figures]) if figures else np.array([])
            model = f"{100 * np.median(errors):.0f}% / {100 * np.percentile(errors, 90):.0f}%" if errors.size else "—"
            violations = sum(column("violations"))
            lines.append(
                f"| {method.upper() if method == 'efe' else 'aEFE'} | {arm} | {len(runs)} | {rmse_at} | {cell(column('rmse'))} | "
                f"{regret_at} | {cell(column('regret'))} | {cell(column('readings'), '{:.1f}')} | "
                f"{cell(column('distance'), '{:.1f}')} | {cell(column('energy'), '{:.2f}')} | {sum(column('flips'))} | "
                f"{sum(column('stalls'))} | {violations} ({sum(v > 0 for v in column('violations'))}) | "
                f"{max(column('steepest')):.1f} | {model} |")
        lines += ["", "Paired differences, seed by seed (the first arm less the second; negative is better for "
                  "both metrics):", "",
                  "| method | arms | pairs | final RMSE | final regret | readings |", "|---|---|---|---|---|---|"]
        for method in METHODS:
            for first, second in PAIRS:
                a = {r["config"]["seed"]: mission_figures(r, limit) for r in cells.get((method, first), [])}
                b = {r["config"]["seed"]: mission_figures(r, limit) for r in cells.get((method, second), [])}
                common = sorted(set(a) & set(b))
                if not common:
                    continue
                diff = lambda key: [a[s][key] - b[s][key] for s in common]
                lines.append(f"| {'aEFE' if method == 'aefe' else 'EFE'} | {first} − {second} | {len(common)} | "
                             f"{cell(diff('rmse'))} | {cell(diff('regret'))} | {cell(diff('readings'), '{:.1f}')} |")
        lines.append("")
    text = "\n".join(lines)
    image = figure_png(_figure(groups), dpi=110)
    write_text_atomic(out / "energy.md", text)
    write_bytes_atomic(out / "energy.png", image)
    return text


def _figure(groups: dict):
    """RMSE and regret against the energy spent, one row a world, one line a method and arm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..reports.plots import mean_sem, readable_symlog

    fig, axes = plt.subplots(len(groups), 2, figsize=(11, 4.2 * len(groups)), squeeze=False)
    styles = {"aefe": "-", "efe": "--"}
    colours = dict(zip(ARMS, ("tab:grey", "tab:blue", "tab:green")))
    for row, (world, cells) in enumerate(groups.items()):
        budget = max(r["config"]["budget"] for runs in cells.values() for r in runs)
        grid = np.linspace(0.0, budget, 121)
        for (method, arm), runs in sorted(cells.items()):
            for col, metric in enumerate(("rmse", "simple_regret")):
                values = np.array([metric_at_energy(r, metric, grid) for r in runs])
                mean, sem = mean_sem(values)
                axes[row, col].plot(grid, mean, styles[method], color=colours[arm],
                                    label=f"{'aEFE' if method == 'aefe' else 'EFE'}, {arm} (n={len(runs)})")
                axes[row, col].fill_between(grid, mean - sem, mean + sem, color=colours[arm], alpha=0.12)
        for col, title in enumerate(("Map RMSE", "Simple regret")):
            ax = axes[row, col]
            ax.set_xlabel("energy spent [Wh]")
            ax.set_title(f"{world}: {title} (mean ± SEM)")
            ax.grid(alpha=0.3)
            if col == 1:
                readable_symlog(ax, 1e-2)
        axes[row, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def add_arguments(parser) -> None:
    """``rover-ipp energy``'s flags."""
    add_study_arguments(parser, Path("results/energy"), "the battery every arm has, Wh")
    parser.set_defaults(budget=BUDGET_WH)
    parser.add_argument("--mujoco-seeds", type=int, default=10, help="missions a setting in MuJoCo (default %(default)s)")
    parser.add_argument("--worlds", default=",".join(WORLDS), help="the worlds, a comma list of kinematic, mujoco "
                        "(default %(default)s)")


def command(args) -> int:
    """``rover-ipp energy``: the input checked, the study run (resuming), its report."""
    from ..core.config import ConfigError, EpisodeConfig

    worlds = comma_list(args.worlds, WORLDS, "world")
    check_study_arguments(args, counts=("seeds", "workers", "mujoco_seeds"))
    try:
        EpisodeConfig(budget=args.budget, budget_kind="energy").validate()
    except ConfigError as err:
        raise ConfigError(f"--budget: {err}") from None
    return run_then_report(STUDY, args.out, args.seeds, workers=args.workers, budget=args.budget,
                           mujoco_seeds=args.mujoco_seeds, worlds=worlds, show_progress=not args.no_progress)


STUDY = Study(*LISTED["terrain_energy"], configs=study_configs, run=run_study, report=energy_report, figure=_figure,
              outputs=("energy.md", "energy.png"), modes=WORLDS, add_arguments=add_arguments, command=command)


def terrain_figure():
    """The study's ground (a matplotlib Figure): the ``craters`` heights, the ground the default
    slope limit forbids, and the ``crater-ice`` field's contours, each crater's breach marked."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from planners.energy import TerrainGrid
    from rover_env.terrain import EXTENT, crater_heights, crater_ice_field, crater_layout, height_at

    from ..core.settings import DEFAULT_MAX_SLOPE_DEG
    from ..reports.slope_map import draw_slope_map, slope_map

    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    heights = crater_heights()
    grid = np.stack(np.meshgrid(np.linspace(0, 20, 201), np.linspace(0, 20, 201)), axis=-1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    image = axes[0].imshow(height_at(heights, grid), origin="lower", extent=(0, 20, 0, 20), cmap="copper")
    fig.colorbar(image, ax=axes[0], label="height [m]")
    draw_slope_map(axes[0], slope_map(TerrainGrid(heights, (EXTENT, EXTENT)), DEFAULT_MAX_SLOPE_DEG, domain),
                   contours=False)
    for crater in crater_layout():
        tip = np.array(crater.centre) + 1.15 * crater.radius * np.array([math.cos(crater.breach), math.sin(crater.breach)])
        axes[0].annotate("", tip, crater.centre, arrowprops={"arrowstyle": "->", "color": "w"})
    axes[0].set_title(f"craters: steeper than {DEFAULT_MAX_SLOPE_DEG:g}° (red), breaches (arrows)")
    field = axes[1].imshow(crater_ice_field()(grid), origin="lower", extent=(0, 20, 0, 20), cmap="viridis")
    fig.colorbar(field, ax=axes[1], label="crater-ice (standardised)")
    draw_slope_map(axes[1], slope_map(TerrainGrid(heights, (EXTENT, EXTENT)), DEFAULT_MAX_SLOPE_DEG, domain),
                   contours=False)
    axes[1].set_title("the crater-ice field: the ice in the floors")
    for ax in axes:
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.tight_layout()
    return fig


if __name__ == "__main__":  # python -m evaluation.studies.terrain_energy docs/craters.png
    import sys

    terrain_figure().savefig(sys.argv[1], dpi=110)
