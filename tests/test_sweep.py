"""Sweeps: resumable, atomic, every run exactly once, the same results as a direct run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
from evaluation.runs.results_io import TEMP_MARKER, read_result
from evaluation.runs.sweep import run_sweep
from tests.helpers import (kill_the_worker_always, kill_the_worker_on_a_killer_field, kill_the_worker_on_seed_zero,
                           result_file, run_names,
                           without_hash, without_timings)

ROOT = Path(__file__).resolve().parents[1]
OBJECTIVES, SEEDS, BUDGET = ("aefe", "ucb", "coverage"), 4, 25.0


def expected_names():
    return sorted(f"{o}_kinematic_seed{s:03d}" if o == "coverage" else f"{o}_de_kinematic_seed{s:03d}"
                  for o in OBJECTIVES for s in range(SEEDS))


def sweep_command(out):
    return [sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", ",".join(OBJECTIVES),
            "--seeds", str(SEEDS), "--budget", str(BUDGET), "--workers", "2", "--no-progress",
            "--out", str(out)]


@pytest.mark.slow
def test_killed_sweep_resumes_with_every_run_exactly_once(tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.Popen(sweep_command(out), cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len([p for p in out.glob("*.json") if TEMP_MARKER not in p.name]) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-run
    proc.wait()
    before = {p.name: p.read_bytes() for p in out.glob("*.json") if TEMP_MARKER not in p.name}
    assert 2 <= len(before) < len(expected_names()), "the kill should land mid-sweep"
    assert all(read_result(out / name) is not None for name in before), "a finished file is whole"

    rerun = subprocess.run(sweep_command(out), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(before)} already finished" in rerun.stdout
    names = {p.name for p in out.iterdir()}
    assert sorted(without_hash(Path(n).stem) for n in names) == expected_names()  # once each, no temp or lock files
    for name, data in before.items():
        assert (out / name).read_bytes() == data  # finished runs were not redone or touched
    for name in names:
        result = read_result(out / name)
        assert result["status"] == "completed" and result["path_length"] <= BUDGET


def test_sweep_result_equals_a_direct_run_and_a_rerun_runs_nothing(tmp_path):
    configs = [EpisodeConfig(objective="aefe", seed=s, budget=15.0) for s in (0, 1)]
    summary = run_sweep(configs, tmp_path, workers=2, show_progress=False)
    assert summary.ran == sorted(c.run_name for c in configs) and not summary.failed
    direct = run_episode(configs[1])
    swept = json.loads(result_file(tmp_path, configs[1].run_name).read_text())
    assert without_timings(swept) == without_timings(json.loads(json.dumps(direct)))
    again = run_sweep(configs, tmp_path, workers=2, show_progress=False)
    assert again.ran == [] and sorted(again.skipped) == sorted(c.run_name for c in configs)


def test_a_result_with_another_config_is_rerun_not_trusted(tmp_path):
    config = EpisodeConfig(objective="coverage", seed=0, budget=10.0)
    stale = run_episode(EpisodeConfig(objective="coverage", seed=0, budget=12.0))
    own_file = tmp_path / f"{config.result_name()}.json"
    own_file.write_text(json.dumps(stale))  # another config's result under this run's name
    (tmp_path / f"{config.result_name()}.json{TEMP_MARKER}123").write_text("{partial")
    summary = run_sweep([config], tmp_path, workers=1, show_progress=False)
    assert summary.ran == [config.run_name]
    assert read_result(own_file)["config"]["budget"] == 10.0
    assert not list(tmp_path.glob(f"*{TEMP_MARKER}*"))


# --------------------------------------------------------------------------------------------
# executors, lost workers, failing runs, unreachable schedulers, full disks
def child_workers(parent: int) -> list[int]:
    """PIDs of the spawned pool workers of process ``parent`` (not its resource tracker)."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and b"spawn_main" in cmdline:
            pids.append(int(stat.parent.name))
    return pids


def finished_files(out):
    return [p for p in out.glob("*.json") if TEMP_MARKER not in p.name]


def mixed_configs():
    """Kinematic and MuJoCo runs, long enough that a kill lands mid-run, and a team's mission in
    each world."""
    return ([EpisodeConfig(objective=o, seed=s, budget=60.0) for o in ("aefe", "ei") for s in (0, 1)]
            + [EpisodeConfig(objective="aefe", world="mujoco", seed=s, budget=10.0) for s in (0, 1)]
            + [EpisodeConfig(objective="mi", rovers=3, seed=0, budget=20.0),
               EpisodeConfig(objective="mi", world="mujoco", rovers=2, seed=0, budget=6.0)])


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    summary = run_sweep(mixed_configs(), out, workers=2, show_progress=False)
    assert not summary.failed and len(summary.ran) == 8
    return {p.name: without_timings(json.loads(p.read_text())) for p in finished_files(out)}


