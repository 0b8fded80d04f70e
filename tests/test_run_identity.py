"""A result is its configuration: run hashes, no overwrite across configurations, resume on
contents, one schema check, plot groups by configuration, one sweep per folder (issue 10)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from evaluation.cli import main
from evaluation.config import EpisodeConfig
from evaluation.results_io import LOCK_NAME, LockedError, directory_lock, read_result, result_problem
from helpers import result_file, run_names

BUMPS = {"domain": [[0, 20], [0, 20]], "bumps": [{"center": [5, 6], "sigma": 2.5, "height": 1.0}]}


def sweep(out, *extra):
    return main(["sweep", "--workers", "1", "--no-progress", "--out", str(out), *extra])


def snapshot(directory):
    return {p.name: p.read_bytes() for p in directory.glob("*.json")}


def test_the_run_hash_covers_every_setting_the_input_contents_and_the_version(tmp_path, monkeypatch):
    base = EpisodeConfig(objective="ei", seed=1)
    assert base.run_hash() == EpisodeConfig(objective="ei", seed=1).run_hash()
    assert len({base.run_hash(), EpisodeConfig(objective="ei", seed=1, budget=40.0).run_hash(),
                EpisodeConfig(objective="ei", seed=1, gp_mean="zero").run_hash()}) == 3
    field = tmp_path / "f.json"
    field.write_text(json.dumps(BUMPS))
    by_path = EpisodeConfig(field=str(field))
    identity = by_path.identity()
    assert identity["config"]["field"] == {"sha256": __import__("hashlib").sha256(field.read_bytes()).hexdigest()}
    assert identity["version"] == __import__("importlib.metadata").metadata.version("rover-ipp")
    monkeypatch.chdir(tmp_path)
    before = by_path.run_hash()
    assert EpisodeConfig(field="f.json").run_hash() == before  # contents, not the path
    field.write_text(json.dumps({**BUMPS, "bumps": [{**BUMPS["bumps"][0], "height": 2.0}]}))
    assert EpisodeConfig(field="f.json").run_hash() != before


def test_a_sweep_of_another_configuration_overwrites_nothing(tmp_path, capsys):
    """Case 1: budget 4 then budget 6 into one folder: both sets are kept, the first untouched."""
    out = tmp_path / "x"
    assert sweep(out, "--objectives", "aefe", "--seeds", "2", "--budget", "4") == 0
    first = snapshot(out)
    assert sweep(out, "--objectives", "aefe,mi", "--seeds", "3", "--budget", "6") == 0
    assert "sweep: 6 ran, 0 already finished" in capsys.readouterr().out
    after = snapshot(out)
    assert len(after) == 8 and all(after[name] == data for name, data in first.items())
    budgets = sorted(json.loads(data)["config"]["budget"] for data in after.values())
    assert budgets == [4.0] * 2 + [6.0] * 6
    # run behaves the same way
    assert main(["run", "--objective", "mi", "--seed", "0", "--budget", "5", "--out", str(out)]) == 0
    assert all(snapshot(out)[name] == data for name, data in after.items()) and len(snapshot(out)) == 9


def test_resume_keys_on_the_fields_contents_not_its_path(tmp_path, capsys, monkeypatch):
    """Case 2: an edited field file reruns; the same file by a relative path is resumed."""
    out, field = tmp_path / "out", tmp_path / "field.json"
    field.write_text(json.dumps(BUMPS))
    args = ["--objectives", "ei", "--seeds", "1", "--budget", "4", "--field"]
    assert sweep(out, *args, str(field)) == 0
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert sweep(out, *args, "field.json") == 0
    assert "0 ran, 1 already finished" in capsys.readouterr().out
    before = snapshot(out)
    field.write_text(json.dumps({**BUMPS, "bumps": [{**BUMPS["bumps"][0], "center": [14, 4]}]}))
    assert sweep(out, *args, str(field)) == 0
    assert "1 ran, 0 already finished" in capsys.readouterr().out
    after = snapshot(out)
    assert len(after) == 2 and all(after[name] == data for name, data in before.items())


def test_plot_keeps_different_experiments_apart_and_labels_what_differs(tmp_path, capsys):
    """Case 3: budgets 4 and 6, and another field, never pooled into one aEFE row."""
    out, field = tmp_path / "out", tmp_path / "other.json"
    field.write_text(json.dumps(BUMPS))
    for extra in (["--budget", "4"], ["--budget", "6"], ["--budget", "4", "--field", str(field)]):
        assert sweep(out, "--objectives", "aefe", "--seeds", "2", *extra) == 0
    assert main(["plot", str(out)]) == 0
    table = (out / "comparison.md").read_text()
    sha = __import__("hashlib").sha256(field.read_bytes()).hexdigest()[:8]
    assert "| aEFE {budget=4.0, field=default} | 2 |" in table
    assert "| aEFE {budget=6.0, field=default} | 2 |" in table
    assert f"| aEFE {{budget=4.0, field=other.json@{sha}}} | 2 |" in table
    assert "| aEFE | " not in table


def test_malformed_results_are_rerun_on_resume_and_skipped_by_plot_with_a_note(tmp_path, capsys):
    """Case 4: a result-like file does not count as finished, and plot never tracebacks."""
    out = tmp_path / "out"
    config = EpisodeConfig(objective="ei", seed=0, budget=4.0)
    out.mkdir()
    fake = out / f"{config.result_name()}.json"
    fake.write_text(json.dumps({"config": config.to_dict(), "status": "completed", "metrics": {},
                                "run_hash": config.run_hash()}))
    assert sweep(out, "--objectives", "ei", "--seeds", "1", "--budget", "4") == 0
    assert "1 ran, 0 already finished" in capsys.readouterr().out
    good = read_result(fake)
    assert good is not None and good["metrics"]["rmse"]
    broken = {"partial.json": "{\"config\": ", "list.json": "[1, 2]",
              "no_metrics.json": json.dumps({k: v for k, v in good.items() if k != "metrics"}),
              "short_series.json": json.dumps({**good, "metrics": {**good["metrics"], "rmse": []}}),
              "bad_config.json": json.dumps({**good, "config": {**good["config"], "budget": -1}}),
              "bad_plan.json": json.dumps({**good, "plans": [{"via_points": []}]})}
    for name, text in broken.items():
        (out / name).write_text(text)
    assert main(["plot", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == len(broken) and all(line.startswith("rover-ipp plot: skipped ") for line in err)
    assert any("no_metrics.json: 'metrics' is missing" in line for line in err)
    assert any("bad_config.json: its config is not valid (budget must be" in line for line in err)
    assert "| EI | 1 |" in (out / "comparison.md").read_text()
    assert result_problem(good) is None


def test_one_sweep_per_folder_and_stale_locks_are_taken_over(tmp_path, capsys):
    """Case 5: a folder held by a live process is refused in one line; a dead holder's lock is
    stale and taken over."""
    out = tmp_path / "out"
    out.mkdir()
    with directory_lock(out):
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == os.getpid()
        assert sweep(out, "--objectives", "ei", "--seeds", "1", "--budget", "4") == 2
        err = capsys.readouterr().err
        assert err.startswith(f"rover-ipp: error: another rover-ipp (PID {os.getpid()} on ")
        assert err.count("\n") == 1 and not list(out.glob("*.json"))
        with pytest.raises(LockedError):
            with directory_lock(out):
                pass
    assert not (out / LOCK_NAME).exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    import socket

    (out / LOCK_NAME).write_text(json.dumps({"pid": int(dead.stdout), "host": socket.gethostname()}))
    assert sweep(out, "--objectives", "ei", "--seeds", "1", "--budget", "4") == 0
    assert run_names(out) == ["ei_de_kinematic_seed000"] and not (out / LOCK_NAME).exists()


def test_a_one_run_group_has_no_sem_rather_than_a_zero_one(tmp_path):
    out = tmp_path / "out"
    assert sweep(out, "--objectives", "mi", "--seeds", "1", "--budget", "4") == 0
    assert main(["plot", str(out)]) == 0
    row = next(line for line in (out / "comparison.md").read_text().splitlines() if line.startswith("| MI |"))
    assert "(one run)" in row and "± 0.000" not in row
    assert result_file(out, "mi_de_kinematic_seed000").exists()
