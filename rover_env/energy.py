"""Electrical energy of the Husky: a DC motor and gearbox per side, the avionics, and the
reserve a rover keeps so that it can always brake and take its reading inside its battery.

Each side of the MJCF rover is one velocity servo on a fixed tendon (coefficient 0.5) over
its two wheels, so the servo's force is the side's total wheel torque (N·m) and the tendon's
velocity is the side's wheel speed (rad/s); the physics integrates :meth:`DriveTrain.power`
of both sides every physics step (:meth:`rover_env.rover.Physics.energy`).

The motor model, per side, for wheel torque ``tau`` and wheel speed ``w``
(``G`` gear ratio, ``eta`` gearbox efficiency, ``k_t`` torque constant, ``R`` winding
resistance, ``I_0`` no-load current):

* mechanical power ``P_m = tau w``; the motor *motors* when ``P_m >= 0`` (stall included) and
  is *back-driven* when ``P_m < 0``;
* motor torque ``tau_m = tau / (G eta)`` motoring, ``tau eta / G`` back-driven (the gearbox
  loses ``1 - eta`` of the power either way); current ``I = tau_m / k_t``;
* electrical power at the motor's terminals
  ``P_e = tau_m G w + I^2 R + k_t I_0 G |w|``: the shaft power (``P_m / eta`` motoring,
  ``eta P_m`` back-driven), the copper loss, and the no-load loss (friction and iron,
  proportional to speed);
* without regenerative braking the battery recovers nothing: it supplies ``max(P_e, 0)``
  (what a back-driven motor generates is burnt in the driver); with it, ``P_e`` (negative
  while the motor generates more than its copper and no-load losses).

Husky figures (cited) and chosen ones (documented) are in :data:`HUSKY_DRIVETRAIN`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

BATTERY_WH = 480.0  # Wh: the Husky A200's sealed 24 V, 20 Ah lead-acid pack (user manual, "Battery Care")
SUPPLY_VOLTAGE = 24.0  # V, the same pack's
WH = 3600.0  # J per Wh


@dataclass(frozen=True)
class DriveTrain:
    """One side's DC motor and gearbox, and the avionics (see the module docstring).

    Attributes:
        gear_ratio: motor turns per wheel turn, ``G``.
        torque_constant: ``k_t``, N·m/A (also the back-EMF constant, V·s/rad).
        winding_resistance: ``R``, ohm.
        gearbox_efficiency: ``eta`` in (0, 1].
        no_load_current: ``I_0``, A: the current of the free-running motor at its supply
            voltage; its loss ``k_t I_0 G |w|`` is proportional to speed.
        avionics_power: W drawn whenever the rover is on (computer, sensors' standby, drivers).
        regenerative_braking: whether a back-driven motor charges the battery.
    """

    gear_ratio: float
    torque_constant: float
    winding_resistance: float
    gearbox_efficiency: float
    no_load_current: float
    avionics_power: float = 60.0
    regenerative_braking: bool = False

    def __post_init__(self):
        for name in ("gear_ratio", "torque_constant", "winding_resistance", "no_load_current", "avionics_power"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= (0.0 if name in ("no_load_current", "avionics_power") else 1e-12)):
                raise ValueError(f"drive train {name} must be a finite number > 0 (>= 0 for the losses), got {value}")
        if not (0.0 < self.gearbox_efficiency <= 1.0):
            raise ValueError(f"gearbox efficiency must lie in (0, 1], got {self.gearbox_efficiency}")

    def side_power(self, torque, speed):
        """Electrical power, W, one side draws for ``torque`` N·m at its wheels turning at
        ``speed`` rad/s (arrays broadcast; a float for floats)."""
        torque, speed = np.asarray(torque, dtype=float), np.asarray(speed, dtype=float)
        gear, eta = self.gear_ratio, self.gearbox_efficiency
        motoring = torque * speed >= 0.0
        motor_torque = torque * np.where(motoring, 1.0 / (gear * eta), eta / gear)
        current = motor_torque / self.torque_constant
        motor_speed = gear * speed
        watts = (motor_torque * motor_speed + current * current * self.winding_resistance
                 + self.torque_constant * self.no_load_current * np.abs(motor_speed))
        if not self.regenerative_braking:
            watts = np.maximum(watts, 0.0)
        return watts if watts.ndim else float(watts)

    def power(self, left_torque, left_speed, right_torque, right_speed):
        """Electrical power of the whole rover, W: both sides and the avionics."""
        return self.side_power(left_torque, left_speed) + self.side_power(right_torque, right_speed) + self.avionics_power

    def current(self, torque, speed):
        """The motor current, A, of one side at ``torque`` N·m and ``speed`` rad/s."""
        torque, speed = np.asarray(torque, dtype=float), np.asarray(speed, dtype=float)
        eta = self.gearbox_efficiency
        factor = np.where(torque * speed >= 0.0, 1.0 / (self.gear_ratio * eta), eta / self.gear_ratio)
        current = torque * factor / self.torque_constant
        return current if current.ndim else float(current)

    def to_dict(self) -> dict:
        """The parameters, JSON-ready (``physics_summary``'s ``drivetrain``)."""
        return dataclasses.asdict(self)


# The Husky A200's drive train. Cited: one motor per side (two motor drivers), MMP
# S22-346F-24V motors on GP52-079 planetary gearboxes, 79:1 (the Norlab Husky wiki,
# github.com/norlab-ulaval/Norlab_wiki, "Husky"); motors "rated to draw 8 A continuous" and
# spiking "to several times this ... when turning on the spot" (Husky A200 user manual, 2014,
# "Monitoring"); a 24 V, 20 Ah battery (the manual, "Battery Care"). Chosen, so that the
# battery lasts about what Clearpath states (8 h standby: 60 W; about 3 h of typical use:
# about 160 W: 154 W measured on this rover driving one-metre segments with turns on the
# procedural terrain, seeds 0 to 2, 148 to 161 W; tests/test_energy_physics.py checks it):
# * k_t = 0.044 N·m/A: a free-running motor at 24 V turns at 24 / 0.044 = 545 rad/s, i.e. the
#   wheel at 6.9 rad/s (1.14 m/s at the rim), just above the Husky's 1.0 m/s top speed;
# * eta = 0.80, a two-stage planetary gearbox's typical efficiency;
# * I_0 = 0.8 A, the no-load current of a motor of this size (19 W at full speed);
# * R = 0.75 ohm: sets the copper loss, which grows with the torques of skid-steer turns; the
#   stall current at 24 V is then 32 A, "several times" the rated 8 A;
# * avionics 60 W: the 480 Wh battery's 8 h standby.
HUSKY_DRIVETRAIN = DriveTrain(gear_ratio=79.0, torque_constant=0.044, winding_resistance=0.75,
                              gearbox_efficiency=0.80, no_load_current=0.8, avionics_power=60.0)

# The reserve's one assumption: no wheel spins faster than this many times its top commanded
# speed (a rover whose wheels do is flipping or falling, and its step ends).
WHEEL_SPEED_MARGIN = 2.0


def held_side_power_bound(drivetrain: DriveTrain, gain: float, force_limit: float, speed_bound: float) -> float:
    """The most power, W, one side can draw while its velocity servo holds zero speed
    (braking, parked, reading): the servo's force is ``-clip(gain * w, force_limit)`` against
    the wheel speed ``w``, so the motor is back-driven, and its power is a convex or linear
    function of ``|w|`` on each of ``[0, force_limit / gain]`` and ``[force_limit / gain,
    speed_bound]``, whose largest value lies at one of those ends or at the vertex of the
    first piece. ``gain`` N·m·s/rad (the servo's ``kv``), ``force_limit`` N·m,
    ``speed_bound`` rad/s."""
    saturation = force_limit / gain
    candidates = [0.0, min(saturation, speed_bound), speed_bound]
    # back-driven and unsaturated: P = (-eta gain + (gain eta / (G k_t))^2 R) w^2 + k_t I_0 G w
    eta, gear, k_t = drivetrain.gearbox_efficiency, drivetrain.gear_ratio, drivetrain.torque_constant
    square = -eta * gain + (gain * eta / (gear * k_t)) ** 2 * drivetrain.winding_resistance
    linear = k_t * drivetrain.no_load_current * gear
    if square < 0.0:
        candidates.append(min(max(-linear / (2.0 * square), 0.0), min(saturation, speed_bound)))
    speeds = np.array(candidates)
    forces = -np.minimum(gain * speeds, force_limit)
    return float(np.max(drivetrain.side_power(forces, speeds)))


def driven_side_power_bound(drivetrain: DriveTrain, force_limit: float, speed_bound: float) -> float:
    """The most power, W, one side can draw with its servo at any force up to
    ``force_limit`` N·m and its wheels at any speed up to ``speed_bound`` rad/s: motoring at
    both limits (every term of the motoring power grows with ``|tau|`` and ``|w|``, and
    back-driven power is never larger)."""
    return float(drivetrain.side_power(force_limit, speed_bound))


# The brake the reserve pays for: servos holding zero stop a rover at no less than this
# deceleration on any ground it can stand on (friction-limited, mu = 1, under Mars gravity:
# g (mu cos t - sin t) = 0.91 m/s^2 on a 35 degree downhill, the crater walls' steepest; the
# brakes measured in missions stop in at most 0.08 s from at most 0.13 m/s), and the brake is
# allowed two more control periods than that (its first may begin mid-period).
BRAKE_DECELERATION = 0.9  # m/s^2
BRAKE_MARGIN_PERIODS = 2


@dataclass(frozen=True)
class EnergyReserve:
    """What a rover keeps back, J, so that it can always stop inside its share: one more
    control period of driving (``period``), a brake from the speed it drives at, and the
    reading (``reading``). The brake scales with the speed it stops: it is allowed
    :meth:`brake_time` (``speed`` / :data:`BRAKE_DECELERATION` and
    :data:`BRAKE_MARGIN_PERIODS` control periods, at most ``brake_limit`` s), and the world
    counts the rover as stopped once that time has passed, as it does after ``brake_limit``
    under a distance budget; a held rover draws at most ``brake_power`` W. A drive continues
    into the next control period only while the energy left less ``period`` is at least
    :meth:`stop` at the speed it may reach in that period."""

    period: float
    brake_power: float
    reading: float
    control_period: float
    brake_limit: float
    top_speed: float

    def brake_time(self, speed: float) -> float:
        """s a brake from ``speed`` m/s is allowed: whole control periods, at most ``brake_limit``."""
        periods = math.ceil(max(float(speed), 0.0) / BRAKE_DECELERATION / self.control_period - 1e-9)
        return min(periods + BRAKE_MARGIN_PERIODS, int(round(self.brake_limit / self.control_period))) * self.control_period

    def brake(self, speed: float) -> float:
        """J: the most a brake from ``speed`` m/s draws (its allowed time and the period it may
        begin in, at ``brake_power``)."""
        return self.brake_power * (self.brake_time(speed) + self.control_period)

    def stop(self, speed: float) -> float:
        """J: below this much energy left (after the next period's) a drive at up to ``speed``
        m/s stops: its brake and the reading."""
        return self.brake(speed) + self.reading

    @property
    def total(self) -> float:
        """J: the least energy left with which a rover may start a drive that may reach its
        top speed (``top_speed`` m/s): what a planner keeps back."""
        return self.period + self.stop(self.top_speed)

    def to_dict(self) -> dict:
        """Its parts, JSON-ready, Wh and W (``physics_summary``'s ``energy_reserve_parts``)."""
        return {"period_wh": self.period / WH, "brake_power_w": self.brake_power, "reading_wh": self.reading / WH,
                "brake_at_top_speed_wh": self.brake(self.top_speed) / WH, "top_speed_m_s": self.top_speed,
                "brake_deceleration_m_s2": BRAKE_DECELERATION}


def energy_reserve(drivetrain: DriveTrain, *, gain: float, force_limit: float, top_speed: float,
                   wheel_radius: float, control_period: float, brake_limit: float, reading_time: float,
                   reading_power: float) -> EnergyReserve:
    """The :class:`EnergyReserve` of a rover whose side servos have velocity gain ``gain``
    N·m·s/rad and force limit ``force_limit`` N·m and command at most ``top_speed`` rad/s of
    wheel speed on wheels of ``wheel_radius`` m, driven by a controller every
    ``control_period`` s, braking for at most ``brake_limit`` s, reading for ``reading_time``
    s at ``reading_power`` W on top of the avionics. Wheel speeds, and so the rover's speed,
    are bounded by :data:`WHEEL_SPEED_MARGIN` times ``top_speed``."""
    speed_bound = WHEEL_SPEED_MARGIN * top_speed
    held = drivetrain.avionics_power + 2.0 * held_side_power_bound(drivetrain, gain, force_limit, speed_bound)
    driven = drivetrain.avionics_power + 2.0 * driven_side_power_bound(drivetrain, force_limit, speed_bound)
    return EnergyReserve(period=driven * control_period, brake_power=held, reading=(held + reading_power) * reading_time,
                         control_period=control_period, brake_limit=brake_limit, top_speed=speed_bound * wheel_radius)


def reading_energy(reading_time: float, reading_power: float, drivetrain: DriveTrain = HUSKY_DRIVETRAIN) -> float:
    """Wh one reading costs a parked rover on the flat: ``reading_time`` s at ``reading_power``
    W plus the avionics (the planners' ``EnergyModel.reading_energy``)."""
    return reading_time * (reading_power + drivetrain.avionics_power) / WH


def check_reading(reading_time: float, reading_power: float) -> None:
    """ValueError, one line, unless the reading's time (s) and power (W) are finite and >= 0."""
    for name, value, unit in (("reading_time", reading_time, "s"), ("reading_power", reading_power, "W")):
        if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0 {unit}, got {value!r}")


def reading_periods(reading_time: float, control_period: float) -> int:
    """Whole control periods a reading holds the rover still: ``reading_time`` rounded up."""
    return int(math.ceil(reading_time / control_period - 1e-9)) if reading_time > 0 else 0


def retirement_floor(kind: str, min_step_length: float, energy_model=None, reserve_wh: float = 0.0) -> float:
    """The budget left below which a stopped rover retires, in the budget's unit (``kind``,
    :data:`~rover_env.contract.BUDGET_KINDS`): ``min_step_length`` m; or the energy of a
    segment that long (``energy_model.floor(min_step_length)``, 0 without a model), and never
    less than the ``reserve_wh`` Wh its world keeps back. One rule for every world."""
    if kind == "distance":
        return min_step_length
    floor = 0.0 if energy_model is None else float(energy_model.floor(min_step_length))
    return max(floor, reserve_wh)
