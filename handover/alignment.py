"""Online alignment of each upstream neighbour's positions with this drone's own.

Every drone projects its detections with the pose it believes: a GNSS bias of a metre or two
shifts all its ground positions, a compass bias of a few degrees turns them about the drone
(at 80 m from it, 3 degrees move a vehicle 4 m sideways). Each drone first takes out what
the road itself shows of its own error (``handover.road_calibration``: its yaw, and on a
two-way road its lateral offset); what is left between two neighbours, the GNSS bias along
the road above all, this module measures. The same vehicle must stand at the same ground
point in both views: each offer sample of an upstream neighbour is paired with this drone's
own observations at the same time in that overlap, and the offset that most pairs share is
the relative bias: one shift along the road (``ds``), one across it, linear along the road
where the pairs spread (``dd = a + b (s - s0)``). Pairs of different vehicles scatter;
those of the same vehicle agree.

The estimate uses the pairs of the last ``WINDOW_S`` (the biases wander over minutes), at
data-time checkpoints (``EdgeAlignment``); ``handover.upstream_alignments`` holds one per
upstream and moves an entry into its upstream's frame before it is matched. Roads only: on
a motion frame (traffic of any shape) ``s`` is no road coordinate, and nothing is corrected.

Either drone may move its own frame meanwhile (its own correction moved past a deadband).
This drone's own move carries the estimate and the pairs before it by how its positions
moved (``FrameShift``); an upstream's is in its offers (``Offer.own_yaw``, ``own_lateral``): each
checkpoint brings the pairs of earlier upstream frames into the frame of its latest pair,
so a lateral jump of the upstream's is not read as a new offset that a neighbour lane's
pairs outvote.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from handover.own_sightings import OwnSightings

WINDOW_S = 120.0  # pairs kept for the estimate
HISTORY_S = 30.0  # own observations kept for offers that arrive late
PAIR_DT_S = 0.05  # an own observation this close in time to an offer sample pairs with it
# The largest relative bias looked for along the road: two GNSS biases (1.5 m RMS each) stay
# within it, a queue's gap (a car and 2.5 m: 7 m and more) stays outside, or a stopped queue
# would vote for a car length. Across the road the compass biases reach further.
PAIR_DS_M = 5.0
# ... widened by this much time at the sample's speed: two drone clocks a few hundred ms
# apart (no GPS time, no ``--clock-sync``) put a moving vehicle v * dt along, which the
# estimate absorbs as an offset (a queue's gaps at speed stay outside: 2 s of headway).
PAIR_CLOCK_S = 0.4
PAIR_DD_M = 15.0
SAME_WAY_COS = 0.7  # a pair's two headings differ by less than 45 degrees
INLIER_DS_M = 1.0  # pairs this close to the estimate are the same vehicle
INLIER_DD_M = 0.75
MIN_VEHICLES = 1  # fewer vehicles' pairs agreeing: no estimate, no correction ...
MIN_INLIERS = 2  # ... nor with fewer pairs
MAX_PAIRS = 240  # the most recent pairs the estimate looks at (bounded work)
REESTIMATE_S = 2.0  # data seconds between two checkpoints (estimates)
# Estimates kept for decisions of earlier horizons (another zone's group, decided later).
CHECKPOINTS_KEPT = 60
# A shift smaller than this is left alone: it is within the estimate's own noise (boxes,
# ground sampling), and exact poses then give exactly the decisions they gave before.
DEADBAND_M = 0.3
LOCK_VEHICLES = 3  # an estimate agreed by this many vehicles is followed, not searched again:
FOLLOW_M = 2.0  # later estimates use only pairs this close to it (the biases wander slowly)
# ... unless none of these last vehicles agrees with it and most of them agree elsewhere
# (many vehicles have no partner here: just entered, cut at the frame edge, and in a queue
# those agree on the neighbour lane's offset),
RECENT_VEHICLES = 8
MOVED_VEHICLES = 5
# or another offset has this many times its vehicles (and LOCK_VEHICLES more): a false lock
# (an early estimate on a queue's neighbour lane, a car length along) that the pairs since
# outvote.
OUTVOTED = 2
# An upstream's own correction: the yaw it took out (rad) and its lateral offset (m).
Frame = tuple[float, float]
NO_FRAME: Frame = (0.0, 0.0)


@dataclass(frozen=True)
class Offset:
    """Own minus upstream position: ``ds`` along the road, ``a + b (s - s0)`` across (m)."""

    ds: float
    a: float
    b: float
    s0: float
    inliers: int
    vehicles: int

    def dd(self, s: float) -> float:
        return self.a + self.b * (s - self.s0)


@dataclass(frozen=True)
class FrameShift:
    """How this drone's own positions in one overlap moved when it corrected its own pose:
    ``ds`` along the road, ``dd0 + db (s - s0)`` across."""

    ds: float
    dd0: float
    db: float
    s0: float

    def carried(self, offset: Offset) -> Offset:
        """``offset`` (own minus upstream) with the own positions moved."""
        return replace(offset, ds=offset.ds + self.ds,
                       a=offset.a + self.dd0 + self.db * (offset.s0 - self.s0),
                       b=offset.b + self.db)

    def reversed(self) -> FrameShift:
        """The shift of own minus upstream when the upstream's positions move by this."""
        return FrameShift(-self.ds, -self.dd0, -self.db, self.s0)

    def moved_pairs(self, pairs: np.ndarray) -> np.ndarray:
        """Pair rows (t, s own, ds, dd, ...) with the upstream's positions moved by this."""
        pairs = pairs.copy()
        pairs[:, 2] -= self.ds
        pairs[:, 3] -= self.dd0 + self.db * (pairs[:, 1] - self.s0)
        return pairs


