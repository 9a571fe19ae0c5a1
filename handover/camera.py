"""Nadir camera geometry: pixels to ground metres and back, and the ground footprint.

Conventions (used everywhere in skyrelay):
- Ground frame: local ENU metres, ``x`` east, ``y`` north.
- Headings of vehicles: radians, mathematical convention, ``atan2(dy, dx)`` in ENU.
- Drone yaw: MAVLink convention, radians clockwise from north. The top edge of the
  image points along the yaw; pixel ``u`` grows to the right, ``v`` grows downwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


ASPECT_TOLERANCE = 0.01  # a stream's rounding of odd sizes, e.g. 1920x1088 for 1920x1080


@dataclass(frozen=True)
class CameraSpec:
    """Image size in pixels and horizontal field of view in degrees."""

    width_px: int
    height_px: int
    hfov_deg: float

    def __post_init__(self) -> None:
        if not (isinstance(self.width_px, int) and self.width_px > 0):
            raise ValueError(f"camera width_px must be a positive integer, got {self.width_px!r}")
        if not (isinstance(self.height_px, int) and self.height_px > 0):
            raise ValueError(f"camera height_px must be a positive integer, got {self.height_px!r}")
        if not (0.0 < self.hfov_deg < 180.0):
            raise ValueError(f"camera hfov_deg must be in (0, 180), got {self.hfov_deg!r}")

    def scale_from(self, image_width_px: int, image_height_px: int) -> float:
        """Camera pixels per pixel of an image of the camera's view at another resolution
        (a 1080p stream of a 4K camera: 2.0). A different aspect ratio is another crop, not
        the calibrated view, so it is refused."""
        sx, sy = self.width_px / image_width_px, self.height_px / image_height_px
        if abs(sx - sy) > ASPECT_TOLERANCE * max(sx, sy):
            raise ValueError(f"a {image_width_px}x{image_height_px} image is not the "
                             f"{self.width_px}x{self.height_px} camera's view scaled: aspect "
                             f"ratios differ")
        return sx


@dataclass(frozen=True)
class Pose:
    """Drone pose: ground position (m), altitude above ground (m), yaw (rad, MAVLink)."""

    x: float
    y: float
    altitude_m: float
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "altitude_m", "yaw_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"pose {name} must be finite, got {getattr(self, name)!r}")
        if self.altitude_m <= 0.0:
            raise ValueError(f"pose altitude_m must be positive, got {self.altitude_m!r}")


class NadirCamera:
    """A downward-looking pinhole camera at a given pose (flat ground)."""

    def __init__(self, spec: CameraSpec, pose: Pose) -> None:
        self.spec = spec
        self.pose = pose
        half_width_m = pose.altitude_m * math.tan(math.radians(spec.hfov_deg) / 2.0)
        self.gsd_m = 2.0 * half_width_m / spec.width_px  # metres per pixel
        s, c = math.sin(pose.yaw_rad), math.cos(pose.yaw_rad)
        self._forward = np.array([s, c])  # image up, in ENU
        self._right = np.array([c, -s])  # image right, in ENU
        self._centre_px = np.array([spec.width_px / 2.0, spec.height_px / 2.0])

    def pixel_to_ground(self, uv: np.ndarray) -> np.ndarray:
        """Map pixels ``(N, 2)`` to ground ``(N, 2)``."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        right_m = (uv[:, 0] - self._centre_px[0]) * self.gsd_m
        forward_m = (self._centre_px[1] - uv[:, 1]) * self.gsd_m
        origin = np.array([self.pose.x, self.pose.y])
        return origin + right_m[:, None] * self._right + forward_m[:, None] * self._forward

    def ground_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Map ground points ``(N, 2)`` to pixels ``(N, 2)`` (may fall outside the image)."""
        rel = np.asarray(xy, dtype=float).reshape(-1, 2) - np.array([self.pose.x, self.pose.y])
        u = self._centre_px[0] + (rel @ self._right) / self.gsd_m
        v = self._centre_px[1] - (rel @ self._forward) / self.gsd_m
        return np.stack([u, v], axis=1)

    def footprint(self) -> np.ndarray:
        """Ground corners ``(4, 2)`` of the image, clockwise from the top-left."""
        w, h = self.spec.width_px, self.spec.height_px
        return self.pixel_to_ground(np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float))
