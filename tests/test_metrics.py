"""Map RMSE and simple regret, and the cached grid kernel behind them."""

import numpy as np
import pytest

from evaluation.core.metrics import MapMetrics
from planners import GPHyperparameters, GPPosterior
from rover_env import default_field


def brute_force(field, posterior, resolution):
    xs = np.linspace(0, 20, resolution)
    gx, gy = np.meshgrid(xs, xs)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    truth = field(grid)
    mean, _ = posterior.predict(grid)
    return np.sqrt(np.mean((mean - truth) ** 2)), truth.max() - truth[np.argmax(mean)]


def test_metrics_match_brute_force_through_conditions_and_refits():
    field, rng = default_field(), np.random.default_rng(0)
    points = rng.uniform(0, 20, (12, 2))
    values = field(points) + 0.3 * rng.normal(size=12)
    hyper = GPHyperparameters((0.2, 0.25), 0.02)
    posterior = GPPosterior.from_data(field.domain, points[:5], values[:5], hyper)
    metrics = MapMetrics(field, 50)
    for k in range(5, 12):
        assert metrics.evaluate(posterior) == pytest.approx(brute_force(field, posterior, 50), abs=1e-10)
        posterior = posterior.condition(points[k : k + 1], values[k : k + 1])
    refit = GPPosterior.from_data(field.domain, points, values, GPHyperparameters((0.3, 0.1), 0.05))
    assert metrics.evaluate(refit) == pytest.approx(brute_force(field, refit, 50), abs=1e-10)
    smaller = GPPosterior.from_data(field.domain, points[:3], values[:3], hyper)
    assert metrics.evaluate(smaller) == pytest.approx(brute_force(field, smaller, 50), abs=1e-10)


def test_regret_is_zero_when_the_mean_peaks_where_the_truth_does():
    field = default_field()
    metrics = MapMetrics(field, 100)
    # A posterior fitted to noiseless truth on a dense design has the truth's argmax.
    xs = np.linspace(0, 20, 15)
    gx, gy = np.meshgrid(xs, xs)
    points = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    posterior = GPPosterior.from_data(field.domain, points, field(points), GPHyperparameters((0.12, 0.12), 1e-4))
    rmse, regret = metrics.evaluate(posterior)
    assert regret == 0.0 and rmse < 0.02


def _fake_run(objective, seed, lengths, rmse, regret, budget=160.0, status="completed"):
    """A run that spent its ``budget`` (m): it reached every length up to it."""
    return {"config": {"objective": objective, "seed": seed, "planner": "de", "world": "kinematic", "budget": budget},
            "status": status, "metrics": {"path_length": lengths, "rmse": rmse, "simple_regret": regret}}


def test_along_table_takes_each_runs_value_after_its_last_reading_before_the_length():
    from evaluation.reports.plots import along_table

    runs = [_fake_run("mi", 0, [0.0, 40.0, 90.0, 160.0], [1.0, 0.8, 0.6, 0.4], [2.0, 1.0, 0.5, 0.1]),
            _fake_run("mi", 1, [0.0, 60.0, 100.0, 149.0], [1.2, 0.9, 0.7, 0.3], [1.5, 1.1, 0.2, 0.0])]
    table = along_table(runs, lengths=(50.0, 100.0, 150.0))
    # at 50 m: 0.8 and 1.2; at 100 m: 0.6 and 0.7 (a reading exactly at 100 m counts); at 150 m: 0.6, 0.3
    expected = []
    for metric in ((0.8, 1.2), (0.6, 0.7), (0.6, 0.3), (1.0, 1.5), (0.5, 0.2), (0.5, 0.0)):
        mean, sem = np.mean(metric), np.std(metric, ddof=1) / np.sqrt(2)
        expected.append(f"{mean:.3f} ± {sem:.3f}")
    assert f"| MI | {' | '.join(expected)} |" in table
    assert table.splitlines()[0] == ("| method | RMSE at 50 m | 100 m | 150 m | regret at 50 m | 100 m | 150 m |")
