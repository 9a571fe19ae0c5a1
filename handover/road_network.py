"""The road network: named road segments, the zones on them, and the movements that join them.

A segment is a ``RoadFrame`` (a centreline polyline and a width); an unbounded one is a frame
that holds everywhere, not a carriageway (the motion frames fitted to traffic of no known
road, ``sim_fleet.traffic.real_roads``). A zone lies on one segment
(``Zone.segment``); a corridor is a network of one segment, ``road``. A junction lists its
turn movements as ``(from zone, to zone)``: a vehicle offered in the first may be taken in
the second, its state carried across frames through the ground plane (``RoadMap.reframe``).

``RoadMap`` is what the engine asks: where a vehicle is (``locate``: its zone, and ``s``,
``d`` in that zone's segment), which zones' offers an entry may take (``accepts``), and a
sample's road coordinates in another zone's frame. With one segment every answer is the one
the single road frame gave: the zone rule is ``ZoneSet``'s, unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from handover.road import RoadFrame
from handover.zones import DEFAULT_SEGMENT, ID_PATTERN, ZoneSet, shown


def _check_id(value: object, what: str) -> None:
    if not isinstance(value, str) or not ID_PATTERN.fullmatch(value):
        raise ValueError(f"{what} must match {ID_PATTERN.pattern}, got {shown(value)}")


@dataclass(frozen=True)
class Junction:
    """A junction: the turn movements ``(from zone, to zone)`` a vehicle may make through it."""

    id: str
    movements: tuple[tuple[str, str], ...]

    def __post_init__(self) -> None:
        _check_id(self.id, "junction id")
        if isinstance(self.movements, str):
            raise ValueError(f"junction {self.id!r} movements must be a list of zone pairs")
        movements = tuple(tuple(m) if isinstance(m, (list, tuple)) else m
                          for m in self.movements)
        if not movements:
            raise ValueError(f"junction {self.id!r} has no movements: a junction joins at "
                             f"least one zone to another")
        for i, m in enumerate(movements):
            if not (isinstance(m, tuple) and len(m) == 2):
                raise ValueError(f"junction {self.id!r} movement {i} must be a pair "
                                 f"[from zone, to zone], got {shown(m)}")
            for zone_id in m:
                _check_id(zone_id, f"junction {self.id!r} movement {i} zone")
            if m[0] == m[1]:
                raise ValueError(f"junction {self.id!r} movement {i} joins zone {m[0]!r} "
                                 f"to itself")
        object.__setattr__(self, "movements", movements)


@dataclass(frozen=True, eq=False)
class RoadNetwork:
    """Road segments by id, the junctions between their zones, and the segments that are
    frames without edges (``unbounded``: every point lies on them)."""

    segments: Mapping[str, RoadFrame]
    junctions: tuple[Junction, ...] = ()
    unbounded: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        segments = dict(self.segments)
        if not segments:
            raise ValueError("a road network needs at least one road segment")
        for segment_id, frame in segments.items():
            _check_id(segment_id, "road id")
            if not isinstance(frame, RoadFrame):
                raise ValueError(f"road {segment_id!r} must be a RoadFrame")
        junctions = tuple(self.junctions)
        seen: set[str] = set()
        for junction in junctions:
            if not isinstance(junction, Junction):
                raise ValueError(f"junctions must be Junction, got {type(junction).__name__}")
            if junction.id in seen:
                raise ValueError(f"duplicate junction id {junction.id!r}")
            seen.add(junction.id)
        unknown = sorted(set(self.unbounded) - set(segments))
        if unknown:
            raise ValueError(f"unbounded road(s) {', '.join(map(repr, unknown))} are not roads")
        object.__setattr__(self, "unbounded", frozenset(self.unbounded))
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "junctions", junctions)

    @classmethod
    def corridor(cls, frame: RoadFrame) -> RoadNetwork:
        """The network of one road."""
        return cls({DEFAULT_SEGMENT: frame})

    def frame(self, segment_id: str) -> RoadFrame:
        try:
            return self.segments[segment_id]
        except KeyError:
            raise KeyError(f"unknown road {segment_id!r} (roads: "
                           f"{', '.join(self.segments)})") from None

    @property
    def single(self) -> RoadFrame | None:
        """The road of a one-segment network (a corridor), else ``None``."""
        return next(iter(self.segments.values())) if len(self.segments) == 1 else None


@dataclass(frozen=True)
class Location:
    """Per vehicle: its zone (index into the zone set, -1: none), the segment its ``s`` and
    ``d`` are measured on, and ``y_rel = d / lateral_scale_m`` of that segment."""

    zone: np.ndarray
    segment: np.ndarray
    s: np.ndarray
    d: np.ndarray
    y_rel: np.ndarray


@dataclass(frozen=True, eq=False)
class RoadMap:
    """A road network with its zones, checked against each other."""

    network: RoadNetwork
    zones: ZoneSet
    _segment_ids: tuple[str, ...] = field(init=False, repr=False)
    _frames: tuple[RoadFrame, ...] = field(init=False, repr=False)
    _per_segment: tuple[tuple[np.ndarray, ZoneSet], ...] = field(init=False, repr=False)
    _zone_segment: np.ndarray = field(init=False, repr=False)
    _by_side: np.ndarray = field(init=False, repr=False)  # (roads, 2): zone right, left; -1
    _direction: np.ndarray = field(init=False, repr=False)  # per zone, with -1 (none) last
    _lateral_scales: np.ndarray = field(init=False, repr=False)
    _accepts: dict[str, frozenset[str]] = field(init=False, repr=False)
    _unbounded: frozenset[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        segment_ids = tuple(self.network.segments)
        index = {s: i for i, s in enumerate(segment_ids)}
        for zone in self.zones:
            if zone.segment not in index:
                raise ValueError(f"zone {zone.id!r} lies on unknown road {zone.segment!r} "
                                 f"(roads: {', '.join(segment_ids)})")
        per_segment, by_side = [], []
        for segment_id in segment_ids:
            members = [i for i, z in enumerate(self.zones) if z.segment == segment_id]
            if not members:
                raise ValueError(f"road {segment_id!r} carries no zone: a dangling road "
                                 f"segment (give it a [[zones]] entry or remove it)")
            sub = ZoneSet(tuple(self.zones.zones[i] for i in members),
                          self.zones.lateral_deadband_m, self.zones.cos_min)
            per_segment.append((np.array(members), sub))
            # No heading yet: the side of the road decides, where one zone lies on that side.
            # A zone of either side on a carriageway (a one-way road's) lies on both; on a
            # motion frame, not a road, a vehicle of no heading need not be of its stream.
            either = (0,) if segment_id not in self.network.unbounded else ()
            sides = []
            for side in (-1, 1):  # columns: right, left
                on_side = [i for i in members if self.zones.zones[i].side in (side, *either)]
                sides.append(on_side[0] if len(on_side) == 1 else -1)
            by_side.append(sides)
        accepts = {z.id: {z.id} for z in self.zones}
        for junction in self.network.junctions:
            for i, (source, target) in enumerate(junction.movements):
                for zone_id in (source, target):
                    if zone_id not in self.zones:
                        raise ValueError(f"junction {junction.id!r} movement {i}: unknown zone "
                                         f"{zone_id!r} (zones: {', '.join(self.zones.ids)})")
                accepts[target].add(source)
        set_ = object.__setattr__
        set_(self, "_segment_ids", segment_ids)
        set_(self, "_frames", tuple(self.network.segments.values()))
        set_(self, "_per_segment", tuple(per_segment))
        set_(self, "_zone_segment", np.array([index[z.segment] for z in self.zones]))
        set_(self, "_by_side", np.array(by_side, dtype=np.int64).reshape(-1, 2))
        # Indexed by zone, -1 (no zone) picking the 0 at the end.
        set_(self, "_direction", np.array([z.direction for z in self.zones] + [0]))
        set_(self, "_lateral_scales",
             np.array([f.lateral_scale_m for f in self.network.segments.values()]))
        set_(self, "_accepts", {k: frozenset(v) for k, v in accepts.items()})
        set_(self, "_unbounded", frozenset(index[s] for s in self.network.unbounded))

    def frame_of(self, zone_id: str) -> RoadFrame:
        """The road frame a zone's ``s`` and ``d`` are measured in."""
        return self.network.frame(self.zones.zone(zone_id).segment)

    def accepts(self, zone_id: str | None) -> frozenset[str]:
        """The zones whose offers an entry of ``zone_id`` may take: its own, and those with a
        movement into it; an entry of no zone (its heading unknown) may take any."""
        if zone_id is None or zone_id == "":
            return frozenset(self.zones.ids)
        return self._accepts[zone_id]

    def locate(self, xy: np.ndarray, heading: np.ndarray, trusted: np.ndarray) -> Location:
        """Zone and road coordinates of vehicles at ground ``xy`` ``(M, 2)``.

        A vehicle whose heading is ``trusted`` joins the zone the rule of ``ZoneSet`` gives on
        each segment; of several segments, the one it lies on (least distance off the road),
        then the one best aligned with its heading. Without a trusted heading it joins the
        zone on its side of the nearest segment, where only one lies there (a carriageway's
        zone of either side lies on both; a motion frame's on neither). A vehicle of no
        zone is measured on its nearest segment."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        heading = np.asarray(heading, dtype=float).reshape(-1)
        trusted = np.asarray(trusted, dtype=bool).reshape(-1)
        n, k = len(xy), len(self._frames)
        s, d = np.empty((k, n)), np.empty((k, n))
        zone = np.full((k, n), -1)
        for g, (frame, (members, sub)) in enumerate(zip(self._frames, self._per_segment)):
            s[g], d[g] = frame.to_road(xy)
            local = sub.classify_indices(s[g], d[g], heading, frame)
            zone[g] = np.where(local >= 0, members[np.maximum(local, 0)], -1)
        if k == 1:
            nearest = best = np.zeros(n, dtype=np.int64)
        else:
            off = np.stack([np.zeros(n) if g in self._unbounded else _off_road(f, s[g], d[g])
                            for g, f in enumerate(self._frames)])
            nearest = np.lexsort((np.abs(d), off), axis=0)[0]
            alignment = np.stack([np.cos(heading - f.tangent_heading(np.nan_to_num(s[g])))
                                  for g, f in enumerate(self._frames)])
            alignment = np.where(zone >= 0, alignment * self._direction[zone], -np.inf)
            best = np.lexsort((-alignment, np.where(zone >= 0, off, np.inf)), axis=0)[0]
        columns = np.arange(n)
        chosen = zone[best, columns]
        by_side = self._by_side[nearest, (d[nearest, columns] > 0.0).astype(np.int64)]
        chosen = np.where(trusted, chosen, by_side)
        segment = np.where(trusted & (chosen >= 0), best, nearest)
        s_out, d_out = s[segment, columns], d[segment, columns]
        return Location(chosen, segment, s_out, d_out, d_out / self._lateral_scales[segment])

    def frame(self, segment: int) -> RoadFrame:
        """The road frame of segment index ``segment`` (``Location.segment``)."""
        return self._frames[segment]

    def is_motion_frame(self, segment: int) -> bool:
        """Whether segment index ``segment`` is unbounded: a frame, not a carriageway."""
        return segment in self._unbounded

    def segment_index(self, zone_id: str) -> int:
        return int(self._zone_segment[self.zones._index[zone_id]])

    def zone_on_side(self, segment: int, d: float) -> str | None:
        """The zone a vehicle of no trusted heading joins at lateral ``d`` (m) of
        ``segment`` (``locate``): the one on that side, where only one lies there."""
        index = int(self._by_side[segment, int(d > 0.0)])
        return None if index < 0 else self.zones.ids[index]

    def in_zone_frame(self, zone_id: str, segment: int, s: float, y_rel: float
                      ) -> tuple[float, float]:
        """One point's ``(s, y_rel)``, measured on ``segment``, in the frame of the road
        of ``zone_id`` (as given where that is the same road)."""
        target = self.segment_index(zone_id)
        if target == segment:
            return s, y_rel
        (s_new,), (y_new,) = self.reframe([segment], [s], [y_rel], target)
        return float(s_new), float(y_new)

    def reframe(self, from_segment: np.ndarray, s: np.ndarray, y_rel: np.ndarray,
                to_segment: int) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates ``(s, y_rel)`` measured on segments ``from_segment`` (per point),
        in the frame of segment ``to_segment``: through the ground plane."""
        from_segment = np.asarray(from_segment).reshape(-1)
        s, y_rel = np.asarray(s, dtype=float).copy(), np.asarray(y_rel, dtype=float).copy()
        target = self._frames[to_segment]
        for g in np.unique(from_segment).tolist():
            if g == to_segment:
                continue
            rows = from_segment == g
            source = self._frames[g]
            ground = source.to_ground(s[rows], y_rel[rows] * source.lateral_scale_m)
            s_new, d_new = target.to_road(ground)
            s[rows], y_rel[rows] = s_new, d_new / target.lateral_scale_m
        return s, y_rel


def _off_road(frame: RoadFrame, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """How far (m) points lie outside a segment: beyond its width or past its ends."""
    beyond_end = np.maximum(np.maximum(-s, s - frame.length_m), 0.0)
    # The full width either side: a one-way road's lanes all lie on one side (d < 0).
    return np.hypot(beyond_end, np.maximum(np.abs(d) - frame.width_m, 0.0))
