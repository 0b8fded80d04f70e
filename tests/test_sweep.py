"""Sweeps: resumable, atomic, every run exactly once, the same results as a direct run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from evaluation.config import EpisodeConfig
from evaluation.episode import run_episode
from evaluation.results_io import TEMP_MARKER, read_result
from evaluation.sweep import run_sweep
from tests.helpers import without_timings

ROOT = Path(__file__).resolve().parents[1]
OBJECTIVES, SEEDS, BUDGET = ("aefe", "ucb", "coverage"), 4, 25.0


def expected_names():
    return {f"{o}_{'de'}_kinematic_seed{s:03d}.json" for o in OBJECTIVES for s in range(SEEDS)}


def sweep_command(out):
    return [sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", ",".join(OBJECTIVES),
            "--seeds", str(SEEDS), "--budget", str(BUDGET), "--workers", "2", "--no-progress",
            "--out", str(out)]


@pytest.mark.slow
def test_killed_sweep_resumes_with_every_run_exactly_once(tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.Popen(sweep_command(out), cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len([p for p in out.glob("*.json") if TEMP_MARKER not in p.name]) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    proc.wait()
    before = {p.name: p.read_bytes() for p in out.glob("*.json") if TEMP_MARKER not in p.name}
    assert 2 <= len(before) < len(expected_names()), "the kill should land mid-sweep"
    assert all(read_result(out / name) is not None for name in before), "a finished file is whole"

    rerun = subprocess.run(sweep_command(out), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(before)} already finished" in rerun.stdout
    names = {p.name for p in out.iterdir()}
    assert names == expected_names()  # exactly once each, no temp files left
    for name, data in before.items():
        assert (out / name).read_bytes() == data  # finished runs were not redone or touched
    for name in names:
        result = read_result(out / name)
        assert result["status"] == "completed" and result["path_length"] <= BUDGET


def test_sweep_result_equals_a_direct_run_and_a_rerun_runs_nothing(tmp_path):
    configs = [EpisodeConfig(objective="aefe", seed=s, budget=15.0) for s in (0, 1)]
    summary = run_sweep(configs, tmp_path, workers=2, show_progress=False)
    assert summary.ran == sorted(c.run_name for c in configs) and not summary.failed
    direct = run_episode(configs[1])
    swept = json.loads((tmp_path / f"{configs[1].run_name}.json").read_text())
    assert without_timings(swept) == without_timings(json.loads(json.dumps(direct)))
    again = run_sweep(configs, tmp_path, workers=2, show_progress=False)
    assert again.ran == [] and sorted(again.skipped) == sorted(c.run_name for c in configs)


def test_a_result_with_another_config_is_rerun_not_trusted(tmp_path):
    config = EpisodeConfig(objective="coverage", seed=0, budget=10.0)
    stale = run_episode(EpisodeConfig(objective="coverage", seed=0, budget=12.0))
    (tmp_path / f"{config.run_name}.json").write_text(json.dumps(stale))
    (tmp_path / f"{config.run_name}.json{TEMP_MARKER}123").write_text("{partial")
    summary = run_sweep([config], tmp_path, workers=1, show_progress=False)
    assert summary.ran == [config.run_name]
    assert read_result(tmp_path / f"{config.run_name}.json")["config"]["budget"] == 10.0
    assert not list(tmp_path.glob(f"*{TEMP_MARKER}*"))
