"""The comparison of a rerun mission with its recorded result (:func:`helpers.assert_reproduces`)
tells another machine's last bits from another decision, shown on a real recorded file: a copy
whose every float moved by a few ulps still reproduces (and fails only the bit-for-bit
comparison that ``ROVER_IPP_EXACT_REPRODUCTION=1`` asks for), while a copy in which one decision
differs (a reading a micrometre away, another status, one reading fewer, a refit more, the
mirror-image route) does not, and the message names where it differs first.

The mission is ``03_ucb_de_kinematic_seed001`` of ``tests/data/before_plugins``: a cheap file to
rerun (1 s) that holds every float family (positions, readings, plan scores, refits, fit
diagnostics, metrics) and that today's DE still reproduces (``10_ucb_de_kinematic_seed005``, the
cheapest, ends in two fallbacks that DE now plans past). That the same mission run twice gives the same results bit
for bit is ``tests/test_episode.py::test_same_seed_same_results_bit_for_bit``.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from evaluation.core.mission import run_episode

from helpers import (EXACT_REPRODUCTION_VARIABLE, POSITION_TOLERANCE_M, assert_reproduces, reproduction_differences,
                     todays_config, without_timings)

RECORDED_FILE = Path(__file__).parent / "data" / "before_plugins" / "03_ucb_de_kinematic_seed001.json"
DOMAIN_SIDE_M = 20.0  # the mission's domain is [0, 20] x [0, 20]
ULPS = 4  # how far "last bits" moves every float: 4 units in the last place, away from zero


def outcome(result: dict) -> dict:
    """What a mission decided and measured: ``result`` without its timings, its config and what
    is computed from the config (identity, run hash: compared through a mapping where needed,
    see ``test_before_plugins``) and the keys results gained since (the mission clock, the fallback counts)."""
    kept = {k: v for k, v in without_timings(result).items() if k not in ("config", "identity", "run_hash")}
    kept["metrics"] = {k: v for k, v in kept["metrics"].items() if k != "mission_time"}
    kept["plans"] = [{k: v for k, v in plan.items() if k != "fallback"} for plan in kept["plans"]]
    kept.pop("fallbacks", None)
    return kept


@pytest.fixture(scope="module")
def recorded() -> dict:
    return outcome(json.loads(RECORDED_FILE.read_text()))


@pytest.fixture(scope="module")
def rerun() -> dict:
    config = todays_config(json.loads(RECORDED_FILE.read_text())["config"])
    return outcome(json.loads(json.dumps(run_episode(config))))


def with_last_bits_moved(data):
    """``data`` with every float moved :data:`ULPS` units in the last place away from zero
    (zeros to the smallest subnormals), everything else as it is."""
    if isinstance(data, dict):
        return {k: with_last_bits_moved(v) for k, v in data.items()}
    if isinstance(data, list):
        return [with_last_bits_moved(v) for v in data]
    if isinstance(data, float):
        moved = data
        for _ in range(ULPS):
            moved = float(np.nextafter(moved, np.copysign(np.inf, data)))
        return moved
    return data


def floats_in(data) -> int:
    """How many floats ``data`` holds, at any depth."""
    if isinstance(data, dict):
        return sum(floats_in(v) for v in data.values())
    if isinstance(data, list):
        return sum(floats_in(v) for v in data)
    return int(isinstance(data, float))


def test_the_rerun_reproduces_the_recorded_file(rerun, recorded):
    assert_reproduces(rerun, recorded, exact=False)


def test_every_float_moved_in_its_last_bits_still_reproduces_but_not_bit_for_bit(rerun, recorded):
    last_bits = with_last_bits_moved(recorded)
    assert_reproduces(rerun, last_bits, exact=False)
    assert reproduction_differences(recorded, last_bits, exact=False) == []
    differences = reproduction_differences(recorded, last_bits, exact=True)
    assert len(differences) == floats_in(recorded)  # the exact comparison sees every one of them
    with pytest.raises(AssertionError, match=r"reproduce the recorded one: path_length: .* not bit for bit"):
        assert_reproduces(recorded, last_bits, exact=True)


def test_the_environment_variable_makes_bit_for_bit_the_default(recorded, monkeypatch):
    last_bits = with_last_bits_moved(recorded)
    monkeypatch.setenv(EXACT_REPRODUCTION_VARIABLE, "1")
    assert reproduction_differences(recorded, last_bits) != []
    monkeypatch.setenv(EXACT_REPRODUCTION_VARIABLE, "0")
    assert reproduction_differences(recorded, last_bits) == []


def moved_reading(data):
    data["samples"][5]["x"] += 1e-6
    return "samples[5].x"


def another_mission_status(data):
    data["status"] = "stopped: 5 steps in a row ended stuck or timed out, 3.20 m of budget left"
    return "status"


def another_step_status(data):
    data["plans"][3]["step_status"] = "stuck"
    return "plans[3].step_status"


def one_reading_fewer(data):
    data["samples"].pop()
    return "samples"


def another_reading_count(data):
    data["metrics"]["num_observations"][-1] += 1
    return f"metrics.num_observations[{len(data['metrics']['num_observations']) - 1}]"


def a_refit_more(data):
    data["final_gp"]["refits"] += 1  # an int below a relative-tolerance key is still compared exactly
    return "final_gp.refits"


def mirrored_route(data):
    for sample in data["samples"]:
        sample["x"] = DOMAIN_SIDE_M - sample["x"]
    return next(f"samples[{k}].x" for k, s in enumerate(data["samples"]) if s["x"] != DOMAIN_SIDE_M / 2)


@pytest.mark.parametrize("another_decision", [moved_reading, another_mission_status, another_step_status,
                                              one_reading_fewer, another_reading_count, a_refit_more, mirrored_route],
                         ids=lambda edit: edit.__name__)
def test_another_decision_does_not_reproduce_and_the_message_names_where(rerun, recorded, another_decision):
    decided_otherwise = copy.deepcopy(recorded)
    first_difference = another_decision(decided_otherwise)
    with pytest.raises(AssertionError, match=f"reproduce the recorded one: {re.escape(first_difference)}: "):
        assert_reproduces(rerun, decided_otherwise, exact=False)


def test_metrics_may_differ_by_a_fraction_of_themselves_positions_only_by_the_absolute_tolerance(recorded):
    fraction = 1e-7  # within the metrics' relative tolerance, far beyond 1e-9 of a 1-10 m position
    metric_off = copy.deepcopy(recorded)
    metric_off["metrics"]["rmse"][3] *= 1 + fraction
    assert reproduction_differences(metric_off, recorded, exact=False) == []
    position_off = copy.deepcopy(recorded)
    position_off["samples"][5]["x"] *= 1 + fraction
    assert recorded["samples"][5]["x"] * fraction > POSITION_TOLERANCE_M
    assert [d.split(":")[0] for d in reproduction_differences(position_off, recorded, exact=False)] == ["samples[5].x"]


def test_a_key_the_recorded_file_lacks_differs_only_when_no_new_keys_are_allowed(recorded):
    with_new_key = copy.deepcopy(recorded)
    with_new_key["plans"][0]["solver"] = "newton"
    assert reproduction_differences(with_new_key, recorded, exact=False) == []
    assert reproduction_differences(with_new_key, recorded, exact=False, new_keys_allowed=False) == [
        "plans[0]: keys not recorded: ['solver']"]


CALIBRATED_FILE = Path(__file__).parent / "data" / "calibrated" / "aefe_de_kinematic_seed001_energy.json"


@pytest.fixture(scope="module")
def calibrated_rerun() -> tuple[dict, dict]:
    """The recorded file of a calibrated mission that records its provenance (timings kept, as
    written) and today's rerun of its config on this machine."""
    from evaluation.core.config import EpisodeConfig

    recorded = json.loads(CALIBRATED_FILE.read_text())
    return recorded, json.loads(json.dumps(run_episode(EpisodeConfig.from_dict(recorded["config"]))))


