"""Equal planning time (``--planning-time``): seconds become each planner's work by rates
measured once per machine, so runs are deterministic and the effective work is recorded."""

from __future__ import annotations

import dataclasses
import json

import pytest

from evaluation.cli import main
from evaluation.core.config import ConfigError, EpisodeConfig
from evaluation.core.mission import run_episode
from planners.calibration import CACHE_ENV, PlanningRates, measure_rates

from helpers import without_timings

RATES = {"plans_per_second": 40000.0, "plans_per_start": 200.0, "plans_per_ipopt_start": 400.0}


@pytest.fixture
def rates_file(tmp_path, monkeypatch):
    """A rates file of known rates at n = 2 and 3 (as ``rover-ipp calibrate`` writes one)."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "planning_rates.json").write_text(json.dumps({"2": RATES, "3": RATES}))
    return tmp_path / "cache" / "planning_rates.json"


@pytest.mark.parametrize("planner, horizon, expected", [
    ("de", 3, {"maxiter": 65, "popsize": 5}),             # 0.05 s x 40000 = 2000 plans, 30 a generation
    ("de", 2, {"maxiter": 99, "popsize": 5}),             # 20 a generation
    ("casadi", 3, {"starts": 10, "max_iter": 2, "solver": "newton"}),  # 2000 / 200
    ("de+casadi", 3, {"starts": 8, "max_iter": 2, "solver": "newton", "de_maxiter": 12, "de_popsize": 5}),  # (2000 - 13 x 30) / 200
    ("casadi", 3, {"starts": 5, "max_iter": 2, "solver": "ipopt"}),  # 2000 / 400: an IPOPT start at its own rate
])
def test_seconds_become_each_planners_work_by_the_recorded_rates(rates_file, planner, horizon, expected):
    given = {"solver": expected["solver"]} if "solver" in expected else {}
    config = EpisodeConfig(planner=planner, horizon=horizon, planning_time=0.05, planner_params=given).validate()
    assert config.planner_params == expected
    assert config.planning_rates == RATES


def test_too_little_time_for_de_and_a_start_halves_it_and_a_coverage_run_takes_none(rates_file):
    config = EpisodeConfig(planner="de+casadi", planning_time=0.01).validate()  # 400 plans: less than 390 + 200
    assert (config.planner_params["de_maxiter"], config.planner_params["starts"]) == (5, 1)  # 200 plans to DE
    assert config.resolved() == config and config.validate() == config  # a resolved config resolves to itself
    assert config.run_hash() == EpisodeConfig.from_dict(config.to_dict()).validate().run_hash()
    coverage = EpisodeConfig(objective="coverage", planning_time=0.01).validate()
    assert coverage.planner_params == {"margin": 2.0, "spacing": 1.5} and coverage.planning_rates == {}


def test_a_planning_time_run_is_deterministic_and_resolves_alike_from_its_record(rates_file, tmp_path):
    config = EpisodeConfig(objective="mi", planning_time=0.02, budget=8.0)
    first, second = run_episode(config), run_episode(config)
    assert json.dumps(without_timings(first)) == json.dumps(without_timings(second))
    assert first["config"]["planner_params"]["maxiter"] == 0.02 * 40000 // 30 - 1
    # a recorded config keeps its rates, even where the rates file says otherwise
    rates_file.write_text(json.dumps({"3": {"plans_per_second": 1.0, "plans_per_start": 1.0, "plans_per_ipopt_start": 1.0}}))
    again = EpisodeConfig.from_dict(first["config"]).validate()
    assert again.planner_params == EpisodeConfig.from_dict(first["config"]).planner_params
    assert again.run_hash() == first["run_hash"]


def test_a_de_casadi_planning_time_run_is_deterministic(rates_file):
    """The Newton refinement under --planning-time: the same starts from the same rates, the
    same plans bit for bit."""
    config = EpisodeConfig(objective="aefe", planner="de+casadi", planning_time=0.02, budget=6.0)
    first, second = run_episode(config), run_episode(config)
    assert first["config"]["planner_params"]["starts"] == (0.02 * 40000 - 13 * 30) // 200  # 2 starts
    assert json.dumps(without_timings(first)) == json.dumps(without_timings(second))
    assert all("starts improved" in p["message"] for p in first["plans"])


def test_the_planning_time_and_the_planners_own_setting_cannot_both_be_given(rates_file):
    with pytest.raises(ConfigError, match="--planning-time sets maxiter of planner de; give one or the other"):
        EpisodeConfig(planning_time=0.05, planner_params={"maxiter": 3}).validate()


@pytest.mark.parametrize("value, shown", [("0", "0.0"), ("-1", "-1.0"), ("inf", "inf"), ("nan", "nan")])
def test_a_planning_time_not_above_zero_or_not_finite_is_one_line_exit_2(tmp_path, capsys, value, shown):
    assert main(["run", "--planning-time", value, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--planning-time must be a finite number > 0 and <= 3600, got {shown}" in err
    assert not (tmp_path / "out").exists()


def test_measured_rates_are_what_the_planners_cost():
    """At n = 2: a DE cycle's plans a second, and a CasADi start's cost in them, both positive
    and a start costing more than the plans it scores (two, and its Newton trial points or
    none under IPOPT)."""
    rates = measure_rates(2, repeats=3)
    assert isinstance(rates, PlanningRates)
    assert 1e3 < rates.plans_per_second < 1e7
    assert rates.plans_per_start > 2.0 + 3 * 3 and rates.plans_per_ipopt_start > 2.0


def test_rates_measured_before_the_ipopt_figure_are_measured_anew(rates_file):
    """A cache entry without ``plans_per_ipopt_start`` (written before the Newton solver, its
    ``plans_per_start`` an IPOPT start's cost) is not trusted for either solver."""
    from planners.calibration import planning_rates

    rates_file.write_text(json.dumps({"2": {"plans_per_second": 1.0, "plans_per_start": 1.0}}))
    rates = planning_rates(2)
    assert rates.plans_per_second > 1e3 and rates.plans_per_ipopt_start is not None
    assert json.loads(rates_file.read_text())["2"] == dataclasses.asdict(rates)
    old = PlanningRates(40000.0, 200.0)  # as recorded in an older run's config
    with pytest.raises(ValueError, match="no IPOPT figure; run rover-ipp calibrate"):
        old.per_start("ipopt")


def test_a_resolved_fallback_resolves_to_itself(rates_file):
    """de+casadi's fallback (DE halved, one start) must not read its own halved DE when the
    config is resolved again (for its name, its hash, in a sweep worker)."""
    rates_file.write_text(json.dumps({"3": {"plans_per_second": 40000.0, "plans_per_start": 100.0, "plans_per_ipopt_start": 100.0}}))
    config = EpisodeConfig(planner="de+casadi", planning_time=0.012).validate()  # 480 plans: < 390 + 100
    assert (config.planner_params["de_maxiter"], config.planner_params["starts"]) == (7, 1)  # 240 plans to DE
    assert config.resolved() == config
    assert config.run_hash() == EpisodeConfig.from_dict(config.to_dict()).validate().run_hash()
