"""The three handover modes as strategies, chosen once from ``HandoverParams.mode``.

A mode says which offers an entry may take and at what cost, whether a batch of entries is
assigned jointly, how long an offer lives, and whether offers are refreshed. Costs are
computed for all entries of a decision against all candidate offers at once: ``may_pass``
is the offer-level pre-filter (time gates, and in ``skyrelay`` mode a window in ``s``), so
``costs`` reads the samples of the offers that can still pass only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handover.offer_table import OfferBounds, SampleGroups

if TYPE_CHECKING:
    from handover.params import HandoverParams

# The window in s is only a short cut: this slack keeps rounding from ever closing it on an
# offer that the longitudinal gate would pass.
_WINDOW_SLACK_M = 1.0


@dataclass(frozen=True)
class EntryColumns:
    """A decision's entries as columns (``(E,)`` each)."""

    t: np.ndarray
    s: np.ndarray
    y_rel: np.ndarray
    heading: np.ndarray  # NaN where never estimated
    heading_known: np.ndarray
    direction: np.ndarray  # +1 / -1 as floats
    time_gate: np.ndarray  # the mode's largest gap between upstream sighting and entry, s


class HandoverMode:
    """The plain method: static TTL counted from the first sighting, one entry at a time."""

    name = ""
    joint = False  # entries of a window assigned together (else one by one, in time order)
    refreshes = False  # offers resampled while the vehicle is in the overlap
    continues_tracks = False  # a broken local track passes its ID to its successor

    def time_gate_for(self, params: HandoverParams, speed_mps: float | None) -> float:
        """Largest allowed gap between the upstream sighting and the entry."""
        return params.time_gate_s

    def ttl_s(self, params: HandoverParams, speed_mps: float) -> float:
        """How long an offer stays valid after its vehicle was last seen in the overlap."""
        return params.ttl_static_s

    def may_pass(
        self, entries: EntryColumns, offers: OfferBounds, params: HandoverParams
    ) -> np.ndarray:
        """``(E, C)``: False where no sample of the offer can pass the entry's gates."""
        return ~(entries.t[:, None] - offers.t_first[None, :] > params.ttl_static_s)

    def costs(
        self, entries: EntryColumns, samples: SampleGroups, params: HandoverParams
    ) -> np.ndarray:
        """``(E, K)``: the cost of each entry taking each group's offer, ``inf`` when a
        sample-level gate rejects it (the offer-level ones were ``may_pass``'s)."""
        raise NotImplementedError


class FifoMode(HandoverMode):
    """The oldest live offer of the entry's zone wins (strict FIFO)."""

    name = "fifo"

    def costs(self, entries, samples, params):
        return np.broadcast_to(samples.t_first, (len(entries.t), len(samples))).copy()


class PaperMode(HandoverMode):
    """Algorithm 1 of Ye et al.: the lateral argmin among the offers that pass the time,
    direction and lateral gates, on the first sample."""

    name = "paper"

    def may_pass(self, entries, offers, params):
        in_time = np.abs(offers.t_first[None, :] - entries.t[:, None]) < params.time_gate_s
        return super().may_pass(entries, offers, params) & in_time

    def costs(self, entries, samples, params):
        first = samples.start
        return _lateral_costs(entries, samples.y_rel[first], samples.speed[first],
                              samples.heading[first], params)


