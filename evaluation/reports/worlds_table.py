"""The worlds table (``worlds.md`` of ``rover-ipp plot``): each method run in the kinematic world
and another (MuJoCo, or a plug-in's), every :data:`WORLD_ROWS` quantity as mean ± SEM over seeds
in both, and their difference; "—" where a run has no value (one that planned no step)."""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np

from ..core.components import WORLDS, method_label
from .plots import (REACHED_NOTE, curves_on_grid, distinguishing_suffixes, fallbacks_of, mean_sem, mean_sem_cell,
                    reached_cell, settings_of, valued_cell)


def _over_steps(result: dict, value, reduce=np.mean) -> float:
    """``reduce`` of ``value(plan)`` over the run's steps; NaN for a run that planned none."""
    values = [value(p) for p in result["plans"]]
    return float(reduce(values)) if values else float("nan")


WORLD_ROWS = (
    # label, per-run value (NaN where the run has none), format
    ("final RMSE", lambda r: r["metrics"]["rmse"][-1], "{:.3f}"),
    ("final simple regret", lambda r: r["metrics"]["simple_regret"][-1], "{:.3f}"),
    ("RMSE at 100 m", lambda r: _metric_at(r, "rmse", 100.0), "{:.3f}"),
    ("readings", lambda r: float(len(r["samples"])), "{:.1f}"),
    ("distance driven [m]", lambda r: r["path_length"], "{:.1f}"),
    ("distance planned [m]", lambda r: sum(p["planned_length"] for p in r["plans"]), "{:.1f}"),
    ("mean step [m]", lambda r: _over_steps(r, lambda p: p["step_distance"]), "{:.2f}"),
    ("cross-track error, mean [m]", lambda r: _over_steps(r, lambda p: p["tracking_error"]["cross_track_mean_m"]), "{:.3f}"),
    ("cross-track error, worst step [m]", lambda r: _over_steps(r, lambda p: p["tracking_error"]["cross_track_max_m"], np.max), "{:.2f}"),
    ("stop error, mean [m]", lambda r: _over_steps(r, lambda p: p["tracking_error"]["end_error_m"]), "{:.3f}"),
    ("steps not reaching their goal", lambda r: float(sum(p["step_status"] not in ("reached", "budget") for p in r["plans"])), "{:.2f}"),
    ("wheel slip (rim / chassis - 1)", lambda r: r["physics"]["slip"] if r.get("physics") else 0.0, "{:.2f}"),
    ("mission time [s]", lambda r: r["physics"]["simulated_seconds"] if r.get("physics") else float("nan"), "{:.0f}"),
    ("planning time [s]", lambda r: sum(r["plan_times_s"]), "{:.1f}"),
    ("fallbacks (cycles a run)", lambda r: float("nan") if fallbacks_of(r) is None else float(fallbacks_of(r)), "{:.1f}"),
)
AT_ROWS = ("RMSE at 100 m",)  # values at a length: shown only where every run reached it


def _metric_at(result: dict, metric: str, length: float) -> float:
    """The run's ``metric`` at ``length`` m (NaN beyond its :func:`reach`)."""
    return float(curves_on_grid([result], metric, np.array([length]))[0, 0])


def world_table(results: list[dict], reference: str = "kinematic") -> str:
    """Markdown: for each method run in the ``reference`` world and another (MuJoCo, or a
    plug-in's), every :data:`WORLD_ROWS` quantity as mean ± SEM over seeds in both, and the
    other minus the reference (with the SEM of the difference of two independent means).
    Empty when no method ran in two worlds."""
    by_experiment = defaultdict(lambda: defaultdict(list))
    for r in results:
        config = r["config"]
        key = (config.get("objective") or "", config.get("planner", "de"), json.dumps(settings_of(r), sort_keys=True))
        by_experiment[key][config.get("world", reference)].append(r)
    paired = {(k, other): w for k, w in sorted(by_experiment.items()) if reference in w
              for other in sorted(w) if other != reference}
    labels = {}
    for method in {k[:2] for k, _ in paired}:
        keys = [k for k in by_experiment if k[:2] == method and any(k == p for p, _ in paired)]
        suffixes = distinguishing_suffixes([by_experiment[k][reference] for k in keys])
        labels.update({k: method_label({"objective": k[0] or None, "planner": k[1]}) + x for k, x in zip(keys, suffixes)})
    lines = []
    for (key, other), worlds in paired.items():
        kin, phys = worlds[reference], worlds[other]
        label, world_name, ref_name = labels[key], WORLDS.label(other), WORLDS.label(reference)
        lines += [f"**{label}**: {len(kin)} {ref_name} and {len(phys)} {world_name} runs "
                  f"(mean ± SEM over seeds)", "",
                  f"| quantity | {ref_name} | {world_name} | {world_name} − {ref_name} |", "|---|---|---|---|"]
        for name, value, fmt in WORLD_ROWS:
            a, b = (np.array([value(r) for r in runs], dtype=float) for runs in (kin, phys))
            (ma, sa), (mb, sb) = (map(float, mean_sem(v)) for v in (a, b))
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):  # a run with no value: no mean of it
                cell = reached_cell if name in AT_ROWS else valued_cell
                lines.append(f"| {name} | {cell(a, fmt)} | {cell(b, fmt)} | — |")
                continue
            lines.append(f"| {name} | {mean_sem_cell(ma, sa, fmt)} | {mean_sem_cell(mb, sb, fmt)} | "
                         f"{mean_sem_cell(mb - ma, float(np.hypot(sa, sb)), fmt)} |")
        ended = [r for r in phys if not r["status"].startswith("completed")]
        lines += ["", REACHED_NOTE + " Fallbacks: planning cycles whose plan ignored the objective, mean per run.",
                  "", f"{world_name} episodes that ended early: {len(ended)}" + (":" if ended else "."), ""]
        lines += [f"- seed {r['config']['seed']}: {r['status']}" for r in ended]
        lines.append("")
    return "\n".join(lines) + ("\n" if lines else "")