NO_SHIFT = FrameShift(0.0, 0.0, 0.0, 0.0)


class EdgeAlignment:
    """The relative bias of one upstream neighbour, from its offers and own observations.

    Every estimate is a function of data time only, so the agents of a fleet give the
    decisions of the in-process run whatever order the offers arrive in: the estimate for a
    decision at horizon ``H`` is the one of checkpoint ``t_k = floor(H / REESTIMATE_S)
    REESTIMATE_S``, fitted on the pairs of samples up to ``t_k`` published before ``t_k``
    (``Offer.published_after``). A decision at ``H`` waits until its upstream is complete up
    to ``H``, so every such sample is here by then, in either run; each checkpoint follows the
    one before it (``LOCK_VEHICLES``), the chain computed in checkpoint order and kept."""

    def __init__(self, restored: Offset | None = None,
                 reframe: Callable[[Frame, Frame], FrameShift] | None = None) -> None:
        """``restored``: the estimate of this drone's previous run (a restarted agent's
        journal): followed by the first checkpoints, as if it had just been made.
        ``reframe(a, b)``: how the upstream's positions here move from its own frame ``a`` to
        ``b`` (None: its frame is taken as fixed)."""
        self._restored = restored
        self._reframe = reframe
        self._frame = NO_FRAME  # the upstream frame the latest checkpoint's estimate is in
        self._own = OwnSightings(HISTORY_S)  # (road, heading, s, d) of each
        # offer samples to pair: t, road, heading, s, d, code, published after, speed and
        # the upstream's frame (yaw, lateral)
        self._waiting: list[tuple] = []
        self._seen: set[tuple[str, float]] = set()  # (gid, t) already taken
        self._seen_pruned_at = -math.inf
        # t, s own, ds, dd, the offered vehicle's code, the sample's published_after, and
        # the upstream frame it was taken in (yaw, lateral)
        self._pairs: list[tuple[float, float, float, float, int, float, float, float]] = []
        self._checkpoints: dict[int, Offset | None] = {}  # k -> the estimate at k REESTIMATE_S
        self._last_k: int | None = None
        self._first_k = 0  # checkpoints before it had no pairs
        self._estimated_from = -math.inf if restored is not None else math.inf  # checkpoint
        # data times this drone moved its own frame, and how its positions here moved
        self._restarts: list[tuple[float, FrameShift]] = []
        self.offset: Offset | None = None  # the latest checkpoint's estimate

    def observe(self, now: float, rows: list[tuple[int, float, float, float]]) -> None:
        """This drone's observations in the overlap at ``now``: road, heading, s, d. Pairs
        are told apart by heading, not zone: a zone is a side of the road, and a lateral
        offset of a few metres may put a vehicle on the other side."""
        self._own.add(now, rows)
        self._pair(now)

    def offer(self, gid: str, t: float, road: int, heading: float, s: float, d: float,
              published_after: float = -math.inf, speed: float = 0.0,
              frame: Frame = NO_FRAME) -> None:
        """One offer sample of the upstream (in its own ``frame``); a repeated one counts
        once."""
        if (gid, t) not in self._seen:
            self._seen.add((gid, t))
            self._waiting.append((t, road, heading, s, d, zlib.crc32(gid.encode()),
                                  published_after, speed, *frame))

    def taken(self, gid: str, horizon: float) -> None:
        """This drone took ``gid``: its samples after ``horizon`` count for nothing. The
        upstream refreshes a claimed vehicle until ``claimed_samples_s`` past its entry, and
        after that only until the claim reaches it, so which later samples come depends on
        the network; up to ``horizon`` (the engine passes the later of the two) every one
        comes in either run."""
        code = zlib.crc32(gid.encode())
        self._waiting = [w for w in self._waiting if w[5] != code or w[0] <= horizon]
        self._pairs = [p for p in self._pairs if p[4] != code or p[0] <= horizon]

    def _pair(self, now: float) -> None:
        """Pair the waiting samples that own observations can now answer."""
        later = []
        for item in self._waiting:
            t, road, heading, s, d, code, after, speed, yaw, lateral = item
            if t > now:
                later.append(item)
                continue
            reach = PAIR_DS_M + speed * PAIR_CLOCK_S
            self._pairs.extend((t, so, so - s, do - d, code, after, yaw, lateral)
                               for g, h, so, do in self._own.near(t, PAIR_DT_S)
                               if g == road and math.cos(h - heading) >= SAME_WAY_COS
                               and abs(so - s) <= reach and abs(do - d) <= PAIR_DD_M)
        self._waiting = later
        if now - self._seen_pruned_at > HISTORY_S:  # a sample this old pairs with nothing
            self._seen_pruned_at = now
            self._seen = {key for key in self._seen if key[1] >= now - HISTORY_S}

    def restart(self, t: float, shift: FrameShift) -> None:
        """From data time ``t`` this drone measures in another frame (it corrected its own
        pose), its positions here moved by ``shift``: checkpoints from then on follow the
        estimate before and learn from the pairs before, both carried by ``shift``. Dropped
        instead, the pairs of a run's first seconds (the own correction moves every half
        second then) left no estimate for 10 s, and the entries of those seconds took offers
        a lane off."""
        self._restarts.append((t, shift))

    def estimate_for(self, horizon: float, now: float) -> Offset | None:
        """The estimate of the checkpoint at or before ``horizon`` (None while too few
        pairs agree), once every sample up to ``horizon`` is here, carried by this drone's
        own moves between the two (an entry is measured as its horizon's correction has it)."""
        k = math.floor(horizon / REESTIMATE_S)
        return self._carried(self._checkpoint(k, now), k * REESTIMATE_S, horizon)

    def first_estimate_due(self, horizon: float, now: float) -> float | None:
        """The next checkpoint's data time while no checkpoint up to ``horizon``'s has had an
        estimate yet (a run's first seconds: too few vehicles seen by both), once every
        sample up to ``horizon`` is here; None once one has."""
        k = math.floor(horizon / REESTIMATE_S)
        self._checkpoint(k, now)
        return (k + 1) * REESTIMATE_S if k < self._estimated_from else None

    def _carried(self, offset: Offset | None, since: float, until: float) -> Offset | None:
        for t, shift in self._restarts:
            if offset is not None and since < t <= until:
                offset = shift.carried(offset)
        return offset

    def _checkpoint(self, k: int, now: float) -> Offset | None:
        """The estimate of checkpoint ``k``, the chain computed up to it."""
        self._pair(now)
        if k in self._checkpoints:
            return self._checkpoints[k]
        if self._last_k is not None and k < self._last_k:  # before the first pair, or long ago
            return (self._restored if k < self._first_k
                    else self._checkpoints[min(self._checkpoints)])
        pairs = np.array(sorted(self._pairs)).reshape(-1, 8)  # arrival order does not count
        if self._last_k is None:  # no checkpoint before the first pair has any
            self._first_k = min(k, math.floor(pairs[0, 0] / REESTIMATE_S)) if len(pairs) else k
            self._last_k = self._first_k - 1
        previous = self._checkpoints.get(self._last_k, self._restored)
        for j in range(self._last_k + 1, k + 1):
            t_j = j * REESTIMATE_S
            for _, shift in [r for r in self._restarts if t_j - REESTIMATE_S < r[0] <= t_j]:
                previous = None if previous is None else shift.carried(previous)
            chosen = pairs[(pairs[:, 0] <= t_j) & (pairs[:, 0] > max(t_j - WINDOW_S,
                                                                      self._moved_at(t_j)))
                           & (pairs[:, 5] < t_j)][-MAX_PAIRS:]
            chosen, previous = self._in_latest_frame(self._in_own_frame(chosen, t_j),
                                                     previous)
            previous, moved = follow(previous, chosen)
            self._checkpoints[j] = previous
            if previous is not None:
                self._estimated_from = min(self._estimated_from, j)
            if moved:  # the pairs before a move must not outvote it back (``OUTVOTED``)
                self._restarts.append((t_j, NO_SHIFT))
        self._last_k, self.offset = k, previous
        for old in [j for j in self._checkpoints if j < k - CHECKPOINTS_KEPT]:
            del self._checkpoints[old]
        # Later checkpoints look only at pairs after this one's window or its last move.
        since = max(self._moved_at(k * REESTIMATE_S), k * REESTIMATE_S - WINDOW_S)
        self._restarts = [r for r in self._restarts if r[0] >= since]
        self._pairs = [p for p in self._pairs if p[0] > since]
        return previous

    def _moved_at(self, t: float) -> float:
        """The data time of the offset's last move (``follow``) up to ``t``."""
        return max([r for r, shift in self._restarts if shift is NO_SHIFT and r <= t],
                   default=-math.inf)

    def _in_own_frame(self, pairs: np.ndarray, t: float) -> np.ndarray:
        """``pairs`` in this drone's frame at data time ``t``: its own position in each pair
        moved by every own correction made after the pair and up to ``t`` (a pair's own
        frame is that of its data time: a move applies from the frame it is made in)."""
        if len(pairs) == 0:
            return pairs
        moves = [(r, shift) for r, shift in self._restarts
                 if shift is not NO_SHIFT and pairs[0, 0] < r <= t]
        if not moves:
            return pairs
        pairs = pairs.copy()
        for r, shift in moves:  # in data-time order
            rows = pairs[:, 0] < r
            pairs[rows] = shift.reversed().moved_pairs(pairs[rows])
        return pairs

    def _in_latest_frame(self, pairs: np.ndarray, previous: Offset | None
                         ) -> tuple[np.ndarray, Offset | None]:
        """``pairs`` and the estimate before, in the upstream frame of the latest pair: the
        upstream's own corrections since moved its positions here."""
        if self._reframe is None or len(pairs) == 0:
            return pairs, previous
        latest = (float(pairs[-1, 6]), float(pairs[-1, 7]))
        if previous is not None and latest != self._frame:
            previous = self._reframe(self._frame, latest).reversed().carried(previous)
        self._frame = latest
        frames = pairs[:, 6:8]
        if (frames == latest).all():
            return pairs, previous
        pairs = pairs.copy()
        for frame in np.unique(frames, axis=0).tolist():
            rows = (frames == frame).all(axis=1)
            if tuple(frame) != latest:
                pairs[rows] = self._reframe(tuple(frame), latest).moved_pairs(pairs[rows])
        return pairs, previous


