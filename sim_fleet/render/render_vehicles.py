"""Top-down vehicles: their outlines and parts in ground metres, and how they are composited.

A vehicle is a stack of rounded rectangles laid out in its own frame (``x`` forward along the
heading, ``y`` to the left, both as shares of its length and width). The first rectangle is
the outline: it gives the ground-truth box, the shadow and the mask that tree shadows and
canopies act on. Drawing happens in small patches around the vehicles, so a frame costs the
warp of its ground plus work proportional to the area the vehicles cover.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim_fleet.render.render_ground import (
    AA_BLEED_PX,
    MIN_BLUR_PX,
    SHIFT_BITS,
    apply_affine,
    require_in,
    require_rgb,
    to_cv_points,
)
from sim_fleet.traffic.trajectories import TrajectoryTable

ARC_POINTS = 3  # points per rounded corner
HEIGHT_M = {"car": 1.5, "van": 2.2, "truck": 3.6, "bus": 3.2, "motorcycle": 1.3}
DETAIL_RGB = (168, 170, 172)  # roof units of buses
GAP_RGB = (38, 38, 40)  # between a truck's cab and its box
RIDER_RGB = (36, 36, 40)
HELMET_RGB = (205, 205, 205)
LIGHT_BODY_LUMA = 180.0  # above it a roof is drawn darker than the body, below it lighter
STACK_BLUR_PER_SIGMA = 2.0  # half kernel of OpenCV's stack blur, in gaussian sigmas


@dataclass(frozen=True)
class Part:
    """A rounded rectangle: ``x``/``y`` extents as shares of length/width, corner radius m."""

    kind: str
    x: tuple[float, float]
    y: tuple[float, float]
    radius_m: float


_BODY = Part("body", (-0.5, 0.5), (-0.5, 0.5), 0.4)
_RIBS = tuple(Part("rib", (x, x + 0.012), (-0.46, 0.46), 0.0)
              for x in np.linspace(-0.44, 0.22, 8).round(3).tolist())
LAYOUTS: dict[str, tuple[Part, ...]] = {
    "car": (_BODY,
            Part("window", (0.05, 0.25), (-0.42, 0.42), 0.15),
            Part("roof", (-0.26, 0.07), (-0.40, 0.40), 0.2),
            Part("window", (-0.38, -0.25), (-0.39, 0.39), 0.12)),
    "van": (Part("body", (-0.5, 0.5), (-0.5, 0.5), 0.35),
            Part("window", (0.27, 0.40), (-0.44, 0.44), 0.12),
            Part("roof", (-0.48, 0.28), (-0.45, 0.45), 0.2)),
    "truck": (Part("gap", (-0.5, 0.5), (-0.5, 0.5), 0.2),
              Part("cab", (0.32, 0.5), (-0.5, 0.5), 0.3),
              Part("window", (0.45, 0.485), (-0.42, 0.42), 0.04),
              Part("body", (-0.5, 0.30), (-0.5, 0.5), 0.12),
              *_RIBS),
    "bus": (_BODY,
            Part("roof", (-0.47, 0.45), (-0.42, 0.42), 0.3),
            Part("window", (0.455, 0.495), (-0.44, 0.44), 0.08),
            Part("detail", (-0.02, 0.2), (-0.3, 0.3), 0.1),
            Part("detail", (-0.36, -0.24), (-0.26, 0.26), 0.1),
            Part("gap", (0.3, 0.35), (-0.16, 0.16), 0.05)),
    "motorcycle": (Part("body", (-0.5, 0.5), (-0.5, 0.5), 0.3),
                   Part("rider", (-0.22, 0.12), (-0.45, 0.45), 0.25),
                   Part("helmet", (-0.02, 0.18), (-0.2, 0.2), 0.2)),
}


@dataclass(frozen=True)
class VehicleStyle:
    """Window colour (RGB), roof contrast (share), shadow darkness (share) and blur (m)."""

    window_rgb: tuple[int, int, int] = (26, 30, 36)
    roof_contrast: float = 0.12
    shadow_strength: float = 0.55  # share of the light a vehicle's shadow removes at its core
    shadow_blur_m: float = 0.3

    def __post_init__(self) -> None:
        require_rgb("vehicle style", "window_rgb", self.window_rgb)
        require_in("vehicle style", "roof_contrast", self.roof_contrast, 0.0, 0.5)
        require_in("vehicle style", "shadow_strength", self.shadow_strength, 0.0, 0.95)
        require_in("vehicle style", "shadow_blur_m", self.shadow_blur_m, 0.0, 5.0)


@dataclass(frozen=True, eq=False)
class VehicleShapes:
    """A set of vehicles in frame pixels: outlines ``(N, P, 2)`` (float), shadow outlines
    likewise, and per vehicle its parts in drawing order as fixed-point points ``(K, P, 2)``
    (``SHIFT_BITS``) with one RGB colour each."""

    outline: np.ndarray
    shadow: np.ndarray
    parts: list[tuple[np.ndarray, list[tuple[float, ...]]]]


def vehicle_outlines(vehicles: TrajectoryTable) -> np.ndarray:
    """Ground polygon ``(N, 4 * ARC_POINTS, 2)`` of each vehicle's drawn outline."""
    outline = np.empty((len(vehicles), 4 * ARC_POINTS, 2))
    for cls in np.unique(vehicles.vehicle_class).tolist():
        rows = vehicles.vehicle_class == cls
        outline[rows] = _layout_polygons(LAYOUTS[cls][:1], vehicles[rows])[:, 0]
    return outline


