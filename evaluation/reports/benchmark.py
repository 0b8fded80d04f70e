"""The benchmark's report: ``benchmark.md`` and ``benchmark.png`` from a benchmark folder.

:func:`read_benchmark` reads the folder's parts and matches every run to the suite
(:func:`evaluation.reports.scores.part_scores`); :func:`report_text` and
:func:`report_figure` draw from what it read; :func:`write_report` writes both. The statistics
(normalised scores, ranks, bootstrap and Wilson intervals, the Pareto front, the claims) are
:mod:`evaluation.reports.scores`'.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import scores as bm  # the benchmark's statistics

FAMILY_ORDER = ("gp-prior", "bumps", "ridges", "crater-floors")


@dataclass
class BenchmarkData:
    settings: dict  # OUT/benchmark.json: the suite and each part's settings
    suite: object
    parts: dict  # part -> arm -> field -> seed -> scores
    params: dict  # part -> arm -> the objective parameters changed from the defaults
    results: list  # every result read (for provenance)

    def part_settings(self, part: str) -> dict:
        return self.settings["parts"].get(part, {})

    def checkpoints(self, part: str = "paper") -> tuple[float, ...]:
        return bm.checkpoints(self.part_settings(part).get("budget", 200.0))


def read_benchmark(out: Path, seeds: int | None = None) -> BenchmarkData:
    """The folder's settings (``benchmark.json``), suite and scores of every part it ran, each
    part's runs those its settings describe (below ``seeds`` too, if given; the tuned part's
    the tuning's choice, ``tuned/tuned.json``); ValueError (one line) if a run is not on a field
    of the suite, if a file of the suite changed, or if a part mixes two invocations."""
    import json

    from ..runs.results_io import scan_results
    from ..suite import load_suite

    settings = bm.read_settings(out)
    suite = load_suite(settings["suite"])
    parts, params, results = {}, {}, []
    for part, asked in settings["parts"].items():
        folder = Path(out) / part / "missions"
        if not folder.is_dir():
            continue
        runs = [r for _, r in scan_results(folder)[0]]
        scores, arm_params = bm.part_scores(runs, suite, part, bm.part_keep(asked, suite, seeds))
        if part == "tuned":
            chosen_file = Path(out) / "tuned" / bm.TUNED_FILE
            chosen = json.loads(chosen_file.read_text()) if chosen_file.is_file() else {}
            scores = {a: v for a, v in scores.items() if chosen.get(a.split(" ")[0]) == arm_params[a]}
        if scores:
            parts[part], params[part] = scores, arm_params
            results += runs
    if not parts:
        raise ValueError(f"{out} holds no benchmark missions (no {', '.join(p + '/missions' for p in bm.PARTS)} "
                         f"described by its {bm.SETTINGS_FILE})")
    return BenchmarkData(settings, suite, parts, params, results)


def _label(arm: str) -> str:
    from planners import OBJECTIVES, PLANNERS

    head, _, rest = arm.partition(" ")
    registry = OBJECTIVES if head in OBJECTIVES.names() else PLANNERS
    return (registry.label(head) + (" " + rest if rest else "")).strip()


def _cell(mean: float, low: float, high: float, fmt: str = "{:.2f}") -> str:
    return f"{fmt.format(mean)} [{fmt.format(low)}, {fmt.format(high)}]"


def _share_cell(hits: int, n: int) -> str:
    low, high = bm.wilson_interval(hits, n)
    return f"{hits}/{n} = {hits / n:.0%} [{low:.0%}, {high:.0%}]" if n else "-"


def leaderboard(data: BenchmarkData) -> dict:
    """The paper part's tables as numbers: per checkpoint, the arms' per-field mean ranks and
    seed-mean scores, the Pareto fronts, over the (field, seed) cells every arm ran."""
    scores = data.parts.get("paper", {})
    arms = [a for a in (bm.METHODS if not scores else sorted(scores, key=_order)) if a in scores]
    cells = bm.complete_cells(scores, arms)
    out = {"arms": arms, "cells": cells, "by_checkpoint": []}
    if not cells:
        return out
    for c in range(len(bm.CHECKPOINT_FRACTIONS)):
        fields, rmse = bm.per_field(scores, arms, "rmse", c, cells)
        _, regret = bm.per_field(scores, arms, "regret", c, cells)
        _, combined = bm.per_field(scores, arms, "score", c, cells)
        fronts = np.array([bm.pareto_front(np.stack([rmse[i], regret[i]], axis=1)) for i in range(len(fields))])
        out["by_checkpoint"].append({
            "fields": fields, "rmse": rmse, "regret": regret, "score": combined, "front": fronts,
            "rank_rmse": bm.field_ranks(scores, arms, "rmse", c, cells),
            "rank_regret": bm.field_ranks(scores, arms, "regret", c, cells),
            "rank_score": bm.field_ranks(scores, arms, "score", c, cells)})
    return out


def _order(arm: str) -> int:
    head = arm.split(" ")[0]
    return bm.METHODS.index(head) if head in bm.METHODS else len(bm.METHODS)


def _mean_ci(values: np.ndarray) -> tuple:
    low, high = bm.bootstrap_interval(values)
    return values.mean(axis=0), low, high


def report_text(data: BenchmarkData) -> str:
    """The report's markdown."""
    board = leaderboard(data)
    family_of = {f.id: f.family for f in data.suite.fields}
    marks = data.checkpoints()
    ran = "; ".join(f"{p} ({_asked_text(data.part_settings(p))})" for p in bm.PARTS if p in data.parts)
    lines = [f"# Benchmark: field suite {data.settings['suite']}", "",
             f"What ran: {ran}; the kinematic world; every run matched to the suite's manifest by the sha256 of its "
             "field file (and terrain). "
             "Scores are normalised per field: map error = RMSE / std(f), regret = simple regret / (max f − min f), "
             "on the metrics' 100 x 100 grid; the combined score is their mean (lower is better). A mission that "
             "ended early keeps its last map. Mean ranks (1 = best of the methods, ties averaged) are over "
             "(field, seed) cells, then fields; their intervals are bootstrap 95% intervals over fields "
             f"({bm.BOOTSTRAP_REPLICATES} replicates, seed {bm.BOOTSTRAP_SEED}); shares of fields carry Wilson 95% "
             "intervals.", ""]
    arms = board["arms"]
    if board["cells"]:
        final = board["by_checkpoint"][-1]
        n_fields, n_cells = len(final["fields"]), len(board["cells"])
        paper = data.part_settings("paper")
        lines += [f"## Leaderboard at {marks[-1]:g} m ({n_fields} {paper['split']} fields x {n_cells // n_fields} "
                  f"seeds, the paper's settings, {', '.join(paper['planners'])})", "",
                  "| method | map error (mean over fields) | regret | combined | mean rank, map | mean rank, regret "
                  "| mean rank, combined | on the Pareto front |", "|---|---|---|---|---|---|---|---|"]
        ranks = {k: _mean_ci(final[k]) for k in ("rank_rmse", "rank_regret", "rank_score")}
        for j, arm in enumerate(arms):
            cells = [f"{final[k][:, j].mean():.3f}" for k in ("rmse", "regret", "score")]
            cells += [_cell(ranks[k][0][j], ranks[k][1][j], ranks[k][2][j]) for k in ranks]
            cells.append(_share_cell(int(final["front"][:, j].sum()), n_fields))
            lines.append(f"| {_label(arm)} | " + " | ".join(cells) + " |")
        lines += ["", "### Along the budget: mean rank by the combined score, and the share of fields on the "
                  "Pareto front", "",
                  "| method | " + " | ".join(f"rank at {c:g} m" for c in marks) + " | "
                  + " | ".join(f"front at {c:g} m" for c in marks) + " |",
                  "|---|" + "---|" * (2 * len(marks))]
        along = [_mean_ci(by["rank_score"]) for by in board["by_checkpoint"]]  # once, not once an arm
        for j, arm in enumerate(arms):
            rank_cells = [_cell(mean[j], low[j], high[j], "{:.1f}") for mean, low, high in along]
            front_cells = [f"{by['front'][:, j].mean():.0%}" for by in board["by_checkpoint"]]
            lines.append(f"| {_label(arm)} | " + " | ".join(rank_cells + front_cells) + " |")
        families = [f for f in FAMILY_ORDER if any(family_of[g] == f for g in final["fields"])]
        lines += ["", "### By family: combined score at the end (mean over the family's fields)", "",
                  "| method | " + " | ".join(f"{f} ({sum(family_of[g] == f for g in final['fields'])})"
                                            for f in families) + " |", "|---|" + "---|" * len(families)]
        for j, arm in enumerate(arms):
            lines.append(f"| {_label(arm)} | " + " | ".join(
                f"{np.mean([final['score'][i, j] for i, g in enumerate(final['fields']) if family_of[g] == f]):.3f}"
                for f in families) + " |")
        lines += ["", *claims_lines(final, arms, marks[-1])]
    lines += tuning_lines(data, board)
    lines += team_lines(data)
    return "\n".join(lines) + "\n"


