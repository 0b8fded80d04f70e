"""The planners' slope limit rests on physics: the MuJoCo Husky driven up, down and across slopes
(``rover_env.skid_steer.measure_slope_drive``) fails where the hand-computed friction limit says,
climbs a gentle slope as fast as its velocity servos allow, and the measurement the package ships
(``assets/husky_slopes.json``) and the page that shows it (``docs/traversability.md``) are current."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rover_env.husky import shipped_slope_limits
from rover_env.skid_steer import SLIDE_RATE, measure_slope_drive, slope_outcome, static_slope_limits

ROOT = Path(__file__).resolve().parents[1]
MASS, G_MARS, RADIUS = 56.582, 3.71, 0.1651  # kg, m/s^2, m: husky.xml's total, mars_world.xml's, the wheels'


@pytest.fixture(scope="module")
def physics():
    from rover_env.rover import read_model

    physics = read_model()
    yield physics
    physics.free()


def test_a_drive_is_classed_by_tipping_then_sliding_then_stalling():
    assert slope_outcome("up", True, 5.0, -1.0, 1.0) == "tips"  # tipping first, whatever else happens
    assert slope_outcome("across", False, SLIDE_RATE + 0.01, 1.0, 1.0) == "slides"
    assert slope_outcome("across", False, SLIDE_RATE - 0.01, 1.0, 1.0) == "drives"
    assert slope_outcome("up", False, 0.0, 0.01, 1.0) == "stalls"  # rims at 1 m/s, 1 cm/s: under 5 cm in 3 s
    assert slope_outcome("up", False, 0.0, 0.02, 1.0) == "drives"
    assert slope_outcome("parked", False, 0.0, 0.0, 0.0) == "holds"  # rims at rest: a parked rover holds, not stalls
    with pytest.raises(ValueError, match="slope direction must be one of up, down, across, parked, got 'sideways'"):
        measure_slope_drive(10.0, "sideways")


@pytest.mark.slow
def test_the_hand_limits_are_the_models_friction_servos_and_geometry(physics):
    static = static_slope_limits(physics)
    assert static["mass"] == pytest.approx(MASS) and static["gravity"] == pytest.approx(G_MARS)
    # two sides, each servo's 60 N on a tendon of coefficients 0.5 + 0.5 (gear 1): 60 N·m of wheel torque a side
    assert static["drive_force"] == pytest.approx(2 * 60.0 * (0.5 + 0.5) / RADIUS)
    assert static["servo_deg"] is None  # 727 N against a 210 N weight: the servos could hold it on a wall
    assert static["friction_deg"] == pytest.approx(45.0)  # atan(1)
    # the chassis' 46.034 kg sits 0.06 m above the axles, the wheels on them; the tyres sink at most 5 mm
    assert static["com_height"] == pytest.approx(RADIUS + 46.034 * 0.06 / MASS, abs=0.005)
    assert static["tip_across_deg"] == pytest.approx(math.degrees(math.atan(0.2854 / static["com_height"])))
    assert static["tip_along_deg"] == pytest.approx(math.degrees(math.atan(0.256 / static["com_height"])))
    assert static["friction_deg"] < static["tip_along_deg"] < static["tip_across_deg"]  # it slides before it tips
    assert static["climb_speed_loss"] == pytest.approx(MASS * G_MARS * RADIUS ** 2 / (2 * 60.0))


@pytest.mark.slow
def test_on_ten_degrees_it_climbs_at_its_level_speed_less_what_its_velocity_servos_give(physics):
    level = measure_slope_drive(0.0, "up", physics=physics)
    climb = measure_slope_drive(10.0, "up", physics=physics)
    loss = static_slope_limits(physics)["climb_speed_loss"] * math.sin(math.radians(10.0))  # 0.0083 m/s
    assert climb["outcome"] == "drives" and level["outcome"] == "drives"
    assert climb["rim_speed"] == pytest.approx(level["rim_speed"] - loss, abs=0.002)
    assert climb["speed"] >= 0.98 * climb["rim_speed"]  # the tyres' slip under the climb's traction: under 2%
    # it draws at least the potential energy's rate, m g v sin(10 deg), more than on the level
    assert climb["power"] >= level["power"] + MASS * G_MARS * climb["speed"] * math.sin(math.radians(10.0))
    assert abs(climb["slide"] + climb["progress"]) < 1e-9  # up the slope, the slide is the climb, negated


@pytest.mark.slow
def test_it_fails_at_the_friction_limit_atan_mu_not_before_a_few_degrees_under_it(physics):
    friction = static_slope_limits(physics)["friction_deg"]  # 45 deg
    parked_under, parked_over = (measure_slope_drive(friction + d, "parked", physics=physics) for d in (-1.0, 1.0))
    assert parked_under["outcome"] == "holds" and parked_over["outcome"] == "slides"  # the limit, to a degree
    climb = measure_slope_drive(friction - 5.0, "up", physics=physics)
    assert climb["outcome"] == "drives" and climb["speed"] > 0.5
    assert measure_slope_drive(friction, "up", physics=physics)["outcome"] in ("slides", "stalls", "tips")
    shipped = shipped_slope_limits()
    for direction in ("up", "down", "parked"):  # traction along the fall line: friction's failures
        assert friction - 4.0 <= shipped["onset"][direction]["slope_deg"] <= friction + 1.0, direction
    assert shipped["first_failure"]["across"]["any"] >= 35.0  # across, a slow slide: the planners' 20 deg is far
    assert all(r["outcome"] in ("drives", "holds") for d in shipped["directions"]
               for r in shipped["measured"][d] if r["slope_deg"] <= 35.0)


@pytest.mark.slow
def test_the_shipped_measurement_is_a_fresh_one(physics):
    shipped = shipped_slope_limits()
    at = shipped["slopes_deg"].index(20.0)
    for direction in shipped["directions"]:
        fresh, kept = measure_slope_drive(20.0, direction, physics=physics), shipped["measured"][direction][at]
        assert fresh["outcome"] == kept["outcome"], direction
        for key in ("speed", "rim_speed", "slide_rate", "slip_rate"):  # m/s; another CPU: its last bits
            assert fresh[key] == pytest.approx(kept[key], abs=0.005), (direction, key)
        assert fresh["power"] == pytest.approx(kept["power"], rel=0.01), direction


def test_the_traversability_page_shows_the_shipped_measurement():
    from evaluation.studies.slope_limits import table

    page = (ROOT / "docs" / "traversability.md").read_text()
    assert table(shipped_slope_limits()) in page
    assert (ROOT / "docs" / "slope_limits.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_slope_limits_with_an_unwritable_out_folder_is_one_line_and_exit_2(tmp_path, capsys):
    from evaluation.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("I am a file")
    assert main(["slope-limits", "--out", str(blocker / "slopes.json")]) == 2
    err = capsys.readouterr().err
    assert f"--out's folder {blocker}" in err and err.count("\n") == 1 and "Traceback" not in err
    assert blocker.read_text() == "I am a file"