def vehicle_shapes(vehicles: TrajectoryTable, style: VehicleStyle, to_px: np.ndarray,
                   shadow_per_height: np.ndarray) -> VehicleShapes:
    """Shapes of ``vehicles`` in the frame that ``to_px`` (ground -> pixels) maps to.

    ``shadow_per_height``: ground offset (m) of a shadow per metre of height.
    """
    n = len(vehicles)
    points = 4 * ARC_POINTS
    outline = np.empty((n, points, 2))
    shadow = np.empty((n, points, 2))
    parts: list[tuple[np.ndarray, list[tuple[float, ...]]]] = [(np.empty(0), [])] * n
    # Anti-aliased fills spread beyond the polygon: draw the parts inset by that much.
    inset_m = AA_BLEED_PX / math.sqrt(abs(np.linalg.det(to_px[:, :2])))
    for cls in np.unique(vehicles.vehicle_class).tolist():
        rows = vehicles.vehicle_class == cls
        table = vehicles[rows]
        ground = _layout_polygons(LAYOUTS[cls][:1], table)[:, 0]
        outline[rows] = apply_affine(to_px, ground)
        shadow[rows] = apply_affine(to_px, ground + HEIGHT_M[cls] * shadow_per_height)
        fixed = to_cv_points(apply_affine(to_px, _layout_polygons(LAYOUTS[cls], table, inset_m)))
        body = table.colour.astype(float)
        colours = np.stack([_part_colours(p.kind, body, style) for p in LAYOUTS[cls]], axis=1)
        for row, pts, rgb in zip(np.flatnonzero(rows).tolist(), fixed, colours.tolist()):
            parts[row] = (pts, [tuple(c) for c in rgb])
    return VehicleShapes(outline, shadow, parts)


