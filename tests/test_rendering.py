"""Offscreen rendering through EGL: frames, where the rover appears, decorations, mp4 video,
and the one-line error when no GL backend can start."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

import rover_env
from rover_env import rendering as R
from rover_env import terrain as T

WIDTH, HEIGHT = 640, 480
TOP_DOWN_POS, TOP_DOWN_FOVY = np.array([10.0, 10.0, 33.0]), 45.0  # mars_world.xml
CHASSIS_TOP = 0.06 + 0.12375  # m above the chassis origin: the box's top face (husky.xml)
FOCAL = (HEIGHT / 2) / math.tan(math.radians(TOP_DOWN_FOVY) / 2)  # pixels; MuJoCo's fovy is vertical


def top_down_pixel(x, y, z):
    """(u, v) of world point (x, y, z) in the top-down camera, by the pinhole model."""
    depth = TOP_DOWN_POS[2] - z
    return (WIDTH / 2 + FOCAL * (x - TOP_DOWN_POS[0]) / depth,
            HEIGHT / 2 - FOCAL * (y - TOP_DOWN_POS[1]) / depth)


def camera_pixel(physics, camera, point, width=WIDTH, height=HEIGHT):
    """(u, v) of a world point in a named camera, from its pose (MuJoCo cameras look along -z)."""
    position = physics.named.data.cam_xpos[camera]
    axes = physics.named.data.cam_xmat[camera].reshape(3, 3)  # columns: camera x, y, z in world
    local = axes.T @ (np.asarray(point) - position)
    fovy = physics.named.model.cam_fovy[camera]
    focal = (height / 2) / math.tan(math.radians(fovy) / 2)
    return width / 2 + focal * local[0] / -local[2], height / 2 - focal * local[1] / -local[2]


def yellow_mask(image):
    """The chassis' yellow (rgba 0.95 0.75 0.1) under any lighting; the terrain is never this."""
    r, g, b = (image[..., k].astype(float) for k in range(3))
    return (r > 100) & (g > 0.6 * r) & (b < 0.25 * r)


def blue_mask(image):
    r, g, b = (image[..., k].astype(float) for k in range(3))
    return b > r + 40


def white_mask(image):
    return image.min(axis=-1) > 190


def centroid(mask):
    vs, us = np.nonzero(mask)
    return us.mean(), vs.mean()


POSES = [((6.0, 13.0), 0.5, "flat"), ((15.0, 4.0), 2.0, "procedural")]


@pytest.fixture(scope="module")
def scenes():
    """For each pose: the environment and its top-down and chase frames."""
    out = []
    for start, yaw, terrain in POSES:
        env = rover_env.load("drive", task_kwargs={"random": 1, "terrain": terrain, "start": start, "yaw": yaw})
        env.reset()
        out.append(dict(env=env, top=R.render_frame(env.physics, "top_down"),
                        chase=R.render_frame(env.physics, "chase")))
    return out


def test_frames_are_not_blank(scenes):
    for scene in scenes:
        for camera in ("top", "chase"):
            image = scene[camera]
            assert image.shape == (HEIGHT, WIDTH, 3) and image.dtype == np.uint8
            assert image.std() > 10.0, camera
            assert len(np.unique(image.reshape(-1, 3), axis=0)) > 200, camera
        assert np.abs(scene["top"].astype(int) - scene["chase"].astype(int)).mean() > 10


def test_rover_appears_where_the_physics_puts_it_in_the_top_down_view(scenes):
    centres = []
    for scene in scenes:
        physics = scene["env"].physics
        x, y = physics.position()
        u, v = top_down_pixel(x, y, physics.height() + CHASSIS_TOP)
        mask = yellow_mask(scene["top"])
        assert mask.sum() >= 15, "no chassis yellow in the top-down frame"
        cu, cv = centroid(mask)
        assert math.hypot(cu - u, cv - v) < 3.0, ((cu, cv), (u, v))
        vs, us = np.nonzero(mask)
        assert np.hypot(us - u, vs - v).max() < 15.0  # no yellow anywhere but on the rover
        centres.append((cu, cv))
    # the two poses lie on opposite sides of the camera in both x and y
    assert centres[0][0] < WIDTH / 2 < centres[1][0] and centres[1][1] > HEIGHT / 2 > centres[0][1]


