"""Energy budgets in evaluation: the settings (their effective defaults per budget kind, the
energy model recorded in ``config``, the one-line refusals), the mission's energy records,
the plots against energy, and ``calibrate-energy``'s fit (non-negative least squares checked
against closed forms) and cache file."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.config import ConfigError, EpisodeConfig
from evaluation.core.settings import ENERGY_DEFAULTS, MAX_ENERGY_BUDGET_WH, READING_DEFAULTS
from evaluation.core.energy import SHIPPED_FILE, calibrated_coefficients, read_coefficients

ROOT = Path(__file__).resolve().parents[1]
AVIONICS_W = 60.0  # rover_env.energy.HUSKY_DRIVETRAIN's, the Husky's 8 h standby on 480 Wh
CACHED = [0.003, 0.05, 0.006, 0.1, 0.02]  # Wh per segment, m, rad, m climbed, m descended


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache directory of this test's own (``ROVER_IPP_CACHE``): the shipped fit."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("ROVER_IPP_CACHE", str(folder))
    return folder


def write_cache(folder: Path, coefficients) -> Path:
    from evaluation.core.energy import model_file

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "energy_model.json"
    path.write_text(json.dumps(model_file(coefficients, None, "a test's")))
    return path


# --- settings -----------------------------------------------------------------------------------

def test_a_distance_run_records_no_energy_setting_and_reads_instantly(cache):
    config = EpisodeConfig().validate()
    assert (config.reading_time, config.reading_power, config.energy_model) == (0.0, 0.0, {})
    assert config.energy() is None
    assert not set(ENERGY_DEFAULTS) & set(config.to_dict())  # its record and hash are what they were
    assert config.run_hash() == EpisodeConfig(budget_kind="distance", reading_time=0.0).run_hash()


def test_an_energy_budget_reads_for_2_s_at_20_w_and_records_the_model_it_plans_with(cache):
    config = EpisodeConfig(budget_kind="energy", budget=20.0).validate()
    assert READING_DEFAULTS["energy"] == {"reading_time": 2.0, "reading_power": 20.0}
    assert (config.reading_time, config.reading_power) == (2.0, 20.0)
    shipped = json.loads(SHIPPED_FILE.read_text())["coefficients"]
    reading = 2.0 * (20.0 + AVIONICS_W) / 3600.0  # Wh: 2 s at the sensor's 20 W and the avionics' 60 W
    assert config.energy_model == {"features": ["segments", "length", "turning", "climb", "descent"],
                                   "coefficients": shipped, "reading_energy": pytest.approx(reading, rel=1e-12)}
    recorded = config.to_dict()
    assert (recorded["budget_kind"], recorded["reading_time"], recorded["reading_power"]) == ("energy", 2.0, 20.0)
    again = EpisodeConfig.from_dict(recorded).validate()
    assert again.run_hash() == config.run_hash() and again.to_dict() == recorded  # resolves to itself
    given = EpisodeConfig(budget_kind="energy", budget=20.0, reading_time=0.0, reading_power=5.0).validate()
    assert (given.reading_time, given.reading_power, given.energy_model["reading_energy"]) == (0.0, 5.0, 0.0)


def test_the_model_comes_from_the_cache_when_there_and_a_recorded_run_keeps_its_own(cache, capsys):
    assert calibrated_coefficients() == (tuple(json.loads(SHIPPED_FILE.read_text())["coefficients"]), SHIPPED_FILE)
    recorded = EpisodeConfig(budget_kind="energy", budget=20.0).validate().to_dict()
    path = write_cache(cache, CACHED)
    assert calibrated_coefficients() == (tuple(CACHED), path)
    fresh = EpisodeConfig(budget_kind="energy", budget=20.0).validate()
    assert fresh.energy_model["coefficients"] == CACHED
    assert EpisodeConfig.from_dict(recorded).validate().energy_model == recorded["energy_model"]
    assert fresh.run_hash() != EpisodeConfig.from_dict(recorded).validate().run_hash()
    path.write_text("{not json")  # a damaged cache: the shipped fit, said once
    assert EpisodeConfig(budget_kind="energy", budget=20.0).validate().energy_model["coefficients"] == \
        recorded["energy_model"]["coefficients"]
    EpisodeConfig(budget_kind="energy", budget=21.0).validate()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"energy-model cache {path}: not a readable JSON file" in err


@pytest.mark.parametrize("settings, message", [
    ({"budget_kind": "energy", "budget": 20.0, "rovers": 2}, "--budget-kind energy with --budget-sharing team: "
                                                             "batteries are not shared; use --budget-sharing per-rover"),
    ({"budget_kind": "energy", "budget": 500.0}, f"budget 500 Wh is more than the Husky's battery holds "
                                                 f"({MAX_ENERGY_BUDGET_WH:g} Wh"),
    ({"budget_kind": "energy", "budget": 1000.0, "rovers": 2, "budget_sharing": "per-rover"},
     "budget 1000 Wh (500 Wh a rover) is more than the Husky's battery holds (480 Wh: 24 V, 20 Ah); give at most "
     "960 Wh for 2 rovers"),
    ({"budget_kind": "energy", "budget": 0.01}, "budget 0.01 Wh is less than the least a rover can plan with"),
    ({"budget_kind": "power"}, "unknown budget_kind 'power'; allowed: distance, energy"),
    ({"reading_time": -1.0}, "reading_time must be a finite number from 0 to 300"),
    ({"reading_time": math.inf}, "reading_time must be a finite number from 0 to 300"),
    ({"reading_power": math.nan}, "reading_power must be a finite number from 0 to 1000"),
    ({"energy_model": {"coefficients": [1, 1, 1, 1, 1]}}, "energy_model is the model of an energy budget's planner"),
    ({"budget_kind": "energy", "energy_model": {"coefficients": [1, -1, 1, 1, 1]}},
     "energy_model (a recorded run's energy model): energy model: the length coefficient must be finite and >= 0"),
])
def test_bad_energy_settings_are_refused_in_one_line(cache, settings, message):
    with pytest.raises(ConfigError) as err:
        EpisodeConfig(**settings).validate()
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_energy_floor_is_the_cheapest_plan_of_three_segments_and_their_readings(cache):
    c = json.loads(SHIPPED_FILE.read_text())["coefficients"]
    reading = 2.0 * (20.0 + AVIONICS_W) / 3600.0  # Wh
    floor = ((c[0] + 0.3 * c[1] + reading) + 2 * (c[0] + reading)) * 1.1  # a delta step, two that go nowhere, 10%
    EpisodeConfig(budget_kind="energy", budget=floor * 1.0001).validate()
    with pytest.raises(ConfigError, match=rf"less than the least a rover can plan with, {floor:.3g} Wh: \(the "
                                          rf"kinematic world keeps no reserve\) the cheapest plan, {floor:.3g} Wh"):
        EpisodeConfig(budget_kind="energy", budget=floor * 0.9999).validate()


def test_a_world_that_declares_no_energy_budgets_runs_distance_budgets_only(cache):
    from evaluation.core.components import WORLDS
    from rover_env.fleet import KinematicFleet

    def old_world(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain):
        return KinematicFleet(field, starts, budget=budget, seed=seed)

    WORLDS.register("old", factory=old_world)
    try:
        EpisodeConfig(world="old").validate()
        for settings in ({"budget_kind": "energy", "budget": 5.0}, {"reading_time": 1.0}):
            with pytest.raises(ConfigError, match=r"^the old world measures no energy \(it declares no energy "
                                                  r"budgets\): an energy budget, --reading-time and --reading-power "
                                                  r"need the kinematic or mujoco world$"):
                EpisodeConfig(world="old", **settings).validate()
    finally:
        WORLDS._components.pop("old")


def test_bad_energy_flags_end_the_command_line_with_one_line_and_exit_2(tmp_path, capsys, cache):
    cases = [(["--budget-kind", "energy", "--rovers", "2"], "batteries are not shared"),
             (["--reading-time", "-2"], "--reading-time must be a finite number from 0 to 300"),
             (["--reading-power", "inf"], "--reading-power must be a finite number from 0 to 1000"),
             (["--budget-kind", "energy", "--budget", "481"], "more than the Husky's battery holds (480 Wh")]
    for args, message in cases:
        assert main(["run", "--out", str(tmp_path / "out"), *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("rover-ipp run: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
    done = subprocess.run([sys.executable, "-m", "evaluation.cli", "run", "--budget-kind", "energy", "--rovers", "3",
                           "--budget", "6", "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == ("rover-ipp run: error: --budget-kind energy with --budget-sharing team: batteries are not "
                           "shared; use --budget-sharing per-rover (each of the 3 rovers then has budget / 3 Wh)\n")


# --- missions -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def energy_run():
    """A kinematic aEFE mission on a 1.5 Wh battery (the shipped fit: about 15 steps)."""
    import os

    from evaluation.core.mission import run_episode

    old = os.environ.get("ROVER_IPP_CACHE")
    os.environ["ROVER_IPP_CACHE"] = str(ROOT / "tests" / "data" / "no-such-cache")  # the shipped fit
    try:
        config = EpisodeConfig(budget_kind="energy", budget=1.5, seed=2).validate()
        return config, run_episode(config)
    finally:
        os.environ.pop("ROVER_IPP_CACHE") if old is None else os.environ.__setitem__("ROVER_IPP_CACHE", old)


def test_a_kinematic_energy_mission_spends_at_most_its_battery_and_records_every_step(energy_run):
    config, result = energy_run
    model = config.energy()
    assert result["status"] == "completed" and result["config"]["budget_kind"] == "energy"
    steps = result["plans"]
    assert len(steps) >= 5
    assert result["energy"] <= config.budget + 1e-12
    assert config.budget - result["energy"] < model.floor(config.min_segment_length) * 1.1 + 0.1  # it spent it
    assert sum(p["step_energy"] for p in steps) == pytest.approx(result["energy"], rel=1e-12)
    assert all(p["reading_energy"] == pytest.approx(model.reading_energy, rel=1e-12) for p in steps)
    # The kinematic world's truth is the model on the walked polyline, the planner's prediction the
    # model on the spline: the same segment's energy, to the spline's sampling.
    predicted = np.array([p["predicted_energy"] for p in steps])
    measured = np.array([p["step_energy"] for p in steps])
    assert np.median(np.abs(predicted - measured) / measured) < 0.02
    assert all(p["step_energy"] >= model.reading_energy - 1e-12 for p in steps)  # each step pays its reading
    energy = result["metrics"]["energy"]
    assert len(energy) == len(result["metrics"]["rmse"]) and energy[0] == 0.0
    assert np.all(np.diff(energy) > 0) and energy[-1] == pytest.approx(result["energy"], rel=1e-12)
    assert result["path_length"] > 0 and result["metrics"]["mission_time"][-1] >= 2.0 * len(steps)  # 2 s a reading


def test_a_distance_mission_in_the_kinematic_world_records_what_it_did_before_energy_budgets(cache):
    from evaluation.core.mission import run_episode

    result = run_episode(EpisodeConfig(budget=4.0, seed=1))
    assert "energy" not in result and "energy" not in result["metrics"]
    assert not any(key in plan for plan in result["plans"] for key in ("step_energy", "reading_energy",
                                                                        "predicted_energy"))
    assert not set(ENERGY_DEFAULTS) & set(result["config"])


def test_a_team_of_per_rover_batteries_records_each_rovers_energy_within_its_share(cache):
    from evaluation.core.mission import run_episode

    config = EpisodeConfig(budget_kind="energy", budget=1.6, rovers=2, budget_sharing="per-rover", seed=3).validate()
    result = run_episode(config)
    per_rover = [r["energy"] for r in result["team"]["per_rover"]]
    assert all(0.0 < e <= 0.8 + 1e-12 for e in per_rover)
    assert sum(per_rover) == pytest.approx(result["energy"], rel=1e-12)
    for k in range(2):
        mine = [p["step_energy"] for p in result["plans"] if p["rover"] == k]
        assert sum(mine) == pytest.approx(per_rover[k], rel=1e-12)


def test_mujoco_missions_measure_their_energy_and_keep_within_each_rovers_battery(cache):
    from evaluation.core.mission import run_episode

    lone = run_episode(EpisodeConfig(world="mujoco", seed=1, budget_kind="energy", budget=1.5))
    team = run_episode(EpisodeConfig(world="mujoco", seed=1, budget_kind="energy", budget=2.4, rovers=2,
                                     budget_sharing="per-rover"))
    assert lone["status"] == team["status"] == "completed"
    assert 0.0 < lone["energy"] <= 1.5 and lone["physics"]["energy"] == [lone["energy"]]
    assert sum(p["step_energy"] for p in lone["plans"]) == pytest.approx(lone["energy"], rel=1e-9)
    assert lone["metrics"]["energy"][-1] == pytest.approx(lone["energy"], rel=1e-12)
    per_rover = [r["energy"] for r in team["team"]["per_rover"]]
    assert all(0.0 < e <= 1.2 for e in per_rover) and team["physics"]["energy"] == per_rover
    for result in (lone, team):  # the reading: 2 s still at 20 W and the avionics, and what the servos hold
        assert all(p["reading_energy"] >= 2.0 * (20.0 + AVIONICS_W) / 3600.0 * 0.999 for p in result["plans"])
        assert all(p["step_energy"] > p["reading_energy"] and p["predicted_energy"] > 0 for p in result["plans"])
    distance = run_episode(EpisodeConfig(world="mujoco", seed=1, budget=2.0))  # measured, not predicted
    assert distance["energy"] == pytest.approx(sum(p["step_energy"] for p in distance["plans"]), rel=1e-9)
    assert all(p["predicted_energy"] is None and p["reading_energy"] == 0.0 for p in distance["plans"])
    assert "energy" in distance["metrics"] and not set(ENERGY_DEFAULTS) & set(distance["config"])


# --- plots --------------------------------------------------------------------------------------

def test_the_metrics_are_drawn_against_the_energy_drawn(energy_run, tmp_path, capsys):
    from evaluation.reports.plots import axis_problem, comparison_plot, curves_on_grid, reach, run_plot

    config, result = energy_run
    assert reach(result, "energy") == config.budget  # it completed: its last value holds up to the battery
    assert reach(result, "distance") == result["metrics"]["path_length"][-1]  # no further along the path
    energy = np.array(result["metrics"]["energy"])
    grid = np.array([0.0, energy[3], 0.5 * (energy[3] + energy[4]), config.budget, config.budget + 0.1])
    curve = curves_on_grid([result], "rmse", grid, x="energy")[0]
    rmse = result["metrics"]["rmse"]
    assert curve[:4].tolist() == [rmse[0], rmse[3], rmse[3], rmse[-1]] and np.isnan(curve[4])
    figure = comparison_plot([result], x="energy")
    assert figure.axes[0].get_xlabel() == "energy drawn [Wh]"
    assert run_plot(result, resolution=20, x="energy").axes[5].get_title() == "Errors against the energy drawn"
    distance_run = {**result, "metrics": {k: v for k, v in result["metrics"].items() if k != "energy"}}
    assert "recorded no energy" in axis_problem([result, distance_run], "energy", ["a", "b"])
    assert axis_problem([result], "energy") is None and axis_problem([result], "time").startswith("unknown axis")

    folder = tmp_path / "runs"
    folder.mkdir()
    (folder / "energy.json").write_text(json.dumps(result))
    assert main(["plot", str(folder), "--x", "energy", "--no-run-figure"]) == 0
    assert (folder / "comparison.png").stat().st_size > 0
    capsys.readouterr()
    (folder / "distance.json").write_text(json.dumps(distance_run))
    assert main(["plot", str(folder), "--x", "energy", "--no-run-figure"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rover-ipp plot: error: --x energy: distance recorded no energy") and err.count("\n") == 1
    assert main(["plot", str(folder), "--x", "joules"]) == 2
    assert "unknown --x 'joules'; allowed: distance, energy" in capsys.readouterr().err


# --- calibrate-energy ---------------------------------------------------------------------------

def test_the_fit_recovers_known_coefficients_from_noiseless_segments():
    from evaluation.studies.energy import fit_coefficients, relative_errors

    rng = np.random.default_rng(0)
    features = np.column_stack([np.ones(60), rng.uniform(0.3, 5, 60), rng.uniform(0, 4, 60),
                                rng.uniform(0, 0.4, 60), rng.uniform(0, 0.4, 60)])
    truth = np.array(CACHED)
    fitted = fit_coefficients(features, features @ truth)
    np.testing.assert_allclose(fitted, truth, rtol=1e-10, atol=1e-13)
    assert relative_errors(fitted, features, features @ truth).max() < 1e-10


def test_the_fit_is_the_weighted_least_squares_solution_where_that_is_non_negative_else_meets_kkt():
    """Its first step (no reweighting, ``iterations=0``): NNLS on the relative errors."""
    from functools import partial

    from evaluation.studies.energy import fit_coefficients

    fit_coefficients = partial(fit_coefficients, iterations=0)
    rng = np.random.default_rng(1)
    features = np.column_stack([np.ones(80), rng.uniform(0.3, 5, 80), rng.uniform(0, 4, 80),
                                rng.uniform(0, 0.4, 80), rng.uniform(0, 0.4, 80)])
    energies = (features @ np.array(CACHED)) * rng.uniform(0.9, 1.1, 80)
    weighted = features / energies[:, None]  # relative errors: each row over its energy
    closed, *_ = np.linalg.lstsq(weighted, np.ones(80), rcond=None)
    assert np.all(closed > 0)
    np.testing.assert_allclose(fit_coefficients(features, energies), closed, rtol=1e-9)
    # A descent that pays energy back: the unconstrained fit is negative there; NNLS holds it at 0,
    # keeps the KKT conditions (zero gradient on the free coefficients, >= 0 on the held ones) and
    # is the best of the least-squares fits on every subset of the features that is >= 0.
    energies = features @ np.array([0.003, 0.05, 0.006, 0.1, -0.05])
    assert np.all(energies > 0)
    fitted = fit_coefficients(features, energies)
    weighted = features / energies[:, None]
    gradient = weighted.T @ (weighted @ fitted - 1.0)
    free = fitted > 0
    assert fitted[4] == 0.0 and np.all(fitted >= 0)
    np.testing.assert_allclose(gradient[free], 0.0, atol=1e-9)
    assert np.all(gradient[~free] >= -1e-12)
    best = np.inf
    for subset in range(1, 32):
        columns = [j for j in range(5) if subset >> j & 1]
        solution, *_ = np.linalg.lstsq(weighted[:, columns], np.ones(80), rcond=None)
        if np.all(solution >= 0):
            best = min(best, float(np.sum((weighted[:, columns] @ solution - 1.0) ** 2)))
    assert np.sum((weighted @ fitted - 1.0) ** 2) == pytest.approx(best, rel=1e-9)


def test_the_reweighted_fit_is_not_pulled_by_a_few_segments_the_features_cannot_explain():
    from evaluation.studies.energy import fit_coefficients, relative_errors

    rng = np.random.default_rng(2)
    features = np.column_stack([np.ones(200), rng.uniform(0.3, 5, 200), rng.uniform(0, 4, 200),
                                rng.uniform(0, 0.4, 200), rng.uniform(0, 0.4, 200)])
    truth = np.array(CACHED)
    energies = (features @ truth) * rng.uniform(0.97, 1.03, 200)
    energies[:10] /= 4.0  # 5% of the segments cost a quarter of what their features say: in relative
    # error each is off by +300%, where one four times as costly is off by -75% only
    plain, robust = fit_coefficients(features, energies, iterations=0), fit_coefficients(features, energies)
    clean = np.arange(200) >= 10
    assert np.median(relative_errors(robust, features[clean], energies[clean])) < 0.02
    assert np.median(relative_errors(plain, features[clean], energies[clean])) > 0.05
    np.testing.assert_allclose(features @ robust, features @ truth, rtol=0.05)  # every segment's truth, to 5%


def test_a_random_plan_is_a_spline_first_segment_of_the_allowed_length_inside_the_domain():
    from planners.paths import SplineBasis, polyline_length

    from evaluation.studies.energy import HORIZON, SEGMENT_LENGTHS, VIA_MARGIN, random_plan

    basis, rng, domain = SplineBasis(HORIZON), np.random.default_rng(4), np.array([[0.0, 20.0], [0.0, 20.0]])
    starts = rng.uniform(2.0, 18.0, (100, 2))
    for start in starts:
        control, segment = random_plan(rng, start, basis, domain, 32)
        assert np.array_equal(control[0], start) and control.shape == (HORIZON + 1, 2)
        assert np.all(control[1:] >= VIA_MARGIN) and np.all(control[1:] <= 20.0 - VIA_MARGIN)
        np.testing.assert_allclose(segment, basis.sample_segment(control, 0, 32), atol=1e-12)
        assert SEGMENT_LENGTHS[0] <= polyline_length(segment) <= SEGMENT_LENGTHS[1]
    directions = [np.arctan2(*(random_plan(rng, np.array([10.0, 10.0]), basis, domain, 32)[0][1] - 10.0)[::-1])
                  for _ in range(400)]
    assert np.histogram(directions, bins=4, range=(-np.pi, np.pi))[0].min() > 60  # every way round


def test_the_cache_file_round_trips_and_energy_budgets_then_plan_with_it(cache):
    from planners.energy import ENERGY_FEATURES

    from evaluation.studies.energy import keep

    summary = {"coefficients": dict(zip(ENERGY_FEATURES, CACHED)), "median_relative_error": 0.05}
    path = keep(summary, cache / "energy_model.json", "a test's")
    assert read_coefficients(path) == (tuple(CACHED), None)
    assert json.loads(path.read_text())["fit"] == summary
    assert EpisodeConfig(budget_kind="energy", budget=20.0).validate().energy_model["coefficients"] == CACHED


def test_calibrate_energy_refuses_bad_counts_in_one_line(capsys):
    for args, message in ((["--segments", "1"], "--segments must be from 35"),
                          (["--segments", "20001"], "to 20000 (each a few seconds of physics), got 20001"),
                          (["--seed", "-1"], "--seed must be an integer >= 0")):
        assert main(["calibrate-energy", *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("rover-ipp calibrate-energy: error: ") and message in err and err.count("\n") == 1


@pytest.mark.slow
def test_calibrate_energy_drives_mujoco_segments_fits_them_and_keeps_the_fit(cache, tmp_path, capsys):
    from planners.energy import ENERGY_FEATURES

    out = tmp_path / "calibration"
    assert main(["calibrate-energy", "--segments", "35", "--seed", "3", "--out", str(out), "--missions", "0",
                 "--no-progress", "--force"]) == 0  # the fewest allowed; installed whatever its error
    summary = json.loads(capsys.readouterr().out)
    assert summary["segments"] == 35 and summary["reached"] + sum(summary["left_out"].values()) == 35
    assert summary["installation"]["installed"]
    assert summary["train"] + summary["held_out"] == summary["reached"] and summary["held_out"] >= 1
    assert 0 <= summary["median_relative_error"] <= summary["p90_relative_error"]
    coefficients = tuple(summary["coefficients"][name] for name in ENERGY_FEATURES)
    assert read_coefficients(cache / "energy_model.json") == (coefficients, None)
    assert summary["cache"] == str(cache / "energy_model.json")
    written = json.loads((out / "energy_calibration.json").read_text())
    segments = written["segments"]
    assert len(segments["measured"]) == summary["reached"] and all(e > 0 for e in segments["measured"])
    rows = np.array(segments["rows"])
    assert np.all(rows[:, 0] == 1.0) and np.all((rows[:, 1] >= 0.3) & (rows[:, 1] <= 5.0))
    np.testing.assert_allclose(segments["predicted"], rows @ np.array(coefficients), rtol=1e-12)
    # 160 W is the Husky's typical draw and 60 W its avionics alone: a segment of L m at up to 1 m/s
    # takes at least L s, so it draws at least 60 L J.
    assert np.all(np.array(segments["measured"]) * 3600 >= AVIONICS_W * rows[:, 1])
    assert (out / "energy_calibration.png").stat().st_size > 0


def test_the_fit_is_checked_on_the_steps_a_planner_drives(cache):
    """calibrate-energy's check: an aEFE mission in MuJoCo planning with the fit; each step that
    reached its goal, the planner's prediction against the physics' measurement."""
    from evaluation.studies.energy import planner_segments

    coefficients = json.loads(SHIPPED_FILE.read_text())["coefficients"]
    check = planner_segments(coefficients, 1, budget=1.0)
    measured, predicted = np.array(check["measured"]), np.array(check["predicted"])
    assert check["steps"] == len(measured) == len(predicted) >= 2 and np.all(measured > 0)
    errors = np.abs(predicted - measured) / measured
    assert check["median_relative_error"] == pytest.approx(np.median(errors), rel=1e-12)
    assert check["p90_relative_error"] == pytest.approx(np.percentile(errors, 90), rel=1e-12)
    assert sum(measured) <= 1.0  # the budget held


def test_a_share_the_worlds_reserve_eats_is_refused_naming_the_reserve_and_the_cheapest_plan(cache):
    """Two Huskies with 0.4 Wh each: less than the 0.35 Wh the MuJoCo world keeps back for a brake
    from top speed and a 2 s reading and the 0.18 Wh of the cheapest plan, so it is refused
    before any world is built; with 0.55 Wh each, both plan."""
    from evaluation.core.components import mujoco_energy_reserve

    reserve = mujoco_energy_reserve(2.0, 20.0)
    least, kept, plan = EpisodeConfig(world="mujoco", budget_kind="energy").validate().least_energy_share()
    assert kept == reserve and least == pytest.approx(reserve + plan, rel=1e-15) and 0.3 < reserve < 0.4
    config = EpisodeConfig(world="mujoco", rovers=2, budget_sharing="per-rover", budget_kind="energy", budget=0.8)
    with pytest.raises(ConfigError, match=rf"^budget 0.8 Wh \(0.4 Wh a rover\) is less than the least a rover can "
                                          rf"plan with, {least:.3g} Wh: the mujoco world's reserve, {reserve:.3g} Wh "
                                          rf"\(a brake from its top speed and a 2 s reading\), and the cheapest plan, "
                                          rf"{plan:.3g} Wh \(.*\): no plan fits in it$"):
        config.validate()


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_random_mujoco_energy_missions_never_draw_more_than_any_battery(cache, seed):
    """Missions of random shares, teams and readings through the whole loop: no rover's measured
    energy exceeds its share, and each rover's steps add up to what its battery paid."""
    from evaluation.core.mission import run_episode

    rng = np.random.default_rng(seed)
    rovers = int(rng.integers(1, 4))
    share = float(rng.uniform(0.8, 2.0))
    config = EpisodeConfig(world="mujoco", seed=seed, budget_kind="energy", budget=share * rovers, rovers=rovers,
                           budget_sharing="per-rover" if rovers > 1 else "team",
                           reading_time=float(rng.uniform(0.5, 3.0)), reading_power=float(rng.uniform(0.0, 40.0)))
    result = run_episode(config)
    assert result["status"] == "completed"
    if rovers == 1:
        drawn, steps = [result["energy"]], [[p["step_energy"] for p in result["plans"]]]
    else:
        drawn = [r["energy"] for r in result["team"]["per_rover"]]
        steps = [[p["step_energy"] for p in result["plans"] if p["rover"] == k] for k in range(rovers)]
    assert max(drawn) <= share
    for battery, paid in zip(drawn, steps):
        assert sum(paid) == pytest.approx(battery, rel=1e-9)
