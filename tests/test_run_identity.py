"""A result is its configuration: run hashes, no overwrite across configurations, resume on
contents, one schema check, plot groups by configuration, one sweep per folder (issue 10)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from evaluation.cli import main
from evaluation.core.config import EpisodeConfig
from evaluation.runs.results_io import LOCK_NAME, LockedError, directory_lock, read_result, result_problem
from helpers import result_file, run_names, without_timings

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
        assert err.startswith(f"rover-ipp sweep: error: another rover-ipp (PID {os.getpid()} on ")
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


# ------------------------------------------------------------------------------------------
# worlds that fit their field, bounded settings, bounded memory (cases 6 and 8)
@pytest.mark.parametrize("domain", [[[0, 50], [0, 10]], [[100, 120], [0, 20]]], ids=["50x10", "offset"])
def test_a_mujoco_world_refuses_a_field_domain_its_terrain_cannot_hold(tmp_path, capsys, domain):
    field = tmp_path / "wide.json"
    centre = [domain[0][0] + 5, domain[1][0] + 6]
    field.write_text(json.dumps({"domain": domain, "bumps": [{"center": centre, "sigma": 2.5, "height": 1}]}))
    out = tmp_path / "out"
    assert main(["run", "--world", "mujoco", "--field", str(field), "--budget", "5", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rover-ipp run: error: the mujoco world's terrain (128 x 128 cells of 0.20 m) holds "
                          "field domains inside [[0.0, 20.0], [0.0, 20.0]] m")
    assert err.count("\n") == 1 and not out.exists()
    import rover_env
    from rover_env import load_field

    with pytest.raises(ValueError, match="holds field domains inside"):
        rover_env.load("explore", task_kwargs={"field": load_field(field)})
    # the kinematic world takes it
    assert main(["run", "--field", str(field), "--budget", "5", "--out", str(out)]) == 0


@pytest.mark.parametrize("args, message", [
    (["--horizon", "9"], "--horizon must be an integer from 1 to 8, got 9"),
    (["--num-initial", "10000"], "--num-initial must be an integer from 1 to 500, got 10000"),
])
def test_settings_past_their_bound_are_refused_in_one_line(tmp_path, capsys, args, message):
    assert main(["run", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_a_domain_smaller_than_delta_is_refused_and_a_huge_budget_warned_about(tmp_path, capsys):
    tiny = tmp_path / "tiny.json"
    tiny.write_text(json.dumps({"domain": [[0, 0.1], [0, 0.1]], "bumps": [{"center": [0, 0], "sigma": 1, "height": 1}]}))
    assert main(["run", "--field", str(tiny), "--out", str(tmp_path / "o")]) == 2
    assert "has a side shorter than the arc floor delta = 0.3 m" in capsys.readouterr().err
    config = EpisodeConfig(budget=1e9)
    assert config.warnings() == [
        "budget 1e+09 m is more than 50 diagonals of the field's domain (1414 m): the GP grows with every "
        "reading, so such a run may take hours"]
    assert EpisodeConfig().warnings() == []


def test_a_field_of_many_bumps_is_evaluated_in_bounded_memory(monkeypatch):
    import numpy as np

    import rover_env.fields as fields

    rng = np.random.default_rng(0)
    bumps = [{"center": c.tolist(), "sigma": 1.0, "height": 1.0} for c in rng.uniform(0, 20, (5000, 2))]
    # in a fresh process, its peak resident memory: unchunked, the 65536 standardisation points
    # x 5000 bumps would need 2.4 GiB a temporary (20,000 bumps: 10 GiB)
    script = ("import json, resource, sys; from rover_env.fields import gaussian_bumps_field; "
              "bumps = json.loads(sys.stdin.read()); peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; "
              "before = peak(); gaussian_bumps_field([[0, 20], [0, 20]], bumps); print(peak() - before)")
    done = subprocess.run([sys.executable, "-c", script], input=json.dumps(bumps), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-500:]
    assert int(done.stdout) / 1024 < 300, f"the field raised peak memory by {int(done.stdout) / 1024:.0f} MiB"
    # chunks give the unchunked values: 40 bumps in chunks of 3 points
    monkeypatch.setattr(fields, "CHUNK_ELEMENTS", 120)
    field = fields.gaussian_bumps_field([[0, 20], [0, 20]], bumps[:40])
    points = rng.uniform(0, 20, (11, 2))
    centres = np.array([b["center"] for b in bumps[:40]])
    direct = np.exp(-0.5 * ((points[:, None, :] - centres) ** 2).sum(-1)).sum(-1)
    np.testing.assert_allclose(field.raw(points), direct, rtol=1e-12)
    assert field.raw(points.reshape(11, 1, 2)).shape == (11, 1)


# ------------------------------------------------------------------------------------------
# case 9: messages that say what is wrong, and no silent conversions
def _bumps(**bump):
    return json.dumps({"domain": [[0, 20], [0, 20]], "bumps": [{"center": [5, 6], "sigma": 2.5, "height": 1, **bump}]})


FIELD_FILES = [
    ("height_string.json", _bumps(height="1"), "bump 0 must be {'center': [x, y], 'sigma': s > 0, 'height': h} "
                                               "with numbers (JSON numbers, not strings or booleans)"),
    ("height_bool.json", _bumps(height=True), "(JSON numbers, not strings or booleans)"),
    ("centre_strings.json", _bumps(center=["5", "6"]), "(JSON numbers, not strings or booleans)"),
    ("extra_bump_key.json", _bumps(width=3), "bump 0 must be exactly {'center': [x, y], 'sigma': s > 0, 'height': h}"),
    ("complex.npy", np.array([[1 + 1j, 2], [3, 4]]), "a grid must be a 2-D array of real numbers"),
    ("huge.npy", np.array([[1e300, -1e300], [1e300, 0.0]]), "its values are too large to standardise"),
    ("near_constant.npy", 3.0 + 1e-15 * np.random.default_rng(0).normal(size=(8, 8)), "is constant over its domain"),
]


@pytest.mark.parametrize("name, content, message", FIELD_FILES, ids=[f[0] for f in FIELD_FILES])
def test_field_files_are_checked_strictly_with_one_line_saying_why(tmp_path, capsys, name, content, message):
    path = tmp_path / name
    np.save(path, content) if name.endswith(".npy") else path.write_text(content)
    assert main(["run", "--field", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "}}" not in err and not (tmp_path / "o").exists()


def test_a_field_path_that_is_a_directory_says_so(tmp_path, capsys):
    folder = tmp_path / "fields.json"
    folder.mkdir()
    assert main(["run", "--field", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert f"field {folder}: is a directory, not a file" in capsys.readouterr().err


@pytest.mark.parametrize("heights, why", [
    (np.zeros((64, 64)), "its shape is (64, 64)"),
    (np.full((128, 128), np.nan), "it holds NaN or infinite heights"),
    (np.full((128, 128), 3.0), "its heights span [3, 3] m"),
    (np.zeros((128, 128), dtype=complex), "its dtype is complex128, not real numbers"),
], ids=["shape", "nan", "range", "complex"])
def test_terrain_errors_say_which_check_failed(tmp_path, capsys, heights, why):
    path = tmp_path / "ground.npy"
    np.save(path, heights)
    assert main(["run", "--world", "mujoco", "--terrain", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"terrain {path}: {why}; expected 'procedural', 'craters', 'flat' or a .npy file" in err


# ------------------------------------------------------------------------------------------
# case 10: the smaller faults
def test_a_negative_start_coordinate_works_with_a_space(tmp_path):
    assert main(["run", "--field", str(_wide_field(tmp_path)), "--start", "-1,5", "--budget", "3",
                 "--out", str(tmp_path / "o")]) == 0
    result = json.loads(next((tmp_path / "o").glob("*.json")).read_text())
    assert result["config"]["start"] == [-1.0, 5.0] and result["executed_path"][0] == [-1.0, 5.0]


def _wide_field(tmp_path):
    path = tmp_path / "around_zero.json"
    path.write_text(json.dumps({"domain": [[-10, 10], [-10, 10]], "bumps": [{"center": [0, 0], "sigma": 3, "height": 1}]}))
    return path


def test_an_empty_output_directory_and_a_budget_below_delta_are_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--out", ""]) == 2
    assert "the output directory must be a path, not empty" in capsys.readouterr().err
    assert main(["run", "--budget", "0.2", "--out", "o"]) == 2
    assert "budget 0.2 m is shorter than the arc floor delta = 0.3 m" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_fixed_noise_below_the_floor_is_said_not_silently_clamped():
    from planners.gp_fit import fit_gp

    rng = np.random.default_rng(3)
    x = rng.uniform(0, 20, (20, 2))
    y = 100.0 * np.sin(x[:, 0] / 4.0)  # std about 70: sigma_n = 0.3 is 2e-5 in standardised units
    fit = fit_gp(np.array([[0, 20], [0, 20]]), x, y, fixed_noise_variance=0.09)
    assert fit.posterior.hyperparameters.noise_variance == pytest.approx(1e-4, rel=1e-12)
    assert "noise variance at 0.0001 (the fixed sensor noise, clamped up)" in fit.at_bounds
    assert not any("clamped" in b for b in fit_gp(np.array([[0, 20], [0, 20]]), x, y / 100.0,
                                                      fixed_noise_variance=0.09).at_bounds)


def test_a_video_path_that_is_a_directory_is_refused_before_the_episode(tmp_path, capsys):
    folder = tmp_path / "film.mp4"
    folder.mkdir()
    assert main(["run", "--world", "mujoco", "--video", str(folder), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"video output {folder} is a directory; give a file path" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_compare_planners_resumes_its_replays_by_hash_and_redoes_a_broken_one(tmp_path, capsys):
    out = tmp_path / "c"
    args = ["compare-planners", "--objectives", "ei", "--seeds", "1", "--budget", "4", "--casadi-starts", "2",
            "--out", str(out)]
    assert main(args) == 0
    (replay,) = out.glob("replay_ei_seed000_*.json")
    first = replay.read_bytes()
    data = json.loads(first)
    assert data["starts"] == 2 and data["cycles"] and len(data["run_hash"]) == 64
    assert main(args) == 0 and replay.read_bytes() == first  # resumed, not redone
    replay.write_text(json.dumps({**data, "cycles": [{"de": {}}]}))
    assert main(args) == 0
    redone = json.loads(replay.read_text())["cycles"]
    assert without_timings(redone) == without_timings(data["cycles"])  # redone: the same cycles
    assert main([*args[:-4], "--casadi-starts", "3", "--out", str(out)]) == 0
    assert len(list(out.glob("replay_ei_seed000_*.json"))) == 2  # another number of starts: another replay
