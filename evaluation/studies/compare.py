"""DE against CasADi on identical beliefs: replay the planning cycles of DE episodes.

Each DE episode runs as usual; at every cycle, ``casadi`` and ``de+casadi`` plan from the very
same scorer (belief, pose, remaining budget), each with its own generator seeded from the
episode seed and the cycle. Every plan is scored by the shared numpy scorer. The episode then
executes DE's plan, so all planners always see the states DE reached.

With ``planning_time`` set, every planner gets that time's work (DE in the episode, and each
challenger by its own planning-time rule, :mod:`planners.calibration`); else the challengers
run with ``starts`` starts.

``rover-ipp compare-planners`` (:data:`STUDY`) replays the DE episodes its settings describe
(default :data:`DEFAULTS`) into ``OUT`` and prints :func:`summary_table`; ``rover-ipp plot OUT``
rewrites ``summary.md`` and ``summary.json`` from the replays there (:func:`compare_report`).
Its settings are the episode flags of ``run`` and ``sweep``, which the CLI declares and reads.
This module imports only the standard library and :mod:`.base` when it loads.
"""

from __future__ import annotations

import copy
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from . import LISTED
from .base import Study, out_dir as _out_dir, study_folder

if TYPE_CHECKING:
    from ..core.config import EpisodeConfig

CHALLENGERS = ("casadi", "de+casadi")
DEFAULTS = {"objectives": ["aefe", "efe"], "seeds": 5, "planners": ["de"]}  # the DE episodes replayed


def challenger_params(config: EpisodeConfig, name: str, starts: int) -> dict:
    """The parameters challenger ``name`` plans with in the replay of ``config``."""
    if config.planning_time is None:
        return {"starts": starts}
    return dataclasses.replace(config, planner=name, planner_params={}).resolved().planner_params


def challenger_settings(config: EpisodeConfig, starts: int) -> dict:
    """Every challenger's full parameters (defaults filled in) in the replay of ``config``: part
    of a replay's identity, so a replay made with other planner settings is never reused."""
    from planners import PLANNERS

    resolved = config.resolved()
    return {name: PLANNERS.get(name).resolve(challenger_params(resolved, name, starts)) for name in CHALLENGERS}


def replay_cycles(config: EpisodeConfig, starts: int = 8) -> list[dict]:
    """One record per planning cycle of the DE episode ``config``."""
    import numpy as np

    from planners import make_planner

    from ..core.mission import run_episode

    config = config.resolved()
    if config.planner != "de" or config.objective is None:
        raise ValueError("replay needs a DE episode with a scored objective")
    planners = {name: make_planner(name, challenger_params(config, name, starts)) for name in CHALLENGERS}
    records = []

    def on_cycle(scorer, plan):
        cycle = len(records)
        record = {"cycle": cycle, "num_observations": scorer.posterior.num_observations,
                  "traveled": scorer.problem.traveled,
                  "de": {"score": plan.score, "feasible": plan.feasible, "time_s": plan.time_s, "nfev": plan.nfev,
                         "fallback": bool(getattr(plan, "fallback", False))}}
        for name, planner in planners.items():
            rng = np.random.default_rng([config.seed, cycle, CHALLENGERS.index(name)])
            result = planner.plan(scorer, rng)
            record[name] = {"score": result.score, "feasible": result.feasible, "time_s": result.time_s,
                            "nfev": result.nfev, "message": result.message,
                            "fallback": bool(getattr(result, "fallback", False))}
        records.append(record)

    run_episode(config, on_cycle=on_cycle)
    return records


def replay_problem(data, config: EpisodeConfig, run_hash: str) -> str | None:
    """Why ``data`` is not a finished replay of ``config`` (its run hash ``run_hash``), or None."""
    if not isinstance(data, dict) or data.get("run_hash") != run_hash:
        return "not a replay of this configuration"
    cycles = data.get("cycles")
    if not isinstance(cycles, list) or not cycles:
        return "no cycles"
    needed = ("de", *CHALLENGERS)
    for record in cycles:
        if not isinstance(record, dict) or not all(isinstance(record.get(k), dict) for k in needed):
            return f"a cycle without {', '.join(needed)}"
        if not all(isinstance(record[k].get("score"), (int, float)) and isinstance(record[k].get("time_s"), (int, float))
                   for k in needed):
            return "a cycle without scores and times"
    return None


