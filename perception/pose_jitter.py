"""A frame's pose jitter, taken out of its ground points by the tracks themselves.

A drone's telemetry pose wanders from frame to frame about the pose its camera saw the frame
with: compass noise, a latency that varies against the frame times while the drone sways,
GNSS noise. Every ground point of the frame is then off by the same small rigid motion about
the drone, which splits tracks (a re-found track lands off its course) and makes crawling
vehicles read fast and in any direction. Most of it is a rotation about the drone: the
compass's noise, and the yaw a hovering drone sways by between the pose's time and the
frame's (0.2 degrees move a vehicle 0.35 m at 100 m from the drone; a GNSS's noise, about
0.1 m, moves every vehicle alike and far less). Over a tenth of a second a vehicle drives on
at its speed, so the rotation that turns a frame's ground points onto where each track's
recent points put it is the frame's jitter against the frames before, up to the detector's
noise and the vehicles' accelerations, averaged over the tracks.

``PoseJitterFilter.mapper`` fits that rotation per frame (a MAP fit with a prior of the
jitter's size, so a frame with one or two tracks, or tracks in a short cluster, turns
little) and applies the share ``exp(-dt / time_constant_s)`` of it: the frame's yaw error
becomes a running mean of the telemetry's, so white jitter shrinks and what stays (biases,
drift) is left, unchanged, to the road calibration and the neighbours' alignment. A shift is
not fitted: traffic braking together (a queue's wave) moves a road's vehicles along it off
their predictions alike, which a shift would take for the drone's and pass on to every
vehicle in view (fitted too, the corridor's congestion scored 92.1 against 98.8 % HOSR on
one seed, 99.7 against 99.0 % on another); on a road through the view's centre a rotation
does not see it. Exact poses lose nothing but the
fit's own noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handover.camera import NadirCamera


@dataclass(frozen=True)
class PoseJitterParams:
    """time_constant_s: the running mean's (s); 0 turns the filter off. point_noise_m: a
    track's predicted point's error without jitter (detector, accelerations). yaw_jitter_deg:
    the prior, a frame's rotation against the frames before (the standard compass jitter and
    latency's sway together). min_tracks: fewer tracks on a frame fit nothing. outlier_m: a
    track further than this from its prediction after a first fit is left out (a swap, a
    first velocity of two boxes). span_s: a track's velocity is over its newest samples
    within this; max_gap_s: a track last seen longer ago takes no part."""

    time_constant_s: float = 0.5
    point_noise_m: float = 0.2
    yaw_jitter_deg: float = 0.3
    min_tracks: int = 3
    outlier_m: float = 1.0
    span_s: float = 0.5
    max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "point_noise_m", "yaw_jitter_deg", "outlier_m", "span_s",
                     "max_gap_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float))
                                               and math.isfinite(value) and value >= 0):
                raise ValueError(f"pose jitter {name} must be a finite number >= 0, "
                                 f"got {value!r}")
        for name in ("point_noise_m", "yaw_jitter_deg", "span_s"):
            if getattr(self, name) == 0:
                raise ValueError(f"pose jitter {name} must be > 0, got {getattr(self, name)!r}")
        if isinstance(self.min_tracks, bool) or not (isinstance(self.min_tracks, int)
                                                     and self.min_tracks >= 1):
            raise ValueError(f"pose jitter min_tracks must be an int >= 1, "
                             f"got {self.min_tracks!r}")


@dataclass(frozen=True, eq=False)
class StabilizedCamera:
    """A ``NadirCamera``'s ground points turned by ``yaw_rad`` (anticlockwise) about the
    drone: the frame's jitter taken out."""

    camera: NadirCamera
    yaw_rad: float = 0.0

    def correct(self, ground: np.ndarray) -> np.ndarray:
        """Ground points ``(N, 2)`` through the camera's pose to the stabilised frame."""
        ground = np.asarray(ground, dtype=np.float64).reshape(-1, 2)
        if self.yaw_rad == 0.0:
            return ground
        centre = np.array([self.camera.pose.x, self.camera.pose.y])
        s, c = math.sin(self.yaw_rad), math.cos(self.yaw_rad)
        q = ground - centre
        return np.column_stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]]) + centre

    def pixel_to_ground(self, uv: np.ndarray) -> np.ndarray:
        return self.correct(self.camera.pixel_to_ground(uv))


class PoseJitterFilter:
    """One drone's filter, a frame at a time (see the module doc)."""

    def __init__(self, params: PoseJitterParams | None = None) -> None:
        self.params = params or PoseJitterParams()
        self._last_t: float | None = None

    def mapper(self, t: float, camera: NadirCamera, ground: np.ndarray,
               predicted: np.ndarray) -> StabilizedCamera:
        """The frame at ``t`` through ``camera``: its tracks' ground points ``(N, 2)`` and
        where each track's recent points put it ``(N, 2)`` (NaN: no part in the fit)."""
        dt = math.inf if self._last_t is None else t - self._last_t
        self._last_t = t
        p = self.params
        if p.time_constant_s == 0 or not math.isfinite(dt):
            return StabilizedCamera(camera)
        ground = np.asarray(ground, dtype=np.float64).reshape(-1, 2)
        predicted = np.asarray(predicted, dtype=np.float64).reshape(-1, 2)
        usable = np.isfinite(predicted).all(axis=1)
        centre = np.array([camera.pose.x, camera.pose.y])
        q, r = ground[usable] - centre, predicted[usable] - centre
        if len(q) < p.min_tracks:
            return StabilizedCamera(camera)
        yaw = self._fit(q, r)
        residual = np.linalg.norm(q + yaw * np.column_stack([-q[:, 1], q[:, 0]]) - r, axis=1)
        inliers = residual <= p.outlier_m
        if inliers.sum() < p.min_tracks:
            return StabilizedCamera(camera)
        if not inliers.all():
            yaw = self._fit(q[inliers], r[inliers])
        return StabilizedCamera(camera, math.exp(-dt / p.time_constant_s) * yaw)

    def _fit(self, q: np.ndarray, r: np.ndarray) -> float:
        """The small rotation about the drone turning ``q`` onto ``r`` (both about the
        drone), MAP under the prior: linearised, ``r - q = yaw * z x q`` + noise."""
        p = self.params
        cross = float((q[:, 0] * (r[:, 1] - q[:, 1]) - q[:, 1] * (r[:, 0] - q[:, 0])).sum())
        prior = (p.point_noise_m / math.radians(p.yaw_jitter_deg)) ** 2
        return cross / (float((q * q).sum()) + prior)
