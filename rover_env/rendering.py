"""Offscreen rendering of the rover world (EGL by default) and mp4 video through imageio-ffmpeg.

Frames come from the ``top_down`` camera (the whole domain) or the rover's ``chase`` camera.
The traveled trail, the planned path and the measurement points are drawn into the scene as
extra geoms: the trail as white lines just above the ground, the plan as orange ones (a
team's in each rover's colour), the readings as spheres coloured by value.

``MUJOCO_GL=egl`` is chosen on import of :mod:`rover_env` when no display is set. If no GL
backend can start, :class:`RenderError` says so in one line.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco as mj
import numpy as np

from ._gl import GL_STARTUP_ERROR
from .cameras import CAMERAS, VIDEO_FPS
from .fleet import ROVER_COLOURS

TRAIL_RGBA = np.array([1.0, 1.0, 1.0, 0.9], dtype=np.float32)
PLAN_RGBA = np.array([1.0, 0.45, 0.0, 0.9], dtype=np.float32)


class RenderError(RuntimeError):
    """No OpenGL backend could start; the message says what to install or set."""


class VideoWriteError(OSError):
    """A video that could not be written whole (a full disk, a file size limit, ffmpeg failing);
    one line saying which file and why. Its partial file is removed."""


def no_backend_message(err: Exception) -> str:
    backend = os.environ.get("MUJOCO_GL", "egl")
    if backend in ("off", "disable", "disabled", "false", "0") and GL_STARTUP_ERROR:
        backend = GL_STARTUP_ERROR[0][0]
    cause = (str(err).strip().splitlines() or [""])[0]
    return (f"cannot start MuJoCo's {backend} renderer ({type(err).__name__}: {cause}); install Mesa's EGL "
            "(apt-get install libegl1 libgl1-mesa-dri) or set MUJOCO_GL=osmesa (with libosmesa6) "
            "or MUJOCO_GL=glfw on a machine with a display")


def _value_rgba(value: float, lo: float, hi: float) -> np.ndarray:
    """Blue (low) to yellow (high)."""
    t = float(np.clip((value - lo) / max(hi - lo, 1e-9), 0.0, 1.0))
    return np.array([t, 0.35 + 0.6 * t, 1.0 - t, 1.0], dtype=np.float32)


class SceneDecorations:
    """The trails, the plans and the readings to draw: a ``scene_callback`` for ``Physics.render``.

    Args:
        ground: callable ``(points (..., 2)) -> heights`` for placing marks on the terrain.
        value_range: readings mapped to colour from ``lo`` to ``hi``.
        rovers: how many rovers' trails and plans; one rover's are white and orange, a team's
            in each rover's colour (:data:`rover_env.fleet.ROVER_COLOURS`), the trail paler.
    """

    def __init__(self, ground, value_range=(-1.0, 3.0), max_trail: int = 1000, rovers: int = 1):
        self.ground = ground
        self.value_range = value_range
        self.max_trail = max_trail
        self.trails: list[list[np.ndarray]] = [[] for _ in range(rovers)]
        self.plans = [np.empty((0, 2)) for _ in range(rovers)]
        self.samples: list[tuple[np.ndarray, float]] = []
        if rovers == 1:
            self.trail_rgba, self.plan_rgba = [TRAIL_RGBA], [PLAN_RGBA]
        else:
            colours = [np.array([*ROVER_COLOURS[k], 0.95], dtype=np.float32) for k in range(rovers)]
            self.plan_rgba = colours
            self.trail_rgba = [np.concatenate([0.5 + 0.5 * c[:3], [0.9]]).astype(np.float32) for c in colours]

    @property
    def trail(self) -> list:
        """The (first) rover's trail points."""
        return self.trails[0]

    @trail.setter
    def trail(self, points) -> None:
        self.trails[0] = list(points)

    @property
    def plan(self) -> np.ndarray:
        return self.plans[0]

    def add_trail_point(self, position: np.ndarray, min_spacing: float = 0.25, rover: int = 0) -> None:
        trail = self.trails[rover]
        if not trail or np.linalg.norm(position - trail[-1]) >= min_spacing:
            trail.append(np.asarray(position, dtype=float).copy())

    def add_sample(self, position: np.ndarray, value: float) -> None:
        self.samples.append((np.asarray(position, dtype=float).copy(), float(value)))

    def set_plan(self, points: np.ndarray, rover: int = 0) -> None:
        """Rover ``rover``'s planned path to draw, ``(K, 2)`` metres (empty to draw none)."""
        self.plans[rover] = np.asarray(points, dtype=float).reshape(-1, 2).copy()

    def __call__(self, physics, scene: mj.MjvScene) -> None:
        # The scene holds a fixed number of geoms: the readings first, then the plans, then as
        # much of each trail as still fits, shared alike (thinned evenly, the newest point kept).
        for position, value in self.samples:
            geom = _new_geom(scene)
            if geom is None:
                return
            z = float(self.ground(position[None])[0]) + 0.15
            mj.mjv_initGeom(geom, mj.mjtGeom.mjGEOM_SPHERE, np.array([0.14, 0.0, 0.0]),
                            np.array([position[0], position[1], z]), np.eye(3).ravel(),
                            _value_rgba(value, *self.value_range))
        for plan, rgba in zip(self.plans, self.plan_rgba):
            if not self._polyline(scene, plan, rgba, 4.0, 0.06):
                return
        for k, (trail, rgba) in enumerate(zip(self.trails, self.trail_rgba)):
            trail = np.array(trail[-self.max_trail:])
            room = (scene.maxgeom - scene.ngeom) // (len(self.trails) - k)
            if len(trail) - 1 > room > 0:
                keep = np.unique(np.linspace(len(trail) - 1, 0, room + 1).round().astype(int))
                trail = trail[keep]
            self._polyline(scene, trail, rgba, 3.0, 0.04)

    def _polyline(self, scene, points: np.ndarray, rgba, width: float, lift: float) -> bool:
        """Lines ``width`` pixels wide along ``points (K, 2)``, ``lift`` m above the ground (lines
        cost software GL a fraction of what capsules do); False once the scene is full."""
        if len(points) < 2:
            return True
        z = self.ground(points) + lift
        for a, b, za, zb in zip(points[:-1], points[1:], z[:-1], z[1:]):
            geom = _new_geom(scene)
            if geom is None:
                return False
            mj.mjv_initGeom(geom, mj.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), rgba)
            mj.mjv_connector(geom, mj.mjtGeom.mjGEOM_LINE, width,
                             np.array([a[0], a[1], za]), np.array([b[0], b[1], zb]))
        return True


