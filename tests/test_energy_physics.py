"""Energy measured by the physics, and energy budgets (issue 21): the drive train's closed forms
(stall, free running, motoring, braking with and without regeneration) and its reserve's bounds
against brute force; the MuJoCo rover's integrated energy against a hand sum of P dt over its
servos' forces and tendon speeds, a parked rover's avionics, a rover holding on a slope against
the copper loss of its holding torque by statics; energy budgets hard in the kinematic world
(hundreds of random commits, lone and per-rover teams) and in MuJoCo (a few short missions);
an energy budget shared by a team refused in one line; a distance mission unchanged by an
energy model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_env import terrain as terrain_lib
from rover_env.contract import BUDGET_KINDS, BudgetShare, LoneWorld, WorldSpec, check_world
from rover_env.energy import (BATTERY_WH, HUSKY_DRIVETRAIN, WH, WHEEL_SPEED_MARGIN, driven_side_power_bound,
                              held_side_power_bound, reading_periods)
from rover_env.fields import default_field
from rover_env.fleet import KinematicFleet
from rover_env.kinematic import KinematicExploreEnv
from rover_env.motion import drive_time, walk_polyline

D = HUSKY_DRIVETRAIN
G, ETA, KT, R, I0 = D.gear_ratio, D.gearbox_efficiency, D.torque_constant, D.winding_resistance, D.no_load_current


class LinearEnergy:
    """A stand-in for the planners' EnergyModel: Wh = per_segment + per_metre * length +
    per_radian * turning (from ``heading`` to the first edge, then at each vertex) + the
    reading; ``floor(delta)``: a straight ``delta`` m segment and its reading."""

    def __init__(self, per_segment=0.002, per_metre=0.01, per_radian=0.004, reading_energy=0.006):
        self.per_segment, self.per_metre, self.per_radian = per_segment, per_metre, per_radian
        self.reading_energy = reading_energy

    def path_energy(self, path, heading, terrain=None):
        edges = np.diff(np.asarray(path, dtype=float), axis=0)
        lengths = np.linalg.norm(edges, axis=1)
        edges = edges[lengths > 1e-12]
        turning = 0.0
        if len(edges):
            directions = np.concatenate([[heading], np.arctan2(edges[:, 1], edges[:, 0])])
            turning = float(np.abs(np.remainder(np.diff(directions) + math.pi, math.tau) - math.pi).sum())
        return self.per_segment + self.per_metre * float(lengths.sum()) + self.per_radian * turning + self.reading_energy

    def floor(self, delta):
        return self.per_segment + self.per_metre * delta + self.reading_energy


# --- the drive train in closed form ---------------------------------------------------------------

def test_a_stalled_motor_costs_its_copper_loss_alone():
    torque = 30.0  # N·m at the wheels, not turning
    current = torque / (G * ETA) / KT
    assert D.side_power(torque, 0.0) == pytest.approx(current**2 * R, rel=1e-12)
    assert D.current(torque, 0.0) == pytest.approx(current, rel=1e-12)
    assert D.power(torque, 0.0, -torque, 0.0) == pytest.approx(2 * current**2 * R + D.avionics_power, rel=1e-12)


def test_a_free_running_motor_costs_its_no_load_loss_alone():
    for speed in (6.0, -6.0):
        assert D.side_power(0.0, speed) == pytest.approx(KT * I0 * G * 6.0, rel=1e-12)
    assert D.power(0.0, 0.0, 0.0, 0.0) == D.avionics_power  # parked on the flat: the avionics


def test_a_motoring_side_pays_the_gearbox_the_copper_and_the_no_load_loss():
    torque, speed = 12.0, 4.0
    current = torque / (G * ETA) / KT
    expected = torque * speed / ETA + current**2 * R + KT * I0 * G * speed
    assert D.side_power(torque, speed) == pytest.approx(expected, rel=1e-12)
    assert D.side_power(-torque, -speed) == pytest.approx(expected, rel=1e-12)  # reversing: the same


def test_braking_recovers_nothing_unless_regenerative_and_then_the_generated_power():
    regen = dataclasses.replace(D, regenerative_braking=True)
    torque, speed = -8.0, 6.0  # back-driven: the wheels push the motor
    current = torque * ETA / G / KT
    generated = ETA * torque * speed + current**2 * R + KT * I0 * G * speed  # < 0: it generates more than it loses
    assert generated < 0
    assert D.side_power(torque, speed) == 0.0
    assert regen.side_power(torque, speed) == pytest.approx(generated, rel=1e-12)
    torque, speed = -40.0, 0.05  # held against a large torque at a creep: the copper loss wins
    current = torque * ETA / G / KT
    costs = ETA * torque * speed + current**2 * R + KT * I0 * G * speed
    assert costs > 0 and D.side_power(torque, speed) == pytest.approx(costs, rel=1e-12)
    assert regen.side_power(torque, speed) == pytest.approx(costs, rel=1e-12)


def test_the_battery_lasts_eight_hours_standing_by():
    assert BATTERY_WH / D.avionics_power == 8.0
    with pytest.raises(ValueError, match=r"^gearbox efficiency must lie in \(0, 1\], got 1.2$"):
        dataclasses.replace(D, gearbox_efficiency=1.2)


def test_the_reserves_power_bounds_hold_against_brute_force():
    gain, limit, top = 60.0, 60.0, 6.057
    bound = WHEEL_SPEED_MARGIN * top
    speeds = np.union1d(np.linspace(0.0, bound, 200001), [limit / gain])  # the servo saturates there
    for drivetrain in (D, dataclasses.replace(D, winding_resistance=0.05), dataclasses.replace(D, regenerative_braking=True)):
        held = drivetrain.side_power(-np.minimum(gain * speeds, limit), speeds)
        largest = held_side_power_bound(drivetrain, gain, limit, bound)
        assert largest >= held.max() and largest == pytest.approx(held.max(), rel=1e-6)  # a grid misses a vertex
        torques = np.linspace(-limit, limit, 401)[:, None]
        driven = drivetrain.side_power(torques, np.linspace(-bound, bound, 401)[None])
        assert driven_side_power_bound(drivetrain, limit, bound) == pytest.approx(driven.max(), rel=1e-12)


# --- the budget share ---------------------------------------------------------------------------------

def test_an_energy_budget_shared_by_a_team_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"^an energy budget cannot be shared by a team of 3 \(batteries are not "
                                         r"shared\); use per-rover sharing$"):
        BudgetShare(20.0, 3, "team", "energy")
    with pytest.raises(ValueError, match=r"^budget kind must be one of distance, energy, got 'joules'$"):
        BudgetShare(20.0, 1, "team", "joules")
    lone, own = BudgetShare(20.0, 1, "team", "energy"), BudgetShare(21.0, 3, "per-rover", "energy")
    world = dataclasses.make_dataclass("W", ["distances", "energies"])(np.array([5.0, 1.0, 2.0]), np.array([1.5, 7.5, 2.0]))
    np.testing.assert_array_equal(own.usage(world), world.energies)
    np.testing.assert_array_equal(BudgetShare(9.0, 3).usage(world), world.distances)
    assert (own.share, own.left(own.usage(world), 1), lone.unit) == (7.0, 0.0, "Wh")


# --- the kinematic world on an energy budget ----------------------------------------------------------

def random_segment(rng, position, domain=np.array([[0.0, 20.0], [0.0, 20.0]])):
    """32 waypoints from ``position``: a random two-leg polyline up to 4 m, inside the domain."""
    middle = np.clip(position + rng.uniform(-2.0, 2.0, 2), domain[:, 0], domain[:, 1])
    end = np.clip(middle + rng.uniform(-2.0, 2.0, 2), domain[:, 0], domain[:, 1])
    t = np.linspace(0.0, 1.0, 16)[:, None]
    return np.vstack([position + t * (middle - position), middle + t * (end - middle)])


@pytest.mark.parametrize("rovers", [1, 3])
def test_the_kinematic_energy_budget_is_hard_over_many_random_commits(rovers):
    model, field, rng = LinearEnergy(), default_field(), np.random.default_rng(rovers)
    commits = 0
    for mission in range(25 if rovers == 1 else 10):
        share = BudgetShare(0.4 * rovers, rovers, "per-rover", "energy")
        starts = np.array([[4.0, 4.0], [16.0, 4.0], [10.0, 16.0]])[:rovers]
        world = KinematicFleet(field, starts, budget=share, seed=mission, energy_model=model, reading_time=2.0)
        world.reset()
        spent, retired, sent = np.zeros(rovers), np.zeros(rovers, dtype=bool), {}
        while not retired.all():
            for k in np.flatnonzero(~retired):
                if world.committed(k) is None:
                    segment = random_segment(rng, world.positions[k])
                    sent[k] = (world.positions[k].copy(), float(world.headings[k]), segment, world.budget_left(k),
                               world.mission_time())
                    world.commit(k, segment)
                    commits += 1
                    assert np.all(world.energies <= share.share)
            arrival = world.advance()
            k = arrival.rover
            start, heading, segment, left, clock = sent[k]
            spent[k] += arrival.energy
            assert world.energies[k] == pytest.approx(spent[k], abs=1e-12) and world.energies[k] <= share.share
            assert arrival.energy <= left and arrival.reading_energy == model.reading_energy
            if arrival.distance > 0.0:  # the model's energy of the path it walked, from the heading it had
                assert arrival.energy == pytest.approx(model.path_energy(arrival.path, heading), abs=1e-12)
            if arrival.status == "budget":  # cut where the energy runs out: a nanometre more would not fit
                further = walk_polyline(start, segment, arrival.distance + 1e-9)[3]
                assert model.path_energy(further, heading) > left
            else:
                assert arrival.energy == pytest.approx(model.path_energy(walk_polyline(start, segment, math.inf)[3],
                                                                         heading), abs=1e-12)
            assert arrival.retired == (world.budget_left(k) < model.floor(0.3))
            retired[k] |= arrival.retired
            if rovers == 1:
                assert arrival.time == pytest.approx(clock + drive_time(arrival.path, heading) + 2.0, rel=1e-12)
    assert commits >= 200


def test_an_energy_model_leaves_a_distance_mission_bit_for_bit_and_counts_its_energy():
    field, model, rng = default_field(), LinearEnergy(), np.random.default_rng(5)
    plain = KinematicFleet(field, np.array([[5.0, 5.0], [15.0, 15.0]]), budget=30.0, seed=2)
    counted = KinematicFleet(field, np.array([[5.0, 5.0], [15.0, 15.0]]), budget=30.0, seed=2, energy_model=model)
    for a, b in zip(plain.reset(), counted.reset()):
        np.testing.assert_array_equal(a, b)
    total, headings = np.zeros(2), {}
    for _ in range(40):
        for k in range(2):
            if plain.committed(k) is None and plain.budget_left(k) >= 0.3:
                segment = random_segment(rng, plain.positions[k])
                headings[k] = float(counted.headings[k])
                plain.commit(k, segment)
                counted.commit(k, segment)
        if all(plain.committed(k) is None for k in range(2)):
            break
        a, b = plain.advance(), counted.advance()
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.path, b.path)
        assert (a.value, a.distance, a.status, a.time, a.retired, a.energy) == (b.value, b.distance, b.status, b.time,
                                                                                 b.retired, 0.0)
        total[b.rover] += b.energy
        assert b.energy == pytest.approx(model.path_energy(b.path, headings[b.rover]), abs=1e-15)
    np.testing.assert_array_equal(plain.distances, counted.distances)
    np.testing.assert_array_equal(counted.energies, total)
    assert plain.terrain() is None and np.all(plain.energies == 0.0)


def test_the_kinematic_world_refuses_bad_energy_settings_in_one_line():
    field, start = default_field(), np.array([[10.0, 10.0]])
    with pytest.raises(ValueError, match=r"^an energy budget in the kinematic world needs an energy model"):
        KinematicFleet(field, start, budget=BudgetShare(5.0, 1, "team", "energy"))
    for setting, message in (({"reading_time": -1.0}, r"^reading_time must be a finite number >= 0 s, got -1.0$"),
                             ({"reading_power": math.nan}, r"^reading_power must be a finite number >= 0 W, got nan$")):
        with pytest.raises(ValueError, match=message):
            KinematicFleet(field, start, energy_model=LinearEnergy(), **setting)


def test_a_lone_dm_env_world_without_energy_has_zero_energies_its_heading_and_no_terrain():
    lone = LoneWorld(KinematicExploreEnv(default_field(), budget=5.0, seed=1))
    lone.reset()
    lone.commit(0, np.linspace([10.0, 10.0], [10.0, 12.0], 32))
    arrival = lone.advance()
    assert (arrival.energy, arrival.reading_energy, lone.terrain()) == (0.0, 0.0, None)
    np.testing.assert_array_equal(lone.energies, [0.0])
    assert lone.headings[0] == pytest.approx(math.pi / 2)


def test_the_contract_checker_passes_the_kinematic_world_on_an_energy_budget():
    def kinematic(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain,
                  energy_model=None, reading_time=0.0, reading_power=0.0):
        return KinematicFleet(field, starts, budget=budget, num_initial=num_initial, sensor_noise_std=sensor_noise_std,
                              min_step_length=min_step_length, seed=seed, energy_model=energy_model,
                              reading_time=reading_time, reading_power=reading_power)

    check_world(WorldSpec(factory=kinematic, max_rovers=8, budget_kinds=BUDGET_KINDS), default_field(), energy_model=LinearEnergy(), steps=6)


# --- the MuJoCo rover's measured energy --------------------------------------------------------------

@pytest.fixture(scope="module")
def physics():
    from rover_env.rover import read_model

    physics = read_model()
    yield physics
    physics.free()


def side_wheel_dofs(physics):
    """``(2, 2)`` dof addresses of the left and the right side's two wheels."""
    model = physics.model
    return np.array([[model.jnt_dofadr[model.name2id(w, "joint")] for w in side]
                     for side in (("front_left", "rear_left"), ("front_right", "rear_right"))])


