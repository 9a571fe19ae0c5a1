"""A drone's own yaw and lateral error, read from the traffic on its roads: no neighbour needed.

A compass bias turns everything a drone projects about the drone: every vehicle's measured
heading is the true one plus the bias, and vehicles drive along their road, so the median of
the measured headings against the road's direction of travel is the drone's yaw error. A GNSS
bias shifts everything: on a two-way road the two opposing streams straddle the centreline,
so the point halfway between their inner edges (each stream's lane nearest the other) is
where the drone puts the centreline, and its offset the drone's own lateral error there
(after the yaw is taken out, the same all along the footprint).

Both are estimated from this drone's own observations of the last ``WINDOW_S`` at fixed data
times (every ``ESTIMATE_EVERY_S``), so the same frames give the same correction in the fleet
and in process, and from the first vehicles on, before any neighbour's offer arrives. Each
observation is then moved by them before anything else sees it: its zone (a side of the
road), its offers, its entry. Without evidence, nothing is moved: the yaw needs
``MIN_VEHICLES`` moving vehicles within ``MAX_HEADING_OFF_RAD`` of their road's direction;
the lateral offset a road with one zone on each side going opposite ways (never a one-way
road, a motion frame or a zone of either side), ``MIN_VEHICLES`` on each side, and a gap
between the streams that looks like two lanes' half-widths, not a median or an empty lane
(``MIN_GAP_M`` to ``MAX_GAP_M``). A correction under its deadband (the estimate's own noise)
is left alone, so exact poses give the decisions they gave before. The along-road part of a
GNSS bias is not visible from the road itself; the neighbours' alignment
(``handover.alignment``) measures it, and what is left across the road.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from handover.messages import MAX_SPEED_MPS
from handover.road_network import RoadMap

if TYPE_CHECKING:  # the engine imports this module
    from handover.matching import Entry
    from handover.pending_entry import PendingEntry
    from handover.records import Observation

WINDOW_S = 120.0  # observations kept for the estimates (the GNSS bias wanders over minutes)
SAMPLE_EVERY_S = 0.5  # one sample per track and half data second: a queue does not outvote a road
ESTIMATE_EVERY_S = 2.0
# From one sample step after its first sample to its next regular estimate a drone also
# estimates every sample step (the vehicles in view when it starts are handed over before
# a 2 s estimate would come), with deadbands this many times wider: a few vehicles' first
# headings are noisy (exact poses gave up to 0.4 degrees there).
FIRST_ESTIMATES_EVERY_S = SAMPLE_EVERY_S
FIRST_ESTIMATES_DEADBAND = 4.0
MIN_DISPLACEMENT_M = 3.0  # an early estimate's heading: over a way this long
MAX_SAMPLES = 20_000  # bounded state: the oldest go first
CORRECTIONS_KEPT = 512  # past corrections kept for entries measured then (over 15 min)
Sample = tuple[float, int, float, float, float]  # t, local id, x, y, heading as measured
# Distinct vehicles behind an estimate (per stream for the lateral one): one odd one is outvoted.
MIN_VEHICLES = 3
MAX_HEADING_OFF_RAD = math.radians(15.0)  # a heading further off: turning, not following
LANE_M = 0.75  # two vehicles' median lateral positions this close: the same lane
# The gap between the two inner edges: two half lanes (3.5 m lanes give 2.5-3.5 m, the
# noise of the positions taken off); wider is a median strip or an empty inner lane, whose
# middle is no centreline; narrower, streams that overlap.
MIN_GAP_M = 1.0
MAX_GAP_M = 5.0
YAW_DEADBAND_RAD = math.radians(0.3)  # 0.5 m at 100 m from the drone
LATERAL_DEADBAND_M = 0.5
# An entry's heading further than this off its zone's direction of travel contradicts its
# zone, which its position decided: on a drone whose compass is off, it is the noise
# (``RoadCalibration.entry_heading``).
ZONE_HEADING_MAX_OFF_RAD = math.radians(45.0)


@dataclass(frozen=True)
class PoseCorrection:
    """What to take out of this drone's ground positions: ``yaw`` (rad, measured minus true)
    about ``pivot``, then per road segment index the lateral offset (m, measured minus true)."""

    yaw: float
    pivot: tuple[float, float]
    lateral: dict[int, float]

    @property
    def moves(self) -> bool:
        return self.yaw != 0.0 or bool(self.lateral)


def two_way_segments(roads: RoadMap) -> dict[int, int]:
    """Segment index -> the direction of its right-hand zone, for each road segment with one
    zone on each side of the centreline going opposite ways."""
    out = {}
    for g in range(len(roads.network.segments)):
        if roads.is_motion_frame(g):
            continue
        zones = [z for z in roads.zones if roads.segment_index(z.id) == g]
        right = [z for z in zones if z.side == -1]
        left = [z for z in zones if z.side == 1]
        if (len(right) == len(left) == 1 and not any(z.side == 0 for z in zones)
                and right[0].direction == -left[0].direction):
            out[g] = right[0].direction
    return out


def _along_road(roads: RoadMap, xy: np.ndarray, heading: np.ndarray):
    """Where each point lies (``Location``), its heading off its road's direction of travel
    (rad, either way along the road), and whether it travels towards increasing ``s``."""
    where = roads.locate(xy, heading, np.ones(len(xy), dtype=bool))
    tangent = np.empty(len(xy))
    for g in np.unique(where.segment).tolist():
        rows = where.segment == g
        tangent[rows] = roads.frame(g).tangent_heading(where.s[rows])
    off = np.angle(np.exp(1j * (heading - tangent)))
    forward = np.abs(off) <= math.pi / 2
    off = np.where(forward, off, np.angle(np.exp(1j * (off - math.pi))))
    return where, off, forward


def rotate(xy: np.ndarray, heading: np.ndarray, angle: float,
           pivot: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Points and headings turned by ``angle`` (rad, anticlockwise) about ``pivot``."""
    if angle == 0.0:
        return xy, heading
    c, s = math.cos(angle), math.sin(angle)
    rel = xy - np.asarray(pivot)
    turned = np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]])
    return turned + np.asarray(pivot), heading + angle


