"""SIGINT and SIGTERM of a sweep or a benchmark at work: one line, the finished results kept, and
the pool shut down so that nothing leaks (no ``resource_tracker: ... leaked semaphore`` warning)."""

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from evaluation.runs.results_io import read_result
from tests.test_sweep import assert_no_orphans, wait_until

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize("command, signum", [("sweep", signal.SIGINT), ("benchmark", signal.SIGTERM)])
def test_an_interrupt_keeps_the_finished_runs_and_leaks_nothing(tmp_path, command, signum):
    """Two workers: a short Coverage run and a UCB run of 15 s or more. The signal comes once
    the Coverage run's file is written, while UCB still runs."""
    out = tmp_path / "out"
    args = (["sweep", "--objectives", "coverage,ucb", "--seeds", "1"] if command == "sweep" else
            ["benchmark", "--parts", "paper", "--fields", "bumps-02", "--methods", "coverage,ucb", "--seeds", "1"])
    missions = out if command == "sweep" else out / "paper" / "missions"
    proc = subprocess.Popen([sys.executable, "-m", "evaluation.cli", *args, "--budget", "200", "--workers", "2",
                             "--no-progress", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert wait_until(lambda: list(missions.glob("coverage_*.json")), 120), "the Coverage run should finish"
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, stderr
    assert stderr == "rover-ipp: interrupted; finished results are kept, rerun to resume\n"  # no leak warned
    (kept,) = missions.glob("*.json")
    assert kept.name.startswith("coverage_") and read_result(kept)["status"].startswith("completed")
    assert_no_orphans(proc.pid)


SWALLOWING = '''
import os, signal, sys, weakref
from evaluation import interrupt, interrupt_taken, quiet_interrupts
signal.signal(signal.SIGINT, interrupt)
sys.unraisablehook = quiet_interrupts
swallowed = []

class Held:
    pass

def callback(ref):  # the Ctrl-C lands inside a weakref callback, as inside a module lock's
    os.kill(os.getpid(), signal.SIGINT)

try:
    held = Held()
    ref = weakref.ref(held, callback)
    del held  # the callback runs, the KeyboardInterrupt raised in it is swallowed by Python
    swallowed.append("weakref callback")
    try:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10 ** 9):  # a library's bare except swallows the next one
            pass
    except:  # noqa: E722
        swallowed.append("bare except")
    for _ in range(10 ** 10):  # the work goes on: only an interrupt delivered again ends it
        pass
    print("ran to the end")
except KeyboardInterrupt:
    interrupt_taken()
    print("taken after " + ", ".join(swallowed))
'''


def test_an_interrupt_python_or_a_library_swallowed_is_delivered_again():
    """Python swallows an exception raised in a weakref callback (a Ctrl-C arriving while a
    module loads lands in a module lock's), and a bare ``except:`` swallows it too: a run went
    on to finish with exit status 0 in about 1 of 4 tries. The CLI's handler delivers it again
    until it is taken, and the swallowed one prints nothing."""
    done = subprocess.run([sys.executable, "-c", SWALLOWING], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.stdout == "taken after weakref callback, bare except\n", done.stderr
    assert done.stderr == ""