@pytest.mark.slow
def test_a_killed_worker_process_costs_a_rerun_not_a_run(tmp_path):
    out = tmp_path / "sweep"
    command = [*sweep_command(out)]
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not finished_files(out):
        time.sleep(0.02)
    victims = child_workers(proc.pid)
    assert victims, "the sweep should be running its workers"
    os.kill(victims[0], signal.SIGKILL)  # one worker, mid-run; the sweep itself lives on
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert "rerun after their worker died" in stdout
    assert sorted(without_hash(Path(n).stem) for n in (p.name for p in out.iterdir())) == expected_names()
    direct = run_episode(EpisodeConfig(objective="ucb", seed=2, budget=BUDGET))
    swept = json.loads(result_file(out, "ucb_de_kinematic_seed002").read_text())
    assert without_timings(swept) == without_timings(json.loads(json.dumps(direct)))


@pytest.mark.slow
def test_a_run_that_kills_its_worker_every_time_fails_alone(tmp_path):
    configs = [EpisodeConfig(objective="ei", seed=s, budget=10.0) for s in range(5)]
    summary = run_sweep(configs, tmp_path, workers=2, show_progress=False,
                        task=kill_the_worker_on_seed_zero)
    culprit = configs[0].result_name()
    assert summary.failed == {culprit: "its worker process died each of the 3 times it ran alone"}
    assert summary.ran == sorted(c.run_name for c in configs[1:])
    assert summary.rerun_after_worker_died >= 3  # the culprit twice more alone, and maybe a neighbour
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{c.result_name()}.json" for c in configs[1:])
    direct = run_episode(configs[3])
    assert without_timings(json.loads(result_file(tmp_path, configs[3].run_name).read_text())) == \
        without_timings(json.loads(json.dumps(direct)))


@pytest.mark.slow
def test_runs_sharing_a_run_name_are_told_apart_when_a_worker_dies(tmp_path):
    """Runs on two field files share a run name; the one whose worker dies is the one reported,
    by its result name, and the other is written."""
    bumps = {"domain": [[0, 20], [0, 20]], "bumps": [{"center": [5, 5], "sigma": 3.0, "height": 1.0}]}
    for name in ("good.json", "killer.json"):
        (tmp_path / name).write_text(json.dumps(bumps))
    good, killer = (EpisodeConfig(objective="ei", seed=0, budget=8.0, field=str(tmp_path / n))
                    for n in ("good.json", "killer.json"))
    assert good.run_name == killer.run_name
    out = tmp_path / "out"
    summary = run_sweep([killer, good], out, workers=2, show_progress=False, task=kill_the_worker_on_a_killer_field)
    assert summary.failed == {killer.result_name(): "its worker process died each of the 3 times it ran alone"}
    assert [p.name for p in out.glob("*.json")] == [f"{good.result_name()}.json"]


POOL_PASS = """
import multiprocessing
from evaluation.core.config import EpisodeConfig
from evaluation.runs import sweep
from tests.helpers import seed_back

class Tally:  # what a pool pass tells its collector, kept
    def __init__(self):
        self.seeds, self.failures = [], []
    def finished(self, config, result):
        self.seeds.append(result["seed"])
    def fail(self, config, message):
        self.failures.append(message)

if __name__ == "__main__":
    tally = Tally()
    configs = [EpisodeConfig(objective="ei", seed=s) for s in range(3000)]
    lost = sweep._pool_pass(configs, 2, tally, multiprocessing.get_context("spawn"), seed_back)
    print(lost == ([], []), tally.failures == [], sorted(tally.seeds) == list(range(3000)))
"""


@pytest.mark.slow
def test_a_pool_pass_of_thousands_of_runs_never_waits_on_its_bookkeeping(tmp_path):
    """3,000 runs through one pool finish: the started-run bookkeeping keeps up (a queue of
    names read only at the end filled its pipe after about 1,400 runs, and every worker then
    blocked for ever; in a process of its own, so that a hang fails the test)."""
    script = tmp_path / "pool_pass.py"
    script.write_text(POOL_PASS)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=240,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.stdout.split() == ["True", "True", "True"], done.stderr[-2000:]


