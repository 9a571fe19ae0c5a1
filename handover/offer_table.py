"""One upstream's offers as numpy columns, so that an entry is costed against all at once.

The table mirrors ``UpstreamView.offers``: a slot per offer, numbered in arrival order (the
buffer order that breaks ties between equal costs), and a row per sample, in arrival order.
Nothing is moved when an offer goes or a sample is dropped: they are marked dead, and the
table is compacted once the dead rows outnumber the live ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handover.offers import InboundOffer, OfferSample

# Row columns, and the offer-level bounds over every sample an offer ever had: they only
# widen, so a window built from them never skips an offer whose samples could pass a gate.
_T, _S, _Y_REL, _SPEED, _HEADING, _PUBLISHED_AFTER = range(6)
_T_FIRST, _T_MIN, _T_MAX, _S_MIN, _S_MAX, _V_MAX, _KEEP_FROM = range(7)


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
    group: np.ndarray  # (S,) group of each row
    t: np.ndarray  # (S,) and the other sample fields
    s: np.ndarray
    y_rel: np.ndarray
    speed: np.ndarray
    heading: np.ndarray

    def __len__(self) -> int:
        return len(self.column)


class OfferTable:
    def __init__(self) -> None:
        self._rows = np.empty((64, 6))
        self._row_slot = np.empty(64, dtype=np.int64)
        self._n_rows = 0
        self._slots = np.empty((16, 7))
        self._slot_zone = np.empty(16, dtype=np.int64)
        self._slot_live = np.zeros(16, dtype=bool)
        self._slot_rows = np.zeros(16, dtype=np.int64)  # live rows per slot
        self._n_slots = 0
        self._live_rows = 0
        self._slot_of: dict[str, int] = {}  # gid -> slot
        self._offer_at: list[InboundOffer | None] = []  # slot -> offer
        self._zone_codes: dict[str, int] = {}

    # -- mirroring the view's offers --------------------------------------------------------

    def add_offer(self, offer: InboundOffer) -> None:
        if self._n_slots == len(self._slot_live):
            self._slots = _grown(self._slots)
            self._slot_zone = _grown(self._slot_zone)
            self._slot_live = _grown(self._slot_live, fill=False)
            self._slot_rows = _grown(self._slot_rows, fill=0)
        slot = self._n_slots
        self._n_slots += 1
        self._slots[slot] = (offer.t_first, np.inf, -np.inf, np.inf, -np.inf, 0.0, -np.inf)
        self._slot_zone[slot] = self._zone_codes.setdefault(offer.zone, len(self._zone_codes))
        self._slot_live[slot] = True
        self._slot_rows[slot] = 0
        self._slot_of[offer.gid] = slot
        self._offer_at.append(offer)

    def add_sample(self, gid: str, sample: OfferSample) -> None:
        if self._n_rows == len(self._row_slot):
            self._rows = _grown(self._rows)
            self._row_slot = _grown(self._row_slot)
        slot = self._slot_of[gid]
        self._rows[self._n_rows] = (sample.t, sample.s, sample.y_rel, sample.speed,
                                    sample.heading, sample.published_after)
        self._row_slot[self._n_rows] = slot
        self._n_rows += 1
        self._slot_rows[slot] += 1
        self._live_rows += 1
        bounds = self._slots[slot]
        bounds[_T_MIN] = min(bounds[_T_MIN], sample.t)
        bounds[_T_MAX] = max(bounds[_T_MAX], sample.t)
        bounds[_S_MIN] = min(bounds[_S_MIN], sample.s)
        bounds[_S_MAX] = max(bounds[_S_MAX], sample.s)
        bounds[_V_MAX] = max(bounds[_V_MAX], abs(sample.speed))

    def drop_samples_before(self, gid: str, t: float, dropped: int) -> None:
        """The offer keeps only its samples from ``t`` on (``dropped`` went)."""
        slot = self._slot_of[gid]
        self._slots[slot, _KEEP_FROM] = t
        self._slot_rows[slot] -= dropped
        self._live_rows -= dropped

    def remove(self, gid: str) -> None:
        slot = self._slot_of.pop(gid)
        self._slot_live[slot] = False
        self._offer_at[slot] = None
        self._live_rows -= int(self._slot_rows[slot])
        if self._n_rows > 64 and self._n_rows > 2 * self._live_rows:
            self._compact()

    def _compact(self) -> None:
        n_slots, n_rows = self._n_slots, self._n_rows
        slot = self._row_slot[:n_rows]
        kept = self._rows[:n_rows, _T] >= self._slots[slot, _KEEP_FROM]
        keep_row = self._slot_live[slot] & kept
        live = self._slot_live[:n_slots]
        new_slot = np.cumsum(live) - 1
        self._rows = self._rows[:n_rows][keep_row]
        self._row_slot = new_slot[slot[keep_row]]
        self._n_rows = len(self._row_slot)
        for name in ("_slots", "_slot_zone", "_slot_live", "_slot_rows"):
            setattr(self, name, getattr(self, name)[:n_slots][live])
        self._n_slots = int(live.sum())
        self._offer_at = [o for o in self._offer_at if o is not None]
        self._slot_of = {o.gid: i for i, o in enumerate(self._offer_at)}

    # -- what a decision reads --------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._slot_of)

    def __contains__(self, gid: object) -> bool:
        return gid in self._slot_of

    def offer(self, column: int) -> InboundOffer:
        """The offer of candidate column ``column`` (live offers in arrival order)."""
        slot = int(np.flatnonzero(self._slot_live[: self._n_slots])[column])
        offer = self._offer_at[slot]
        assert offer is not None
        return offer

    def zone_columns(self, zones: list[str]) -> np.ndarray:
        """``(E, C)``: whether each live offer is of each of ``zones``."""
        codes = np.array([self._zone_codes.get(z, -1) for z in zones], dtype=np.int64)
        live_zone = self._slot_zone[: self._n_slots][self._slot_live[: self._n_slots]]
        return live_zone[None, :] == codes[:, None]

    def bounds(self) -> OfferBounds:
        b = self._slots[: self._n_slots][self._slot_live[: self._n_slots]]
        return OfferBounds(b[:, _T_FIRST], b[:, _T_MIN], b[:, _T_MAX], b[:, _S_MIN],
                           b[:, _S_MAX], b[:, _V_MAX])

    def samples(self, horizon: float, columns: np.ndarray) -> SampleGroups:
        """The samples of candidate ``columns`` usable at ``horizon`` (``samples_until``):
        sighted no later than it, and published for it. A column without any is left out."""
        n_slots, n_rows = self._n_slots, self._n_rows
        live_slots = np.flatnonzero(self._slot_live[:n_slots])
        column_of_slot = np.full(n_slots, -1, dtype=np.int64)
        column_of_slot[live_slots[columns]] = columns
        slot = self._row_slot[:n_rows]
        rows = self._rows[:n_rows]
        column = column_of_slot[slot]
        usable = ((column >= 0) & (rows[:, _T] >= self._slots[slot, _KEEP_FROM])
                  & (rows[:, _T] <= horizon) & (rows[:, _PUBLISHED_AFTER] < horizon))
        picked = np.flatnonzero(usable)
        picked = picked[np.lexsort((rows[picked, _T], column[picked]))]
        column, rows = column[picked], rows[picked]
        new_group = np.ones(len(picked), dtype=bool)
        new_group[1:] = column[1:] != column[:-1]
        start = np.flatnonzero(new_group)
        end = np.append(start[1:], len(picked))
        return SampleGroups(
            column[start], self._slots[live_slots[column[start]], _T_FIRST], start, end,
            np.cumsum(new_group) - 1, rows[:, _T], rows[:, _S], rows[:, _Y_REL],
            rows[:, _SPEED], rows[:, _HEADING],
        )


def _grown(array: np.ndarray, fill: object = None) -> np.ndarray:
    grown = np.empty((max(16, 2 * len(array)), *array.shape[1:]), dtype=array.dtype)
    grown[: len(array)] = array
    if fill is not None:
        grown[len(array):] = fill
    return grown
