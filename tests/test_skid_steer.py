"""The skid-steer measurement (:mod:`rover_env.skid_steer`): the estimator recovers the yaw rate,
the speed and chi of a differential drive simulated in closed form; the MuJoCo rover's figures
obey what any skid-steer vehicle must (chi >= 1, turns wider than ideal, in place without
drift, full speed straight) and are the calibrated Husky's (issue 21: chi in [1.5, 2.6], at
least 1.2 rad/s in place, 1.0 m/s top speed, on the flat and on the procedural terrain); and
the controller steers with the track the shipped calibration holds, which a new measurement
reproduces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rover_env.husky import TRACK, WHEELBASE, shipped_calibration
from rover_env.skid_steer import (PUBLISHED, TURN_RADII, Turn, calibrate_rover, effective_track_multiplier,
                                  fitted_effective_track, rim_speeds_for_radius, skid_steer_figures, steady_motion)

CHI_RANGE = (1.5, 2.6)  # issue 21: between Clearpath's A300 (1.75) and a published MuJoCo Husky (2.57)


def drive_in_closed_form(left: float, right: float, chi: float, seconds: float = 4.0, dt: float = 0.04):
    """The pose trace of a skid-steer rover with effective-track multiplier ``chi``: it turns at
    ``(right - left) / (chi W)`` and drives at ``(left + right) / 2``, exactly."""
    t = np.arange(0.0, seconds + dt / 2, dt)
    omega, v = (right - left) / (chi * TRACK), (left + right) / 2.0
    yaw = 0.3 + omega * t
    if omega == 0:
        xy = np.stack([v * t * math.cos(0.3), v * t * math.sin(0.3)], axis=1)
    else:
        xy = np.stack([(np.sin(yaw) - math.sin(0.3)) * v / omega, (math.cos(0.3) - np.cos(yaw)) * v / omega], axis=1)
    return t, xy + [10.0, 10.0], np.arctan2(np.sin(yaw), np.cos(yaw))  # yaws wrapped, as the physics gives them


@pytest.mark.parametrize("left, right, chi", [(-1.0, 1.0, 1.0), (-1.0, 1.0, 1.8), (0.4, 1.0, 2.6), (1.0, 1.0, 1.0)])
def test_the_estimator_recovers_a_closed_form_drive(left, right, chi):
    rate, speed = steady_motion(*drive_in_closed_form(left, right, chi))
    assert rate == pytest.approx((right - left) / (chi * TRACK), abs=1e-9)
    assert speed == pytest.approx(abs(left + right) / 2.0, rel=1e-3, abs=1e-9)  # chords of the arc: 7e-5 short
    measured = Turn(left, right, rate, speed).chi
    if left == right:
        assert measured is None  # straight: the rims say nothing of the track
    else:
        assert measured == pytest.approx(chi, rel=1e-9)


def wheel_positions() -> dict:
    """``name -> (3,)`` each wheel body's position in the chassis frame, m, from the MJCF."""
    from rover_env.rover import read_model

    physics = read_model()
    try:
        return {f"{end}_{side}": physics.model.body(f"{end}_{side}_wheel").pos.copy()
                for end in ("front", "rear") for side in ("left", "right")}
    finally:
        physics.free()


def test_the_track_is_the_models_wheel_spacing():
    wheels = wheel_positions()
    assert TRACK == pytest.approx(wheels["front_left"][1] - wheels["front_right"][1], abs=1e-4)


def test_rim_speeds_turn_an_ideal_drive_on_the_radius_asked():
    for radius in TURN_RADII:
        left, right = rim_speeds_for_radius(radius)
        assert right == 1.0 and 0 < left < right
        omega, v = (right - left) / TRACK, (left + right) / 2.0
        assert v / omega == pytest.approx(radius, rel=1e-12)
        assert effective_track_multiplier(left, right, omega) == pytest.approx(1.0, rel=1e-12)


