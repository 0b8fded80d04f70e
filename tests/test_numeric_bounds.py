"""Issue 35, item 4: huge or tiny numbers are refused where they cannot work, in one line naming
the range, and the ranges' own ends work. ``--sensor-noise 1e200`` overflowed in ``efe_score``,
``1e20`` "completed" with an RMSE of 3e19, ``1e-300`` blamed the objective; a bump's sigma of
1e-300, EFE's ``tau2=1e-308`` and UCB's ``beta=1e308`` leaked RuntimeWarnings. Each accepted
extreme runs here with every warning an error, and its metrics are finite."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import pytest

from evaluation.cli import main

NOISE_RANGE = "a finite number from 1e-12 to 3.16"


def refused(capsys, args: list[str], out: Path) -> str:
    """The one error line of ``rover-ipp run ARGS --out OUT`` (exit status 2, no traceback,
    nothing written)."""
    assert main(["run", *args, "--no-progress", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err, captured.err
    assert not out.exists()
    return captured.err.rstrip("\n")


def runs_cleanly(args: list[str], out: Path) -> dict:
    """The result of ``rover-ipp run ARGS --out OUT`` with a small budget, run with every
    warning an error; its metrics must be finite."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["run", "--budget", "4", *args, "--no-progress", "--out", str(out)]) == 0
    (path,) = out.glob("*.json")
    result = json.loads(path.read_text())
    metrics = result["metrics"]
    for name in ("rmse", "simple_regret"):
        values = metrics[name] if isinstance(metrics[name], list) else [metrics[name]]
        assert values and all(math.isfinite(v) for v in values), (name, values)
    return result


# ------------------------------------------------------------------------------------------
# the sensor noise
@pytest.mark.parametrize("value", ["1e200", "1e20", "1e-300", "3.17", "9.9e-13"])
def test_a_sensor_noise_that_cannot_work_is_refused_naming_its_range(tmp_path, capsys, value):
    # was: OverflowError in efe_score (1e200), a "completed" run with RMSE 3e19 (1e20), the
    # objective blamed for non-finite scores (1e-300), and runs just outside the range
    err = refused(capsys, ["--sensor-noise", value, "--budget", "4"], tmp_path / "out")
    assert err == f"rover-ipp run: error: --sensor-noise must be {NOISE_RANGE}, got {float(value)!r}"


def test_an_experiment_files_sensor_noise_is_refused_naming_its_key_and_range(tmp_path, capsys):
    config = tmp_path / "loud.toml"
    config.write_text("sensor_noise_std = 1e20\nbudget = 4.0\n")
    err = refused(capsys, ["--config", str(config)], tmp_path / "out")
    assert err == f"rover-ipp run: error: experiment {config}: sensor_noise_std must be {NOISE_RANGE}, got 1e+20"


@pytest.mark.parametrize("objective", ["aefe", "mi"])
@pytest.mark.parametrize("noise, outside", [("1e-12", "9.99e-13"), ("3.16", "3.1600001")])
def test_the_sensor_noise_at_its_bounds_runs_without_a_warning_and_just_past_them_is_refused(
        tmp_path, capsys, objective, noise, outside):
    result = runs_cleanly(["--objective", objective, "--sensor-noise", noise], tmp_path / "in")
    assert result["config"]["sensor_noise_std"] == float(noise)
    fixed = runs_cleanly(["--objective", objective, "--sensor-noise", noise, "--fixed-noise"], tmp_path / "fixed")
    assert fixed["config"]["fixed_noise"] is True
    err = refused(capsys, ["--objective", objective, "--sensor-noise", outside], tmp_path / "out")
    assert err.endswith(f"--sensor-noise must be {NOISE_RANGE}, got {float(outside)!r}")


# ------------------------------------------------------------------------------------------
# the objectives' parameters
@pytest.mark.parametrize("objective, param, message", [
    ("efe", "tau2=1e-308", "objective efe: tau2 must be a finite number from 1e-06 to 1e+06, got 1e-308"),
    ("efe", "tau2=1.01e6", "objective efe: tau2 must be a finite number from 1e-06 to 1e+06, got 1010000.0"),
    ("efe", "kappa=1e308", "objective efe: kappa must be a finite number from -1000 to 1000, got 1e+308"),
    ("aefe", "tau2_min=1e-308", "objective aefe: tau2_min must be a finite number from 1e-06 to 1e+06, got 1e-308"),
    ("aefe", "tau2_max=1e308", "objective aefe: tau2_max must be a finite number from 1e-06 to 1e+06, got 1e+308"),
    ("aefe", "k=1e308", "objective aefe: k must be a finite number > 0 and <= 700, got 1e+308"),
    ("aefe", "kappa=-1001", "objective aefe: kappa must be a finite number from -1000 to 1000, got -1001.0"),
    ("ucb", "beta=1e308", "objective ucb: beta must be a finite number from 0 to 1e+12, got 1e+308"),
    ("ucb", "beta=1.000001e12", "objective ucb: beta must be a finite number from 0 to 1e+12, got 1000001000000.0"),
])
def test_an_objective_parameter_that_cannot_work_is_refused_naming_its_range(tmp_path, capsys, objective, param,
                                                                              message):
    # was: RuntimeWarnings of overflow in DE's energies and the per-metre scores (tau2, beta,
    # kappa), OverflowError in the logistic schedule (k), or a run at a meaningless setting
    err = refused(capsys, ["--objective", objective, "--objective-param", param, "--budget", "4"], tmp_path / "out")
    assert err == f"rover-ipp run: error: --objective-param: {message}"


