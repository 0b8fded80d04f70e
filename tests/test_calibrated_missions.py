"""Missions of the calibrated rover and of energy budgets (issue 21), recorded by
``tests/data/calibrated/record.py``, are reproduced, timings aside: a MuJoCo mission on the
procedural terrain and one on the flat (the missions of ``tests/data/before_plugins`` and
``tests/data/reference`` in MuJoCo were driven by the rover before its calibration, and no
longer reproduce: that rover hopped through its turns), and energy budgets in MuJoCo, in the
kinematic world, with CasADi and for a team of two with a battery each. Reproduced means what
:func:`helpers.assert_reproduces` says: every key alike, positions and readings to the
mission's absolute tolerance, metrics to a relative one; the recorded config, its energy model
included, is the one rerun. Where a mission ran is never compared: its provenance (the CPU, the
libraries), its wall times and the release in its identity (whose run hash is compared as the
hash of the recorded identity at today's release)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode

from helpers import assert_reproduces, position_tolerance, without_timings

RECORDED = Path(__file__).parent / "data" / "calibrated"
FILES = sorted(RECORDED.glob("*.json"))


def test_the_recorded_missions_cover_both_worlds_both_budgets_and_a_team():
    configs = [json.loads(p.read_text())["config"] for p in FILES]
    assert {(c["world"], c.get("budget_kind", "distance")) for c in configs} == {("mujoco", "distance"), ("mujoco", "energy"),
                                                                  ("kinematic", "energy")}
    assert any(c.get("rovers") == 2 for c in configs) and any("casadi" in c["planner"] for c in configs)


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if "mujoco" in p.name else p
                                  for p in FILES], ids=lambda p: p.stem)
def test_todays_code_reproduces_the_calibrated_rovers_and_the_energy_budgets_missions(path):
    recorded = without_timings(json.loads(path.read_text()))
    config = EpisodeConfig.from_dict(recorded["config"])
    result = json.loads(json.dumps(without_timings(run_episode(config))))
    if config.budget_kind == "energy":  # hard: no rover drew more than its battery's share
        per_rover = [r["energy"] for r in result["team"]["per_rover"]] if result.get("team") else [result["energy"]]
        assert max(per_rover) <= config.budget / config.rovers + 1e-12
    assert_reproduces(result, recorded, absolute=position_tolerance(config))