@pytest.mark.slow
def test_workers_that_always_die_end_the_sweep_with_every_run_failed(tmp_path):
    configs = [EpisodeConfig(objective="ei", seed=s, budget=5.0) for s in range(3)]
    summary = run_sweep(configs, tmp_path, workers=2, show_progress=False, task=kill_the_worker_always)
    assert summary.ran == [] and sorted(summary.failed) == sorted(c.result_name() for c in configs)
    assert set(summary.failed.values()) <= {"its worker process died each of the 3 times it ran alone",
                                             "the worker processes died before they could start a run"}
    assert not list(tmp_path.glob("*.json"))


def test_a_sweep_refuses_the_same_run_twice(tmp_path):
    config = EpisodeConfig(objective="ei", seed=0, budget=5.0)
    with pytest.raises(ValueError, match="given more than once: ei_de_kinematic_seed000"):
        run_sweep([config, config], tmp_path, show_progress=False)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_local_executors_results(tmp_path, local_sweep):
    summary = run_sweep(mixed_configs(), tmp_path, workers=2, show_progress=False, executor="dask")
    assert not summary.failed and len(summary.ran) == 8
    dask_results = {p.name: without_timings(json.loads(p.read_text())) for p in finished_files(tmp_path)}
    assert dask_results == local_sweep
    again = run_sweep(mixed_configs(), tmp_path, workers=2, show_progress=False, executor="dask")
    assert again.ran == [] and len(again.skipped) == 8  # resumes: nothing to do


@pytest.mark.slow
def test_an_existing_dask_cluster_reruns_the_runs_of_a_killed_worker(tmp_path, local_sweep):
    import threading

    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        before = client.run(os.getpid)
        killed = []

        def kill_a_busy_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not finished_files(tmp_path):
                time.sleep(0.02)
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                os.kill(before[busy[0]], signal.SIGKILL)
                killed.append(busy[0])

        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        summary = run_sweep(mixed_configs(), tmp_path, show_progress=False, executor="dask",
                            scheduler=cluster.scheduler_address)
        killer.join()
        assert killed, "a worker should have been busy when the first result arrived"
        assert set(client.run(os.getpid).values()) != set(before.values())  # one was restarted
    assert not summary.failed and len(summary.ran) == 8
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(local_sweep)  # exactly once each
    assert {p.name: without_timings(json.loads(p.read_text())) for p in finished_files(tmp_path)} == local_sweep


def tilted_terrain(path, degrees=70.0):
    """Ground rising across the rover's start at ``degrees``: it rolls over at once."""
    from rover_env.terrain import ELEVATION_RANGE, GRID, grid_axes

    _, ys = grid_axes()
    profile = np.clip((ys - 9.2) * np.tan(np.radians(degrees)), 0.0, ELEVATION_RANGE)
    np.save(path, np.repeat(profile[:, None], GRID, axis=1))
    return str(path)


@pytest.mark.slow
def test_runs_that_fail_or_flip_mid_sweep_leave_the_others_intact(tmp_path):
    out = tmp_path / "out"
    good = [EpisodeConfig(objective="ei", seed=s, budget=15.0) for s in (0, 1)]
    run_sweep(good[:1], out, workers=1, show_progress=False)
    first = result_file(out, good[0].run_name).read_bytes()
    missing = EpisodeConfig(objective="mi", seed=0, budget=15.0, field=str(tmp_path / "gone.json"))
    flipping = EpisodeConfig(objective="aefe", world="mujoco", seed=0, budget=10.0,
                             terrain=tilted_terrain(tmp_path / "tilted.npy"))
    summary = run_sweep([*good, missing, flipping], out, workers=2, show_progress=False)
    assert summary.skipped == [good[0].run_name]
    assert summary.failed == {missing.run_name: f"FieldError: field {tmp_path / 'gone.json'}: no such file"}
    assert list(summary.ended_early) == [flipping.result_name()]
    assert summary.ended_early[flipping.result_name()].startswith("flipped: the rover rolled over")
    assert result_file(out, good[0].run_name).read_bytes() == first
    flipped = read_result(result_file(out, flipping.run_name))
    assert flipped["status"].startswith("flipped") and flipped["plans"][-1]["step_status"] == "flipped"
    assert flipped["path_length"] < flipping.budget
    assert read_result(result_file(out, good[1].run_name))["status"] == "completed"
    assert run_names(out) == sorted(c.run_name for c in (*good, flipping))
    assert not list(out.glob(f"*{TEMP_MARKER}*"))


