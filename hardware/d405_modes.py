"""The depth stream modes of the Intel RealSense D405: which (width, height, fps) the device streams.

A mode the device does not have is refused when the camera is configured (``runtime.cell_config``) and when
the driver is built (``hardware.realsense``), naming the valid modes — not at ``pipeline.start()`` on the day
of a trial, where librealsense says only "Couldn't resolve requests". From librealsense's D405 device
description (its DDS test device, ``unit-tests/dds/d405.py``, Z16 depth): 1280×720 at 5/15/30 fps; 848×480,
640×480, 640×360, 480×270 and 424×240 at 5/15/30/60/90 fps; 256×144 at 90 fps (not offered here: the
configured widths and heights do not include it).
"""

from __future__ import annotations

__all__ = ["D405_DEPTH_MODES", "depth_mode_problem"]

_ALL_RATES = (5, 15, 30, 60, 90)

D405_DEPTH_MODES: frozenset[tuple[int, int, int]] = frozenset(
    [(1280, 720, fps) for fps in (5, 15, 30)]
    + [(w, h, fps) for (w, h) in ((848, 480), (640, 480), (640, 360), (480, 270), (424, 240)) for fps in _ALL_RATES]
)
"""Every (width [px], height [px], fps [Hz]) depth mode of the D405 that a cell may configure."""


def _listing() -> str:
    sizes: dict[tuple[int, int], list[int]] = {}
    for w, h, fps in sorted(D405_DEPTH_MODES, reverse=True):
        sizes.setdefault((w, h), []).append(fps)
    return "; ".join(f"{w}x{h} at {'/'.join(str(f) for f in sorted(r))} fps" for (w, h), r in sizes.items())


def depth_mode_problem(width: object, height: object, fps: object) -> str:
    """Why ``width`` × ``height`` [px] at ``fps`` [Hz] is not a D405 depth mode, listing the valid ones; ""
    when it is one."""
    if (width, height, fps) in D405_DEPTH_MODES and all(type(v) is int for v in (width, height, fps)):
        return ""
    return f"{width!r}x{height!r} at {fps!r} fps is not a depth mode of the D405; its modes: {_listing()}"
