"""The one world contract (:mod:`rover_env.contract`): the checker passes the built-in worlds and
the example plug-in's, and names the broken promise of a world that breaks one; the lone
adapter and the kinematic rovers agree bit for bit; the budget share and the drive monitor
against hand-computed cases; what a world declares is what the settings check reads."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.core.components import WORLDS
from evaluation.core.config import ConfigError, EpisodeConfig
from rover_env import (BudgetShare, KinematicExploreEnv, KinematicFleet, LoneWorld, WorldContractError, WorldSpec,
                       check_world)
from rover_env.fields import default_field
from rover_env.rover import FLIPPED_UPRIGHT, STUCK_WINDOW, DriveMonitor, drive_allowance

PLUGIN = Path(__file__).parent / "data" / "plugin"


@pytest.fixture(scope="module")
def windy():
    sys.path.insert(0, str(PLUGIN))
    try:
        import rover_ipp_example

        yield rover_ipp_example
    finally:
        sys.path.remove(str(PLUGIN))


def test_the_kinematic_world_and_the_plugins_keep_the_contract_alone_and_as_a_team(windy):
    check_world(WORLDS.get("kinematic").spec, default_field())
    check_world(windy.WINDY, default_field(), {"noise_scale": 3.0})


@pytest.mark.slow
def test_the_mujoco_world_keeps_the_contract_alone_and_as_a_team():
    check_world(WORLDS.get("mujoco").spec, default_field(), steps=2)


def broken(windy, name, **methods):
    """The windy world with ``methods`` replaced, as a spec of two rovers."""
    cls = type(name, (windy.WindyWorld,), methods)

    def factory(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain):
        return cls(field, starts, budget, num_initial, sensor_noise_std, min_step_length, seed)

    return WorldSpec(factory=factory, max_rovers=2)


def test_the_checker_names_each_broken_promise(windy):
    field = default_field()

    def overspends(self, rover, waypoints):  # commits as if the budget had no end
        self.share = BudgetShare(1e9, self.rovers)
        windy.WindyWorld.commit(self, rover, waypoints)

    def stays_behind(self):  # reports an arrival where the rover is not
        arrival = windy.WindyWorld.advance(self)
        self.positions[arrival.rover] = self.starts[arrival.rover]
        return arrival

    def rewinds(self):  # the clock steps back after the first arrival
        arrival = windy.WindyWorld.advance(self)
        return dataclasses.replace(arrival, time=-1.0 if self.clock > 0 else arrival.time)

    cases = [(broken(windy, "Overspends", commit=overspends), r"the rovers drove .* of a 6.0 m budget"),
             (broken(windy, "StaysBehind", advance=stays_behind), r"rover \d arrived at .* but is at"),
             (broken(windy, "Rewinds", advance=rewinds), r"the clock stepped back"),
             (broken(windy, "NoClose", close=None), r"lacks close"),
             (dataclasses.replace(broken(windy, "Unfilmed"), filmable=True), r"declared filmable but has no environment")]
    for spec, message in cases:
        with pytest.raises(WorldContractError, match=message):
            check_world(spec, field)
    with pytest.raises(WorldContractError, match="takes the world's WorldSpec"):
        check_world(windy.windy_world, field)


def test_the_dm_env_kinematic_world_through_the_lone_adapter_is_the_kinematic_rover_bit_for_bit():
    field, start = default_field(), np.array([7.0, 12.0])
    lone = LoneWorld(KinematicExploreEnv(field, budget=9.0, start=start, seed=4))
    rover = KinematicFleet(field, start[None], budget=9.0, seed=4)
    for a, b in zip(lone.reset(), rover.reset()):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(1)
    for _ in range(6):
        end = np.clip(rover.positions[0] + rng.uniform(-3, 3, 2), 0, 20)
        segment = rover.positions[0] + np.linspace(0, 1, 32)[:, None] * (end - rover.positions[0])
        lone.commit(0, segment)
        rover.commit(0, segment)
        a, b = lone.advance(), rover.advance()
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.path, b.path)
        assert (a.value, a.distance, a.status, a.time, a.retired) == (b.value, b.distance, b.status, b.time, b.retired)
        assert lone.distances[0] == rover.distances[0] and lone.budget_left(0) == rover.budget_left(0)
        if a.retired:
            break
    assert a.retired and a.status == "budget" and rover.distances[0] == 9.0  # the cut spends the budget exactly


def test_the_budget_share_in_closed_form():
    team, own = BudgetShare(30.0, 3, "team"), BudgetShare(30.0, 3, "per-rover")
    distances = np.array([4.0, 7.5, 1.0])
    assert (team.share, team.spent(distances, 1), team.left(distances, 1)) == (30.0, 12.5, 17.5)
    assert (own.share, own.spent(distances, 1), own.left(distances, 1)) == (10.0, 7.5, 2.5)
    assert own.left(np.array([0.0, 11.0, 0.0]), 1) == 0.0  # never negative
    assert (team.most(distances, 1), own.most(distances, 1)) == (25.0, 10.0)
    assert BudgetShare(0.1 + 0.2).most(np.array([0.7]), 0) == 0.1 + 0.2  # a lone rover's: the budget, exactly
    with pytest.raises(ValueError, match="budget sharing must be one of team, per-rover"):
        BudgetShare(30.0, 3, "shared")


def test_the_drive_monitor_applies_the_rules_in_order():
    assert drive_allowance(4.0) == 3.0 * 4.0 / 0.5 + 10.0
    here, still = np.array([1.0, 1.0]), lambda: np.full(4, 0.5)  # wheels turning, the chassis still
    monitor = DriveMonitor(4.0, here, 0.0, started=100.0)
    assert monitor.ended(True, True, here, 0.0, FLIPPED_UPRIGHT - 0.01, still, 100.04) == "flipped"
    assert monitor.ended(True, True, here, 0.0, 1.0, still, 100.04) == "reached"
    assert monitor.ended(False, True, here, 0.0, 1.0, still, 100.04) == "budget"
    t = 100.0
    while True:  # not moving: stuck once STUCK_WINDOW has passed, long before the allowance
        t = round(t + 0.04, 2)
        status = monitor.ended(False, False, here, 0.0, 1.0, still, t)
        if status is not None:
            break
    assert status == "stuck" and t - 100.0 == pytest.approx(STUCK_WINDOW, abs=0.041)
    moving = DriveMonitor(1.0, here, 0.0, started=0.0)
    for k in range(1, 1000):  # creeping 3 cm a second: never stuck, but out of time at the allowance
        status = moving.ended(False, False, here + [0.0012 * k, 0.0], 0.0, 1.0, still, 0.04 * k)
        if status is not None:
            break
    assert status == "timeout" and 0.04 * k == pytest.approx(drive_allowance(1.0), abs=0.041)


def test_what_a_world_declares_is_what_the_settings_check_reads():
    def one_rover(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain):
        return KinematicFleet(field, starts, budget=budget, seed=seed)

    WORLDS.register("solo", factory=one_rover)  # a bare factory: one rover, no terrain, no film
    try:
        spec = WORLDS.get("solo").spec
        assert (spec.max_rovers, spec.terrain, spec.filmable, spec.domain_problem) == (1, False, False, None)
        with pytest.raises(ConfigError, match=r"^the solo world holds a lone rover only, not 2; use --world "
                                              r"kinematic or mujoco"):
            EpisodeConfig(world="solo", rovers=2).validate()
        with pytest.raises(ConfigError, match=r"^terrain is a setting of the kinematic and mujoco worlds; the solo world "
                                              r"has no ground to set \(use --world kinematic or leave --terrain out\)$"):
            EpisodeConfig(world="solo", terrain="flat").validate()
        from evaluation.core.mission import run_episode

        result = run_episode(EpisodeConfig(world="solo", budget=3.0))
        assert result["path_length"] <= 3.0 and "team" not in result
    finally:
        WORLDS._components.pop("solo")


def test_a_world_setting_is_declared_once_and_reaches_every_world_by_its_keyword():
    config = EpisodeConfig(num_initial=4, sensor_noise_std=0.2, min_segment_length=0.5, terrain="flat")
    assert config.world_settings() == {"terrain": "flat", "min_step_length": 0.5, "num_initial": 4,
                                       "sensor_noise_std": 0.2}
    assert not {p.name for p in WORLDS.get("mujoco").parameters} & set(config.world_settings())  # none a parameter