def made_elsewhere(recorded: dict) -> dict:
    """``recorded`` as another machine with other libraries would have written it: another CPU,
    BLAS and versions, another release, other wall times; every decision and figure alike."""
    elsewhere = copy.deepcopy(recorded)
    elsewhere["provenance"].update(cpu="Some CPU (family 6, model 143)", numpy="1.26.4", scipy="1.11.0",
                                   mujoco="3.1.0", blas={"internal_api": "mkl", "version": "2024.0",
                                                         "architecture": "SkylakeX"})
    elsewhere["identity"]["version"] = "0.0.1"
    elsewhere["run_hash"] = "0" * 64
    elsewhere["wall_time_s"] = 1e6
    elsewhere["plan_times_s"] = [123.0 for _ in elsewhere["plan_times_s"]]
    return elsewhere


def test_where_a_result_was_made_is_never_compared_but_what_it_decided_is(calibrated_rerun):
    recorded, rerun = calibrated_rerun
    elsewhere = made_elsewhere(recorded)
    assert elsewhere["provenance"] != rerun["provenance"] and elsewhere["identity"] != rerun["identity"]
    assert_reproduces(rerun, elsewhere, exact=False)  # another CPU, libraries, release, wall times
    moved = copy.deepcopy(elsewhere)
    moved["samples"][7]["value"] += 10 * POSITION_TOLERANCE_M  # a reading beyond the tolerance
    assert [d.split(":")[0] for d in reproduction_differences(rerun, moved, exact=False)] == ["samples[7].value"]


def test_the_run_hash_is_compared_as_the_hash_of_the_recorded_identity(calibrated_rerun):
    recorded, rerun = calibrated_rerun
    other_config = copy.deepcopy(recorded)
    other_config["identity"]["config"]["seed"] += 1  # an identity today's release hashes otherwise
    assert [d.split(":")[0] for d in reproduction_differences(rerun, other_config, exact=False)] == [
        "identity.config.seed", "run_hash"]
