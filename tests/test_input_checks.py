"""Issue 26, items 2, 6 and 8: one identity per run (team starts as numbers, ``--start`` and
``--starts`` for one rover alike, ``--start`` refused for a team), every input checked
(``--planning-time`` bounded like the budget, a parameter given twice, ``--config ""``, an
objective given to a planner that scores none, an experiment file's unused parameter table),
and the CLI's rough edges (a broken plug-in disables only itself, ``NAME.PARAM=VALUE`` for one
component of a sweep, an experiment file's paths from its folder, one error prefix
``rover-ipp <command>: error:``, and the flags the user typed named in messages)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from evaluation.cli import main
from evaluation.core.config import EpisodeConfig
from helpers import installed_plugin, without_timings
from planners.calibration import CACHE_ENV

ROOT = Path(__file__).resolve().parents[1]
GOOD_RATES = {"plans_per_second": 40000.0, "plans_per_start": 200.0, "plans_per_ipopt_start": 400.0}


def results(directory: Path) -> dict[str, dict]:
    """The results JSON files in ``directory``, by file name."""
    return {p.name: json.loads(p.read_text()) for p in sorted(directory.glob("*.json")) if p.name != "summary.json"}


def refused(capsys, args: list[str], out: Path) -> str:
    """The one error line of ``rover-ipp ARGS --out OUT`` (exit status 2, nothing written)."""
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists()
    return err.rstrip("\n")


@pytest.fixture
def rates(tmp_path, monkeypatch):
    """A private planning-rates cache holding this machine's rates for n = 3 (nothing measured)."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "planning_rates.json").write_text(json.dumps({"3": GOOD_RATES}))


# ------------------------------------------------------------------------------------------
# item 2: one identity per run
def test_team_starts_written_three_ways_are_one_run_with_one_record(tmp_path):
    out = tmp_path / "out"
    for text in ("4,4;16,16", "4.0,4.0;16.0,16.0", " 4 , 4 ; 16 , 16 "):
        assert main(["run", "--objective", "mi", "--rovers", "2", "--starts", text, "--budget", "3",
                     "--no-progress", "--out", str(out)]) == 0
    (name, result), = results(out).items()  # was: three files, three hashes
    assert result["config"]["starts"] == [[4.0, 4.0], [16.0, 16.0]]  # numbers, not the text typed
    assert result["team"]["starts"] == [[4.0, 4.0], [16.0, 16.0]]
    assert name.endswith(f"_{result['run_hash'][:10]}.json")
    assert EpisodeConfig.hash_of(result["identity"]) == result["run_hash"] == EpisodeConfig.from_dict(
        result["config"]).run_hash()


def test_a_lone_rovers_starts_is_the_run_of_its_start(tmp_path):
    for flag in ("--starts", "--start"):
        assert main(["run", "--objective", "mi", flag, "4,4", "--budget", "3", "--no-progress",
                     "--out", str(tmp_path / flag.strip("-"))]) == 0
    (by_starts_name, by_starts), = results(tmp_path / "starts").items()
    (by_start_name, by_start), = results(tmp_path / "start").items()
    assert by_starts_name == by_start_name  # the same run hash: was another one
    assert by_starts["config"]["start"] == [4.0, 4.0] and "starts" not in by_starts["config"]
    assert without_timings(by_starts) == without_timings(by_start)
    # an experiment file's integer start is the run --start 4,4 describes, too
    assert EpisodeConfig(start=(4, 4), budget=3).run_hash() == EpisodeConfig(start=(4.0, 4.0), budget=3.0).run_hash()


def test_start_for_a_team_is_refused_not_recorded_unused(tmp_path, capsys):
    err = refused(capsys, ["run", "--rovers", "2", "--start", "4,4", "--budget", "3"], tmp_path / "out")
    assert err == "rover-ipp run: error: --start is for one rover; give a team's starts with --starts"
    err = refused(capsys, ["run", "--rovers", "2", "--start", "4,4", "--starts", "4,4;16,16", "--budget", "3"],
                  tmp_path / "out")
    assert err.endswith("--start is for one rover; give a team's starts with --starts")