class SkyrelayMode(HandoverMode):
    """The paper's gates on the sample nearest the entry in time, plus a longitudinal term;
    joint assignment, refreshed offers, a TTL and a time gate that grow while the vehicle is
    slow, and local continuation of broken tracks."""

    name = "skyrelay"
    joint = True
    refreshes = True
    continues_tracks = True

    def time_gate_for(self, params, speed_mps):
        """A slow vehicle may need long to cover the calibration error of the overlap
        polygon, so the gate widens with ``calibration_slack_m / speed``; a vehicle whose
        speed is unknown gets the plain gate."""
        if speed_mps is None:
            return params.time_gate_s
        slack_s = params.calibration_slack_m / max(speed_mps, params.slow_reference_mps)
        return min(params.max_gap_s, params.time_gate_s + slack_s)

    def ttl_s(self, params, speed_mps):
        """A slow vehicle keeps its offer alive for about the time it needs to clear the
        overlap, so a stopped queue keeps its IDs (the paper's congestion failure)."""
        time_to_clear = params.ttl_clear_distance_m / max(speed_mps, params.slow_reference_mps)
        return min(params.ttl_max_s, max(params.ttl_static_s, time_to_clear))

    def _ttl_many(self, params: HandoverParams, speed_mps: np.ndarray) -> np.ndarray:
        """``ttl_s`` of many offers (the same operations, elementwise)."""
        time_to_clear = params.ttl_clear_distance_m / np.maximum(speed_mps,
                                                                 params.slow_reference_mps)
        return np.minimum(params.ttl_max_s, np.maximum(params.ttl_static_s, time_to_clear))

    def may_pass(self, entries, offers, params):
        # The vehicle was in the upstream overlap from t_first to its last sample: no gap
        # inside that span, and every sample lies within [t_min, t_max].
        t, gate = entries.t[:, None], entries.time_gate[:, None]
        in_time = (offers.t_first[None, :] - t < gate) & (t - offers.t_max[None, :] < gate)
        # The nearest sample predicts the entry's s from within [s_min, s_max], by at most
        # v_max times the farthest any sample lies in time from the entry.
        reach = offers.v_max[None, :] * np.maximum(np.abs(t - offers.t_min[None, :]),
                                                   np.abs(t - offers.t_max[None, :]))
        slack = params.longitudinal_gate_m + _WINDOW_SLACK_M
        s = entries.s[:, None]
        in_window = (s > offers.s_min[None, :] - reach - slack) & (
            s < offers.s_max[None, :] + reach + slack)
        return in_time & in_window

    def costs(self, entries, samples, params):
        t = entries.t[:, None]
        last = samples.end - 1
        gap = np.maximum(np.maximum(0.0, samples.t_first[None, :] - t), t - samples.t[last])
        gated = (gap >= entries.time_gate[:, None]) | (
            t - samples.t[last] > self._ttl_many(params, samples.speed[last]))
        nearest = _nearest(entries.t, samples)
        lateral = _lateral_costs(entries, samples.y_rel[nearest], samples.speed[nearest],
                                 samples.heading[nearest], params)
        predicted = samples.s[nearest] + (entries.direction[:, None] * samples.speed[nearest]) \
            * (t - samples.t[nearest])
        longitudinal = np.abs(entries.s[:, None] - predicted)
        cost = lateral + params.longitudinal_weight_per_m * longitudinal
        return np.where(gated | ~(longitudinal < params.longitudinal_gate_m), math.inf, cost)


def _lateral_costs(entries: EntryColumns, y_rel: np.ndarray, speed: np.ndarray,
                   heading: np.ndarray, params: HandoverParams) -> np.ndarray:
    """The paper's direction and lateral gates and its lateral cost, ``(E, K)``."""
    trusted = entries.heading_known[:, None] & (speed >= params.heading_min_speed_mps)
    wrong_way = trusted & (np.cos(heading - entries.heading[:, None]) <= params.cos_direction_min)
    lateral = np.abs(y_rel - entries.y_rel[:, None])
    return np.where(wrong_way | ~(lateral < params.lateral_gate), math.inf, lateral)


def _nearest(t_entry: np.ndarray, samples: SampleGroups) -> np.ndarray:
    """``(E, K)``: the row of each group's sample nearest each entry in time, the earliest of
    equally near ones (as ``min`` over time-sorted samples)."""
    diff = np.abs(samples.t[None, :] - t_entry[:, None])
    closest = np.minimum.reduceat(diff, samples.start, axis=1)
    # Along a time-sorted group diff falls, then rises: the rows before the first nearest
    # one are exactly those earlier than the entry and farther than the nearest.
    before = (diff > closest[:, samples.group]) & (samples.t[None, :] < t_entry[:, None])
    return samples.start[None, :] + np.add.reduceat(before, samples.start, axis=1,
                                                    dtype=np.int64)


MODES: dict[str, HandoverMode] = {m.name: m for m in (FifoMode(), PaperMode(), SkyrelayMode())}