def _asked_text(asked: dict) -> str:
    """A part's settings in words: ``test fields, 5 seeds, 200 m``."""
    where = ", ".join(asked["fields"]) if asked.get("fields") else f"{asked['split']} fields"
    return f"{where}, {asked['seeds']} seed{'s' if asked['seeds'] != 1 else ''}, {asked['budget']:g} m"


def claims_lines(final: dict, arms: list[str], at: float) -> list[str]:
    claims = bm.paper_claims(arms, final["rmse"], final["regret"])
    if not claims:
        return [f"## Claims audit: none of the claims' methods ran ({', '.join(arms)})", ""]
    out = [f"## Claims audit (at {at:g} m, seed means per field)", "",
           "| claim | tested as | holds on |", "|---|---|---|"]
    for name, holds in claims.items():
        out.append(f"| {name} | {bm.CLAIMS[name]} | {_share_cell(int(holds.sum()), len(holds))} |")
    out.append("")
    return out


def tuning_lines(data: BenchmarkData, board: dict) -> list[str]:
    tuning = data.parts.get("tuning")
    if not tuning:
        return []
    out = ["## Easy to tune? aEFE's schedule and EFE's temperature, tuned on the train half", ""]
    tuned = bm.tuned_settings(tuning, data.params["tuning"])
    for objective in ("aefe", "efe"):
        arms = [a for a in tuning if a.split(" ")[0] == objective]
        cells = bm.complete_cells(tuning, arms)
        if not cells:
            continue
        fields, table = bm.per_field(tuning, arms, "score", -1, cells)
        means = table.mean(axis=0)
        order = np.argsort(means)
        n_seeds = len(cells) // len(fields)
        out += [f"### {_label(objective)}: {len(arms)} settings x {len(fields)} train fields x {n_seeds} seeds", "",
                "| setting | combined score at the end, mean over fields ± SEM | − the paper's, paired [95% CI] "
                "| rank |", "|---|---|---|---|"]
        sem = np.array([_sem(table[:, k]) for k in range(len(arms))])
        paper = arms.index(objective) if objective in arms else None
        for rank, k in enumerate(order, 1):
            name = arms[k] if arms[k] != objective else f"{objective} (the paper's)"
            paired = "-"
            if paper is not None and k != paper:
                low, high = bm.bootstrap_interval(table[:, k] - table[:, paper])
                paired = f"{means[k] - means[paper]:+.3f} [{low:+.3f}, {high:+.3f}]"
            out.append(f"| {name} | {means[k]:.3f} ± {sem[k]:.3f} | {paired} | {rank} |")
        best = int(order[0])
        loss = table[:, best] - table.min(axis=1)
        low, high = bm.bootstrap_interval(loss)
        spread = means[order[-1]] - means[best]
        out += ["", f"Tuned: {_params_text(tuned.get(objective, {}))}. Across the {len(arms)} settings the mean "
                f"score spans {spread:.3f}. Picking each train field's own best setting instead would gain "
                f"{loss.mean():.3f} [{low:.3f}, {high:.3f}] on average (an optimistic bound: the best of "
                f"{len(arms)} on {n_seeds} seeds); the tuned setting is the best one on "
                f"{int((table.argmin(axis=1) == best).sum())} of {len(fields)} fields.", ""]
    tuned_scores = data.parts.get("tuned", {})
    paper = data.parts.get("paper", {})
    if tuned_scores and paper:
        split = data.part_settings("tuned")["split"]
        where = "the held-out test fields" if split == "test" else f"the {split} fields (not all held out)"
        out += [f"### Tuned against the paper's settings, on {where}", "",
                "| method | paper's settings | tuned | tuned − paper, paired [95% CI] | fields where tuned is better |",
                "|---|---|---|---|---|"]
        for arm in sorted(tuned_scores, key=_order):
            objective = arm.split(" ")[0]
            if objective not in paper:
                continue
            both = {objective: paper[objective], arm: tuned_scores[arm]}
            cells = bm.complete_cells(both, [objective, arm])
            if not cells:
                continue
            _, table = bm.per_field(both, [objective, arm], "score", -1, cells)
            diff = table[:, 1] - table[:, 0]
            low, high = bm.bootstrap_interval(diff)
            out.append(f"| {_label(objective)} | {table[:, 0].mean():.3f} | {table[:, 1].mean():.3f} | "
                       f"{diff.mean():+.3f} [{low:+.3f}, {high:+.3f}] | {_share_cell(int((diff < 0).sum()), len(diff))} |")
        if board["cells"]:
            final = board["by_checkpoint"][-1]
            others = ", ".join(f"{_label(a)} {final['score'][:, j].mean():.3f}" for j, a in enumerate(board["arms"])
                               if a not in ("aefe", "efe"))
            out += ["", f"The baselines' combined scores on the same fields: {others}.", ""]
    return out