# ------------------------------------------------------------------------------------------
# item 6: every input checked
def test_planning_time_past_its_maximum_is_refused_in_one_line(tmp_path, capsys, rates):
    # --camera bogus after it: the code before this check would have planned 1e9 s a cycle
    err = refused(capsys, ["run", "--planning-time", "1e9", "--camera", "bogus"], tmp_path / "out")
    assert err == ("rover-ipp run: error: --planning-time must be a finite number > 0 and <= 3600, "
                   "got 1000000000.0")
    config = tmp_path / "slow.toml"
    config.write_text("planning_time = 4000.0\n")
    err = refused(capsys, ["sweep", "--config", str(config), "--seeds", "1"], tmp_path / "out")
    assert err.endswith("planning_time must be a finite number > 0 and <= 3600, got 4000.0")  # the file's key


def test_planning_time_past_a_minute_a_cycle_is_warned_about(tmp_path, capsys, rates):
    # the warning comes once the runs are checked; the bad camera then stops the command unrun
    assert main(["run", "--planning-time", "90", "--budget", "20", "--camera", "bogus",
                 "--out", str(tmp_path / "out")]) == 2
    warning, error = capsys.readouterr().err.splitlines()
    assert warning == ("rover-ipp: warning: planning time 90 s a cycle is more than 60 s: the mission plans at "
                       "least 4 cycles (budget / max-segment-length), so it takes at least 6 min")
    assert error.startswith("rover-ipp run: error: unknown camera 'bogus'")
    assert not (tmp_path / "out").exists()
    quick = EpisodeConfig(planning_time=60.0, planning_rates=GOOD_RATES).validate()
    assert quick.warnings() == []  # 60 s is allowed without a word


@pytest.mark.parametrize("args, message", [
    (["--objective", "efe", "--objective-param", "tau2=1,tau2=2"],
     "--objective-param: objective efe: tau2 is given twice (tau2=1 and tau2=2); give it once"),
    (["--planner-param", "maxiter=3, maxiter=3"],
     "--planner-param: planner de: maxiter is given twice (maxiter=3 and maxiter=3); give it once"),
    (["--objective", "aefe", "--objective-param", "kappa=0.1,aefe.kappa=0.2"],
     "--objective-param: objective aefe: kappa is given twice (kappa=0.1 and kappa=0.2); give it once"),
])
def test_a_parameter_given_twice_is_refused(tmp_path, capsys, args, message):
    err = refused(capsys, ["run", "--budget", "3", *args], tmp_path / "out")
    assert err == f"rover-ipp run: error: {message}"  # was: the last value won


def test_an_empty_config_path_is_refused_not_ignored(tmp_path, capsys):
    err = refused(capsys, ["run", "--config", "", "--budget", "3"], tmp_path / "out")
    assert err == "rover-ipp run: error: --config must be an experiment TOML file or the name of a shipped one, not empty"


@pytest.mark.parametrize("args, message", [
    (["run", "--planner", "coverage", "--objective", "aefe"],
     "coverage scores no objective: --objective aefe would not be used; drop it or pick a planner that scores"),
    (["run", "--planner", "coverage", "--objective-param", "tau2_max=5"],
     "coverage scores no objective: --objective-param tau2_max=5 would not be used; drop it or pick a planner "
     "that scores"),
    (["run", "--objective", "coverage", "--objective-param", "tau2_max=5"],
     "coverage scores no objective: --objective-param tau2_max=5 would not be used; drop it or pick a planner "
     "that scores"),  # was: ignored, as no objective runs
    (["sweep", "--objectives", "aefe,efe", "--planners", "coverage"],
     "coverage scores no objective: --objectives aefe,efe would not be used; drop them or pick a planner that scores"),
    (["sweep", "--objectives", "aefe", "--planners", "de,coverage"],
     "coverage scores no objective: --objectives aefe would not be used with it; to run coverage beside the "
     "objectives, list it among the objectives, not the planners"),
])
def test_an_objective_given_to_a_planner_that_scores_none_is_refused(tmp_path, capsys, args, message):
    err = refused(capsys, [*args, "--budget", "3", *(["--seeds", "1"] if args[0] == "sweep" else [])],
                  tmp_path / "out")
    assert err == f"rover-ipp {args[0]}: error: {message}"


