"""The MuJoCo rover domain, in the style of dm-control's suite: a Husky-like skid-steer rover on
a procedural Mars heightfield, with two tasks.

* ``drive``: low-level control. Action: left and right rim speeds in m/s, in [-1, 1].
  Observations: position, yaw, body velocities, wheel speeds, the field value under the rover,
  traveled distance. Reward: the (noise-free) field value under the rover.
* ``explore``: the IPP task, with the ``explore`` interface of the kinematic world
  (:mod:`rover_env.explore_interface`). One step drives the commanded waypoints with the
  heading-and-speed controller, stops, and takes one reading ``y = f(x) + N(0, sigma_n^2)``
  at the stopped pose. The budget is what the chassis really moved: the integral of its
  horizontal speed, accumulated every physics step (``Physics.traveled_distance``), the same
  measure as the planner's 2-D arc lengths. The controller brakes so the rover never travels
  past the budget. Reward: the reading. ``step_status`` says how a step ended: reached,
  timeout (the segment took longer than its allowance), stuck (wheels turning, under 5 cm of
  progress in 3 s) or flipped (which ends the episode); a step that did not reach its goal
  still measures where the rover stopped.

Build either with :func:`load` (``rover_env.load("explore", task_kwargs={"random": 3})``).
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from . import _gl  # noqa: F401  (the GL backend, before dm-control loads)
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from . import terrain as terrain_lib
from .contract import BUDGET_KINDS
from .controller import HeadingSpeedController
from .energy import (HUSKY_DRIVETRAIN, WH, WHEEL_SPEED_MARGIN, EnergyReserve, check_reading, energy_reserve, reading_periods,
                     retirement_floor)
from .explore_interface import (STEP_STATUS, explore_action_spec, explore_observation_spec,
                                validate_action)
from .cameras import ASSETS, WORLD_XML  # noqa: F401  (ASSETS: the team scene's files too)
from .fields import ScalarField, default_field
from .motion import SENSOR_NOISE_STD, read, sobol_points

WHEEL_RADIUS = 0.1651  # m
MAX_RIM_SPEED = 1.0  # m/s
CONTROL_PERIOD = 0.04  # s: 25 Hz control, 10 physics steps
SETTLE_TIME = 1.0  # s the rover rests on the terrain before an episode starts
STOP_SPEED = 0.02  # m/s: the rover counts as stopped below this
BRAKE_LIMIT = 5.0  # s a rover brakes at most before it counts as stopped
FLIPPED_UPRIGHT = 0.3  # the chassis' z axis' vertical component below which it has flipped
STUCK_WINDOW, STUCK_PROGRESS = 3.0, 0.05  # s, m
WHEELS = ("front_left", "rear_left", "front_right", "rear_right")
WHEEL_QPOS = (7, 8, 9, 10)  # the wheels' angles, after the chassis' free joint (Physics.step)

SUITE = containers.TaggedTasks()


class ModelError(RuntimeError):
    """A missing or broken MJCF file; the message names the file."""


def read_model(path: Path = WORLD_XML) -> "Physics":
    """Compile the world MJCF (it includes ``husky.xml``) into a :class:`Physics`."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"MJCF file {path} is missing; reinstall rover-ipp (assets ship with it)")
    try:
        physics = Physics.from_xml_path(str(path))
    except Exception as err:  # dm_control wraps MuJoCo's compiler errors in several types
        raise ModelError(f"MJCF file {path} does not compile: {_first_line(err)}") from None
    try:
        physics.set_albedo(terrain_lib.albedo_texture())
        for name, kind in (("terrain", "hfield"), ("chassis", "body"), ("left", "actuator"),
                           ("right", "actuator"), ("top_down", "camera"), ("chase", "camera")):
            physics.model.name2id(name, kind)
        wheel_qpos = [int(physics.model.jnt_qposadr[physics.model.name2id(n, "joint")]) for n in WHEELS]
        if wheel_qpos != list(WHEEL_QPOS) or physics.model.nuserdata < 3:
            raise ValueError(f"wheel joints must be qpos {list(WHEEL_QPOS)} and nuserdata >= 3")
    except Exception as err:
        raise ModelError(f"MJCF file {path} is not a rover world: {_first_line(err)}") from None
    return physics