def _sem(values: np.ndarray) -> float:
    """The standard error of the mean of ``values`` (0 for a single value)."""
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def _params_text(params: dict) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in params.items()) if params else "the paper's settings"


def team_lines(data: BenchmarkData) -> list[str]:
    teams = data.parts.get("teams")
    if not teams:
        return []
    lone = data.parts.get("paper", {}).get("aefe")
    arms = sorted(teams)
    out = ["## Teams: teammates' pending readings as fantasies (on), their whole plans (plans), or neither (off)", "",
           "",  # what the rows cover, below
           "",
           f"| team | runs | map error | regret | combined | readings within {bm.NEAR:g} m of a teammate's | "
           "− off, combined [95% CI] | fields where better than off |",
           "|---|---|---|---|---|---|---|---|"]
    rows = dict(([("aefe K=1", lone)] if lone else []) + [(a, teams[a]) for a in arms])
    shared = bm.complete_cells(rows, list(rows))  # every row over the same (field, seed) cells
    out[2] = (f"aEFE, one belief and one team budget, on {len({f for f, _ in shared})} fields x "
              f"{len(shared) // max(1, len({f for f, _ in shared}))} seeds that every row ran (the lone rover is the "
              "paper part's aEFE). Regret and map error at the end, normalised; each treatment − off paired by field and seed.")
    for arm, by_field in rows.items():
        runs = [by_field[f][seed] for f, seed in shared]
        cells = [f"{np.mean([r[k][-1] for r in runs]):.3f}" for k in ("rmse", "regret", "score")]
        cells.append(f"{np.mean([r['near_teammate'] for r in runs]):.0%}" if "near_teammate" in runs[0] else "-")
        paired = ["", ""]
        if " fantasies " in arm and not arm.endswith("fantasies off"):
            twin = arm.rsplit(" ", 1)[0] + " off"
            if twin in teams:
                both = {arm: by_field, twin: teams[twin]}
                _, table = bm.per_field(both, [arm, twin], "score", -1, shared)
                diff = table[:, 0] - table[:, 1]
                low, high = bm.bootstrap_interval(diff)
                paired = [f"{diff.mean():+.3f} [{low:+.3f}, {high:+.3f}]", _share_cell(int((diff < 0).sum()), len(diff))]
        out.append(f"| {arm.replace('aefe', 'aEFE')} | {len(runs)} | " + " | ".join(cells + paired) + " |")
    family_of = {f.id: f.family for f in data.suite.fields}
    pairs = [(a, a.rsplit(" ", 1)[0] + " off") for a in arms if not a.endswith("fantasies off")]
    pairs = [(a, b) for a, b in pairs if b in teams]
    if pairs:
        families = [f for f in FAMILY_ORDER if any(family_of[g] == f for a, _ in pairs for g in teams[a])]
        out += ["", "Each treatment − off, combined score at the end, by family (mean over the family's fields; "
                "negative: the fantasies help):", "", "| team | " + " | ".join(families) + " |",
                "|---|" + "---|" * len(families)]
        for on, off in pairs:
            both = {on: teams[on], off: teams[off]}
            fields, table = bm.per_field(both, [on, off], "score", -1, shared)
            diff = dict(zip(fields, table[:, 0] - table[:, 1]))
            out.append(f"| {on.replace('aefe', 'aEFE')} | " + " | ".join(
                f"{np.mean([d for g, d in diff.items() if family_of[g] == f]):+.3f}" for f in families) + " |")
    out.append("")
    return out