def _new_geom(scene: mj.MjvScene):
    """Append a geom slot to the scene (``scene.geoms`` spans the first ``ngeom``), or None."""
    if scene.ngeom >= scene.maxgeom:
        return None
    scene.ngeom += 1
    return scene.geoms[scene.ngeom - 1]


def render_frame(physics, camera: str = "top_down", width: int = 640, height: int = 480,
                 decorations: SceneDecorations | None = None) -> np.ndarray:
    """``(height, width, 3)`` uint8 RGB from ``camera`` (``chase``: the physics' chase camera,
    a team's first rover's); RenderError when GL cannot start."""
    if camera == "chase":
        camera = getattr(physics, "CHASE_CAMERA", "chase")
    elif camera not in CAMERAS:
        raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
    ensure_gl_context(physics)

    def callback(physics, scene):
        # Shadows cost half the frame rate in software GL; from straight above they add little.
        scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = camera != "top_down"
        if decorations is not None:
            decorations(physics, scene)

    return physics.render(height=height, width=width, camera_id=camera, scene_callback=callback)


def ensure_gl_context(physics) -> None:
    """Create the physics' GL context if needed; RenderError (one line) if none can start."""
    if GL_STARTUP_ERROR:
        raise RenderError(no_backend_message(GL_STARTUP_ERROR[0][1]))
    try:
        physics.contexts  # noqa: B018 - the first access creates the context
    except Exception as err:  # dm_control raises ImportError, RuntimeError or its own Error
        raise RenderError(no_backend_message(err)) from None