def follow(previous: Offset | None, pairs: np.ndarray) -> tuple[Offset | None, bool]:
    """The estimate of ``pairs`` (rows as ``fit_offset``'s, oldest first), near
    ``previous`` once that was agreed by ``LOCK_VEHICLES`` (a queue's regular gaps must not
    pull it a car length away), where the last ``RECENT_VEHICLES`` vehicles' pairs near it
    put it. Once none of the last ``RECENT_VEHICLES`` vehicles has a pair
    near it and ``MOVED_VEHICLES`` of them agree elsewhere, the offset moved (a drone's pose
    jumped beyond what the corrections say): that one, and True, so that the pairs before
    it are dropped (the window's pairs off the lock find a queue's neighbour lane). One
    that another offset's vehicles outvote (``OUTVOTED``) was a false lock: that one."""
    locked = previous is not None and previous.vehicles >= LOCK_VEHICLES
    if len(pairs) == 0:
        return (previous if locked else None), False
    if not locked:
        return fit_offset(pairs), False
    near = ((np.abs(pairs[:, 2] - previous.ds) <= FOLLOW_M)
            & (np.abs(pairs[:, 3] - previous.dd(pairs[:, 1])) <= FOLLOW_M))
    _, last = np.unique(pairs[::-1, 4], return_index=True)  # each vehicle's latest pair
    recent = np.isin(pairs[:, 4], pairs[::-1, 4][np.sort(last)[:RECENT_VEHICLES]])
    if not (near & recent).any():  # moved, if the recent vehicles agree where to
        moved = fit_offset(pairs[recent])
        if moved is not None and moved.vehicles >= MOVED_VEHICLES:
            return moved, True
        return previous, False
    fitted = fit_offset(pairs[near])
    if fitted is None:
        return previous, False
    # Where its recent vehicles' pairs near it put it, as strong as all of them: the biases
    # wander (a GNSS bias over minutes), and in sparse traffic the window's older vehicles,
    # 2 m off by now but still within FOLLOW_M, outvoted the new ones and held it.
    latest = fit_offset(pairs[near & recent])
    if latest is not None:
        fitted = replace(latest, inliers=fitted.inliers, vehicles=fitted.vehicles)
    # Followed, it keeps its vehicles: just after a restart its pairs are a few vehicles'.
    held = replace(fitted, vehicles=max(fitted.vehicles, previous.vehicles))
    needed = max(OUTVOTED * held.vehicles, held.vehicles + LOCK_VEHICLES)
    if len(last) < needed:  # the window has too few vehicles to outvote it: no search
        return held, False
    best = fit_offset(pairs)
    return (best if best is not None and best.vehicles >= needed else held), False