def test_the_integrated_energy_is_the_hand_sum_of_p_dt_over_the_servos_forces_and_tendon_speeds(physics):
    physics.drivetrain = D
    physics.set_terrain(np.zeros((terrain_lib.GRID, terrain_lib.GRID)))
    physics.place_rover(np.array([10.0, 10.0]), 0.0)
    physics.settle()
    assert physics.energy() == 0.0  # settling draws nothing from the budget
    dofs, tendons = side_wheel_dofs(physics), [physics.model.name2id(n, "tendon") for n in ("left_wheels", "right_wheels")]
    dt, hand = physics.timestep(), 0.0
    for left, right, steps in ((1.0, 1.0, 400), (-1.0, 1.0, 400), (0.0, 0.0, 300), (0.4, 0.9, 300)):
        physics.set_rim_speeds(left, right)
        for _ in range(steps):
            speed = physics.data.ten_velocity[tendons].copy()  # the state the step begins in
            physics.step()
            torque = physics.data.qfrc_actuator[dofs].sum(axis=1)  # the servo's force on the side's two wheels
            for tau, w in zip(torque, speed):
                current = tau * (1 / (G * ETA) if tau * w >= 0 else ETA / G) / KT
                motor = tau * w / ETA if tau * w >= 0 else ETA * tau * w
                hand += max(motor + current**2 * R + KT * I0 * G * abs(w), 0.0) * dt
            hand += D.avionics_power * dt
    assert physics.energy() * WH == pytest.approx(hand, rel=1e-10)
    assert physics.energy() * WH > D.avionics_power * 1400 * dt * 1.2  # the wheels drew a good part of it


