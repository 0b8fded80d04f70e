"""Episode videos: the file decodes, has the frames the time-lapse promises, shows the belief
panel beside the camera, and filming leaves the results unchanged."""

import imageio_ffmpeg
import matplotlib.image
import numpy as np
import pytest

from evaluation.core.config import ConfigError, EpisodeConfig
from evaluation.core.mission import run_episode
from evaluation.reports.filming import VideoRecorder
from evaluation.reports.video import VideoOptions
from rover_env.rover import CONTROL_PERIOD
from tests.helpers import without_timings

WIDTH, HEIGHT, TIMELAPSE = 192, 144, 6


def decode(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return (width, height), [np.frombuffer(f, dtype=np.uint8).reshape(height, width, 3) for f in reader]


@pytest.fixture(scope="module")
def filmed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("video")
    config = EpisodeConfig(objective="aefe", world="mujoco", seed=5, budget=8.0)
    options = VideoOptions(folder / "episode.mp4", camera="top_down", timelapse=TIMELAPSE,
                           width=WIDTH, height=HEIGHT, still=folder / "last.png")
    return config, options, run_episode(config, observers=[VideoRecorder(options)])


def test_video_decodes_with_one_frame_per_timelapse_periods_and_per_reading(filmed):
    config, options, result = filmed
    size, frames = decode(options.path)
    assert size == (WIDTH + HEIGHT, HEIGHT)  # the camera view, then the square belief panel
    ticks = round(result["physics"]["simulated_seconds"] / CONTROL_PERIOD)
    readings = sum(not s["initial"] for s in result["samples"])
    expected = 1 + ticks // TIMELAPSE + readings  # the first frame, the time-lapse, the readings
    assert result["video"]["frames"] == expected == len(frames)
    assert ticks > 10 * TIMELAPSE


def test_the_belief_panel_shows_the_mean_and_changes_as_readings_arrive(filmed):
    _, options, _ = filmed
    _, frames = decode(options.path)
    first, last = frames[0][:, WIDTH:].astype(int), frames[-1][:, WIDTH:].astype(int)
    assert first.std() > 20 and last.std() > 20  # a picture, not a blank
    assert np.abs(first - last).mean() > 3  # the belief (and trail, plan, bar) moved on
    # the camera view is the 3-D render, not the panel
    assert np.abs(frames[-1][:, :WIDTH].astype(int).mean(axis=(0, 1)) - last.mean(axis=(0, 1))).max() > 5


def test_the_still_is_the_last_frame(filmed):
    _, options, result = filmed
    _, frames = decode(options.path)
    still = (matplotlib.image.imread(options.still)[..., :3] * 255).round().astype(int)
    assert still.shape == frames[-1].shape
    assert np.abs(still - frames[-1].astype(int)).mean() < 6.0  # the mp4 is lossy
    assert result["video"]["still"] == str(options.still)


def test_filming_does_not_change_the_results(filmed):
    config, _, result = filmed
    plain = run_episode(config)
    assert plain["video"] is None
    strip = lambda r: {k: v for k, v in without_timings(r).items() if k != "video"}  # noqa: E731
    assert strip(result) == strip(plain)


@pytest.mark.parametrize("changes, message", [
    (dict(camera="overhead"), "unknown camera 'overhead'; allowed: top_down, chase, both"),
    (dict(timelapse=0), "timelapse must be an integer >= 1"),
    (dict(width=100), "multiple of 16"),
    (dict(path="clip.avi"), "must end in .mp4"),
])
def test_bad_video_options_are_one_line_errors(tmp_path, changes, message):
    options = VideoOptions(**{"path": tmp_path / "clip.mp4", **changes})
    with pytest.raises(ConfigError, match=message):
        run_episode(EpisodeConfig(world="mujoco", budget=5.0), observers=[VideoRecorder(options)])


def test_a_video_of_the_kinematic_world_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="needs the mujoco world"):
        run_episode(EpisodeConfig(budget=5.0), observers=[VideoRecorder(VideoOptions(tmp_path / "clip.mp4"))])
    assert not (tmp_path / "clip.mp4").exists()


