"""The operational dashboard: every drone's frame at one time, side by side, annotated.

Per tile (one drone): each vehicle boxed in its global ID's colour and labelled with the ID,
its speed, compass heading and status (moving or stopped); the overlap polygons of the edges
in yellow, projected from the ground through the frame's pose, since that is where the
handovers happen; a trail of each vehicle's last ``trail_s`` of global trajectory, projected
the same way, so a vehicle handed over arrives with its trail from the previous drone. A
box whose global ID was handed over in the last ``flash_s`` is drawn thicker. Each tile is the
band of the frame around the road (``road_band``, ``crop_to_road``). A header strip carries
the time and the counters.

Labels are for people at 1:1: text ``label_px`` high (12 px at least), in the ID's colour on a
dark halo (a translucent black block behind the text, which asphalt and fields do not
swallow), placed above the box, or below it when there is no room above, and moved inside the
tile's band and width so that none is cut at an edge (``place_label``).

Images are RGB ``uint8``; ground points go to tile pixels through ``NadirCamera`` scaled to
the tile. The tiles are laid out ``columns`` per row in drone order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from analysis.colours import gid_colour
from analysis.status import is_stopped
from handover.camera import NadirCamera

FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_PX_PER_SCALE = 21.0  # ink height of digits and capitals at font scale 1 (measured)
MIN_LABEL_PX = 12
HALO_RGB = (0, 0, 0)
HALO_ALPHA = 0.7
LABEL_PAD_PX = 3
LINE_GAP_PX = 4
MIN_TEXT_LUMA = 150.0  # of a label's text on the halo: dark blues and purples are lifted
LABEL_STACK_TRIES = 4  # spots tried above and below a box for a label that overlaps no other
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
    label_px: int = 13  # ink height of a label's digits and capitals
    title_px: int = 14  # the header's and each tile's name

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
        for name in ("label_px", "title_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int)
                                               and value >= MIN_LABEL_PX):
                raise ValueError(f"dashboard {name} must be an int >= {MIN_LABEL_PX} px (legible "
                                 f"at 1:1), got {value!r}")
        if self.header_px and self.header_px < self.title_px + 2 * LABEL_PAD_PX:
            raise ValueError(f"dashboard header_px ({self.header_px}) must fit title_px "
                             f"({self.title_px}) and its padding, or be 0")
        for name in ("trail_s", "flash_s", "overlap_alpha"):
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


def _scale(px: int) -> float:
    return px / FONT_PX_PER_SCALE


def label_size(lines: list[str], px: int) -> tuple[int, int]:
    """Width and height (px) of a label block: its lines of ``px`` text and the halo's pad."""
    width = max(cv2.getTextSize(line, FONT, _scale(px), 1)[0][0] for line in lines)
    return (width + 2 * LABEL_PAD_PX,
            len(lines) * px + (len(lines) - 1) * LINE_GAP_PX + 2 * LABEL_PAD_PX)


def place_label(size: tuple[int, int], box: tuple[int, int, int, int], width: int,
                rows: tuple[int, int], taken: list[tuple[int, int, int, int]] | None = None
                ) -> tuple[int, int]:
    """Top-left corner of a label block of ``size`` for ``box`` (x1, y1, x2, y2), inside
    ``[0, width)`` and the ``rows`` band: right above the box, else right below it, else
    stacked further above or below, the first spot that overlaps no block in ``taken``
    (``(x, y, w, h)``, the labels placed so far; the new one is added), else the spot that
    overlaps them least."""
    w, h = size
    x1, y1, _, y2 = box
    top, bottom = rows
    x = int(np.clip(x1, 0, max(0, width - w)))
    taken = [] if taken is None else taken
    spots = []
    for k in range(LABEL_STACK_TRIES):
        spots += [y1 - 2 - h - k * h, y2 + 2 + k * h]
    inside = [int(np.clip(y, top, max(top, bottom - h))) for y in spots
              if top <= y <= bottom - h] or [int(np.clip(spots[0], top, max(top, bottom - h)))]

    def covered(y: int) -> int:  # px of this spot over the labels placed so far
        return sum(max(0, min(x + w, tx + tw) - max(x, tx)) * max(0, min(y + h, ty + th)
                                                                   - max(y, ty))
                   for tx, ty, tw, th in taken)

    y = min(inside, key=covered)  # the first free spot, else the least covered one
    taken.append((x, y, w, h))
    return x, y