def test_rover_is_in_the_chase_view(scenes):
    for scene in scenes:
        physics = scene["env"].physics
        centre = physics.named.data.geom_xpos["chassis"]
        u, v = camera_pixel(physics, "chase", centre)
        assert 0.3 * WIDTH < u < 0.7 * WIDTH and 0.3 * HEIGHT < v < 0.7 * HEIGHT  # camera aims at it
        mask = yellow_mask(scene["chase"])
        assert mask.sum() > 2000  # close up: the rover fills part of the frame
        cu, cv = centroid(mask)
        assert math.hypot(cu - u, cv - v) < 40.0, ((cu, cv), (u, v))


def test_trail_and_sample_decorations_are_drawn_where_they_belong(scenes):
    physics = scenes[0]["env"].physics
    ground = lambda points: T.height_at(physics.terrain_heights(), points)  # noqa: E731
    decorations = R.SceneDecorations(ground, value_range=(-1.0, 3.0))
    sample = np.array([14.0, 14.0])
    decorations.add_sample(sample, -1.0)  # lowest value: blue
    for x in np.linspace(3.0, 8.0, 21):
        decorations.add_trail_point(np.array([x, 16.0]))
    plain = R.render_frame(physics, "top_down")
    drawn = R.render_frame(physics, "top_down", decorations=decorations)

    su, sv = top_down_pixel(*sample, float(ground(sample[None])[0]) + 0.15)
    assert not blue_mask(plain).any()
    blue = blue_mask(drawn)
    assert blue.sum() >= 10
    cu, cv = centroid(blue)
    assert math.hypot(cu - su, cv - sv) < 2.0

    (u0, v0), (u1, _) = top_down_pixel(3.0, 16.0, 0.04), top_down_pixel(8.0, 16.0, 0.04)
    band = np.zeros_like(blue)
    band[int(v0) - 4:int(v0) + 5, int(u0) - 4:int(u1) + 5] = True
    white = white_mask(drawn)
    assert white_mask(plain).sum() == 0
    assert white[band].sum() > 0.9 * (u1 - u0)  # a line at least a pixel wide along the trail
    assert white[~band].sum() == 0
    # nothing else changed: only the trail band and the sample sphere differ
    near_sample = np.hypot(*np.meshgrid(np.arange(WIDTH) - su, np.arange(HEIGHT) - sv)) < 8
    changed = np.any(plain != drawn, axis=-1)
    assert changed[band].sum() > 0 and changed[near_sample].sum() > 0
    assert changed[~(band | near_sample)].sum() == 0


def test_explore_video_writes_the_frames_it_counts(tmp_path):
    import imageio_ffmpeg

    env = rover_env.load("explore", task_kwargs={"random": 0, "terrain": "flat", "budget": 10.0})
    env.reset()
    ticks = []
    env.task.tick_callbacks.append(lambda physics: ticks.append(1))
    path = tmp_path / "drive.mp4"
    width, height, every = 320, 240, 5
    video = R.ExploreVideo(env, path, camera="both", width=width, height=height, every=every)
    timestep = env.step(np.linspace(env.physics.position(), [11.5, 10.5], 32))
    video.add_sample(timestep.observation["measurement_position"], timestep.observation["measurement"][0])
    last = np.concatenate([R.render_frame(env.physics, c, width, height, video.decorations)
                           for c in R.CAMERAS], axis=1)
    video.close()
    assert len(ticks) > 10
    assert video.frames == 1 + len(ticks) // every + 1  # the first, every 5th tick, the sample
    assert video.ticks == len(ticks)
    assert video._tick not in env.task.tick_callbacks  # close() detaches it

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (2 * width, height)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(height, 2 * width, 3) for f in reader]
    assert len(frames) == video.frames
    assert np.abs(frames[-1].astype(int) - last.astype(int)).mean() < 8.0  # lossy, same picture
    assert np.abs(frames[-1].astype(int) - frames[-1][:, ::-1].astype(int)).mean() > 10.0


def test_render_frame_rejects_unknown_cameras(scenes):
    with pytest.raises(ValueError, match="top_down"):
        R.render_frame(scenes[0]["env"].physics, "overhead")


# ------------------------------------------------------------------------------------------
# no GL backend
def assert_one_line_install_hint(message):
    assert "\n" not in message and "\r" not in message, message
    assert "MUJOCO_GL" in message
    assert "apt-get install" in message and "libegl1" in message


def test_no_backend_message_is_one_line_naming_what_to_install():
    message = R.no_backend_message(RuntimeError("x"))
    assert_one_line_install_hint(message)
    assert "RuntimeError: x" in message