def test_a_parked_rover_on_the_flat_draws_its_avionics_alone(physics):
    physics.drivetrain = D
    physics.set_terrain(np.zeros((terrain_lib.GRID, terrain_lib.GRID)))
    physics.place_rover(np.array([10.0, 10.0]), 0.3)
    physics.settle()
    steps = int(round(20.0 / physics.timestep()))
    physics.step(steps)
    assert physics.energy() == pytest.approx(D.avionics_power * steps * physics.timestep() / WH, rel=1e-4)


def test_holding_on_a_slope_costs_the_copper_loss_of_the_holding_torque(physics):
    slope, gain = 15.0, float(physics.model.actuator_gainprm[0, 0])
    physics.drivetrain = dataclasses.replace(D, winding_resistance=20.0, no_load_current=0.0)  # copper loss dominant
    physics.set_terrain(terrain_lib.ramp_heights(slope, start_x=8.0))
    physics.place_rover(np.array([11.0, 10.0]), 0.0)  # facing up the ramp
    physics.settle(3.0)
    steps = int(round(5.0 / physics.timestep()))
    physics.step(steps)
    held = physics.energy() * WH / (steps * physics.timestep()) - D.avionics_power  # W, both sides
    mass = float(physics.model.body_subtreemass[physics.model.name2id("chassis", "body")])
    torque = mass * -physics.model.opt.gravity[2] * math.sin(math.radians(slope)) * 0.1651 / 2  # per side, statics
    current = torque * ETA / (G * KT)  # back-driven: the rover creeps down at torque / gain
    expected = 2 * (current**2 * 20.0 - ETA * torque**2 / gain)
    assert held == pytest.approx(expected, rel=0.03)
    physics.drivetrain = D


