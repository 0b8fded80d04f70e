"""``rover-ipp calibrate-rover``: the MuJoCo Husky measured as a skid-steer vehicle
(:func:`rover_env.skid_steer.calibrate_rover`): chi in place and at three turn radii on the flat,
in place and at 1 m on the procedural terrain, the top speed, and the power on the flat and on a
15 degree slope, beside the figures Clearpath and others publish. ``--write`` keeps the
measurement as the file the package ships (``assets/husky_calibration.json``), from which the
heading controller takes its effective track; ``--out FILE`` writes the JSON elsewhere.
"""

from __future__ import annotations


from . import LISTED
from .base import Study, measurement_study, no_configs


def table(calibration: dict) -> str:
    """The measured figures beside the published ones, as markdown."""
    flat, published, slope = calibration["flat"], calibration["published"], calibration["slope"]

    def watts(record) -> str:
        return "—" if record.get("power") is None else f"{record['power']:.0f} W"

    rows = ["| motion | yaw rate | speed | chi | power |", "|---|---|---|---|---|"]
    names = [("in_place", "in place, rims -1 / +1 m/s")] + [
        (key, f"ideal radius {key.split('_')[1]} m") for key in flat if key.startswith("radius_")] + [
        ("straight", "straight, rims 1 m/s")]
    for key, label in names:
        t = flat[key]
        chi = "—" if t["chi"] is None else f"{t['chi']:.2f}"
        rows.append(f"| flat, {label} | {t['yaw_rate']:.2f} rad/s | {t['speed']:.2f} m/s | {chi} | {watts(t)} |")
    for turn in calibration["procedural"]:
        for key, label in (("in_place", "in place"), ("radius_1_m", "ideal radius 1 m")):
            t = turn[key]
            rows.append(f"| procedural terrain {turn['seed']}, {label} | {t['yaw_rate']:.2f} rad/s | {t['speed']:.2f} m/s "
                        f"| {t['chi']:.2f} | {watts(t)} |")
    up, parked = slope["uphill"], slope["parked"]
    rows.append(f"| {slope['slope_deg']:g}° slope, straight up | — | {up['speed']:.2f} m/s | — | {watts(up)} |")
    rows.append(f"| {slope['slope_deg']:g}° slope, parked | — | {parked['speed']:.3f} m/s | — | {watts(parked)} |")
    rows.append(f"| level, parked | — | — | — | {watts(slope['parked_level'])} |")
    lines = ["\n".join(rows), "",
             f"Effective track (least squares over the flat turns): {calibration['effective_track']:.3f} m, "
             f"chi {calibration['chi']:.2f}; the heading controller steers with it.", "",
             "| published | figure |", "|---|---|",
             f"| Clearpath Husky, wheel_separation_multiplier | chi {published['chi_clearpath_husky']} |",
             f"| Clearpath Husky A300 | chi {published['chi_clearpath_a300']} |",
             f"| a published MuJoCo Husky | chi {published['chi_mujoco_husky']} |",
             f"| isotropic Coulomb friction, 1 + (L/W)^2 | chi {published['chi_isotropic_coulomb']:.2f} |",
             f"| Husky top speed | {published['top_speed']} m/s |",
             f"| 480 Wh battery: 8 h standby, 3 h typical | {published['standby_power']:.0f} W, "
             f"{published['typical_power']:.0f} W |"]
    return "\n".join(lines)


run_study, add_arguments, command = measurement_study(
    "rover_env.skid_steer:calibrate_rover", table, "rover_env.husky:CALIBRATION_FILE",
    "the package's calibration (assets/husky_calibration.json), which the heading "
    "controller steers with")


STUDY = Study(*LISTED["rover_calibration"], configs=no_configs, run=run_study, report=None, figure=None,
              add_arguments=add_arguments, command=command)