@pytest.mark.parametrize("args, outside", [
    (["--objective", "efe", "--objective-param", "tau2=1e-6,kappa=1000", "--sensor-noise", "3.16"], "tau2=9.9e-7"),
    (["--objective", "efe", "--objective-param", "tau2=1e6,kappa=-1000", "--sensor-noise", "1e-12"], "tau2=1.1e6"),
    (["--objective", "aefe", "--objective-param", "tau2_min=1e-6,tau2_max=1e6,k=700,kappa=1000",
      "--sensor-noise", "1e-12"], "k=701"),
    (["--objective", "aefe", "--objective-param", "tau2_min=1e6,tau2_max=1e-6,k=700,p0=1,kappa=-1000",
      "--sensor-noise", "3.16"], "kappa=1000.5"),
    (["--objective", "ucb", "--objective-param", "beta=1e12", "--sensor-noise", "3.16"], "beta=1.1e12"),
    (["--objective", "efe", "--objective-param", "tau2=1e-6,kappa=1000", "--sensor-noise", "1e-12",
      "--planner", "casadi"], "kappa=-1000.5"),
], ids=["efe-low-tau2", "efe-high-tau2", "aefe-steep", "aefe-rising", "ucb", "efe-casadi"])
def test_objective_parameters_at_their_bounds_run_without_a_warning_and_past_them_are_refused(
        tmp_path, capsys, args, outside):
    result = runs_cleanly(args, tmp_path / "in")
    assert result["config"]["objective_params"]  # the extremes were used
    objective = args[1]
    err = refused(capsys, ["--objective", objective, "--objective-param", outside, "--budget", "4"], tmp_path / "out")
    name = outside.split("=")[0]
    assert err.startswith(f"rover-ipp run: error: --objective-param: objective {objective}: {name} must be a finite "
                          "number ")


# ------------------------------------------------------------------------------------------
# a bump field's sigma and centre
def bump_file(tmp_path: Path, bump: dict, name: str = "bumps.json") -> Path:
    """A 20 m x 20 m bump file holding ``bump`` and a plain bump (so that the field varies)."""
    path = tmp_path / name
    path.write_text(json.dumps({"domain": [[0, 20], [0, 20]],
                                "bumps": [bump, {"center": [12.0, 12.0], "sigma": 3.0, "height": 1.0}]}))
    return path


SIGMA_RANGE = "sigma must be from 0.078125 to 2000000000 m"


@pytest.mark.parametrize("sigma", [1e-300, 0.078, 2.1e9, 1e300])
def test_a_bump_sigma_that_cannot_work_is_refused_naming_its_range(tmp_path, capsys, sigma):
    # was: RuntimeWarning (divide by zero at 1e-300, overflow at 1e300) and a field whose scale
    # missed a bump narrower than the standardisation grid's cells
    field = bump_file(tmp_path, {"center": [5.0, 5.0], "sigma": sigma, "height": 1.0})
    err = refused(capsys, ["--field", str(field), "--budget", "4"], tmp_path / "out")
    assert err.startswith(f"rover-ipp run: error: field {field}: bump 0 {SIGMA_RANGE} (")
    assert err.endswith(f"), got {sigma!r}")


def test_a_bump_whose_centre_is_too_far_to_reach_the_domain_is_refused(tmp_path, capsys):
    field = bump_file(tmp_path, {"center": [1e160, 5.0], "sigma": 2.0, "height": 1.0})  # was: overflow warning
    err = refused(capsys, ["--field", str(field), "--budget", "4"], tmp_path / "out")
    assert err.startswith(f"rover-ipp run: error: field {field}: bump 0's center is 1e+160 m from the domain, more "
                          "than 40 sigma (80 m)")


@pytest.mark.parametrize("bump, outside", [
    ({"center": [5.03, 5.0], "sigma": 0.078125, "height": 1.0}, {"sigma": 0.0781249}),
    ({"center": [5.0, 5.0], "sigma": 2e9, "height": 1.0}, {"sigma": 2.0000001e9}),
    ({"center": [-80.0, 5.0], "sigma": 2.0, "height": 1.0}, {"center": [-80.001, 5.0]}),
    ({"center": [-8e10, 5.0], "sigma": 2e9, "height": 1.0}, {"center": [-8.1e10, 5.0]}),
], ids=["narrowest", "widest", "farthest", "widest-farthest"])
def test_bumps_at_their_bounds_run_without_a_warning_and_past_them_are_refused(tmp_path, capsys, bump, outside):
    runs_cleanly(["--field", str(bump_file(tmp_path, bump, "in.json"))], tmp_path / "in")
    field = bump_file(tmp_path, {**bump, **outside}, "out.json")
    err = refused(capsys, ["--field", str(field), "--budget", "4"], tmp_path / "out")
    assert err.startswith(f"rover-ipp run: error: field {field}: bump 0")
