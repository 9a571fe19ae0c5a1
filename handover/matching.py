"""Matching entries to offers: the gates, the cost, and the three assignment modes.

All decisions use data time only: an entry at ``t`` is decided against the offers whose
samples are no later than its horizon, so the outcome does not depend on message timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from handover.offers import InboundOffer, OfferSample
from handover.params import HandoverParams

_GATED = 1e9  # cost of a forbidden pair in the joint assignment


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


@dataclass(frozen=True)
class Candidate:
    upstream: str
    offer: InboundOffer


@dataclass(frozen=True)
class Match:
    entry: Entry
    candidate: Candidate | None
    cost: float


def pair_cost(entry: Entry, candidate: Candidate, params: HandoverParams, horizon: float) -> float:
    """Cost of giving ``entry`` the candidate's ID, or ``math.inf`` when a gate rejects it."""
    offer = candidate.offer
    if offer.zone != entry.zone:
        return math.inf
    samples = offer.samples_until(horizon)
    if not samples:
        return math.inf
    if params.mode == "skyrelay":
        return _skyrelay_cost(entry, offer.t_first, samples, params)
    first = samples[0]
    if entry.t - offer.t_first > params.ttl_static_s:
        return math.inf
    if params.mode == "fifo":
        return offer.t_first
    if abs(offer.t_first - entry.t) >= params.time_gate_s:
        return math.inf
    return _lateral_cost(entry, first, params)


def _lateral_cost(entry: Entry, sample: OfferSample, params: HandoverParams) -> float:
    heading = entry.heading
    trusted = heading is not None and sample.speed >= params.heading_min_speed_mps
    if trusted and math.cos(sample.heading - heading) <= params.cos_direction_min:
        return math.inf
    lateral = abs(sample.y_rel - entry.y_rel)
    return lateral if lateral < params.lateral_gate else math.inf


def _skyrelay_cost(
    entry: Entry, t_first: float, samples: list[OfferSample], params: HandoverParams
) -> float:
    last = samples[-1]
    # The vehicle was in the upstream overlap from t_first to last.t: no gap inside that span.
    gap = max(0.0, t_first - entry.t, entry.t - last.t)
    if gap >= params.time_gate_for(entry.speed) or entry.t - last.t > params.ttl_s(last.speed):
        return math.inf
    nearest = min(samples, key=lambda item: abs(item.t - entry.t))
    lateral = _lateral_cost(entry, nearest, params)
    if math.isinf(lateral):
        return math.inf
    predicted_s = nearest.s + entry.direction * nearest.speed * (entry.t - nearest.t)
    longitudinal_m = abs(entry.s - predicted_s)
    if longitudinal_m >= params.longitudinal_gate_m:
        return math.inf
    return lateral + params.longitudinal_weight_per_m * longitudinal_m


def assign(
    entries: list[Entry],
    candidates: list[Candidate],
    params: HandoverParams,
    horizon: float,
) -> list[Match]:
    """Decide a batch of entries: jointly in ``skyrelay`` mode, else one by one in time order."""
    entries = sorted(entries, key=lambda e: (e.t, e.local_id))
    costs = np.array(
        [[_allowed_cost(e, c, params, horizon) for c in candidates] for e in entries], dtype=float
    ).reshape(len(entries), len(candidates))
    if params.mode == "skyrelay":
        return _joint(entries, candidates, costs, params.new_id_cost)
    return _sequential(entries, candidates, costs)


def _allowed_cost(
    entry: Entry, candidate: Candidate, params: HandoverParams, horizon: float
) -> float:
    if candidate.upstream not in entry.upstreams:
        return math.inf
    return pair_cost(entry, candidate, params, horizon)


def _joint(
    entries: list[Entry], candidates: list[Candidate], costs: np.ndarray, new_id_cost: float
) -> list[Match]:
    """Minimum total cost, where each entry may also take a new ID at ``new_id_cost``.

    Without that option the solver would force every entry onto some candidate, and one
    entry with only bad candidates would push its neighbours onto the wrong vehicles.
    """
    n = len(entries)
    new_ids = np.full((n, n), _GATED)
    np.fill_diagonal(new_ids, new_id_cost)
    augmented = np.hstack([np.where(np.isfinite(costs), costs, _GATED), new_ids])
    rows, cols = linear_sum_assignment(augmented)
    chosen = {
        r: c for r, c in zip(rows, cols) if c < len(candidates) and np.isfinite(costs[r, c])
    }
    return [
        Match(e, candidates[chosen[i]], float(costs[i, chosen[i]])) if i in chosen
        else Match(e, None, math.inf)
        for i, e in enumerate(entries)
    ]


def _sequential(
    entries: list[Entry], candidates: list[Candidate], costs: np.ndarray
) -> list[Match]:
    taken: set[int] = set()
    matches = []
    for i, entry in enumerate(entries):
        best, best_cost = None, math.inf
        for j in range(len(candidates)):  # first in buffer order wins ties, as a FIFO would
            if j not in taken and costs[i, j] < best_cost:
                best, best_cost = j, costs[i, j]
        if best is None:
            matches.append(Match(entry, None, math.inf))
        else:
            taken.add(best)
            matches.append(Match(entry, candidates[best], float(best_cost)))
    return matches
