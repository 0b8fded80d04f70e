"""The field-suite benchmark: its statistics against closed forms and brute force, its runs'
scores against their files, its configurations, and a small benchmark end to end on local
processes and on a Dask LocalCluster."""

import json

import numpy as np
import pytest

from evaluation.reports import scores as bs  # the benchmark's statistics
from evaluation.studies import benchmark as bm
from evaluation.core.inputs import file_sha256
from evaluation.suite import load_suite


def test_wilson_interval_closed_form():
    assert bs.wilson_interval(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert bs.wilson_interval(0, 20) == pytest.approx((0.0, 3.841459 / 23.841459), abs=1e-6)  # z^2 / (n + z^2)
    assert bs.wilson_interval(20, 20) == pytest.approx((20 / 23.841459, 1.0), abs=1e-6)
    low, high = bs.wilson_interval(3, 20)
    p, z, n = 0.15, 1.959963984540054, 20
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    assert (low + high) / 2 == pytest.approx(centre)


def test_bootstrap_interval_is_the_percentiles_of_resampled_field_means():
    values = np.random.default_rng(3).normal(size=(15, 2))
    low, high = bs.bootstrap_interval(values, replicates=500, seed=7)
    random = np.random.default_rng(7)
    picks = random.integers(0, 15, size=(500, 15))
    means = np.array([values[row].mean(axis=0) for row in picks])  # one replicate at a time
    np.testing.assert_allclose(low, np.percentile(means, 2.5, axis=0))
    np.testing.assert_allclose(high, np.percentile(means, 97.5, axis=0))
    assert np.all(low < values.mean(axis=0)) and np.all(values.mean(axis=0) < high)


def test_pareto_front_against_brute_force():
    random = np.random.default_rng(0)
    for _ in range(200):
        points = random.integers(0, 4, size=(6, 2)).astype(float)  # many ties and duplicates
        brute = [not any(np.all(q <= p) and np.any(q < p) for q in points) for p in points]
        assert bs.pareto_front(points).tolist() == brute


def _scores(table):
    """arm -> field -> seed -> scores from ``{(arm, field, seed): (rmse, regret)}`` (one checkpoint repeated)."""
    out = {}
    for (arm, field, seed), (rmse, regret) in table.items():
        r = np.full(len(bs.CHECKPOINT_FRACTIONS), rmse)
        g = np.full(len(bs.CHECKPOINT_FRACTIONS), regret)
        out.setdefault(arm, {}).setdefault(field, {})[seed] = {"rmse": r, "regret": g, "score": 0.5 * (r + g)}
    return out


def test_field_ranks_average_ties_and_seeds():
    scores = _scores({("a", "f1", 0): (1.0, 0), ("b", "f1", 0): (2.0, 0), ("c", "f1", 0): (2.0, 0),
                      ("a", "f1", 1): (3.0, 0), ("b", "f1", 1): (1.0, 0), ("c", "f1", 1): (2.0, 0),
                      ("a", "f2", 0): (0.5, 0), ("b", "f2", 0): (0.4, 0), ("c", "f2", 0): (0.3, 0),
                      ("a", "f2", 1): (9.0, 0)})  # f2 seed 1 ran for one arm only: left out
    cells = bs.complete_cells(scores, ["a", "b", "c"])
    assert cells == [("f1", 0), ("f1", 1), ("f2", 0)]
    ranks = bs.field_ranks(scores, ["a", "b", "c"], "rmse", 0, cells)
    np.testing.assert_allclose(ranks, [[(1 + 3) / 2, (2.5 + 1) / 2, (2.5 + 2) / 2], [3, 2, 1]])
    fields, table = bs.per_field(scores, ["a", "b", "c"], "rmse", 0, cells)
    assert fields == ["f1", "f2"]
    np.testing.assert_allclose(table, [[2.0, 1.5, 2.0], [0.5, 0.4, 0.3]])


def test_run_scores_read_each_checkpoint_and_keep_an_early_stops_last_map():
    from types import SimpleNamespace

    field = SimpleNamespace(std=2.0, range=4.0)
    result = {"status": "completed", "config": {"budget": 200.0}, "metrics": {"path_length": [0.0, 30.0, 60.0, 120.0, 199.9],
                                                 "rmse": [1.0, 0.8, 0.6, 0.4, 0.2],
                                                 "simple_regret": [2.0, 1.6, 1.2, 0.8, 0.4]}}
    s = bs.run_scores(result, field)
    np.testing.assert_allclose(s["rmse"], [0.8, 0.6, 0.4, 0.2] / np.array(2.0))  # at 50, 100, 150, 200 m
    np.testing.assert_allclose(s["regret"], [1.6, 1.2, 0.8, 0.4] / np.array(4.0))
    np.testing.assert_allclose(s["score"], 0.5 * (s["rmse"] + s["regret"]))
    assert not s["ended_early"]
    result["metrics"]["path_length"][-1] = 200.0 + 1e-9  # the budget's rounding: still the map at 200 m
    assert bs.run_scores(result, field)["rmse"][-1] == 0.1
    half = {**result, "config": {"budget": 100.0}}  # checkpoints follow the budget: 25, 50, 75, 100 m
    np.testing.assert_allclose(bs.run_scores(half, field)["rmse"], [0.5, 0.4, 0.3, 0.3])
    stopped = {"status": "stopped: no plan found keeps within the 20 degree slope limit", "config": {"budget": 200.0},
               "metrics": {"path_length": [0.0, 40.0], "rmse": [1.0, 0.9], "simple_regret": [2.0, 2.0]}}
    s = bs.run_scores(stopped, field)
    np.testing.assert_allclose(s["rmse"], [0.45] * 4)
    assert s["ended_early"]


def test_paper_claims_on_a_table_worked_by_hand():
    arms = ["aefe", "efe", "ei", "ucb", "mi", "var", "coverage"]
    # field 0: aEFE best at both (dominates everyone); field 1: the paper's picture of the baselines
    rmse = np.array([[0.1, 0.5, 0.6, 0.9, 0.3, 0.35, 0.8],
                     [0.4, 0.3, 0.7, 0.9, 0.1, 0.2, 0.8]])
    regret = np.array([[0.0, 0.2, 0.1, 0.3, 0.4, 0.5, 0.6],
                       [0.3, 0.05, 0.1, 0.15, 0.6, 0.5, 0.7]])
    c = bs.paper_claims(arms, rmse, regret)
    assert set(c) == set(bs.CLAIMS)
    assert c["aEFE is on the Pareto front"].tolist() == [True, False]  # field 1: EFE beats it on both
    assert c["aEFE is the only method on the Pareto front"].tolist() == [True, False]
    assert c["aEFE maps better than EFE at the end of the budget"].tolist() == [True, False]
    assert c["aEFE's final regret is lower than EFE's"].tolist() == [True, False]
    # field 1: median rmse 0.4, median regret 0.3; EI 0.7 / 0.1 and UCB 0.9 / 0.15: yes
    assert c["EI and UCB: good at finding the maximum, poor maps"].tolist() == [False, True]
    # field 0: medians 0.5 and 0.3; MI 0.3 / 0.4 and VAR 0.35 / 0.5: yes there too
    assert c["MI and VAR: good maps, poor at finding the maximum"].tolist() == [True, True]
    assert c["Coverage fails at both"].tolist() == [True, True]
    assert c["MI maps best (ours)"].tolist() == [False, True]
    assert c["EFE finds the maximum best (ours)"].tolist() == [False, True]
    assert c["UCB maps worst (ours)"].tolist() == [True, True]
    # combined: field 0 aEFE 0.05 < MI 0.35, VAR 0.425; field 1 aEFE 0.35 = MI 0.35: not below
    assert c["aEFE outperforms the information-theoretic baselines (MI, VAR)"].tolist() == [True, False]


def test_a_run_off_the_suite_or_on_other_ground_is_refused():
    suite = load_suite()
    field = next(f for f in suite.fields if f.id == "crater-floors-02")
    result = {"identity": {"config": {"field": {"sha256": "0" * 64}, "terrain": "flat"}},
              "config": {"objective": "aefe", "planner": "de", "seed": 0, "field": "mine.json", "budget": 200.0},
              "status": "completed", "metrics": {"path_length": [0.0], "rmse": [1.0], "simple_regret": [1.0]}}
    with pytest.raises(ValueError, match="not on a field of field suite v1"):
        bs.part_scores([result], suite, "paper")
    result["identity"]["config"]["field"] = {"sha256": file_sha256(field.path)}
    with pytest.raises(ValueError, match="crater-floors-02 .* drove on other ground"):
        bs.part_scores([result], suite, "paper")
    result["identity"]["config"]["terrain"] = {"sha256": file_sha256(field.terrain)}
    scores, params = bs.part_scores([result], suite, "paper")
    assert list(scores) == ["aefe"] and list(scores["aefe"]) == ["crater-floors-02"] and params == {"aefe": {}}
    other = json.loads(json.dumps(result))
    other["config"]["seed"] = other["identity"]["config"]["seed"] = 1
    other["identity"]["config"]["budget"] = 150.0  # another invocation's run beside it
    with pytest.raises(ValueError, match="aefe on crater-floors-02 has runs of two settings"):
        bs.part_scores([result, other], suite, "paper")
    keep_200 = lambda config, field: config["seed"] == 0  # noqa: E731
    assert list(bs.part_scores([result, other], suite, "paper", keep_200)[0]["aefe"]["crater-floors-02"]) == [0]


def test_the_tuned_setting_is_the_lowest_mean_score():
    table = {("aefe", "f1", 0): (0.5, 0.5), ("aefe", "f2", 0): (0.5, 0.5),
             ("aefe tau2_max=31.25 k=4", "f1", 0): (0.2, 0.2), ("aefe tau2_max=31.25 k=4", "f2", 0): (0.8, 0.8),
             ("aefe p0=0.7", "f1", 0): (0.45, 0.45), ("aefe p0=0.7", "f2", 0): (0.45, 0.45),
             ("efe", "f1", 0): (0.3, 0.3), ("efe tau2=2", "f1", 0): (0.4, 0.4)}
    params = {"aefe": {}, "aefe tau2_max=31.25 k=4": {"tau2_max": 31.25, "k": 4.0}, "aefe p0=0.7": {"p0": 0.7},
              "efe": {}, "efe tau2=2": {"tau2": 2.0}}
    assert bs.tuned_settings(_scores(table), params) == {"aefe": {"p0": 0.7}, "efe": {}}


def test_a_tuning_setting_round_trips_to_the_same_run():
    """The tuned part's run of the setting the tuning picked is the tuning's own run of it (same
    hash): the parameters read back from a result are exactly those the search gave."""
    tuning = bm.tuning_configs(seeds=1)
    for setting in (bm.aefe_search()[5], {"tau2": 14.0}, {}):
        objective = "efe" if "tau2" in setting else "aefe"
        run = next(c for c in tuning if c.objective == objective and dict(c.objective_params) == setting)
        assert bs.changed_params(run.resolved().to_dict()) == setting
        tuned = bm.tuned_configs({objective: bs.changed_params(run.resolved().to_dict())}, "train", 1)
        twin = next(c for c in tuned if c.objective == objective and c.field == run.field)
        assert twin.run_hash() == run.run_hash()


def test_near_teammate_share_counts_readings_near_an_earlier_teammates():
    samples = [{"x": 0, "y": 0, "initial": True, "rover": 0},
               {"x": 5, "y": 5, "rover": 0, "mission_time": 1.0},
               {"x": 5.5, "y": 5, "rover": 1, "mission_time": 2.0},  # 0.5 m from rover 0's: near
               {"x": 5.2, "y": 5, "rover": 1, "mission_time": 3.0},  # near rover 0's again
               {"x": 9, "y": 9, "rover": 0, "mission_time": 4.0},
               {"x": 9.5, "y": 9, "rover": 0, "mission_time": 5.0}]  # near its own reading only: not counted
    assert bs.near_teammate_share({"samples": samples}) == pytest.approx(2 / 5)


def test_the_search_and_the_configurations():
    search = bm.aefe_search()
    assert search[0] == {} and len(search) == 1 + bm.AEFE_SEARCH and search == bm.aefe_search()
    for setting in search[1:]:
        assert set(setting) == set(bm.AEFE_BOX)
        for name, (low, high, _) in bm.AEFE_BOX.items():
            assert low <= setting[name] <= high
    assert len({tuple(s.items()) for s in search}) == len(search)
    configs = bm.paper_configs("test", 5)
    assert len(configs) == 7 * 20 * 5 and configs[0].objective == "ucb"
    assert {c.objective or c.planner for c in configs} == set(bs.METHODS)
    crater = [c for c in configs if "crater-floors" in c.field]
    assert crater and all(c.terrain.endswith("-terrain.npy") for c in crater)
    assert all(c.terrain is None for c in configs if "crater-floors" not in c.field)
    test_ids = {f.id for f in load_suite().select("test")}
    assert {c.field.rsplit("/", 1)[-1].rsplit(".", 1)[0] for c in configs} == test_ids
    tuning = bm.tuning_configs()
    assert len(tuning) == (17 + 7) * 20 * 2
    assert all("train" == next(f.split for f in load_suite().fields if str(f.path) == c.field) for c in tuning)
    teams = bm.team_configs()
    assert sorted({(c.rovers, c.team_fantasies) for c in teams}) == [(k, f) for k in (2, 4) for f in ("off", "on", "plans")]
    with pytest.raises(Exception, match="unknown field 'nope'"):
        bm.paper_configs("test", 1, only=["nope"])


@pytest.mark.slow
def test_a_small_benchmark_end_to_end_local_and_on_dask(tmp_path):
    """Every part on one train and one test field, reported; the report's numbers are the
    files' own; the same paper part on a Dask LocalCluster gives the same results."""
    from evaluation.cli import main
    from evaluation.runs.results_io import scan_results

    out = tmp_path / "bench"
    fields = ["bumps-01", "bumps-02"]
    failed = bm.run_study(out, seeds=1, split="test", methods=("aefe", "efe", "coverage"), parts=bs.PARTS,
                          tune_seeds=1, team_seeds=1, budget=15.0, workers=2, show_progress=False,
                          report=lambda line: None, fields=fields)
    assert failed == 0
    counts = {p: len(scan_results(out / p / "missions")[0]) for p in bs.PARTS}
    assert counts == {"paper": 3, "tuning": 17 + 7, "tuned": 2, "teams": 6}
    text = bm.benchmark_report(out)
    assert (out / "benchmark.md").read_text() == text and (out / "benchmark.png").stat().st_size > 10_000
    suite = load_suite()
    field = next(f for f in suite.fields if f.id == "bumps-02")
    runs = {r["config"]["objective"] or r["config"]["planner"]: r for _, r in scan_results(out / "paper" / "missions")[0]}
    for method, label in (("aefe", "aEFE"), ("coverage", "Coverage")):
        r = runs[method]
        rmse, regret = r["metrics"]["rmse"][-1] / field.std, r["metrics"]["simple_regret"][-1] / field.range
        row = next(line for line in text.splitlines() if line.startswith(f"| {label} | ") and "[" in line)
        assert row.split(" | ")[1:4] == [f"{rmse:.3f}", f"{regret:.3f}", f"{0.5 * (rmse + regret):.3f}"]
    assert "## Easy to tune?" in text and "## Teams" in text and "## Claims audit" in text
    assert "## Leaderboard at 15 m (1 test fields x 1 seeds" in text  # the checkpoints follow the budget
    assert json.loads((out / "tuned" / "tuned.json").read_text()).keys() == {"aefe", "efe"}
    settings = json.loads((out / "benchmark.json").read_text())
    assert settings["parts"]["paper"]["fields"] == fields and settings["parts"]["paper"]["split"] == "test"
    assert settings["parts"]["tuning"]["split"] == "train"
    assert main(["plot", str(out)]) == 0 and (out / "benchmark.md").read_text() == text
    # the same paper part on Dask
    dask_out = tmp_path / "dask"
    assert bm.run_study(dask_out, seeds=1, split="test", methods=("aefe", "coverage"), parts=("paper",),
                        budget=15.0, workers=2, executor="dask", show_progress=False, report=lambda line: None,
                        fields=fields) == 0
    on_dask = {r["run_hash"]: r for _, r in scan_results(dask_out / "paper" / "missions")[0]}
    assert len(on_dask) == 2
    for r in runs.values():
        if r["run_hash"] in on_dask:
            assert on_dask[r["run_hash"]]["metrics"] == r["metrics"]
            assert on_dask[r["run_hash"]]["executed_path"] == r["executed_path"]