def test_the_mujoco_rover_turns_as_a_skid_steer_vehicle_must():
    figures = skid_steer_figures()
    assert figures["top_speed"] == pytest.approx(1.0, rel=0.03)  # the rims' top speed, hardly slipping
    assert figures["straight"]["chi"] is None and abs(figures["straight"]["yaw_rate"]) < 0.01
    in_place = figures["in_place"]
    assert in_place["speed"] < 0.05 and in_place["chi"] >= 1.0  # no drift; it scrubs, never turns faster than ideal
    radii = [figures[f"radius_{r:g}_m"] for r in TURN_RADII]
    for nominal, turn in zip(TURN_RADII, radii):
        assert turn["yaw_rate"] > 0 and turn["chi"] >= 1.0 and turn["radius"] >= nominal * 0.99  # scrub widens a turn
    assert [t["radius"] for t in radii] == sorted(t["radius"] for t in radii)


def test_the_fitted_track_is_least_squares_and_exact_for_one_chi():
    turns = [{"left": -1.0, "right": 1.0}, {"left": 0.3, "right": 1.0}, {"left": 0.7, "right": 1.0}]
    for t in turns:
        t["yaw_rate"] = (t["right"] - t["left"]) / (2.0 * TRACK)  # every turn at chi = 2
    assert fitted_effective_track(turns) == pytest.approx(2.0 * TRACK, rel=1e-12)
    turns[0]["yaw_rate"] *= 1.1  # one turn faster: the fit lies between, closer to the bigger lever
    fitted = fitted_effective_track(turns) / TRACK
    assert 2.0 / 1.1 < fitted < 2.0 and fitted < 2.0 - 0.5 * (2.0 - 2.0 / 1.1)


def test_the_isotropic_estimate_uses_the_models_own_wheelbase_and_track():
    wheels = wheel_positions()
    front, rear = wheels["front_left"][0], wheels["rear_left"][0]
    assert WHEELBASE == pytest.approx(front - rear, abs=1e-4)
    assert PUBLISHED["chi_isotropic_coulomb"] == pytest.approx(1.0 + ((front - rear) / TRACK) ** 2, rel=1e-3)


@pytest.mark.slow
def test_the_calibrated_husky_turns_and_drives_like_one_and_the_controller_uses_its_measured_track():
    from rover_env import controller

    measured = calibrate_rover()
    flat = measured["flat"]
    assert flat["in_place"]["yaw_rate"] >= 1.2
    for name in ["in_place"] + [f"radius_{r:g}_m" for r in TURN_RADII]:
        assert CHI_RANGE[0] <= flat[name]["chi"] <= CHI_RANGE[1], name
    assert flat["top_speed"] == pytest.approx(1.0, abs=0.02)
    for terrain in measured["procedural"]:  # uneven ground, the same figures
        assert terrain["in_place"]["yaw_rate"] >= 1.2
        assert CHI_RANGE[0] <= terrain["in_place"]["chi"] <= CHI_RANGE[1]
        assert CHI_RANGE[0] <= terrain["radius_1_m"]["chi"] <= CHI_RANGE[1]
    slope = measured["slope"]
    assert 0.9 <= slope["uphill"]["speed"] <= 1.0  # it climbs 15 degrees at nearly full speed
    assert slope["parked"]["speed"] < 0.05  # and holds on it, creeping no more than the servos' give
    # the climb costs at least the potential energy's rate, m g v sin(15 deg), at Mars gravity
    climb = 56.582 * 3.71 * slope["uphill"]["speed"] * math.sin(math.radians(15.0))
    assert slope["uphill"]["power"] >= slope["parked_level"]["power"] + climb
    shipped = shipped_calibration()
    assert controller.EFFECTIVE_TRACK == shipped["effective_track"]
    assert measured["effective_track"] == pytest.approx(shipped["effective_track"], rel=1e-3)  # another CPU: its last bits


@pytest.mark.slow
def test_calibrate_rover_prints_the_figures_beside_the_published_ones_and_writes_them(tmp_path, capsys):
    import json

    from evaluation.cli import main

    out = tmp_path / "calibration.json"
    assert main(["calibrate-rover", "--out", str(out)]) == 0
    printed, written = capsys.readouterr().out, json.loads(out.read_text())
    flat = written["flat"]
    assert f"| flat, in place, rims -1 / +1 m/s | {flat['in_place']['yaw_rate']:.2f} rad/s |" in printed
    assert f"| {flat['in_place']['chi']:.2f} |" in printed and "| Clearpath Husky, wheel_separation_multiplier | chi 1.875 |" in printed
    assert f"Effective track (least squares over the flat turns): {written['effective_track']:.3f} m" in printed
    assert written["effective_track"] == pytest.approx(shipped_calibration()["effective_track"], rel=1e-3)
