"""The plug-in API is a pure refactor: results recorded at commit 243c9a6, before it
(``tests/data/before_plugins``, written by ``record.py`` there), are reproduced bit for bit,
timings aside, for every built-in method, both CasADi planners, both worlds, a field file and
non-default settings.

What moved is the config's layout, not the runs: DE's ``de_maxiter`` / ``de_popsize`` are now
the planner's parameters (``planner_params``), every component's parameters are recorded in
full, and Coverage is the ``coverage`` planner (``objective`` null) rather than an objective.
So ``config``, ``identity`` and ``run_hash`` are compared through that mapping; every other key
must be equal, once the one key results gained since is taken out (the mission clock in
``metrics``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.episode import run_episode

from helpers import MOVED_TO_PLANNER_PARAMS as MOVED, todays_config, todays_config_dict, without_timings

RECORDED = Path(__file__).parent / "data" / "before_plugins"
FILES = sorted(RECORDED.glob("*.json"))


def test_the_recorded_files_cover_every_builtin_method_planner_and_world():
    configs = [json.loads(p.read_text())["config"] for p in FILES]
    assert {c["objective"] for c in configs} == {"aefe", "efe", "ei", "ucb", "mi", "var", "coverage"}
    assert {c["planner"] for c in configs} == {"de", "casadi", "de+casadi"}
    assert {c["world"] for c in configs} == {"kinematic", "mujoco"}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if "mujoco" in p.name else p
                                  for p in FILES], ids=lambda p: p.stem)
def test_todays_code_reproduces_the_results_recorded_before_the_plugin_api(path):
    recorded = without_timings(json.loads(path.read_text()))
    config = todays_config(recorded["config"])
    result = json.loads(json.dumps(without_timings(run_episode(config))))
    old_config = todays_config_dict(recorded["config"])
    assert {k: result["config"][k] for k in old_config} == old_config
    if config.planner == "de":
        assert result["config"]["planner_params"] == {MOVED[k]: recorded["config"][k] for k in MOVED}
    assert result["metrics"].pop("mission_time")  # the one key results gained since (0.3.0's clock)
    for key in recorded:
        if key not in ("config", "identity", "run_hash"):
            assert result[key] == recorded[key], f"{key} differs"
