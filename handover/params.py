"""Handover parameters: every threshold named, with its unit, validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, Literal

from handover.identity import IdentityParams
from handover.modes import MODES, HandoverMode

Mode = Literal["fifo", "paper", "skyrelay"]


@dataclass(frozen=True)
class HandoverParams:
    """How one agent offers its vehicles downstream and matches the ones arriving from upstream.

    ``mode`` selects the method:
    - ``fifo``: the oldest live offer of the entry's zone wins (strict FIFO), static TTL.
    - ``paper``: Algorithm 1 of Ye et al.: per entry, the lateral argmin among offers that pass
      the time, direction and lateral gates; static TTL counted from the first sighting.
    - ``skyrelay``: the paper's gates plus a longitudinal term, joint assignment of entries
      decided together, offers refreshed while the vehicle is in the overlap, a TTL that
      grows while the vehicle is slow, and local continuation of broken tracks.
    """

    mode: Mode = "skyrelay"
    time_gate_s: float = 3.0  # paper's dt: |t_a - t_b| < dt
    cos_direction_min: float = 0.5  # paper's gamma_dir: cos(heading_a - heading_b) > this
    heading_min_speed_mps: float = 3.0  # slower, a heading from a few frames is noise
    lateral_gate: float = 0.15  # paper's eps_lat, in y_rel units (of the lateral scale: the
    # road width, at least 10 m)
    ttl_static_s: float = 10.0  # paper's eps_time
    ttl_max_s: float = 180.0  # the adaptive TTL never exceeds this
    slow_reference_mps: float = 0.5  # adaptive TTL: speed floor for the time-to-clear estimate
    ttl_clear_distance_m: float = 50.0  # adaptive TTL: distance a slow vehicle must clear
    refresh_interval_s: float = 1.0  # state samples of a vehicle in the overlap (skyrelay only)
    # ... or sooner, once it has driven this far since the last: a fast vehicle crosses an
    # overlap in a second or less, and an entry predicted from one sample 1 s away at its
    # young track's speed and heading lay 2-4 m aside (real UAVDT motion, docs/roads.md).
    refresh_distance_m: float = 10.0
    # A claimed vehicle is still refreshed until this long past the entry it was claimed for,
    # and the downstream's alignments learn from its samples up to then (never before its
    # decision's horizon): the same samples whenever the claim arrives, and as many for an
    # early decision as for one at the time gate (with fewer, the alignment of a jam locked
    # onto a neighbouring lane's car: docs/method.md).
    claimed_samples_s: float = 3.0
    max_samples_per_offer: int = 240  # bound on refresh samples kept per (vehicle, edge)
    # Cost per metre of longitudinal error. The right vehicle is predicted within 3 m (99 % of
    # the entries in the simulated jam); a queue's next car stands about 7 m behind, and at this
    # weight it costs more than ``new_id_cost``, so one wrong entry cannot shift every later
    # car of the queue onto its follower's ID.
    longitudinal_weight_per_m: float = 0.08
    longitudinal_gate_m: float = 40.0  # reject candidates predicted farther than this
    new_id_cost: float = 0.5  # joint assignment: an entry takes a new ID rather than pay more
    entry_margin_m: float = 25.0  # a new track this close to an upstream overlap is an entry
    offer_margin_m: float = 10.0  # a vehicle this close to a downstream overlap is offered
    calibration_slack_m: float = 20.0  # how far a calibrated overlap may be off (skyrelay only)
    max_gap_s: float = 30.0  # bound on the time gate that the calibration slack widens
    entry_settle_s: float = 0.5  # entry attributes are taken from this first stretch of track
    # On a motion frame (no road known), an entry waits only for the upstreams whose view
    # held the spot this far behind where it started, along its heading: where it came from.
    entry_backtrack_m: float = 10.0
    # Local track identity (continuation, re-entry, splits; ``handover/identity.py``): its keys
    # sit flat in the config table beside these (``from_mapping``).
    identity: IdentityParams = IdentityParams()
    joint_window_s: float = 0.5  # entries in the same window are assigned jointly
    # skyrelay mode: an entry is first decided against the samples up to this long past its
    # joint window's end; one left without a candidate then waits for its time gate (its
    # second horizon). fifo and paper always wait for the time gate, as the paper does.
    # 0.5 (the entry's settling) decides in 0.8-0.9 s at p50 and 1.1 s at p99 on the
    # corridor with the scores of the time gate, given that a claimed vehicle's samples still
    # teach the alignments (``claimed_samples_s``) and that a restarted agent goes on from
    # its own pose correction (``HandoverEngine(own_samples=...)``): else its first estimate
    # on young tracks moved the entries just after a restart a lane (docs/method.md).
    # Never past the time gate: a file that shortens the gate shortens this with it.
    first_horizon_s: float = 0.5
    # An entry with no candidate on its first frame shows no provisional ID until one comes,
    # for up to this long, rather than a new ID that the offer a frame or two later would
    # correct (a vehicle both drones first saw at once: its upstream offers it once it knows
    # its motion, and the offer crosses the network). Every mode; 0: a new ID at once. A
    # view only: no decision reads it. With decisions at 0.5 s, 1.0 rather than 0.5 corrects
    # fewer: the decision half a second later would often replace that new ID (docs/method.md).
    provisional_wait_s: float = 1.0
    # A track with an ID standing in the overlap of an upstream its ID did not come from is
    # checked against that upstream's offers this often (skyrelay only; 0: never).
    agreement_interval_s: float = 1.0
    # An upstream's watermark waits for a vehicle's ID at most this long after it first saw
    # the vehicle, then goes on without it (its offer, once the ID is known, counts only for
    # later horizons), so waits do not add up along a chain of drones. Long enough for the
    # vehicle's own decision (its second horizon: about 5 s at 12 m/s, 11 s at 3 m/s) plus
    # its upstream's network delay (< max_wait_s): inside that bound the hold never runs out,
    # and what a downstream decides does not depend on when messages arrive.
    max_hold_s: float = 15.0
    max_wait_s: float = 5.0  # the network's bound: past horizon + max_hold_s, wait this long
    max_offers_per_upstream: int = 1024  # bound on the inbound copy of each upstream buffer
    track_forget_s: float = 5.0  # a local track unseen this long is forgotten
    track_update_interval_s: float = 1.0  # period of TrackUpdate messages; 0 disables them

    def __post_init__(self) -> None:
        if self.mode not in tuple(MODES):  # a tuple: an unhashable mode is just not one
            raise ValueError(f"handover mode must be one of {tuple(MODES)}, got {self.mode!r}")
        if not isinstance(self.identity, IdentityParams):
            raise ValueError(f"handover identity must be IdentityParams, got {self.identity!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("mode", "identity"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"handover {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0 and f.name != "cos_direction_min":
                raise ValueError(f"handover {f.name} must be finite and >= 0, got {value!r}")
        if not -1.0 <= self.cos_direction_min <= 1.0:
            raise ValueError(
                f"handover cos_direction_min must be in [-1, 1], got {self.cos_direction_min!r}"
            )
        if self.max_gap_s < self.time_gate_s:
            raise ValueError(
                f"handover max_gap_s ({self.max_gap_s!r}) must be >= time_gate_s "
                f"({self.time_gate_s!r})"
            )
        if self.ttl_max_s < self.ttl_static_s:
            raise ValueError(
                f"handover ttl_max_s ({self.ttl_max_s!r}) must be >= ttl_static_s "
                f"({self.ttl_static_s!r})"
            )
        for name in ("time_gate_s", "joint_window_s", "slow_reference_mps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"handover {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("max_samples_per_offer", "max_offers_per_upstream"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:  # they bound list lengths
                raise ValueError(f"handover {name} must be an integer >= 1, got {value!r}")

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any]) -> HandoverParams:
        """Build from a config table, rejecting unknown keys by name; the identity policy's
        keys (``IdentityParams``) are flat among the others."""
        identity_keys = {f.name for f in fields(IdentityParams)}
        known = {f.name for f in fields(cls)} - {"identity"} | identity_keys
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ValueError(f"unknown handover parameter(s): {', '.join(unknown)}")
        identity = IdentityParams(**{k: v for k, v in mapping.items() if k in identity_keys})
        return cls(identity=identity,
                   **{k: v for k, v in mapping.items() if k not in identity_keys})

    def to_mapping(self) -> dict[str, Any]:
        """The ``[handover]`` table that gives these parameters: the fields off their default,
        the identity policy's flat beside the others."""
        return {f.name: getattr(params, f.name) for params in (self, self.identity)
                for f in fields(params)
                if f.name != "identity" and getattr(params, f.name) != f.default}

    @property
    def longest_wait_s(self) -> float:
        """Data s past an entry's horizon after which it is decided whatever has arrived."""
        return self.max_hold_s + self.max_wait_s

    @cached_property
    def strategy(self) -> HandoverMode:
        """The mode's gates, costs, TTL and time gate (``handover/modes.py``)."""
        return MODES[self.mode]

    @property
    def refreshes(self) -> bool:
        return self.strategy.refreshes

    @property
    def continues_tracks(self) -> bool:
        """Local track continuation: a broken local track passes its ID to its successor."""
        return self.strategy.continues_tracks and self.identity.continuation_window_s > 0

    @property
    def reenters_tracks(self) -> bool:
        """Re-entry: a track lost standing passes its ID to a new track where it stood."""
        return self.continues_tracks and self.identity.reentry_window_s > 0

    @property
    def first_wait_s(self) -> float:
        """How long past its joint window's end an entry's first decision waits (data s)."""
        if self.strategy.decides_early:
            return min(self.first_horizon_s, self.time_gate_s)
        return self.time_gate_s

    def time_gate_for(self, speed_mps: float | None) -> float:
        """Largest allowed gap between the upstream sighting and the entry (the mode's)."""
        return self.strategy.time_gate_for(self, speed_mps)

    def ttl_s(self, speed_mps: float) -> float:
        """How long an offer stays valid after its vehicle was last seen in the overlap
        (static in ``fifo`` and ``paper`` mode, growing while slow in ``skyrelay`` mode)."""
        return self.strategy.ttl_s(self, speed_mps)