def test_dense_polyline_points_are_close_together_and_on_the_polyline():
    from planners.paths import distance_to_polyline
    from evaluation.reports.video import _dense

    polyline = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.37]])  # a repeated vertex too
    dense = _dense(polyline, spacing=0.05)
    np.testing.assert_array_equal(dense[[0, -1]], polyline[[0, -1]])
    assert np.linalg.norm(np.diff(dense, axis=0), axis=1).max() <= 0.05 + 1e-12
    assert distance_to_polyline(dense, polyline).max() < 1e-12
    assert len(dense) == 1 + 20 + 1 + 8  # ceil(1 / 0.05), the repeat, ceil(0.37 / 0.05)


def test_the_belief_panel_marks_the_forbidden_ground_in_red_and_leaves_the_rest():
    from evaluation.reports.slope_map import slope_map
    from evaluation.reports.video import BeliefPanel
    from planners.energy import TerrainGrid
    from rover_env.terrain import EXTENT, crater_heights

    slope = slope_map(TerrainGrid(crater_heights(), (EXTENT, EXTENT)), 20.0, [[0.0, 20.0], [0.0, 20.0]])
    axis = np.linspace(0.0, 20.0, 30)
    images = []
    for shown in (None, slope):
        panel = BeliefPanel(axis, axis, (0.0, 1.0), 480, budget=10.0, slope=shown)
        panel.update(np.zeros((30, 30)), np.empty((0, 2)), [np.empty((0, 2))], [np.empty((0, 2))], 0.0)
        images.append((panel.frame(np.array([[10.0, 10.0]])).astype(int), panel.pixels, panel.title.get_text()))
        panel.close()
    (plain, pixels, plain_title), (marked, _, marked_title) = images
    gx, gy = np.meshgrid(slope.xs, slope.ys)
    inner = slope.forbidden.copy()  # forbidden points whose neighbours are too: off the outline's pixels
    for shift in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        inner &= np.roll(slope.forbidden, shift, axis=(0, 1))
    rows, cols = pixels(np.stack([gx[inner], gy[inner]], axis=1)).T
    # viridis' floor (68, 1, 84) under red (219, 20, 20) at alpha 0.45: red rises, green stays low
    redder = marked[rows, cols, 0] - plain[rows, cols, 0]
    assert np.median(redder) > 60
    free = ~slope.forbidden
    far = free.copy()  # free points at least 0.5 m from any forbidden one
    for dx in range(-5, 6):
        for dy in range(-5, 6):
            far &= ~np.roll(slope.forbidden, (dy, dx), axis=(0, 1))
    far[:5] = far[-5:] = far[:, :5] = far[:, -5:] = False
    rows, cols = pixels(np.stack([gx[far], gy[far]], axis=1)).T
    assert np.abs(marked[rows, cols] - plain[rows, cols]).max() <= 1
    assert marked_title == plain_title + "\nred: steeper than 20°"


def test_the_video_computes_the_forbidden_ground_from_the_worlds_own_terrain():
    from evaluation.reports.slope_map import config_terrain, slope_map
    from evaluation.reports.video import environment_slope_map
    from rover_env.rover import load
    from rover_env.terrain import crater_ice_field

    env = load("explore", task_kwargs={"terrain": "craters", "field": crater_ice_field(), "random": 0})
    env.reset()
    axis = np.linspace(0.0, 20.0, 40)
    shown = environment_slope_map(env, axis, axis, 25.0)
    expected = slope_map(config_terrain({"terrain": "craters", "seed": 0}), 25.0, [[0.0, 20.0], [0.0, 20.0]])
    # the heightfield holds float32 heights over [0, 2] m: tilts agree to well under a thousandth of a degree
    np.testing.assert_allclose(shown.tilt_deg, expected.tilt_deg, atol=1e-4)
    assert shown.limit_deg == 25.0 and shown.extent == (0.0, 20.0, 0.0, 20.0) and shown.any_forbidden
    assert environment_slope_map(env, axis, axis).limit_deg == 20.0  # no limit given: the default one
