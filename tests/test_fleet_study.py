"""The team study, small: its runs are the shipped experiments' and its report's numbers are
the files' own; a lone kinematic rover's steps are timed by the team's speed model."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import evaluation.studies.fleet as study
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from rover_env import KinematicExploreEnv, SEGMENT_SAMPLES, default_field
from rover_env.motion import drive_time


def test_the_studys_missions_are_the_shipped_experiments():
    on, off = study.mission_configs("fantasies-on", seeds=2), study.mission_configs("fantasies-off", seeds=2)
    assert sorted((c.rovers, c.team_fantasies, c.seed) for c in on) == [(k, "on", s) for k in (1, 2, 4) for s in (0, 1)]
    assert sorted((c.rovers, c.team_fantasies) for c in off) == [(2, "off"), (2, "off"), (4, "off"), (4, "off")]
    assert {c.budget for c in on + off} == {200.0} and {c.objective for c in on + off} == {"aefe"}


def test_a_lone_kinematic_rovers_clock_times_each_step_by_the_speed_model():
    """From rest, facing the direction of its last motion: the team's speed model, step by
    step over the exact paths; the episode records that clock beside its metrics."""
    env = KinematicExploreEnv(default_field(), budget=12.0, seed=0)
    env.reset()
    rng, heading, clock = np.random.default_rng(1), 0.0, 0.0
    for _ in range(5):
        start = env.last_step_path[-1]
        env.step(np.linspace(start, np.clip(start + rng.uniform(-3, 3, 2), 0, 20), SEGMENT_SAMPLES))
        path = env.last_step_path
        clock += drive_time(path, heading)
        heading = math.atan2(*(path[-1] - path[-2])[::-1])
        assert env.mission_time() == pytest.approx(clock, rel=1e-12)
    result = run_episode(EpisodeConfig(objective="mi", budget=6.0))
    times = study.mission_times(result)
    assert len(times) == len(result["metrics"]["rmse"]) and times[0] == 0.0 and np.all(np.diff(times) > 0)


def test_a_small_study_reports_what_its_files_hold(tmp_path, monkeypatch, capsys):
    real = study.mission_configs
    monkeypatch.setattr(study, "mission_configs", lambda mode, seeds, budget=200.0, world="kinematic": real(mode, seeds, 6.0, world))
    assert study.run_study(tmp_path / "fleet", seeds=2, workers=2, show_progress=False, report=lambda line: None) == 0
    text = study.fleet_report(tmp_path / "fleet")
    runs = [json.loads(p.read_text()) for p in (tmp_path / "fleet" / "fantasies-off" / "missions").glob("*4rovers*.json")]
    assert len(runs) == 2
    rmse = np.array([r["metrics"]["rmse"][-1] for r in runs])
    row = next(line for line in text.splitlines() if line.startswith("| K = 4, no fantasies |"))
    assert f"| {rmse.mean():.3f} ± {rmse.std(ddof=1) / np.sqrt(2):.3f} |" in row
    assert [line.split(" |")[0] for line in text.splitlines() if line.startswith("| K = ")] == [
        "| K = 1", "| K = 2", "| K = 2, no fantasies", "| K = 4", "| K = 4, no fantasies"]
    assert (tmp_path / "fleet" / "fleet.png").stat().st_size > 10_000

    # another study's run of one cell beside these: refused before running, and never pooled
    other = dict(runs[0], config={**runs[0]["config"], "max_segment_length": 4.0})
    (tmp_path / "fleet" / "fantasies-off" / "missions" / "aefe_other.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="mixes runs of 4 / off made with other settings"):
        study.fleet_report(tmp_path / "fleet")
    monkeypatch.setattr(study, "mission_configs", lambda mode, seeds, budget=200.0, world="kinematic": [
        dataclasses.replace(c, max_segment_length=4.0) for c in real(mode, seeds, 6.0, world)])
    with pytest.raises(ValueError, match="made with other settings; move it away or use another --out"):
        study.run_study(tmp_path / "fleet", seeds=2, workers=1, show_progress=False, report=lambda line: None)


@pytest.mark.slow
def test_the_study_in_mujoco_reports_the_physics_clock_and_the_contacts(tmp_path, capsys):
    from evaluation.cli import main

    assert main(["fleet", "--world", "mujoco", "--seeds", "1", "--budget", "4", "--no-progress",
                 "--out", str(tmp_path / "fm")]) == 0
    text = (tmp_path / "fm" / "fleet.md").read_text()
    assert "aEFE, mujoco world" in text and "time by the physics" in text
    rows = {line.split(" |")[0]: line for line in text.splitlines() if line.startswith("| K = ")}
    contacts = {k: [c.strip() for c in row.strip(" |").split("|")][-2] for k, row in rows.items()}  # then fallbacks
    assert contacts["| K = 1"] == "-"  # a lone rover touches no one
    runs = [json.loads(p.read_text()) for p in (tmp_path / "fm").glob("*/missions/*.json")]
    assert len(runs) == 5 and {r["config"]["world"] for r in runs} == {"mujoco"}
    for r in runs:
        assert study.mission_times(r)[-1] == r["physics"]["simulated_seconds"]
    teams = [r for r in runs if r.get("team") and r["config"]["rovers"] == 4 and r["config"]["team_fantasies"] == "on"]
    assert contacts["| K = 4"] == (f"{teams[0]['physics']['rover_contacts']} (in "
                                   f"{int(teams[0]['physics']['rover_contacts'] > 0)} runs)")


def test_the_study_refuses_a_world_without_a_team_in_one_line(capsys):
    from evaluation.cli import main

    assert main(["fleet", "--world", "nowhere", "--seeds", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "rover-ipp fleet: error: --world: unknown world 'nowhere'; allowed: kinematic, mujoco"