def drive_random_segments(world, rng, rovers, floor, limit=400):
    """Commit random segments to every stopped, unretired rover of ``world`` until each has
    retired; the arrivals."""
    arrivals, retired = [], np.zeros(rovers, dtype=bool)
    for _ in range(limit):
        for k in np.flatnonzero(~retired):
            if world.committed(k) is None and world.budget_left(k) >= floor:
                world.commit(k, random_segment(rng, world.positions[k]))
        if all(world.committed(k) is None for k in range(rovers)):
            break
        arrival = world.advance()
        arrivals.append(arrival)
        retired[arrival.rover] |= arrival.retired
    return arrivals


def test_the_mujoco_energy_budget_is_hard_alone_and_per_rover():
    from rover_env.fleet_explore import MujocoFleet
    from rover_env.rover import ExploreWorld, load

    model, rng = LinearEnergy(), np.random.default_rng(3)
    for seed, budget in ((0, 2.0), (1, 1.6), (2, 2.5)):
        lone = LoneWorld(ExploreWorld(load("explore", task_kwargs={
            "random": seed, "budget": budget, "budget_kind": "energy", "energy_model": model, "reading_time": 2.0,
            "reading_power": 20.0})))
        lone.reset()
        arrivals = drive_random_segments(lone, rng, 1, 0.0)
        task = lone.world.environment.task
        assert arrivals[-1].retired  # it spent all but its reserve, and never more than its budget:
        assert budget - task.reserve.total / WH < lone.energies[0] <= budget
        assert sum(a.energy for a in arrivals) == pytest.approx(lone.energies[0], rel=1e-12)
        periods = reading_periods(2.0, 0.04)
        for a in arrivals:  # each reading: 2 s of the avionics and the sensor, and the servos holding
            assert (60.0 + 20.0) * periods * 0.04 / WH <= a.reading_energy <= task.reserve.reading / WH
        assert lone.physics_summary()["energy"] == [lone.energies[0]]
        lone.close()
    share = BudgetShare(4.0, 2, "per-rover", "energy")
    team = MujocoFleet(load("fleet_explore", task_kwargs={"random": 4, "rovers": 2, "budget": share,
                                                          "energy_model": model, "reading_time": 1.0,
                                                          "reading_power": 20.0}))
    team.reset()
    arrivals = drive_random_segments(team, rng, 2, team.task.retire_floor)
    assert np.all(team.energies <= share.share)
    for k in range(2):
        mine = [a for a in arrivals if a.rover == k]
        assert mine[-1].retired and sum(a.energy for a in mine) == pytest.approx(team.energies[k], rel=1e-12)
    assert [r["energy"] for r in team.physics_summary()["per_rover"]] == team.energies.tolist()
    team.close()


