"""The operational dashboard: every drone's frame at one time, side by side, annotated.

Per tile (one drone): each vehicle boxed in its global ID's colour and labelled with the ID,
its speed, compass heading and status (moving or stopped); the overlap polygons of the edges
in yellow, projected from the ground through the frame's pose, since that is where the
handovers happen; a trail of each vehicle's last ``trail_s`` of global trajectory, projected
the same way, so a vehicle handed over arrives with its trail from the previous drone. A
box whose global ID was handed over in the last ``flash_s`` is drawn thicker. Each tile is the
band of the frame around the road (``crop_to_road``). A header strip carries the time and
the counters.

Images are RGB ``uint8``; ground points go to tile pixels through ``NadirCamera`` scaled to
the tile. The tiles are laid out ``columns`` per row in drone order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from analysis.colours import gid_colour
from handover.camera import NadirCamera

FONT = cv2.FONT_HERSHEY_SIMPLEX
COMPASS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
UNASSIGNED_RGB = (200, 200, 200)
HEADER_RGB = (20, 24, 32)


@dataclass(frozen=True)
class DashboardStyle:
    tile_size: tuple[int, int] = (960, 240)  # px per drone, even (the MP4 encoder needs it)
    columns: int = 1
    header_px: int = 28
    trail_s: float = 4.0
    flash_s: float = 1.0
    overlap_rgb: tuple[int, int, int] = (255, 215, 0)
    overlap_alpha: float = 0.22
    font_scale: float = 0.34

    def __post_init__(self) -> None:
        w, h = self.tile_size
        if not (isinstance(w, int) and isinstance(h, int) and w >= 64 and h >= 64
                and w % 2 == 0 and h % 2 == 0):
            raise ValueError(f"dashboard tile_size must be two even ints >= 64, "
                             f"got {self.tile_size!r}")
        if not (isinstance(self.columns, int) and self.columns >= 1):
            raise ValueError(f"dashboard columns must be an int >= 1, got {self.columns!r}")
        if not (isinstance(self.header_px, int) and self.header_px >= 0
                and self.header_px % 2 == 0):
            raise ValueError(f"dashboard header_px must be an even int >= 0, "
                             f"got {self.header_px!r}")
        for name in ("trail_s", "flash_s", "overlap_alpha", "font_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"dashboard {name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class VehicleBox:
    """One vehicle on one tile; ``xyxy`` in the camera's own pixels."""

    xyxy: tuple[float, float, float, float]
    gid: str | None  # None: no global ID yet
    local_id: int
    speed_kmh: float
    heading_deg: float  # compass bearing
    moving: bool
    handed_over: bool = False  # its ID came from upstream within flash_s


def _rgb255(gid: str | None) -> tuple[int, int, int]:
    if gid is None:
        return UNASSIGNED_RGB
    return tuple(int(round(255 * c)) for c in gid_colour(gid))


def _text(image, text, org, scale, colour, thickness=1) -> None:
    cv2.putText(image, text, org, FONT, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(image, text, org, FONT, scale, colour, thickness, cv2.LINE_AA)


def draw_tile(image: np.ndarray, camera: NadirCamera, title: str, boxes: list[VehicleBox],
              polygons: list[np.ndarray], trails: list[tuple[str, np.ndarray]],
              style: DashboardStyle) -> np.ndarray:
    """Annotate one drone's whole frame (``image``, any size of the camera's aspect) in place
    and return it. ``polygons``: ground rings ``(N, 2)``; ``trails``: ``(gid, ground points
    (N, 2))``."""
    h, w = image.shape[:2]
    scale = np.array([w / camera.spec.width_px, h / camera.spec.height_px])

    def to_px(ground: np.ndarray) -> np.ndarray:
        return np.round(camera.ground_to_pixel(ground) * scale).astype(np.int32)

    layer = image.copy()
    rings = [to_px(p) for p in polygons]
    cv2.fillPoly(layer, rings, style.overlap_rgb)
    cv2.addWeighted(layer, style.overlap_alpha, image, 1.0 - style.overlap_alpha, 0.0, dst=image)
    cv2.polylines(image, rings, True, style.overlap_rgb, 1, cv2.LINE_AA)
    for gid, ground in trails:
        if len(ground) >= 2:
            cv2.polylines(image, [to_px(ground)], False, _rgb255(gid), 1, cv2.LINE_AA)
    fs = style.font_scale
    for box in boxes:
        x1, y1, x2, y2 = (np.asarray(box.xyxy) * np.tile(scale, 2)).round().astype(int)
        colour = _rgb255(box.gid)
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, 2 if box.handed_over else 1)
        compass = COMPASS[round(box.heading_deg / 45.0) % 8]
        status = "" if box.moving else " stopped"
        label = box.gid if box.gid is not None else f"local {box.local_id}"
        _text(image, label, (x1, y1 - 12), fs, colour)
        _text(image, f"{box.speed_kmh:.0f} km/h {compass}{status}", (x1, y1 - 3), fs * 0.85,
              colour)
    return image


def crop_to_road(image: np.ndarray, camera: NadirCamera, road_point: np.ndarray,
                 title: str, style: DashboardStyle) -> np.ndarray:
    """The ``style.tile_size`` band of a drawn frame centred on ``road_point`` (ground m):
    the road, not the fields beside it. The frame must be ``tile_size``'s width."""
    h, w = image.shape[:2]
    tw, th = style.tile_size
    if w != tw or h < th:
        raise ValueError(f"dashboard tile {title}: frame is {w}x{h}, want width {tw} and "
                         f"height >= {th}")
    v = float(camera.ground_to_pixel(road_point)[0, 1]) * h / camera.spec.height_px
    top = int(np.clip(round(v - th / 2), 0, h - th))
    tile = np.ascontiguousarray(image[top:top + th])
    _text(tile, title, (6, 16), 0.5, (255, 255, 255))
    return tile


def mosaic(tiles: list[np.ndarray], header: str, style: DashboardStyle) -> np.ndarray:
    """The tiles ``columns`` per row under a header strip with ``header`` written in it."""
    w, h = style.tile_size
    for i, tile in enumerate(tiles):
        if tile.shape[:2] != (h, w):
            raise ValueError(f"dashboard tile {i} is {tile.shape[1]}x{tile.shape[0]}, "
                             f"want {w}x{h}")
    cols = min(style.columns, len(tiles))
    rows = math.ceil(len(tiles) / cols)
    out = np.zeros((style.header_px + rows * h, cols * w, 3), np.uint8)
    out[:style.header_px] = HEADER_RGB
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        out[style.header_px + r * h:style.header_px + (r + 1) * h, c * w:(c + 1) * w] = tile
    if style.header_px:
        _text(out, header, (8, style.header_px - 9), 0.5, (255, 255, 255))
    return out
