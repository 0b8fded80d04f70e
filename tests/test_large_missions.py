"""Missions of many readings: the geometric refit schedule, warm fits, the sparse belief in a
mission, what the results record of them, and their refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.components import build_field
from evaluation.core.config import ConfigError, EpisodeConfig
from evaluation.core.experiment import experiment_configs, read_experiment
from evaluation.core.metrics import MapMetrics
from evaluation.core.mission import run_episode
from evaluation.reports.plots import final_posterior
from planners.gp_fit import MIN_WARM_READINGS
from rover_env import default_field

SHORT = dict(budget=40.0, max_segment_length=1.0)


@pytest.fixture(scope="module")
def growth_run():
    return run_episode(EpisodeConfig(objective="mi", seed=3, refit_growth=0.3, gp_fit="warm", **SHORT))


@pytest.fixture(scope="module")
def sparse_run():
    return run_episode(EpisodeConfig(objective="aefe", seed=2, gp="sparse", inducing_points=144, **SHORT))


def refit_sizes(result) -> list[int]:
    return [plan["refit"]["num_observations"] for plan in result["plans"] if plan["refit"]]


def test_refits_come_when_the_readings_have_grown_by_the_fraction_and_refit_every(growth_run):
    """Replaying the readings one by one: a refit at the first N with N - N_last >= k and
    N >= (1 + g) N_last, and at no other."""
    config = growth_run["config"]
    sizes, last, expected = refit_sizes(growth_run), config["num_initial"], []
    for n in range(config["num_initial"] + 1, len(growth_run["samples"]) + 1):
        if n - last >= config["refit_every"] and n >= (1.0 + config["refit_growth"]) * last:
            expected.append(n)
            last = n
    assert sizes == expected and len(sizes) >= 4
    assert growth_run["final_gp"]["refits"] == len(sizes) + 1
    # a geometric schedule: far fewer refits than every refit_every readings
    assert len(sizes) < (len(growth_run["samples"]) - config["num_initial"]) // config["refit_every"]


def test_warm_fits_record_whether_they_screened_and_screen_below_100_readings(growth_run):
    refits = [plan["refit"] for plan in growth_run["plans"] if plan["refit"]]
    assert all(isinstance(r["screened"], bool) for r in refits)
    assert all(r["screened"] for r in refits if r["num_observations"] < MIN_WARM_READINGS)
    assert growth_run["final_gp"]["initial_fit"]["screened"] is True


def test_a_default_run_records_and_hashes_no_scaling_setting_and_a_sparse_run_its_inducing_points():
    plain = EpisodeConfig(objective="aefe").identity()["config"]
    assert not {"gp", "refit_growth", "inducing_points"} & plain.keys()
    exact_other_grid = EpisodeConfig(objective="aefe", inducing_points=900)
    assert exact_other_grid.run_hash() == EpisodeConfig(objective="aefe").run_hash()  # no grid without --gp sparse
    sparse = EpisodeConfig(objective="aefe", gp="sparse", inducing_points=900).identity()["config"]
    assert sparse["gp"] == "sparse" and sparse["inducing_points"] == 900
    grown = EpisodeConfig(objective="aefe", refit_growth=0.1).identity()["config"]
    assert grown["refit_growth"] == 0.1


def test_a_sparse_missions_metrics_are_its_final_belief_rebuilt_from_the_readings(sparse_run):
    gp = sparse_run["final_gp"]
    # under 500 readings the hyperparameters are fitted on all of them (test_the_sparse_hyperparameters_... below)
    assert gp["inducing_points"] == 144 and gp["fit_readings"] == gp["last_fit"]["fit_readings"]
    assert gp["last_fit"]["fit_readings"] == gp["last_fit"]["num_observations"]
    posterior = final_posterior(sparse_run)
    assert posterior.num_inducing == 144 and posterior.num_observations == len(sparse_run["samples"])
    rmse, regret = MapMetrics(default_field(), sparse_run["config"]["metric_resolution"]).evaluate(posterior)
    assert rmse == pytest.approx(sparse_run["metrics"]["rmse"][-1], abs=1e-9)
    assert regret == pytest.approx(sparse_run["metrics"]["simple_regret"][-1], abs=1e-9)


def test_a_sparse_mission_is_the_same_bit_for_bit_when_rerun(sparse_run):
    again = run_episode(EpisodeConfig(objective="aefe", seed=2, gp="sparse", inducing_points=144, **SHORT))
    assert again["samples"] == sparse_run["samples"] and again["metrics"] == sparse_run["metrics"]


@pytest.mark.parametrize("settings, words", [
    (dict(planner="casadi", gp="sparse"), "--gp sparse with planner casadi"),
    (dict(planner="de+casadi", gp="sparse"), "--gp sparse with planner de+casadi"),
    (dict(gp="sparse", inducing_points=50), "--inducing-points 50: the sparse belief's grid needs a square number"),
    (dict(refit_growth=-0.1), "refit_growth"),
    (dict(gp="dense"), "gp"),
])
def test_settings_a_large_mission_cannot_run_are_refused_in_one_line(settings, words):
    with pytest.raises(ConfigError, match=words.replace("+", r"\+")) as err:
        EpisodeConfig(objective="aefe", **settings).validate()
    assert "\n" not in str(err.value)


def test_the_cli_refuses_the_sparse_belief_with_the_casadi_planner_with_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--planner", "casadi", "--gp", "sparse", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "--gp sparse with planner casadi" in err
    assert not out.exists()


def test_the_large_mission_experiment_is_eight_rovers_on_the_60_m_site():
    configs = experiment_configs(read_experiment("large_mission"))
    assert sorted({c.objective for c in configs}) == ["aefe", "mi"]
    for config in configs:
        assert (config.rovers, config.budget, config.field, config.world) == (8, 1200.0, "large-bumps", "kinematic")
        domain = build_field(config.field).domain
        np.testing.assert_array_equal(domain, [[0.0, 60.0], [0.0, 60.0]])
        assert config.gp_fit == "warm" and math.isclose(config.refit_growth, 0.1)
    assert {(c.objective, c.gp, c.seed) for c in configs} == {(o, g, s) for o in ("aefe", "mi") for g in ("exact", "sparse")
                                                             for s in range(5)} and len(configs) == 20


def _result(objective, seed, gp, rmse, regret, wall=1.0, status="completed"):
    config = {"objective": objective, "planner": "de", "seed": seed, "budget": 200.0, "gp": gp}
    if gp == "sparse":
        config["inducing_points"] = 400
    return {"config": config, "status": status, "wall_time_s": wall,
            "metrics": {"rmse": [9.0, rmse], "simple_regret": [9.0, regret]}}


def test_the_belief_cost_pairs_runs_by_seed_and_is_the_mean_paired_difference():
    from evaluation.reports.beliefs import belief_pairs, belief_table, paired_cost

    rmse = {0: (0.30, 0.34), 1: (0.25, 0.24), 2: (0.40, 0.49)}
    results = [_result("aefe", seed, gp, rmse[seed][k], 0.1 * k, wall=10.0 - 8 * k)
               for seed in rmse for k, gp in enumerate(("exact", "sparse"))]
    results += [_result("aefe", 3, "exact", 0.1, 0.0), _result("aefe", 4, "sparse", 0.1, 0.0, status="failed"),
                _result("aefe", 4, "exact", 0.1, 0.0)]  # no partner: left out
    pairs = belief_pairs(results)
    assert list(pairs) == ["aefe"] and [e["config"]["seed"] for e, _ in pairs["aefe"]] == [0, 1, 2]
    cost = paired_cost(pairs["aefe"], "rmse")
    diffs = np.array([0.04, -0.01, 0.09])
    assert cost["difference"] == pytest.approx(diffs.mean(), abs=1e-12)
    assert cost["sem"] == pytest.approx(np.std(diffs, ddof=1) / math.sqrt(3), abs=1e-12)
    assert (cost["worse"], cost["pairs"]) == (2, 3)
    row = belief_table(results).splitlines()[2]
    assert row.startswith("| aefe | 3 | 0.317 | 0.357 | +0.040 (0.029) | 2/3 |") and row.endswith("| 10.0 | 2.0 |")
    with pytest.raises(ValueError, match="two exact runs"):
        belief_pairs(results + [_result("aefe", 0, "exact", 0.3, 0.0)])


def test_a_sparse_run_is_named_after_its_belief_and_grid():
    assert EpisodeConfig(objective="aefe", gp="sparse", inducing_points=144, rovers=8).run_name == \
        "aefe_de-sparse144_kinematic-8rovers_seed000"
    assert EpisodeConfig(objective="aefe", inducing_points=144).run_name == "aefe_de_kinematic_seed000"


def test_tables_never_pool_the_exact_and_the_sparse_belief(sparse_run):
    import copy

    from evaluation.reports.plots import group_runs

    exact = copy.deepcopy(sparse_run)
    for record in (exact["config"], exact["identity"]["config"]):
        del record["gp"], record["inducing_points"]  # as an exact run records itself
    groups = group_runs([sparse_run, exact])
    assert sorted(groups) == ["aEFE {gp=exact, inducing_points=None}", "aEFE {gp=sparse, inducing_points=144}"]


def test_the_belief_cost_keeps_grids_apart_and_refuses_to_pool_other_settings():
    from evaluation.reports.beliefs import belief_pairs

    results = [_result("mi", seed, "exact", 0.3, 0.0) for seed in (0, 1)]
    results += [_result("mi", seed, "sparse", 0.3, 0.0) for seed in (0, 1)]
    coarse = _result("mi", 0, "sparse", 0.5, 0.0)
    coarse["config"]["inducing_points"] = 100
    pairs = belief_pairs(results + [coarse])
    assert {row: len(p) for row, p in pairs.items()} == {"mi, M = 100": 1, "mi, M = 400": 2}
    other = [_result("mi", 2, gp, 0.3, 0.0) for gp in ("exact", "sparse")]
    for run in other:
        run["config"]["budget"] = 100.0
    with pytest.raises(ValueError, match="other settings than the seed"):
        belief_pairs(results + other)


@pytest.mark.parametrize("belief, readings", [("exact", 260), ("sparse", 1150)])
def test_a_belief_on_the_geometric_schedule_screens_where_stale_and_is_warm_between(belief, readings):
    """Readings fed one by one to the mission's Belief (refit-every 5, 10% growth, warm fits):
    every refit below 100 readings and every one at twice the last screened search's readings
    screens; between, warm fits run; the sparse belief counts all its readings, not the 500 its
    fit sees."""
    from evaluation.core.belief import Belief
    from rover_env.fields import large_site_field

    field, rng = large_site_field(), np.random.default_rng(11)
    points = rng.uniform(0.0, 60.0, (readings, 2))
    values = field(points) + 0.3 * rng.normal(size=readings)
    config = EpisodeConfig(objective="aefe", field="large-bumps", gp=belief, gp_fit="warm", refit_growth=0.1)
    state = Belief(config, np.asarray(field.domain), list(points[:3]), list(values[:3]))
    refits = [r for k in range(3, readings) if (r := state.add(points[k], float(values[k]), float(k))) is not None]
    last_screened = 3
    for record in refits:
        n = record["num_observations"]
        if n < MIN_WARM_READINGS or n >= 2 * last_screened:
            assert record["screened"], f"the refit at {n} readings should have screened"
        last_screened = n if record["screened"] else last_screened
        if belief == "sparse":
            assert record["fit_readings"] == min(n, 500)
    warm = [r["num_observations"] for r in refits if not r["screened"]]
    assert warm and min(warm) >= MIN_WARM_READINGS
    if belief == "sparse":  # past 500 readings the doubling still screens (the fit alone would never see it)
        assert any(r["screened"] for r in refits if r["num_observations"] > 500)


def test_the_sparse_hyperparameters_are_the_exact_fit_of_the_evenly_spaced_readings(monkeypatch):
    import planners.sparse_gp as sparse_gp
    from planners.gp_fit import fit_gp

    monkeypatch.setattr(sparse_gp, "FIT_READINGS", 25)
    rng = np.random.default_rng(12)
    x = rng.uniform(0.0, 20.0, size=(90, 2))
    y = np.sin(x[:, 0] / 3.0) + 0.1 * rng.normal(size=90)
    domain = np.array([[0.0, 20.0], [0.0, 20.0]])
    fit = sparse_gp.fit_sparse_gp(domain, x, y, inducing_points=49)
    chosen = sparse_gp.fit_readings(90)
    assert len(chosen) == 25 and fit.fit_readings == 25
    on_those = fit_gp(domain, x[chosen], y[chosen])
    assert fit.posterior.hyperparameters == on_those.posterior.hyperparameters and fit.loss == on_those.loss
    assert fit.posterior.num_observations == 90
    assert fit.posterior.standardisation == on_those.posterior.standardisation


def test_compare_planners_refuses_the_sparse_belief_in_one_line(tmp_path, capsys):
    out = tmp_path / "compare"
    assert main(["compare-planners", "--gp", "sparse", "--seeds", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "--gp sparse" in err and "exact belief only" in err
    assert not out.exists()
