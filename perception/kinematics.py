"""From tracked boxes to ground motion: ground points, speed, heading, stopped or moving.

Pixels go to ground metres (ENU) through the drone's ``NadirCamera`` at the frame's pose or,
for a tilted camera, a calibrated ``Homography``. Speed is the paper's Eq. 10 smoothed over
``k`` observations, ``v = |p_t - p_(t-k)| / (t - t_(t-k))``, on the real timestamps of the
observations, so dropped frames do not bias it. Heading is ``atan2(dy, dx)`` of the same
displacement. The stopped/moving status has hysteresis so a creeping queue does not flicker,
and a stopped vehicle keeps its last heading (the noise of a standing box would spin it).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from handover.camera import NadirCamera

_KMH_PER_MPS = 3.6


@dataclass(frozen=True, eq=False)
class Homography:
    """A 3x3 homography from pixels ``(u, v, 1)`` to ground metres ``(x, y, 1)``."""

    matrix: np.ndarray

    def __post_init__(self) -> None:
        matrix = np.array(self.matrix, dtype=np.float64)
        if matrix.shape != (3, 3):
            raise ValueError(f"homography must be 3x3, got shape {matrix.shape}")
        if not np.isfinite(matrix).all():
            raise ValueError(f"homography must be finite, got {matrix.tolist()}")
        # Far above real maps: a 5 km ENU offset at 2 cm/px has a condition number ~2.5e9.
        if not np.linalg.cond(matrix) < 1e12:
            raise ValueError(f"homography must be invertible, got {matrix.tolist()}")
        inverse = np.linalg.inv(matrix)
        matrix.setflags(write=False)
        inverse.setflags(write=False)
        object.__setattr__(self, "matrix", matrix)
        object.__setattr__(self, "_inverse", inverse)

    def pixel_to_ground(self, uv: ArrayLike) -> np.ndarray:
        """Map pixels ``(N, 2)`` to ground ``(N, 2)``."""
        return _apply(self.matrix, uv, "pixel")

    def ground_to_pixel(self, xy: ArrayLike) -> np.ndarray:
        """Map ground points ``(N, 2)`` to pixels ``(N, 2)``."""
        return _apply(self._inverse, xy, "ground point")


def _apply(matrix: np.ndarray, points: ArrayLike, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    projected = pts @ matrix[:, :2].T + matrix[:, 2]
    w = projected[:, 2]
    bad = ~(np.abs(w) > 1e-12)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what} {pts[i].tolist()} maps to infinity (on the horizon line)")
    return projected[:, :2] / w[:, None]


GroundMapper = NadirCamera | Homography


def box_ground_points(xyxy: np.ndarray, mapper: GroundMapper) -> np.ndarray:
    """Ground points ``(N, 2)`` of boxes ``(N, 4)``: their centres, right for a nadir view."""
    xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    return mapper.pixel_to_ground(0.5 * (xyxy[:, :2] + xyxy[:, 2:]))


@dataclass(frozen=True)
class KinematicsParams:
    """``window`` is the paper's ``k`` (observations); speeds in km/h, times in seconds."""

    window: int = 10
    stop_speed_kmh: float = 3.0  # a moving vehicle slower than this is stopped
    move_speed_kmh: float = 6.0  # a stopped vehicle faster than this moves again
    forget_after_s: float = 2.0  # a track unseen for longer is dropped

    def __post_init__(self) -> None:
        if isinstance(self.window, bool) or not (isinstance(self.window, int) and self.window >= 1):
            raise ValueError(f"kinematics window must be an int >= 1, got {self.window!r}")
        if not (math.isfinite(self.stop_speed_kmh) and self.stop_speed_kmh > 0.0):
            raise ValueError(
                f"kinematics stop_speed_kmh must be positive, got {self.stop_speed_kmh!r}"
            )
        if not (math.isfinite(self.move_speed_kmh) and self.move_speed_kmh > self.stop_speed_kmh):
            raise ValueError(
                f"kinematics move_speed_kmh must exceed stop_speed_kmh {self.stop_speed_kmh!r}, "
                f"got {self.move_speed_kmh!r}"
            )
        if not (math.isfinite(self.forget_after_s) and self.forget_after_s > 0.0):
            raise ValueError(
                f"kinematics forget_after_s must be positive, got {self.forget_after_s!r}"
            )