def summarise(records: list[dict]) -> dict:
    """J ratios to DE, win rates and planning times over all cycles whose DE score is > 0, and
    each planner's ``fallbacks``: the cycles whose plan ignored the objective (None if a replay
    of an older version did not record it).

    (J can be negative, so ratios are taken where DE's J is positive; wins use all cycles.)
    """
    import numpy as np

    out = {"cycles": len(records)}
    de = np.array([r["de"]["score"] for r in records])
    for name in ("de", *CHALLENGERS):
        times = np.array([r[name]["time_s"] for r in records])
        entry = {"time_median_s": float(np.median(times)), "time_p90_s": float(np.percentile(times, 90)),
                 "feasible": float(np.mean([r[name]["feasible"] for r in records])),
                 "fallbacks": (int(sum(bool(r[name]["fallback"]) for r in records))
                               if all("fallback" in r[name] for r in records) else None)}
        if name != "de":
            score = np.array([r[name]["score"] for r in records])
            positive = de > 0
            ratio = score[positive] / de[positive]
            entry.update({
                "ratio_to_de_quartiles": [float(q) for q in np.percentile(ratio, [25, 50, 75])] if ratio.size else None,
                "wins_over_de": float(np.mean(score > de + 1e-12)),
                "ties_with_de": float(np.mean(np.abs(score - de) <= 1e-12)),
            })
        out[name] = entry
    return out


def fallbacks_in_summary(summary: dict, name: str) -> str:
    """Planner ``name``'s fallback cycles in a :func:`summarise` summary as a table cell:
    ``k of N``, or ``n/a (not recorded)`` for a summary or replay of an older version."""
    count = summary[name].get("fallbacks")
    return "n/a (not recorded)" if count is None else f"{count} of {summary['cycles']}"


def summary_table(summary: dict) -> str:
    """Markdown: each planner's J ratio to DE, wins, ties, feasibility, times and fallbacks."""
    rows = ["| planner | J / J(DE), quartiles | beats DE | ties | feasible | time median | time p90 | fallbacks (cycles) |",
            "|---|---|---|---|---|---|---|---|"]
    for name in ("de", *CHALLENGERS):
        e = summary[name]
        fallbacks = fallbacks_in_summary(summary, name)
        if name == "de":
            rows.append(f"| de | 1 | - | - | {e['feasible']:.0%} | {e['time_median_s']*1e3:.0f} ms | {e['time_p90_s']*1e3:.0f} ms "
                        f"| {fallbacks} |")
            continue
        q = e["ratio_to_de_quartiles"]
        quart = " / ".join(f"{v:.2f}" for v in q) if q else "n/a"
        rows.append(f"| {name} | {quart} | {e['wins_over_de']:.0%} | {e['ties_with_de']:.0%} | {e['feasible']:.0%} "
                    f"| {e['time_median_s']*1e3:.0f} ms | {e['time_p90_s']*1e3:.0f} ms | {fallbacks} |")
    return ("\n".join(rows) + "\n\nfallbacks: the cycles whose plan ignored the objective (a straight-line "
            "fallback), of all cycles replayed.\n")


def compare_report(out_dir: Path) -> str:
    """``summary.json`` and ``summary.md`` rewritten from the replays in ``out_dir`` (a
    ``compare-planners`` folder; nothing is replayed); returns the table. ValueError (one line)
    if the folder holds no whole replay."""
    from ..core.provenance import warn_if_provenance_differs
    from ..runs.results_io import read_json_object, write_json_atomic, write_text_atomic

    replays = [data for path in sorted(Path(out_dir).glob("replay_*.json"))
               if (data := read_json_object(path)) is not None
               and replay_problem(data, None, data.get("run_hash")) is None]
    if not replays:
        raise ValueError(f"{out_dir} holds no whole replay_*.json of rover-ipp compare-planners")
    warn_if_provenance_differs(replays, "rover-ipp plot")
    summary = summarise([record for data in replays for record in data["cycles"]])
    table = summary_table(summary)
    write_json_atomic(Path(out_dir) / "summary.json", summary)
    write_text_atomic(Path(out_dir) / "summary.md", table)
    return table


