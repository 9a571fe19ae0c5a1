"""Online alignment of each upstream neighbour's ground plane with this drone's own, on any
road shape.

``handover/alignment.py`` estimates a neighbour's relative bias in one road's ``(s, d)``
frame; a road map's every directed edge is its own short segment, and a motion frame (traffic
of any shape) has no road at all. Here the same evidence, pairs of an upstream's offer sample
and this drone's own observation at the same time in their overlap, is read in ground
coordinates. To first order the two drones' pose errors differ by a rigid transform of the
ground plane: a shift from the two GNSS biases, a turn from the two compass biases (about the
drones: in the overlap, a turn and a further shift), a small scale from the barometers, which
is not estimated (``_refined`` says why). The transform most pairs agree on (counted in
distinct offered vehicles, as the road-frame version counts them: pairs of different vehicles
scatter, those of one vehicle agree) is found over a grid of angles, refined by least
squares on its inliers, and moves the upstream's offer samples into this drone's frame before
an entry is costed against them.

Determinism: the estimate a decision uses is a function of data time only. Pairs are learnt
in quanta of ``REESTIMATE_S`` of data: at quantum ``q`` the samples that count for a horizon
``q`` (taken by then and published before the watermark passed it, as
``InboundOffer.samples_until``) join, once the upstream is complete up to ``q``; a decision at
horizon ``h`` uses the estimate of the last quantum not after ``h``. What arrived within a
watermark, and in what order, does not matter.
"""

from __future__ import annotations

import bisect
import math
import zlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import shapely

from handover.alignment import (
    DEADBAND_M,
    FOLLOW_M,
    LOCK_VEHICLES,
    MAX_PAIRS,
    MIN_INLIERS,
    PAIR_DT_S,
    REESTIMATE_S,
    SAME_WAY_COS,
    WINDOW_S,
)
from handover.offer_table import HEADING, S, Y_REL, OfferTable, SampleGroups
from handover.own_sightings import OwnSightings
from handover.road_network import RoadMap

if TYPE_CHECKING:  # the engine imports this module
    from handover.records import Observation
    from handover.messages import Offer
    from handover.offers import UpstreamView

# Two GNSS biases (1.5 m RMS each) and two compass biases (3 degrees each, turning points up
# to 100 m from the drones) stay within this radius; a queue's gap is far inside it, which is
# why pairs are voted on, not averaged.
PAIR_RADIUS_M = 15.0
INLIER_M = 1.0  # pairs this close to the transform are the same vehicle
# Relative turns looked for (two compasses): 2 degrees apart, a pair 25 m from the overlap's
# centre is at most 0.45 m off its nearest angle, inside INLIER_M.
ANGLES = np.deg2rad(np.arange(-8.0, 8.5, 2.0))
MIN_SPREAD_M = 5.0  # a turn needs inliers spread over the overlap
# A turn smaller than this is none: exact poses give estimates up to 0.4 degrees (boxes,
# ground sampling), which 50 m out would move a sample past DEADBAND_M.
ANGLE_DEADBAND = math.radians(0.5)
HISTORY_S = WINDOW_S + 60.0  # own observations kept while pairs are still learnt
# In the plane two pairs of different vehicles agree by chance more often than along one
# road: a vehicle counts only with ``MIN_INLIERS`` pairs of its own that agree (at different
# times), and an estimate needs two such vehicles (with one pair each, exact poses got an
# 11 m estimate from two strangers; a queue's gap still wins at times, docs/poses.md).
MIN_VEHICLES = 2


@dataclass(frozen=True)
class GroundTransform:
    """Own ground point of an upstream's ``p``: ``centre + R(angle) (p - centre) + shift``."""

    angle: float
    shift: tuple[float, float]
    centre: tuple[float, float]
    inliers: int
    vehicles: int

    def apply(self, xy: np.ndarray) -> np.ndarray:
        rel = np.asarray(xy, dtype=float).reshape(-1, 2) - self.centre
        return _turn(rel, self.angle) + self.centre + self.shift


def _turn(xy: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]], axis=1)


def fit_transform(pairs: np.ndarray, prior: GroundTransform | None = None
                  ) -> GroundTransform | None:
    """The transform of ``pairs`` (rows: t, upstream x, y, own x, y, vehicle code) most
    offered vehicles share: for each angle, the cluster of implied shifts holding pairs of the
    most distinct vehicles (ties go to the smaller angle), or the ``prior`` if given, refined
    on its inliers; None under ``MIN_VEHICLES`` or ``MIN_INLIERS``."""
    if len(pairs) < MIN_INLIERS:
        return None
    up, own = pairs[:, 1:3], pairs[:, 3:5]
    fitted = prior if prior is not None else _voted(pairs)
    if fitted is None:
        return None
    for _ in range(2):  # refine on the pairs near the current transform
        inliers = np.hypot(*(fitted.apply(up) - own).T) <= INLIER_M
        if inliers.sum() < MIN_INLIERS:
            return None
        fitted = _refined(up[inliers], own[inliers], fitted)
    inliers, vehicles = support(pairs, fitted)
    if vehicles < MIN_VEHICLES:
        return None
    return GroundTransform(fitted.angle, fitted.shift, fitted.centre, inliers, vehicles)