def test_a_team_refuses_a_shared_energy_budget_in_one_line():
    from rover_env.fleet_explore import FleetExplore

    with pytest.raises(ValueError, match=r"^an energy budget cannot be shared by a team of 2 \(batteries are not "
                                         r"shared\); use per-rover sharing$"):
        FleetExplore(rovers=2, budget=20.0, sharing="team", budget_kind="energy")


def one_metre_turns(world, rng, segments):
    """Drive ``segments`` one-metre segments, each turning up to 90 degrees from the last."""
    heading = 0.0
    for _ in range(segments):
        heading += rng.uniform(-math.pi / 2, math.pi / 2)
        start = world.positions[0]
        end = np.clip(start + np.array([math.cos(heading), math.sin(heading)]), 0.5, 19.5)
        world.commit(0, start + np.linspace(0.0, 1.0, 32)[:, None] * (end - start))
        world.advance()


def test_typical_driving_draws_about_160_w_and_empties_the_battery_in_about_three_hours():
    from rover_env.rover import ExploreWorld, load

    lone = LoneWorld(ExploreWorld(load("explore", task_kwargs={"random": 0, "budget": 1000.0})))
    lone.reset()
    one_metre_turns(lone, np.random.default_rng(0), 40)  # the heading-and-speed controller on procedural terrain
    watts = lone.energies[0] * WH / lone.mission_time()
    assert 140.0 <= watts <= 180.0 and 2.7 <= BATTERY_WH / watts <= 3.4
    lone.close()