def replay_all(configs: list[EpisodeConfig], out_dir: Path, starts: int = 8, report=None,
               warn_as: str | None = "rover-ipp compare-planners") -> dict:
    """Replay every config into ``out_dir`` (one file a replay, named and resumed by a run hash
    of the config, ``starts`` and the challengers' settings; a broken one is redone) and write ``summary.json`` and
    ``summary.md`` of all their cycles; returns the summary. ``report(line)`` is told of each.
    Each replay records its :func:`~evaluation.core.provenance.provenance`; if the pooled replays'
    differ, one warning line on stderr says so, as ``WARN_AS: warning: ...`` (None: no
    warning, for a caller that warns over more than these)."""
    from ..core.config import EpisodeConfig
    from ..core.settings import HASH_CHARS
    from ..core.provenance import provenance, warn_if_provenance_differs
    from ..runs.results_io import ensure_writable_dir, read_json_object, write_json_atomic, write_text_atomic

    out = ensure_writable_dir(Path(out_dir))
    every, replays = [], []
    for config in configs:
        challengers = challenger_settings(config, starts)
        run_hash = EpisodeConfig.hash_of({**config.identity(), "starts": starts, "challengers": challengers})
        path = out / f"replay_{config.objective}_seed{config.seed:03d}_{run_hash[:HASH_CHARS]}.json"
        data = read_json_object(path)
        if replay_problem(data, config, run_hash) is not None:
            data = {"config": config.to_dict(), "starts": starts, "challengers": challengers,
                    "run_hash": run_hash, "cycles": replay_cycles(config, starts=starts),
                    "provenance": provenance()}
            write_json_atomic(path, data)
        every += data["cycles"]
        replays.append(data)
        if report is not None:
            report(f"{path.name}: {len(data['cycles'])} cycles")
    if warn_as is not None:
        warn_if_provenance_differs(replays, warn_as)
    summary = summarise(every)
    write_json_atomic(out / "summary.json", summary)
    write_text_atomic(out / "summary.md", summary_table(summary))
    return summary


def study_configs(experiment: dict | None = None) -> list[EpisodeConfig]:
    """The DE episodes replayed: :data:`DEFAULTS` with ``experiment``'s keys over them."""
    from ..core.experiment import experiment_configs

    return experiment_configs({**copy.deepcopy(DEFAULTS), **(experiment or {})})


def run_study(out: Path, configs: list[EpisodeConfig] | None = None, starts: int = 8, report=None) -> int:
    """Every replay of ``configs`` (default :func:`study_configs`) into ``out``, resuming;
    returns 0 (a replay either finishes or raises)."""
    replay_all(study_configs() if configs is None else configs, out, starts, report=report)
    return 0


def add_arguments(parser) -> None:
    """``rover-ipp compare-planners``' flags: its own, then the episode settings of a sweep."""
    from .base import add_episode_settings  # the CLI's episode flags, declared once for every command

    parser.add_argument("--casadi-starts", type=int, default=8, help="the challengers' CasADi starts a cycle "
                        "(default %(default)s)")
    parser.add_argument("--out", type=_out_dir, default=Path("results/compare"),
                        help="output directory (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (on stderr)")
    add_episode_settings(parser, sweep=True, defaults=copy.deepcopy(DEFAULTS), planners=False)


def command(args) -> int:
    """``rover-ipp compare-planners``: every input checked, then the replays, then the table."""
    from planners import OBJECTIVES
    from planners.casadi_planner import MAX_STARTS, symbolic_objective_problem

    from ..core.experiment import command_line_configs  # the episodes the command line's settings describe
    from ..core.config import ConfigError
    from ..core.settings import check_at_most

    if args.casadi_starts < 1:
        raise ConfigError(f"--casadi-starts must be >= 1, got {args.casadi_starts}")
    check_at_most("--casadi-starts", args.casadi_starts, MAX_STARTS, "memory grows as starts x readings")
    configs, _ = command_line_configs(args)
    for config in configs:
        if config.objective is None:
            raise ConfigError(f"compare-planners replays the cycles of a scored objective; planner {config.planner} "
                              f"scores none; allowed: {', '.join(OBJECTIVES.names())}")
        problem = symbolic_objective_problem(OBJECTIVES.get(config.objective).factory)
        if problem is not None:
            raise ConfigError(f"compare-planners: {problem}")
        if config.gp != "exact":  # the challengers, casadi and de+casadi, plan on the exact belief only
            raise ConfigError(f"compare-planners: --gp {config.gp}: its CasADi challengers plan on the exact belief "
                              "only (their NLP holds the exact GP's Cholesky factor); use --gp exact")
    study_folder(args.out)  # before the bar, so a refusal is one line
    from tqdm import tqdm

    with tqdm(total=len(configs), desc="compare-planners", unit="replay", disable=args.no_progress,
              file=sys.stderr) as bar:
        def report(line: str) -> None:
            tqdm.write(line, file=sys.stdout)
            bar.update()

        summary = replay_all(configs, args.out, args.casadi_starts, report=report)
    print(summary_table(summary), end="")
    return 0


def holds(directory: Path) -> bool:
    """A ``compare-planners`` folder: it holds replays."""
    return next(Path(directory).glob("replay_*.json"), None) is not None


STUDY = Study(*LISTED["compare"], configs=study_configs, run=run_study, report=compare_report, figure=None,
              outputs=("summary.md", "summary.json"), holds=holds, add_arguments=add_arguments, command=command)