def legible(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """An ID's colour lightened toward white until it reads on the dark halo (luma at least
    ``MIN_TEXT_LUMA``); lighter colours stay as they are."""
    luma = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
    if luma >= MIN_TEXT_LUMA:
        return rgb
    mix = (MIN_TEXT_LUMA - luma) / (255.0 - luma)
    return tuple(int(round(c + (255 - c) * mix)) for c in rgb)


def draw_label(image: np.ndarray, lines: list[str], corner: tuple[int, int], px: int,
               colour) -> None:
    """``lines`` of ``px`` text in ``colour`` on a dark halo block whose top-left is ``corner``
    (the block is clipped to the image, which ``place_label`` avoids)."""
    w, h = label_size(lines, px)
    x, y = corner
    ih, iw = image.shape[:2]
    x0, y0, x1, y1 = max(0, x), max(0, y), min(iw, x + w), min(ih, y + h)
    if x1 > x0 and y1 > y0:
        block = image[y0:y1, x0:x1]
        block[:] = (block * (1.0 - HALO_ALPHA) + np.array(HALO_RGB) * HALO_ALPHA).astype(np.uint8)
    for i, line in enumerate(lines):
        baseline = y + LABEL_PAD_PX + px + i * (px + LINE_GAP_PX)
        cv2.putText(image, line, (x + LABEL_PAD_PX, baseline), FONT, _scale(px), colour, 1,
                    cv2.LINE_AA)


def draw_tile(image: np.ndarray, camera: NadirCamera, title: str, boxes: list[VehicleBox],
              polygons: list[np.ndarray], trails: list[tuple[str, np.ndarray]],
              style: DashboardStyle, rows: tuple[int, int] | None = None) -> np.ndarray:
    """Annotate one drone's whole frame (``image``, any size of the camera's aspect) in place
    and return it. ``polygons``: ground rings ``(N, 2)``; ``trails``: ``(gid, ground points
    (N, 2))``; ``rows``: the band the tile will keep (``road_band``), where labels must fit
    (default the whole frame)."""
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
    rows = rows or (0, h)
    placed, taken = [], []
    for box in boxes:
        x1, y1, x2, y2 = (np.asarray(box.xyxy) * np.tile(scale, 2)).round().astype(int)
        colour = _rgb255(box.gid)
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, 2 if box.handed_over else 1)
        compass = COMPASS[round(box.heading_deg / 45.0) % 8]
        status = " stopped" if is_stopped(box.speed_kmh, box.moving) else ""
        if y2 < rows[0] or y1 >= rows[1]:
            continue  # off the tile's band (a side road beyond it): its label would mislead
        lines = [box.gid if box.gid is not None else f"local {box.local_id}",
                 f"{box.speed_kmh:.0f} km/h {compass}{status}"]
        corner = place_label(label_size(lines, style.label_px), (x1, y1, x2, y2), w, rows,
                             taken)
        placed.append((lines, corner, colour))
    for lines, corner, colour in placed:  # over every box, so no box hides a label
        draw_label(image, lines, corner, style.label_px, legible(colour))
    return image


def road_band(image_height: int, camera: NadirCamera, road_point: np.ndarray,
              style: DashboardStyle) -> tuple[int, int]:
    """The rows ``[top, bottom)`` of a frame ``image_height`` high that its tile keeps: the
    tile's height centred on ``road_point`` (ground m), inside the frame."""
    th = style.tile_size[1]
    v = float(camera.ground_to_pixel(road_point)[0, 1]) * image_height / camera.spec.height_px
    top = int(np.clip(round(v - th / 2), 0, image_height - th))
    return top, top + th


def crop_to_road(image: np.ndarray, camera: NadirCamera, road_point: np.ndarray,
                 title: str, style: DashboardStyle) -> np.ndarray:
    """The ``style.tile_size`` band of a drawn frame centred on ``road_point`` (ground m):
    the road, not the fields beside it. The frame must be ``tile_size``'s width."""
    h, w = image.shape[:2]
    tw, th = style.tile_size
    if w != tw or h < th:
        raise ValueError(f"dashboard tile {title}: frame is {w}x{h}, want width {tw} and "
                         f"height >= {th}")
    top, bottom = road_band(h, camera, road_point, style)
    tile = np.ascontiguousarray(image[top:bottom])
    draw_label(tile, [title], (0, 0), style.title_px, (255, 255, 255))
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
        pad = (style.header_px - style.title_px - 2 * LABEL_PAD_PX) // 2
        draw_label(out, [header], (4, pad), style.title_px, (255, 255, 255))
    return out
