"""The MuJoCo team task ``fleet_explore``: ``K`` Husky rovers on one Mars heightfield, sharing
the hidden field, the sensor model and the travel budget, each driven by its own
heading-and-speed controller (:mod:`rover_env.controller`).

The scene is composed with PyMJCF from the lone rover's two files: ``mars_world.xml`` without
its ``husky.xml`` include, and ``K`` copies of ``husky.xml`` attached, each on its own free
joint (the task places them at their starts). Rover ``k``'s names carry the prefix ``rover{k}/`` (``rover0/chassis``,
``rover0/left``, ``rover0/chase``); ``userdata[5k]`` and ``userdata[5k + 1]`` hold its chassis
distance and its rims' distance while it drives (from a commit until it stops, its reading
included), integrated as the lone rover's are, ``userdata[5k + 2]`` how far it moved while
parked (creeping on a slope, or pushed), which spends no budget, and ``userdata[5k + 3]`` and
``userdata[5k + 4]`` the electrical energy (J) it drew while driving and while parked (its
servos holding, its avionics on): only the first spends an energy budget (the wait for a
plan is not simulated, for a lone rover either). The rovers are real bodies: they can collide, and
every contact between two of them is logged (:attr:`FleetPhysics.contact_events`).

The dm_env interface. Action: ``(K, 32, 2)`` waypoints, one segment per rover, metres inside
the domain. A step gives each rover that is *ready* (stopped, awaiting a segment) the segment
in its rows and runs the world until at least one rover has stopped again; the rovers already
driving ignore their rows, and a ready rover whose waypoints all lie within the controller's
goal tolerance of where it is (clipped to the domain) holds (waits) until a later step, as
does one with less than ``min_step_length`` of budget to commit (until a teammate's claim
falls, or it retires). A rover that stops takes one reading at its stopped pose, unless it
flipped. Observations, all float64, one row a rover:

* ``position (K, 2)`` m, ``heading (K,)`` rad, ``traveled_distance (K,)`` m,
  ``remaining_budget (K,)`` m (what a ready rover may commit; for a driving one, what is left
  of its allotment), ``ready (K,)`` and ``retired (K,)`` (1 or 0);
* ``arrived (K,)``: 1 for each rover that stopped in this step; for those, ``measurement
  (K,)``, ``measurement_position (K, 2)``, ``measurement_valid (K,)`` (0 after a flip),
  ``step_distance (K,)`` m and ``step_status (K,)`` (a :data:`STEP_STATUS` code); 0 elsewhere;
* ``initial_positions (N0, 2)``, ``initial_values (N0,)``: the seed readings, free of travel;
* ``mission_time (1,)`` s since the reset and ``rover_contacts (1,)``: the contacts between
  rovers so far.

Reward: the sum of the readings taken in the step. The episode ends (LAST, discount 0) once
every rover has retired: flipped, or stopped with less than ``min_step_length`` of the budget
that can ever come to it (its share's remainder; or the team's, once no teammate drives: a
driving teammate's claim may still fall).

The budget is hard for the team (:class:`rover_env.contract.BudgetShare`), as in :class:`rover_env.fleet.KinematicFleet`. A rover that
commits a segment of length ``L`` is allotted ``min(1.1 L + 0.3 m, what it may commit)``: the
team's budget less every teammate's claim (``team``), or its own share ``B / K`` less its
distance (``per-rover``). A driving rover's claim is where its allotment ends; its controller
brakes so it never travels past it, and once it stops, its claim falls to the distance it
really drove. So the team's distance never exceeds ``B`` (unless a collision carries a rover
past its claim: the planners' separation keeps the rovers apart).

:class:`MujocoFleet` is this task as a :class:`rover_env.contract.MissionWorld`, for the mission loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from . import _gl  # noqa: F401  (the GL backend, before dm-control loads)
from dm_control import mjcf
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from . import terrain as terrain_lib
from .controller import GOAL_TOLERANCE, HeadingSpeedController
from .explore_interface import SEGMENT_SAMPLES, STEP_STATUS, explore_action_spec, validate_action
from .fields import ScalarField, default_field
from .contract import Arrival, BudgetShare
from .fleet import MAX_ROVERS, ROVER_COLOURS, default_starts, starts_problem
from .energy import WH, check_reading, reading_periods, retirement_floor
from .motion import SENSOR_NOISE_STD, read, sobol_points
from .rover import (ASSETS, BRAKE_LIMIT, CONTROL_PERIOD, MAX_RIM_SPEED, SETTLE_TIME, STOP_SPEED, SUITE, WHEEL_RADIUS,
                    WHEELS, WORLD_XML, DriveMonitor, ModelError, TerrainPhysics, _first_line, stop_speed_bound)

HUSKY_XML = ASSETS / "husky.xml"
ALLOTMENT_FACTOR, ALLOTMENT_RESERVE = 1.1, 0.3  # a committed segment's allotment: 1.1 L + 0.3 m
CONTACT_RANGE = 1.4  # m: chassis centres farther apart than this cannot touch (a Husky spans 1.14 m)
CONTACT_GAP = 0.5  # s: touches of two rovers closer in time than this are one contact
USERDATA_PER_ROVER = 5  # distance, rims, parked distance, energy while driving, energy while parked



def fleet_model(rovers: int) -> mjcf.RootElement:
    """The team's scene as a PyMJCF model: the Mars world with ``rovers`` Huskies, rover ``k``
    in the colour ``ROVER_COLOURS[k]`` (placed at the origin; the task places them)."""
    for path in (WORLD_XML, HUSKY_XML):
        if not path.is_file():
            raise ModelError(f"MJCF file {path} is missing; reinstall rover-ipp (assets ship with it)")
    include = f'<include file="{HUSKY_XML.name}"/>'
    text = WORLD_XML.read_text()
    if include not in text:
        raise ModelError(f"MJCF file {WORLD_XML} is not a rover world: it does not include {HUSKY_XML.name}")
    try:
        world = mjcf.from_xml_string(text.replace(include, ""), model_dir=str(ASSETS))
        for k in range(rovers):
            husky = mjcf.from_path(str(HUSKY_XML))
            husky.model = f"rover{k}"
            chassis = husky.find("body", "chassis")
            chassis.freejoint.remove()  # a free joint must sit on a body of the world: the frame's
            chassis.pos = [0.0, 0.0, 0.0]
            husky.find("geom", "chassis").rgba = [*ROVER_COLOURS[k], 1.0]
            husky.find("geom", "top_plate").rgba = [*(0.8 * c for c in ROVER_COLOURS[k]), 1.0]  # seen from above
            frame = world.attach(husky)
            frame.add("freejoint", name="root")
        world.size.nuserdata = USERDATA_PER_ROVER * rovers
    except Exception as err:
        raise ModelError(f"MJCF files {WORLD_XML} and {HUSKY_XML} do not compose a team: {_first_line(err)}") from None
    return world


def read_fleet_model(rovers: int) -> "FleetPhysics":
    """Compile the team's scene (:func:`fleet_model`) into a :class:`FleetPhysics`."""
    world = fleet_model(rovers)
    try:
        physics = FleetPhysics.from_xml_string(world.to_xml_string(), assets=world.get_assets())
    except Exception as err:
        raise ModelError(f"the team's scene of {WORLD_XML} and {HUSKY_XML} does not compile: {_first_line(err)}") from None
    physics.set_albedo(terrain_lib.albedo_texture())
    return physics


