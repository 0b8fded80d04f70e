"""Experiments as TOML files: grids expand to every combination, the shipped files are the
Makefile's experiments, flags beside a file override it, and bad files fail in one line."""

from __future__ import annotations

import json

import pytest

from evaluation.cli import build_parser, main
from evaluation.core.experiment import command_line_configs
from evaluation.core.experiment import SHIPPED, experiment_configs, read_experiment


def configs_of(*argv):
    args = build_parser().parse_args(list(argv))
    return command_line_configs(args)[0]


def hashes(configs) -> set[str]:
    return {c.run_hash() for c in configs}


def write(tmp_path, text: str, name="exp.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_grid_expands_to_every_combination_once(tmp_path):
    path = write(tmp_path, """
objectives = ["aefe", "coverage"]
planners = ["de", "casadi"]
seeds = [0, 2]
budget = [6.0, 8.0]
start = [[4.0, 4.0], [10.0, 12.0]]
[objective_params.aefe]
kappa = [0.1, 0.3]
""")
    configs = experiment_configs(read_experiment(path))
    # aEFE: 2 planners x 2 budgets x 2 starts x 2 kappas x 2 seeds; Coverage scores nothing, so
    # it runs once per budget, start and seed whatever the planner
    assert len(configs) == 32 + 8 == len(hashes(configs))
    aefe = [c for c in configs if c.objective == "aefe"]
    assert {(c.planner, c.budget, c.start, c.objective_params["kappa"], c.seed) for c in aefe} == {
        (p, b, s, k, seed) for p in ("de", "casadi") for b in (6.0, 8.0) for s in ((4.0, 4.0), (10.0, 12.0))
        for k in (0.1, 0.3) for seed in (0, 2)}
    coverage = [c for c in configs if c.objective is None]
    assert {c.planner for c in coverage} == {"coverage"} and len(coverage) == 8


@pytest.mark.parametrize("name, argv", [
    ("comparison", ["--objectives", "all", "--seeds", "20"]),
    ("worlds", ["--objectives", "aefe", "--world", "kinematic,mujoco", "--seeds", "20"]),
    ("planners", ["--objectives", "aefe,efe", "--planners", "de,casadi,de+casadi", "--seeds", "20"]),
])
def test_the_shipped_experiments_are_the_flags_they_replace(name, argv):
    assert name in SHIPPED
    assert hashes(configs_of("sweep", "--config", name)) == hashes(configs_of("sweep", *argv))
    assert read_experiment(name)["out"] == f"results/{'sweep' if name == 'comparison' else name}"


def test_flags_beside_a_file_override_it_and_run_takes_a_one_run_file(tmp_path):
    path = write(tmp_path, 'objectives = ["efe"]\nseeds = [4]\nbudget = 30.0\n[objective_params.efe]\ntau2 = 3.0\n')
    (config,) = configs_of("run", "--config", str(path), "--budget", "12")
    assert (config.objective, config.seed, config.budget, config.objective_params["tau2"]) == ("efe", 4, 12.0, 3.0)
    (flags,) = configs_of("run", "--objective", "efe", "--seed", "4", "--budget", "12", "--objective-param", "tau2=3")
    assert config.run_hash() == flags.run_hash()


def test_run_refuses_a_file_of_many_runs(tmp_path, capsys):
    path = write(tmp_path, 'objectives = ["efe", "mi"]\n')
    assert main(["run", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "describes 2 runs; run takes one" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, message", [
    ("budgit = 3", "unknown key 'budgit'; allowed: objectives, planners, worlds, seeds, terrain, budget"),
    ("budget = -5", "budget must be a finite number > 0, got -5"),
    ("budget = 'far'", "budget must be a finite number > 0, got 'far'"),
    ("horizon = [2, 9]", "horizon must be an integer from 1 to 8, got 9"),
    ("gp_mean = 'linear'", "unknown gp_mean 'linear'; allowed: constant, zero"),
    ("objectives = ['aefe', 'nope']", "unknown objective 'nope'; allowed: a comma list of aefe"),
    ("seeds = 0", "seeds must be a count >= 1 or a list of seeds >= 0, got 0"),
    ("start = 3", "start must be [X, Y] in metres"),
    ("[objective_params.efe]\ntau3 = 1", "objective efe has no parameter 'tau3'; its parameters: tau2, kappa"),
    ("[planner_params.cmaes]\nsigma = 1", "planner_params: unknown planner 'cmaes'"),
    ("objectives = [", "not valid TOML"),
    ("out = ''", "out must be a directory path"),
])
def test_a_bad_experiment_file_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys, text, message):
    path = write(tmp_path, text)
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and str(path) in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_experiment_names_the_shipped_ones(tmp_path, capsys):
    assert main(["sweep", "--config", str(tmp_path / "none.toml")]) == 2
    assert ("no such file; shipped experiments: comparison, fleet, fleet_no_fantasies, horizons, horizons_equal_time, "
            "large_mission, planners, sparse_cost, worlds") in capsys.readouterr().err


