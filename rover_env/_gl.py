"""The GL backend, chosen before dm-control is first imported.

dm-control loads the GL backend named by ``MUJOCO_GL`` on import and fails outright if it
cannot. This module picks Mesa's EGL (``MUJOCO_GL=egl``) when no display is set and the
variable is not already chosen, and imports dm-control's renderer; if that backend cannot
start, it loads dm-control without a renderer (the physics needs no GL) and keeps the error
in :data:`GL_STARTUP_ERROR`, for a one-line :class:`rover_env.rendering.RenderError` when a
frame is asked for. Every module that imports dm-control imports this one first.
"""

import os
import sys

GL_STARTUP_ERROR: list = []  # (the backend that was asked for, the error it gave)

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

try:
    import dm_control._render  # noqa: F401
except Exception as err:  # ImportError, RuntimeError, AttributeError from PyOpenGL
    GL_STARTUP_ERROR.append((os.environ.get("MUJOCO_GL", ""), err))
    for _name in [m for m in sys.modules if m.startswith("dm_control._render")]:
        del sys.modules[_name]
    os.environ["MUJOCO_GL"] = "disable"
    import dm_control._render  # noqa: F401, E402