def test_the_default_objective_does_not_refuse_coverage(tmp_path):
    assert main(["run", "--planner", "coverage", "--budget", "3", "--no-progress", "--out", str(tmp_path / "r")]) == 0
    assert main(["sweep", "--planners", "coverage", "--seeds", "1", "--budget", "3", "--no-progress",
                 "--out", str(tmp_path / "s")]) == 0
    for folder in ("r", "s"):
        (result,) = results(tmp_path / folder).values()
        assert result["config"]["planner"] == "coverage" and result["config"]["objective"] is None


@pytest.mark.parametrize("toml, message", [
    ('objectives = ["aefe"]\n[objective_params.efe]\ntau2 = 1.0\n',
     "[objective_params.efe] would not be used: the objectives run are aefe"),
    ('planners = ["de"]\n[planner_params.casadi]\nstarts = 2\n',
     "[planner_params.casadi] would not be used: the planners run are de"),
    ('objectives = ["aefe"]\nplanners = ["coverage"]\n', "coverage scores no objective: objectives ['aefe'] in "),
    ('planners = ["coverage"]\n[objective_params.aefe]\ntau2_max = 5.0\n',
     "[objective_params.aefe] would not be used: no objective runs (coverage scores none)"),
])
def test_an_experiment_files_unused_parameter_table_is_refused(tmp_path, capsys, toml, message):
    config = tmp_path / "exp.toml"
    config.write_text(toml)
    err = refused(capsys, ["sweep", "--config", str(config), "--seeds", "1", "--budget", "3"], tmp_path / "out")
    assert err.startswith("rover-ipp sweep: error: ") and message in err


# ------------------------------------------------------------------------------------------
# item 8: rough edges
BROKEN_SOURCE = 'raise ImportError("no module named numpy_v9\\nsecond line")\n'


@pytest.fixture(scope="module")
def broken_site(tmp_path_factory):
    """A site folder with an installed distribution whose objective's import raises."""
    return installed_plugin(tmp_path_factory.mktemp("site"), "rover_ipp_shaky", BROKEN_SOURCE, "rover-ipp-shaky", "2.0",
                            "[rover_ipp.objectives]\nshaky = rover_ipp_shaky:Shaky\n")


