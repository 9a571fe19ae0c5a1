"""The scalar pair cost that handover/matching.py computed before it costed all candidates at
once: one Python call per (entry, candidate). The bench times the vectorised costs against
it, and tests/handover/test_pair_costs.py checks that both give the same costs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from handover.matching import Candidate, Entry
from handover.offers import OfferSample
from handover.params import HandoverParams


def reference_costs(
    entries: Sequence[Entry], candidates: Sequence[Candidate], params: HandoverParams,
    horizon: float,
) -> np.ndarray:
    """``(E, C)``, as ``handover.matching.pair_costs`` (NaN never arises: inputs are finite)."""
    return np.array(
        [[_allowed_cost(e, c, params, horizon) for c in candidates] for e in entries], dtype=float
    ).reshape(len(entries), len(candidates))


def _allowed_cost(
    entry: Entry, candidate: Candidate, params: HandoverParams, horizon: float
) -> float:
    if candidate.upstream not in entry.upstreams:
        return math.inf
    return reference_cost(entry, candidate, params, horizon)


def reference_cost(
    entry: Entry, candidate: Candidate, params: HandoverParams, horizon: float
) -> float:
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
    gap = max(0.0, t_first - entry.t, entry.t - last.t)
    if gap >= params.time_gate_for(entry.speed) or entry.t - last.t > params.ttl_s(last.speed):
        return math.inf
    nearest = min(samples, key=lambda item: abs(item.t - entry.t))
    predicted_s = nearest.s + entry.direction * nearest.speed * (entry.t - nearest.t)
    before = [item for item in samples if item.t <= entry.t]
    after = [item for item in samples if item.t > entry.t]
    if before and after:  # the entry lies between two samples: on the line joining them
        a, b = before[-1], after[0]
        w = (entry.t - a.t) / (b.t - a.t)
        predicted_s = a.s + w * (b.s - a.s)
        nearest = replace(nearest, y_rel=a.y_rel + w * (b.y_rel - a.y_rel))
    lateral = _lateral_cost(entry, nearest, params)
    if math.isinf(lateral):
        return math.inf
    longitudinal_m = abs(entry.s - predicted_s)
    if longitudinal_m >= params.longitudinal_gate_m:
        return math.inf
    return lateral + params.longitudinal_weight_per_m * longitudinal_m
