"""Paper-style figures and tables from results files.

* :func:`comparison_figure`: RMSE and simple regret against path length (or the energy
  drawn, :data:`X_AXES`), mean +- SEM over seeds, one line per method (the paper's Figure 4);
* :func:`final_table`: final values per method as markdown (with the mean total planning time
  of a run and the fallback cycles); :func:`along_table`: RMSE and regret at 50, 100 and 150 m,
  each shown only where every pooled run reached that length (:func:`reach`);
* :func:`run_figure`: one run like the paper's Figure 2 (truth, posterior mean, posterior std
  with the path, the objective map, the sample order, the error curves), with the ground
  steeper than the slope limit under the paths (:mod:`evaluation.reports.slope_map`);
* :func:`world_table`: the same methods in the kinematic and the MuJoCo world side by side
  (map errors, what was driven, tracking error, slip), and what the physics changed.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from planners import GPHyperparameters, GPPosterior, ObjectiveState, Standardisation, make_objective  # noqa: E402

from ..core.components import WORLDS, build_field, method_label, method_labels_in_order  # noqa: E402
from ..core.config import TEAM_DEFAULTS  # noqa: E402
from ..core.settings import COMPONENT_PARAMS, ENERGY_DEFAULTS, SCALING_DEFAULTS
from .slope_map import draw_slope_map, result_slope_map, terrain_file_problem  # noqa: E402

# The seed varies; the rest is in the label (a world's parameters with the world).
GROUPING_EXCLUDES = ("seed", "objective", "planner", "world", "world_params")


def settings_of(result: dict) -> dict:
    """What makes a run's experiment, less :data:`GROUPING_EXCLUDES`: its settings with input
    files by content (the recorded identity, when the result has one) and the package version;
    component parameters flattened as ``objective.tau2``."""
    identity = result.get("identity") or {"config": result["config"], "version": None}
    # A lone rover's record leaves the team settings out, a distance run's the energy settings,
    # an exact-belief run the belief's and the refit schedule's at their defaults.
    settings = {**TEAM_DEFAULTS, **ENERGY_DEFAULTS, **SCALING_DEFAULTS}
    for k, v in identity["config"].items():
        if k in COMPONENT_PARAMS and k not in GROUPING_EXCLUDES and isinstance(v, dict):
            settings.update({f"{COMPONENT_PARAMS[k][0]}.{name}": value for name, value in v.items()})
        elif k not in GROUPING_EXCLUDES:
            settings[k] = v
    if settings.get("terrain") == _default_terrain(result["config"].get("world", "kinematic")):
        del settings["terrain"]  # the world's own ground is the world's: a run on it is comparable across worlds
    return {**settings, "version": identity.get("version")}


def _default_terrain(world: str) -> str | None:
    """The ground the world called ``world`` stands on when ``terrain`` is unset (None for a
    world not registered here)."""
    try:
        return WORLDS.get(world).spec.default_terrain
    except Exception:  # a plug-in's world not installed here: its results group by what they recorded
        return None


def _shown(name: str, value, result: dict) -> str:
    if isinstance(value, dict) and "sha256" in value:  # an input file, by content
        return f"{name}={Path(result['config'][name]).name}@{value['sha256'][:8]}"
    if isinstance(value, dict) and value:  # a recorded table (the energy model): by a digest of it
        import hashlib

        return f"{name}@{hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:8]}"
    return f"{name}={value}"


def distinguishing_suffixes(experiments: list[list[dict]]) -> list[str]:
    """For groups of runs of one method: ``" {k=v, ...}"`` naming the settings in which each
    group differs from the others ("" when there is a single group)."""
    if len(experiments) < 2:
        return [""] * len(experiments)
    every = [settings_of(runs[0]) for runs in experiments]
    differing = sorted(k for k in set().union(*every)
                       if len({json.dumps(e.get(k), sort_keys=True) for e in every}) > 1)
    return [" {" + ", ".join(_shown(k, settings.get(k), runs[0]) for k in differing
                             if not (k in TEAM_DEFAULTS and k != "rovers" and settings.get("rovers", 1) == 1)) + "}"
            for runs, settings in zip(experiments, every)]  # a lone rover's label names no team setting


def group_runs(results: list[dict]) -> dict[str, list[dict]]:
    """Runs grouped by method and experiment (:func:`settings_of`), in the paper's order.

    Runs of one method but different settings are never pooled: each group is its own entry,
    its label followed by the settings that tell it apart from the method's other groups, e.g.
    ``aEFE {budget=20.0}``.
    """
    by_method = defaultdict(dict)
    for r in results:
        key = json.dumps(settings_of(r), sort_keys=True)
        by_method[method_label(r["config"])].setdefault(key, []).append(r)
    groups = {}
    for label, experiments in by_method.items():
        for suffix, runs in zip(distinguishing_suffixes(list(experiments.values())), experiments.values()):
            groups[label + suffix] = runs

    def order(label):
        base = label.split(" ")[0]
        keys = method_labels_in_order()
        return (keys.index(base) if base in keys else len(keys), label)
    return {k: groups[k] for k in sorted(groups, key=order)}


# The x axes the metrics are drawn against: the key of the metrics' series, the budget kind
# whose budget is in its unit, and the axis label.
X_AXES = {"distance": ("path_length", "distance", "path length [m]"),
          "energy": ("energy", "energy", "energy drawn [Wh]")}


def budget_kind_of(result: dict) -> str:
    """The run's budget kind (``distance`` for a run that recorded none: every run before
    energy budgets)."""
    return (result.get("config") or {}).get("budget_kind", "distance")


def reach(result: dict, x: str = "distance") -> float:
    """How far along the axis ``x`` (:data:`X_AXES`: m of path, a team's distance for a team;
    or Wh drawn) the run's metrics tell: its budget if it completed and its budget is in that
    unit (it spent its budget, so its last value holds up to the budget), else its last
    recorded value (a run that ended early knows nothing beyond where it stopped, and one
    whose budget limited the other quantity nothing beyond where it ended)."""
    key, kind, _ = X_AXES[x]
    last = float(result["metrics"][key][-1])
    budget = (result.get("config") or {}).get("budget")
    if str(result.get("status", "")).startswith("completed") and isinstance(budget, (int, float)) \
            and budget_kind_of(result) == kind:
        return max(last, float(budget))
    return last


def curves_on_grid(runs: list[dict], metric: str, grid: np.ndarray, x: str = "distance") -> np.ndarray:
    """``(runs, len(grid))``: each run's metric after its last measurement at or before each
    value ``grid`` of the axis ``x`` (path length m, or energy Wh; a step function; the initial
    fit holds at 0), and NaN beyond the run's :func:`reach`: a value is never carried past
    where the run ended."""
    grid = np.asarray(grid, dtype=float)
    out = np.empty((len(runs), len(grid)))
    for k, r in enumerate(runs):
        lengths = np.asarray(r["metrics"][X_AXES[x][0]])
        values = np.asarray(r["metrics"][metric], dtype=float)
        index = np.searchsorted(lengths, grid, side="right") - 1
        out[k] = np.where(grid <= reach(r, x), values[np.clip(index, 0, len(values) - 1)], np.nan)
    return out


def axis_problem(results: list[dict], x: str, names: list[str] | None = None) -> str | None:
    """Why the metrics of ``results`` (named ``names``) cannot be drawn against ``x``, in one
    line, or None: an unknown axis, or a run that recorded no energy (a distance budget's run in
    the kinematic world measures none)."""
    if x not in X_AXES:
        return f"unknown axis {x!r}; allowed: {', '.join(X_AXES)}"
    key = X_AXES[x][0]
    for k, r in enumerate(results):
        if key not in r["metrics"]:
            name = names[k] if names else f"run {k + 1}"
            return (f"{name} recorded no {x} (a distance budget's run in the kinematic world measures none); "
                    f"plot against distance, or rerun it with --budget-kind energy or in the mujoco world")
    return None


REACHED_NOTE = ("A value at a path length (or time) is shown only where every pooled run reached it; "
                "`— (k/n reached)` counts the runs that did. A run that completed reached every length up "
                "to its budget; one that ended early, only where it stopped.")
FALLBACK_NOTE = ("fallbacks: planning cycles whose plan ignored the objective (a straight-line fallback), "
                 "total over the pooled runs, with the number of runs that had any.")


def reached_cell(values, fmt: str = "{:.3f}") -> str:
    """A table cell of the value of each pooled run at one length or time (NaN for a run that
    did not reach it): ``mean ± sem`` if every run reached it, else ``— (k/n reached)``."""
    values = np.asarray(values, dtype=float)
    reached = int(np.sum(np.isfinite(values)))
    if reached < len(values) or not len(values):
        return f"— ({reached}/{len(values)} reached)"
    return mean_sem_cell(*map(float, mean_sem(values)), fmt)


def valued_cell(values, fmt: str = "{:.3f}") -> str:
    """A table cell of a quantity some runs have no value of (NaN: a run that planned no step,
    a world that measures no time): ``mean ± sem`` if every run has one, ``—`` if none has,
    else ``— (k/n runs)``."""
    values = np.asarray(values, dtype=float)
    valued = int(np.sum(np.isfinite(values)))
    if valued == len(values) and valued:
        return mean_sem_cell(*map(float, mean_sem(values)), fmt)
    return "—" if not valued else f"— ({valued}/{len(values)} runs)"


def fallbacks_of(result: dict) -> int | None:
    """The run's planning cycles whose plan ignored the objective: its ``fallbacks``, else the
    count of its plans marked ``fallback``; None if the run (an older version's) recorded
    neither."""
    if isinstance(result.get("fallbacks"), int):
        return int(result["fallbacks"])
    plans = result.get("plans") or []
    if plans and all(isinstance(p, dict) and "fallback" in p for p in plans):
        return int(sum(bool(p["fallback"]) for p in plans))
    return None


def fallbacks_cell(runs: list[dict]) -> str:
    """The fallback cycles of ``runs`` as a table cell (:data:`FALLBACK_NOTE`): ``0``, or
    ``total (in k runs)``; ``n/a (not recorded in k runs)`` when some runs did not count them."""
    counts = [fallbacks_of(r) for r in runs]
    missing = sum(c is None for c in counts)
    if missing:
        return f"n/a (not recorded in {missing} run{'s' if missing > 1 else ''})"
    total = sum(counts)
    return "0" if total == 0 else f"{total} (in {sum(c > 0 for c in counts)} of {len(runs)} runs)"


def readable_symlog(ax, linthresh: float) -> None:
    """A symlog y axis (linear within ``linthresh`` of 0) that always labels at least two
    major ticks: when the data span less than a decade, matplotlib's decade ticks fall outside
    the view and no label is shown, so plain evenly spaced ticks are used instead."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    ax.set_yscale("symlog", linthresh=linthresh)
    lo, hi = ax.get_ylim()
    shown = [t for t in ax.get_yticks() if lo <= t <= hi]
    if len(shown) < 2:
        ax.yaxis.set_major_locator(MaxNLocator(nbins=5, min_n_ticks=3))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))