@dataclass(frozen=True)
class RoverIndex:
    """Where each rover's state lives in the model: ``(K,)`` or ``(K, m)`` integer arrays."""

    chassis: np.ndarray  # body ids of rover{k}/chassis
    xy: np.ndarray  # (K, 2) qpos addresses of the free joint's x, y
    quat: np.ndarray  # (K,) qpos address of its quaternion
    vxy: np.ndarray  # (K, 2) qvel addresses of its linear x, y velocity
    wheels: np.ndarray  # (K, 4) qpos addresses of the wheel angles (WHEELS' order)
    actuators: np.ndarray  # (K, 2) the left and right actuators
    gyro: np.ndarray  # (K,) sensordata address of the chassis gyro's z
    wheel_speed: np.ndarray  # (K, 4) sensordata addresses of the wheel speeds
    geom_rover: np.ndarray  # (ngeom,) the rover each geom belongs to, -1 for the world's


class FleetPhysics(TerrainPhysics):
    """The team's physics with per-rover accessors (rover ``k`` in ``0 .. K-1``). Positions in
    metres, world frame; speeds in m/s."""

    CHASE_CAMERA = "rover0/chase"  # the chase camera a video's ``chase`` view uses

    @property
    def index(self) -> RoverIndex:
        if getattr(self, "_index", None) is None:
            self._index = self._build_index()
        return self._index

    def _build_index(self) -> RoverIndex:
        model = self.model
        rovers = model.nuserdata // USERDATA_PER_ROVER

        def ids(names, kind):
            return np.array([[model.name2id(f"rover{k}/{n}", kind) for n in names] for k in range(rovers)])

        chassis = ids(["chassis"], "body")[:, 0]
        free = model.body_jntadr[model.body_rootid[chassis]]
        qpos, dof = model.jnt_qposadr[free], model.jnt_dofadr[free]
        wheel_joints = ids(WHEELS, "joint")
        sensor_adr = model.sensor_adr
        roots = {int(model.body_rootid[b]): k for k, b in enumerate(chassis)}
        return RoverIndex(
            chassis=chassis, xy=np.stack([qpos, qpos + 1], axis=1), quat=qpos + 3,
            vxy=np.stack([dof, dof + 1], axis=1), wheels=model.jnt_qposadr[wheel_joints],
            actuators=ids(["left", "right"], "actuator"),
            gyro=sensor_adr[ids(["chassis_gyro"], "sensor")[:, 0]] + 2,
            wheel_speed=sensor_adr[ids([f"{w}_speed" for w in WHEELS], "sensor")],
            geom_rover=np.array([roots.get(int(model.body_rootid[b]), -1) for b in model.geom_bodyid]))

    @property
    def rovers(self) -> int:
        return len(self.index.chassis)

    def positions(self) -> np.ndarray:
        """``(K, 2)`` chassis positions x, y."""
        return self.data.qpos[self.index.xy].copy()

    def yaws(self) -> np.ndarray:
        """``(K,)`` headings of the chassis' x axes in the horizontal plane, rad."""
        xmat = self.data.xmat[self.index.chassis]
        return np.arctan2(xmat[:, 3], xmat[:, 0])

    def upright(self) -> np.ndarray:
        """``(K,)`` vertical component of each chassis' z axis: 1 upright, < 0 upside down."""
        return self.data.xmat[self.index.chassis, 8].copy()

    def speeds(self) -> np.ndarray:
        """``(K,)`` horizontal speeds of the chassis."""
        v = self.data.qvel[self.index.vxy]
        return np.hypot(v[:, 0], v[:, 1])

    def yaw_rates(self) -> np.ndarray:
        """``(K,)`` rad/s about each chassis' z axis."""
        return self.data.sensordata[self.index.gyro].copy()

    def wheel_speeds(self, rover: int) -> np.ndarray:
        """``(4,)`` rover ``rover``'s rim speeds, in WHEELS' order."""
        return self.data.sensordata[self.index.wheel_speed[rover]] * WHEEL_RADIUS

    def traveled_distances(self) -> np.ndarray:
        """``(K,)`` horizontal distance each chassis has moved while driving since the episode
        began, m."""
        return self.data.userdata[0::USERDATA_PER_ROVER].copy()

    def rim_distances(self) -> np.ndarray:
        """``(K,)`` distance each rover's rims rolled while driving since the episode began (the
        mean over its four wheels), m."""
        return self.data.userdata[1::USERDATA_PER_ROVER].copy()

    def parked_distances(self) -> np.ndarray:
        """``(K,)`` horizontal distance each chassis has moved while parked (creeping on a slope,
        or pushed by a teammate), m: no rover spends budget on it."""
        return self.data.userdata[2::USERDATA_PER_ROVER].copy()

    def energies(self) -> np.ndarray:
        """``(K,)`` Wh each rover has drawn while driving (from a commit until it stopped and
        read) since the episode began: what an energy budget spends."""
        return self.data.userdata[3::USERDATA_PER_ROVER] / WH

    def parked_energies(self) -> np.ndarray:
        """``(K,)`` Wh each rover has drawn while parked (awaiting a segment): no budget's."""
        return self.data.userdata[4::USERDATA_PER_ROVER] / WH

    @property
    def payload_powers(self) -> np.ndarray:
        """``(K,)`` W each rover draws on top of its drive train and avionics (a reading's
        sensor); the task sets a rover's while it reads."""
        if getattr(self, "_payload_powers", None) is None or len(self._payload_powers) != self.rovers:
            self._payload_powers = np.zeros(self.rovers)
        return self._payload_powers

    def set_rim_speeds(self, rover: int, left: float, right: float) -> None:
        """Command rover ``rover``'s left and right rim speeds in m/s (clipped to +-1 m/s)."""
        left_id, right_id = self.index.actuators[rover]
        self.data.ctrl[left_id] = np.clip(left, -MAX_RIM_SPEED, MAX_RIM_SPEED) / WHEEL_RADIUS
        self.data.ctrl[right_id] = np.clip(right, -MAX_RIM_SPEED, MAX_RIM_SPEED) / WHEEL_RADIUS

    def step(self, nstep: int = 1, driving: np.ndarray | None = None) -> None:
        """Advance ``nstep`` physics steps, integrating the distances and the energy of the
        rovers ``driving`` (``(K,)`` bool, default all) as the lone rover's
        :meth:`rover_env.rover.Physics.step` does, and the others' motion and energy as
        :meth:`parked_distances` and :meth:`parked_energies`; and log each new contact
        between two rovers (checked every step while two chassis are within
        :data:`CONTACT_RANGE`)."""
        index, data = self.index, self.data
        qpos, userdata = data.qpos, data.userdata
        driving = np.ones(len(index.chassis), dtype=bool) if driving is None else np.asarray(driving, dtype=bool)
        distance, parked = userdata[0::USERDATA_PER_ROVER], userdata[2::USERDATA_PER_ROVER]
        force, velocity, sides = data.actuator_force, data.actuator_velocity, index.actuators
        forces, speeds = np.empty((nstep, *sides.shape)), np.empty((nstep, *sides.shape))
        wheels = qpos[index.wheels]
        xy = qpos[index.xy]
        watch = self._rovers_within(CONTACT_RANGE, xy)
        for i in range(nstep):
            speeds[i] = velocity[sides]  # dm-control's step leaves the velocities of the state it ends in
            super().step()
            forces[i] = force[sides]  # the forces this step applied, from the state it began in
            moved = qpos[index.xy]
            step = np.hypot(moved[:, 0] - xy[:, 0], moved[:, 1] - xy[:, 1])
            distance += step * driving  # adding 0.0 leaves a value as it was, bit for bit
            parked += step * ~driving
            xy = moved
            if watch:
                self._log_contacts()
        rolled = WHEEL_RADIUS * np.abs(qpos[index.wheels] - wheels).sum(axis=1) / 4.0
        userdata[1::USERDATA_PER_ROVER] += rolled * driving
        drivetrain = self.drivetrain
        watts = (drivetrain.side_power(forces, speeds).sum(axis=(0, 2))
                 + nstep * (drivetrain.avionics_power + self.payload_powers))
        joules = watts * self.model.opt.timestep
        userdata[3::USERDATA_PER_ROVER] += joules * driving
        userdata[4::USERDATA_PER_ROVER] += joules * ~driving

    @staticmethod
    def _rovers_within(reach: float, xy: np.ndarray) -> bool:
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        return bool((gaps[np.triu_indices(len(xy), 1)] < reach).any())

    def touching(self) -> set:
        """The pairs ``(i, j)``, ``i < j``, of rovers in contact now."""
        ncon = self.data.ncon
        if ncon == 0:
            return set()
        contact = self.data.contact
        a = self.index.geom_rover[contact.geom1[:ncon]]
        b = self.index.geom_rover[contact.geom2[:ncon]]
        pairs = (a >= 0) & (b >= 0) & (a != b)
        return {(int(min(i, j)), int(max(i, j))) for i, j in zip(a[pairs], b[pairs])}

    def _log_contacts(self) -> None:
        now = float(self.data.time)
        events, last = self.contact_events, self._last_touch
        for pair in sorted(self.touching()):
            if pair not in last or now - last[pair][0] > CONTACT_GAP:
                events.append({"rovers": list(pair), "time": now, "duration": 0.0})
                last[pair] = (now, events[-1])
            else:
                event = last[pair][1]
                event["duration"] = now - event["time"]
                last[pair] = (now, event)

    @property
    def contact_events(self) -> list:
        """Each contact between two rovers since :meth:`settle`: ``{"rovers": [i, j], "time": s,
        "duration": s}``, from when they began to touch (physics time) until they last touched;
        touches less than :data:`CONTACT_GAP` apart are one contact."""
        if getattr(self, "_contact_events", None) is None:
            self._contact_events, self._last_touch = [], {}
        return self._contact_events

    def place_rovers(self, positions: np.ndarray, yaws: np.ndarray) -> None:
        """Put the rovers at rest on the ground at ``positions (K, 2)``, facing ``yaws (K,)``."""
        index = self.index
        ground = terrain_lib.height_at(self.terrain_heights(), np.asarray(positions, dtype=float))
        with self.reset_context():
            for k, (position, yaw) in enumerate(zip(positions, yaws)):
                self.data.qpos[index.xy[k]] = position
                self.data.qpos[index.xy[k, 1] + 1] = float(ground[k]) + WHEEL_RADIUS + 0.08
                self.data.qpos[index.quat[k]:index.quat[k] + 4] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            self.data.qvel[:] = 0.0
            self.data.ctrl[:] = 0.0

    def settle(self, seconds: float = SETTLE_TIME) -> None:
        """Rest every rover on the terrain for ``seconds``, then zero the distances, the
        energies and the contact log."""
        self.data.ctrl[:] = 0.0
        self.step(int(round(seconds / self.timestep())))
        self.data.userdata[:] = 0.0
        self._contact_events, self._last_touch = [], {}


