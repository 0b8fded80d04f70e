"""``calibrate-energy`` guards the energy model energy runs plan with (issue 35, item 5): a fit
from fewer segments than the stated minimum is refused before any drive, and a new fit replaces
the installed model only if its held-out error (the p90 relative error the command reports, on
the same held-out segments) is no worse, or with ``--force``; a fit kept out is kept aside in a
file of its own. Each drive here is real MuJoCo: 35 segments, the fewest allowed, once."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.energy import SHIPPED_FILE, read_coefficients

ROOT = Path(__file__).resolve().parents[1]
FEATURES = ["segments", "length", "turning", "climb", "descent"]
FEWEST = 35  # 5 training segments for each of the 5 coefficients, and round(0.3 * 35) = 10 held out
SEED = 3


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def p90(coefficients, segments) -> float:
    """The held-out p90 relative error, computed here from the segments' own record."""
    held = np.array(segments["held_out"], dtype=bool)
    rows, measured = np.array(segments["rows"])[held], np.array(segments["measured"])[held]
    return float(np.percentile(np.abs(rows @ np.asarray(coefficients, dtype=float) - measured) / measured, 90))


def model(coefficients, note="a test's") -> dict:
    from evaluation.core.energy import model_file

    return model_file(coefficients, None, note)


def test_too_few_segments_are_refused_in_one_line_before_any_drive(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv("ROVER_IPP_CACHE", str(cache))
    shipped = digest(SHIPPED_FILE)
    for segments in ("3", "12", str(FEWEST - 1)):
        for extra in ([], ["--force"], ["--write"]):
            assert main(["calibrate-energy", "--segments", segments, "--missions", "0", "--no-progress",
                         "--out", str(tmp_path / "out"), *extra]) == 2
            captured = capsys.readouterr()
            assert captured.out == "" and captured.err.count("\n") == 1 and "Traceback" not in captured.err
            assert captured.err.startswith(f"rover-ipp calibrate-energy: error: --segments must be from {FEWEST} ")
            assert f"got {segments}" in captured.err and "5 coefficients" in captured.err
    assert not cache.exists() and not (tmp_path / "out").exists()  # nothing driven, nothing written
    assert digest(SHIPPED_FILE) == shipped


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """One real calibration of the fewest segments allowed (subprocess: its exit status and
    lines as a user sees them), its cache holding a model that predicts a fifth of each segment's
    energy: ``(done, cache folder, out folder, the bad model's coefficients)``."""
    folder = tmp_path_factory.mktemp("calibrated")
    cache, out = folder / "cache", folder / "out"
    cache.mkdir()
    shipped = json.loads(SHIPPED_FILE.read_text())["coefficients"]
    fifth = [c / 5.0 for c in shipped]
    (cache / "energy_model.json").write_text(json.dumps(model(fifth)))
    done = subprocess.run([sys.executable, "-m", "evaluation.cli", "calibrate-energy", "--segments", str(FEWEST),
                           "--seed", str(SEED), "--missions", "0", "--no-progress", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "ROVER_IPP_CACHE": str(cache)})
    return done, cache, out, fifth


@pytest.mark.slow
def test_a_fit_no_worse_than_the_installed_model_replaces_it_and_says_so(calibrated, monkeypatch):
    done, cache, out, fifth = calibrated
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    segments = json.loads((out / "energy_calibration.json").read_text())["segments"]
    assert summary["segments"] == FEWEST and summary["train"] >= 25
    new = [summary["coefficients"][name] for name in FEATURES]
    assert read_coefficients(cache / "energy_model.json") == (tuple(new), None)  # installed
    assert not (out / "energy_model_candidate.json").exists()
    installed = summary["installation"]
    assert installed["installed"] and not installed["forced"] and installed["kept_aside"] is None
    assert installed["statistic"] == "p90_relative_error" and installed["held_out"] == summary["held_out"]
    assert installed["new"] == pytest.approx(summary["p90_relative_error"], rel=1e-12)
    assert installed["new"] == pytest.approx(p90(new, segments), rel=1e-12)
    old = p90(fifth, segments)
    assert installed["compared_with"] == {str(cache / "energy_model.json"): pytest.approx(old, rel=1e-12)}
    assert old > installed["new"]
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert lines[0] == (f"rover-ipp calibrate-energy: installed the new fit in {cache / 'energy_model.json'}: "
                        f"its held-out p90 relative error {installed['new']:.4f} on {summary['held_out']} segments "
                        f"is no worse than {old:.4f} of {cache / 'energy_model.json'}; energy runs now plan with it")
    # and the next energy run plans with it, and records it
    from evaluation.core.config import EpisodeConfig

    monkeypatch.setenv("ROVER_IPP_CACHE", str(cache))
    assert EpisodeConfig(budget_kind="energy", budget=20.0).validate().energy_model["coefficients"] == new


@pytest.mark.slow
def test_a_worse_fit_keeps_the_installed_model_unless_forced(calibrated, tmp_path):
    """The decision on the real segments of the calibration above: a real fit to its training
    segments whose energies are divided by 4 (a model that predicts a quarter of each) is worse
    than the shipped model on the held-out ones, so the shipped model's copy is left byte for byte,
    the fit kept aside; with force it is installed; the sound fit then replaces it again."""
    from evaluation.studies.energy import fit_coefficients, install

    _, _, out, _ = calibrated
    written = json.loads((out / "energy_calibration.json").read_text())
    summary, segments = written["summary"], written["segments"]
    held = np.array(segments["held_out"], dtype=bool)
    rows, measured = np.array(segments["rows"]), np.array(segments["measured"])
    biased = fit_coefficients(rows[~held], measured[~held] / 4.0)
    worse = {**summary, "coefficients": dict(zip(FEATURES, map(float, biased)))}
    target = tmp_path / "models" / "energy_model.json"
    target.parent.mkdir()
    target.write_bytes(SHIPPED_FILE.read_bytes())
    shipped_coefficients = json.loads(SHIPPED_FILE.read_text())["coefficients"]
    new_error, old_error = p90(biased, segments), p90(shipped_coefficients, segments)
    assert new_error > old_error
    before, aside = digest(target), tmp_path / "aside" / "energy_model_candidate.json"
    lines = []
    record = install(worse, segments, {target: "a test's"}, force=False, aside=aside, report=lines.append)
    assert digest(target) == before and sorted(os.listdir(target.parent)) == ["energy_model.json"]
    assert not record["installed"] and record["kept_aside"] == str(aside)
    assert record["new"] == pytest.approx(new_error, rel=1e-12)
    assert record["compared_with"] == {str(target): pytest.approx(old_error, rel=1e-12)}
    assert read_coefficients(aside) == (tuple(map(float, biased)), None)  # nothing lost
    assert lines == [f"rover-ipp calibrate-energy: kept the installed model {target}: the new fit's held-out p90 "
                     f"relative error {new_error:.4f} on {int(held.sum())} segments is worse than {old_error:.4f} of "
                     f"{target}; the new fit is kept aside in {aside} (--force installs it)"]

    lines.clear()
    record = install(worse, segments, {target: "a test's"}, force=True, aside=aside, report=lines.append)
    assert record["installed"] and record["forced"] and read_coefficients(target) == (tuple(map(float, biased)), None)
    assert sorted(os.listdir(target.parent)) == ["energy_model.json"]  # no temporary file left behind
    assert lines == [f"rover-ipp calibrate-energy: installed the new fit in {target} (--force), although its "
                     f"held-out p90 relative error {new_error:.4f} on {int(held.sum())} segments is worse than "
                     f"{old_error:.4f} of {target}; energy runs now plan with it"]

    sound = [summary["coefficients"][name] for name in FEATURES]
    record = install(summary, segments, {target: "a test's"}, report=lines.append)  # better than the biased one
    assert record["installed"] and not record["forced"] and read_coefficients(target) == (tuple(sound), None)
    record = install(summary, segments, {target: "a test's"}, report=lines.append)  # a tie is no worse
    assert record["installed"] and record["new"] == record["compared_with"][str(target)]

    # a target with no model yet is compared with its fallback (the cache with the shipped fit)
    missing = tmp_path / "empty" / "energy_model.json"
    record = install(worse, segments, {missing: "a test's"}, fallback=SHIPPED_FILE, aside=aside,
                     report=lines.append)
    assert not record["installed"] and not missing.exists()
    assert record["compared_with"] == {str(SHIPPED_FILE): pytest.approx(old_error, rel=1e-12)}
