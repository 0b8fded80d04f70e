"""The horizon study, small: its runs are the shipped experiments' and its report's numbers are
the files' own."""

from __future__ import annotations

import json

import numpy as np
import pytest

import evaluation.studies.horizons as horizons
from evaluation.core.experiment import read_experiment
from planners.calibration import CACHE_ENV


def test_the_studys_missions_are_the_shipped_experiments(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))  # known rates: nothing measured, nothing written at home
    rates = {"plans_per_second": 30000.0, "plans_per_start": 300.0, "plans_per_ipopt_start": 600.0}
    (tmp_path / "planning_rates.json").write_text(json.dumps({str(n): rates for n in (2, 3, 5, 8)}))
    default, equal = (horizons.mission_configs(mode, seeds=2) for mode in ("default", "equal-time"))
    assert len(default) == len(equal) == 2 * 3 * 4 * 2  # objectives x planners x horizons x seeds
    assert {(c.objective, c.planner, c.horizon) for c in default} == {
        (o, p, n) for o in ("aefe", "efe") for p in ("de", "casadi", "de+casadi") for n in (2, 3, 5, 8)}
    assert {c.planning_time for c in default} == {None}
    assert {c.planning_time for c in equal} == {read_experiment("horizons_equal_time")["planning_time"]} == {0.05}


def test_a_small_study_reports_what_its_files_hold(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "planning_rates.json").write_text(
        json.dumps({"2": {"plans_per_second": 30000.0, "plans_per_start": 300.0, "plans_per_ipopt_start": 600.0}}))
    monkeypatch.setattr(horizons, "HORIZONS", (2,))
    monkeypatch.setattr(horizons, "OBJECTIVES", ("efe",))
    real = horizons.mission_configs
    monkeypatch.setattr(horizons, "mission_configs", lambda mode, seeds, budget=200.0: [
        c for c in real(mode, seeds, budget) if c.horizon == 2 and c.objective == "efe"])
    assert horizons.run_study(tmp_path / "study", seeds=2, replay_seeds=1, workers=2, budget=5.0,
                              show_progress=False, report=lambda line: None) == 0
    text = horizons.horizon_report(tmp_path / "study")
    summary = json.loads((tmp_path / "study" / "equal-time" / "cycles-n2" / "summary.json").read_text())
    q = summary["de+casadi"]["ratio_to_de_quartiles"]
    assert f"| 2 | de+casadi | {' / '.join(f'{v:.2f}' for v in q)} |" in text
    runs = [json.loads(p.read_text()) for p in (tmp_path / "study" / "default" / "missions").glob("efe_casadi_*.json")]
    assert len(runs) == 2
    rmse = np.array([r["metrics"]["rmse"][-1] for r in runs])
    assert f"| efe | 2 | casadi | 2 | {rmse.mean():.3f} ± {rmse.std(ddof=1) / np.sqrt(2):.3f} |" in text
    equal = [json.loads(p.read_text()) for p in (tmp_path / "study" / "equal-time" / "missions").glob("efe_de_*.json")]
    assert {r["config"]["planner_params"]["maxiter"] for r in equal} == {0.05 * 30000 // 20 - 1}  # 74 generations
    assert (tmp_path / "study" / "horizons.png").stat().st_size > 10_000

    # The same folder for the study with IPOPT under the CasADi planners: refused before any run,
    # and a report over a folder that mixes the two refuses to pool them.
    import dataclasses

    ipopt = lambda mode, seeds, budget=200.0: [  # noqa: E731
        dataclasses.replace(c, planner_params={"solver": "ipopt"}) if "casadi" in c.planner else c
        for c in real(mode, seeds, budget) if c.horizon == 2 and c.objective == "efe"]
    monkeypatch.setattr(horizons, "mission_configs", ipopt)
    before = sorted(p.name for p in (tmp_path / "study").rglob("*.json"))
    with pytest.raises(ValueError, match="made with other settings; move it away or use another --out"):
        horizons.run_study(tmp_path / "study", seeds=2, replay_seeds=1, workers=1, budget=5.0,
                           show_progress=False, report=lambda line: None)
    assert sorted(p.name for p in (tmp_path / "study").rglob("*.json")) == before
    other = dict(runs[0], config={**runs[0]["config"], "planner_params": {**runs[0]["config"]["planner_params"],
                                                                          "solver": "ipopt"}})
    (tmp_path / "study" / "default" / "missions" / "efe_casadi_other.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="mixes runs of casadi / efe / 2 made with other settings"):
        horizons.horizon_report(tmp_path / "study")


@pytest.mark.parametrize("args, message", [(["--seeds", "0"], "--seeds must be >= 1, got 0"),
                                           (["--budget", "-3"], "budget must be a finite number > 0")])
def test_bad_study_input_is_one_line_exit_2(tmp_path, capsys, args, message):
    from evaluation.cli import main

    assert main(["horizons", *args, "--out", str(tmp_path / "h")]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "h").exists()
