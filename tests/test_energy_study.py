"""``rover-ipp energy``: its missions, its report's numbers against the results by hand, and
its bad input (kinematic world, a small battery: seconds)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.studies.terrain_energy import ARMS, arm_of, metric_at_energy, mission_figures


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("energy")
    assert main(["energy", "--seeds", "2", "--worlds", "kinematic", "--budget", "3", "--workers", "2",
                 "--no-progress", "--out", str(out)]) == 0
    runs = [json.loads(p.read_text()) for p in sorted((out / "kinematic" / "missions").glob("*.json"))]
    return out, runs


def test_the_study_runs_each_method_arm_and_seed_on_craters_with_one_battery(study):
    _, runs = study
    cells = {(r["config"]["objective"], arm_of(r["config"]), r["config"]["seed"]) for r in runs}
    assert cells == {(m, a, s) for m in ("aefe", "efe") for a in ARMS for s in (0, 1)}
    assert {(r["config"]["terrain"], r["config"]["field"], r["config"]["budget"]) for r in runs} == {
        ("craters", "crater-ice", 3.0)}
    assert all(r["energy"] <= 3.0 + 1e-12 for r in runs)


def test_the_report_is_the_results_by_hand(study):
    out, runs = study
    text = (out / "energy.md").read_text()
    assert (out / "energy.png").stat().st_size > 0
    limited = [r for r in runs if r["config"]["objective"] == "efe" and arm_of(r["config"]) == "per-Wh, slope limit"]
    rmse = [r["metrics"]["rmse"][-1] for r in limited]
    readings = [len(r["samples"]) for r in limited]
    row = next(line for line in text.splitlines() if line.startswith("| EFE | per-Wh, slope limit | 2 |"))
    assert f"| {np.mean(rmse):.3f} ± {np.std(rmse, ddof=1) / np.sqrt(2):.3f} |" in row
    assert f"| {np.mean(readings):.1f} ± {np.std(readings, ddof=1) / np.sqrt(2):.1f} |" in row
    assert "| 0 (0) |" in row  # the limited arm broke the limit on no step
    free = {r["config"]["seed"]: r for r in runs if r["config"]["objective"] == "efe" and arm_of(r["config"]) == "per-Wh"}
    differences = [limited_run["metrics"]["rmse"][-1] - free[limited_run["config"]["seed"]]["metrics"]["rmse"][-1]
                   for limited_run in limited]
    paired = next(line for line in text.splitlines() if line.startswith("| EFE | per-Wh, slope limit − per-Wh | 2 |"))
    assert f"| {np.mean(differences):.3f} ± {np.std(differences, ddof=1) / np.sqrt(2):.3f} |" in paired


def test_a_metric_at_an_energy_is_its_last_value_then_and_carries_on_after_the_end(study):
    _, runs = study
    run = runs[0]
    spent, rmse = run["metrics"]["energy"], run["metrics"]["rmse"]
    k = len(spent) // 2
    assert metric_at_energy(run, "rmse", spent[k]) == rmse[k]
    assert metric_at_energy(run, "rmse", spent[k] + 1e-12) == rmse[k]
    assert metric_at_energy(run, "rmse", 1e3) == rmse[-1]
    grid = np.linspace(0.0, 4.0, 9)  # the figure's form: an array of energies at once
    assert metric_at_energy(run, "rmse", grid).tolist() == [metric_at_energy(run, "rmse", e) for e in grid]
    figures = mission_figures(run, 20.0)
    assert figures["violations"] == sum(p.get("max_tilt_deg", 0.0) > 20.0 for p in run["plans"])


@pytest.mark.parametrize("args, message", [
    (["--worlds", "mars"], "unknown world 'mars'; allowed: a comma list of kinematic, mujoco"),
    (["--budget", "600"], "--budget: budget 600 Wh is more than the Husky's battery holds"),
    (["--mujoco-seeds", "0"], "--mujoco-seeds must be >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    assert main(["energy", "--out", str(tmp_path / "e"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "e").exists()
