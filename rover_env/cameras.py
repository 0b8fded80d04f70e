"""What a video of the world can be, known without loading MuJoCo: the world's MJCF, its
cameras, the video frame rate and the offscreen framebuffer's size (read from the MJCF's text),
so a command checks its video options before any model or GL context exists."""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parent.parent / "assets"
WORLD_XML = ASSETS / "mars_world.xml"
CAMERAS = ("top_down", "chase")  # the cameras of WORLD_XML
VIDEO_FPS = 25.0  # = 1 / CONTROL_PERIOD: a frame every control period plays in real time
DEFAULT_OFFSCREEN = (640, 480)  # MuJoCo's offwidth x offheight when the MJCF sets none


def offscreen_size(path: Path = WORLD_XML) -> tuple[int, int]:
    """``(offwidth, offheight)`` pixels of the offscreen framebuffer the world MJCF ``path``
    declares (``<visual><global offwidth=... offheight=...>``, MuJoCo's 640 x 480 where it sets
    none): the largest camera view that can be rendered. Read from the file without compiling
    it, so checking a video size loads no model; a file that cannot be read or parsed gives
    MuJoCo's defaults (compiling it reports the problem)."""
    import xml.etree.ElementTree as ET

    width, height = DEFAULT_OFFSCREEN
    try:
        element = ET.parse(path).getroot().find("visual/global")
        if element is not None:
            width = int(element.get("offwidth", width))
            height = int(element.get("offheight", height))
    except (OSError, ET.ParseError, ValueError):
        pass
    return width, height
