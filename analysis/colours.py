"""One stable colour per global ID, shared by the plots and the dashboard."""

from __future__ import annotations

import colorsys
import zlib


def gid_colour(gid: str) -> tuple[float, float, float]:
    """RGB in [0, 1]: a hue from the ID's CRC32, so a vehicle keeps its colour everywhere."""
    hue = (zlib.crc32(gid.encode()) % 360) / 360.0
    return colorsys.hsv_to_rgb(hue, 0.85, 0.9)