def support(pairs: np.ndarray, transform: GroundTransform) -> tuple[int, int]:
    """The pairs within ``INLIER_M`` of ``transform``, and the offered vehicles with
    ``MIN_INLIERS`` of them."""
    near = np.hypot(*(transform.apply(pairs[:, 1:3]) - pairs[:, 3:5]).T) <= INLIER_M
    _, per_vehicle = np.unique(pairs[near, 5], return_counts=True)
    return int(near.sum()), int((per_vehicle >= MIN_INLIERS).sum())


def _voted(pairs: np.ndarray) -> GroundTransform | None:
    """The angle and shift whose cluster of pairs holds the most distinct vehicles."""
    up, own = pairs[:, 1:3], pairs[:, 3:5]
    _, vehicle = np.unique(pairs[:, 5], return_inverse=True)
    one_hot = np.zeros((len(pairs), int(vehicle.max()) + 1), dtype=np.float32)
    one_hot[np.arange(len(pairs)), vehicle] = 1.0
    centre = np.median(own, axis=0)
    best = (0, 0.0, 0)  # score, angle, centre pair
    for angle in sorted(ANGLES.tolist(), key=abs):
        shift = (own - centre - _turn(up - centre, angle)).astype(np.float32)
        near = ((np.abs(shift[:, None, 0] - shift[None, :, 0]) <= INLIER_M)
                & (np.abs(shift[:, None, 1] - shift[None, :, 1]) <= INLIER_M)
                ).astype(np.float32)
        score = ((near @ one_hot) >= MIN_INLIERS).sum(axis=1) * len(pairs) + near.sum(axis=1)
        i = int(np.argmax(score))
        if score[i] > best[0]:
            best = (int(score[i]), angle, i)
    score, angle, i = best
    if score // len(pairs) < MIN_VEHICLES:
        return None
    shift = own[i] - centre - _turn(up[i : i + 1] - centre, angle)[0]
    return GroundTransform(angle, (float(shift[0]), float(shift[1])),
                           (float(centre[0]), float(centre[1])), 0, 0)


def _refined(up: np.ndarray, own: np.ndarray, start: GroundTransform) -> GroundTransform:
    """Least squares on inliers: the angle only where they spread far enough to tell a turn
    from a shift, else the angle found so far. No scale: a barometer's metre is 0.7 % at
    150 m, and with exact poses the fitted scale already strayed up to 0.8 % (noise as large
    as the effect)."""
    centre = np.array(start.centre)
    a, b = up - centre, own - centre
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    angle = start.angle
    if float(np.ptp(b, axis=0).max()) > MIN_SPREAD_M:
        angle = math.atan2(float((a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]).sum()),
                           float((a0 * b0).sum()))
    angle = 0.0 if abs(angle) < ANGLE_DEADBAND else angle
    shift = b.mean(axis=0) - _turn(a.mean(axis=0)[None, :], angle)[0]
    return GroundTransform(angle, (float(shift[0]), float(shift[1])), start.centre, 0, 0)