def _layout_polygons(layout: tuple[Part, ...], vehicles: TrajectoryTable,
                     inset_m: float = 0.0) -> np.ndarray:
    """Ground polygons ``(N, K, 4 * ARC_POINTS, 2)`` of the ``K`` parts of every vehicle,
    each shrunk by ``inset_m`` on every side (down to a line at most)."""
    length, width = vehicles.length[:, None], vehicles.width[:, None]
    x0 = np.array([p.x[0] for p in layout]) * length
    x1 = np.array([p.x[1] for p in layout]) * length
    y0 = np.array([p.y[0] for p in layout]) * width
    y1 = np.array([p.y[1] for p in layout]) * width
    dx = np.minimum(inset_m, 0.5 * (x1 - x0))
    dy = np.minimum(inset_m, 0.5 * (y1 - y0))
    x0, x1, y0, y1 = x0 + dx, x1 - dx, y0 + dy, y1 - dy
    radius = np.maximum(np.array([p.radius_m for p in layout]) - inset_m, 0.0)
    r = np.minimum(radius, 0.5 * np.minimum(x1 - x0, y1 - y0))
    # Corner centres counter-clockwise from front-left, each with its quarter arc.
    cx = np.stack([x1 - r, x0 + r, x0 + r, x1 - r], axis=-1)[..., None]
    cy = np.stack([y1 - r, y1 - r, y0 + r, y0 + r], axis=-1)[..., None]
    angles = (np.arange(4)[:, None] + np.linspace(0.0, 1.0, ARC_POINTS)[None, :]) * math.pi / 2
    shape = (len(vehicles), len(layout), -1)
    lx = (cx + r[..., None, None] * np.cos(angles)).reshape(shape)
    ly = (cy + r[..., None, None] * np.sin(angles)).reshape(shape)
    c = np.cos(vehicles.heading)[:, None, None]
    s = np.sin(vehicles.heading)[:, None, None]
    gx = vehicles.x[:, None, None] + lx * c - ly * s
    gy = vehicles.y[:, None, None] + lx * s + ly * c
    return np.stack([gx, gy], axis=-1)


def _part_colours(kind: str, body: np.ndarray, style: VehicleStyle) -> np.ndarray:
    """RGB ``(N, 3)`` of one part for each vehicle, from the body colours ``(N, 3)``."""
    k = style.roof_contrast
    if kind == "body":
        return body
    if kind == "roof":
        luma = body @ np.array([0.299, 0.587, 0.114])
        return np.where((luma > LIGHT_BODY_LUMA)[:, None], body * (1.0 - 0.5 * k),
                        body + k * (255.0 - body))
    if kind == "cab":
        return 0.82 * body
    if kind == "rib":
        return 0.86 * body
    fixed = {"window": style.window_rgb, "detail": DETAIL_RGB, "gap": GAP_RGB,
             "rider": RIDER_RGB, "helmet": HELMET_RGB}[kind]
    return np.tile(np.asarray(fixed, float), (len(body), 1))


