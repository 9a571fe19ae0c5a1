"""After the last frame: the data times at which every runner steps its engine with no
observations, so that pending entries resolve and in-flight messages arrive as they would in
a live swarm. The agent process, the fleet launcher and the in-process reference all drain by
this one schedule, so they decide at the same data times."""

from __future__ import annotations

from collections.abc import Iterator

from handover.params import HandoverParams

DRAIN_STEP_S = 0.1  # how the clock advances while messages settle (data s)
DRAIN_EXTRA_S = 1.0  # beyond the longest an entry may wait (data s)


def drain_duration_s(params: HandoverParams, network_delay_s: float = 0.0) -> float:
    """How long past the last frame the drain runs: an entry's longest wait past its horizon,
    plus the network's delay bound and a margin."""
    return params.time_gate_s + params.longest_wait_s + network_delay_s + DRAIN_EXTRA_S


def drain_times(last_t: float, params: HandoverParams,
                network_delay_s: float = 0.0) -> Iterator[float]:
    """``last_t + DRAIN_STEP_S``, ``+ 2 DRAIN_STEP_S``, ... until the drain duration has passed
    (summed step by step, as every runner has always stepped, so the times match exactly)."""
    settle_until = last_t + drain_duration_s(params, network_delay_s)
    now = last_t
    while now < settle_until:
        now += DRAIN_STEP_S
        yield now
