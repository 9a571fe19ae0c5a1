"""The three handover modes as strategies, chosen once from ``HandoverParams.mode``.

A mode says which offers an entry may take and at what cost, whether a batch of entries is
assigned jointly, how long an offer lives, and whether offers are refreshed. Costs are
computed for all entries of a decision against all candidate offers at once. ``may_pass``
is an offer-level pre-filter (time gates, and in ``skyrelay`` mode a window in ``s``) that
spares ``costs`` the samples of offers that cannot pass; ``costs`` applies every gate
itself, so the pre-filter changes no cost, only how many are computed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handover.offer_table import S, SPEED, T, Y_REL, OfferBounds, SampleGroups

if TYPE_CHECKING:
    from handover.matching import Entry
    from handover.params import HandoverParams

# The window in s is only a short cut: this slack keeps rounding from ever closing it on an
# offer that the longitudinal gate would pass.
_WINDOW_SLACK_M = 1.0


@dataclass(frozen=True)
class EntryColumns:
    """A decision's entries as columns, each ``(E, 1)`` so that it broadcasts against the
    candidates' ``(K,)``."""

    t: np.ndarray
    s: np.ndarray
    y_rel: np.ndarray
    heading: np.ndarray  # NaN where never estimated
    direction: np.ndarray  # +1 / -1 as floats
    time_gate: np.ndarray  # the mode's largest gap between upstream sighting and entry, s
    frame_heading: np.ndarray  # NaN on a road; a motion frame's heading, rad
    frame_scale_m: np.ndarray

    @classmethod
    def of(cls, entries: Sequence[Entry], params: HandoverParams) -> EntryColumns:
        table = np.array([
            (e.t, e.s, e.y_rel, math.nan if e.heading is None else e.heading, e.direction,
             params.time_gate_for(e.speed), e.frame_heading, e.frame_scale_m)
            for e in entries
        ], dtype=float).reshape(len(entries), 8)
        return cls(*(table[:, i : i + 1] for i in range(8)))


class HandoverMode:
    """The plain method: static TTL counted from the first sighting, one entry at a time."""

    name = ""
    joint = False  # entries of a window assigned together (else one by one, in time order)
    refreshes = False  # offers resampled while the vehicle is in the overlap
    continues_tracks = False  # a broken local track passes its ID to its successor
    aligns_overlaps = False  # entries moved into the upstream's frame (handover.alignment)
    decides_early = False  # first decision at ``first_horizon_s``, not the full time gate
    agrees = False  # drones that see a vehicle at once agree on its ID (handover.agreement)
    settles_lateral = False  # an entry's lateral position over its settling frames, not its first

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
        return self._in_time(entries, offers.t_first, params)

    def _in_time(self, entries: EntryColumns, t_first: np.ndarray, params: HandoverParams
                 ) -> np.ndarray:
        """The static TTL, counted from the first sighting."""
        return ~(entries.t - t_first > params.ttl_static_s)

    def costs(
        self, entries: EntryColumns, samples: SampleGroups, params: HandoverParams
    ) -> np.ndarray:
        """``(E, K)``: the cost of each entry taking each group's offer, ``inf`` when a
        gate rejects it."""
        raise NotImplementedError


class FifoMode(HandoverMode):
    """The oldest live offer of the entry's zone wins (strict FIFO)."""

    name = "fifo"

    def costs(self, entries, samples, params):
        cost = np.broadcast_to(samples.t_first, (len(entries.t), len(samples))).copy()
        cost[~self._in_time(entries, samples.t_first, params)] = math.inf
        return cost


class PaperMode(HandoverMode):
    """Algorithm 1 of Ye et al.: the lateral argmin among the offers that pass the time,
    direction and lateral gates, on the first sample."""

    name = "paper"

    def _in_time(self, entries, t_first, params):
        """The static TTL, and the paper's time gate on the first sighting."""
        in_time = np.abs(t_first - entries.t) < params.time_gate_s
        return super()._in_time(entries, t_first, params) & in_time

    def costs(self, entries, samples, params):
        lateral, passed = _lateral(entries, samples.fields.take(samples.start, axis=1), params)
        lateral[~(passed & self._in_time(entries, samples.t_first, params))] = math.inf
        return lateral