def test_a_reading_holds_the_rover_still_for_its_time_at_its_power():
    from rover_env.rover import ExploreWorld, load

    steps = {}
    for reading_time in (0.0, 2.0):
        lone = LoneWorld(ExploreWorld(load("explore", task_kwargs={"random": 5, "budget": 50.0, "terrain": "flat",
                                                                    "reading_time": reading_time,
                                                                    "reading_power": 20.0})))
        lone.reset()
        lone.commit(0, np.linspace([10.0, 10.0], [12.0, 11.0], 32))
        steps[reading_time] = (lone.advance(), lone.energies[0])
        lone.close()
    (instant, drawn), (held, drawn_held) = steps[0.0], steps[2.0]
    assert held.time - instant.time == pytest.approx(2.0, abs=1e-9) and instant.reading_energy == 0.0
    assert abs(held.distance - instant.distance) < 1e-3  # it stood still on the flat
    assert held.reading_energy == pytest.approx((60.0 + 20.0) * 2.0 / WH, rel=1e-3)
    assert drawn_held - drawn == pytest.approx(held.reading_energy, rel=1e-9) and held.energy == drawn_held


def mujoco(field, seed, *, starts, budget, num_initial, sensor_noise_std, min_step_length, terrain,
           energy_model=None, reading_time=0.0, reading_power=0.0):
    """The MuJoCo world as evaluation's registry builds it: the lone task or the team's."""
    from rover_env.fleet_explore import MujocoFleet
    from rover_env.rover import ExploreWorld, load

    settings = {"field": field, "terrain": terrain, "random": seed, "num_initial": num_initial,
                "sensor_noise_std": sensor_noise_std, "min_step_length": min_step_length,
                "energy_model": energy_model, "reading_time": reading_time, "reading_power": reading_power}
    if len(starts) == 1:
        return LoneWorld(ExploreWorld(load("explore", task_kwargs={**settings, "budget": budget.budget,
                                                                    "budget_kind": budget.kind, "start": starts[0]})))
    return MujocoFleet(load("fleet_explore", task_kwargs={**settings, "rovers": len(starts), "starts": starts,
                                                          "budget": budget}))


def test_the_contract_checker_passes_the_mujoco_world_on_an_energy_budget():
    spec = WorldSpec(factory=mujoco, max_rovers=8, terrain=True, filmable=True, budget_kinds=BUDGET_KINDS)
    check_world(spec, default_field(), steps=2, energy_model=LinearEnergy(), energy_budget=0.9)
