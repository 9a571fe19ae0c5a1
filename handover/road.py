"""The road frame: ground metres ``(x, y)`` to road coordinates ``(s, d)`` and back.

``s`` is the arc length (m) along the centreline polyline of the point closest to the
vehicle; ``d`` is the signed lateral offset (m), positive to the LEFT of the direction of
increasing ``s``. ``y_rel = d / lateral_scale_m`` is the paper's lateral coordinate (about
``[-0.5, 0.5]`` on the carriageway), its scale the road's width but at least
``MIN_LATERAL_SCALE_M``.

Beyond the two ends the first and last segments are extended as straight lines, so ``s``
goes below 0 or above ``length_m`` and ``d`` stays the perpendicular offset. On the outer
side of a bend the closest point is the vertex and ``d`` is the signed distance to it, so
``to_ground(*to_road(p))`` returns ``p`` wherever the closest point lies inside a segment
or on an extended end, but not in those outer wedges.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np

# The lateral gate is a share of the scale (0.15 of the simulated corridor's 14 m: 2.1 m). On a
# map's road of one lane (3.2 m) the same share of its width would be 0.5 m, tighter than a
# ground projection or a turn holds a vehicle to: the gate is never under 1.5 m, half a lane.
# (A floor of 14 m did better on maps but widened the gate of NGSIM's fitted 11 m road, where
# lanes must stay apart: 42 % HOSR over 60 s, not 95 %.)
MIN_LATERAL_SCALE_M = 10.0
# Points per chunk times segments: bounds the (M, K, 2) temporaries of to_road to ~16 MB.
_CHUNK_ELEMENTS = 1 << 20


@dataclass(frozen=True, eq=False)
class RoadFrame:
    """A road centreline polyline ``(N, 2)`` in ground metres, and the road width in metres."""

    centreline: np.ndarray
    width_m: float
    _start: np.ndarray = field(init=False, repr=False)  # (K, 2) segment start points
    _unit: np.ndarray = field(init=False, repr=False)  # (K, 2) unit tangents
    _seg_len: np.ndarray = field(init=False, repr=False)  # (K,) segment lengths, m
    _cum: np.ndarray = field(init=False, repr=False)  # (K + 1,) arc length at vertices, m
    _heading: np.ndarray = field(init=False, repr=False)  # (K,) segment headings, rad
    _cum_list: tuple[float, ...] = field(init=False, repr=False)  # _cum, for scalar lookups

    def __post_init__(self) -> None:
        try:
            pts = np.array(self.centreline, dtype=float)
        except (TypeError, ValueError) as e:
            raise ValueError(f"road centreline must be an (N, 2) array of numbers: {e}") from e
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(
                f"road centreline must be an (N, 2) array with N >= 2, got shape {pts.shape}"
            )
        if not np.all(np.isfinite(pts)):
            bad = int(np.argwhere(~np.isfinite(pts))[0, 0])
            raise ValueError(f"road centreline point {bad} is not finite: {pts[bad].tolist()}")
        delta = np.diff(pts, axis=0)
        seg_len = np.hypot(delta[:, 0], delta[:, 1])
        if np.any(seg_len <= 0.0):
            bad = int(np.argmax(seg_len <= 0.0))
            raise ValueError(
                f"road centreline segment {bad} has zero length (points {bad} and {bad + 1} "
                f"are both {pts[bad].tolist()})"
            )
        if (
            isinstance(self.width_m, bool)
            or not isinstance(self.width_m, (int, float))
            or not math.isfinite(self.width_m)
            or self.width_m <= 0.0
        ):
            raise ValueError(f"road width_m must be a positive finite number, got {self.width_m!r}")
        pts.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "centreline", pts)
        set_(self, "width_m", float(self.width_m))
        set_(self, "_start", pts[:-1])
        set_(self, "_unit", delta / seg_len[:, None])
        set_(self, "_seg_len", seg_len)
        set_(self, "_cum", np.concatenate([[0.0], np.cumsum(seg_len)]))
        set_(self, "_heading", np.arctan2(delta[:, 1], delta[:, 0]))
        set_(self, "_cum_list", tuple(self._cum.tolist()))

    @property
    def length_m(self) -> float:
        """Length of the centreline polyline in metres."""
        return float(self._cum[-1])

    def to_road(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ground points ``(M, 2)`` (or one ``(2,)``) to ``(s, d)``, each ``(M,)``."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        s = np.empty(len(p))
        d = np.empty(len(p))
        step = max(1, _CHUNK_ELEMENTS // len(self._seg_len))
        for lo in range(0, len(p), step):
            s[lo : lo + step], d[lo : lo + step] = self._project(p[lo : lo + step])
        return s, d

    def _project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rel = p[:, None, :] - self._start[None, :, :]  # (M, K, 2)
        along = np.einsum("mkj,kj->mk", rel, self._unit)  # signed distance along each segment
        clamped = np.minimum(np.maximum(along, 0.0), self._seg_len)  # np.clip, less overhead
        cross = rel[:, :, 1] * self._unit[:, 0] - rel[:, :, 0] * self._unit[:, 1]  # left > 0
        dist2 = (along - clamped) ** 2 + cross**2
        k = dist2.argmin(axis=1)
        m = np.arange(len(p))
        s = self._cum[k] + clamped[m, k]
        d = np.where(cross[m, k] >= 0.0, 1.0, -1.0) * np.sqrt(dist2[m, k])
        # Past either end: extend the end segment, keep d perpendicular to it.
        last = len(self._seg_len) - 1
        past = ((k == 0) & (along[m, k] < 0.0)) | ((k == last) & (along[m, k] > self._seg_len[k]))
        s = np.where(past, self._cum[k] + along[m, k], s)
        d = np.where(past, cross[m, k], d)
        return s, d

    @property
    def lateral_scale_m(self) -> float:
        """What ``y_rel`` is a share of (m): the width, at least ``MIN_LATERAL_SCALE_M``."""
        return max(self.width_m, MIN_LATERAL_SCALE_M)

    def y_rel(self, d: np.ndarray | float) -> np.ndarray | float:
        """The paper's lateral coordinate ``d / lateral_scale_m`` (dimensionless)."""
        return d / self.lateral_scale_m

    def _segment(self, s: np.ndarray) -> np.ndarray:
        """Index of the segment holding arc length ``s`` (ends extend the end segments)."""
        k = self._cum.searchsorted(s, side="right") - 1
        return np.minimum(np.maximum(k, 0), len(self._seg_len) - 1)  # np.clip, less overhead

    def tangent_heading(self, s: np.ndarray | float) -> np.ndarray | float:
        """Heading (rad, ``atan2`` in ENU) of increasing ``s`` at arc length ``s`` (m).

        At a vertex the heading of the segment that starts there is used. A scalar gives a
        float, an array an array of the same shape.
        """
        if isinstance(s, (int, float)):  # per-vehicle calls: skip numpy's overhead
            k = min(max(bisect_right(self._cum_list, s) - 1, 0), len(self._seg_len) - 1)
            return float(self._heading[k])
        return self._heading[self._segment(np.asarray(s, dtype=float))]

    def to_ground(self, s: np.ndarray | float, d: np.ndarray | float) -> np.ndarray:
        """Ground points ``(M, 2)`` at arc length ``s`` (m) and lateral offset ``d`` (m)."""
        s_arr, d_arr = np.broadcast_arrays(
            np.asarray(s, dtype=float).reshape(-1), np.asarray(d, dtype=float).reshape(-1)
        )
        k = self._segment(s_arr)
        unit = self._unit[k]
        left = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
        along = s_arr - self._cum[k]
        return self._start[k] + along[:, None] * unit + d_arr[:, None] * left