class SkyrelayMode(HandoverMode):
    """The paper's gates on the sample nearest the entry in time, plus a longitudinal term;
    joint assignment, refreshed offers, a TTL and a time gate that grow while the vehicle is
    slow, and local continuation of broken tracks."""

    name = "skyrelay"
    joint = True
    refreshes = True
    continues_tracks = True
    aligns_overlaps = True
    decides_early = True
    agrees = True
    settles_lateral = True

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
        t, gate = entries.t, entries.time_gate
        in_time = (offers.t_first - t < gate) & (t - offers.t_max < gate)
        # The nearest sample predicts the entry's s from within [s_min, s_max], by at most
        # v_max times the farthest any sample lies in time from the entry.
        reach = offers.v_max * np.maximum(t - offers.t_min, offers.t_max - t)
        half_span = 0.5 * (offers.s_max - offers.s_min)
        off_centre = np.abs(entries.s - 0.5 * (offers.s_max + offers.s_min))
        in_window = off_centre < half_span + reach + (params.longitudinal_gate_m
                                                      + _WINDOW_SLACK_M)
        return in_time & in_window

    def costs(self, entries, samples, params):
        t = entries.t
        last = samples.end - 1
        t_last, speed_last = samples.fields[T].take(last), samples.fields[SPEED].take(last)
        since_last = t - t_last
        gap = np.maximum(np.maximum(0.0, samples.t_first - t), since_last)
        gated = (gap >= entries.time_gate) | (since_last > self._ttl_many(params, speed_last))
        nearest = samples.fields.take(_nearest(t, samples), axis=1)
        t_n, s_n, y_n, speed_n, heading_n = nearest
        step = speed_n * (t - t_n)
        predicted = s_n + entries.direction * step  # along the road
        y_predicted = y_n
        on_motion_frame = np.isfinite(entries.frame_heading)
        if on_motion_frame.any():  # along the sample's own heading, wherever that points
            off_axis = heading_n - np.where(on_motion_frame, entries.frame_heading, 0.0)
            predicted = np.where(on_motion_frame, s_n + step * np.cos(off_axis), predicted)
            y_predicted = np.where(on_motion_frame,
                                   y_n + step * np.sin(off_axis) / entries.frame_scale_m, y_n)
        # Where samples lie either side of the entry, the vehicle was between them: read it
        # off the line joining them, not from one sample's speed (young tracks' speeds and
        # headings are noisy; a real vehicle 1 s on was 20-40 % off its nearest sample's).
        between, s_i, y_i = _interpolated(t, samples)
        if between.any():
            predicted = np.where(between, s_i, predicted)
            y_predicted = np.where(between, y_i, y_predicted)
        if y_predicted is not y_n:
            nearest = np.stack(np.broadcast_arrays(t_n, s_n, y_predicted, speed_n, heading_n))
        lateral, passed = _lateral(entries, nearest, params)
        longitudinal = np.abs(entries.s - predicted)
        cost = lateral + params.longitudinal_weight_per_m * longitudinal
        passed &= longitudinal < params.longitudinal_gate_m
        cost[gated | ~passed] = math.inf
        return cost


def _lateral(entries: EntryColumns, sample: np.ndarray, params: HandoverParams
             ) -> tuple[np.ndarray, np.ndarray]:
    """The paper's lateral cost ``(E, K)`` of each entry against a sample of each group
    (``sample``: its fields, ``(5, K)`` or ``(5, E, K)``), and where its direction and
    lateral gates pass."""
    _, _, y_rel, speed, heading = sample
    lateral = np.abs(y_rel - entries.y_rel)
    # NaN (no heading estimate) is never trusted: the direction gate is left to the zone.
    trusted = speed >= params.heading_min_speed_mps
    wrong_way = trusted & (np.cos(heading - entries.heading) <= params.cos_direction_min)
    return lateral, ~wrong_way & (lateral < params.lateral_gate)


def _interpolated(t_entry: np.ndarray, samples: SampleGroups
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(E, K)``: whether each group has samples either side of each entry's time, and
    there its ``s`` and ``y_rel`` linearly between the last before and the first after."""
    shape = (len(t_entry), len(samples))
    if samples.fields.shape[1] == len(samples):  # one sample per offer: nothing between
        return np.zeros(shape, dtype=bool), np.zeros(shape), np.zeros(shape)
    t = samples.fields[T]
    upto = np.add.reduceat(t <= t_entry, samples.start, axis=1, dtype=np.int64)
    before = samples.start + upto - 1
    after = samples.start + upto
    between = (upto >= 1) & (after < samples.end)
    before, after = np.where(between, before, samples.start), np.where(between, after,
                                                                        samples.start)
    t0, t1 = t[before], t[after]
    w = np.where(between, (t_entry - t0) / np.where(between, t1 - t0, 1.0), 0.0)
    s, y = samples.fields[S], samples.fields[Y_REL]
    return (between, s[before] + w * (s[after] - s[before]),
            y[before] + w * (y[after] - y[before]))


def _nearest(t_entry: np.ndarray, samples: SampleGroups) -> np.ndarray:
    """``(K,)`` or ``(E, K)``: the row of each group's sample nearest each entry in time, the
    earliest of equally near ones (as ``min`` over time-sorted samples)."""
    if samples.fields.shape[1] == len(samples):  # one sample per offer (a first sighting)
        return samples.start
    t = samples.fields[T]
    diff = np.abs(t - t_entry)
    closest = np.minimum.reduceat(diff, samples.start, axis=1)
    group = np.arange(len(samples)).repeat(samples.end - samples.start)
    # Along a time-sorted group diff falls, then rises: the rows before the first nearest
    # one are exactly those earlier than the entry and farther than the nearest.
    before = (diff > closest[:, group]) & (t < t_entry)
    return samples.start + np.add.reduceat(before, samples.start, axis=1, dtype=np.int64)


MODES: dict[str, HandoverMode] = {m.name: m for m in (FifoMode(), PaperMode(), SkyrelayMode())}
