"""One upstream's offers as numpy columns, so that an entry is costed against all at once.

The table mirrors ``UpstreamView.offers``: a slot per offer, numbered in arrival order (the
buffer order that breaks ties between equal costs), and a row per sample, appended as it
arrives and sorted by (slot, time) when a decision next reads the table. Nothing is moved
when an offer goes or a sample is dropped: they are marked dead, and the table is compacted
once the dead rows outnumber the live ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handover.offers import InboundOffer, OfferSample

# Sample columns (the first five are SampleGroups.fields), and the offer-level bounds over
# every sample an offer ever had: they only widen, so a window built from them never skips
# an offer whose samples could pass a gate.
T, S, Y_REL, SPEED, HEADING, _PUBLISHED_AFTER = range(6)
_T_FIRST, _T_MIN, _T_MAX, _S_MIN, _S_MAX, _V_MAX = range(6)
_NO_BOUNDS = (np.inf, -np.inf, np.inf, -np.inf, 0.0)


@dataclass(frozen=True)
class OfferBounds:
    """Per live offer (a candidate column): its first sighting and the span of its samples."""

    t_first: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    s_min: np.ndarray
    s_max: np.ndarray
    v_max: np.ndarray  # largest |speed|


@dataclass(frozen=True)
class SampleGroups:
    """The samples usable at a horizon of some candidate columns, grouped per column and
    sorted by time within a group: group ``k`` is rows ``start[k]:end[k]``."""

    column: np.ndarray  # (K,) candidate column of each group
    t_first: np.ndarray  # (K,)
    start: np.ndarray  # (K,)
    end: np.ndarray  # (K,)
    fields: np.ndarray  # (5, S): t, s, y_rel, speed, heading of each sample

    def __len__(self) -> int:
        return len(self.column)


class OfferTable:
    """The columns of one upstream's offers; ``UpstreamView`` keeps them in step."""

    def __init__(self) -> None:
        self._cols = np.empty((6, 64))  # sample columns, one row per sample
        self._row_slot = np.empty(64, dtype=np.int64)
        self._row_live = np.empty(64, dtype=bool)  # False once its offer dropped it
        self._n_rows = 0
        self._ordered = True  # rows sorted by (slot, t): a decision needs them so
        self._bounds = np.empty((6, 16))
        self._slot_zone = np.empty(16, dtype=np.int64)
        self._slot_live = np.empty(16, dtype=bool)
        self._slot_rows = np.empty(16, dtype=np.int64)  # live rows per slot
        self._n_slots = 0
        self._live_rows = 0
        self._slot_of: dict[str, int] = {}  # gid -> slot
        self._offer_at: list[InboundOffer | None] = []  # slot -> offer
        self._zone_codes: dict[str, int] = {}
        self._columns: tuple[np.ndarray, np.ndarray] | None = None  # live slots, slot -> column

    # -- mirroring the view's offers --------------------------------------------------------

    def add_offer(self, offer: InboundOffer) -> None:
        if self._n_slots == len(self._slot_live):
            self._bounds = _grown(self._bounds, axis=1)
            self._slot_zone, self._slot_live, self._slot_rows = (
                _grown(a) for a in (self._slot_zone, self._slot_live, self._slot_rows))
        slot = self._n_slots
        self._n_slots += 1
        self._bounds[_T_FIRST, slot] = offer.t_first
        self._bounds[_T_MIN:, slot] = _NO_BOUNDS
        self._slot_zone[slot] = self._zone_codes.setdefault(offer.zone, len(self._zone_codes))
        self._slot_live[slot] = True
        self._slot_rows[slot] = 0
        self._slot_of[offer.gid] = slot
        self._offer_at.append(offer)
        self._columns = None

    def add_sample(self, gid: str, sample: OfferSample) -> None:
        n = self._n_rows
        if n == len(self._row_slot):
            self._cols = _grown(self._cols, axis=1)
            self._row_slot, self._row_live = _grown(self._row_slot), _grown(self._row_live)
        slot = self._slot_of[gid]
        if n and (slot, sample.t) < (int(self._row_slot[n - 1]), float(self._cols[T, n - 1])):
            self._ordered = False
        self._cols[:, n] = (sample.t, sample.s, sample.y_rel, sample.speed, sample.heading,
                            sample.published_after)
        self._row_slot[n] = slot
        self._row_live[n] = True
        self._n_rows += 1
        self._slot_rows[slot] += 1
        self._live_rows += 1
        b = self._bounds
        b[_T_MIN, slot] = min(b[_T_MIN, slot], sample.t)
        b[_T_MAX, slot] = max(b[_T_MAX, slot], sample.t)
        b[_S_MIN, slot] = min(b[_S_MIN, slot], sample.s)
        b[_S_MAX, slot] = max(b[_S_MAX, slot], sample.s)
        b[_V_MAX, slot] = max(b[_V_MAX, slot], abs(sample.speed))

    def drop_samples_before(self, gid: str, t: float, dropped: int) -> None:
        """The offer keeps only its samples from ``t`` on (``dropped`` went): rare, the
        offer reached ``max_samples_per_offer``."""
        slot, n = self._slot_of[gid], self._n_rows
        self._row_live[:n] &= (self._row_slot[:n] != slot) | (self._cols[T, :n] >= t)
        self._slot_rows[slot] -= dropped
        self._live_rows -= dropped

    def remove(self, gid: str) -> None:
        slot = self._slot_of.pop(gid)
        self._slot_live[slot] = False
        self._offer_at[slot] = None
        self._live_rows -= int(self._slot_rows[slot])
        self._columns = None
        if self._n_rows > 64 and self._n_rows > 2 * self._live_rows:
            self._compact()

    def _compact(self) -> None:
        n_slots, n = self._n_slots, self._n_rows
        keep = self._row_live[:n] & self._slot_live[self._row_slot[:n]]
        live = self._slot_live[:n_slots]
        new_slot = np.cumsum(live) - 1
        self._cols = self._cols[:, :n][:, keep]
        self._row_slot = new_slot[self._row_slot[:n][keep]]
        self._row_live = np.ones(len(self._row_slot), dtype=bool)
        self._n_rows = len(self._row_slot)
        self._bounds = self._bounds[:, :n_slots][:, live]
        self._slot_zone, self._slot_live, self._slot_rows = (
            a[:n_slots][live] for a in (self._slot_zone, self._slot_live, self._slot_rows))
        self._n_slots = int(live.sum())
        self._offer_at = [o for o in self._offer_at if o is not None]
        self._slot_of = {o.gid: i for i, o in enumerate(self._offer_at)}

    # -- what a decision reads --------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._slot_of)

    def __contains__(self, gid: object) -> bool:
        return gid in self._slot_of

    def _live_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """The live slots in order (candidate column -> slot), and slot -> column (-1: gone)."""
        if self._columns is None:
            live = self._slot_live[: self._n_slots]
            column_of_slot = live.cumsum() - 1
            column_of_slot[~live] = -1
            self._columns = live.nonzero()[0], column_of_slot
        return self._columns

    def offer(self, column: int) -> InboundOffer:
        """The offer of candidate column ``column`` (live offers in arrival order)."""
        offer = self._offer_at[int(self._live_columns()[0][column])]
        assert offer is not None
        return offer

    def zone_columns(self, zones: list[str]) -> np.ndarray:
        """``(E, C)``: whether each live offer is of each of ``zones``."""
        codes = np.array([self._zone_codes.get(z, -1) for z in zones], dtype=np.int64)
        live_zone = self._slot_zone[self._live_columns()[0]]
        return live_zone[None, :] == codes[:, None]

    def column_zones(self) -> list[str]:
        """The zone of each live offer (candidate column)."""
        names = list(self._zone_codes)
        return [names[code] for code in self._slot_zone[self._live_columns()[0]].tolist()]

    def bounds(self) -> OfferBounds:
        live_slots = self._live_columns()[0]
        if len(live_slots) == self._n_slots:  # no offer went since the last compaction
            return OfferBounds(*self._bounds[:, : self._n_slots])
        return OfferBounds(*self._bounds.take(live_slots, axis=1))

    def samples(self, horizon: float, columns: np.ndarray) -> SampleGroups:
        """The samples of the candidate ``columns`` (a mask) usable at ``horizon``, as
        ``InboundOffer.samples_until``: seen no later than it, and published for it. A
        column without any is left out."""
        if not self._ordered:
            self._order_rows()
        live_slots, column_of_slot = self._live_columns()
        n = self._n_rows
        column = column_of_slot[self._row_slot[:n]]
        t, after = self._cols[T, :n], self._cols[_PUBLISHED_AFTER, :n]
        wanted = np.zeros(len(columns) + 1, dtype=bool)  # column -1 (the offer went): False
        wanted[:-1] = columns
        usable = wanted[column] & self._row_live[:n] & (t <= horizon) & (after < horizon)
        picked = usable.nonzero()[0]
        column = column[picked]
        fields = self._cols[:_PUBLISHED_AFTER, :n]
        if len(picked) < n:
            fields = fields.take(picked, axis=1)
        new_group = np.empty(len(picked), dtype=bool)
        new_group[:1] = True
        np.not_equal(column[1:], column[:-1], out=new_group[1:])
        start = new_group.nonzero()[0]
        end = np.empty_like(start)
        end[:-1], end[-1:] = start[1:], len(picked)
        t_first = self._bounds[_T_FIRST, live_slots[column[start]]]
        return SampleGroups(column[start], t_first, start, end, fields)

    def _order_rows(self) -> None:
        n = self._n_rows
        order = np.lexsort((self._cols[T, :n], self._row_slot[:n]))
        self._cols[:, :n] = self._cols[:, order]
        self._row_slot[:n] = self._row_slot[order]
        self._row_live[:n] = self._row_live[order]
        self._ordered = True


def _grown(array: np.ndarray, axis: int = 0) -> np.ndarray:
    size = max(16, 2 * array.shape[axis])
    shape = list(array.shape)
    shape[axis] = size
    grown = np.empty(shape, dtype=array.dtype)
    grown[(slice(None),) * axis + (slice(0, array.shape[axis]),)] = array
    return grown
