"""Failures are failures, and long work says so (issue 26, items 5, 6 and 7).

A video that cannot be written whole is an error, and no video is left without its results; a
plug-in objective's output is checked once per episode; a field is built once per run; long
silent phases say what they do; field files are checked more strictly. The CLI runs as a real
subprocess, the failures are real ones (a file size limit, a broken plug-in, a bad file)."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import installed_plugin

ROOT = Path(__file__).resolve().parents[1]


def rover_ipp(*args, file_size_limit: int | None = None, env: dict | None = None, timeout: float = 300):
    """Run the CLI; with ``file_size_limit`` (bytes) every file it (and its ffmpeg) writes
    stops growing there: EFBIG, as on a full disk (SIGXFSZ ignored, so the write fails instead
    of killing the writer; ffmpeg, started with the default signal handling, is killed by it)."""

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))

    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "evaluation.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout,
                          preexec_fn=limited if file_size_limit else None)


def one_error_line(done) -> str:
    """The one line of a refusal, without its ``rover-ipp ...: error:`` prefix."""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "Traceback" not in done.stderr
    prefix, _, message = lines[0].partition("error: ")
    assert prefix.startswith("rover-ipp"), lines[0]
    return message


# ------------------------------------------------------------------------------------------
# 1. a video that fails is a failure
FILMED = ["run", "--world", "mujoco", "--no-progress"]


def test_a_video_that_cannot_be_written_whole_is_an_error_and_leaves_no_file(tmp_path):
    out = tmp_path / "out"
    video = out / "clip.mp4"
    # 128 x 96 from the chase camera every 6 periods over 4 m: about 100 frames, 100 kB; the
    # results JSON, 11 kB
    done = rover_ipp(*FILMED, "--budget", "4", "--video", video, "--video-size", "128x96", "--timelapse", "6",
                     "--out", out, file_size_limit=20_000)
    message = one_error_line(done)
    assert done.returncode == 2  # as any other output that cannot be written (OutputError)
    assert message.startswith(f"the video {video} could not be written after ")  # was: exit 0, "video -> ..."
    assert "file size limit" in message and "no results were written" in message
    assert "video ->" not in done.stdout
    assert sorted(p.name for p in out.iterdir()) == [".rover-ipp.lock"] or not list(out.iterdir())
    assert not list(out.rglob("*.mp4")) and not list(out.rglob("*.json"))  # was: a truncated clip.mp4
    # without the limit the same run publishes its video, records it, and leaves no hidden file
    done = rover_ipp(*FILMED, "--budget", "3", "--video", video, "--video-size", "64x64", "--timelapse", "1000",
                     "--out", out)
    assert done.returncode == 0, done.stderr
    result_path = next(out.glob("*.json"))
    result = json.loads(result_path.read_text())
    assert result["video"]["path"] == str(video) and video.read_bytes()[4:8] == b"ftyp"
    assert f"video -> {video} ({result['video']['frames']} frames)" in done.stdout
    assert sorted(p.name for p in out.iterdir() if p.name != ".rover-ipp.lock") == sorted(
        [video.name, result_path.name])  # no partial or unpublished file


def test_a_video_is_not_left_behind_when_its_results_cannot_be_written(tmp_path):
    out = tmp_path / "out"
    video = out / "clip.mp4"
    # a 3-frame 64 x 64 film is about 3 kB and fits under the limit; the results JSON (8 kB) does not
    done = rover_ipp(*FILMED, "--budget", "3", "--video", video, "--video-size", "64x64", "--timelapse", "1000",
                     "--camera", "top_down", "--out", out, file_size_limit=5_000)
    message = one_error_line(done)
    assert done.returncode == 2 and message.startswith("cannot write ") and ".json" in message
    assert not list(out.rglob("*.mp4"))  # was: clip.mp4, a video of a run that has no results
    assert not list(out.rglob("*.png"))



# ------------------------------------------------------------------------------------------
# 2. a plug-in objective's output is checked once per episode
BAD_OBJECTIVES = '''
"""Plug-in objectives that break the contract: one value per point, finite."""

import numpy as np


class Undefined:
    def __call__(self, mean, variance, state):
        return np.full(np.shape(mean), np.nan)


class Short:
    def __call__(self, mean, variance, state):
        return np.zeros(3)


class Once:
    """Right at first, NaN from the second call on: the check is once per episode, not per call."""

    def __init__(self):
        self.calls = 0

    def __call__(self, mean, variance, state):
        self.calls += 1
        return -np.asarray(variance) if self.calls == 1 else np.full(np.shape(mean), np.nan)
'''


@pytest.fixture(scope="module")
def bad_objectives(tmp_path_factory):
    site = installed_plugin(tmp_path_factory.mktemp("site"), "rover_ipp_bad_objectives", BAD_OBJECTIVES,
                            "rover-ipp-bad-objectives", "1.0",
                            "[rover_ipp.objectives]\nundefined = rover_ipp_bad_objectives:Undefined\n"
                            "short = rover_ipp_bad_objectives:Short\nonce = rover_ipp_bad_objectives:Once\n")
    return {"PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}


def refused_objective(env, tmp_path, objective: str, message: str) -> None:
    out = tmp_path / objective
    done = rover_ipp("run", "--objective", objective, "--budget", "5", "--no-progress", "--out", out, env=env)
    assert done.returncode == 2, done.stderr  # was: 0, "completed", every plan a fallback
    line = one_error_line(done)
    assert line.startswith(message) and line.endswith("it must return one finite value per point "
                                                      "(an array of the mean's shape)")
    assert not out.exists() or not list(out.glob("*.json"))


def test_a_plugin_objective_that_returns_nan_is_one_line_naming_it(bad_objectives, tmp_path):
    refused_objective(bad_objectives, tmp_path, "undefined", "objective 'undefined' returned ")


def test_a_plugin_objective_of_the_wrong_shape_is_one_line_and_the_check_is_once(bad_objectives, tmp_path):
    refused_objective(bad_objectives, tmp_path, "short", "objective 'short' returned shape (3,) for ")
    done = rover_ipp("run", "--objective", "once", "--budget", "3", "--no-progress", "--out", tmp_path / "once",
                     env=bad_objectives)
    assert done.returncode == 0, done.stderr  # later calls are not checked: the check costs nothing per cycle


def test_an_output_check_names_the_objective_and_the_shapes():
    import numpy as np

    from planners.objectives import OutputCheck
    from planners.registry import ComponentError

    with pytest.raises(ComponentError, match=r"^objective 'mine' returned shape \(3,\) for 10 points \(mean and "
                                             r"variance of shape \(2, 5\)\); it must return one finite value"):
        OutputCheck("mine").check(np.zeros(3), (2, 5))
    with pytest.raises(ComponentError, match=r"^objective 'mine' returned 1 non-finite values \(NaN or infinite\) "
                                             r"for 10 points"):
        scores = np.zeros((2, 5))
        scores[1, 4] = np.nan
        OutputCheck("mine").check(scores, (2, 5))
    check = OutputCheck("mine")
    check.check(np.zeros((2, 5)), (2, 5))
    assert check.check(np.zeros(3), (2, 5)).shape == (3,)  # checked once: later outputs pass unread


# ------------------------------------------------------------------------------------------
# 3. a field built once per run
def bump_file(path: Path, bumps: int) -> Path:
    import numpy as np

    centres = np.random.default_rng(0).uniform(0.0, 20.0, (bumps, 2))
    path.write_text(json.dumps({"domain": [[0, 20], [0, 20]], "bumps": [
        {"center": [float(x), float(y)], "sigma": 1.5, "height": 1.0} for x, y in centres]}))
    return path


def test_checking_warning_and_running_share_one_field_object(tmp_path, monkeypatch):
    from evaluation.core.components import build_field
    from evaluation.core.config import EpisodeConfig
    from evaluation.core import mission
    from rover_env.fields import default_field, load_field

    path = bump_file(tmp_path / "field.json", 3)
    config = EpisodeConfig(field=str(path), budget=3.0).validate_with_field()
    config.warnings()
    field = build_field(config.field)
    assert load_field(path) is field  # was: a new build (a standardisation) every time
    assert build_field("default") is default_field() is default_field()

    seen, make_world = [], mission.make_world

    def seen_world(config, field, seed, starts=None):  # the mission's world and metrics get that very field
        seen.append(field)
        return make_world(config, field, seed, starts)

    monkeypatch.setattr(mission, "make_world", seen_world)
    mission.Mission(config).run()
    assert seen == [field] and seen[0] is field
    text = path.read_text()
    path.write_text(text.replace("1.5", "2.5"))  # an edited file is built again
    assert load_field(path) is not field and load_field(path).raw(field.domain.mean(axis=1)[None]) != \
        field.raw(field.domain.mean(axis=1)[None])


def test_a_run_on_a_large_field_builds_it_once_and_says_so_first(tmp_path):
    path = bump_file(tmp_path / "big.json", 250)
    done = rover_ipp("run", "--field", path, "--budget", "2", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    notices = [line for line in done.stderr.replace("\r", "\n").splitlines() if line.startswith("building field")]
    assert notices == [f"building field {path} (250 bumps)..."]  # once, not three times (nor silence)
    quiet = rover_ipp("run", "--field", path, "--budget", "2", "--no-progress", "--out", tmp_path / "quiet")
    assert quiet.returncode == 0 and "building field" not in quiet.stderr


# ------------------------------------------------------------------------------------------
# 4. progress before and during long work
def on_a_terminal(*args, timeout: float = 120) -> tuple[int, str]:
    """Run the CLI with its stderr on a pseudo-terminal (as at a shell); its exit status and
    what the terminal received."""
    import pty

    controller, terminal = pty.openpty()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "evaluation.cli", *map(str, args)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=terminal)
    os.close(terminal)
    received = b""
    while True:  # until the child closes the terminal (it exited)
        try:
            chunk = os.read(controller, 4096)
        except OSError:  # EIO: no writer left
            break
        if not chunk:
            break
        received += chunk
    os.close(controller)
    return proc.wait(timeout=timeout), received.decode()


def test_a_large_sweep_says_on_the_terminal_that_it_checks_its_runs_then_erases_it(tmp_path):
    # a start outside the field is found by the check of each run (with its field): after the notice
    args = ("sweep", "--objectives", "aefe,efe", "--seeds", "60", "--budget", "2", "--start", "30,30")
    status, shown = on_a_terminal(*args, "--out", tmp_path / "a")
    notice = "sweep: checking the settings of about 120 runs..."
    assert status == 2
    assert shown.startswith(notice + "\r" + " " * len(notice) + "\r")  # was: nothing while it checked
    assert shown.count("\n") == 1 and "outside the field's domain" in shown  # the refusal: still one line
    for quiet in (["--no-progress"], ["--seeds", "10"]):  # asked for no progress; a check of a blink
        status, shown = on_a_terminal(*args, *quiet, "--out", tmp_path / "b")
        assert status == 2 and "checking" not in shown
    piped = rover_ipp(*args, "--out", tmp_path / "c")  # not a terminal (a log): no status line
    assert piped.returncode == 2 and "outside the field's domain" in one_error_line(piped)


def test_bench_shows_a_bar_on_stderr_and_keeps_stdout_json(tmp_path):
    done = rover_ipp("bench", "--only", "fantasy_matmul")
    assert done.returncode == 0, done.stderr
    assert "fantasy_matmul" in json.loads(done.stdout)  # stdout is the JSON alone
    assert "bench: 100%" in done.stderr and "1/1" in done.stderr  # was: nothing while it ran
    quiet = rover_ipp("bench", "--only", "fantasy_matmul", "--no-progress")
    assert quiet.returncode == 0 and quiet.stderr == "" and "fantasy_matmul" in json.loads(quiet.stdout)


def test_compare_planners_shows_a_bar_over_its_replays(tmp_path):
    done = rover_ipp("compare-planners", "--objectives", "aefe", "--seeds", "1", "--budget", "2",
                     "--out", tmp_path / "cmp")
    assert done.returncode == 0, done.stderr
    assert "compare-planners: 100%" in done.stderr and "1/1" in done.stderr
    assert done.stdout.startswith("replay_aefe_seed000_") and "| planner |" in done.stdout


# ------------------------------------------------------------------------------------------
# 5. field files: numbers, unique keys, real .npy files
@pytest.mark.parametrize("name, text, message", [
    ("strings.json", '{"domain": [["0", "20"], ["0", "20"]], "bumps": [{"center": [5, 5], "sigma": 2, "height": 1}]}',
     "'domain' must be [[x_min, x_max], [y_min, y_max]] of finite numbers (JSON numbers, not strings"),
    ("twice.json", '{"domain": [[0, 20], [0, 20]], "bumps": [{"center": [5, 5], "sigma": 2, "height": 1}], '
                   '"domain": [[0, 10], [0, 10]]}', "the key 'domain' is given twice in one object"),
    ("nested.json", '{"domain": [[0, 20], [0, 20]], "bumps": [{"center": [5, 5], "sigma": 2, "sigma": 3, '
                    '"height": 1}]}', "the key 'sigma' is given twice in one object"),
    ("text.npy", "0 1\n2 3\n", "is not a NumPy .npy file"),
])
def test_field_files_are_checked_strictly_in_one_line(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    done = rover_ipp("run", "--field", path, "--budget", "2", "--no-progress", "--out", tmp_path / "out")
    assert done.returncode == 2  # was: 0 for the first three, "pickled data" for the text .npy
    line = one_error_line(done)
    assert message in line and str(path) in line
    assert "pickled" not in line