def test_no_backend_message_stays_one_line_for_a_multi_line_cause():
    message = R.no_backend_message(ImportError("Cannot initialize a headless EGL display.\nSee the docs."))
    assert_one_line_install_hint(message)


def test_render_frame_wraps_a_failing_context_in_render_error():
    class NoGL:
        @property
        def contexts(self):
            raise RuntimeError("No OpenGL rendering backend is available.")

    with pytest.raises(R.RenderError) as info:
        R.render_frame(NoGL())
    assert_one_line_install_hint(str(info.value))
    assert "No OpenGL rendering backend" in str(info.value)


PROBE = textwrap.dedent("""
    import json
    stage = "import"
    try:
        import rover_env
        from rover_env import rendering
        stage = "render"
        env = rover_env.load("drive", task_kwargs={"random": 0, "terrain": "flat"})
        env.reset()
        rendering.render_frame(env.physics, "top_down", 64, 48)
        print(json.dumps({"outcome": "rendered"}))
    except Exception as err:
        print(json.dumps({"outcome": "error", "stage": stage, "type": type(err).__name__,
                          "message": str(err)}))
""")


@pytest.mark.parametrize("backend,extra", [
    ("osmesa", {}),
    ("glfw", {}),
    ("egl", {"PYOPENGL_PLATFORM": "osmesa"}),  # EGL requested but PyOpenGL told otherwise
])
def test_without_a_gl_backend_render_frame_raises_a_one_line_render_error(backend, extra):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    env.update(MUJOCO_GL=backend, **extra)
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=60)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, f"the probe died without a report: {done.stderr[-2000:]}"
    report = json.loads(lines[-1])
    if report["outcome"] == "rendered":
        pytest.skip(f"MUJOCO_GL={backend} works on this machine")
    assert report["type"] == "RenderError", (
        f"MUJOCO_GL={backend}: {report['type']} at {report['stage']}: {report['message']}")
    assert_one_line_install_hint(report["message"])


def test_new_terrain_reaches_an_existing_render_context_and_creates_none():
    import rover_env
    from rover_env.rendering import render_frame
    from rover_env.terrain import ramp_heights

    env = rover_env.load("explore", task_kwargs={"random": 0, "terrain": "flat"})
    env.reset()
    physics = env.physics
    physics.set_terrain(ramp_heights(12.0))
    assert physics._contexts is None  # writing terrain never creates a GL context
    physics.set_terrain(np.zeros_like(physics.terrain_heights()))
    flat_frame = render_frame(physics, "chase", 160, 120).astype(int)
    physics.set_terrain(ramp_heights(12.0, start_x=9.0))  # uploaded to the live context
    ramp_frame = render_frame(physics, "chase", 160, 120).astype(int)
    assert np.abs(ramp_frame - flat_frame).mean() > 2.0


def test_a_full_scene_keeps_every_reading_and_the_plan_and_thins_the_trail(scenes):
    physics = scenes[0]["env"].physics
    ground = lambda points: T.height_at(physics.terrain_heights(), points)  # noqa: E731
    rng = np.random.default_rng(0)
    decorations = R.SceneDecorations(ground)
    decorations.trail = list(np.abs(np.cumsum(rng.normal(0, 0.3, (1500, 2)), axis=0)) % 20)
    for position in rng.uniform(0, 20, (150, 2)):
        decorations.add_sample(position, 1.0)
    decorations.set_plan(np.linspace([1.0, 1.0], [5.0, 5.0], 48))
    counted = {}

    def count(physics, scene, decorations=None):
        if decorations is not None:
            decorations(physics, scene)
        kinds = [scene.geoms[i].type for i in range(scene.ngeom)]
        counted[decorations is not None] = (scene.ngeom, scene.maxgeom, kinds.count(mujoco.mjtGeom.mjGEOM_SPHERE),
                                            kinds.count(mujoco.mjtGeom.mjGEOM_LINE))

    physics.render(120, 160, camera_id="top_down", scene_callback=count)
    physics.render(120, 160, camera_id="top_down", scene_callback=lambda p, s: count(p, s, decorations))
    model_geoms, _, model_spheres, model_lines = counted[False]
    ngeom, maxgeom, spheres, lines = counted[True]
    assert ngeom == maxgeom  # more was asked for than the scene holds
    assert spheres == model_spheres + 150  # every reading
    trail_lines = lines - model_lines - 47  # the plan's 47 segments are all there
    assert 0 < trail_lines < 1499 and trail_lines == maxgeom - model_geoms - 150 - 47
