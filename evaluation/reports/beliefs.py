"""What the sparse belief costs in map quality: runs paired by seed against the exact belief.

A pair is two completed runs with every setting equal but ``gp`` (and ``inducing_points``,
which only the sparse run has): the same method, world, field and seed. For each method the
table gives the pairs' mean final RMSE and simple regret under each belief, the mean paired
difference ``sparse - exact`` with its standard error (n - 1 std over sqrt(n)), how many
pairs the sparse belief ended worse in, and the mean wall-clock seconds of each.

``python -m evaluation.reports.beliefs DIR`` prints the markdown table of the results in DIR.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

PAIRED_OUT = ("gp", "inducing_points")  # the settings a pair differs in


def _pair_key(result: dict) -> str:
    import json

    config = {k: v for k, v in result["config"].items() if k not in PAIRED_OUT and k != "planning_rates"}
    return json.dumps(config, sort_keys=True)


def _settings_key(result: dict) -> str:
    """The pair's settings but its seed: one row of the table holds one experiment."""
    import json

    config = {k: v for k, v in result["config"].items() if k not in (*PAIRED_OUT, "planning_rates", "seed")}
    return json.dumps(config, sort_keys=True)


def belief_pairs(results: list[dict]) -> dict[str, list[tuple[dict, dict]]]:
    """``row -> [(exact run, sparse run), ...]`` of the completed runs in ``results``, paired by
    every setting but the belief, in seed order; a row is a method and the sparse run's grid
    (``"aefe"``, or ``"aefe, M = 144"`` where the folder holds more than one grid). ValueError
    if one setting has two runs of one belief, or one row would pool runs of other settings
    (another budget, field or world: one experiment a folder)."""
    by_key: dict[str, dict[str, dict]] = {}
    for result in results:
        if result.get("status") != "completed":
            continue
        config = result["config"]
        belief = "exact" if config.get("gp", "exact") == "exact" else f"sparse {config['inducing_points']}"
        slot = by_key.setdefault(_pair_key(result), {})
        if belief in slot:
            raise ValueError(f"two {belief} runs with the same settings: {config['objective']} seed {config['seed']}")
        slot[belief] = result
    grids = {b for slot in by_key.values() for b in slot if b != "exact"}
    rows: dict[str, list[tuple[dict, dict]]] = {}
    settings: dict[str, str] = {}
    for slot in by_key.values():
        for belief in sorted(slot.keys() - {"exact"}):
            if "exact" not in slot:
                continue
            exact = slot["exact"]
            method = exact["config"]["objective"] or exact["config"]["planner"]
            row = method if len(grids) == 1 else f"{method}, M = {belief.split()[1]}"
            if settings.setdefault(row, _settings_key(exact)) != _settings_key(exact):
                raise ValueError(f"{row}: the folder holds its runs with other settings than the seed; pair one "
                                 "experiment a folder")
            rows.setdefault(row, []).append((exact, slot[belief]))
    return {m: sorted(p, key=lambda pair: pair[0]["config"]["seed"]) for m, p in sorted(rows.items())}


def paired_cost(pairs: list[tuple[dict, dict]], metric: str) -> dict:
    """The final ``metric`` (``rmse`` or ``simple_regret``) of each pair: both means, the mean
    paired difference sparse - exact and its SEM, and the pairs where sparse is worse."""
    exact = np.array([e["metrics"][metric][-1] for e, _ in pairs])
    sparse = np.array([s["metrics"][metric][-1] for _, s in pairs])
    diff = sparse - exact
    sem = float(diff.std(ddof=1) / math.sqrt(len(diff))) if len(diff) > 1 else math.nan
    return {"exact": float(exact.mean()), "sparse": float(sparse.mean()), "difference": float(diff.mean()),
            "sem": sem, "worse": int(np.sum(diff > 0)), "pairs": len(diff)}


def belief_table(results: list[dict]) -> str:
    """The markdown table of :func:`belief_pairs`' costs, one row per method."""
    lines = ["| method | pairs | RMSE exact | RMSE sparse | sparse - exact (SEM) | sparse worse | "
             "regret exact | regret sparse | sparse - exact (SEM) | sparse worse | wall s exact | wall s sparse |",
             "|---" * 12 + "|"]
    for method, pairs in belief_pairs(results).items():
        cells = [method, str(len(pairs))]
        for metric in ("rmse", "simple_regret"):
            cost = paired_cost(pairs, metric)
            cells += [f"{cost['exact']:.3f}", f"{cost['sparse']:.3f}", f"{cost['difference']:+.3f} ({cost['sem']:.3f})",
                      f"{cost['worse']}/{cost['pairs']}"]
        for k in (0, 1):
            cells.append(f"{np.mean([pair[k]['wall_time_s'] for pair in pairs]):.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from ..runs.results_io import scan_results

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or not Path(args[0]).is_dir():
        print("usage: python -m evaluation.reports.beliefs DIR (a folder of results JSON)", file=sys.stderr)
        return 2
    found, _ = scan_results(Path(args[0]))
    print(belief_table([result for _, result in found]), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