class GroundAlignment:
    """The relative transform of one upstream neighbour, from its offer samples and this
    drone's own observations at the same times, learnt in quanta of data time."""

    def __init__(self) -> None:
        self._own = OwnSightings(HISTORY_S)  # x, y, heading of each
        self._waiting: list[tuple] = []  # t, published_after, x, y, heading, code
        self._seen: dict[tuple[str, float], float] = {}  # (gid, t) already taken
        self._pairs = np.empty((0, 6))  # t, upstream x, y, own x, y, code; sorted
        self._learnt_until = -math.inf  # the last quantum learnt
        self.transform: GroundTransform | None = None  # as of the last quantum learnt
        # (quantum, transform from then on): a decision asks for its horizon's, which later
        # quanta, learnt meanwhile, must not change
        self._history: list[tuple[float, GroundTransform | None]] = []

    def observe(self, now: float, rows: list[tuple[float, float, float]]) -> None:
        """This drone's observations in the overlap at ``now``: x, y, heading."""
        self._own.add(now, rows)
        while len(self._history) > 1 and self._history[1][0] < now - HISTORY_S:
            self._history.pop(0)

    def offer(self, gid: str, t: float, published_after: float, x: float, y: float,
              heading: float) -> None:
        """One offer sample of the upstream, in its ground frame; a repeat counts once."""
        if (gid, t) not in self._seen and t >= self._learnt_until - WINDOW_S:
            self._seen[(gid, t)] = t
            self._waiting.append((t, published_after, x, y, heading, zlib.crc32(gid.encode())))

    def taken(self, gid: str, horizon: float) -> None:
        """As ``EdgeAlignment.taken``: the samples of ``gid`` after ``horizon`` count not."""
        code = zlib.crc32(gid.encode())
        self._waiting = [w for w in self._waiting if w[5] != code or w[0] <= horizon]

    def at(self, horizon: float) -> GroundTransform | None:
        """The estimate of the last quantum not after ``horizon`` (the upstream must be
        complete up to it)."""
        last = math.floor(horizon / REESTIMATE_S) * REESTIMATE_S
        self.learn_until(last)
        k = bisect.bisect_right(self._history, last, key=lambda item: item[0])
        return self._history[k - 1][1] if k else None

    def learn_until(self, horizon: float) -> None:
        """Learn every quantum up to ``horizon``; the upstream must be complete up to it."""
        last = math.floor(horizon / REESTIMATE_S) * REESTIMATE_S
        while self._waiting:
            # The first quantum at which a waiting sample counts: taken at or before it, and
            # published before the watermark passed it.
            q = min(_counts_from(t, after) for t, after, *_ in self._waiting)
            q = max(q, self._learnt_until + REESTIMATE_S)
            if q > last:
                break
            self._learn(q)
        self._learnt_until = max(self._learnt_until, last)

    def _learn(self, q: float) -> None:
        ready = sorted(item for item in self._waiting if item[0] <= q and item[1] < q)
        self._waiting = [item for item in self._waiting if not (item[0] <= q and item[1] < q)]
        self._learnt_until = q
        # A sample that counts only now, older than the window, is dropped as it would be
        # had it come in time.
        rows = [row for item in ready if item[0] >= q - WINDOW_S for row in self._paired(item)]
        old = self._pairs[self._pairs[:, 0] >= q - WINDOW_S]
        self._seen = {key: t for key, t in self._seen.items() if t >= q - WINDOW_S}
        if not rows:
            self._pairs = old
            return
        pairs = np.vstack([old, np.array(rows)])
        self._pairs = pairs[np.lexsort(pairs.T[::-1])]  # data order, whatever the arrival
        self._estimate()

    def _paired(self, item: tuple) -> list[tuple]:
        t, _, x, y, heading, code = item
        return [(t, x, y, xo, yo, code) for xo, yo, h in self._own.near(t, PAIR_DT_S)
                if math.cos(h - heading) >= SAME_WAY_COS
                and math.hypot(xo - x, yo - y) <= PAIR_RADIUS_M]

    def _estimate(self) -> None:
        pairs = self._pairs
        prior = self.transform
        locked = prior is not None and prior.vehicles >= LOCK_VEHICLES
        if locked:  # a queue's regular gaps must not pull it a car length away: followed
            pairs = pairs[np.hypot(*(prior.apply(pairs[:, 1:3]) - pairs[:, 3:5]).T)
                          <= FOLLOW_M]
        fitted = fit_transform(pairs[-MAX_PAIRS:], prior if locked else None)
        if fitted is not None:
            # Two vehicles' pairs with strangers can agree on a transform by chance (a turn
            # of 7 degrees and 11 m with exact poses, at a crossroads); where more vehicles
            # meet where they were measured (all recent pairs, not only those near a lock),
            # the poses agree, and nothing is moved.
            none = GroundTransform(0.0, (0.0, 0.0), fitted.centre, 0, 0)
            inliers, vehicles = support(self._pairs[-MAX_PAIRS:], none)
            if vehicles > fitted.vehicles:
                fitted = replace(none, inliers=inliers, vehicles=vehicles)
        self.transform = fitted if fitted is not None or not locked else prior
        self._history.append((self._learnt_until, self.transform))


def _counts_from(t: float, published_after: float) -> float:
    """The first quantum a sample counts for: not before its time, and after the watermark
    its sender had passed when it sent it."""
    q = math.ceil(t / REESTIMATE_S) * REESTIMATE_S
    if math.isfinite(published_after):
        q = max(q, (math.floor(published_after / REESTIMATE_S) + 1) * REESTIMATE_S)
    return q


