"""Directional zones: which traffic stream a vehicle belongs to.

This generalises the paper's ``y < Y_split`` split of opposing traffic. A zone is one side
of a road segment's centreline (``side``: +1 left, -1 right, the sign of ``d``; 0 either
side) travelled in one direction (``direction``: +1 towards increasing ``s``, -1 towards
decreasing ``s``). The rule below is per segment (``handover.road_network.RoadMap`` chooses
among segments).

A vehicle at ``(s, d)`` with heading ``h`` belongs to the zone whose side is ``sign(d)``
and whose direction agrees with its heading: ``cos(h - tangent_heading(s)) * direction >
cos_min``. Within ``lateral_deadband_m`` of the centreline the side is decided by heading
alone (a vehicle there joins the zone travelling its way; if both sides have such a zone,
the sign of ``d`` breaks the tie, and ``d == 0`` gives no zone). Everything else — wrong
side beyond the deadband, heading across the road, non-finite inputs — gives no zone
(``None``). Because ``cos_min >= 0``, a zone never holds vehicles heading opposite ways.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from handover.road import RoadFrame

def shown(value: object, limit: int = 80) -> str:
    """``repr(value)``, cut: a bad value may be kilobytes long, a message needs its start."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


# At most 64 characters: ids go on the wire, whose codec allows no more (MAX_ID_CHARS).
ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")

# Rounding slack on the cosine gate: cos(+-90 deg) evaluates to ~6e-17, not 0, so without it
# a heading exactly across the road and its reverse would both pass cos_min = 0.
_COS_SLACK = 1e-9


DEFAULT_SEGMENT = "road"  # the road segment of a corridor (the swarm file's one [road])


def _check_sign(name: str, value: object, what: str, allowed: tuple[int, ...]) -> None:
    if isinstance(value, bool) or value not in allowed:
        words = " or ".join(f"{v:+d}" if v else "0" for v in allowed)
        raise ValueError(f"zone {what} must be {words}, got {name}={value!r}")


@dataclass(frozen=True)
class Zone:
    """One traffic stream on road segment ``segment``: a side of its centreline (+1 left /
    -1 right / 0 either) and a direction (+1 towards increasing ``s`` / -1 towards
    decreasing ``s``)."""

    id: str
    side: int
    direction: int
    segment: str = DEFAULT_SEGMENT

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not ID_PATTERN.fullmatch(self.id):
            raise ValueError(
                f"zone id must match {ID_PATTERN.pattern} (letters, digits, '_', '.', '-'), "
                f"got {shown(self.id)}"
            )
        _check_sign("side", self.side, f"{self.id!r} side", (-1, 0, 1))
        _check_sign("direction", self.direction, f"{self.id!r} direction", (-1, 1))
        if not isinstance(self.segment, str) or not ID_PATTERN.fullmatch(self.segment):
            raise ValueError(f"zone {self.id!r} road must match {ID_PATTERN.pattern}, "
                             f"got {shown(self.segment)}")