@functools.lru_cache(maxsize=None)
def reserve_wh(reading_time: float, reading_power: float) -> float:
    """Wh the shipped rover keeps back of its energy share (:attr:`EnergyReserve.total`) when each
    reading takes ``reading_time`` s at ``reading_power`` W: the world spec's
    ``energy_reserve``, known before a mission builds its world."""
    return read_model().energy_reserve(reading_time, reading_power).total / WH


def _first_line(err: Exception) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


class TerrainPhysics(mujoco.Physics):
    """The Mars world's heightfield and albedo, and the rovers' electrical model, shared by the
    one-rover and the team physics."""

    drivetrain = HUSKY_DRIVETRAIN  # the electrical model step() integrates (set an instance's to change it)

    def terrain_grid(self) -> tuple[np.ndarray, tuple]:
        """``(heights (128, 128) m, ((x0, x1), (y0, y1)) m)``: the heightfield and the world
        coordinates of its outer nodes (rows along +y)."""
        return self.terrain_heights().copy(), (terrain_lib.EXTENT, terrain_lib.EXTENT)

    def energy_reserve(self, reading_time: float, reading_power: float) -> EnergyReserve:
        """The :class:`~rover_env.energy.EnergyReserve` of one rover of this model (its side
        servos' velocity gain, force limit and top speed) braking for at most
        :data:`BRAKE_LIMIT` s (and the control period its brake may begin in) and reading
        for ``reading_time`` s (whole control periods) at ``reading_power`` W."""
        model = self.model
        return energy_reserve(self.drivetrain, gain=float(np.max(model.actuator_gainprm[:, 0])),
                              force_limit=float(np.max(np.abs(model.actuator_forcerange))),
                              top_speed=float(np.max(np.abs(model.actuator_ctrlrange))),
                              wheel_radius=WHEEL_RADIUS, control_period=CONTROL_PERIOD, brake_limit=BRAKE_LIMIT,
                              reading_time=reading_periods(reading_time, CONTROL_PERIOD) * CONTROL_PERIOD,
                              reading_power=reading_power)

    def set_terrain(self, heights: np.ndarray) -> None:
        """Write ``heights: (128, 128)`` metres into the heightfield (rows along +y), and upload
        it to the render context if one exists (never creating one)."""
        heights = np.asarray(heights, dtype=float)
        if heights.shape != (terrain_lib.GRID, terrain_lib.GRID):
            raise ValueError(f"terrain must be {terrain_lib.GRID} x {terrain_lib.GRID} heights, got {heights.shape}")
        if heights.min() < 0.0 or heights.max() > terrain_lib.ELEVATION_RANGE:
            raise ValueError(f"terrain heights must lie in [0, {terrain_lib.ELEVATION_RANGE}] m")
        hfield = self.model.name2id("terrain", "hfield")
        start = self.model.hfield_adr[hfield]
        self.model.hfield_data[start:start + heights.size] = (heights / terrain_lib.ELEVATION_RANGE).ravel()
        if self._contexts is not None:  # reading physics.contexts would create one
            with self.contexts.gl.make_current() as ctx:
                ctx.call(mujoco.wrapper.mjbindings.mjlib.mjr_uploadHField, self.model.ptr,
                         self.contexts.mujoco.ptr, hfield)

    def set_albedo(self, rgb: np.ndarray) -> None:
        """Replace the terrain texture's pixels with ``rgb: (H, W, 3)`` uint8 (its size)."""
        tex = self.model.name2id("regolith", "texture")
        h, w = self.model.tex_height[tex], self.model.tex_width[tex]
        channels = self.model.tex_nchannel[tex]
        if rgb.shape != (h, w, 3) or channels != 3:
            raise ValueError(f"albedo must be ({h}, {w}, 3) uint8 for a {channels}-channel texture")
        start = self.model.tex_adr[tex]
        self.model.tex_data[start:start + rgb.size] = rgb.ravel()

    def terrain_heights(self) -> np.ndarray:
        """``(128, 128)`` current heightfield in metres."""
        hfield = self.model.name2id("terrain", "hfield")
        start = self.model.hfield_adr[hfield]
        n = terrain_lib.GRID
        return self.model.hfield_data[start:start + n * n].reshape(n, n) * terrain_lib.ELEVATION_RANGE