class VideoWriter:
    """mp4 (H.264, yuv420p) through imageio-ffmpeg; ``append(frame)``, then ``close()``.

    The frames go to a hidden partial file beside ``path`` (``.<stem>.partial<pid>.mp4``),
    which a :meth:`close` that finishes renames to ``path``. :meth:`discard`, a close with no
    frames, and a close after a failed :meth:`append` or one that fails itself remove it
    instead: a film that fails leaves no empty or broken file, and a file already at ``path``
    is replaced only by a finished one. A close finishes only when ffmpeg exited cleanly and the
    file holds every frame appended; otherwise, as when ffmpeg stops taking frames,
    :class:`VideoWriteError` says why (imageio-ffmpeg itself ignores ffmpeg's exit status, so a
    full disk would otherwise leave a truncated file that looks finished)."""

    def __init__(self, path: Path, width: int, height: int, fps: float = 30.0):
        import imageio_ffmpeg

        self.path = Path(path)
        self.partial = self.path.with_name(f".{self.path.stem}.partial{os.getpid()}{self.path.suffix}")
        self.frames = 0
        self.last_frame: np.ndarray | None = None
        self.failed = False
        self._writer = imageio_ffmpeg.write_frames(str(self.partial), (width, height), fps=fps,
                                                   macro_block_size=16, quality=7)
        try:
            self._writer.send(None)
        except BaseException:
            self.discard()
            raise
        # The ffmpeg process, a local of imageio-ffmpeg's generator (None if that ever changes:
        # then the frame count alone tells a finished file).
        frame = getattr(self._writer, "gi_frame", None)
        self._process = frame.f_locals.get("p") if frame is not None else None

    def append(self, frame: np.ndarray) -> None:
        try:
            self.last_frame = np.ascontiguousarray(frame, dtype=np.uint8)
            self._writer.send(self.last_frame)
        except OSError:  # ffmpeg stopped taking frames: it failed, or the file could not grow
            self.failed = True
            message = self._failure()
            self.discard()
            raise VideoWriteError(message) from None
        except BaseException:
            self.failed = True
            raise
        self.frames += 1

    def close(self) -> None:
        """Finish the file at ``path``; or, with no frames or after a failed append, remove it.
        VideoWriteError (the partial file removed) if ffmpeg failed or the file is incomplete."""
        if self._writer is None:
            return
        if self.failed or self.frames == 0:
            self.discard()
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
            problem = self._unfinished()
            if problem:
                raise VideoWriteError(self._failure(problem))
            os.replace(self.partial, self.path)
        except OSError as err:
            self.partial.unlink(missing_ok=True)
            if isinstance(err, VideoWriteError):
                raise
            raise VideoWriteError(f"cannot write the video {self.path}: {err.strerror or err}") from None
        except BaseException:
            self.partial.unlink(missing_ok=True)
            raise

    def _unfinished(self) -> str | None:
        """Why the closed partial file is not a whole video, or None if it is."""
        import imageio_ffmpeg

        code = None if self._process is None else self._process.poll()
        if code:
            return f"ffmpeg exited with status {code}"  # _failure words it
        try:
            frames, _ = imageio_ffmpeg.count_frames_and_secs(str(self.partial))
        except (RuntimeError, OSError):
            return "ffmpeg left a file it cannot read back"
        if frames != self.frames:
            return f"the file holds {frames} of the {self.frames} frames"
        return None

    def _failure(self, problem: str | None = None) -> str:
        """The one line saying that and why the video failed, after ffmpeg ended or was told to."""
        import signal

        why = problem
        code = None
        if self._process is not None:
            try:
                code = self._process.wait(timeout=5)
            except Exception:  # still running after being told to stop: its status says nothing
                code = None
        if code is not None and code < 0:
            name = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
            why = f"ffmpeg was killed by {name}" + (" (the file size limit, ulimit -f, was reached)"
                                                     if name == "SIGXFSZ" else "")
        elif code:
            why = f"ffmpeg exited with status {code}"
        try:
            if os.statvfs(self.path.parent).f_bavail == 0:
                why = "no space left on device" + (f"; {why}" if why else "")
        except OSError:
            pass
        return (f"the video {self.path} could not be written after {self.frames} frames: "
                f"{why or 'ffmpeg stopped taking frames'}; its partial file was removed")

    def discard(self) -> None:
        """Stop writing and remove what was written (``path`` is left as it was); ffmpeg is
        stopped, not waited for."""
        writer, self._writer = self._writer, None
        try:
            process = getattr(self, "_process", None)
            if writer is not None and process is not None and process.poll() is None:
                process.kill()  # encoding the rest of a film that is thrown away is wasted time
            if writer is not None:
                writer.close()
        except Exception:  # ffmpeg's complaint about a file that is being thrown away
            pass
        finally:
            self.partial.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ExploreVideo:
    """Records an ``explore`` or ``fleet_explore`` environment's drive to mp4, time-lapsed.

    A frame is written when recording starts, every ``every``-th control period (25 Hz) while
    the rover drives and brakes, and after each reading (:meth:`add_sample`). At
    :data:`VIDEO_FPS` = 25 frames/s the clip runs about ``every`` times faster than the
    mission. Frames come from ``camera`` (``top_down``, ``chase`` or ``both`` side by side),
    with every rover's trail, its plan (:meth:`set_plan`) and the readings drawn in;
    ``side_panel``, if given, is a callable ``side_panel(physics) -> (height, W, 3) uint8``
    image placed to the right of every frame. Call :meth:`close` at the end.
    """

    def __init__(self, env, path: Path, camera: str = "chase", width: int = 640, height: int = 480,
                 every: int = 5, side_panel=None, panel_width: int = 0):
        if camera not in (*CAMERAS, "both"):
            raise ValueError(f"camera must be one of top_down, chase, both; got {camera!r}")
        if not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1 control periods, got {every!r}")
        from .terrain import height_at

        self.env, self.camera, self.width, self.height, self.every = env, camera, width, height, every
        self.side_panel = side_panel
        physics = env.physics
        ensure_gl_context(physics)
        self.decorations = SceneDecorations(lambda p: height_at(physics.terrain_heights(), p),
                                            rovers=len(physics.positions()))
        view = physics.model.vis.global_
        if width > view.offwidth or height > view.offheight:
            raise ValueError(f"a {width} x {height} camera view does not fit the model's {view.offwidth} x "
                             f"{view.offheight} offscreen framebuffer (<visual><global offwidth offheight>)")
        frame_width = (2 * width if camera == "both" else width) + (panel_width if side_panel else 0)
        self._ticks = 0
        self.writer = VideoWriter(path, frame_width, height, VIDEO_FPS)
        try:
            env.task.tick_callbacks.append(self._tick)
            self._film(physics)
        except BaseException:
            self.discard()
            raise

    def _film(self, physics) -> None:
        """Render a frame and append it; a failure marks the film failed (:meth:`close` then
        removes it)."""
        try:
            frame = self._render(physics)
        except BaseException:
            self.writer.failed = True
            raise
        self.writer.append(frame)

    def _render(self, physics) -> np.ndarray:
        cameras = CAMERAS if self.camera == "both" else (self.camera,)
        frames = [render_frame(physics, c, self.width, self.height, self.decorations) for c in cameras]
        if self.side_panel is not None:
            frames.append(self.side_panel(physics))
        return np.concatenate(frames, axis=1)

    def _tick(self, physics) -> None:
        for k, position in enumerate(physics.positions()):
            self.decorations.add_trail_point(position, rover=k)
        self._ticks += 1
        if self._ticks % self.every == 0:
            self._film(physics)

    def set_plan(self, points: np.ndarray, rover: int = 0) -> None:
        self.decorations.set_plan(points, rover)

    def add_sample(self, position: np.ndarray, value: float) -> None:
        self.decorations.add_sample(position, value)
        self._film(self.env.physics)

    @property
    def frames(self) -> int:
        return self.writer.frames

    @property
    def last_frame(self) -> np.ndarray | None:
        """The last frame written, ``(height, W, 3)`` uint8."""
        return self.writer.last_frame

    @property
    def ticks(self) -> int:
        """Control periods recorded so far."""
        return self._ticks

    def close(self) -> None:
        """Detach from the environment and finish the mp4 (removed instead if filming failed)."""
        if self._tick in self.env.task.tick_callbacks:
            self.env.task.tick_callbacks.remove(self._tick)
        self.writer.close()

    def discard(self) -> None:
        """Detach from the environment and remove the partial mp4 (a file already at the path
        is left as it was)."""
        if self._tick in self.env.task.tick_callbacks:
            self.env.task.tick_callbacks.remove(self._tick)
        self.writer.discard()