@dataclass
class _Drive:
    """A rover's segment under way: its controller, where its allotment ends (m of its own
    distance), when it ends (:class:`~rover_env.rover.DriveMonitor`), its pose trace, and, once
    it brakes, why; once it has stopped, the control periods of its reading still to hold and
    the energy (Wh) it had drawn when the reading began."""

    controller: HeadingSpeedController
    claim: float
    monitor: DriveMonitor
    distance_at_start: float
    path: list
    energy_at_start: float = 0.0
    status: str | None = None
    braking_since: float | None = None
    brake_allowance: float = BRAKE_LIMIT  # s its brake may last: an energy budget's reserve sets it
    reading_left: int | None = None
    energy_at_reading: float | None = None


class FleetExplore(base.Task):
    """IPP with a team of rovers (see the module docstring).

    Args:
        field: the hidden field; rovers: ``K`` (1 to 8); starts: ``(K, 2)`` m inside the
            field's domain, at least 1.5 m apart (default :func:`rover_env.fleet.default_starts`);
        budget: ``B``, m (or Wh, ``budget_kind="energy"``); sharing: ``"team"`` or
            ``"per-rover"`` (or ``budget`` a whole :class:`~rover_env.contract.BudgetShare`,
            whose kind then rules); an energy budget is per rover: batteries are not shared;
        num_initial, sensor_noise_std, min_step_length, terrain, energy_model, reading_time,
            reading_power: as :class:`rover_env.rover.Explore`'s.

    With an energy budget a rover's drive stops (status ``budget``) before a control period
    after which less than its reserve's brake and reading would be left
    (:class:`~rover_env.energy.EnergyReserve`), so no rover's measured energy exceeds its
    share; it is allotted no distance, and retires with less than ``energy_model.floor(
    min_step_length)`` Wh left, or less than the whole reserve.

    Besides the dm_env interface: :meth:`commit` (what a step's action does for one rover),
    :meth:`claims`, :meth:`budget_left`, :meth:`committed`, :attr:`last_arrivals` and
    :attr:`tick_callbacks`, called as ``f(physics)`` every control period.
    """

    def __init__(self, field: ScalarField | None = None, rovers: int = 2, starts=None, budget: float | BudgetShare = 200.0,
                 sharing: str = "team", num_initial: int = 3, sensor_noise_std: float = SENSOR_NOISE_STD,
                 min_step_length: float = 0.3, terrain="procedural", random=None, *, budget_kind: str = "distance",
                 energy_model=None, reading_time: float = 0.0, reading_power: float = 0.0):
        self.field = field or default_field()
        self.domain = np.asarray(self.field.domain, dtype=float)
        if not (isinstance(rovers, (int, np.integer)) and 1 <= rovers <= MAX_ROVERS):
            raise ValueError(f"rovers must be an integer from 1 to {MAX_ROVERS}, got {rovers!r}")
        share = budget if isinstance(budget, BudgetShare) else BudgetShare(budget, int(rovers), sharing, budget_kind)
        if not (math.isfinite(share.budget) and share.budget > 0):
            raise ValueError(f"budget must be a finite number > 0 {share.unit}, got {share.budget}")
        check_reading(reading_time, reading_power)
        self.energy_model, self.reading_time, self.reading_power = energy_model, float(reading_time), float(reading_power)
        if share.rovers != rovers:
            raise ValueError(f"the budget is shared by {share.rovers} rovers, the task has {rovers}")
        problem = terrain_lib.domain_fit_problem(self.domain)
        starts = default_starts(self.domain, rovers) if starts is None else np.asarray(starts, dtype=float)
        if problem is None and starts.shape != (rovers, 2):
            problem = f"starts must be ({rovers}, 2) positions for {rovers} rovers, got shape {starts.shape}"
        problem = problem or starts_problem(starts, self.domain)
        if problem is not None:
            raise ValueError(problem)
        self.rovers, self.starts, self.share = int(rovers), starts, share
        self.budget, self.sharing = float(share.budget), share.sharing
        self.num_initial, self.sensor_noise_std = num_initial, sensor_noise_std
        self.min_step_length, self.terrain = min_step_length, terrain
        self.tick_callbacks: list = []
        self.last_arrivals: list[Arrival] = []
        super().__init__(random=random)

    # dm_env -------------------------------------------------------------------------------------
    def action_spec(self, physics):
        one = explore_action_spec(self.domain)
        shape = (self.rovers, *one.shape)
        return specs.BoundedArray(shape, np.float64, np.broadcast_to(one.minimum, shape),
                                  np.broadcast_to(one.maximum, shape), name="team_waypoints")

    def observation_spec(self, physics):
        k = self.rovers
        shapes = OrderedDict(
            position=(k, 2), heading=(k,), traveled_distance=(k,), remaining_budget=(k,), ready=(k,), retired=(k,),
            arrived=(k,), measurement=(k,), measurement_position=(k, 2), measurement_valid=(k,),
            step_distance=(k,), step_status=(k,), initial_positions=(self.num_initial, 2),
            initial_values=(self.num_initial,), mission_time=(1,), rover_contacts=(1,))
        return OrderedDict((name, specs.Array(shape, np.float64, name=name)) for name, shape in shapes.items())

    def initialize_episode(self, physics: FleetPhysics) -> None:
        if physics.rovers != self.rovers:
            raise ValueError(f"the physics holds {physics.rovers} rovers, the task {self.rovers}")
        physics.set_terrain(terrain_lib.terrain_heights(self.terrain, self.random))
        physics.place_rovers(self.starts, np.zeros(self.rovers))
        physics.settle()
        sobol_rng = np.random.default_rng(self.random.randint(2**31))
        self._initial_positions = sobol_points(self.domain, self.num_initial, sobol_rng)
        self._initial_values = self._read(self._initial_positions)
        self._start_time = float(physics.data.time)
        self._drives: dict[int, _Drive] = {}
        self._retired = np.zeros(self.rovers, dtype=bool)
        self._flipped = np.zeros(self.rovers, dtype=bool)
        self.last_arrivals = []
        self.reserve = physics.energy_reserve(self.reading_time, self.reading_power)
        physics.payload_powers[:] = 0.0
        super().initialize_episode(physics)

    @property
    def retire_floor(self) -> float:
        """The budget left below which a stopped rover may not commit, in the budget's unit:
        ``min_step_length`` m, or the energy of such a segment (``energy_model.floor``) and at
        least the whole reserve, Wh."""
        return retirement_floor(self.share.kind, self.min_step_length, self.energy_model, self.reserve.total / WH)

    def before_step(self, action, physics: FleetPhysics) -> None:
        waypoints = validate_action(self.action_spec(physics), action)
        positions = np.clip(physics.positions(), self.domain[:, 0], self.domain[:, 1])
        for k in self.ready():
            if self.budget_left(physics, k) < self.retire_floor:
                continue  # it holds until a teammate's claim falls, or it retires
            if np.linalg.norm(waypoints[k] - positions[k], axis=1).max() > GOAL_TOLERANCE:
                self.commit(physics, k, waypoints[k])
        self.last_arrivals = self.advance(physics)

    def get_observation(self, physics: FleetPhysics) -> OrderedDict:
        k = self.rovers
        arrived, value, where, valid = np.zeros(k), np.zeros(k), np.zeros((k, 2)), np.zeros(k)
        step_distance, step_status = np.zeros(k), np.zeros(k)
        for a in self.last_arrivals:
            arrived[a.rover], step_distance[a.rover], step_status[a.rover] = 1.0, a.distance, STEP_STATUS[a.status]
            if a.status != "flipped":
                value[a.rover], where[a.rover], valid[a.rover] = a.value, a.position, 1.0
        ready = np.zeros(k)
        ready[self.ready()] = 1.0
        return OrderedDict(
            position=physics.positions(), heading=physics.yaws(), traveled_distance=physics.traveled_distances(),
            remaining_budget=np.array([self.budget_left(physics, j) for j in range(k)]), ready=ready,
            retired=self._retired.astype(float), arrived=arrived, measurement=value, measurement_position=where,
            measurement_valid=valid, step_distance=step_distance, step_status=step_status,
            initial_positions=self._initial_positions.copy(), initial_values=self._initial_values.copy(),
            mission_time=np.array([self.mission_time(physics)]),
            rover_contacts=np.array([float(len(physics.contact_events))]))

    def get_reward(self, physics: FleetPhysics) -> float:
        return float(sum(a.value for a in self.last_arrivals if a.status != "flipped"))

    def get_termination(self, physics: FleetPhysics):
        return 0.0 if self._retired.all() else None

    # the team's budget ----------------------------------------------------------------------------
    def claims(self, physics: FleetPhysics) -> np.ndarray:
        """``(K,)`` m each rover holds of the budget: a driving rover's allotment's end, a
        stopped rover's distance."""
        claims = physics.traveled_distances()
        for k, drive in self._drives.items():
            claims[k] = max(claims[k], drive.claim)
        return claims

    def budget_left(self, physics: FleetPhysics, rover: int) -> float:
        """Metres rover ``rover`` may commit now if it is stopped (the team's budget less every
        rover's claim, or its share less its distance); for a driving rover, the metres left
        of its allotment. With an energy budget: the Wh left of its share, driving or not."""
        if self.share.kind == "energy":
            return self.share.left(physics.energies(), rover)
        if rover in self._drives:
            return max(self._drives[rover].claim - float(physics.traveled_distances()[rover]), 0.0)
        return self.share.left(self.claims(physics), rover)

    def ready(self) -> list[int]:
        """The rovers stopped and awaiting a segment."""
        return [k for k in range(self.rovers) if k not in self._drives and not self._retired[k]]

    def committed(self, rover: int) -> np.ndarray | None:
        """``(M, 2)`` the segment rover ``rover`` is driving (from where it began), or None."""
        drive = self._drives.get(rover)
        return None if drive is None else drive.controller.points.copy()

    def commit(self, physics: FleetPhysics, rover: int, waypoints: np.ndarray) -> None:
        """Send the ready rover ``rover`` along ``waypoints (W, 2)`` m from now, with its
        allotment of the budget; the physics does not move."""
        if rover not in self.ready():
            raise ValueError(f"rover {rover} is not ready: it is driving or retired")
        if self.budget_left(physics, rover) < self.retire_floor:
            raise ValueError(f"rover {rover} may commit {self.budget_left(physics, rover):.3f} {self.share.unit}, "
                             f"less than the {self.retire_floor:.3f} {self.share.unit} of a min_step_length "
                             f"{self.min_step_length} m segment: it must hold")
        controller = HeadingSpeedController()
        position = physics.positions()[rover]
        controller.reset(position, np.clip(np.asarray(waypoints, dtype=float), self.domain[:, 0], self.domain[:, 1]))
        distance = float(physics.traveled_distances()[rover])
        allotment = (min(ALLOTMENT_FACTOR * controller.length + ALLOTMENT_RESERVE, self.budget_left(physics, rover))
                     if self.share.kind == "distance" else 0.0)  # an energy budget allots no distance
        now = float(physics.data.time)
        self._drives[rover] = _Drive(
            controller=controller, claim=distance + allotment,
            monitor=DriveMonitor(controller.length, position, float(physics.yaws()[rover]), now),
            distance_at_start=distance, path=[position], energy_at_start=float(physics.energies()[rover]),
            brake_allowance=BRAKE_LIMIT if self.share.kind == "distance" else self.reserve.brake_time(
                stop_speed_bound(float(physics.speeds()[rover]), 0.0, 0.0)))

    # driving ---------------------------------------------------------------------------------------
    def advance(self, physics: FleetPhysics) -> list[Arrival]:
        """Run the world, a control period at a time, until at least one driving rover has
        stopped; their arrivals, by rover. Nothing happens (``[]``) while no rover drives."""
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        by_distance, reserve = self.share.kind == "distance", self.reserve
        while self._drives:
            positions, yaws = physics.positions(), physics.yaws()
            distances, joules_left = physics.traveled_distances(), (self.share.share - physics.energies()) * WH
            speeds = physics.speeds()
            reached = {}
            for k, drive in self._drives.items():
                if drive.status is None:
                    left = drive.claim - distances[k] if by_distance else math.inf
                    command = drive.controller.command(positions[k], yaws[k], left)
                    if not by_distance:
                        speed = stop_speed_bound(speeds[k], command.left, command.right)
                        if joules_left[k] - reserve.period < reserve.stop(speed):
                            # the next period could leave less than the brake and the reading need: brake now
                            drive.status, drive.braking_since = "budget", float(physics.data.time)
                        else:
                            drive.brake_allowance = reserve.brake_time(speed)
                if drive.status is not None:
                    physics.set_rim_speeds(k, 0.0, 0.0)
                    continue
                physics.set_rim_speeds(k, command.left, command.right)
                reached[k] = (command.reached, by_distance and left <= 0.03 + 1e-9)  # the goal; the allotment's end
            driving = np.zeros(self.rovers, dtype=bool)
            driving[list(self._drives)] = True
            physics.step(substeps, driving)
            positions, yaws, upright = physics.positions(), physics.yaws(), physics.upright()
            speeds, yaw_rates, now = physics.speeds(), physics.yaw_rates(), float(physics.data.time)
            stopped = []
            for k, drive in self._drives.items():
                drive.path.append(positions[k])
                if drive.status is None:
                    drive.status = drive.monitor.ended(*reached[k], positions[k], yaws[k], upright[k],
                                                       lambda k=k: physics.wheel_speeds(k), now)
                    if drive.status is not None:
                        drive.braking_since = now
                elif drive.reading_left is not None:  # reading, held still
                    drive.reading_left -= 1
                    if drive.reading_left <= 0:
                        stopped.append(k)
                elif (speeds[k] < STOP_SPEED and abs(yaw_rates[k]) < 0.05) or now - drive.braking_since >= drive.brake_allowance:
                    if drive.status == "flipped" or reading_periods(self.reading_time, CONTROL_PERIOD) == 0:
                        stopped.append(k)
                    else:  # it has stopped: hold still for the reading, its sensor on
                        drive.reading_left = reading_periods(self.reading_time, CONTROL_PERIOD)
                        drive.energy_at_reading = float(physics.energies()[k])
                        physics.payload_powers[k] = self.reading_power
            for callback in self.tick_callbacks:
                callback(physics)
            if stopped:
                arrivals = [self._arrive(physics, k) for k in sorted(stopped)]
                # a rover's retirement may depend on teammates stopped at the same time
                return [dataclasses.replace(a, retired=bool(self._retired[a.rover])) for a in arrivals]
        return []

    def _arrive(self, physics: FleetPhysics, rover: int) -> Arrival:
        drive = self._drives.pop(rover)
        physics.payload_powers[rover] = 0.0
        position = physics.positions()[rover]
        value = float("nan") if drive.status == "flipped" else float(self._read(position[None])[0])
        self._flipped[rover] |= drive.status == "flipped"
        self._update_retired(physics)
        energy = float(physics.energies()[rover])
        return Arrival(rover=rover, position=position, value=value, path=np.array(drive.path),
                       distance=float(physics.traveled_distances()[rover]) - drive.distance_at_start,
                       status=drive.status, time=self.mission_time(physics), retired=bool(self._retired[rover]),
                       energy=energy - drive.energy_at_start,
                       reading_energy=0.0 if drive.energy_at_reading is None else energy - drive.energy_at_reading)

    def _update_retired(self, physics: FleetPhysics) -> None:
        """A stopped rover retires once it has flipped, or once less than ``min_step_length``
        can ever come to it: of its share, or of the team's budget less every distance
        driven (teammates' claims are released as they stop, so while one drives a rover
        short of budget now is not yet retired); with an energy budget, once less than
        :attr:`retire_floor` Wh of its share is left."""
        used = physics.traveled_distances() if self.share.kind == "distance" else physics.energies()
        floor = self.retire_floor
        for k in range(self.rovers):
            if k in self._drives:
                continue
            self._retired[k] = self._flipped[k] or self.share.share - self.share.spent(used, k) < floor

    def mission_time(self, physics: FleetPhysics) -> float:
        return float(physics.data.time) - self._start_time

    def _read(self, points: np.ndarray) -> np.ndarray:
        return read(self.field, points, self.random, self.sensor_noise_std)


