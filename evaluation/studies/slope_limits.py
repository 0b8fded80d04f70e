"""``rover-ipp slope-limits``: the MuJoCo Husky driven up, down and across slopes of 10 to 50
degrees at full rims, and parked across them (:func:`rover_env.skid_steer.slope_limits`): where it
slides, stalls or tips, beside the limits computed by hand (friction, servo force, tipping). It
grounds the planners' ``--max-slope``. ``--write`` keeps the measurement as the file the package
ships (``assets/husky_slopes.json``); ``--out FILE`` writes the JSON elsewhere.
``python -m evaluation.studies.slope_limits FIGURE.png`` draws the shipped measurement (the
figure of ``docs/traversability.md``).
"""

from __future__ import annotations

import sys

from . import LISTED
from .base import Study, measurement_study, no_configs

# direction -> (its column's title, the record's rate shown as its fall-line loss, its label)
COLUMNS = {"up": ("up the slope", "slip_rate", "slip"), "down": ("down it", "slip_rate", "skid"),
           "across": ("across it", "slide_rate", "slide"), "parked": ("parked across it", "slide_rate", "slide")}


def _cell(record: dict) -> str:
    title, key, label = COLUMNS[record["direction"]]
    rate = -record[key] if record["direction"] == "down" else record[key]
    speed = "" if record["direction"] == "parked" else f"{record['speed']:.2f} m/s, "
    return f"{record['outcome']}, {speed}{label} {rate:.3f} m/s"


def _degrees(value) -> str:
    return "none" if value is None else f"{value:g}°"


def table(limits: dict) -> str:
    """The measurement by slope and direction, the first failures and the hand-computed limits,
    as markdown."""
    directions = limits["directions"]
    rows = ["| slope | " + " | ".join(COLUMNS[d][0] for d in directions) + " |",
            "|---|" + "---|" * len(directions)]
    for i, slope in enumerate(limits["slopes_deg"]):
        rows.append(f"| {slope:g}° | " + " | ".join(_cell(limits["measured"][d][i]) for d in directions) + " |")
    failures = ["| direction | first slide | first stall | first tip | first failure (grid) | onset (1° steps) |",
                "|---|---|---|---|---|---|"]
    for d in directions:
        first, onset = limits["first_failure"][d], limits["onset"][d]
        at = "none" if onset is None else f"{onset['slope_deg']:g}° ({onset['outcome']})"
        cells = [_degrees(first[key]) for key in ("slides", "stalls", "tips", "any")]
        failures.append(f"| {d} | " + " | ".join(cells) + f" | {at} |")
    s = limits["static"]
    servo = ("none (the servos' {:.0f} N exceed the weight, {:.0f} N)".format(s["drive_force"], s["weight"])
             if s["servo_deg"] is None else f"{s['servo_deg']:.1f}°")
    hand = ["| hand-computed limit | slope |", "|---|---|",
            f"| friction, atan(mu), mu = {s['mu']:g} | {s['friction_deg']:.1f}° |",
            f"| servo force, asin(F_drive / (m g)), F_drive = {s['drive_force']:.0f} N | {servo} |",
            f"| tipping across, atan(half track {s['half_track']:.3f} m / centre of mass height "
            f"{s['com_height']:.3f} m) | {s['tip_across_deg']:.1f}° |",
            f"| tipping along, atan(half wheelbase {s['half_wheelbase']:.3f} m / {s['com_height']:.3f} m) "
            f"| {s['tip_along_deg']:.1f}° |"]
    notes = (f"Each cell: the outcome, the speed along the commanded direction over the {limits['seconds']:g} s after "
             f"a {limits['spin_up']:g} s spin-up, and the motion down the fall line that the rims did not command "
             f"(up: the rims' slip; down: the chassis outrunning its rims; across and parked: the slide). A rover "
             f"slides above {limits['slide_rate_limit']:g} m/s. m = {s['mass']:.3f} kg, g = {s['gravity']:g} m/s^2; "
             f"the velocity servos give {s['climb_speed_loss']:.4f} sin(slope) m/s of rim speed climbing.")
    return "\n".join(["\n".join(rows), "", notes, "", "\n".join(failures), "", "\n".join(hand)])


