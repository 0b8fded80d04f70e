"""Messages and labels say what was given (issue 35, item 9): a budget over the battery is shown
as given; an experiment of several runs names what tells them apart; comparison.md reads its
checkpoints from the budget; ``plot --run`` on a study folder is refused; a lone rover's label
names no team setting."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.config import ConfigError, EpisodeConfig


def one_line_refusal(capsys, argv) -> str:
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def test_a_budget_just_over_the_battery_is_shown_as_given():
    with pytest.raises(ConfigError, match=r"^budget 480.0001 Wh is more than the Husky's battery holds \(480 Wh"):
        EpisodeConfig(budget_kind="energy", budget=480.0001).validate()
    with pytest.raises(ConfigError, match=r"^budget 960.0002 Wh \(480.0001 Wh a rover\) is more than"):
        EpisodeConfig(budget_kind="energy", budget=960.0002, rovers=2, budget_sharing="per-rover").validate()


def test_run_of_an_experiment_of_several_runs_names_the_flags_that_pick_one(tmp_path, capsys):
    err = one_line_refusal(capsys, ["run", "--config", "comparison", "--seed", "1", "--out", str(tmp_path / "o")])
    assert err.endswith("describes 7 runs; run takes one: give one --objective (aefe, efe, ei, ucb, ...) and one "
                        "--planner (de, coverage) (or use sweep for all of them)")
    assert "--seed" not in err  # it was given
    assert not (tmp_path / "o").exists()


def _run(objective, lengths, rmse, budget, budget_kind="distance", rovers=1, **config):
    return {"config": {"objective": objective, "seed": 0, "planner": "de", "world": "kinematic", "budget": budget,
                       "budget_kind": budget_kind, "rovers": rovers, **config},
            "status": "completed", "path_length": lengths[-1], "plan_times_s": [0.1], "samples": [{}] * len(lengths),
            "metrics": {"path_length": lengths, "rmse": rmse, "simple_regret": rmse}}


def test_the_along_table_reads_at_quarters_of_the_budget_and_of_the_path_of_an_energy_run():
    from evaluation.reports.plots import along_lengths, along_table

    forty = [_run("mi", [0.0, 9.0, 21.0, 39.5], [1.0, 0.8, 0.6, 0.5], 40.0)]
    assert along_lengths(forty) == (10.0, 20.0, 30.0)
    table = along_table(forty)
    assert table.splitlines()[0] == "| method | RMSE at 10 m | 20 m | 30 m | regret at 10 m | 20 m | 30 m |"
    assert "| MI | 0.800 (one run) | 0.800 (one run) | 0.600 (one run) |" in table  # each after its last reading
    assert along_lengths([*forty, _run("mi", [0.0, 100.0], [1.0, 0.5], 200.0)]) == (10.0, 20.0, 30.0)
    energy = [_run("mi", [0.0, 6.0, 12.0], [1.0, 0.7, 0.4], 1.5, budget_kind="energy")]
    assert along_lengths(energy) == (3.0, 6.0, 9.0)  # Wh are no metres: the path it drove


def test_a_lone_rovers_label_names_no_team_setting():
    from evaluation.reports.plots import group_runs

    lone = _run("aefe", [0.0, 5.0], [1.0, 0.5], 1.0, budget_kind="energy")
    team = _run("aefe", [0.0, 9.0], [1.0, 0.4], 2.0, budget_kind="energy", rovers=2, budget_sharing="per-rover")
    labels = sorted(group_runs([lone, team]))
    assert labels == ["aEFE {budget=1.0, rovers=1}", "aEFE {budget=2.0, budget_sharing=per-rover, rovers=2}"]


def test_plot_refuses_run_options_for_a_study_folder(tmp_path, capsys):
    from evaluation.studies import all_studies

    benchmark = next(s for s in all_studies() if s.name == "benchmark")
    folder = tmp_path / "bench"
    (folder / "paper" / "missions").mkdir(parents=True)  # a benchmark's folder: a part's missions
    assert benchmark.holds(folder)
    before = sorted(p.name for p in folder.iterdir())
    for flags in (["--run", "zzz"], ["--no-run-figure"], ["--x", "energy"]):
        err = one_line_refusal(capsys, ["plot", str(folder), *flags])
        assert err == (f"rover-ipp plot: error: {flags[0]} is for a folder of results; {folder} is a benchmark "
                       "study's, whose report draws its own figures")
    assert sorted(p.name for p in folder.iterdir()) == before
