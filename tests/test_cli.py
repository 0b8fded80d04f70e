"""The command line: results on disk, and one-line errors with exit status 2 for bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.cli import main
from helpers import result_file, run_names

ROOT = Path(__file__).resolve().parents[1]


def bad_field_files(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"domain": [[0, 0], [0, 20]], "bumps": [{"center": [1, 1], "sigma": 1, "height": 1}]}))
    grid = tmp_path / "flat.npy"
    np.save(grid, np.zeros(5))
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps({"domain": [[0, 30], [0, 30]], "bumps": [{"center": [5, 5], "sigma": 2, "height": 1}]}))
    return {"broken": broken, "empty": empty, "grid": grid, "wide": wide}


BAD_RUNS = [
    (["--budget", "-5"], "budget must be a finite number > 0"),
    (["--budget", "inf"], "budget must be a finite number > 0"),
    (["--budget", "nan"], "budget must be a finite number > 0"),
    (["--max-segment-length", "0"], "--max-segment-length must be a finite number > 0, got 0.0"),
    (["--horizon", "0"], "horizon must be an integer from 1 to 8, got 0"),
    (["--objective", "greedy"], "unknown objective 'greedy'; allowed: aefe"),
    (["--planner", "cmaes"], "unknown planner 'cmaes'; allowed: de"),
    (["--start", "25,3"], "outside the field's domain"),
    (["--start", "3"], "start must be X,Y"),
    (["--seed", "-1"], "seed must be an integer >= 0"),
    (["--field", "missing.json"], "no such file"),
    (["--field", "{broken}"], "not valid JSON"),
    (["--field", "{empty}"], "is empty"),
    (["--field", "{grid}"], "2-D array of real numbers"),
    (["--budget", "lots"], "invalid float value"),
    (["--world", "mars"], "unknown world 'mars'; allowed: kinematic, mujoco"),
    (["--terrain", "craters", "--field", "{wide}"], "the craters terrain (128 x 128 cells of 0.20 m) holds field domains"),
    (["--terrain", "dunes"], "terrain must be procedural, craters, flat or a .npy file, got 'dunes'"),
    (["--max-slope", "0"], "--max-slope must be a finite number > 0"),
    (["--max-slope", "95"], "max-slope must be"),
    (["--max-slope", "nan"], "max-slope must be"),
    (["--plan-cost", "energy"], "--plan-cost energy divides EFE by a plan's predicted Wh, which only an energy budget"),
    (["--plan-cost", "joules"], "unknown --plan-cost 'joules'; allowed: distance, energy"),
    (["--world", "mujoco", "--terrain", "hills.npy"], "terrain hills.npy: cannot read it"),
    (["--world", "mujoco", "--terrain", "{grid}"], "128 x 128 heights in [0, 2.0] m"),
    (["--terrain", "{grid}"], "its shape is (5,); expected 'procedural', 'craters', 'flat' or a .npy file"),
    (["--video", "{out}/v.mp4"], "--video: the kinematic world cannot be filmed"),
    (["--world", "mujoco", "--video", "{out}/v.mp4", "--camera", "overhead"], "unknown camera 'overhead'"),
    (["--world", "mujoco", "--video", "{out}/v.mp4", "--timelapse", "0"], "timelapse must be an integer >= 1"),
    (["--world", "mujoco", "--video", "{out}/v.avi"], "video path must end in .mp4"),
    (["--world", "mujoco", "--video", "{out}/v.mp4", "--video-size", "640"], "video size must be WIDTHxHEIGHT"),
    (["--camera", "overhead"], "unknown camera 'overhead'"),  # checked without --video too
    (["--gp-mean", "linear"], "unknown --gp-mean 'linear'; allowed: constant, zero"),
    (["--gp-fit", "many"], "unknown --gp-fit 'many'; allowed: screened, fixed"),
    (["--search-box", "square"], "unknown --search-box 'square'; allowed: feasible, domain"),
    (["--y-best", "max"], "unknown --y-best 'max'; allowed: reading, mean"),
]


@pytest.mark.parametrize("args, message", BAD_RUNS)
def test_bad_run_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, message):
    files = bad_field_files(tmp_path)
    out = tmp_path / "out"
    args = [a.format(out=out, **files) for a in args]
    assert main(["run", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_unwritable_output_directory_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("I am a file")
    assert main(["run", "--budget", "5", "--out", str(blocker / "out")]) == 2
    err = capsys.readouterr().err
    assert f"--out {blocker / 'out'}: {blocker} is a file, not a folder" in err and err.count("\n") == 1
    assert blocker.read_text() == "I am a file"


BAD_SWEEPS = [
    (["--objectives", "aefe,nope"], "unknown objective 'nope'; allowed: a comma list of aefe"),
    (["--planners", "de,cmaes"], "unknown planner 'cmaes'; allowed: a comma list of de, casadi, de+casadi"),
    (["--world", "kinematic,mars"], "unknown world 'mars'"),
    (["--executor", "spark"], "unknown executor 'spark'; allowed: local, dask"),
    (["--scheduler", "tcp://10.0.0.5:8786"], "--scheduler needs --executor dask"),
    (["--workers", "0"], "--workers must be >= 1"),
]


@pytest.mark.parametrize("args, message", BAD_SWEEPS)
def test_bad_sweep_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, message):
    assert main(["sweep", "--seeds", "1", "--out", str(tmp_path / "s"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "s").exists()


def test_bad_demo_video_options_are_refused_before_the_output_folder_exists(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--camera", "bogus"]) == 2
    assert "unknown camera 'bogus'" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_sweep_terrain_goes_to_the_mujoco_runs_and_names_them(tmp_path):
    assert main(["sweep", "--objectives", "aefe", "--world", "kinematic,mujoco", "--terrain", "flat",
                 "--seeds", "1", "--budget", "3", "--workers", "2", "--no-progress", "--out", str(tmp_path)]) == 0
    assert run_names(tmp_path) == ["aefe_de_kinematic_seed000", "aefe_de_mujoco-flat_seed000"]
    assert json.loads(result_file(tmp_path, "aefe_de_mujoco-flat_seed000").read_text())["config"]["terrain"] == "flat"


def test_sweep_crosses_planners_and_worlds_with_one_coverage_run_per_world(tmp_path):
    assert main(["sweep", "--objectives", "aefe,coverage", "--planners", "de,casadi", "--world",
                 "kinematic,mujoco", "--seeds", "1", "--budget", "4", "--workers", "2",
                 "--no-progress", "--out", str(tmp_path)]) == 0
    assert run_names(tmp_path) == sorted(
        [f"aefe_{p}_{w}_seed000" for p in ("de", "casadi") for w in ("kinematic", "mujoco")]
        + [f"coverage_{w}_seed000" for w in ("kinematic", "mujoco")])
    mujoco = json.loads(result_file(tmp_path, "aefe_casadi_mujoco_seed000").read_text())
    assert mujoco["config"]["planner"] == "casadi" and mujoco["physics"]["simulated_seconds"] > 0


def test_plot_of_an_empty_directory_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "no results JSON files" in capsys.readouterr().err


def test_run_then_plot_writes_results_figures_and_table(tmp_path, capsys):
    for objective in ("aefe", "coverage"):
        for seed in (0, 1):
            assert main(["run", "--objective", objective, "--seed", str(seed), "--budget", "20",
                         "--out", str(tmp_path)]) == 0
    result = json.loads(result_file(tmp_path, "aefe_de_kinematic_seed001").read_text())
    assert result["config"]["budget"] == 20.0 and result["config"]["seed"] == 1
    assert main(["plot", str(tmp_path)]) == 0
    table = (tmp_path / "comparison.md").read_text()
    assert "| aEFE | 2 |" in table and "| Coverage | 2 |" in table
    single = result_file(tmp_path, "aefe_de_kinematic_seed000").with_suffix(".png")
    for path in (tmp_path / "comparison.png", single):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_console_script_help_and_error_exit_codes():
    exe = Path(sys.executable).with_name("rover-ipp")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "evaluation.cli"]
    help_text = subprocess.run([*cmd, "run", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert help_text.returncode == 0 and "--objective" in help_text.stdout
    bad = subprocess.run([*cmd, "run", "--budget", "0"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def test_sensitivity_runs_each_variant_into_its_folder_and_plot_tabulates_them(tmp_path, capsys):
    from evaluation.studies.sensitivity import METHODS, variant_summary as summary_of

    out = tmp_path / "sens"
    assert main(["sensitivity", "--variants", "paper,gp-mean-zero", "--seeds", "2", "--budget", "12",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    runs = {}
    for name, mean in (("paper", "constant"), ("gp-mean-zero", "zero")):
        files = sorted((out / name).glob("*.json"))
        assert len(files) == len(METHODS) * 2
        runs[name] = [json.loads(f.read_text()) for f in files]
        assert {r["config"]["gp_mean"] for r in runs[name]} == {mean}
    assert main(["plot", str(out)]) == 0
    text = (out / "sensitivity.md").read_text()
    assert (out / "sensitivity.png").stat().st_size > 0
    assert "## budget = 12.0 (`paper`)" in text and "## budget = 12.0, gp_mean = zero (`gp-mean-zero`)" in text
    assert text.index("(`paper`)") < text.index("(`gp-mean-zero`)")
    # the numbers, by hand
    zero = runs["gp-mean-zero"]
    rmse = [r["metrics"]["rmse"][-1] for r in zero if r["config"]["objective"] == "mi"]
    assert f"| MI | 2 | {np.mean(rmse):.3f} ± {np.std(rmse, ddof=1) / np.sqrt(2):.3f} |" in text
    high = sum(r["metrics"]["simple_regret"][-1] > 0.5 for r in zero if r["config"]["objective"] == "mi")
    assert summary_of(zero)["methods"]["mi"]["high_regret"] == high
    by_seed = {(r["config"]["objective"], r["config"]["seed"]): r["metrics"]["simple_regret"][-1] for r in zero}
    diffs = [by_seed["aefe", s] - by_seed["efe", s] for s in (0, 1)]
    assert f"regret {np.mean(diffs):.3f} ± {np.std(diffs, ddof=1) / np.sqrt(2):.3f}." in text
    summary = summary_of(zero)
    means = {m: (v["rmse"][0], v["regret"][0]) for m, v in summary["methods"].items()}
    dominated = {m for m, (a, b) in means.items()
                 if any(c <= a and d <= b and (c, d) != (a, b) for o, (c, d) in means.items())}
    assert set(summary["pareto"]) == set(means) - dominated
    assert summary["claims"]["aEFE is on the Pareto front"] == ("aefe" not in dominated)
    assert summary["claims"]["aEFE's final regret beats EFE's"] == (np.mean(diffs) < 0)
    assert "| claim | holds in |" in text


def test_sensitivity_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["sensitivity", "--variants", "paper,warp", "--out", str(tmp_path / "s")]) == 2
    assert "unknown variant 'warp'; allowed: a comma list of paper, gp-mean-zero" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