def estimate_correction(roads: RoadMap, pivot: tuple[float, float], vehicle: np.ndarray,
                        xy: np.ndarray, heading: np.ndarray,
                        two_way: dict[int, int], deadband: float = 1.0) -> PoseCorrection:
    """The correction of moving vehicles' samples (``vehicle`` ids, ground ``xy``, measured
    ``heading``): the median heading off the road, then each two-way road's centreline as
    its two streams put it; each part zero without enough evidence or under its deadband
    (``deadband`` times the usual one)."""
    if len(np.unique(vehicle)) < MIN_VEHICLES:  # evidence for neither part: spare the work
        return PoseCorrection(0.0, pivot, {})
    yaw = 0.0
    if len(xy):
        where, off, _ = _along_road(roads, xy, heading)
        along = (np.abs(off) <= MAX_HEADING_OFF_RAD) & ~np.isin(
            where.segment, [g for g in range(len(roads.network.segments))
                            if roads.is_motion_frame(g)])
        if len(np.unique(vehicle[along])) >= MIN_VEHICLES:
            median = float(np.median(off[along]))
            yaw = median if abs(median) >= deadband * YAW_DEADBAND_RAD else 0.0
    lateral = {}
    if two_way and len(xy):
        xy, heading = rotate(xy, heading, -yaw, pivot)
        where, off, forward = _along_road(roads, xy, heading)
        for g, right_direction in two_way.items():
            on = (where.segment == g) & (np.abs(off) <= MAX_HEADING_OFF_RAD)
            right, left = _lanes(vehicle[on], where.d[on], forward[on] == (right_direction > 0))
            if min(len(right), len(left)) < MIN_VEHICLES:
                continue
            inner_right, inner_left = _inner_lane(right, 1.0), _inner_lane(left, -1.0)
            centre = (inner_left + inner_right) / 2.0
            if MIN_GAP_M <= inner_left - inner_right <= MAX_GAP_M \
                    and abs(centre) >= deadband * LATERAL_DEADBAND_M:
                lateral[g] = centre
    return PoseCorrection(yaw, pivot, lateral)