def test_an_unreachable_scheduler_is_one_line_exit_2_and_keeps_results(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.json").write_text('{"config": {}, "status": "completed", "metrics": {}}')
    command = [sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", "aefe", "--seeds", "1",
               "--budget", "5", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9",
               "--no-progress", "--out", str(out)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.startswith("rover-ipp sweep: error: cannot reach the Dask scheduler at tcp://127.0.0.1:9")
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert [p.name for p in out.iterdir()] == ["keep.json"]


FULL_DISK_SCRIPT = r"""
set -u
mount -t tmpfs -o size=48k tmpfs "$DISK" || exit 97
cp "$SEED_RESULT" "$DISK/"
"$PYTHON" -m evaluation.cli sweep --objectives ei --seeds 4 --budget 15 --workers 1 --no-progress --out "$DISK" \
    >"$LOGS/stdout" 2>"$LOGS/stderr"
echo $? >"$LOGS/rc"
cp -a "$DISK/." "$AFTER/"
"""


@pytest.mark.slow
def test_a_full_disk_stops_the_sweep_with_one_line_and_corrupts_nothing(tmp_path):
    import shutil

    if shutil.which("unshare") is None:
        pytest.skip("needs util-linux unshare to mount a small tmpfs")
    seed_dir = tmp_path / "seed"
    config = EpisodeConfig(objective="ei", seed=0, budget=15.0)
    run_sweep([config], seed_dir, workers=1, show_progress=False)
    seed_result = result_file(seed_dir, config.run_name)
    paths = {name: tmp_path / name for name in ("disk", "logs", "after")}
    for path in paths.values():
        path.mkdir()
    env = {**os.environ, "DISK": str(paths["disk"]), "LOGS": str(paths["logs"]),
           "AFTER": str(paths["after"]), "SEED_RESULT": str(seed_result), "PYTHON": sys.executable}
    done = subprocess.run(["unshare", "-Urm", "bash", "-c", FULL_DISK_SCRIPT], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    if done.returncode == 97 or not (paths["logs"] / "rc").exists():
        pytest.skip(f"cannot mount a tmpfs in a user namespace here: {done.stderr.strip()[:200]}")
    stderr = (paths["logs"] / "stderr").read_text()
    assert (paths["logs"] / "rc").read_text().strip() == "2", stderr
    assert stderr.startswith("rover-ipp sweep: error: cannot write ") and "No space left on device" in stderr
    assert "intact" in stderr and "rerun to resume" in stderr
    assert stderr.count("\n") == 1 and "Traceback" not in stderr
    after = paths["after"]
    assert (after / seed_result.name).read_bytes() == seed_result.read_bytes()
    assert not list(after.glob(f"*{TEMP_MARKER}*"))
    names = sorted(p.name for p in after.iterdir())
    assert 1 <= len(names) < 4 and seed_result.name in names
    for name in names:  # whatever is there is a whole result
        assert read_result(after / name)["status"] == "completed"


def descendants(root: int) -> set[int]:
    """PIDs of every live process below ``root`` (by parent links in /proc), and of every
    process that was below it and now hangs under PID 1 with the same session."""
    table = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            table[int(stat.parent.name)] = (int(fields[1]), int(fields[3]), fields[0])
        except (OSError, ValueError, IndexError):
            continue
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, (ppid, _, state) in table.items() if ppid in frontier and state != "Z"}
        found |= frontier
    return found


def orphans_of_session(session: int) -> set[int]:
    """Live processes of session ``session`` (a sweep started with start_new_session)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, ValueError, IndexError):
            continue
        if int(fields[3]) == session and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def wait_until(condition, seconds: float, every: float = 0.05) -> bool:
    """Poll ``condition()`` until it holds or ``seconds`` pass; whether it held."""
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(every)
    return True


ORPHAN_DEADLINE_S = 5.0  # a process of a killed sweep still alive this long after the kill fails the test


def assert_no_orphans(session: int) -> None:
    """Within :data:`ORPHAN_DEADLINE_S` no process of ``session`` is left (the stragglers are
    killed, so they do not load the next test, and reported)."""
    wait_until(lambda: not orphans_of_session(session), ORPHAN_DEADLINE_S)
    left = {pid: (Path(f"/proc/{pid}/cmdline").read_bytes()[:120] if Path(f"/proc/{pid}").exists() else b"")
            for pid in orphans_of_session(session)}
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"{len(left)} processes outlived the sweep by {ORPHAN_DEADLINE_S:.0f} s: {left}"


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.5, 1.0, 2.0, 5.0])
@pytest.mark.parametrize("executor", ["local", "dask"])
def test_no_worker_outlives_a_sweep_killed_by_sigkill(tmp_path, executor, delay):
    """Case 7: kill -9 of the sweep's process alone, ``delay`` seconds after its start (while it
    imports, starts its workers, or runs them: a 200 m UCB run takes 15 s or more); its workers,
    nannies and the resource tracker are gone within a few seconds, on a busy machine too."""
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", "ucb", "--seeds", "4",
               "--budget", "200", "--workers", "2", "--no-progress", "--out", str(out), "--executor", executor]
    proc = subprocess.Popen(command, cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay)  # the moment of the kill, not a wait for a state
    os.kill(proc.pid, signal.SIGKILL)  # the sweep's process only; its workers are left to themselves
    proc.wait()
    assert_no_orphans(proc.pid)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["sweep", "sweep-dask", "run"])
def test_ctrl_c_stops_at_once_keeps_what_is_finished_and_says_what_it_kept(tmp_path, command):
    """Case 10: Ctrl-C once the command is at work (its workers up, or the run's lock taken)
    ends it long before a 200 m UCB run (15 s or more) could finish."""
    out = tmp_path / "out"
    args = (["run", "--objective", "ucb"] if command == "run" else
            ["sweep", "--objectives", "ucb", "--seeds", "4", "--workers", "2",
             "--executor", "dask" if command == "sweep-dask" else "local"])
    proc = subprocess.Popen([sys.executable, "-m", "evaluation.cli", *args, "--budget", "200", "--no-progress",
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    at_work = ((lambda: (out / ".rover-ipp.lock").exists()) if command == "run" else
               (lambda: len(descendants(proc.pid)) >= 3))  # two workers and the resource tracker or a nanny
    assert wait_until(at_work, 120), "the command should be at work"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    kept = "the run wrote no results" if command == "run" else "finished results are kept, rerun to resume"
    # the command's own last word; a Dask worker killed mid-start may add its own line after it
    assert [line for line in stderr.splitlines() if line.startswith("rover-ipp: interrupted")] == [
        f"rover-ipp: interrupted; {kept}"]
    assert "Traceback" not in stderr
    assert_no_orphans(proc.pid)
    assert not list(out.glob("*.json"))  # no run could finish yet


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "sweep"])
def test_ctrl_c_while_the_command_still_loads_is_one_line_and_exit_130(tmp_path, command):
    """Ctrl-C 0.2 s after the start, while Python still imports: one line, exit 130, never a
    traceback."""
    args = ["run", "--objective", "ucb"] if command == "run" else ["sweep", "--objectives", "ucb", "--seeds", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "evaluation.cli", *args, "--budget", "200", "--no-progress",
                             "--out", str(tmp_path / "out")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(0.2)  # the moment of the Ctrl-C
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    kept = "the run wrote no results" if command == "run" else "finished results are kept, rerun to resume"
    assert stderr == f"rover-ipp: interrupted; {kept}\n"
    assert_no_orphans(proc.pid)


@pytest.mark.slow
def test_a_sweep_killed_at_random_points_five_times_resumes_to_the_uninterrupted_results(tmp_path):
    """Fault injection: SIGKILL of the sweep's process at 5 random moments, then a resume. Every
    run exists exactly once, every file is a valid result equal to an uninterrupted sweep's, and
    no process is left behind."""
    from evaluation.runs.results_io import result_problem

    objectives, seeds, budget = ("aefe", "mi", "coverage"), 3, 20.0
    configs = [EpisodeConfig(objective=o, seed=s, budget=budget) for o in objectives for s in range(seeds)]
    reference = tmp_path / "reference"
    run_sweep(configs, reference, workers=2, show_progress=False)
    expected = {p.name: without_timings(json.loads(p.read_text())) for p in finished_files(reference)}
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "evaluation.cli", "sweep", "--objectives", ",".join(objectives),
               "--seeds", str(seeds), "--budget", str(budget), "--workers", "2", "--no-progress", "--out", str(out)]
    rng = np.random.default_rng(5)
    for delay in rng.uniform(1.0, 5.0, size=5):
        proc = subprocess.Popen(command, cwd=ROOT, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)  # the moment of the kill
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert_no_orphans(proc.pid)
        for path in finished_files(out):  # whatever is there is whole and valid
            assert result_problem(json.loads(path.read_text())) is None
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(expected)  # once each; no temp or lock file
    assert {p.name: without_timings(json.loads(p.read_text())) for p in finished_files(out)} == expected