@dataclass(frozen=True, eq=False)
class KinematicState:
    """Motion of the tracks of one update, rows in the order of its ``track_ids``.

    ``estimated`` is False for a track seen once so far: its speed and heading are 0 and it
    counts as moving (vehicles enter the view driving) until a first estimate.
    """

    track_id: np.ndarray  # (N,) int64
    speed_mps: np.ndarray  # (N,) float64
    speed_kmh: np.ndarray  # (N,) float64
    heading_rad: np.ndarray  # (N,) float64, atan2(dy, dx) in ENU
    moving: np.ndarray  # (N,) bool
    estimated: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return self.track_id.shape[0]


class _TrackMotion:
    __slots__ = ("heading", "moving", "samples", "speed")

    def __init__(self, window: int) -> None:
        self.samples: deque[tuple[float, float, float]] = deque(maxlen=window + 1)
        self.moving = True
        self.heading = 0.0
        self.speed = 0.0


class KinematicsEstimator:
    """Per-track speed, heading and status; call ``update`` once per frame, time increasing."""

    def __init__(self, params: KinematicsParams | None = None) -> None:
        self.params = params if params is not None else KinematicsParams()
        self._tracks: dict[int, _TrackMotion] = {}
        self._last_t = -math.inf

    def __len__(self) -> int:
        """Tracks remembered."""
        return len(self._tracks)

    def update(self, t: float, track_ids: ArrayLike, ground_xy: ArrayLike) -> KinematicState:
        """Add the ground points ``(N, 2)`` of tracks ``(N,)`` observed at time ``t`` (s)."""
        ids, xy = self._check(t, track_ids, ground_xy)
        self._last_t = t
        n = ids.shape[0]
        speed = np.zeros(n)
        heading = np.zeros(n)
        moving = np.ones(n, dtype=bool)
        estimated = np.zeros(n, dtype=bool)
        for i in range(n):
            track = self._tracks.get(int(ids[i]))
            if track is None:
                track = self._tracks[int(ids[i])] = _TrackMotion(self.params.window)
            track.samples.append((t, float(xy[i, 0]), float(xy[i, 1])))
            if len(track.samples) >= 2:
                track.speed = self._step(track)
            speed[i], estimated[i] = track.speed, len(track.samples) >= 2
            heading[i], moving[i] = track.heading, track.moving
        self._forget(t)
        return KinematicState(ids, speed, speed * _KMH_PER_MPS, heading, moving, estimated)

    def off_course(self, t: float, track_ids: ArrayLike, ground_xy: ArrayLike
                   ) -> tuple[np.ndarray, np.ndarray]:
        """For tracks at ground points ``(N, 2)`` at time ``t``: how far (m) each is from where
        its last sighting puts it, and how long (s) ago that sighting was. A moving track is
        carried on at its speed and measured across its heading (it may have sped up or
        braked, not jumped sideways); a stopped one's heading means nothing, so any way.
        NaN for a track without a motion estimate yet."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        xy = np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2)
        off = np.full(len(ids), np.nan)
        gap = np.full(len(ids), np.nan)
        for i, tid in enumerate(ids.tolist()):
            track = self._tracks.get(tid)
            if track is None or len(track.samples) < 2:
                continue
            t0, x0, y0 = track.samples[-1]
            gap[i] = t - t0
            dx, dy = math.cos(track.heading), math.sin(track.heading)
            ox = xy[i, 0] - x0 - track.speed * gap[i] * dx
            oy = xy[i, 1] - y0 - track.speed * gap[i] * dy
            off[i] = abs(ox * dy - oy * dx) if track.moving else math.hypot(ox, oy)
        return off, gap

    def extrapolated(self, t: float, track_ids: ArrayLike, span_s: float,
                     max_gap_s: float) -> np.ndarray:
        """Where each track's newest samples put it at time ``t`` ``(N, 2)``: the newest one
        carried on at the velocity from the oldest sample within ``span_s`` before it. NaN
        for a track whose samples span less than half of ``span_s`` (a velocity over a frame
        or two is the noise of its points) or with none within ``max_gap_s`` of ``t``."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        out = np.full((len(ids), 2), np.nan)
        tracks, shortest = self._tracks, 0.5 * span_s
        for i, tid in enumerate(ids.tolist()):
            track = tracks.get(tid)
            if track is None:
                continue
            samples = track.samples
            t1, x1, y1 = samples[-1]
            if t - t1 > max_gap_s:
                continue
            oldest = t1 - span_s
            for t0, x0, y0 in samples:  # a few, oldest first
                if t0 >= oldest:
                    break
            if t1 - t0 < shortest:
                continue
            k = (t - t1) / (t1 - t0)
            out[i, 0], out[i, 1] = x1 + k * (x1 - x0), y1 + k * (y1 - y0)
        return out

    def fresh(self, track_ids: ArrayLike, max_age_s: float) -> np.ndarray:
        """Which tracks were seen at most ``max_age_s`` before the latest ``update``: a
        tracker counts frames, and frames skipped (an agent catching up) are time it missed."""
        return np.array([int(i) in self._tracks
                         and self._last_t - self._tracks[int(i)].samples[-1][0] <= max_age_s
                         for i in np.asarray(track_ids, dtype=np.int64).reshape(-1)], dtype=bool)

    def last(self, track_ids: ArrayLike) -> KinematicState:
        """The state each track had at its last ``update``, adding no sample: the motion of a
        track the tracker coasts over (no detection, so no ground point to learn from)."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        missing = [int(i) for i in ids if int(i) not in self._tracks]
        if missing:
            raise ValueError(f"kinematics has no state for tracks {missing}")
        motions = [self._tracks[int(i)] for i in ids]
        speed = np.array([m.speed for m in motions], dtype=np.float64)
        return KinematicState(
            ids, speed, speed * _KMH_PER_MPS, np.array([m.heading for m in motions]),
            np.array([m.moving for m in motions], dtype=bool),
            np.array([len(m.samples) >= 2 for m in motions], dtype=bool))

    def _step(self, track: _TrackMotion) -> float:
        """Eq. 10 over the oldest and newest samples kept; update status and heading."""
        t0, x0, y0 = track.samples[0]
        t1, x1, y1 = track.samples[-1]
        dx, dy = x1 - x0, y1 - y0
        speed = math.hypot(dx, dy) / (t1 - t0)
        speed_kmh = speed * _KMH_PER_MPS
        if track.moving and speed_kmh < self.params.stop_speed_kmh:
            track.moving = False
        elif not track.moving and speed_kmh > self.params.move_speed_kmh:
            track.moving = True
        if track.moving:
            track.heading = math.atan2(dy, dx)
        return speed

    def _forget(self, t: float) -> None:
        horizon = t - self.params.forget_after_s
        stale = [tid for tid, track in self._tracks.items() if track.samples[-1][0] < horizon]
        for tid in stale:
            del self._tracks[tid]

    def _check(self, t: float, track_ids: ArrayLike, ground_xy: ArrayLike):
        if not math.isfinite(t) or t <= self._last_t:
            raise ValueError(f"kinematics time must increase, got {t!r} after {self._last_t!r}")
        ids = np.asarray(track_ids)
        if ids.size == 0:
            ids = ids.astype(np.int64)
        if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"kinematics track_ids must be a 1-D int array, got {ids.dtype}")
        xy = np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2)
        if xy.shape[0] != ids.shape[0]:
            raise ValueError(f"kinematics got {ids.shape[0]} track ids but {xy.shape[0]} points")
        if np.unique(ids).shape[0] != ids.shape[0]:
            raise ValueError(f"kinematics track_ids must be unique, got {ids.tolist()}")
        if not np.isfinite(xy).all():
            raise ValueError(f"kinematics ground points must be finite, got {xy.tolist()}")
        return ids.astype(np.int64), xy