def _lanes(vehicle: np.ndarray, d: np.ndarray,
           right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's median lateral position, for the right-hand and the left-hand stream
    (in vehicle order): a vehicle of one sample, or whose samples go both ways, counts in
    neither."""
    groups = VehicleGroups(vehicle)
    medians = groups.medians(d)
    rights = np.bincount(groups.index, weights=right, minlength=len(groups.counts))
    enough = groups.counts >= 2
    return medians[enough & (rights == groups.counts)], medians[enough & (rights == 0)]


class VehicleGroups:
    """Sample rows grouped by vehicle, in vehicle order: what a loop over ``np.unique`` with
    a mask per vehicle did, in a few array passes (a 120 s window holds thousands of rows)."""

    def __init__(self, vehicle: np.ndarray) -> None:
        self.ids, self.index, self.counts = np.unique(vehicle, return_inverse=True,
                                                      return_counts=True)
        self.starts = np.cumsum(self.counts) - self.counts

    def medians(self, values: np.ndarray) -> np.ndarray:
        """Each vehicle's median of ``values``, as ``np.median`` gives it."""
        ordered = values[np.lexsort((values, self.index))]
        low = ordered[self.starts + (self.counts - 1) // 2]
        high = ordered[self.starts + self.counts // 2]
        return np.where(self.counts % 2 == 1, low, (low + high) / 2.0)


def _inner_lane(medians: np.ndarray, inward: float) -> float:
    """The lane of a stream nearest the other, which lies towards ``inward`` (+1: greater
    ``d``): the median furthest that way that another vehicle's shares within ``LANE_M``
    (one vehicle off its lane, or wrongly headed, does not move it); the stream's median if
    none does."""
    for m in np.sort(medians)[::-1] if inward > 0 else np.sort(medians):
        if (np.abs(medians - m) <= LANE_M).sum() >= 2:
            return float(m)
    return float(np.median(medians))


def apply(roads: RoadMap, correction: PoseCorrection,
          observations: list[Observation], trusted: np.ndarray) -> list[Observation]:
    """``observations`` with the correction taken out of their positions and headings."""
    if not correction.moves or not observations:
        return observations
    xy, heading = corrected_points(
        roads, correction, np.array([[o.x, o.y] for o in observations], dtype=float),
        np.array([o.heading for o in observations], dtype=float), trusted)
    return [o.moved(x, y, h) for o, (x, y), h in zip(observations, xy.tolist(), heading.tolist())]


def corrected_points(roads: RoadMap, correction: PoseCorrection, xy: np.ndarray,
                     heading: np.ndarray, trusted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground points ``(M, 2)`` and headings with the correction taken out (``apply``)."""
    xy, heading = rotate(xy, heading, -correction.yaw, correction.pivot)
    if correction.lateral:
        xy = xy.copy()
        where = roads.locate(xy, heading, trusted)
        for g, offset in correction.lateral.items():
            rows = where.segment == g
            if rows.any():
                xy[rows] = roads.frame(g).to_ground(where.s[rows], where.d[rows] - offset)
    return xy, heading


class RoadCalibration:
    """One drone's running correction: samples its moving tracks, re-estimates at fixed data
    times, moves every observation."""

    def __init__(self, roads: RoadMap, pivot: tuple[float, float],
                 heading_min_speed_mps: float, restored: Sequence[Sample] = ()) -> None:
        """``restored``: the samples of this drone's previous run (a restarted agent's
        journal, ``take_new_samples``): its first estimate is then made on them and the new
        ones, not on the first frames alone, where every track is young and its heading noise
        (the first estimate after a restart read 1.4-1.8 degrees of yaw off exact poses)."""
        self._roads = roads
        self._pivot = pivot
        self._min_speed = heading_min_speed_mps
        self._two_way = two_way_segments(roads)
        self._samples: deque[Sample] = deque(restored, maxlen=MAX_SAMPLES)
        self._sampled: dict[int, int] = {}  # local id -> the data second of its last sample
        self._new: list[Sample] = []  # samples since the last ``take_new_samples``
        self._estimated_k: int | None = None
        self._early_k: int | None = None
        # Restored samples are history: no early estimates on the first frames after them.
        self._first_sample_t: float | None = self._samples[0][0] if self._samples else None
        self.correction = PoseCorrection(0.0, pivot, {})
        # (data time, the correction from then on), from this run's first frame on
        self._history: deque[tuple[float, PoseCorrection]] = deque(maxlen=CORRECTIONS_KEPT)
        self.moved_at = -math.inf  # data time the correction last moved past a deadband
        self.moved_by = (self.correction, self.correction)  # the correction before and after
        self._moved_from = self.correction

    def correct(self, observations: list[Observation], now: float) -> list[Observation]:
        """Record ``observations`` (as measured) and return them corrected."""
        if not self._history:  # this run's first frame
            self._history.append((now, self.correction))
        trusted = np.array([o.heading_known and self._min_speed <= o.speed <= MAX_SPEED_MPS
                            for o in observations], dtype=bool)
        second = math.floor(now / SAMPLE_EVERY_S)
        for o, ok in zip(observations, trusted.tolist()):
            if ok and self._sampled.get(o.local_id) != second:
                self._sampled[o.local_id] = second
                sample = (now, o.local_id, o.x, o.y, o.heading)
                self._samples.append(sample)
                self._new.append(sample)
                if self._first_sample_t is None:
                    self._first_sample_t = now
        k, early = math.floor(now / ESTIMATE_EVERY_S), math.floor(now / FIRST_ESTIMATES_EVERY_S)
        first = self._first_sample_t
        if k != self._estimated_k:
            self._estimated_k, self._early_k = k, early
            self._estimate(now)
        elif (first is not None and now >= first + FIRST_ESTIMATES_EVERY_S
              and k == math.floor(first / ESTIMATE_EVERY_S) and early != self._early_k):
            self._early_k = early  # before the first regular estimate with samples
            self._estimate(now, early=True)
        return apply(self._roads, self.correction, observations, trusted)

    def correction_at(self, t: float) -> PoseCorrection | None:
        """The correction this run took out of the frame at data time ``t`` (None before its
        first frame, or older than the corrections kept)."""
        if not self._history or t < self._history[0][0]:
            return None
        return next(c for since, c in reversed(self._history) if since <= t)

    def take_new_samples(self) -> list[Sample]:
        """The samples taken since the last call, oldest first (what a journal keeps)."""
        new, self._new = self._new, []
        return new

    def entry_heading(self, entry: PendingEntry) -> float | None:
        """The heading of ``entry``, or None (the direction gate left to the zone, as for a
        heading never estimated) where it contradicts the entry's zone on a drone whose
        roads show its compass off by more than the early estimates' deadband: a compass
        that is off also jitters, and the first frames of a crawling vehicle then read 3-13
        m/s, any way. With exact poses no drone's compass reads off that far, and entries
        keep their headings."""
        roads, zone, segment, s, heading = (self._roads, entry.zone, entry.segment, entry.s,
                                            entry.heading)
        if (heading is None or not zone or abs(self.correction.yaw)
                < FIRST_ESTIMATES_DEADBAND * YAW_DEADBAND_RAD
                or roads.segment_index(zone) != segment or roads.is_motion_frame(segment)):
            return heading
        direction = roads.zones.direction_of(zone)
        travel = roads.frame(segment).tangent_heading(s) + (0.0 if direction > 0 else math.pi)
        fits = math.cos(heading - travel) >= math.cos(ZONE_HEADING_MAX_OFF_RAD)
        return heading if fits else None

    def _estimate(self, now: float, early: bool = False) -> None:
        while self._samples and self._samples[0][0] < now - WINDOW_S:
            self._samples.popleft()
        oldest = math.floor((now - WINDOW_S) / SAMPLE_EVERY_S)
        self._sampled = {i: s for i, s in self._sampled.items() if s >= oldest}
        rows = np.array(self._samples, dtype=float).reshape(-1, 5)
        if early:
            rows = _displacement_headings(rows)
        before = self.correction
        self.correction = estimate_correction(self._roads, self._pivot, rows[:, 1], rows[:, 2:4],
                                              rows[:, 4], self._two_way,
                                              FIRST_ESTIMATES_DEADBAND if early else 1.0)
        if self.correction != before:
            self._history.append((now, self.correction))
        if moved(self._moved_from, self.correction):
            self.moved_at, self._moved_from = now, self.correction
            self.moved_by = before, self.correction


def _displacement_headings(rows: np.ndarray) -> np.ndarray:
    """Sample ``rows`` (t, vehicle, x, y, heading) of the vehicles sampled twice, each
    heading that of its vehicle's way from its first sample to its last, when it went
    ``MIN_DISPLACEMENT_M``: a track's first frames' own headings are noise (with exact poses
    a queue's gave 1.5 degrees of yaw at 0.6 s). Rows come out grouped by vehicle."""
    rows = rows[np.argsort(rows[:, 1], kind="stable")]  # each vehicle's rows in time order
    groups = VehicleGroups(rows[:, 1])
    way = (rows[groups.starts + groups.counts - 1, 2:4] - rows[groups.starts, 2:4]).tolist()
    # math's, not numpy's: the two differ in the last bit, and a heading moves the estimate.
    went = (groups.counts >= 2) & np.array([math.hypot(dx, dy) >= MIN_DISPLACEMENT_M
                                            for dx, dy in way], dtype=bool)
    kept = went[groups.index]
    heading = np.array([math.atan2(dy, dx) for dx, dy in way])[groups.index]
    return np.column_stack([rows[kept, :4], heading[kept]])


def recorrected(roads: RoadMap, before: PoseCorrection, after: PoseCorrection,
                xy: np.ndarray) -> np.ndarray:
    """Ground points ``(M, 2)`` that ``before`` corrected, as ``after`` corrects the same
    measurements: ``before`` undone (its lateral offsets added back, its yaw turned back),
    then ``after`` applied."""
    xy = np.array(xy, dtype=float).reshape(-1, 2)
    heading = np.zeros(len(xy))
    untrusted = np.zeros(len(xy), dtype=bool)
    if before.lateral:
        where = roads.locate(xy, heading, untrusted)
        for g, offset in before.lateral.items():
            rows = where.segment == g
            if rows.any():
                xy[rows] = roads.frame(g).to_ground(where.s[rows], where.d[rows] + offset)
    measured, _ = rotate(xy, heading, before.yaw, before.pivot)
    return corrected_points(roads, after, measured, heading, untrusted)[0]


def recorrected_entry(roads: RoadMap, before: PoseCorrection, after: PoseCorrection,
                      entry: Entry) -> Entry:
    """``entry`` (on a road, measured with ``before`` taken out) as ``after`` takes it out:
    an entry measured before its drone's correction had evidence, decided after."""
    if before == after:
        return entry
    frame = roads.frame(entry.segment)
    scale = frame.lateral_scale_m
    xy = frame.to_ground(np.array([entry.s]), np.array([entry.y_rel * scale]))
    (s,), (d,) = frame.to_road(recorrected(roads, before, after, xy))
    heading = None if entry.heading is None else entry.heading + before.yaw - after.yaw
    return replace(entry, s=float(s), y_rel=float(d) / scale, heading=heading)


def moved(before: PoseCorrection, after: PoseCorrection) -> bool:
    """Whether ``after`` moves positions by more than a deadband from where ``before`` did."""
    return abs(after.yaw - before.yaw) >= YAW_DEADBAND_RAD or any(
        abs(after.lateral.get(g, 0.0) - before.lateral.get(g, 0.0)) >= LATERAL_DEADBAND_M
        for g in {*before.lateral, *after.lateral})
