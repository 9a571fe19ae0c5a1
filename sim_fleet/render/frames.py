"""Nadir camera frames drawn from the simulation state, and the ground-truth boxes that match.

A frame is: the static ground (``render_ground``: grass, roads, markings, tree shadows and
canopies) warped from a cached canvas, the vehicles and their shadows composited under the
canopies (``render_vehicles``), then cloud shadows drifting with ``t``, a slow global light
change, and sensor noise. Frames render directly at ``out_size`` (the camera's pixel mapping
scaled), never at 4K and downscaled.

The cache: a canvas is painted for a reference pose snapped to a grid (yaw in
``YAW_STEP_DEG`` steps, altitude in ``ALTITUDE_LOG_STEP`` steps of its logarithm, position in
cells of ``CELL_SHARE`` of the footprint width), with a margin wide enough for any pose that
snaps to it, and each frame warps it to its own pose. The canvas depends on the pose only,
never on which frames came before, so a frame is a function of its inputs: the same seed, pose,
vehicles and ``t`` give the same pixels, cached or not.

Pixel coordinates in the public API are continuous: pixel ``i`` covers ``[i, i + 1)`` (the
``NadirCamera`` convention), so an ``(W, H)`` image spans ``[0, W] x [0, H]``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from statistics import NormalDist

import cv2
import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.road import RoadFrame
from sim_fleet.render.render_ground import GroundCanvas, GroundPainter, GroundStyle, require_in
from sim_fleet.render.render_vehicles import (
    VehicleStyle,
    composite_vehicles,
    vehicle_outlines,
    vehicle_shapes,
)
from sim_fleet.render.scene import Scene
from sim_fleet.traffic.trajectories import TrajectoryTable

YAW_STEP_DEG = 4.0  # divides 360
ALTITUDE_LOG_STEP = 0.05  # snapped altitudes differ by ~5 %
CELL_SHARE = 0.05  # position cell, as a share of the footprint width
LIGHT_CELL_PX = 32  # the light field (clouds, global change) is computed on this grid
GAIN_UNIT = 128.0  # uint8 gain value meaning "unchanged"
ATMOSPHERE_STREAM, NOISE_STREAM = 10, 11  # sub-streams of the renderer's seed
CLOUD_BLOBS = 3  # gaussian blobs per cloud shadow
CLOUD_BLOB_SPREAD = 0.5  # blob offsets from the cloud centre: normal, std in cloud radii
CLOUD_BLOB_SIGMA = (0.35, 0.6)  # blob gaussian sigma, in cloud radii
CLOUD_BLOB_DARKNESS = (0.15, 0.6)  # a blob's darkness, in shares of cloud_darkness
CLOUD_REACH_SIGMAS = 3.0  # a cloud blob darkens nothing beyond this many sigmas
NOISE_PAD_PX = 48  # the noise bank exceeds the frame by this much: 49 * 49 distinct windows


@dataclass(frozen=True)
class RenderStyle:
    """Look of a frame. Sun azimuth: compass degrees (clockwise from north) towards the sun.

    Clouds: ``cloud_count`` shadows of radius in ``cloud_radius_m``, each removing up to
    ``cloud_darkness`` of the light, drifting with ``wind_mps`` (ENU, m/s) over a pattern that
    repeats every ``cloud_period_m`` (keep it over twice the footprint's diagonal). Global
    light: ``brightness`` times
    ``1 + light_amplitude * sin(2 pi t / light_period_s + phase)``. Sensor noise: gaussian,
    ``sensor_noise_dn`` digital numbers (0..255 scale) standard deviation.
    """

    ground: GroundStyle = field(default_factory=GroundStyle)
    vehicles: VehicleStyle = field(default_factory=VehicleStyle)
    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: float = 55.0
    cloud_count: int = 12
    cloud_radius_m: tuple[float, float] = (40.0, 110.0)
    cloud_darkness: float = 0.3
    wind_mps: tuple[float, float] = (2.5, 1.0)
    cloud_period_m: float = 1200.0
    brightness: float = 1.0
    light_amplitude: float = 0.05
    light_period_s: float = 120.0
    sensor_noise_dn: float = 2.5

    def __post_init__(self) -> None:
        checks = (("sun_azimuth_deg", -360.0, 360.0), ("sun_elevation_deg", 10.0, 90.0),
                  ("cloud_darkness", 0.0, 0.9), ("cloud_period_m", 100.0, 1e5),
                  ("brightness", 0.3, 1.6), ("light_amplitude", 0.0, 0.3),
                  ("light_period_s", 1.0, 1e6), ("sensor_noise_dn", 0.0, 30.0))
        for name, lo, hi in checks:
            require_in("render style", name, getattr(self, name), lo, hi)
        if not (isinstance(self.cloud_count, int) and 0 <= self.cloud_count <= 100):
            raise ValueError(f"render style cloud_count must be an int in 0..100, "
                             f"got {self.cloud_count!r}")
        lo, hi = self.cloud_radius_m
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
            raise ValueError(f"render style cloud_radius_m must be (lo, hi) with 0 < lo <= hi, "
                             f"got {self.cloud_radius_m!r}")
        if not all(math.isfinite(v) and abs(v) <= 100.0 for v in self.wind_mps):
            raise ValueError(f"render style wind_mps must be 2 finite speeds of at most 100, "
                             f"got {self.wind_mps!r}")

    def shadow_per_height(self) -> np.ndarray:
        """Ground offset (m, ENU) of a shadow per metre of height above the ground."""
        az = math.radians(self.sun_azimuth_deg)
        reach = 1.0 / math.tan(math.radians(self.sun_elevation_deg))
        return -reach * np.array([math.sin(az), math.cos(az)])


def ground_to_image_affine(camera: NadirCamera,
                           out_size: tuple[int, int] | None = None) -> np.ndarray:
    """Affine ``(2, 3)``: ground ``(x, y, 1)`` to continuous pixels of an ``out_size`` image."""
    w, h = _size(camera, out_size)
    p = np.array([camera.pose.x, camera.pose.y])
    uv = camera.ground_to_pixel(np.array([p, p + [1.0, 0.0], p + [0.0, 1.0]]))
    linear = np.column_stack([uv[1] - uv[0], uv[2] - uv[0]])
    affine = np.column_stack([linear, uv[0] - linear @ p])
    return affine * np.array([[w / camera.spec.width_px], [h / camera.spec.height_px]])


def vehicle_boxes(camera: NadirCamera, vehicles: TrajectoryTable,
                  out_size: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of the drawn vehicles in an ``out_size`` image (default: the camera's).

    Returns ``xyxy`` ``(N, 4)``: the axis-aligned box of each projected outline, clipped to
    the image (a vehicle wholly outside gets a degenerate box on the border), and
    ``visible_fraction`` ``(N,)``: the share of the unclipped box's area inside the image,
    the detection noise model's notion (``sim_fleet.drones.noise``).
    """
    w, h = _size(camera, out_size)
    affine = ground_to_image_affine(camera, (w, h))
    px = vehicle_outlines(vehicles) @ affine[:, :2].T + affine[:, 2]
    xyxy = np.concatenate([px.min(axis=1), px.max(axis=1)], axis=1).reshape(-1, 4)
    clipped = np.clip(xyxy, 0.0, [w, h, w, h])
    area = np.prod(xyxy[:, 2:] - xyxy[:, :2], axis=1)
    kept = np.prod(clipped[:, 2:] - clipped[:, :2], axis=1)
    return clipped, np.divide(kept, area, out=np.zeros(len(area)), where=area > 0.0)


def vehicle_cover_radius_m(length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Radius (m) of the disc with a vehicle's footprint area: its disc in ``canopy_cover``
    (as in ``sim_fleet.drones.noise``)."""
    return np.sqrt(np.asarray(length) * np.asarray(width) / math.pi)


def vehicle_visibility(camera: NadirCamera, scene: Scene, vehicles: TrajectoryTable,
                       out_size: tuple[int, int] | None = None) -> np.ndarray:
    """Visible share (0..1) of each vehicle: inside the frame and not under a canopy.

    The product of ``vehicle_boxes``'s ``visible_fraction`` and one minus the scene's
    ``canopy_cover`` of the vehicle's disc (``vehicle_cover_radius_m``).
    """
    _, in_frame = vehicle_boxes(camera, vehicles, out_size)
    cover = scene.canopy_cover(vehicles.x, vehicles.y,
                               vehicle_cover_radius_m(vehicles.length, vehicles.width))
    return in_frame * (1.0 - cover)


class NadirRenderer:
    """Renders frames of one scene; keeps the last ``cache_entries`` ground canvases."""

    def __init__(self, scene: Scene, style: RenderStyle, rng_seed: int,
                 extra_roads: Sequence[RoadFrame] = (), cache_entries: int = 4) -> None:
        if not (isinstance(cache_entries, int) and cache_entries >= 1):
            raise ValueError(f"renderer cache_entries must be an int >= 1, got {cache_entries!r}")
        self.style = style
        self._seed = rng_seed
        self._painter = GroundPainter(scene, style.ground, rng_seed, extra_roads)
        self._cache: OrderedDict[tuple, GroundCanvas] = OrderedDict()
        self._cache_entries = cache_entries
        self.canvases_painted = 0
        rng = np.random.default_rng([rng_seed, ATMOSPHERE_STREAM])
        self._light_phase = rng.uniform(0.0, 2.0 * math.pi)
        # Cloud shadows: CLOUD_BLOBS gaussian blobs each, overlapping to irregular shapes.
        n = style.cloud_count * CLOUD_BLOBS
        radius = np.repeat(rng.uniform(*style.cloud_radius_m, style.cloud_count), CLOUD_BLOBS)
        centre = rng.uniform(0.0, style.cloud_period_m, (style.cloud_count, 2))
        spread = rng.normal(0.0, CLOUD_BLOB_SPREAD, (n, 2)) * radius[:, None]
        self._cloud_xy = np.repeat(centre, CLOUD_BLOBS, axis=0) + spread
        self._cloud_sigma = radius * rng.uniform(*CLOUD_BLOB_SIGMA, n)
        self._cloud_dark = style.cloud_darkness * rng.uniform(*CLOUD_BLOB_DARKNESS, n)
        self._noise_bank: tuple[np.ndarray, np.ndarray] | None = None

    def render(self, camera: NadirCamera, vehicles: TrajectoryTable, t: float,
               out_size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB uint8 frame ``(H, W, 3)`` of ``vehicles`` (rows at time ``t``) seen by ``camera``."""
        size = _size(camera, out_size)
        to_px = ground_to_image_affine(camera, size)
        to_px[:, 2] -= 0.5  # OpenCV pixel centres
        canvas = self._canvas(camera, size)
        to_canvas = _compose(canvas.affine, cv2.invertAffineTransform(to_px))
        top = cv2.warpAffine(canvas.top, to_canvas, size,
                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_REPLICATE)
        frame = cv2.cvtColor(top, cv2.COLOR_RGBA2RGB)
        shapes = vehicle_shapes(vehicles, self.style.vehicles, to_px,
                                self.style.shadow_per_height())
        composite_vehicles(frame, top[..., 3], canvas.below, to_canvas, shapes,
                           math.sqrt(abs(np.linalg.det(to_px[:, :2]))), self.style.vehicles)
        self._apply_light(frame, to_px, t)
        self._add_noise(frame, t)
        return frame

    def _canvas(self, camera: NadirCamera, size: tuple[int, int]) -> GroundCanvas:
        spec, pose = camera.spec, camera.pose
        yaw_step = math.radians(YAW_STEP_DEG)
        i_yaw = round(pose.yaw_rad / yaw_step) % round(360.0 / YAW_STEP_DEG)
        i_alt = round(math.log(pose.altitude_m) / ALTITUDE_LOG_STEP)
        altitude = math.exp(i_alt * ALTITUDE_LOG_STEP)
        cell_m = CELL_SHARE * 2.0 * altitude * math.tan(math.radians(spec.hfov_deg) / 2.0)
        i_x, i_y = round(pose.x / cell_m), round(pose.y / cell_m)
        key = (spec, size, i_x, i_y, i_alt, i_yaw)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        ref = NadirCamera(spec, Pose(i_x * cell_m, i_y * cell_m, altitude, i_yaw * yaw_step))
        margin = _margin(spec, size, yaw_step / 2.0, ALTITUDE_LOG_STEP / 2.0, cell_m / ref.gsd_m)
        affine = ground_to_image_affine(ref, size)
        affine[:, 2] += margin - 0.5
        canvas_size = (size[0] + 2 * int(margin[0]), size[1] + 2 * int(margin[1]))
        canvas = self._painter.paint(affine, canvas_size, self.style.shadow_per_height())
        self.canvases_painted += 1
        self._cache[key] = canvas
        if len(self._cache) > self._cache_entries:
            self._cache.popitem(last=False)
        return canvas

    def _apply_light(self, frame: np.ndarray, to_px: np.ndarray, t: float) -> None:
        """Cloud shadows and the global light change, as one gain on a coarse grid."""
        h, w = frame.shape[:2]
        gw, gh = math.ceil(w / LIGHT_CELL_PX), math.ceil(h / LIGHT_CELL_PX)
        # Centres of the coarse cells in frame pixels (cv2.resize aligns cell centres).
        u = (np.arange(gw) + 0.5) * (w / gw) - 0.5
        v = (np.arange(gh) + 0.5) * (h / gh) - 0.5
        grid = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
        to_ground = cv2.invertAffineTransform(to_px)
        ground = grid @ to_ground[:, :2].T + to_ground[:, 2]
        st = self.style
        period = st.cloud_period_m
        # Each cloud's periodic copy nearest the frame centre; the farther ones are too far.
        middle = ground.mean(axis=0)
        centres = self._cloud_xy + np.asarray(st.wind_mps) * t - middle
        centres = (centres + period / 2.0) % period - period / 2.0 + middle
        reach = np.hypot(*(ground - middle).T).max() + CLOUD_REACH_SIGMAS * self._cloud_sigma
        near = np.hypot(*(centres - middle).T) < reach
        r2 = ((ground[:, None, :] - centres[None, near, :]) ** 2).sum(axis=2)
        fade = np.exp(-r2 / (2.0 * self._cloud_sigma[near] ** 2))
        light = np.prod(1.0 - self._cloud_dark[near] * fade, axis=1)
        light *= st.brightness * (1.0 + st.light_amplitude * math.sin(
            2.0 * math.pi * t / st.light_period_s + self._light_phase))
        gain = np.clip(light * GAIN_UNIT + 0.5, 0, 255).astype(np.uint8).reshape(gh, gw, 1)
        gain = cv2.resize(np.repeat(gain, 3, axis=2), (w, h), interpolation=cv2.INTER_LINEAR)
        cv2.multiply(frame, gain, dst=frame, scale=1.0 / GAIN_UNIT)

    def _add_noise(self, frame: np.ndarray, t: float) -> None:
        """Gaussian sensor noise: a window of a noise bank, at an offset drawn per frame.

        Drawing fresh noise costs more than the rest of the frame; a random window of a bank
        a little larger than the frame is as good for a detector and costs two additions.
        """
        if self.style.sensor_noise_dn == 0.0:
            return
        h, w = frame.shape[:2]
        if self._noise_bank is None or self._noise_bank[0].shape[:2] != (h + NOISE_PAD_PX,
                                                                         w + NOISE_PAD_PX):
            self._noise_bank = self._make_noise_bank(h + NOISE_PAD_PX, w + NOISE_PAD_PX)
        time_key = int(np.float64(t).view(np.uint64))  # exact: no two times share a stream
        ox, oy = np.random.default_rng([self._seed, NOISE_STREAM, time_key]).integers(
            0, NOISE_PAD_PX + 1, 2).tolist()
        up, down = (bank[oy:oy + h, ox:ox + w] for bank in self._noise_bank)
        cv2.add(frame, up, dst=frame)
        cv2.subtract(frame, down, dst=frame)

    def _make_noise_bank(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        """Positive and negative parts of quantised gaussian noise, ``(h, w, 3)`` uint8 each."""
        z = np.array([NormalDist().inv_cdf((u + 0.5) / 256.0) for u in range(256)])
        z = np.round(z * self.style.sensor_noise_dn)
        rng = np.random.default_rng([self._seed, NOISE_STREAM])
        u = np.frombuffer(rng.bytes(h * w * 3), np.uint8).reshape(h, w, 3)
        return (cv2.LUT(u, np.clip(z, 0, 255).astype(np.uint8)),
                cv2.LUT(u, np.clip(-z, 0, 255).astype(np.uint8)))


def render_frame(camera: NadirCamera, scene: Scene, vehicles: TrajectoryTable, t: float,
                 style: RenderStyle, out_size: tuple[int, int] | None = None, *, rng_seed: int,
                 extra_roads: Sequence[RoadFrame] = ()) -> np.ndarray:
    """One frame, without a cache (see ``NadirRenderer`` to render many): RGB uint8 (H, W, 3).

    ``extra_roads`` are drawn besides ``scene.road`` (e.g. the corridor's side road).
    """
    renderer = NadirRenderer(scene, style, rng_seed, extra_roads, cache_entries=1)
    return renderer.render(camera, vehicles, t, out_size)


def _size(camera: NadirCamera, out_size: tuple[int, int] | None) -> tuple[int, int]:
    if out_size is None:
        return camera.spec.width_px, camera.spec.height_px
    w, h = out_size
    if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
        raise ValueError(f"out_size must be two positive ints (width, height), got {out_size!r}")
    return w, h


def _margin(spec: CameraSpec, size: tuple[int, int], max_turn_rad: float, max_log_scale: float,
            cell_camera_px: float) -> np.ndarray:
    """Canvas margin (px, per side) that holds any frame whose pose snaps to the canvas's.

    ``cell_camera_px``: the position cell in pixels of the camera's own resolution.
    """
    w, h = size
    sx, sy = w / spec.width_px, h / spec.height_px
    c, s = math.cos(max_turn_rad), math.sin(max_turn_rad)
    grow = math.exp(max_log_scale)
    half = grow * np.array([w / 2 * c + (sx / sy) * h / 2 * s, (sy / sx) * w / 2 * s + h / 2 * c])
    offset = cell_camera_px * max(sx, sy) / math.sqrt(2.0)  # half a cell diagonal
    return np.ceil(half - np.array([w / 2, h / 2]) + offset + 2.0)


def _compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """The affine ``outer(inner(p))``."""
    return np.column_stack([outer[:, :2] @ inner[:, :2], outer[:, :2] @ inner[:, 2] + outer[:, 2]])