class Physics(TerrainPhysics):
    """The rover's physics with named accessors. Positions in metres, world frame.

    ``userdata``: ``[0]`` the chassis' horizontal distance, m; ``[1]`` the rims' distance, m;
    ``[2]`` the electrical energy drawn, J; all since the episode began (:meth:`settle` zeros
    them)."""

    CHASE_CAMERA = "chase"  # the chase camera a video's ``chase`` view uses
    payload_power = 0.0  # W drawn on top of the drive train and avionics while set (a reading's sensor)

    def position(self) -> np.ndarray:
        """``(2,)`` chassis position x, y."""
        return self.data.qpos[0:2].copy()

    def positions(self) -> np.ndarray:
        """``(1, 2)``: :meth:`position` as a team of one (:class:`~rover_env.fleet_explore.FleetPhysics`'s accessor)."""
        return self.data.qpos[0:2][None].copy()

    def height(self) -> float:
        return float(self.data.qpos[2])

    def yaw(self) -> float:
        """Heading of the chassis' x axis in the horizontal plane, rad."""
        xmat = self.named.data.xmat["chassis"]
        return math.atan2(xmat[3], xmat[0])

    def upright(self) -> float:
        """Vertical component of the chassis' z axis: 1 upright, < 0 upside down."""
        return float(self.named.data.xmat["chassis", "zz"])

    def body_velocity(self) -> np.ndarray:
        """``(3,)`` linear velocity in the chassis frame, m/s (x forward)."""
        return self.named.data.sensordata["chassis_velocity"].copy()

    def body_angular_velocity(self) -> np.ndarray:
        """``(3,)`` angular velocity in the chassis frame, rad/s."""
        return self.named.data.sensordata["chassis_gyro"].copy()

    def speed(self) -> float:
        """Horizontal speed of the chassis, m/s."""
        return float(np.hypot(self.data.qvel[0], self.data.qvel[1]))

    def wheel_speeds(self) -> np.ndarray:
        """``(4,)`` rim speeds m/s: front-left, rear-left, front-right, rear-right."""
        names = ("front_left_speed", "rear_left_speed", "front_right_speed", "rear_right_speed")
        return np.array([self.named.data.sensordata[n][0] for n in names]) * WHEEL_RADIUS

    def traveled_distance(self) -> float:
        """Horizontal distance the chassis has moved since the episode began, m."""
        return float(self.data.userdata[0])

    def rim_distance(self) -> float:
        """Distance the wheel rims have rolled since the episode began (the mean over the four
        wheels of radius x |angle turned|), m. Its excess over :meth:`traveled_distance` is
        slip and skid-steer scrub."""
        return float(self.data.userdata[1])

    def energy(self) -> float:
        """Electrical energy the rover has drawn since the episode began, Wh: both sides'
        :meth:`~rover_env.energy.DriveTrain.power` with the avionics, and the
        :attr:`payload_power`, summed over every physics step (:meth:`step`)."""
        return float(self.data.userdata[2]) / WH

    def set_rim_speeds(self, left: float, right: float) -> None:
        """Command left and right rim speeds in m/s (clipped to +-1 m/s)."""
        self.named.data.ctrl["left"] = np.clip(left, -MAX_RIM_SPEED, MAX_RIM_SPEED) / WHEEL_RADIUS
        self.named.data.ctrl["right"] = np.clip(right, -MAX_RIM_SPEED, MAX_RIM_SPEED) / WHEEL_RADIUS

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps, integrating the horizontal distance moved (every
        step), the distance rolled by the rims (their angles' change over the ``nstep``
        steps: exact unless a wheel reverses within them, as it does not within a control
        period of 10 steps) and the electrical energy (every step: the power of the side
        servos' forces that step applied at the tendon speeds of the state it began from,
        through :attr:`drivetrain`, plus the avionics and :attr:`payload_power`, times the
        timestep)."""
        data = self.data
        qpos, userdata = data.qpos, data.userdata
        force, velocity = data.actuator_force, data.actuator_velocity
        forces, speeds = np.empty((nstep, len(force))), np.empty((nstep, len(force)))
        wheels = qpos[WHEEL_QPOS[0]:WHEEL_QPOS[-1] + 1].copy()
        for i in range(nstep):
            x, y = qpos[0], qpos[1]
            speeds[i] = velocity  # dm-control's step leaves the velocities of the state it ends in
            super().step()
            forces[i] = force  # the forces this step applied, from the state it began in
            userdata[0] += math.hypot(qpos[0] - x, qpos[1] - y)
        turned = np.abs(qpos[WHEEL_QPOS[0]:WHEEL_QPOS[-1] + 1] - wheels).sum()
        userdata[1] += WHEEL_RADIUS * float(turned) / 4.0
        drivetrain = self.drivetrain
        watts = float(np.sum(drivetrain.side_power(forces, speeds))) + nstep * (drivetrain.avionics_power
                                                                                + self.payload_power)
        userdata[2] += watts * self.model.opt.timestep

    def place_rover(self, position, yaw: float) -> None:
        """Put the rover at rest on the ground at ``position (2,)``, facing ``yaw``."""
        ground = float(terrain_lib.height_at(self.terrain_heights(), np.asarray(position)))
        with self.reset_context():
            self.data.qpos[0:3] = [position[0], position[1], ground + WHEEL_RADIUS + 0.08]
            self.data.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
            self.data.qvel[:] = 0.0
            self.data.ctrl[:] = 0.0

    def settle(self, seconds: float = SETTLE_TIME) -> None:
        self.set_rim_speeds(0.0, 0.0)
        self.step(int(round(seconds / self.timestep())))
        self.data.userdata[:] = 0.0


def stop_speed_bound(speed: float, left: float, right: float) -> float:
    """m/s: the most a rover at ``speed`` m/s commanded rim speeds ``left`` and ``right`` m/s
    may be driving at after the next control period (:data:`~rover_env.energy.WHEEL_SPEED_MARGIN`
    times the faster of the two): the speed its brake reserve is kept for."""
    return WHEEL_SPEED_MARGIN * max(float(speed), min(max(abs(left), abs(right)), MAX_RIM_SPEED))


def drive_allowance(length: float) -> float:
    """Seconds a drive along a segment of ``length`` m may take before it times out: three
    times its length at half the top rim speed, plus 10 s."""
    return 3.0 * length / (0.5 * MAX_RIM_SPEED) + 10.0


class DriveMonitor:
    """When one drive ends, for the lone rover's task and each rover of the team's: call
    :meth:`ended` after every control period. Rules, in order: flipped (the chassis tipped past
    :data:`FLIPPED_UPRIGHT`), reached (the controller is at the goal), budget (its allotment is
    spent), timeout (longer than :func:`drive_allowance`), stuck (:func:`is_stuck` over the
    last :data:`STUCK_WINDOW` s).

    Args:
        length: the segment's length, m; position: ``(2,)`` m and yaw: rad at the start;
        started: the physics time the drive began, s.
    """

    def __init__(self, length: float, position: np.ndarray, yaw: float, started: float):
        self.allowance, self.started = drive_allowance(length), started
        self.history = [(0.0, position, yaw)]  # (elapsed s, position, yaw), the last STUCK_WINDOW s

    def ended(self, goal: bool, allotment_spent: bool, position: np.ndarray, yaw: float, upright: float,
              wheel_speeds, now: float) -> str | None:
        """How the drive ends after this control period (a :data:`STEP_STATUS` name), or None
        while it goes on. ``goal`` and ``allotment_spent`` as the controller saw them before the
        period; ``wheel_speeds()`` gives the ``(4,)`` rim speeds, m/s (read only when needed)."""
        if upright < FLIPPED_UPRIGHT:
            return "flipped"
        if goal or allotment_spent:
            return "reached" if goal else "budget"
        elapsed = now - self.started
        history = self.history
        history.append((elapsed, position, yaw))
        if elapsed > self.allowance:
            return "timeout"
        # elapsed sums equal timesteps, identically on every CPU; rounding picks 3.00 or 3.04 s the same way everywhere.
        while len(history) > 1 and history[1][0] <= elapsed - STUCK_WINDOW:
            history.pop(0)
        if history[0][0] <= elapsed - STUCK_WINDOW and is_stuck(position, yaw, wheel_speeds(), history[0]):
            return "stuck"
        return None


def is_stuck(position: np.ndarray, yaw: float, wheel_speeds: np.ndarray, then) -> bool:
    """Wheels turning (``wheel_speeds (4,)`` m/s), yet since ``then = (time, position, yaw)``,
    STUCK_WINDOW ago, the chassis neither moved 5 cm nor turned 0.1 rad."""
    _, before, yaw_before = then
    moved = np.linalg.norm(position - before)
    turned = abs(math.atan2(math.sin(yaw - yaw_before), math.cos(yaw - yaw_before)))
    return moved < STUCK_PROGRESS and turned < 0.1 and np.abs(wheel_speeds).max() > 0.1


class Drive(base.Task):
    """Low-level driving: wheel speeds in, pose and velocities out.

    Args:
        field: the hidden field, for the ``field_value`` observation and the reward.
        terrain: ``"procedural"``, ``"flat"``, a ``.npy`` file or ``(128, 128)`` heights, m.
        start: ``(2,)`` start position, m; yaw: start heading, rad.
    """

    def __init__(self, field: ScalarField | None = None, terrain="procedural", start=(10.0, 10.0),
                 yaw: float = 0.0, random=None):
        self.field = field or default_field()
        self.terrain = terrain
        self.start = np.asarray(start, dtype=float)
        self.start_yaw = yaw
        super().__init__(random=random)

    def initialize_episode(self, physics: Physics) -> None:
        physics.set_terrain(terrain_lib.terrain_heights(self.terrain, self.random))
        physics.place_rover(self.start, self.start_yaw)
        physics.settle()
        super().initialize_episode(physics)

    def action_spec(self, physics):
        return specs.BoundedArray((2,), np.float64, -MAX_RIM_SPEED, MAX_RIM_SPEED, name="rim_speeds")

    def before_step(self, action, physics: Physics) -> None:
        left, right = validate_action(self.action_spec(physics), action)
        physics.set_rim_speeds(left, right)

    def get_observation(self, physics: Physics) -> OrderedDict:
        return OrderedDict(
            position=physics.position(),
            yaw=np.array([physics.yaw()]),
            body_velocity=physics.body_velocity(),
            body_angular_velocity=physics.body_angular_velocity(),
            wheel_speeds=physics.wheel_speeds(),
            field_value=np.array([float(self.field(physics.position()))]),
            traveled_distance=np.array([physics.traveled_distance()]),
        )

    def get_reward(self, physics: Physics) -> float:
        return float(self.field(physics.position()))


class Explore(base.Task):
    """IPP on the rover: drive a commanded segment, stop, measure (see the module docstring).

    Args:
        field: the hidden field; budget: ``B``, metres (``budget_kind="distance"``) or Wh of
        electrical energy (``"energy"``); start: ``(2,)`` m, default the domain's centre;
        num_initial: ``N0`` Sobol seed readings; sensor_noise_std: ``sigma_n``;
        min_step_length: the episode ends once less budget than this segment's remains (m;
        with an energy budget, ``energy_model.floor(min_step_length)`` Wh, and never less
        than the :class:`~rover_env.energy.EnergyReserve`); terrain: ``"procedural"``,
        ``"flat"``, a ``.npy`` file or ``(128, 128)`` heights, m.
        budget_kind: ``"distance"`` or ``"energy"`` (:data:`~rover_env.contract.BUDGET_KINDS`).
        energy_model: anything with ``floor(delta m) -> Wh`` (a planners' ``EnergyModel``), for
            the energy budget's retirement floor; None: the reserve alone.
        reading_time, reading_power: each reading holds the rover still for ``reading_time``
            s (rounded up to whole control periods), its servos at zero speed, drawing
            ``reading_power`` W on top of the avionics; 0: the reading is instant.

    With an energy budget the drive stops (status ``budget``) before a control period after
    which less than the reserve's brake and reading would be left, so the energy the physics
    measures never exceeds ``budget``.

    Besides the dm_env interface, :attr:`last_step_path` holds the pose trace of the last step,
    :attr:`last_step_energy` and :attr:`last_reading_energy` what it drew, Wh.
    """

    def __init__(self, field: ScalarField | None = None, budget: float = 200.0, start=None,
                 num_initial: int = 3, sensor_noise_std: float = SENSOR_NOISE_STD,
                 min_step_length: float = 0.3, terrain="procedural", random=None, *,
                 budget_kind: str = "distance", energy_model=None, reading_time: float = 0.0,
                 reading_power: float = 0.0):
        if budget_kind not in BUDGET_KINDS:
            raise ValueError(f"budget kind must be one of {', '.join(BUDGET_KINDS)}, got {budget_kind!r}")
        if not (math.isfinite(budget) and budget > 0):
            raise ValueError(f"budget must be a finite number > 0 {'m' if budget_kind == 'distance' else 'Wh'}, "
                             f"got {budget}")
        check_reading(reading_time, reading_power)
        self.budget_kind, self.energy_model = budget_kind, energy_model
        self.reading_time, self.reading_power = float(reading_time), float(reading_power)
        self.field = field or default_field()
        self.domain = np.asarray(self.field.domain, dtype=float)
        problem = terrain_lib.domain_fit_problem(self.domain)
        if problem is not None:
            raise ValueError(problem)
        self.budget = float(budget)
        self.start = self.domain.mean(axis=1) if start is None else np.asarray(start, dtype=float)
        if not self.field.contains(self.start):
            raise ValueError(f"start {self.start.tolist()} is outside the domain {self.domain.tolist()}")
        self.num_initial = num_initial
        self.sensor_noise_std = sensor_noise_std
        self.min_step_length = min_step_length
        self.terrain = terrain
        self.controller = HeadingSpeedController()
        self.tick_callbacks: list = []  # called as f(physics) every control period while driving
        self._step_path = [self.start.copy()]
        super().__init__(random=random)

    def action_spec(self, physics):
        return explore_action_spec(self.domain)

    def observation_spec(self, physics):
        return explore_observation_spec(self.num_initial)

    def initialize_episode(self, physics: Physics) -> None:
        physics.set_terrain(terrain_lib.terrain_heights(self.terrain, self.random))
        physics.place_rover(self.start, 0.0)
        physics.settle()
        sobol_rng = np.random.default_rng(self.random.randint(2**31))
        self._initial_positions = sobol_points(self.domain, self.num_initial, sobol_rng)
        self._initial_values = self._read(self._initial_positions)
        self._measurement, self._measurement_position = 0.0, physics.position()
        self._measured, self._moved, self._status = False, 0.0, STEP_STATUS["reached"]
        self._step_path = [physics.position()]
        self.last_step_energy, self.last_reading_energy = 0.0, 0.0
        self.reserve = physics.energy_reserve(self.reading_time, self.reading_power)
        super().initialize_episode(physics)

    @property
    def retire_floor(self) -> float:
        """The budget left below which the episode ends, in the budget's unit: ``min_step_length``
        m, or the energy of a ``min_step_length`` segment (``energy_model.floor``), and at least
        the whole reserve, Wh."""
        return retirement_floor(self.budget_kind, self.min_step_length, self.energy_model, self.reserve.total / WH)

    def budget_used(self, physics: Physics) -> float:
        """What the rover has spent of its budget: metres driven, or Wh drawn."""
        return physics.traveled_distance() if self.budget_kind == "distance" else physics.energy()

    def _read(self, points: np.ndarray) -> np.ndarray:
        return read(self.field, points, self.random, self.sensor_noise_std)

    def before_step(self, action, physics: Physics) -> None:
        waypoints = validate_action(self.action_spec(physics), action)
        start_distance, start_energy = physics.traveled_distance(), physics.energy()
        self._step_path = [physics.position()]
        self._status = self.drive(physics, waypoints)
        self.last_reading_energy = 0.0
        if self._status == STEP_STATUS["flipped"]:
            self._moved = physics.traveled_distance() - start_distance
            self.last_step_energy = physics.energy() - start_energy
            self._measured = False
            return
        self.last_reading_energy = self._hold_for_reading(physics)
        self._moved = physics.traveled_distance() - start_distance
        self.last_step_energy = physics.energy() - start_energy
        self._measurement_position = physics.position()
        self._measurement = float(self._read(self._measurement_position[None])[0])
        self._measured = True

    def _hold_for_reading(self, physics: Physics) -> float:
        """Hold the stopped rover still (its servos at zero speed) for the reading's whole
        control periods, drawing :attr:`reading_power` on top; the Wh that took."""
        periods = reading_periods(self.reading_time, CONTROL_PERIOD)
        if periods == 0:
            return 0.0
        before, substeps = physics.energy(), int(round(CONTROL_PERIOD / physics.timestep()))
        physics.set_rim_speeds(0.0, 0.0)
        physics.payload_power = self.reading_power
        try:
            for _ in range(periods):
                self._tick(physics, substeps)
        finally:
            physics.payload_power = 0.0
        return physics.energy() - before

    def drive(self, physics: Physics, waypoints: np.ndarray) -> int:
        """Run the controller until the rover has stopped at the goal, or cannot
        (:class:`DriveMonitor`); a status code."""
        self.controller.reset(physics.position(), waypoints)
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        monitor = DriveMonitor(self.controller.length, physics.position(), physics.yaw(), physics.data.time)
        by_distance = self.budget_kind == "distance"
        # the brake's time: BRAKE_LIMIT under a distance budget; under an energy budget what the
        # reserve kept for the speed the last check allowed (from the start: the speed now)
        brake_allowance = BRAKE_LIMIT if by_distance else self.reserve.brake_time(stop_speed_bound(physics.speed(), 0.0, 0.0))
        while True:
            budget_left = self.budget - physics.traveled_distance() if by_distance else math.inf
            command = self.controller.command(physics.position(), physics.yaw(), budget_left)
            if not by_distance:
                speed = stop_speed_bound(physics.speed(), command.left, command.right)
                if self._out_of_energy(physics, speed):
                    status = "budget"  # the next period could leave less than the brake and the reading need
                    break
                brake_allowance = self.reserve.brake_time(speed)
            physics.set_rim_speeds(command.left, command.right)
            self._tick(physics, substeps)
            status = monitor.ended(command.reached, by_distance and budget_left <= 0.03 + 1e-9, physics.position(),
                                   physics.yaw(), physics.upright(), physics.wheel_speeds, physics.data.time)
            if status is not None:
                break
        self._brake(physics, brake_allowance)
        return STEP_STATUS[status]

    def _out_of_energy(self, physics: Physics, speed: float) -> bool:
        """Whether one more control period of driving, at up to ``speed`` m/s, could leave less
        energy than the reserve's brake from that speed and the reading need (J)."""
        left = self.budget * WH - float(physics.data.userdata[2])
        return left - self.reserve.period < self.reserve.stop(speed)

    def _brake(self, physics: Physics, max_seconds: float = BRAKE_LIMIT) -> None:
        """Hold the wheels at zero speed until the rover has stopped, for at most
        ``max_seconds`` (then it counts as stopped)."""
        physics.set_rim_speeds(0.0, 0.0)
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        for _ in range(int(round(max_seconds / CONTROL_PERIOD))):
            if physics.speed() < STOP_SPEED and abs(physics.body_angular_velocity()[2]) < 0.05:
                return
            self._tick(physics, substeps)

    def _tick(self, physics: Physics, substeps: int) -> None:
        """One control period: step the physics, record the pose, run the tick callbacks."""
        physics.step(substeps)
        self._step_path.append(physics.position())
        for callback in self.tick_callbacks:
            callback(physics)

    @property
    def last_step_path(self) -> np.ndarray:
        """``(K, 2)`` chassis positions during the last step, m: where it started, then one per
        control period (25 Hz) while driving and braking; at reset, the start pose only."""
        return np.array(self._step_path)

    def get_observation(self, physics: Physics) -> OrderedDict:
        traveled = physics.traveled_distance()
        return OrderedDict(
            position=physics.position(),
            heading=np.array([physics.yaw()]),
            measurement=np.array([self._measurement]),
            measurement_position=np.array(self._measurement_position, dtype=float),
            measurement_valid=np.array([1.0 if self._measured else 0.0]),
            initial_positions=self._initial_positions.copy(),
            initial_values=self._initial_values.copy(),
            traveled_distance=np.array([traveled]),
            remaining_budget=np.array([self.budget - self.budget_used(physics)]),
            step_distance=np.array([self._moved]),
            step_status=np.array([float(self._status)]),
        )

    def get_reward(self, physics: Physics) -> float:
        return self._measurement if self._measured else 0.0

    def get_termination(self, physics: Physics):
        if self._status == STEP_STATUS["flipped"]:
            return 0.0
        if self.budget - self.budget_used(physics) < self.retire_floor:
            return 0.0  # the discount of a terminal step
        return None


@SUITE.add("benchmarking")
def drive(time_limit: float = 60.0, random=None, environment_kwargs=None, **task_kwargs):
    """Low-level wheel-speed control for ``time_limit`` seconds at 25 Hz."""
    physics = read_model()
    task = Drive(random=random, **task_kwargs)
    return control.Environment(physics, task, time_limit=time_limit, control_timestep=CONTROL_PERIOD,
                               **(environment_kwargs or {}))


@SUITE.add("ipp")
def explore(random=None, environment_kwargs=None, **task_kwargs):
    """IPP under a travel budget; the episode ends when the budget is spent."""
    physics = read_model()
    task = Explore(random=random, **task_kwargs)
    # n_sub_steps=0: the task's before_step drives the whole segment; dm-control must not step
    # the physics again after the reading.
    return control.Environment(physics, task, time_limit=float("inf"), n_sub_steps=0,
                               **(environment_kwargs or {}))


class ExploreWorld:
    """The MuJoCo ``explore`` task as a :class:`~rover_env.explore_interface.World`: the
    dm-control Environment (``environment``) with the episode loop's accessors."""

    def __init__(self, environment: control.Environment):
        self.environment = environment
        self._start_time = 0.0

    def reset(self):
        timestep = self.environment.reset()
        self._start_time = float(self.environment.physics.data.time)
        return timestep

    def step(self, action):
        return self.environment.step(action)

    def action_spec(self):
        return self.environment.action_spec()

    def observation_spec(self):
        return self.environment.observation_spec()

    @property
    def last_step_path(self) -> np.ndarray:
        return self.environment.task.last_step_path

    @property
    def last_step_energy(self) -> tuple[float, float]:
        """``(energy, reading_energy)`` Wh the last step drew: all of it (drive, brake,
        reading), and the reading's hold alone."""
        task = self.environment.task
        return task.last_step_energy, task.last_reading_energy

    @property
    def energy_reserve(self) -> float:
        """Wh of the rover's share the task keeps back for a brake and the reading (0 with a
        distance budget)."""
        task = self.environment.task
        return task.reserve.total / WH if task.budget_kind == "energy" else 0.0

    def energy(self) -> float:
        """Wh the rover has drawn since the reset (:meth:`Physics.energy`)."""
        return self.environment.physics.energy()

    def terrain(self) -> tuple[np.ndarray, tuple]:
        """``(heights (128, 128) m, ((x0, x1), (y0, y1)) m)`` (:meth:`TerrainPhysics.terrain_grid`)."""
        return self.environment.physics.terrain_grid()

    def mission_time(self) -> float:
        """Simulated seconds since the reset."""
        return float(self.environment.physics.data.time) - self._start_time

    def physics_summary(self, traveled: float) -> dict:
        """The mission time (s, from the reset), the distance the rims rolled (m), the slip
        (rim distance over chassis distance, minus 1), the energy drawn (Wh, a list of one),
        the drive train and the energy reserve (Wh)."""
        physics, task = self.environment.physics, self.environment.task
        rim = physics.rim_distance()
        return {"simulated_seconds": self.mission_time(), "rim_distance": rim,
                "slip": rim / traveled - 1.0 if traveled > 0 else 0.0, "energy": [physics.energy()],
                "drivetrain": physics.drivetrain.to_dict(), "energy_reserve": task.reserve.total / WH,
                "energy_reserve_parts": task.reserve.to_dict()}

    def close(self) -> None:
        self.environment.physics.free()  # the MuJoCo model, data and any GL context, now


def load(task_name: str, task_kwargs: dict | None = None, environment_kwargs: dict | None = None):
    """Build the rover task ``task_name`` (``drive``, ``explore`` or ``fleet_explore``, the team
    task of :mod:`rover_env.fleet_explore`) as a dm-control Environment."""
    if task_name not in SUITE:
        raise ValueError(f"unknown rover task {task_name!r}; allowed: {', '.join(SUITE)}")
    return SUITE[task_name](environment_kwargs=environment_kwargs, **(task_kwargs or {}))
