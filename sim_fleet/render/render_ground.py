"""The static ground of a nadir frame: grass, roads with markings, tree shadows and canopies.

All of it is fixed in ground metres, so ``GroundPainter`` paints it once into a canvas a little
larger than the frame and ``sim_fleet.render.frames`` warps that canvas per frame. Textures are
periodic noise tiles anchored to ground metres: two canvases painted for nearby poses show the
same grass, asphalt and leaves.

Pixel coordinates here are OpenCV's (integer values at pixel centres). An affine is a ``(2, 3)``
array mapping ground ``(x, y, 1)`` to canvas pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from handover.road import RoadFrame
from sim_fleet.render.scene import Scene

SHIFT_BITS = 4  # sub-pixel bits of the OpenCV polygon and circle coordinates
SHIFT_SCALE = float(1 << SHIFT_BITS)
# OpenCV's anti-aliased fills reach this far (px) beyond a polygon's edge, and a polygon of
# zero width covers this many pixels across; measured on OpenCV 4.x/5.x.
AA_BLEED_PX = 0.7
LINE_COVER_PX = 1.8
CIRCLE_BLEED_PX = 0.6  # the same, for the radius of an anti-aliased disc
MIN_BLUR_PX = 0.3  # blurs narrower than this are skipped
REDUCED_BLUR_SIGMA_PX = 1.5  # wider blurs run on a copy reduced to about this sigma
TILE_PX = 256  # side of a periodic noise tile
TILE_SCALE = 40.0  # uint8 noise tile: value = 128 + TILE_SCALE * (unit-variance noise)
# Noise octaves: (metres per tile pixel, correlation length in tile pixels).
OCTAVES = ((3.0, 4.0), (0.4, 3.0), (0.08, 1.0))
COARSE, MID, FINE = range(3)
CANOPY_BLOBS = 7  # sub-discs that make a canopy's outline bumpy
# Texture recipes: weights of the noise octaves (unit-variance each) in each surface.
GRASS_DETAIL_MIX = (0.6, 0.8)  # mid, fine
ASPHALT_COARSE_WEIGHT = 0.3  # added to the grass detail mix
CANOPY_MID_WEIGHT = 0.7  # added to the fine octave
DRY_GRASS_SHARE = (0.3, 0.35)  # share of dry grass: mean, and per unit of coarse noise
LEAF_BLUR_M = 0.3  # softens the seams between a canopy's blobs
CANOPY_FILL_SHADE = 0.85  # the outline blobs' colour, relative to a tree's tint
TEXTURE_STREAM, CANOPY_STREAM = 0, 1  # sub-streams of the painter's seed


def require_in(owner: str, name: str, value: float, lo: float, hi: float) -> None:
    """Raise ``ValueError`` naming ``owner.name`` unless ``lo <= value <= hi`` (finite)."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{owner} {name} must be in [{lo}, {hi}], got {value!r}")


def require_rgb(owner: str, name: str, value: tuple[int, int, int]) -> None:
    if len(value) != 3 or not all(isinstance(c, int) and 0 <= c <= 255 for c in value):
        raise ValueError(f"{owner} {name} must be 3 ints in 0..255, got {value!r}")


@dataclass(frozen=True)
class GroundStyle:
    """Colours (RGB) and dimensions (m) of the static ground; amplitudes are relative."""

    grass_rgb: tuple[int, int, int] = (84, 116, 58)
    dry_grass_rgb: tuple[int, int, int] = (138, 132, 86)
    asphalt_rgb: tuple[int, int, int] = (88, 89, 92)
    marking_rgb: tuple[int, int, int] = (226, 226, 220)
    canopy_rgb: tuple[int, int, int] = (48, 80, 38)
    lane_width_m: float = 3.5
    marking_width_m: float = 0.15
    edge_line_inset_m: float = 0.3  # edge line centre, inside the road edge
    dash_length_m: float = 3.0
    dash_gap_m: float = 6.0
    grass_texture: float = 0.16
    asphalt_texture: float = 0.05
    canopy_texture: float = 0.22
    marking_wear: float = 0.25  # share of a marking's opacity that the fine texture removes
    tree_shadow_strength: float = 0.45  # share of the light a canopy's shadow removes
    tree_height_per_radius: float = 1.6  # canopy height (m) per metre of canopy radius
    penumbra_m: float = 0.4  # blur (sigma, m) of shadow edges

    def __post_init__(self) -> None:
        for name in ("grass_rgb", "dry_grass_rgb", "asphalt_rgb", "marking_rgb", "canopy_rgb"):
            require_rgb("ground style", name, getattr(self, name))
        for name in ("lane_width_m", "marking_width_m", "dash_length_m", "dash_gap_m",
                     "tree_height_per_radius", "penumbra_m"):
            require_in("ground style", name, getattr(self, name), 1e-3, 1e3)
        for name in ("edge_line_inset_m", "grass_texture", "asphalt_texture", "canopy_texture",
                     "marking_wear", "tree_shadow_strength"):
            require_in("ground style", name, getattr(self, name), 0.0, 0.95)