@dataclass(frozen=True, eq=False)
class ZoneSet:
    """The zones of a swarm and the rule that classifies vehicles into them.

    ``lateral_deadband_m``: half-width (m) of the band around the centreline where the
    side is decided by heading. ``cos_min``: the cosine of the heading relative to the
    road tangent, times the zone's direction, must exceed it (0 means within 90 degrees);
    in ``[0, 1)`` so that opposing streams never share a zone.
    """

    zones: tuple[Zone, ...]
    lateral_deadband_m: float = 1.0
    cos_min: float = 0.0
    _index: dict[str, int] = field(init=False, repr=False)
    _side: np.ndarray = field(init=False, repr=False)
    _direction: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        zones = tuple(self.zones)
        if not zones:
            raise ValueError("a zone set needs at least one zone")
        index: dict[str, int] = {}
        streams: dict[tuple[str, int, int], str] = {}
        for i, zone in enumerate(zones):
            if not isinstance(zone, Zone):
                raise TypeError(f"zones[{i}] must be a Zone, got {type(zone).__name__}")
            if zone.id in index:
                raise ValueError(f"duplicate zone id {zone.id!r}")
            # A zone of either side (0) is the same stream as one of a side, same direction.
            sides = (-1, 0, 1) if zone.side == 0 else (zone.side, 0)
            for side in sides:
                other = streams.get((zone.segment, side, zone.direction))
                if other is not None:
                    raise ValueError(
                        f"zones {other!r} and {zone.id!r} are the same stream (road "
                        f"{zone.segment!r}, direction={zone.direction}, sides "
                        f"{side} and {zone.side})"
                    )
            index[zone.id] = i
            streams[(zone.segment, zone.side, zone.direction)] = zone.id
        if not _is_number(self.lateral_deadband_m) or self.lateral_deadband_m < 0.0:
            raise ValueError(
                f"lateral_deadband_m must be a finite number >= 0, got {self.lateral_deadband_m!r}"
            )
        if not _is_number(self.cos_min) or not 0.0 <= self.cos_min < 1.0:
            raise ValueError(f"cos_min must be in [0, 1), got {self.cos_min!r}")
        set_ = object.__setattr__
        set_(self, "zones", zones)
        set_(self, "lateral_deadband_m", float(self.lateral_deadband_m))
        set_(self, "cos_min", float(self.cos_min))
        set_(self, "_index", index)
        set_(self, "_side", np.array([z.side for z in zones]))
        set_(self, "_direction", np.array([z.direction for z in zones]))

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(z.id for z in self.zones)

    def __iter__(self) -> Iterator[Zone]:
        return iter(self.zones)

    def __len__(self) -> int:
        return len(self.zones)

    def __contains__(self, zone_id: object) -> bool:
        return zone_id in self._index

    def zone(self, zone_id: str) -> Zone:
        """The zone with this id (``KeyError`` naming it if unknown)."""
        try:
            return self.zones[self._index[zone_id]]
        except KeyError:
            raise KeyError(f"unknown zone {zone_id!r} (known: {', '.join(self.ids)})") from None

    def direction_of(self, zone_id: str) -> int:
        """+1 if the zone travels towards increasing ``s``, -1 otherwise."""
        return self.zone(zone_id).direction

    def side_of(self, zone_id: str) -> int:
        """+1 if the zone lies left of the centreline (``d > 0``), -1 if right, 0 either."""
        return self.zone(zone_id).side

    def classify(self, s: float, d: float, heading: float, road: RoadFrame) -> str | None:
        """Zone id of one vehicle at ``(s, d)`` (m) with ``heading`` (rad), or ``None``.

        The same rule as ``classify_indices``, in plain Python for per-vehicle calls.
        """
        if not (math.isfinite(s) and math.isfinite(d) and math.isfinite(heading)):
            return None
        along = math.cos(heading - road.tangent_heading(float(s)))
        gate = self.cos_min + _COS_SLACK
        matches = [z for z in self.zones if along * z.direction > gate]
        if abs(d) <= self.lateral_deadband_m and len(matches) == 1:
            return matches[0].id
        side = 1 if d > 0.0 else -1 if d < 0.0 else 0
        return next((z.id for z in matches if z.side in (side, 0) and side), None)

    def classify_many(
        self,
        s: Iterable[float] | np.ndarray,
        d: Iterable[float] | np.ndarray,
        heading: Iterable[float] | np.ndarray,
        road: RoadFrame,
    ) -> list[str | None]:
        """Zone ids (or ``None``) of vehicles given as equal-length arrays."""
        ids = self.ids
        return [ids[i] if i >= 0 else None for i in self.classify_indices(s, d, heading, road)]

    def classify_indices(
        self,
        s: Iterable[float] | np.ndarray,
        d: Iterable[float] | np.ndarray,
        heading: Iterable[float] | np.ndarray,
        road: RoadFrame,
    ) -> np.ndarray:
        """Index into ``zones`` of each vehicle, -1 where it belongs to no zone."""
        s_arr, d_arr, h_arr = (np.asarray(v, dtype=float).reshape(-1) for v in (s, d, heading))
        if not len(s_arr) == len(d_arr) == len(h_arr):
            raise ValueError(
                f"s, d and heading must have equal lengths, got {len(s_arr)}, {len(d_arr)}, "
                f"{len(h_arr)}"
            )
        finite = np.isfinite(s_arr) & np.isfinite(d_arr) & np.isfinite(h_arr)
        tangent = np.asarray(road.tangent_heading(np.where(finite, s_arr, 0.0)))
        along = np.cos(h_arr - tangent)  # > 0: towards increasing s
        gate = self.cos_min + _COS_SLACK
        direction_ok = along[:, None] * self._direction[None, :] > gate  # (M, Z)
        sign = np.sign(d_arr)[:, None]
        side_ok = (sign == self._side[None, :]) | ((self._side[None, :] == 0) & (sign != 0))
        in_band = np.abs(d_arr) <= self.lateral_deadband_m
        by_heading = direction_ok.sum(axis=1) == 1
        ok = np.where((in_band & by_heading)[:, None], direction_ok, direction_ok & side_ok)
        ok &= finite[:, None]
        # Streams are unique per (side, direction), so at most one zone is left per vehicle.
        return np.where(ok.any(axis=1), np.argmax(ok, axis=1), -1)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
