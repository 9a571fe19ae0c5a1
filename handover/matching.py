"""Matching entries to offers: every entry costed against every candidate offer at once
(the mode's gates and cost, ``handover/modes.py``), then the assignment.

All decisions use data time only: an entry at ``t`` is decided against the offers whose
samples are no later than its horizon, so the outcome does not depend on message timing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import linear_sum_assignment

from handover.modes import EntryColumns
from handover.offer_table import S, Y_REL, OfferTable, SampleGroups
from handover.offers import InboundOffer, UpstreamView
from handover.params import HandoverParams
from handover.road_network import RoadMap

if TYPE_CHECKING:  # it imports Entry's module users
    from handover.ground_alignment import OfferShift

_GATED = 1e9  # cost of a forbidden pair in the joint assignment
# Fewer offers than this are costed without the pre-filter: it would cost more than it saves.
PREFILTER_MIN_OFFERS = 32


@dataclass(frozen=True)
class Entry:
    """A new local track that started in an upstream overlap, waiting for its global ID."""

    local_id: int
    t: float
    s: float
    y_rel: float
    zone: str
    heading: float | None  # None: never estimated (the direction gate is then left to the zone)
    speed: float | None  # None: never estimated
    direction: int  # +1 travelling towards increasing s, -1 towards decreasing s
    upstreams: tuple[str, ...]
    segment: int = 0  # the road (RoadMap index) its s and y_rel are measured on
    # On a motion frame (an unbounded road, ``handover.road_network``), its heading (rad)
    # and lateral scale (m): a sample is carried forward along its own heading there, not
    # along s.
    frame_heading: float = math.nan
    frame_scale_m: float = 1.0


@dataclass(frozen=True)
class Candidate:
    upstream: str
    offer: InboundOffer


@dataclass(frozen=True)
class Match:
    entry: Entry
    candidate: Candidate | None
    cost: float


class CandidatePool:
    """The candidate offers of a decision, as columns: every offer of the given upstream
    tables in buffer order (the tables in order, then each table's arrival order)."""

    def __init__(self, tables: list[tuple[str, OfferTable]],
                 listed: Sequence[Candidate] | None = None) -> None:
        self.tables = tables
        self._listed = listed
        self._sizes = [len(table) for _, table in tables]

    @classmethod
    def of_views(cls, views: Sequence[UpstreamView]) -> CandidatePool:
        return cls([(view.name, view.table) for view in views])

    @classmethod
    def of(cls, candidates: Sequence[Candidate]) -> CandidatePool:
        """Loose candidates (tests, benches), in their order; each comes back as given."""
        tables: list[tuple[str, OfferTable]] = []
        for c in candidates:
            if not tables or tables[-1][0] != c.upstream or c.offer.gid in tables[-1][1]:
                tables.append((c.upstream, OfferTable()))
            table = tables[-1][1]
            table.add_offer(c.offer)
            for sample in c.offer.samples:
                table.add_sample(c.offer.gid, sample)
        return cls(tables, list(candidates))

    def __len__(self) -> int:
        return sum(self._sizes)

    def __getitem__(self, column: int) -> Candidate:
        if self._listed is not None:
            return self._listed[column]
        for (upstream, table), size in zip(self.tables, self._sizes):
            if column < size:
                return Candidate(upstream, table.offer(column))
            column -= size
        raise IndexError(column)


def pair_cost(entry: Entry, candidate: Candidate, params: HandoverParams, horizon: float) -> float:
    """Cost of giving ``entry`` the candidate's ID, or ``math.inf`` when a gate rejects it."""
    return float(pair_costs([entry], CandidatePool.of([candidate]), params, horizon)[0, 0])


def pair_costs(
    entries: Sequence[Entry], pool: CandidatePool, params: HandoverParams, horizon: float,
    roads: RoadMap | None = None, upstream_params: Mapping[str, HandoverParams] | None = None,
    shift: OfferShift | None = None,
) -> np.ndarray:
    """``(E, C)``: the cost of each entry taking each candidate, ``inf`` where a gate (zone,
    upstream, time, direction, lateral, longitudinal) rejects it. Of many offers, only those
    that pass the mode's offer-level pre-filter have their samples read.

    Without ``roads`` an entry takes offers of its own zone only; with them, also of the
    zones with a movement into its zone (``RoadMap.accepts``), their samples carried into
    its zone's road frame. ``upstream_params``: other parameters for some upstreams' offers
    (across a gap, ``handover.relief.gap_params``). ``shift`` moves each upstream's samples
    into this drone's frame first (``handover.ground_alignment``)."""
    by_upstream = upstream_params or {}
    if roads is not None and any(len(roads.accepts(e.zone or None)) > 1 for e in entries):
        return _across_zones(entries, pool, params, horizon, roads, by_upstream, shift)
    return _costs(entries, pool, params, horizon, lambda table: table.zone_columns(
        [e.zone for e in entries]), by_upstream=by_upstream, shift=shift)


def _across_zones(entries: Sequence[Entry], pool: CandidatePool, params: HandoverParams,
                  horizon: float, roads: RoadMap, by_upstream: Mapping[str, HandoverParams],
                  shift: OfferShift | None) -> np.ndarray:
    """``pair_costs`` where some entry may take offers of other zones: the entries of each
    zone and road costed apart, in that road's frame."""
    costs = np.empty((len(entries), len(pool)))
    groups: dict[tuple[str, int], list[int]] = {}
    for i, e in enumerate(entries):
        groups.setdefault((e.zone, e.segment), []).append(i)
    for (zone, target), rows in groups.items():
        accepted = roads.accepts(zone or None)

        def allowed(table: OfferTable, n: int = len(rows)) -> np.ndarray:
            return np.tile(np.array([z in accepted for z in table.column_zones()]), (n, 1))

        def reframe(table: OfferTable, samples: SampleGroups) -> SampleGroups:
            column_segment = np.array([roads.segment_index(z) for z in table.column_zones()])
            row_segment = np.repeat(column_segment[samples.column], samples.end - samples.start)
            if not (row_segment != target).any():
                return samples
            fields = samples.fields.copy()
            fields[S], fields[Y_REL] = roads.reframe(row_segment, fields[S], fields[Y_REL],
                                                     target)
            return SampleGroups(samples.column, samples.t_first, samples.start, samples.end,
                                fields)

        costs[rows] = _costs([entries[i] for i in rows], pool, params, horizon, allowed,
                             reframe, prefilter=False, by_upstream=by_upstream, shift=shift)
    return costs


def _costs(entries: Sequence[Entry], pool: CandidatePool, base: HandoverParams,
           horizon: float, zone_columns, reframe=None, prefilter: bool = True,
           by_upstream: Mapping[str, HandoverParams] | None = None,
           shift: OfferShift | None = None) -> np.ndarray:
    mode = base.strategy
    base_columns = EntryColumns.of(entries, base)
    blocks = []
    for upstream, table in pool.tables:
        params = (by_upstream or {}).get(upstream, base)
        columns = base_columns if params is base else EntryColumns.of(entries, params)
        costs = np.empty((len(entries), len(table)))
        costs.fill(math.inf)
        from_here = np.array([[upstream in e.upstreams] for e in entries])
        if len(table) and from_here.any():
            allowed = zone_columns(table) & from_here
            moved = shift is not None and shift.moves(upstream)
            # The pre-filter's window in s holds in the offers' own frame only.
            if prefilter and not moved and len(table) >= PREFILTER_MIN_OFFERS:
                allowed &= mode.may_pass(columns, table.bounds(), params)
            samples = table.samples(horizon, allowed.any(axis=0))
            if len(samples):
                if moved:
                    samples = shift.apply(upstream, table, samples)
                if reframe is not None:
                    samples = reframe(table, samples)
                # Each upstream's costs in units of its own new-ID cost, the one the joint
                # assignment weighs them against.
                costs[:, samples.column] = mode.costs(columns, samples, params) * (
                    base.new_id_cost / params.new_id_cost if params is not base else 1.0)
                costs[~allowed] = math.inf
        blocks.append(costs)
    if len(blocks) == 1:
        return blocks[0]
    return np.hstack([np.empty((len(entries), 0)), *blocks])


def assign(
    entries: list[Entry],
    candidates: CandidatePool | Sequence[Candidate],
    params: HandoverParams,
    horizon: float,
    roads: RoadMap | None = None,
    upstream_params: Mapping[str, HandoverParams] | None = None,
    shift: OfferShift | None = None,
) -> list[Match]:
    """Decide a batch of entries: jointly in ``skyrelay`` mode, else one by one in time order
    (``roads``: which other zones' offers an entry may take; ``upstream_params``: other
    parameters for some upstreams' offers; ``shift``: the upstreams' offers moved into this
    drone's frame; ``pair_costs``)."""
    if not isinstance(candidates, CandidatePool):
        candidates = CandidatePool.of(candidates)
    entries = sorted(entries, key=lambda e: (e.t, e.local_id))
    if not entries:
        return []
    costs = pair_costs(entries, candidates, params, horizon, roads, upstream_params, shift)
    if params.strategy.joint:
        return _joint(entries, candidates, costs, params.new_id_cost)
    return _sequential(entries, candidates, costs)


def _joint(
    entries: list[Entry], candidates: CandidatePool, costs: np.ndarray, new_id_cost: float
) -> list[Match]:
    """Minimum total cost, where each entry may also take a new ID at ``new_id_cost``.

    Without that option the solver would force every entry onto some candidate, and one
    entry with only bad candidates would push its neighbours onto the wrong vehicles.
    """
    n, n_candidates = costs.shape
    finite = np.isfinite(costs)
    augmented = np.empty((n, n_candidates + n))  # [costs, gated where inf | new IDs]
    augmented.fill(_GATED)
    augmented[:, :n_candidates][finite] = costs[finite]
    augmented[:, n_candidates:].flat[:: n + 1] = new_id_cost  # row i's own new ID
    rows, cols = linear_sum_assignment(augmented)
    chosen = {r: c for r, c in zip(rows.tolist(), cols.tolist())
              if c < n_candidates and finite[r, c]}
    return [
        Match(e, candidates[chosen[i]], float(costs[i, chosen[i]])) if i in chosen
        else Match(e, None, math.inf)
        for i, e in enumerate(entries)
    ]


def _sequential(
    entries: list[Entry], candidates: CandidatePool, costs: np.ndarray
) -> list[Match]:
    taken = np.zeros(costs.shape[1], dtype=bool)
    matches = []
    for entry, row in zip(entries, costs):
        free = np.where(taken, math.inf, row)
        # argmin: the first in buffer order wins ties, as a FIFO would
        best = int(np.argmin(free)) if len(free) else 0
        if len(free) and free[best] < math.inf:
            taken[best] = True
            matches.append(Match(entry, candidates[best], float(free[best])))
        else:
            matches.append(Match(entry, None, math.inf))
    return matches