def report_figure(data: BenchmarkData):
    """Mean rank by the combined score against path length (95% intervals), the share of
    fields on the Pareto front, and each method's final map error against regret."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    board = leaderboard(data)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    if board["cells"]:
        x = np.array(data.checkpoints())
        stats = [_mean_ci(by["rank_score"]) for by in board["by_checkpoint"]]  # once, not once an arm
        for j, arm in enumerate(board["arms"]):
            mean = np.array([m[j] for m, _, _ in stats])
            low, high = np.array([lo[j] for _, lo, _ in stats]), np.array([hi[j] for _, _, hi in stats])
            (line,) = axes[0].plot(x, mean, "o-", label=_label(arm))
            axes[0].fill_between(x, low, high, color=line.get_color(), alpha=0.15)
            axes[1].plot(x, [by["front"][:, j].mean() for by in board["by_checkpoint"]], "o-", color=line.get_color())
            final = board["by_checkpoint"][-1]
            sem = [_sem(final[k][:, j]) for k in ("rmse", "regret")]
            axes[2].errorbar(final["rmse"][:, j].mean(), final["regret"][:, j].mean(), xerr=sem[0], yerr=sem[1],
                             fmt="o", color=line.get_color(), capsize=3)
            axes[2].annotate(_label(arm), (final["rmse"][:, j].mean(), final["regret"][:, j].mean()),
                             textcoords="offset points", xytext=(5, 4), fontsize=8)
        axes[0].invert_yaxis()
        axes[0].legend(fontsize=8)
    axes[0].set(xlabel="path length [m]", ylabel="mean rank, combined score (1 = best)",
                title="Mean rank over fields (95% bootstrap)")
    axes[1].set(xlabel="path length [m]", ylabel="share of fields", ylim=(-0.02, 1.02),
                title="On the (map error, regret) Pareto front")
    axes[2].set(xlabel="map error RMSE / std(f)", ylabel="regret / range(f)",
                title="At the end (mean ± SEM over fields)")
    for ax in axes:
        ax.grid(alpha=0.3)
    paper = data.part_settings("paper")
    fig.suptitle(f"Field suite {data.settings['suite']}" + (f", {_asked_text(paper)}" if paper else ""))
    fig.tight_layout()
    return fig


def write_report(out: Path, seeds: int | None = None) -> str:
    """Write ``benchmark.md`` and ``benchmark.png`` into ``out``; returns the markdown. One line
    on stderr warns if the runs pooled were made with differing software or machines."""
    from ..core.provenance import warn_if_provenance_differs
    from ..runs.results_io import figure_png, write_bytes_atomic, write_text_atomic

    data = read_benchmark(out, seeds)
    warn_if_provenance_differs(data.results, "rover-ipp benchmark")
    text = report_text(data)
    image = figure_png(report_figure(data), dpi=110)
    write_text_atomic(Path(out) / "benchmark.md", text)
    write_bytes_atomic(Path(out) / "benchmark.png", image)
    return text
