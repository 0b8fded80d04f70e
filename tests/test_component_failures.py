"""A plug-in component that raises ends the command with one line naming the component and what
it raised, exit status 1, and no results; ``--debug`` adds the traceback. rover-ipp's own
failures are not dressed up as a plug-in's."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from helpers import installed_plugin

ROOT = Path(__file__).resolve().parents[1]

BROKEN = textwrap.dedent('''
    """A plug-in planner that fails in the middle of its work."""

    from planners import PlanResult


    def _solve(scorer):
        raise RuntimeError("the solver diverged\\nat iteration 3")


    class Exploding:
        def plan(self, scorer, rng):
            return _solve(scorer)
''')


@pytest.fixture(scope="module")
def broken_plugin(tmp_path_factory):
    return installed_plugin(tmp_path_factory.mktemp("site"), "rover_ipp_broken", BROKEN, "rover-ipp-broken", "1.0",
                            "[rover_ipp.planners]\nexploding = rover_ipp_broken:Exploding\n")


def rover_ipp(site, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", "evaluation.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_a_plugin_planner_that_raises_is_one_line_naming_it_exit_1(broken_plugin, tmp_path):
    done = rover_ipp(broken_plugin, "run", "--planner", "exploding", "--budget", "5", "--no-progress",
                     "--out", tmp_path / "out")
    assert done.returncode == 1
    assert done.stderr == ("rover-ipp run: error: plug-in planner 'exploding' (rover_ipp_broken) failed: "
                           "RuntimeError: the solver diverged (rerun with --debug for the traceback)\n")
    assert not list((tmp_path / "out").glob("*.json"))


def test_debug_adds_the_traceback_of_the_failing_component(broken_plugin, tmp_path):
    done = rover_ipp(broken_plugin, "run", "--planner", "exploding", "--budget", "5", "--no-progress",
                     "--out", tmp_path / "out", "--debug")
    assert done.returncode == 1
    assert done.stderr.startswith("Traceback (most recent call last):")
    assert 'rover_ipp_broken.py", line 8, in _solve' in done.stderr
    assert done.stderr.splitlines()[-1] == ("rover-ipp run: error: plug-in planner 'exploding' (rover_ipp_broken) "
                                            "failed: RuntimeError: the solver diverged")


def test_a_failure_in_rover_ipps_own_code_is_not_blamed_on_a_plugin():
    from evaluation.cli import failed_plugin
    from planners import PLANNERS

    PLANNERS.names()  # the built-ins loaded
    try:
        PLANNERS.get("de").build({}).plan(None, None)  # rover-ipp's DE, misused: its own frames only
    except Exception as err:
        assert failed_plugin(err) is None
    else:
        raise AssertionError("planning without a scorer should fail")