def mean_sem(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over axis 0 (SEM NaN for a single run: it has none)."""
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, np.full_like(mean, np.nan, dtype=float)
    return mean, values.std(axis=0, ddof=1) / np.sqrt(len(values))


def mean_sem_cell(mean: float, sem: float, fmt: str = "{:.3f}") -> str:
    """``mean ± sem`` as a table cell; ``mean (one run)`` where there is no SEM, ``–`` for none."""
    if not np.isfinite(mean):
        return "–"
    return f"{fmt.format(mean)} (one run)" if not np.isfinite(sem) else f"{fmt.format(mean)} ± {fmt.format(sem)}"


def comparison_plot(results: list[dict], x: str = "distance"):
    """The comparison figure (a matplotlib Figure): RMSE and simple regret against path length
    (``x = "distance"``) or the energy drawn (``"energy"``, :data:`X_AXES`), mean ± SEM over
    each group's runs, each group's curve drawn only as far as all its runs reached
    (:func:`reach`): it ends where the shortest of them ends, never held flat beyond."""
    end = max(reach(r, x) for r in results)
    grid = np.linspace(0.0, end, 201)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, runs in group_runs(results).items():
        for ax, metric in zip(axes, ("rmse", "simple_regret")):
            curves = curves_on_grid(runs, metric, grid, x)
            mean, sem = mean_sem(curves)  # NaN where a run had ended: the line stops there
            (line,) = ax.plot(grid, mean, label=f"{label} (n={len(runs)})")
            ax.fill_between(grid, mean - sem, mean + sem, color=line.get_color(), alpha=0.2)
    for ax, title in zip(axes, ("Map RMSE", "Simple regret")):
        ax.set_xlabel(X_AXES[x][2])
        ax.set_title(f"{title} (mean $\\pm$ SEM, as far as every run went)")
        ax.grid(alpha=0.3)
    readable_symlog(axes[1], 1e-2)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def comparison_figure(results: list[dict], path: Path, x: str = "distance") -> Path:
    """:func:`comparison_plot` written to ``path`` as PNG, atomically (OutputError if it cannot
    be written)."""
    from ..runs.results_io import save_figure_atomic

    return save_figure_atomic(comparison_plot(results, x), path, dpi=130)


def final_table(results: list[dict]) -> str:
    """Markdown: final RMSE, simple regret (mean +- SEM), samples and path length per method."""
    rows = ["| method | runs | final RMSE | final simple regret | samples | path length [m] | planning time [s] "
            "| fallbacks (cycles) |", "|---|---|---|---|---|---|---|---|"]
    for label, runs in group_runs(results).items():
        rm, rs = mean_sem(np.array([r["metrics"]["rmse"][-1] for r in runs]))
        gm, gs = mean_sem(np.array([r["metrics"]["simple_regret"][-1] for r in runs]))
        samples = np.mean([len(r["samples"]) for r in runs])
        length = np.mean([r["path_length"] for r in runs])
        planning = np.mean([sum(r["plan_times_s"]) for r in runs])
        rows.append(f"| {label} | {len(runs)} | {mean_sem_cell(rm, rs)} | {mean_sem_cell(gm, gs)} "
                    f"| {samples:.0f} | {length:.1f} | {planning:.1f} | {fallbacks_cell(runs)} |")
    return "\n".join(rows) + "\n\n" + FALLBACK_NOTE + "\n"


ALONG_FRACTIONS = (0.25, 0.5, 0.75)  # of the budget: the path lengths along_table reads at


def along_lengths(results: list[dict]) -> tuple[float, ...]:
    """m of path :func:`along_table` reads at: :data:`ALONG_FRACTIONS` of the smallest distance
    budget pooled (50, 100 and 150 m of the paper's 200 m), or, where a run has an energy
    budget (Wh, not metres), of the longest path driven."""
    budgets = [r["config"].get("budget", 200.0) for r in results]
    if all(r["config"].get("budget_kind", "distance") == "distance" for r in results):
        scale = min(budgets)
    else:
        scale = max(r["path_length"] for r in results)
    return tuple(float(f"{scale * f:.3g}") for f in ALONG_FRACTIONS) if scale > 0 else (0.0,)


def along_table(results: list[dict], lengths=None) -> str:
    """Markdown: RMSE and simple regret at each of ``lengths`` m of path (default
    :func:`along_lengths`), mean +- SEM per method (each run's values after its last reading at
    or before that length), shown only where every pooled run reached that length, else
    ``— (k/n reached)`` (:data:`REACHED_NOTE`)."""
    grid = np.asarray(along_lengths(results) if lengths is None else lengths, dtype=float)
    head = " | ".join([f"RMSE at {grid[0]:g} m", *(f"{v:g} m" for v in grid[1:]),
                       f"regret at {grid[0]:g} m", *(f"{v:g} m" for v in grid[1:])])
    rows = [f"| method | {head} |", "|---" * (1 + 2 * len(grid)) + "|"]
    for label, runs in group_runs(results).items():
        cells = []
        for metric in ("rmse", "simple_regret"):
            cells += [reached_cell(column) for column in curves_on_grid(runs, metric, grid).T]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n\n" + REACHED_NOTE + "\n"


def final_posterior(result: dict):
    """The run's final belief, rebuilt from its samples and final hyperparameters: the exact
    posterior, or a sparse run's (``gp = "sparse"``) on its ``inducing_points``."""
    gp = result["final_gp"]
    points = np.array([[s["x"], s["y"]] for s in result["samples"]])
    values = np.array([s["value"] for s in result["samples"]])
    args = (np.array(gp["domain"]), points, values,
            GPHyperparameters(tuple(gp["lengthscales"]), gp["noise_variance"], gp.get("constant_mean", 0.0)),
            Standardisation(gp["y_mean"], gp["y_std"]))
    if result["config"].get("gp", "exact") == "sparse":
        from planners.sparse_gp import SparseGPPosterior

        return SparseGPPosterior.from_data(*args, inducing_points=result["config"]["inducing_points"])
    return GPPosterior.from_data(*args)


def field_problem(result: dict) -> str | None:
    """Why the field file ``result`` ran on cannot be trusted now, in a few words (``"no such
    file"``, ``"its content changed since the run"``), or None if its content still has the
    recorded sha256 (or the field is a registered one, built from its name: no file). The
    single-run figure draws the field, so it needs this check; the tables do not."""
    from ..core.components import is_field_file
    from ..core.inputs import recorded_file_problem

    return recorded_file_problem(result, "field") if is_field_file(result["config"].get("field")) else None


def older_version(result: dict) -> str | None:
    """What an older rover-ipp's result lacks that this version writes and ``plot`` needs to
    label and count it (the run identity, the fallback count, a setting), or None."""
    identity = result.get("identity")
    if not isinstance(identity, dict) or not isinstance(identity.get("config"), dict):
        return "no run identity"
    if fallbacks_of(result) is None:
        return "no fallback count"
    from ..core.config import EpisodeConfig

    missing = sorted(set(EpisodeConfig().to_dict()) - set(identity["config"]))
    if missing:
        return f"no setting {missing[0]}"
    return None


def run_figure(result: dict, path: Path, resolution: int = 100, x: str = "distance") -> Path:
    """:func:`run_plot` written to ``path`` as PNG, atomically (OutputError if it cannot)."""
    from ..runs.results_io import save_figure_atomic

    return save_figure_atomic(run_plot(result, resolution, x), path, dpi=110)


def run_plot(result: dict, resolution: int = 100, x: str = "distance"):
    """One run like the paper's Figure 2, as a matplotlib Figure; ``resolution`` grid points a
    side for the field and belief panels (the field from ``config['field']`` as it is now:
    check it first with :func:`field_problem`); its errors against path length, or against the
    energy drawn (``x = "energy"``). Where the terrain has ground steeper than the slope limit
    (:func:`~evaluation.reports.slope_map.result_slope_map`), the posterior-std and the sample-order
    (or team) panels show it in red under the paths, the latter with faint tilt contours."""
    config = result["config"]
    field = build_field(config["field"], config.get("field_params"))
    xs, ys, truth = field.grid(resolution)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx, gy], axis=-1)
    posterior = final_posterior(result)
    mean, var = posterior.predict(grid)
    samples = np.array([[s["x"], s["y"]] for s in result["samples"]])
    initial = np.array([s["initial"] for s in result["samples"]])
    executed = np.array(result["executed_path"])
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    team = result.get("team")
    terrain_problem = terrain_file_problem(result)  # the slope map is drawn from the terrain as it is now
    slope = None if terrain_problem else result_slope_map(result, [[xs[0], xs[-1]], [ys[0], ys[-1]]])

    fig, axes = plt.subplots(2, 4 if team else 3, figsize=(18.5 if team else 14, 8.4))
    panels = [(truth, "Ground truth f"), (mean, "Posterior mean"), (np.sqrt(var), "Posterior std")]
    vmin, vmax = truth.min(), truth.max()
    for ax, (image, title) in zip(axes[0], panels):
        kwargs = {"vmin": vmin, "vmax": vmax} if title != "Posterior std" else {}
        im = ax.imshow(image, origin="lower", extent=extent, cmap="viridis", **kwargs)
        fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_title(title)
    for plan in result["plans"]:
        segment = np.array(plan["first_segment"])
        axes[0, 2].plot(segment[:, 0], segment[:, 1], "w-", lw=0.8)
    axes[0, 2].plot(samples[~initial, 0], samples[~initial, 1], "r.", ms=3)
    axes[0, 2].plot(samples[initial, 0], samples[initial, 1], "c^", ms=6, label="Sobol seeds")
    forbidden = draw_slope_map(axes[0, 2], slope, contours=False)
    axes[0, 2].legend(handles=axes[0, 2].get_legend_handles_labels()[0] + ([forbidden] if forbidden else []),
                      fontsize=7, loc="upper right")

    if config.get("objective"):
        objective = make_objective(config["objective"], config.get("objective_params"))
        spent = result.get("energy", 0.0) if budget_kind_of(result) == "energy" else result["path_length"]
        state = ObjectiveState(posterior.best_observed_value, min(spent / config["budget"], 1.0),
                               config["sensor_noise_std"])
        im = axes[1, 0].imshow(objective(mean, var, state), origin="lower", extent=extent, cmap="magma")
        fig.colorbar(im, ax=axes[1, 0], fraction=0.046)
        axes[1, 0].set_title(f"{method_label({**config, 'planner': 'de', 'world': 'kinematic'})} objective (final belief)")
    else:
        axes[1, 0].set_title(f"{method_label({**config, 'world': 'kinematic'})}: no objective")
    forbidden = draw_slope_map(axes[1, 1], slope)  # under the paths, with faint tilt contours
    if team:  # each rover's stops and path in its own colour
        for k, rover in enumerate(team["per_rover"]):
            colour = plt.cm.tab10(k % 10)
            path_k = np.array(rover["executed_path"])
            axes[1, 1].plot(path_k[:, 0], path_k[:, 1], "-", color=colour, lw=0.9,
                            label=f"rover {k + 1}: {rover['distance']:.1f} m, {rover['samples']} readings")
            axes[1, 1].plot(path_k[0, 0], path_k[0, 1], "o", color=colour, ms=6)
        axes[1, 1].legend(handles=axes[1, 1].get_legend_handles_labels()[0] + ([forbidden] if forbidden else []),
                          fontsize=7, loc="upper right")
        axes[1, 1].set_title(f"The team's paths ({team['budget_sharing']} budget)")
    else:
        order = np.arange(len(samples))
        sc = axes[1, 1].scatter(samples[:, 0], samples[:, 1], c=order, cmap="plasma", s=12)
        axes[1, 1].plot(executed[:, 0], executed[:, 1], "k-", lw=0.4, alpha=0.4)
        fig.colorbar(sc, ax=axes[1, 1], fraction=0.046, label="sample order")
        axes[1, 1].set_title("Sample order")
        if forbidden:
            axes[1, 1].legend(handles=[forbidden], fontsize=7, loc="upper right")
    axes[1, 1].set_xlim(extent[:2]), axes[1, 1].set_ylim(extent[2:])
    axes[1, 1].set_aspect("equal")
    key, _, axis_label = X_AXES[x]
    lengths = result["metrics"][key]
    axes[1, 2].plot(lengths, result["metrics"]["rmse"], label="map RMSE")
    axes[1, 2].plot(lengths, result["metrics"]["simple_regret"], label="simple regret")
    axes[1, 2].set_xlabel(("team " + axis_label.replace("path length", "distance")) if team else axis_label)
    axes[1, 2].legend()
    axes[1, 2].grid(alpha=0.3)
    axes[1, 2].set_title("Errors against path length" if x == "distance" else "Errors against the energy drawn")
    if team:
        times = result["metrics"]["mission_time"]
        axes[1, 3].plot(times, result["metrics"]["rmse"], label="map RMSE")
        axes[1, 3].plot(times, result["metrics"]["simple_regret"], label="simple regret")
        axes[1, 3].set_xlabel("mission time [s]")
        axes[1, 3].legend()
        axes[1, 3].grid(alpha=0.3)
        axes[1, 3].set_title("Errors against mission time")
        axes[0, 3].axis("off")
    for ax in list(axes[0]) + [axes[1, 0]]:
        ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]")
    who = f", {team['rovers']} rovers" if team else ""
    drawn = f", {result['energy']:.2f} Wh" if result.get("energy") is not None else ""
    unmapped = f"\n(slope map not drawn: terrain {config['terrain']}: {terrain_problem})" if terrain_problem else ""
    fig.suptitle(f"{method_label(config)}{who}, seed {config['seed']}: {len(samples)} samples, "
                 f"{result['path_length']:.1f} m{drawn}{unmapped}")
    fig.tight_layout()
    return fig