@dataclass(frozen=True, eq=False)
class GroundCanvas:
    """A painted canvas: ``affine`` ground -> canvas pixels and two ``(H, W, 4)`` uint8 layers.

    ``top``: RGB as seen from above (canopies included) and the canopy opacity in channel 3.
    ``below``: RGB of the ground under the canopies (tree shadows included) and in channel 3
    the light left by the tree shadows (255 = full light).
    """

    affine: np.ndarray
    top: np.ndarray
    below: np.ndarray


def to_cv_points(px: np.ndarray) -> np.ndarray:
    """Pixel points ``(..., 2)`` as fixed-point int32 for OpenCV drawing with ``SHIFT_BITS``."""
    return np.round(px * SHIFT_SCALE).astype(np.int32)


def apply_affine(affine: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return xy @ affine[:, :2].T + affine[:, 2]


class GroundPainter:
    """Paints the static ground of one scene (plus extra roads) for any canvas affine."""

    def __init__(self, scene: Scene, style: GroundStyle, rng_seed: int,
                 extra_roads: Sequence[RoadFrame] = ()) -> None:
        self.style = style
        self.roads = (scene.road, *extra_roads)
        self.trees = np.asarray(scene.trees, dtype=float).reshape(-1, 3)
        rng = np.random.default_rng([rng_seed, TEXTURE_STREAM])
        self._tiles = [_periodic_noise(rng, corr) for _, corr in OCTAVES]
        # Colour by noise value: grass between green and dry by the coarse octave; asphalt.
        level = (np.arange(256, dtype=float) - 128.0) / TILE_SCALE
        dry = np.clip(DRY_GRASS_SHARE[0] + DRY_GRASS_SHARE[1] * level, 0.0, 1.0)[:, None]
        grass = _rgb(style.grass_rgb) + dry * (_rgb(style.dry_grass_rgb) - _rgb(style.grass_rgb))
        asphalt = _rgb(style.asphalt_rgb) * (1.0 + style.asphalt_texture * level[:, None])
        self._grass_lut = _lut(grass)
        self._asphalt_lut = _lut(asphalt)
        self._canopy = _canopy_blobs(np.random.default_rng([rng_seed, CANOPY_STREAM]),
                                     self.trees, style.canopy_rgb)

    def paint(self, affine: np.ndarray, size: tuple[int, int],
              shadow_per_height: np.ndarray) -> GroundCanvas:
        """Canvas of ``size`` (w, h); ``shadow_per_height`` (2,): shadow offset (m) per m up.

        Works in uint8 with OpenCV's per-pixel operations: a canvas is painted on every
        training image, so this is the training set's cost.
        """
        w, h = size
        st = self.style
        px_per_m = math.sqrt(abs(np.linalg.det(affine[:, :2])))
        coarse, mid, fine = (self._sample(i, affine, size) for i in range(len(OCTAVES)))
        detail = _mix(mid, GRASS_DETAIL_MIX[0], fine, GRASS_DETAIL_MIX[1])
        grass = _modulate(cv2.LUT(_merge3(coarse), self._grass_lut), detail, st.grass_texture)
        asphalt = cv2.LUT(_merge3(_mix(detail, 1.0, coarse, ASPHALT_COARSE_WEIGHT)),
                          self._asphalt_lut)
        road, marks = self._road_masks(affine, size)
        img = _blend(asphalt, grass, road)
        worn = marks * np.clip(1.0 - st.marking_wear * (0.5 + (fine - 128.0) / (2 * TILE_SCALE)),
                               0.0, 1.0)
        img = _blend(_solid(st.marking_rgb, size), img, worn.astype(np.float32))

        near = self._trees_near(affine, size, shadow_per_height)
        heights = st.tree_height_per_radius * self.trees[near, 2]
        shade = np.zeros((h, w), np.uint8)
        offsets = heights[:, None] * shadow_per_height[None, :]
        _discs(shade, apply_affine(affine, self.trees[near, :2] + offsets),
               self.trees[near, 2] * px_per_m, [255] * int(near.sum()))
        shade = _blur(shade, st.penumbra_m * px_per_m)
        light = cv2.addWeighted(shade, -st.tree_shadow_strength, shade, 0.0, 255.0)
        below = cv2.multiply(img, _merge3(light), scale=1.0 / 255.0)

        alpha = np.zeros((h, w), np.uint8)
        # Outside the canopies: a generic dark leaf colour, so the blur leaves no black rims.
        canopy = _solid(CANOPY_FILL_SHADE * _rgb(st.canopy_rgb), size)
        for i in np.flatnonzero(near):
            centres, radii, colours = self._canopy[i]
            centres_px = apply_affine(affine, self.trees[i, :2] + centres)
            outline = slice(0, CANOPY_BLOBS + 1)
            _discs(alpha, centres_px[outline], radii[outline] * px_per_m,
                   [255] * (CANOPY_BLOBS + 1))
            _discs(canopy, centres_px, radii * px_per_m, colours)
        canopy = _modulate(_blur(canopy, LEAF_BLUR_M * px_per_m),
                           _mix(fine, 1.0, mid, CANOPY_MID_WEIGHT), st.canopy_texture)
        top = _blend(canopy, below, alpha.astype(np.float32))
        return GroundCanvas(affine, cv2.merge([*cv2.split(top), alpha]),
                            cv2.merge([*cv2.split(below), light]))

    def _sample(self, octave: int, affine: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Noise octave (uint8, ``128 + TILE_SCALE * n``) at each canvas pixel, periodic in m."""
        metres_per_px = OCTAVES[octave][0]
        w, h = size
        to_ground = cv2.invertAffineTransform(affine)
        to_tile = to_ground / metres_per_px  # canvas pixels -> tile pixels
        corners = apply_affine(to_tile, np.array([[0, 0], [w, 0], [0, h], [w, h]], float))
        k0 = np.floor(corners.min(axis=0) / TILE_PX).astype(int)
        k1 = np.floor(corners.max(axis=0) / TILE_PX).astype(int) + 1
        reps = k1 - k0 + 1
        source = np.tile(self._tiles[octave], (int(reps[1]), int(reps[0])))
        to_tile[:, 2] -= k0 * TILE_PX
        return cv2.warpAffine(source, to_tile, (w, h),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)

    def _road_masks(self, affine: np.ndarray, size: tuple[int, int]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Road surface and marking opacity (float32, 0..255) on the canvas.

        Edge lines stop where another road joins; lane and centre lines of a road stop on the
        roads listed before it (the scene's road first).
        """
        w, h = size
        st = self.style
        px_per_m = math.sqrt(abs(np.linalg.det(affine[:, :2])))
        inset_m = AA_BLEED_PX / px_per_m
        surfaces = []
        for road in self.roads:
            mask = np.zeros((h, w), np.uint8)
            half_road = road.width_m / 2.0 - inset_m
            _fill(mask, _strip(road, -half_road, half_road), affine)
            surfaces.append(mask)
        # Lines thinner than the anti-aliasing spread: drawn as lines, fainter.
        half = max(st.marking_width_m / 2.0 - inset_m, 0.0)
        opacity = 255 if half > 0.0 else round(
            255 * min(1.0, st.marking_width_m * px_per_m / LINE_COVER_PX))
        marks = np.zeros((h, w), np.uint8)
        for i, road in enumerate(self.roads):
            lanes = max(1, round(road.width_m / 2.0 / st.lane_width_m))
            lane_m = road.width_m / 2.0 / lanes
            edge_d = road.width_m / 2.0 - st.edge_line_inset_m
            edges = np.zeros((h, w), np.uint8)
            for d in (-edge_d, edge_d):
                _fill(edges, _strip(road, d - half, d + half), affine, opacity)
            inner = np.zeros((h, w), np.uint8)
            dashed = [k * lane_m * side for k in range(1, lanes) for side in (-1.0, 1.0)]
            if lanes > 1:
                _fill(inner, _strip(road, -half, half), affine, opacity)
            else:
                dashed.append(0.0)
            for d in dashed:
                _fill(inner, _dashes(road, d, half, max(st.dash_length_m - 2.0 * inset_m, 0.0),
                                     st.dash_gap_m + 2.0 * inset_m), affine, opacity)
            for j, other in enumerate(surfaces):
                if j != i:
                    edges = cv2.subtract(edges, other)
                if j < i:
                    inner = cv2.subtract(inner, other)
            marks = cv2.max(marks, cv2.max(edges, inner))
        road_mask = surfaces[0]
        for other in surfaces[1:]:
            road_mask = cv2.max(road_mask, other)
        return road_mask.astype(np.float32), marks.astype(np.float32)

    def _trees_near(self, affine: np.ndarray, size: tuple[int, int],
                    shadow_per_height: np.ndarray) -> np.ndarray:
        """Mask of the trees whose canopy or shadow may reach the canvas."""
        w, h = size
        px = apply_affine(affine, self.trees[:, :2])
        px_per_m = math.sqrt(abs(np.linalg.det(affine[:, :2])))
        radius = self.trees[:, 2]
        shadow_m = self.style.tree_height_per_radius * radius * np.hypot(*shadow_per_height)
        reach = (2.0 * radius + shadow_m) * px_per_m
        return ((px[:, 0] > -reach) & (px[:, 0] < w + reach)
                & (px[:, 1] > -reach) & (px[:, 1] < h + reach))


def _periodic_noise(rng: np.random.Generator, corr_px: float) -> np.ndarray:
    """A ``TILE_PX`` square of smooth, periodic, unit-variance noise stored as uint8."""
    white = rng.standard_normal((TILE_PX, TILE_PX))
    f = np.fft.fftfreq(TILE_PX)
    gain = np.exp(-2.0 * (math.pi * corr_px) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    field = np.real(np.fft.ifft2(np.fft.fft2(white) * gain))
    field /= field.std()
    return np.clip(128.0 + TILE_SCALE * field, 0, 255).astype(np.uint8)


def _canopy_blobs(rng: np.random.Generator, trees: np.ndarray, base_rgb: tuple[int, int, int]
                  ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per tree: blob centres (m, relative), radii (m) and colours; the first blobs outline it.

    The outline (a core disc and ``CANOPY_BLOBS`` around it) stays within the tree's radius,
    so the drawn canopy never exceeds the disc the scene's occlusion model uses. Two lighter
    blobs towards the top-left follow, a fixed highlight that reads as volume.
    """
    out = []
    base = _rgb(base_rgb)
    for radius in trees[:, 2]:
        tint = base * rng.uniform(0.8, 1.2) * rng.uniform(0.92, 1.08, 3)
        angles = rng.uniform(0.0, 2.0 * math.pi, CANOPY_BLOBS)
        ring = 0.6 * radius * np.column_stack([np.cos(angles), np.sin(angles)])
        centres = np.vstack([[0.0, 0.0], ring, [[-0.2 * radius, 0.2 * radius],
                                                [-0.35 * radius, 0.35 * radius]]])
        radii = np.r_[0.8 * radius, np.full(CANOPY_BLOBS, 0.38 * radius),
                      0.55 * radius, 0.28 * radius]
        outline = np.tile(CANOPY_FILL_SHADE * tint, (CANOPY_BLOBS + 1, 1))
        colours = np.clip(np.vstack([outline, tint, 1.2 * tint]), 0, 255)
        out.append((centres, radii, colours))
    return out


def _strip(road: RoadFrame, d_lo: float, d_hi: float) -> list[np.ndarray]:
    """Ground polygons covering lateral offsets ``[d_lo, d_hi]`` (m) along the whole road.

    One quad per segment and, at each inner vertex, a bow-tie that closes the wedge between
    the two segments' quads.
    """
    pts = road.centreline
    unit = np.diff(pts, axis=0)
    unit /= np.hypot(unit[:, 0], unit[:, 1])[:, None]
    left = np.column_stack([-unit[:, 1], unit[:, 0]])
    polys = [np.array([a + d_lo * n, b + d_lo * n, b + d_hi * n, a + d_hi * n])
             for a, b, n in zip(pts[:-1], pts[1:], left)]
    polys += [np.array([p + d_lo * n0, p + d_hi * n0, p + d_hi * n1, p + d_lo * n1])
              for p, n0, n1 in zip(pts[1:-1], left[:-1], left[1:])]
    return polys


def _dashes(road: RoadFrame, d: float, half_width_m: float, dash_m: float, gap_m: float
            ) -> list[np.ndarray]:
    """Dash quads at lateral offset ``d`` (m), phase fixed at ``s = 0``."""
    starts = np.arange(0.0, road.length_m - dash_m, dash_m + gap_m)
    s = np.column_stack([starts, starts + dash_m, starts + dash_m, starts]).reshape(-1)
    off = np.tile([d - half_width_m, d - half_width_m, d + half_width_m, d + half_width_m],
                  len(starts))
    return list(road.to_ground(s, off).reshape(-1, 4, 2))


def _fill(mask: np.ndarray, polys: list[np.ndarray], affine: np.ndarray,
          value: int = 255) -> None:
    # One call per polygon: OpenCV fills overlapping polygons of one call even-odd.
    for poly in polys:
        cv2.fillPoly(mask, [to_cv_points(apply_affine(affine, poly))], value, cv2.LINE_AA,
                     SHIFT_BITS)


def _discs(img: np.ndarray, centres_px: np.ndarray, radii_px: np.ndarray,
           values: Sequence) -> None:
    """Anti-aliased filled discs on a uint8 image (OpenCV anti-aliases 8-bit images only)."""
    for (cx, cy), r, value in zip(to_cv_points(centres_px).tolist(), radii_px.tolist(), values):
        colour = tuple(float(v) for v in np.atleast_1d(value))
        radius = max(1, round((r - CIRCLE_BLEED_PX) * SHIFT_SCALE))
        cv2.circle(img, (cx, cy), radius, colour, -1, cv2.LINE_AA, SHIFT_BITS)


def _blur(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur; a wide one runs on a reduced copy (shadows and leaves are smooth)."""
    if sigma_px < MIN_BLUR_PX:
        return img
    factor = max(1, math.floor(sigma_px / REDUCED_BLUR_SIGMA_PX))
    if factor == 1:
        return cv2.GaussianBlur(img, (0, 0), sigma_px)
    h, w = img.shape[:2]
    small = cv2.resize(img, (math.ceil(w / factor), math.ceil(h / factor)),
                       interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / factor)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _rgb(colour: tuple[int, int, int] | np.ndarray) -> np.ndarray:
    return np.asarray(colour, dtype=np.float32)


def _lut(colours: np.ndarray) -> np.ndarray:
    """A 3-channel OpenCV lookup table from 256 RGB rows."""
    return np.clip(colours + 0.5, 0, 255).astype(np.uint8).reshape(256, 1, 3)


def _solid(rgb: Sequence[float], size: tuple[int, int]) -> np.ndarray:
    """An image of one colour (``np.full`` is several times slower for 3 channels)."""
    w, h = size
    return cv2.merge([np.full((h, w), min(255, max(0, round(float(c)))), np.uint8)
                      for c in rgb])


def _merge3(channel: np.ndarray) -> np.ndarray:
    return cv2.merge([channel, channel, channel])


def _mix(a: np.ndarray, wa: float, b: np.ndarray, wb: float) -> np.ndarray:
    """``wa * a + wb * b`` of two 128-centred noise images, centred at 128 again."""
    return cv2.addWeighted(a, wa, b, wb, 128.0 * (1.0 - wa - wb))


def _modulate(img: np.ndarray, noise: np.ndarray, amplitude: float) -> np.ndarray:
    """``img * (1 + amplitude * n)`` where ``noise = 128 + TILE_SCALE * n``."""
    k = amplitude * 128.0 / TILE_SCALE
    gain = cv2.addWeighted(noise, k, noise, 0.0, 128.0 * (1.0 - k))  # 128 means 1
    return cv2.multiply(img, _merge3(gain), scale=1.0 / 128.0)


def _blend(fore: np.ndarray, back: np.ndarray, opacity: np.ndarray) -> np.ndarray:
    """``fore`` over ``back`` with ``opacity`` (float32, 0..255)."""
    return cv2.blendLinear(fore, back, opacity, 255.0 - opacity)
