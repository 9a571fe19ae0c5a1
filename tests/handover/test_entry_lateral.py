"""An entry's lateral position is measured over its settling frames in skyrelay mode: one
frame's is off by its box and its drone's compass jitter (a metre or two at a view's edge),
and the paper's method keeps its first frame's."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handover.params import HandoverParams
from handover.pending_entry import PendingEntry
from handover.records import Observation
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm, vehicle_gids

JITTER_M = 3.0  # past the corridor's lateral gate (0.15 of its 14 m)


def _gids_with_a_jittered_first_frame(mode: str) -> list[str]:
    """One car along the inner eastbound lane; uav2's first frame of it lies ``JITTER_M``
    towards the outer lane."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    vehicles = [cruise(1, 0.0, 0.0, 400.0, EAST_LANES[0], 12.0)]
    seen: set[int] = set()

    def observe(agent: str, t: float) -> list[Observation]:
        observations = trackers[agent].observe(vehicles, t)
        if agent != "uav2":
            return observations
        fresh = {o.local_id for o in observations} - seen
        seen.update(fresh)
        return [replace(o, y=o.y - JITTER_M) if o.local_id in fresh else o
                for o in observations]

    times = np.round(np.arange(0.0, 30.0, FRAME_S), 6)
    run = run_in_process(topology, HandoverParams(mode=mode), times, observe)
    return vehicle_gids(run, {a: tr.truth for a, tr in trackers.items()})[1]


@pytest.mark.parametrize("mode, kept", [("skyrelay", True), ("paper", False)])
def test_a_jittered_first_frame_hands_over_in_skyrelay_mode_only(mode, kept):
    gids = _gids_with_a_jittered_first_frame(mode)
    assert (gids == ["uav1-1"]) is kept, gids


def test_the_lateral_position_is_the_mean_of_the_frames_on_its_road():
    roads = swarm().map
    entry = PendingEntry(1, 10.0, 160.0, -4.0, -0.4, 0, ("uav1",))
    entry.settle_lateral(-2.0, -0.2, 0, roads)
    entry.settle_lateral(-30.0, -3.0, 1, roads)  # another segment: not this road's
    assert (entry.d, entry.y_rel, entry.frames) == pytest.approx((-3.0, -0.3, 2))