def rover_ipp(site: Path, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    env.pop("ROVER_IPP_WARNED_PLUGINS", None)
    return subprocess.run([sys.executable, "-m", "evaluation.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


WARNING = ("rover-ipp: warning: plug-in objective 'shaky' of rover-ipp-shaky 2.0 (rover_ipp_shaky:Shaky) failed "
           "to load and is left out: ImportError: no module named numpy_v9\n")


def test_a_broken_plugin_disables_only_itself_with_one_warning(broken_site, tmp_path):
    done = rover_ipp(broken_site, "sweep", "--objectives", "aefe,mi", "--seeds", "1", "--budget", "3",
                     "--workers", "2", "--no-progress", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr  # was: exit 2 for every command
    assert done.stderr == WARNING  # once, though two worker processes read the registries too
    assert len(results(tmp_path / "out")) == 2
    listing = rover_ipp(broken_site, "components", "--kind", "objective")
    assert listing.returncode == 0 and "aefe (aEFE)" in listing.stdout and "shaky" not in listing.stdout
    assert listing.stderr == WARNING


def test_a_broken_plugin_asked_for_by_name_is_one_line_saying_it_failed_to_load(broken_site, tmp_path):
    for args in (["run", "--objective", "shaky"], ["sweep", "--objectives", "aefe,shaky", "--seeds", "1"]):
        done = rover_ipp(broken_site, *args, "--budget", "3", "--out", tmp_path / "out")
        assert done.returncode == 2
        assert done.stderr == (f"rover-ipp {args[0]}: error: plug-in objective 'shaky' (rover-ipp-shaky 2.0, "
                               "rover_ipp_shaky:Shaky) failed to load: ImportError: no module named numpy_v9\n")
        assert not (tmp_path / "out").exists()


def test_a_parameter_goes_to_one_component_of_a_sweep_as_name_dot_param(tmp_path):
    assert main(["sweep", "--objectives", "aefe,efe", "--objective-param", "aefe.tau2_max=10,efe.tau2=2",
                 "--seeds", "1", "--budget", "3", "--no-progress", "--out", str(tmp_path)]) == 0
    params = {r["config"]["objective"]: r["config"]["objective_params"] for r in results(tmp_path).values()}
    assert params["aefe"]["tau2_max"] == 10.0 and params["efe"]["tau2"] == 2.0
    assert params["aefe"]["tau2_min"] == EpisodeConfig(objective_params={}).resolved().objective_params["tau2_min"]


def test_name_dot_param_for_a_component_that_does_not_run_is_refused(tmp_path, capsys):
    err = refused(capsys, ["sweep", "--objectives", "aefe,efe", "--objective-param", "ei.tau2=1", "--seeds", "1"],
                  tmp_path / "out")
    assert err == ("rover-ipp sweep: error: --objective-param ei.tau2=1: objective ei is not among the objectives "
                   "run (aefe, efe)")
    err = refused(capsys, ["sweep", "--objectives", "aefe,ei", "--objective-param", "tau2_max=5", "--seeds", "1"],
                  tmp_path / "out")
    assert err.endswith("(give a parameter to one objective as NAME.PARAM=VALUE)")


def test_an_experiment_files_paths_are_from_its_folder(tmp_path, monkeypatch):
    folder = tmp_path / "study"
    folder.mkdir()
    bumps = {"domain": [[0, 12], [0, 12]], "bumps": [{"center": [4, 5], "sigma": 2, "height": 1}]}
    (folder / "bumps.json").write_text(json.dumps(bumps))
    (folder / "exp.toml").write_text('objectives = ["mi"]\nfield = "bumps.json"\nbudget = 3.0\nout = "results"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["run", "--config", str(folder / "exp.toml"), "--no-progress"]) == 0
    (result,) = results(folder / "results").values()  # was: ./results of the current directory
    assert Path(result["config"]["field"]) == folder / "bumps.json"
    assert result["final_gp"]["domain"] == [[0.0, 12.0], [0.0, 12.0]]
    assert not list(elsewhere.iterdir())
    assert main(["run", "--config", str(folder / "exp.toml"), "--out", "here", "--no-progress"]) == 0
    assert len(results(elsewhere / "here")) == 1  # a command-line --out is from the current directory


@pytest.mark.parametrize("args, line", [
    (["run", "--budget", "-5"], "rover-ipp run: error: --budget must be a finite number > 0, got -5.0"),
    (["run", "--budget", "lots"], "rover-ipp run: error: argument --budget: invalid float value: 'lots'"),
    (["sweep", "--workers", "0"], "rover-ipp sweep: error: --workers must be >= 1, got 0"),
    (["plot", "{out}/nowhere"], "rover-ipp plot: error: {out}/nowhere is not a directory of results"),
    (["walk"], "rover-ipp: error: argument command: invalid choice: 'walk'"),
])
def test_every_user_error_has_one_prefix(tmp_path, capsys, args, line):
    out = str(tmp_path / "o")
    assert main([a.format(out=out) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(line.format(out=out))


@pytest.mark.parametrize("args, message", [
    (["run", "--sensor-noise", "-1"], "rover-ipp run: error: --sensor-noise must be a finite number from 1e-12 to 3.16, got -1.0"),
    (["run", "--max-segment-length", "0"], "--max-segment-length must be a finite number > 0, got 0.0"),
    (["run", "--gp-mean", "linear"], "unknown --gp-mean 'linear'; allowed: constant, zero"),
    (["run", "--seed", "-1"], "--seed must be an integer >= 0, got -1"),
    (["horizons", "--budget", "-2", "--seeds", "1"], "rover-ipp horizons: error: --budget must be a finite number > 0"),
    (["sensitivity", "--budget", "-1", "--seeds", "1", "--out", "{out}"], "--budget must be a finite number > 0"),
    (["calibrate", "--horizons", "2,0"], "rover-ipp calibrate: error: --horizons must be an integer from 1 to 8, got 0"),
])
def test_messages_name_the_flag_the_user_typed(tmp_path, capsys, args, message):
    assert main([a.format(out=tmp_path / "o") for a in args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert "sensor_noise_std" not in err and "max_segment_length" not in err and "gp_mean" not in err


def test_an_experiment_files_messages_name_its_keys(tmp_path, capsys):
    config = tmp_path / "noisy.toml"
    config.write_text("sensor_noise_std = -1.0\n")
    err = refused(capsys, ["run", "--config", str(config)], tmp_path / "out")
    assert err == f"rover-ipp run: error: experiment {config}: sensor_noise_std must be a finite number from 1e-12 to 3.16, got -1.0"