def composite_vehicles(frame: np.ndarray, canopy_alpha: np.ndarray, below: np.ndarray,
                       to_canvas: np.ndarray, shapes: VehicleShapes, px_per_m: float,
                       style: VehicleStyle) -> None:
    """Draw the vehicles and their shadows into ``frame`` (RGB uint8, in place).

    ``frame`` holds the ground seen from above and ``canopy_alpha`` the canopy opacity;
    ``below`` is the canvas layer under the canopies (RGB and tree-shadow light) and
    ``to_canvas`` maps frame pixels to it. Vehicles go under the tree shadows and canopies:
    a vehicle under a tree is hidden where the canopy is.
    """
    if len(shapes.outline) == 0:
        return
    h, w = frame.shape[:2]
    blur_px = style.shadow_blur_m * px_per_m
    pad = math.ceil(3.0 * blur_px) + 2
    both = np.concatenate([shapes.outline, shapes.shadow], axis=1)
    boxes = np.concatenate([np.floor(both.min(axis=1)) - pad, np.ceil(both.max(axis=1)) + pad],
                           axis=1)
    boxes = np.clip(boxes, 0, [w, h, w, h]).astype(int)
    keep = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    for box, members in _merge_boxes(boxes[keep], np.flatnonzero(keep)):
        x0, y0, x1, y1 = box.tolist()
        origin = np.array([x0, y0], float)
        offset = (-x0 << SHIFT_BITS, -y0 << SHIFT_BITS)
        roi_to_canvas = to_canvas.copy()
        roi_to_canvas[:, 2] += to_canvas[:, :2] @ origin
        under = cv2.warpAffine(below, roi_to_canvas, (x1 - x0, y1 - y0),
                               flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_REPLICATE)
        ground = cv2.cvtColor(under, cv2.COLOR_RGBA2RGB)
        light = cv2.extractChannel(under, 3)  # tree shadows, 255 = full light
        shade = np.zeros(light.shape, np.uint8)
        for i in members:
            hull = cv2.convexHull(to_cv_points(both[i] - origin))
            cv2.fillConvexPoly(shade, hull, 255, cv2.LINE_AA, SHIFT_BITS)
        if blur_px >= MIN_BLUR_PX:
            kernel = 2 * round(STACK_BLUR_PER_SIGMA * blur_px) + 1
            shade = cv2.stackBlur(shade, (kernel, kernel))
        # Ground in a tree's shadow gets no darker than the darker of the two shadows:
        # ground * min(1, vehicle light / tree light).
        vehicle_light = cv2.addWeighted(shade, -style.shadow_strength, shade, 0.0, 255.0)
        patch = _scale(ground, cv2.divide(vehicle_light, light, scale=255.0))
        mask = np.zeros(light.shape, np.uint8)
        for i in members:
            pts, colours = shapes.parts[i]
            for poly, colour in zip(pts, colours):
                cv2.fillPoly(patch, [poly], colour, cv2.LINE_AA, SHIFT_BITS, offset)
            cv2.fillPoly(mask, [pts[0]], 255, cv2.LINE_AA, SHIFT_BITS, offset)
        # Tree shadows darken the vehicles too: by (1 - light) where the mask covers.
        # 255 - x in numpy: OpenCV reads a 1x1 array next to a scalar as a scalar too.
        drawn = _scale(patch, 255 - cv2.multiply(mask, 255 - light, scale=1.0 / 255.0))
        # view = a * canopy + (1 - a) * ground, so swapping the ground keeps the canopy:
        # view - (1 - a) * ground + (1 - a) * drawn.
        clear = 255 - canopy_alpha[y0:y1, x0:x1]
        view = frame[y0:y1, x0:x1]
        view[:] = cv2.add(cv2.subtract(view, _scale(ground, clear)), _scale(drawn, clear))


def _scale(img: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """RGB ``img * gain / 255`` for a one-channel uint8 ``gain``."""
    return cv2.multiply(img, cv2.cvtColor(gain, cv2.COLOR_GRAY2RGB), scale=1.0 / 255.0)


def _merge_boxes(boxes: np.ndarray, ids: np.ndarray) -> list[tuple[np.ndarray, list[int]]]:
    """Merge overlapping ``(x0, y0, x1, y1)`` boxes until none overlap; keep their members."""
    groups = [(b, [int(i)]) for b, i in zip(boxes, ids)]
    while len(groups) > 1:
        b = np.array([g[0] for g in groups])
        overlap = ((b[:, None, 0] < b[None, :, 2]) & (b[None, :, 0] < b[:, None, 2])
                   & (b[:, None, 1] < b[None, :, 3]) & (b[None, :, 1] < b[:, None, 3]))
        # Connected components: each box takes the lowest label among its neighbours.
        label = np.arange(len(groups))
        while True:
            lowest = np.where(overlap, label[None, :], len(groups)).min(axis=1)
            if np.array_equal(lowest, label):
                break
            label = lowest
        roots = np.unique(label)
        if len(roots) == len(groups):
            break
        merged = []
        for root in roots.tolist():
            rows = np.flatnonzero(label == root)
            box = np.concatenate([b[rows, :2].min(axis=0), b[rows, 2:].max(axis=0)])
            merged.append((box, [m for r in rows.tolist() for m in groups[r][1]]))
        groups = merged
    return groups
