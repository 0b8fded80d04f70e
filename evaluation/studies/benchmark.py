"""The field-suite benchmark: every method on many fields, with a held-out split.

Draft: the configurations.
"""

from __future__ import annotations

METHODS = ("aefe", "efe", "ei", "ucb", "mi", "var", "coverage")


def method_settings(method: str, planner: str = "de") -> dict:
    """The episode settings of ``method`` (an objective, or a planner that scores none)."""
    from ..core.components import PLANNERS

    if method in PLANNERS.names() and not PLANNERS.get(method).spec.needs_objective:
        return {"objective": None, "planner": method}
    return {"objective": method, "planner": planner}


def paper_configs(split: str = "test", seeds: int = 5, methods=METHODS, planners=("de",), version: str = "v1"):
    """Every method (at the paper's settings) x planner x field of ``split`` x seed, the
    longest-running method (UCB) first so that a pool's last runs are short ones."""
    from ..core.config import EpisodeConfig
    from ..suite import load_suite

    fields = load_suite(version).select(split)
    order = sorted(methods, key=lambda m: m != "ucb")
    configs, seen = [], set()
    for method in order:
        for planner in planners:
            settings = method_settings(method, planner)
            key = tuple(sorted(settings.items()))
            if key in seen:
                continue
            seen.add(key)
            for field in fields:
                for seed in range(seeds):
                    configs.append(EpisodeConfig(seed=seed, **settings, **field.settings()))
    return configs
