"""Third-party components through entry points, as a user installs them: the package in
``tests/data/plugin`` (an objective, a planner, a world and a field, with ``entry_points.txt``
in its dist-info) is put on the path of a fresh ``rover-ipp`` process, and every command
accepts what it adds. Also: registries are read at use time, and contracts are checked with
one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from evaluation.core.components import method_names
from evaluation.core.config import ConfigError, EpisodeConfig
from evaluation.core.mission import run_episode
from planners import OBJECTIVES, PLANNERS

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).parent / "data" / "plugin"


def rover_ipp(*args, cwd=ROOT):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PLUGIN), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", "evaluation.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def the_result(directory: Path) -> dict:
    (path,) = [p for p in directory.glob("*.json") if p.name != "summary.json"]
    return json.loads(path.read_text())


def test_components_lists_the_plugins_parts_with_their_parameters():
    out = rover_ipp("components").stdout
    for line in ("greedy (Greedy): Greedy: the posterior mean", "weight = 0.5: weight of the posterior std; a finite number >= 0",
                 "straight (Straight)", "candidates = 16", "windy (windy)", "noise_scale = 2.0", "ridge (ridge)", "side = 20.0"):
        assert line in out


def test_run_takes_a_plugin_objective_planner_world_and_field_with_parameters(tmp_path):
    done = rover_ipp("run", "--objective", "greedy", "--objective-param", "weight=1.5", "--planner", "straight",
                     "--planner-param", "candidates=8", "--world", "windy", "--world-param", "noise_scale=3",
                     "--field", "ridge", "--field-param", "side=16", "--budget", "15", "--no-progress",
                     "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    result = the_result(tmp_path)
    config = result["config"]
    assert (config["objective"], config["planner"], config["world"], config["field"]) == ("greedy", "straight", "windy", "ridge")
    assert (config["objective_params"], config["planner_params"]) == ({"weight": 1.5}, {"candidates": 8})
    assert (config["world_params"], config["field_params"]) == ({"noise_scale": 3.0}, {"side": 16.0})
    assert result["final_gp"]["domain"] == [[0.0, 16.0], [0.0, 16.0]]  # the plug-in field's domain
    plans = result["plans"]
    assert plans and all(p["message"] == "straight" and p["nfev"] == 8 for p in plans)
    # the plug-in planner drives straight lines: each step's driven path is a chord
    for plan in plans:
        driven = np.array(plan["driven_path"])
        chord = np.linalg.norm(driven[-1] - driven[0])
        assert np.linalg.norm(np.diff(driven, axis=0), axis=1).sum() == pytest.approx(chord, rel=1e-9)
    assert result["path_length"] <= 15.0


def test_a_plugin_worlds_fleet_takes_a_team_and_the_worlds_parameters(tmp_path):
    """``--world windy --rovers 2`` runs the plug-in's fleet with its parameter: the same seed's
    seed readings stray from the field three times as far as the kinematic fleet's."""
    from rover_env.fields import default_field

    residuals = {}
    for world, params in (("windy", ["--world-param", "noise_scale=3"]), ("kinematic", [])):
        done = rover_ipp("run", "--objective", "mi", "--world", world, *params, "--rovers", "2", "--budget", "6",
                         "--no-progress", "--out", tmp_path / world)
        assert done.returncode == 0, done.stderr
        result = the_result(tmp_path / world)
        assert result["team"]["rovers"] == 2 and result["path_length"] <= 6.0
        seeds = [s for s in result["samples"] if s["initial"]]
        points = np.array([[s["x"], s["y"]] for s in seeds])
        residuals[world] = np.array([s["value"] for s in seeds]) - default_field()(points)
    np.testing.assert_allclose(residuals["windy"], 3.0 * residuals["kinematic"], rtol=1e-9, atol=1e-12)


def test_sweep_plot_and_compare_planners_take_a_plugin_method_and_plot_labels_it(tmp_path):
    sweep = rover_ipp("sweep", "--objectives", "greedy,mi", "--seeds", "2", "--budget", "8", "--workers", "2",
                      "--no-progress", "--out", tmp_path / "sweep")
    assert sweep.returncode == 0, sweep.stderr
    assert "4 ran" in sweep.stdout
    plot = rover_ipp("plot", tmp_path / "sweep")
    assert plot.returncode == 0, plot.stderr
    table = (tmp_path / "sweep" / "comparison.md").read_text()
    assert "| Greedy | 2 |" in table and "| MI | 2 |" in table
    compare = rover_ipp("compare-planners", "--objectives", "greedy", "--seeds", "1", "--budget", "6",
                        "--casadi-starts", "2", "--out", tmp_path / "compare")
    assert compare.returncode == 0, compare.stderr
    summary = json.loads((tmp_path / "compare" / "summary.json").read_text())
    assert summary and "replay_greedy_seed000" in compare.stdout