def figure(limits: dict):
    """Speed along the commanded direction, and the uncommanded motion down the fall line
    (:data:`COLUMNS`), against slope per direction, the failing slopes crossed, with the hand
    limits as vertical lines: a matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.0, 6.4), sharex=True)
    failing = ("slides", "stalls", "tips")
    for i, direction in enumerate(limits["directions"]):
        records = sorted(limits["measured"][direction] + ((limits["onset"][direction] or {}).get("tried") or []),
                         key=lambda r: r["slope_deg"])
        slopes = [r["slope_deg"] for r in records]
        _, key, label = COLUMNS[direction]
        losses = [-r[key] if direction == "down" else r[key] for r in records]
        colour = f"C{i}"
        if direction != "parked":
            top.plot(slopes, [r["speed"] for r in records], "-o", color=colour, ms=3, label=direction)
        bottom.plot(slopes, losses, "-o", color=colour, ms=3, label=f"{direction} ({label})")
        for r, loss in zip(records, losses):
            if r["outcome"] in failing:
                if direction != "parked":
                    top.plot(r["slope_deg"], r["speed"], "x", color=colour, ms=8, mew=2)
                bottom.plot(r["slope_deg"], loss, "x", color=colour, ms=8, mew=2)
    s = limits["static"]
    for ax in (top, bottom):
        for value, style in ((s["friction_deg"], "--"), (s["tip_along_deg"], ":"), (s["tip_across_deg"], "-.")):
            ax.axvline(value, color="0.3", ls=style, lw=1)
        ax.grid(alpha=0.3)
    for value, text in ((s["friction_deg"], "atan(mu)"), (s["tip_along_deg"], "tip along"),
                        (s["tip_across_deg"], "tip across")):
        top.annotate(text, (value, 1.0), xycoords=("data", "axes fraction"), rotation=90, va="top", ha="right",
                     fontsize=7, color="0.3")
    bottom.axhline(limits["slide_rate_limit"], color="C3", lw=0.8, ls="--")
    bottom.annotate(f"slides above {limits['slide_rate_limit']:g} m/s", (30.0, limits["slide_rate_limit"]), fontsize=7,
                    color="C3", va="bottom")
    top.set_ylabel("speed along the command [m/s]")
    top.set_ylim(-1.6, 2.4)
    bottom.set_ylabel("uncommanded motion down the fall line [m/s]")
    bottom.set_yscale("symlog", linthresh=0.01)
    bottom.set_ylim(-0.01, 5.0)
    bottom.set_xlabel("slope [deg] (Mars gravity, wheel friction 1; x: slides, stalls or tips)")
    top.legend(fontsize=8, loc="lower left")
    bottom.legend(fontsize=8, loc="upper left")
    top.set_title("MuJoCo Husky at full rims on a slope, no steering", fontsize=9)
    fig.tight_layout()
    return fig


run_study, add_arguments, command = measurement_study(
    "rover_env.skid_steer:slope_limits", table, "rover_env.husky:SLOPES_FILE",
    "the package's slope measurement (assets/husky_slopes.json), on which the planners' "
    "slope limit rests")


STUDY = Study(*LISTED["slope_limits"], configs=no_configs, run=run_study, report=None, figure=None,
              add_arguments=add_arguments, command=command)


if __name__ == "__main__":  # python -m evaluation.studies.slope_limits FIGURE.png: the shipped measurement drawn
    from rover_env.husky import shipped_slope_limits

    if len(sys.argv) != 2:
        sys.exit("usage: python -m evaluation.studies.slope_limits FIGURE.png")
    figure(shipped_slope_limits()).savefig(sys.argv[1], dpi=120)
