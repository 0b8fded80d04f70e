"""The MuJoCo rover measured as a skid-steer vehicle: its turn rate, its effective track, its
top speed and the power it draws, on flat ground, on the procedural terrain and on a slope.

A skid-steer rover with rim speeds ``v_l, v_r`` (m/s) turns at ``omega = (v_r - v_l) / (chi W)``
and drives at ``v = (v_l + v_r) / 2`` (the instantaneous-centre-of-rotation model of Mandow et
al. 2007, symmetric case): ``W`` is its track (0.5708 m) and ``chi >= 1`` the effective-track
multiplier, 1 for an ideal differential drive and larger the more its wheels scrub sideways.
:func:`measure_turn` drives the rover at fixed rim speeds until it turns steadily and fits
``omega`` and ``v`` to its pose trace (:func:`steady_motion`); :func:`skid_steer_figures` does
so in place, at :data:`TURN_RADII` and straight. :func:`calibrate_rover` adds the procedural
terrain and a 15 degree slope, and the effective track the controller steers with
(:func:`fitted_effective_track`); ``rover-ipp calibrate-rover`` prints it and writes the file
the package ships (:data:`rover_env.husky.CALIBRATION_FILE`, read by :func:`rover_env.husky.shipped_calibration`).
:func:`measure_slope_drive` drives it up, down and across a slope, or parks it there, and says
whether it drives, slides, stalls or tips; :func:`slope_limits` does so from 10 to 50 degrees
beside the limits computed by hand (:func:`static_slope_limits`: friction, servo force, tipping);
``rover-ipp slope-limits`` prints it and writes :data:`rover_env.husky.SLOPES_FILE`, on which the planners' slope
limit rests (``docs/traversability.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .husky import TRACK, WHEELBASE
from .rover import CONTROL_PERIOD, FLIPPED_UPRIGHT, STUCK_PROGRESS, STUCK_WINDOW, WHEELS, read_model

TURN_RADII = (0.5, 1.0, 2.0)  # m: the ideal differential drive's radius for each measured turn
SLOPE_DEG = 15.0  # the slope calibrate_rover climbs
TERRAIN_SEEDS = (0, 1, 2)  # the procedural terrains calibrate_rover turns on
# What Clearpath and others publish, beside which calibrate_rover's figures are shown.
PUBLISHED = {
    "chi_clearpath_husky": 1.875,  # husky_control/config/control.yaml, wheel_separation_multiplier
    "chi_clearpath_a300": 1.75,  # the Husky A300's
    "chi_mujoco_husky": 2.57,  # a published MuJoCo Husky model's, to turn true
    "chi_isotropic_coulomb": 1.0 + (WHEELBASE / TRACK) ** 2,  # 1 + (L / W)^2, ideal isotropic friction
    "top_speed": 1.0,  # m/s, Clearpath's Husky specification
    "standby_power": 480.0 / 8.0,  # W: the 24 V 20 Ah (480 Wh) battery's 8 h standby
    "typical_power": 480.0 / 3.0,  # W: its 3 h of typical use
}


@dataclass(frozen=True)
class Turn:
    """A steady motion at rim speeds ``left`` and ``right`` (m/s): the chassis' yaw rate
    (rad/s, positive anticlockwise), its speed (m/s), its turn radius ``speed / |yaw_rate|``
    (m; inf straight) and the effective-track multiplier ``chi`` (None when the rims do not
    differ, as straight)."""

    left: float
    right: float
    yaw_rate: float
    speed: float
    power: float | None = None  # W: the electrical power drawn meanwhile, when measured

    @property
    def radius(self) -> float:
        return self.speed / abs(self.yaw_rate) if self.yaw_rate != 0 else math.inf

    @property
    def chi(self) -> float | None:
        return effective_track_multiplier(self.left, self.right, self.yaw_rate)


def effective_track_multiplier(left: float, right: float, yaw_rate: float, track: float = TRACK) -> float | None:
    """``chi = (v_r - v_l) / (omega W)`` of rim speeds ``left``, ``right`` (m/s) turning the
    chassis at ``yaw_rate`` rad/s; None when the rims are equal or it does not turn."""
    if left == right or yaw_rate == 0:
        return None
    return (right - left) / (yaw_rate * track)


def rim_speeds_for_radius(radius: float, top: float = 1.0, track: float = TRACK) -> tuple[float, float]:
    """``(left, right)`` m/s that turn an ideal differential drive (``chi = 1``) anticlockwise
    on a circle of ``radius`` m, the faster rim at ``top`` m/s."""
    inner, outer = radius - track / 2.0, radius + track / 2.0
    return top * inner / outer, top


def steady_motion(times: np.ndarray, positions: np.ndarray, yaws: np.ndarray) -> tuple[float, float]:
    """``(yaw rate rad/s, speed m/s)`` of a pose trace: ``times (T,)`` s, ``positions (T, 2)`` m,
    ``yaws (T,)`` rad (wrapped). The yaw rate is the least-squares slope of the unwrapped yaw; the
    speed, the path length over the elapsed time."""
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    rate = float(np.polyfit(times, np.unwrap(np.asarray(yaws, dtype=float)), 1)[0])
    length = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())
    return rate, length / float(times[-1] - times[0])


def measure_turn(left: float, right: float, spin_up: float = 2.0, seconds: float = 4.0, physics=None,
                 heights: np.ndarray | None = None, position=(10.0, 10.0), yaw: float = 0.0,
                 slope_deg: float = 0.0) -> Turn:
    """Drive the MuJoCo rover (Mars gravity) at rim speeds ``left``, ``right`` m/s: ``spin_up`` s
    to reach a steady turn, then ``seconds`` s measured (poses every control period) by
    :func:`steady_motion`, and the electrical power it drew meanwhile (``Physics.energy``).

    Args:
        physics: a :class:`rover_env.rover.Physics` to reuse (default: a new one, freed afterwards).
        heights: ``(128, 128)`` terrain heights, m (default flat); ``position (2,)`` m and
            ``yaw`` rad: where the rover starts.
        slope_deg: gravity tilted by this angle about the y axis, so the flat ground is a slope
            rising along +x (the rover at ``yaw = 0`` climbs it); 0 on the level.
    """
    from .terrain import GRID

    own = physics is None
    physics = read_model() if own else physics
    gravity = physics.model.opt.gravity.copy()
    try:
        g = float(np.linalg.norm(gravity))
        tilt = math.radians(slope_deg)
        physics.model.opt.gravity[:] = [-g * math.sin(tilt), 0.0, -g * math.cos(tilt)]
        physics.set_terrain(np.zeros((GRID, GRID)) if heights is None else heights)
        physics.place_rover(np.asarray(position, dtype=float), yaw)
        physics.settle()
        physics.set_rim_speeds(left, right)
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        for _ in range(int(round(spin_up / CONTROL_PERIOD))):
            physics.step(substeps)
        times, positions, yaws, energy = [], [], [], physics.energy()
        for _ in range(int(round(seconds / CONTROL_PERIOD)) + 1):
            times.append(float(physics.data.time))
            positions.append(physics.position())
            yaws.append(physics.yaw())
            physics.step(substeps)
        power = (physics.energy() - energy) * 3600.0 / (float(physics.data.time) - times[0])
        rate, speed = steady_motion(np.array(times), np.array(positions), np.array(yaws))
        return Turn(left, right, rate, speed, power)
    finally:
        physics.model.opt.gravity[:] = gravity
        if own:
            physics.free()


def _record(turn: Turn) -> dict:
    return {"left": turn.left, "right": turn.right, "yaw_rate": turn.yaw_rate, "speed": turn.speed,
            "radius": None if math.isinf(turn.radius) else turn.radius, "chi": turn.chi, "power": turn.power}


def skid_steer_figures(radii=TURN_RADII, physics=None) -> dict:
    """The rover's skid-steer figures on flat ground: ``in_place`` (rims at -1 and +1 m/s),
    each of ``radii`` (the faster rim at 1 m/s) and ``straight`` (both at 1 m/s), each with its
    rims, yaw rate, speed, radius, chi and power; and ``top_speed``, m/s."""

    own = physics is None
    physics = read_model() if own else physics
    try:
        turns = {"in_place": measure_turn(-1.0, 1.0, physics=physics)}
        turns.update({f"radius_{r:g}_m": measure_turn(*rim_speeds_for_radius(r), physics=physics) for r in radii})
        turns["straight"] = measure_turn(1.0, 1.0, physics=physics)
    finally:
        if own:
            physics.free()
    out = {name: _record(t) for name, t in turns.items()}
    out["top_speed"] = turns["straight"].speed
    return out


def fitted_effective_track(turns) -> float:
    """The effective track ``chi W`` (m) that best predicts the yaw rates of ``turns`` (records
    with ``left``, ``right``, ``yaw_rate``) from their rims, in least squares over
    ``omega = (v_r - v_l) / (chi W)``: the track the heading controller steers with."""
    differences = np.array([t["right"] - t["left"] for t in turns])
    rates = np.array([t["yaw_rate"] for t in turns])
    return float(differences @ differences / (differences @ rates))


def calibrate_rover(terrain_seeds=TERRAIN_SEEDS, slope_deg: float = SLOPE_DEG) -> dict:
    """Everything ``rover-ipp calibrate-rover`` reports, JSON-ready: ``flat``
    (:func:`skid_steer_figures`); ``procedural``: in place and at a 1 m radius on the procedural
    terrain of each of ``terrain_seeds`` (at the domain's centre), each turn's record;
    ``slope``: straight up a ``slope_deg`` slope at full rims (speed, power) and parked on it
    (rims at 0: the power of holding still); ``effective_track`` (m, fitted to the flat turns by
    :func:`fitted_effective_track`), ``chi`` (it over :data:`TRACK`); and :data:`PUBLISHED`."""
    from .terrain import procedural_heights

    physics = read_model()
    try:
        flat = skid_steer_figures(physics=physics)
        procedural = []
        for seed in terrain_seeds:
            heights = procedural_heights(np.random.RandomState(seed))
            procedural.append({"seed": seed,
                               "in_place": _record(measure_turn(-1.0, 1.0, physics=physics, heights=heights)),
                               "radius_1_m": _record(measure_turn(*rim_speeds_for_radius(1.0), physics=physics,
                                                                  heights=heights))})
        slope = {"slope_deg": slope_deg,
                 "uphill": _record(measure_turn(1.0, 1.0, physics=physics, slope_deg=slope_deg)),
                 "parked": _record(measure_turn(0.0, 0.0, physics=physics, slope_deg=slope_deg)),
                 "parked_level": _record(measure_turn(0.0, 0.0, physics=physics))}
    finally:
        physics.free()
    turning = [flat["in_place"]] + [flat[f"radius_{r:g}_m"] for r in TURN_RADII]
    track = fitted_effective_track(turning)
    return {"flat": flat, "procedural": procedural, "slope": slope, "effective_track": track,
            "chi": track / TRACK, "published": dict(PUBLISHED)}


# The rover driven up, down and across slopes, and parked on them (measure_slope_drive), beside
# the static limits computed by hand (static_slope_limits): what a planner's slope limit rests on.
SLOPES_DEG = (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0)  # the slopes slope_limits measures
SLOPE_DIRECTIONS = ("up", "down", "across", "parked")
SLIDE_RATE = 0.1  # m/s down the fall line (a tenth of the top speed) above which a rover slides
SLOPE_SPIN_UP = 1.0  # s of driving before the steady window measure_slope_drive's rates use
PLANE_MARGIN = 1.0  # m: a drive ends this close to the heightfield's edge (it would fall off)
# deg the chassis may tilt from the ground's normal before it counts as off its wheels (tipped): on
# flat ground it stands within 2 degrees of it; resting on the chassis' rear edge and rear wheels it
# is pitched 23 degrees (atan(0.101 / 0.238): the box's lower rear edge about the rear wheels' contact).
OFF_WHEELS_DEG = 15.0


def slope_gravity(g: float, slope_deg: float) -> np.ndarray:
    """``(3,)`` m/s^2: gravity of magnitude ``g`` tilted by ``slope_deg`` about the y axis, so
    that flat ground is a plane rising along +x (uphill +x, the fall line -x)."""
    tilt = math.radians(slope_deg)
    return np.array([-g * math.sin(tilt), 0.0, -g * math.cos(tilt)])


def _slope_heading(direction: str) -> tuple[float, float, np.ndarray]:
    """``(yaw rad, rim speed m/s, (2,) unit vector of the commanded motion)`` of ``direction``
    on the plane rising along +x."""
    if direction == "up":
        return 0.0, 1.0, np.array([1.0, 0.0])
    if direction == "down":
        return math.pi, 1.0, np.array([-1.0, 0.0])
    if direction in ("across", "parked"):
        return math.pi / 2.0, 1.0 if direction == "across" else 0.0, np.array([0.0, 1.0])
    raise ValueError(f"slope direction must be one of {', '.join(SLOPE_DIRECTIONS)}, got {direction!r}")


def slope_outcome(direction: str, tipped: bool, slide_rate: float, progress_rate: float, rim_speed: float) -> str:
    """How a drive on a slope ended, from its steady window's rates (m/s; ``slide_rate`` down
    the fall line, or for ``down`` how much faster the chassis goes down than its rims roll;
    ``progress_rate`` along the commanded direction, ``rim_speed`` the rims' mean |speed|):
    ``"tips"`` (it rolled or pitched off its wheels, or over), else ``"slides"`` (``slide_rate`` over
    :data:`SLIDE_RATE`), else ``"stalls"`` (rims turning faster than 0.1 m/s yet
    under the stuck threshold's progress, :data:`~rover_env.rover.STUCK_PROGRESS` m in
    :data:`~rover_env.rover.STUCK_WINDOW` s), else ``"drives"`` (``"holds"`` parked)."""

    if tipped:
        return "tips"
    if slide_rate > SLIDE_RATE:
        return "slides"
    if direction != "parked" and rim_speed > 0.1 and progress_rate < STUCK_PROGRESS / STUCK_WINDOW:
        return "stalls"
    return "holds" if direction == "parked" else "drives"


def measure_slope_drive(slope_deg: float, direction: str, seconds: float = 5.0, physics=None,
                        spin_up: float = SLOPE_SPIN_UP) -> dict:
    """Drive the MuJoCo rover (its own gravity, Mars') on flat ground under gravity tilted by
    ``slope_deg`` about y (:func:`slope_gravity`: the same physics as an inclined plane rising
    along +x): ``"up"`` it, ``"down"`` it, ``"across"`` it (heading +y, perpendicular to the
    fall line), at full rims (1 m/s) and with no steering, or ``"parked"`` across it (rims 0).
    It settles (:meth:`~rover_env.rover.Physics.settle`, rims 0), drives ``spin_up`` s, then
    ``seconds`` s over which its rates are measured; the drive ends early if it tips (its
    chassis more than :data:`OFF_WHEELS_DEG` from the ground's normal, or its upright against
    gravity below :data:`~rover_env.rover.FLIPPED_UPRIGHT`) or comes within
    :data:`PLANE_MARGIN` of the heightfield's edge.

    Returns, JSON-ready (m, m/s, deg, W; displacements from the settled pose):
        ``slope_deg``, ``direction``, ``rims`` (m/s commanded), ``seconds`` (s driven);
        ``progress``: displacement along the commanded direction (for parked, along its heading),
        m; ``speed``: its rate over the steady window, m/s; ``rim_speed``: the rims' mean speed
        then, m/s; ``slide``: displacement down the fall line (negative: it went up), m, and
        ``slide_rate`` over the steady window, m/s; ``slip``: the rims' roll less the progress, m
        (positive: the wheels spin, negative: the chassis outruns them), and ``slip_rate``, m/s;
        ``yaw_drift``: the heading's change, deg; ``max_roll``, ``max_pitch``: the chassis'
        worst |roll| and |pitch| from the true vertical (against gravity, so they include the
        slope), deg; ``min_upright``: the least vertical component of the chassis' z axis
        against gravity (``cos(slope)`` standing on it); ``max_ground_tilt``: the chassis' worst
        tilt from the ground's normal, deg; ``power``: electrical power over the steady window, W;
        ``outcome``: :func:`slope_outcome` (``drives``, ``holds``, ``slides``, ``stalls``, ``tips``).
    """
    from .terrain import EXTENT, GRID

    yaw, rims, commanded = _slope_heading(direction)
    own = physics is None
    physics = read_model() if own else physics
    gravity = physics.model.opt.gravity.copy()
    try:
        physics.model.opt.gravity[:] = slope_gravity(float(np.linalg.norm(gravity)), slope_deg)
        up = -physics.model.opt.gravity / np.linalg.norm(physics.model.opt.gravity)
        centre = np.array([10.0, 10.0]) - commanded * rims * (spin_up + seconds) / 2.0
        physics.set_terrain(np.zeros((GRID, GRID)))
        physics.place_rover(centre, yaw)
        physics.settle()
        start, start_yaw, started = physics.position(), physics.yaw(), float(physics.data.time)
        physics.set_rim_speeds(rims, rims)
        substeps = int(round(CONTROL_PERIOD / physics.timestep()))
        periods, window_start = int(round((spin_up + seconds) / CONTROL_PERIOD)), int(round(spin_up / CONTROL_PERIOD))
        rolls, pitches, uprights, ground_tilts, tipped = [], [], [], [], False
        window = None  # (time s, position, rim distance m, energy Wh) where the steady window began
        for period in range(periods):
            if period == window_start:
                window = (float(physics.data.time), physics.position(), physics.rim_distance(), physics.energy())
            physics.step(substeps)
            xmat = physics.named.data.xmat["chassis"].reshape(3, 3)  # columns: the chassis' axes
            pitches.append(math.degrees(math.asin(float(np.clip(xmat[:, 0] @ up, -1.0, 1.0)))))
            rolls.append(math.degrees(math.asin(float(np.clip(xmat[:, 1] @ up, -1.0, 1.0)))))
            uprights.append(float(xmat[:, 2] @ up))
            ground_tilts.append(math.degrees(math.acos(float(np.clip(physics.upright(), -1.0, 1.0)))))
            position = physics.position()
            tipped = uprights[-1] < FLIPPED_UPRIGHT or ground_tilts[-1] > OFF_WHEELS_DEG
            if tipped or np.minimum(position - EXTENT[0], EXTENT[1] - position).min() < PLANE_MARGIN:
                break
        if window is None:  # it ended within the spin-up: its whole drive is the window
            window = (started, start, 0.0, 0.0)
        elapsed = float(physics.data.time) - window[0]
        moved = physics.position() - start
        steady = physics.position() - window[1]
        rim_speed = (physics.rim_distance() - window[2]) / elapsed
        slide_rate = -steady[0] / elapsed
        speed = float(steady @ commanded) / elapsed
        slip_rate = rim_speed - speed
        drift = physics.yaw() - start_yaw
        return {"slope_deg": float(slope_deg), "direction": direction, "rims": rims,
                "seconds": float(physics.data.time) - started,
                "progress": float(moved @ commanded), "speed": speed, "rim_speed": float(rim_speed),
                "slide": float(-moved[0]), "slide_rate": float(slide_rate),
                "slip": float(physics.rim_distance() - moved @ commanded), "slip_rate": float(slip_rate),
                "yaw_drift": math.degrees(math.atan2(math.sin(drift), math.cos(drift))),
                "max_roll": max(abs(r) for r in rolls), "max_pitch": max(abs(p) for p in pitches),
                "min_upright": min(uprights), "max_ground_tilt": max(ground_tilts),
                "power": (physics.energy() - window[3]) * 3600.0 / elapsed,
                "outcome": slope_outcome(direction, tipped, float(-slip_rate if direction == "down" else slide_rate),
                                         speed, float(rim_speed))}
    finally:
        physics.model.opt.gravity[:] = gravity
        if own:
            physics.free()


def static_slope_limits(physics=None) -> dict:
    """The slopes at which the rover must fail, computed by hand from the model (its masses,
    gravity, friction, servos and geometry, read from ``physics``: default a new one), JSON-ready.

    * ``friction_deg = atan(mu)``: on a plane of slope theta the four wheels press with
      ``m g cos(theta)`` in all and can hold at most ``mu m g cos(theta)`` along it, against
      the ``m g sin(theta)`` gravity pulls down it; ``mu`` is the wheels' sliding friction (the
      wheel geoms' ``priority`` makes theirs the contact's).
    * ``servo_deg``: each side's velocity servo pushes its tendon with at most ``F_max``
      (``forcerange``); the tendon's length is ``sum_j c_j q_j`` over its wheels (``coef``
      ``c_j``), so the servo turns wheel ``j`` with ``gear c_j F`` N·m, and the rims push the
      ground with at most ``F_drive = sum_sides gear F_max sum_j c_j / r`` N (``r`` the wheel
      radius; here 2 x 60 x (0.5 + 0.5) / 0.1651 = 727 N). The slope where
      ``m g sin(theta) = F_drive``: ``asin(F_drive / (m g))``, or None when ``F_drive >= m g``
      (the servos could hold the rover on a wall: friction binds first).
    * ``tip_across_deg = atan(half_track / h)``: across the slope the rover rolls over its
      downhill wheels once gravity's line through the centre of mass ``h`` m above the ground
      passes outside them; ``tip_along_deg = atan(half_wheelbase / h)``: up or down it, it
      pitches over its lower axle. Contacts are taken under the wheels' centres.
    * ``climb_speed_loss``: m/s of rim speed per unit ``sin(theta)`` the velocity servos give
      climbing: they push with ``F = kv (u - v_tendon)``, and climbing needs
      ``m g r sin(theta)`` N·m of wheel torque more than the level; so the rims turn slower by
      ``m g r^2 sin(theta) / (n_sides kv (gear sum_j c_j)^2)`` m/s (here 0.048 sin(theta)).

    Also the figures they rest on: ``mass`` (kg, the chassis' subtree), ``gravity`` (m/s^2),
    ``mu``, ``wheel_radius``, ``drive_force`` (N), ``weight`` (``m g``, N), ``com_height`` (m, settled
    on the level), ``half_track``, ``half_wheelbase`` (m).
    """
    from .terrain import GRID, height_at

    own = physics is None
    physics = read_model() if own else physics
    try:
        model = physics.model
        mass = float(model.body_subtreemass[model.name2id("chassis", "body")])
        g = float(np.linalg.norm(model.opt.gravity))
        wheel_geoms = [model.name2id(name, "geom") for name in WHEELS]
        mu = float(min(model.geom_friction[i, 0] for i in wheel_geoms))
        radius = float(model.geom_size[wheel_geoms[0], 0])
        bodies = [model.name2id(f"{name}_wheel", "body") for name in WHEELS]
        half_track = float(np.mean([abs(model.body_pos[b, 1]) for b in bodies]))
        half_wheelbase = float(np.mean([abs(model.body_pos[b, 0]) for b in bodies]))
        drive_force, gains, leverages = 0.0, [], []
        for actuator in range(model.nu):
            tendon = int(model.actuator_trnid[actuator, 0])
            adr, num = int(model.tendon_adr[tendon]), int(model.tendon_num[tendon])
            leverage = float(model.actuator_gear[actuator, 0] * np.abs(model.wrap_prm[adr:adr + num]).sum())
            drive_force += float(np.abs(model.actuator_forcerange[actuator]).max()) * leverage / radius
            gains.append(float(model.actuator_gainprm[actuator, 0]))
            leverages.append(leverage)
        physics.set_terrain(np.zeros((GRID, GRID)))
        physics.place_rover(np.array([10.0, 10.0]), 0.0)
        physics.settle()
        ground = float(height_at(physics.terrain_heights(), physics.position()))
        com_height = float(physics.named.data.subtree_com["chassis"][2]) - ground
    finally:
        if own:
            physics.free()
    weight = mass * g
    return {"mass": mass, "gravity": g, "weight": weight, "mu": mu, "wheel_radius": radius,
            "drive_force": drive_force, "com_height": com_height, "half_track": half_track,
            "half_wheelbase": half_wheelbase,
            "friction_deg": math.degrees(math.atan(mu)),
            "servo_deg": math.degrees(math.asin(drive_force / weight)) if drive_force < weight else None,
            "tip_across_deg": math.degrees(math.atan(half_track / com_height)),
            "tip_along_deg": math.degrees(math.atan(half_wheelbase / com_height)),
            "climb_speed_loss": weight * radius ** 2 / (len(gains) * float(np.mean(gains))
                                                       * float(np.mean(leverages)) ** 2)}


FAILURES = ("slides", "stalls", "tips")


def _first_failures(records) -> dict:
    """``{failure: the least slope (deg) of ``records`` ending so, or None}`` for each of
    :data:`FAILURES`, and ``any``: the least slope ending in any of them."""
    out = {failure: min((r["slope_deg"] for r in records if r["outcome"] == failure), default=None)
           for failure in FAILURES}
    out["any"] = min((r["slope_deg"] for r in records if r["outcome"] in FAILURES), default=None)
    return out


def slope_limits(slopes=SLOPES_DEG, directions=SLOPE_DIRECTIONS, seconds: float = 5.0, physics=None) -> dict:
    """Everything ``rover-ipp slope-limits`` reports, JSON-ready: ``measured``: direction ->
    one :func:`measure_slope_drive` record per slope of ``slopes`` (deg); ``first_failure``:
    direction -> :func:`_first_failures` over them; ``onset``: direction -> the first failing
    whole degree between the last slope of ``slopes`` it got up and the first it failed on
    (``slope_deg``, ``outcome``; the record of each degree tried in ``tried``), or None when it
    failed on none; ``static``: :func:`static_slope_limits`; and the settings (``slide_rate_limit``
    m/s, ``seconds`` s measured after ``spin_up`` s)."""

    own = physics is None
    physics = read_model() if own else physics
    try:
        measured = {d: [measure_slope_drive(s, d, seconds=seconds, physics=physics) for s in slopes]
                    for d in directions}
        first = {d: _first_failures(records) for d, records in measured.items()}
        onset = {}
        for direction, records in measured.items():
            failing = first[direction]["any"]
            if failing is None:
                onset[direction] = None
                continue
            below = max((r["slope_deg"] for r in records if r["slope_deg"] < failing), default=failing - 5.0)
            tried = [measure_slope_drive(float(s), direction, seconds=seconds, physics=physics)
                     for s in range(int(math.floor(below)) + 1, int(math.ceil(failing)))]
            found = next((r for r in tried if r["outcome"] in FAILURES), None)
            onset[direction] = {"slope_deg": failing if found is None else found["slope_deg"],
                                "outcome": next(r["outcome"] for r in records if r["slope_deg"] == failing)
                                if found is None else found["outcome"], "tried": tried}
        static = static_slope_limits(physics)
    finally:
        if own:
            physics.free()
    return {"slopes_deg": [float(s) for s in slopes], "directions": list(directions), "seconds": seconds,
            "spin_up": SLOPE_SPIN_UP, "slide_rate_limit": SLIDE_RATE, "measured": measured,
            "first_failure": first, "onset": onset, "static": static}