@pytest.mark.parametrize("args, message", [
    (["--objective", "greedy", "--objective-param", "wieght=1"],
     "--objective-param: objective greedy has no parameter 'wieght'; its parameters: weight"),
    (["--objective", "greedy", "--objective-param", "weight=-1"],
     "--objective-param: objective greedy: weight must be a finite number >= 0, got -1.0"),
    (["--objective", "greedy", "--objective-param", "weight"],
     "objective parameters must be NAME=VALUE pairs separated by commas, got 'weight'"),
    (["--planner", "straight", "--planner-param", "candidates=2.5"],
     "planner straight: candidates must be an integer >= 1, got '2.5'"),
    (["--field", "ridge", "--field-param", "side=0.5"], "field ridge: side must be a finite number > 1, got 0.5"),
])
def test_bad_plugin_parameters_are_one_line_and_exit_2(tmp_path, args, message):
    done = rover_ipp("run", *args, "--budget", "5", "--out", tmp_path / "out")
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and message in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


@dataclass(frozen=True)
class Lonely:
    """An objective without a CasADi form."""

    bias: float = 0.0

    def __call__(self, mean, variance, state):
        return mean + self.bias


@pytest.fixture
def lonely():
    OBJECTIVES.register("lonely", label="Lonely", factory=Lonely)
    try:
        yield
    finally:
        OBJECTIVES._components.pop("lonely")


def test_a_component_registered_after_import_is_found_at_use_time(lonely):
    assert "lonely" in method_names()
    assert EpisodeConfig(objective="lonely", objective_params={"bias": 2}).validate().objective_params == {"bias": 2.0}
    config = EpisodeConfig(objective="lonely", budget=6.0).validate()
    assert config.objective_params == {"bias": 0.0}
    result = run_episode(config)
    assert result["config"]["objective"] == "lonely" and result["plans"]
    # its plans are DE's under its score: the same as UCB with beta = 0 (mean only), bit for bit
    ucb = run_episode(EpisodeConfig(objective="ucb", objective_params={"beta": 0.0}, budget=6.0))
    assert [p["via_points"] for p in result["plans"]] == [p["via_points"] for p in ucb["plans"]]


def test_a_planner_that_needs_the_symbolic_form_says_so_before_the_run(lonely):
    with pytest.raises(ConfigError, match="planner casadi: the CasADi planners need the objective's symbolic "
                                          "form .* and Lonely has none; use the de planner"):
        EpisodeConfig(objective="lonely", planner="casadi").validate()


def test_parameters_are_declared_once_and_checked_from_that_declaration():
    de = PLANNERS.get("de")
    assert [(p.name, p.type, p.default) for p in de.parameters] == [("maxiter", int, 12), ("popsize", int, 5)]
    assert de.resolve({"maxiter": 3}) == {"maxiter": 3, "popsize": 5}
    assert OBJECTIVES.get("aefe").resolve({"p0": 1}) == {"tau2_max": 20.0, "tau2_min": 0.6, "p0": 1.0, "k": 10.0,
                                                         "kappa": 0.1}
    with pytest.raises(ValueError, match="objective aefe: p0 must be a finite number from 0 to 1, got 1.5"):
        OBJECTIVES.get("aefe").resolve({"p0": 1.5})
    with pytest.raises(ValueError, match="planner de: maxiter must be an integer >= 1, got True"):
        de.resolve({"maxiter": True})


def test_a_world_or_planner_that_breaks_its_contract_is_named_in_one_line():
    from evaluation.core.components import WORLDS
    from rover_env import KinematicExploreEnv

    def forgetful_world(field, seed, *, starts, budget, **settings):  # an explore dm_env world, not wrapped
        return KinematicExploreEnv(field, seed=seed, budget=budget.budget, start=starts[0])

    WORLDS.register("forgetful", factory=forgetful_world)
    PLANNERS.register("planless", factory=lambda: object())
    try:
        with pytest.raises(ConfigError, match=r"world forgetful: its factory returned a KinematicExploreEnv without "
                                              r"budget_left, committed, commit, advance \(see rover_env.MissionWorld;"):
            run_episode(EpisodeConfig(world="forgetful", budget=4.0))
        with pytest.raises(ConfigError, match=r"planner planless: its factory returned a object without plan"):
            run_episode(EpisodeConfig(planner="planless", budget=4.0))
        with pytest.raises(ConfigError, match=r"the forgetful world holds a lone rover only, not 2; use --world "
                                              r"kinematic or mujoco"):
            EpisodeConfig(world="forgetful", rovers=2).validate()  # a bare factory declares one rover
    finally:
        WORLDS._components.pop("forgetful")
        PLANNERS._components.pop("planless")
