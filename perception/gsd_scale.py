"""GSD-aware inference: at what scale, and in which tiles, a frame reaches the model.

A detector sees vehicles best at the size it was trained on, which is a ground sampling
distance (GSD, metres per pixel), not an input size: a car is ~45 px at 0.1 m/px whether the
frame is a 640 px tile from 30 m or a 4K frame from 100 m. Given the frame's GSD (from the
drone's altitude and camera, or ``--gsd``) and the model's (its ``gsd_m_per_px`` metadata, or
the user's), the frame is scaled by ``frame_gsd / model_gsd`` (a coarser frame only as far
as the model needs: ``plan_scale``); when the scaled frame is larger than the model takes in
one run, it is cut into overlapping tiles, each of which reaches the model at that scale.

``TileGrid`` is the fixed alternative for a frame whose GSD nobody knows: ``columns x rows``
slices, whatever the vehicles' size.

``estimate_gsd`` reads a frame's GSD off the vehicles a first pass found, for a bare image
whose GSD nobody knows: the median vehicle is taken to be a car of
``MEDIAN_VEHICLE_LENGTH_M``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MEDIAN_VEHICLE_LENGTH_M = 4.5
TILE_OVERLAP_M = 20.0  # longer than a bus or an articulated truck: each is whole in a tile
SCALE_LIMITS = (1.0 / 16.0, 4.0)  # a GSD beyond these is a units mistake, not a camera
MIN_BOXES_FOR_ESTIMATE = 3


@dataclass(frozen=True)
class ScalePlan:
    """Model input pixels per frame pixel, the tiles (``(x0, y0, x1, y1)`` in frame pixels;
    one covering the frame when it fits one run) and how the scale was chosen."""

    scale: float
    slices: tuple[tuple[int, int, int, int], ...]
    reason: str

    def describe(self) -> str:
        tiles = "" if len(self.slices) == 1 else f", {len(self.slices)} tiles"
        return f"scale {self.scale:.3g}{tiles} ({self.reason})"


def check_gsd(name: str, value: float | None) -> None:
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                  and 0.0 < value < 10.0):
        raise ValueError(f"{name} must be a GSD in (0, 10) m per pixel, got {value!r}")


def estimate_gsd(xyxy: np.ndarray, min_boxes: int = MIN_BOXES_FOR_ESTIMATE) -> float | None:
    """GSD of a frame from its vehicles' boxes, None with fewer than ``min_boxes``."""
    if len(xyxy) < max(min_boxes, 1):
        return None
    sides = np.maximum(xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1])
    return MEDIAN_VEHICLE_LENGTH_M / max(float(np.median(sides)), 1.0)


def plan_scale(frame_wh: tuple[int, int], frame_gsd: float, model_gsd: float,
               input_hw: tuple[int, int] | None, max_input_px: int, reason: str,
               coarsest_gsd: float | None = None) -> ScalePlan:
    """The plan for a ``frame_wh`` frame at ``frame_gsd`` through a model of ``model_gsd``
    whose input is ``input_hw`` (None: free, up to ``max_input_px`` on the long side).

    A finer frame is shrunk to ``model_gsd``; a coarser one is enlarged to it, or, when the
    model reads GSDs up to ``coarsest_gsd`` (the coarse end of what it was trained on), left
    at its own pixels up to there: enlarging costs the square of the factor in compute."""
    target = model_gsd
    if coarsest_gsd is not None and frame_gsd > model_gsd:
        target = min(frame_gsd, max(coarsest_gsd, model_gsd))
    lo, hi = SCALE_LIMITS
    scale = min(max(frame_gsd / target, lo), hi)
    slices = _tiles((0, 0, *frame_wh), scale, frame_gsd, input_hw, max_input_px)
    return ScalePlan(scale, slices, f"{reason}: frame GSD {frame_gsd:.3g} m/px, model "
                                    f"{target:.3g} m/px")


def within_regions(plan: ScalePlan, regions: tuple[tuple[int, int, int, int], ...],
                   frame_gsd: float, input_hw: tuple[int, int] | None,
                   max_input_px: int) -> ScalePlan:
    """``plan``'s scale on ``regions`` of the frame only (``perception.road_regions``):
    each region in as many tiles as it needs at that scale, in frame pixels."""
    slices = tuple(tile for region in regions
                   for tile in _tiles(region, plan.scale, frame_gsd, input_hw, max_input_px))
    return ScalePlan(plan.scale, slices, f"{plan.reason}; {len(regions)} road regions")


def _tiles(area: tuple[int, int, int, int], scale: float, frame_gsd: float,
           input_hw: tuple[int, int] | None, max_input_px: int
           ) -> tuple[tuple[int, int, int, int], ...]:
    """Tiles ``(x0, y0, x1, y1)`` covering ``area`` of the frame, each one model run at
    ``scale``, neighbours overlapping by ``TILE_OVERLAP_M``."""
    if input_hw is None:
        tile_w = tile_h = max_input_px / scale
    else:
        tile_h, tile_w = input_hw[0] / scale, input_hw[1] / scale
    overlap = math.ceil(TILE_OVERLAP_M / frame_gsd)
    ax0, ay0, ax1, ay1 = area
    return tuple((ax0 + x0, ay0 + y0, ax0 + x1, ay0 + y1)
                 for y0, y1 in _spans(ay1 - ay0, tile_h, overlap)
                 for x0, x1 in _spans(ax1 - ax0, tile_w, overlap))


def _spans(length: int, tile: float, overlap: int) -> list[tuple[int, int]]:
    """Spans of at most ``tile`` px covering ``length``, neighbours sharing ``overlap`` px
    (less when the tile is too small for that)."""
    size = math.floor(tile)
    if size >= length:
        return [(0, length)]
    overlap = min(overlap, size // 2)
    count = math.ceil((length - overlap) / (size - overlap))
    starts = [round(i * (length - size) / (count - 1)) for i in range(count)]
    return [(s, s + size) for s in starts]


@dataclass(frozen=True)
class TileGrid:
    """``columns x rows`` slices of the frame overlapping by ``overlap_px`` frame pixels
    (choose it above the longest vehicle, so each is whole in some slice)."""

    columns: int = 2
    rows: int = 2
    overlap_px: int = 256

    def __post_init__(self) -> None:
        for name in ("columns", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and 1 <= value <= 16):
                raise ValueError(f"tile grid {name} must be an int in 1..16, got {value!r}")
        if isinstance(self.overlap_px, bool) or not (
                isinstance(self.overlap_px, int) and self.overlap_px >= 0):
            raise ValueError(f"tile grid overlap_px must be an int >= 0, got {self.overlap_px!r}")

    def slices(self, width: int, height: int) -> list[tuple[int, int, int, int]]:
        """Slices ``(x0, y0, x1, y1)`` covering a ``width x height`` frame."""
        xs = _even_spans(width, self.columns, self.overlap_px)
        ys = _even_spans(height, self.rows, self.overlap_px)
        return [(x0, y0, x1, y1) for y0, y1 in ys for x0, x1 in xs]


def _even_spans(length: int, count: int, overlap: int) -> list[tuple[int, int]]:
    size = min(length, math.ceil((length + (count - 1) * overlap) / count))
    if count == 1:
        return [(0, length)]
    starts = [round(i * (length - size) / (count - 1)) for i in range(count)]
    return [(s, s + size) for s in starts]