def fit_offset(pairs: np.ndarray) -> Offset | None:
    """The offset of ``pairs`` (rows: t, s own, ds, dd, vehicle code) most vehicles share:
    the cluster of (ds, dd) with pairs of the most distinct offered vehicles (a queue's
    spacing repeats one pair per vehicle, each at its own gap; the true offset is the same
    for all), refined by least squares on its inliers, a lateral slope included where they
    spread along the road; None under ``MIN_VEHICLES`` or ``MIN_INLIERS``. The cluster is
    searched for a shift only: each drone takes its own yaw out first
    (``handover.road_calibration``), and a search over slopes also fitted lines through
    pairs of before and after such a correction."""
    if len(pairs) < MIN_INLIERS:
        return None
    s, ds, dd = pairs[:, 1], pairs[:, 2], pairs[:, 3]
    _, vehicle = np.unique(pairs[:, 4], return_inverse=True)
    one_hot = np.zeros((len(pairs), int(vehicle.max()) + 1), dtype=np.float32)
    one_hot[np.arange(len(pairs)), vehicle] = 1.0
    s0 = float(np.median(s))
    near = ((np.abs(ds[:, None] - ds[None, :]) <= INLIER_DS_M)
            & (np.abs(dd[:, None] - dd[None, :]) <= INLIER_DD_M)).astype(np.float32)
    score = ((near @ one_hot) > 0.0).sum(axis=1) * len(pairs) + near.sum(axis=1)
    i = int(np.argmax(score))
    if score[i] // len(pairs) < MIN_VEHICLES:
        return None
    a, b, centre_ds = dd[i], 0.0, ds[i]
    for _ in range(2):  # refine on the pairs near the current line
        inliers = ((np.abs(ds - centre_ds) <= INLIER_DS_M)
                   & (np.abs(dd - a - b * (s - s0)) <= INLIER_DD_M))
        if inliers.sum() < MIN_INLIERS:
            return None
        x = s[inliers] - s0
        if np.ptp(x) > 5.0:  # a slope needs pairs spread along the road
            b, a = np.polyfit(x, dd[inliers], 1)
        else:
            a = float(np.mean(dd[inliers] - b * x))
        centre_ds = float(np.median(ds[inliers]))
    vehicles = len(np.unique(pairs[inliers, 4]))
    return Offset(float(centre_ds), float(a), float(b), s0, int(inliers.sum()), vehicles)