def test_a_sweep_from_a_file_writes_where_the_file_says_unless_out_is_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, 'objectives = ["mi"]\nseeds = 1\nbudget = 4.0\nout = "from_file"\n')
    assert main(["sweep", "--config", "exp.toml", "--workers", "1", "--no-progress"]) == 0
    (path,) = (tmp_path / "from_file").glob("mi_de_kinematic_seed000_*.json")
    assert json.loads(path.read_text())["config"]["budget"] == 4.0


def test_demo_and_compare_planners_take_the_same_settings_as_run_and_sweep():
    (demo,) = configs_of("demo", "--budget", "30", "--horizon", "4", "--objective-param", "kappa=0.2")
    assert (demo.objective, demo.world, demo.seed, demo.budget, demo.horizon) == ("aefe", "mujoco", 0, 30.0, 4)
    assert demo.objective_params["kappa"] == 0.2
    compare = configs_of("compare-planners", "--budget", "40", "--gp-mean", "zero")
    assert {(c.objective, c.planner, c.seed) for c in compare} == {(o, "de", s) for o in ("aefe", "efe") for s in range(5)}
    assert {(c.budget, c.gp_mean) for c in compare} == {(40.0, "zero")}


def test_every_declared_setting_reaches_the_config_from_the_flag_and_from_a_file(tmp_path, monkeypatch):
    """One declaration (EpisodeConfig's settings) makes the flag, the file key and the config."""
    from evaluation.core.config import EpisodeConfig
    from planners.calibration import CACHE_ENV

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))  # known rates for --planning-time, none measured
    rates = {"plans_per_second": 40000.0, "plans_per_start": 200.0, "plans_per_ipopt_start": 400.0}
    (tmp_path / "planning_rates.json").write_text(json.dumps({"4": rates}))

    changed = {}
    for parameter, flag in EpisodeConfig.settings():
        if flag is None or parameter.type is str and not parameter.spec.choices:
            continue  # the seed has --seed/--seeds; terrain and field are files or names
        if parameter.spec.choices:
            value = next(c for c in parameter.spec.choices if c != parameter.default)
        elif parameter.type is bool:
            value = not parameter.default
        elif parameter.default is None:  # an optional setting, off by default
            value = 0.05
        elif parameter.name == "rovers":  # a team, so the team settings mean something
            value = 2
        elif parameter.name == "inducing_points":  # a square grid, for the sparse belief
            value = 900
        elif parameter.name == "refit_growth":  # off by default (0)
            value = 0.2
        else:
            value = parameter.type(parameter.default * 3 // 2 if parameter.type is int else parameter.default * 1.5)
        changed[parameter.name] = (flag, value)
    assert len(changed) == 24
    argv = [a for flag, value in changed.values()
            for a in ([flag] if isinstance(value, bool) else [flag, str(value)])]
    (from_flags,) = configs_of("run", *argv)
    toml = "\n".join(f"{name} = {json.dumps(value)}" for name, (_, value) in changed.items())
    (from_file,) = configs_of("run", "--config", str(write(tmp_path, toml)))
    for name, (_, value) in changed.items():
        assert getattr(from_flags, name) == value == getattr(from_file, name), name
    assert from_flags.run_hash() == from_file.run_hash()