@SUITE.add("ipp")
def fleet_explore(random=None, environment_kwargs=None, rovers: int = 2, **task_kwargs):
    """IPP with ``rovers`` rovers sharing one belief's readings and one budget; the episode
    ends when every rover has retired."""
    task = FleetExplore(rovers=rovers, random=random, **task_kwargs)
    physics = read_fleet_model(task.rovers)
    # n_sub_steps=0: the task's before_step runs the world until a rover stops.
    return control.Environment(physics, task, time_limit=float("inf"), n_sub_steps=0, **(environment_kwargs or {}))


class MujocoFleet:
    """The ``fleet_explore`` task as a :class:`rover_env.contract.MissionWorld`: the dm-control
    Environment (``environment``) with the team loop's accessors. ``commit`` sends a rover at
    once; ``advance`` steps the environment (every ready rover holding) when no arrival is
    pending, and hands out the arrivals of one step one at a time, by rover, a rover counting
    as committed until its arrival is handed out."""

    segment_samples = SEGMENT_SAMPLES

    def __init__(self, environment: control.Environment):
        self.environment = environment
        self.task: FleetExplore = environment.task
        self.physics: FleetPhysics = environment.physics
        self._pending: list[Arrival] = []
        self._segments: dict[int, np.ndarray] = {}

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        observation = self.environment.reset().observation
        self._pending, self._segments = [], {}
        return observation["initial_positions"], observation["initial_values"]

    @property
    def rovers(self) -> int:
        return self.task.rovers

    @property
    def positions(self) -> np.ndarray:
        return self.physics.positions()

    @property
    def headings(self) -> np.ndarray:
        return self.physics.yaws()

    @property
    def distances(self) -> np.ndarray:
        """``(K,)`` m each rover has driven or holds of the budget (its claim)."""
        return self.task.claims(self.physics)

    @property
    def energies(self) -> np.ndarray:
        """``(K,)`` Wh each rover has drawn while driving and reading (:meth:`FleetPhysics.energies`)."""
        return self.physics.energies()

    def terrain(self) -> tuple[np.ndarray, tuple]:
        """``(heights (128, 128) m, ((x0, x1), (y0, y1)) m)`` (:meth:`TerrainPhysics.terrain_grid`)."""
        return self.physics.terrain_grid()

    @property
    def energy_reserve(self) -> float:
        """Wh of each rover's share the task keeps back for a brake and the reading (0 with a
        distance budget)."""
        return self.task.reserve.total / WH if self.task.share.kind == "energy" else 0.0

    def budget_left(self, rover: int) -> float:
        return self.task.budget_left(self.physics, rover)

    def committed(self, rover: int) -> np.ndarray | None:
        return self._segments.get(rover)

    def commit(self, rover: int, waypoints: np.ndarray) -> None:
        if rover in self._segments:
            raise ValueError(f"rover {rover} is still driving its last segment")
        self.task.commit(self.physics, rover, waypoints)
        self._segments[rover] = self.task.committed(rover)

    def advance(self) -> Arrival:
        if not self._pending:
            if not self._segments:
                raise ValueError("no rover is driving")
            hold = np.repeat(self.positions[:, None], SEGMENT_SAMPLES, axis=1)
            self.environment.step(np.clip(hold, self.task.domain[:, 0], self.task.domain[:, 1]))
            self._pending = list(self.task.last_arrivals)
        arrival = self._pending.pop(0)
        del self._segments[arrival.rover]
        return dataclasses.replace(arrival, position=arrival.position.copy())

    def mission_time(self) -> float:
        return self.task.mission_time(self.physics)

    @property
    def contact_events(self) -> list:
        return list(self.physics.contact_events)

    def physics_summary(self) -> dict:
        """The mission time (s); the team's rim distance (m) and slip (rim over chassis
        distance, minus 1), and each rover's; the energy each rover drew driving and reading
        and while parked (Wh), the drive train and the energy reserve (Wh); the contacts
        between rovers (mission seconds)."""
        physics = self.physics
        rims, chassis = physics.rim_distances(), physics.traveled_distances()
        energies, parked = physics.energies(), physics.parked_energies()
        start = float(physics.data.time) - self.mission_time()
        return {"simulated_seconds": self.mission_time(), "rim_distance": float(rims.sum()),
                "slip": _slip(rims.sum(), chassis.sum()),
                "per_rover": [{"rim_distance": float(r), "slip": _slip(r, c), "energy": float(e),
                               "parked_energy": float(p)}
                              for r, c, e, p in zip(rims, chassis, energies, parked)],
                "energy": [float(e) for e in energies], "drivetrain": physics.drivetrain.to_dict(),
                "energy_reserve": self.task.reserve.total / WH, "energy_reserve_parts": self.task.reserve.to_dict(),
                "rover_contacts": len(physics.contact_events),
                "contacts": [dict(e, time=e["time"] - start) for e in physics.contact_events]}

    def close(self) -> None:
        self.physics.free()


def _slip(rim: float, chassis: float) -> float:
    return float(rim / chassis - 1.0) if chassis > 0 else 0.0
