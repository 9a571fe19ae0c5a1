"""Local track continuation in one engine: a broken track's successor keeps its ID."""

from __future__ import annotations

from handover.engine import HandoverEngine, Observation
from handover.params import HandoverParams

from corridor import EAST_LANES, swarm


def _gids_of_a_stub_then_its_successor(params: HandoverParams, gap_m: float) -> tuple[str, str]:
    """uav1 sees a car once (no speed yet), loses it, and 0.4 s later a new track starts
    ``gap_m`` further on in the same lane: the car drove on at about 17 m/s."""
    engine = HandoverEngine("uav1", swarm(), params)
    y = EAST_LANES[0]
    engine.step([Observation(1, 60.0, y, 0.0, 0.0, heading_known=False)], [], 10.0)
    for t in (10.1, 10.2, 10.3):
        engine.step([], [], t)
    engine.step([Observation(2, 60.0 + gap_m, y, 0.0, 0.0, heading_known=False)], [], 10.4)
    return engine.gid_of(1), engine.gid_of(2)


def test_a_stub_seen_once_is_continued_by_the_track_that_drove_on():
    stub, successor = _gids_of_a_stub_then_its_successor(HandoverParams(), gap_m=6.8)
    assert stub == successor == "uav1-1"


def test_a_stub_is_not_continued_beyond_the_unknown_speed_nor_backwards():
    params = HandoverParams()
    for gap_m in (params.continuation_along_m + 0.4 * params.continuation_unknown_speed_mps + 1,
                  -params.continuation_along_m - 1):
        stub, successor = _gids_of_a_stub_then_its_successor(params, gap_m)
        assert stub == "uav1-1" and successor == "uav1-2", gap_m


def test_without_the_unknown_speed_allowance_the_stub_breaks():
    params = HandoverParams(continuation_unknown_speed_mps=0.0)
    assert _gids_of_a_stub_then_its_successor(params, gap_m=6.8) == ("uav1-1", "uav1-2")


def test_a_track_with_known_motion_is_continued_before_a_stub_behind_it():
    # A queue: car 1 crawls at 2 m/s at x 70, car 2 was seen once (a stub) 7 m behind it. Both
    # are lost; a new track starts 0.5 m from where car 1 should be. The stub could be there
    # too (its bound allows it), but car 1's motion predicts it: car 1 is continued.
    engine = HandoverEngine("uav1", swarm(), HandoverParams())
    y = EAST_LANES[0]
    for k in range(5):
        engine.step([Observation(1, 69.2 + 0.2 * k, y, 2.0, 0.0)], [], 10.0 + 0.1 * k)
    engine.step([Observation(2, 63.0, y, 0.0, 0.0, heading_known=False)], [], 10.5)
    engine.step([], [], 10.6)
    engine.step([Observation(3, 71.1, y, 0.0, 0.0, heading_known=False)], [], 10.7)
    assert engine.gid_of(3) == engine.gid_of(1) != engine.gid_of(2)
