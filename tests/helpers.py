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


def recorded_part(data, recorded):
    """``data`` restricted to the keys (recursively) that ``recorded`` has."""
    if isinstance(recorded, dict):
        assert isinstance(data, dict)
        missing = set(recorded) - set(data)
        assert not missing, f"keys no longer written: {sorted(missing)}"
        return {k: recorded_part(data[k], v) for k, v in recorded.items()}
    if isinstance(recorded, list) and isinstance(data, list):
        assert len(data) == len(recorded)
        return [recorded_part(d, r) for d, r in zip(data, recorded)]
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


MOVED_TO_PLANNER_PARAMS = {"de_maxiter": "maxiter", "de_popsize": "popsize"}


def todays_config(old: dict):
    """The config of a result recorded before the plug-in API, in today's layout: DE's
    ``de_maxiter`` / ``de_popsize`` are the de planner's parameters, Coverage is the coverage
    planner (``objective`` None), and the CasADi planners ran IPOPT, 4 iterations a start
    (today's defaults are the Newton solver, 2 Hessians)."""
    from evaluation.config import EpisodeConfig

    old = dict(old)
    planner_params = {MOVED_TO_PLANNER_PARAMS[k]: old.pop(k) for k in list(old) if k in MOVED_TO_PLANNER_PARAMS}
    if old["objective"] == "coverage":
        old["objective"], old["planner"], planner_params = None, "coverage", {}
    elif old["planner"] != "de":  # DE's settings were recorded for every planner, used by DE only
        planner_params = {"solver": "ipopt", "max_iter": 4} if "casadi" in old["planner"] else {}
    return EpisodeConfig.from_dict({**old, "planner_params": planner_params})


def todays_config_dict(old: dict) -> dict:
    """``old``'s keys that exist today, with the values today's results write for them."""
    out = {k: v for k, v in old.items() if k not in MOVED_TO_PLANNER_PARAMS}
    if out["objective"] == "coverage":
        out.update(objective=None, planner="coverage")
    return out