class GroundAlignments:
    """One ``GroundAlignment`` per upstream edge of an agent, and the engine's uses of them:
    its observations in each overlap, the offers it receives, the offers moved into its frame
    for a decision (``shift_for``)."""

    def __init__(self, roads: RoadMap, areas: dict[str, shapely.Geometry],
                 views: dict[str, UpstreamView]) -> None:
        self._roads = roads
        self._areas = areas  # upstream -> the ground area where its vehicles enter
        self._views = views
        self.edges = {upstream: GroundAlignment() for upstream in areas}

    @staticmethod
    def applies(roads: RoadMap) -> bool:
        """Where the road-frame alignment does not: a map of several roads, motion frames."""
        return len(roads.network.segments) > 1 or bool(roads.network.unbounded)

    def observe(self, now: float, observations: list[Observation], xy: np.ndarray) -> None:
        """This agent's observations in each entry area, as measured; then every quantum its
        upstream is complete for is learnt."""
        for upstream, area in self._areas.items():
            rows = np.flatnonzero(shapely.contains_xy(area, xy[:, 0], xy[:, 1])).tolist()
            edge = self.edges[upstream]
            edge.observe(now, [(float(xy[r, 0]), float(xy[r, 1]), observations[r].heading)
                               for r in rows if observations[r].heading_known])
            view = self._views[upstream]
            complete = now if view.alive is False else min(now, view.watermark_t)
            if math.isfinite(complete) and view.complete_until(complete):
                edge.learn_until(complete)

    def offer(self, offer: Offer) -> None:
        edge = self.edges.get(offer.sender)
        if edge is None or offer.zone not in self._roads.zones:
            return
        segment = self._roads.segment_index(offer.zone)
        frame = self._roads.frame(segment)
        d = offer.y_rel * frame.lateral_scale_m
        # A refresh after a turn is measured on the offer's first road, far off it, where
        # road coordinates do not lead back to the ground point (outside a bend, every point
        # nearest its corner has the same s): off its carriageway, it is no evidence.
        if not self._roads.is_motion_frame(segment) and (
                abs(d) > frame.width_m or not 0.0 <= offer.s <= frame.length_m):
            return
        (x, y), = frame.to_ground(offer.s, d)
        after = -math.inf if offer.published_after is None else offer.published_after
        edge.offer(offer.gid, offer.t, after, float(x), float(y), offer.heading)

    def taken(self, upstream: str, gid: str, horizon: float) -> None:
        if (edge := self.edges.get(upstream)) is not None:
            edge.taken(gid, horizon)

    def shift_now(self) -> OfferShift:
        """The transforms as last learnt: for a look (a provisional ID) that learns nothing."""
        return OfferShift(self._roads, {upstream: edge.transform for upstream, edge in
                                        self.edges.items() if edge.transform is not None})

    def shift_for(self, horizon: float) -> OfferShift:
        """The transforms a decision at ``horizon`` moves each upstream's offers through."""
        return OfferShift(self._roads, {
            upstream: transform for upstream, edge in self.edges.items()
            if (transform := edge.at(horizon)) is not None})


class OfferShift:
    """Offer samples of each upstream moved into this drone's frame (matching's hook)."""

    def __init__(self, roads: RoadMap, transforms: dict[str, GroundTransform]) -> None:
        self._roads = roads
        self._transforms = transforms

    def moves(self, upstream: str) -> bool:
        return upstream in self._transforms

    def apply(self, upstream: str, table: OfferTable, samples: SampleGroups) -> SampleGroups:
        """``samples`` of ``upstream``'s ``table`` moved, each on its own road; a move under
        ``DEADBAND_M`` is left alone, so exact poses decide exactly as before."""
        transform = self._transforms.get(upstream)
        if transform is None or not len(samples):
            return samples
        zones = table.column_zones()
        column_segment = np.array([self._roads.segment_index(z) for z in zones])
        row_segment = np.repeat(column_segment[samples.column], samples.end - samples.start)
        fields = samples.fields.copy()
        for g in np.unique(row_segment).tolist():
            rows = row_segment == g
            frame = self._roads.frame(g)
            ground = frame.to_ground(fields[S, rows], fields[Y_REL, rows] * frame.lateral_scale_m)
            moved = transform.apply(ground)
            still = np.hypot(*(moved - ground).T) < DEADBAND_M
            moved[still] = ground[still]
            s, d = frame.to_road(moved)
            fields[S, rows] = np.where(still, fields[S, rows], s)
            fields[Y_REL, rows] = np.where(still, fields[Y_REL, rows], d / frame.lateral_scale_m)
            fields[HEADING, rows] = np.where(still, fields[HEADING, rows],
                                             fields[HEADING, rows] + transform.angle)
        return SampleGroups(samples.column, samples.t_first, samples.start, samples.end, fields)
