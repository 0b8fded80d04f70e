"""Shared test helpers."""

import os

import dm_env


def without_timings(data):
    """``data`` with every key ending in ``_s`` (wall-clock seconds) removed, recursively."""
    if isinstance(data, dict):
        return {k: without_timings(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [without_timings(v) for v in data]
    return data


class ReachesEndOfEpisode:
    """Mixin for ``dm_env.test_utils.EnvironmentTestMixin`` tests: the action sequence must
    reach LAST, and the step after it must be FIRST (so the contract is really exercised)."""

    def test_action_sequence_reaches_the_end_of_an_episode(self):
        self.environment.reset()
        kinds = [self.environment.step(a).step_type for a in self.make_action_sequence()]
        self.assertIn(dm_env.StepType.LAST, kinds)
        self.assertIs(kinds[kinds.index(dm_env.StepType.LAST) + 1], dm_env.StepType.FIRST)


def kill_the_worker_on_seed_zero(config_dict):
    """A sweep task that kills its own worker process for seed 0, else runs the episode."""
    if config_dict["seed"] == 0:
        os._exit(1)
    from evaluation.sweep import run_config

    return run_config(config_dict)


def kill_the_worker_always(config_dict):
    """A sweep task that kills its worker process before any run can finish."""
    os._exit(1)


def without_hash(stem: str) -> str:
    """A result file's stem without its ``_<run hash>`` suffix: the readable run name."""
    import re

    return re.sub(r"_[0-9a-f]{10}$", "", stem)


def run_names(directory) -> list[str]:
    """Sorted run names of the result files (``*.json``, temp files aside) in ``directory``."""
    from pathlib import Path

    from evaluation.results_io import TEMP_MARKER

    return sorted(without_hash(p.stem) for p in Path(directory).glob("*.json") if TEMP_MARKER not in p.name)


def result_file(directory, run_name: str):
    """The one result file of ``run_name`` in ``directory``."""
    from pathlib import Path

    matches = [p for p in Path(directory).glob(f"{run_name}_*.json") if without_hash(p.stem) == run_name]
    assert len(matches) == 1, f"{len(matches)} files for {run_name} in {directory}"
    return matches[0]
