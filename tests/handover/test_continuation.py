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


def _continue_then_see_again(returning_x: float) -> tuple[str, str]:
    """Car 1 stands at x 60 and is lost; track 2 starts beside where it stood and continues
    it; 0.5 s later track 2 is lost in turn and track 1 is seen again at ``returning_x``."""
    engine = HandoverEngine("uav1", swarm(), HandoverParams())
    y = EAST_LANES[0]
    engine.step([Observation(1, 60.0, y, 0.0, 0.0, moving=False)], [], 10.0)
    engine.step([Observation(2, 60.3, y, 0.0, 0.0, moving=False)], [], 10.2)
    engine.step([Observation(2, 60.3, y, 0.0, 0.0, moving=False)], [], 10.3)
    assert engine.gid_of(2) == engine.gid_of(1) == "uav1-1"
    engine.step([Observation(1, returning_x, y, 0.0, 0.0, moving=False)], [], 10.8)
    return engine.gid_of(1), engine.gid_of(2)


def test_a_track_that_flickers_back_beside_its_successor_keeps_one_id():
    # One standing car's detections went to track 1, then 2, then 1 again: one vehicle.
    assert _continue_then_see_again(returning_x=60.1) == ("uav1-1", "uav1-1")


def test_a_continued_track_that_comes_back_elsewhere_takes_the_id_back():
    # Track 1 is seen again a car length from where its successor was: two vehicles, and the
    # successor, which took the ID by mistake, gets a new one.
    assert _continue_then_see_again(returning_x=53.0) == ("uav1-1", "uav1-2")


def _gids_at_the_frame_edge(x: float, speed: float, new_x: float) -> tuple[str, str]:
    """uav1's calibrated view ends at x 200 (eastbound exit). Car 1, last seen at ``x``
    with ``speed``, is lost; 0.5 s later a new track starts at ``new_x`` in its lane."""
    engine = HandoverEngine("uav1", swarm(), HandoverParams())
    y = EAST_LANES[0]
    for k in range(3):
        engine.step([Observation(1, x, y, speed, 0.0, moving=speed > 0)], [], 10.0 + 0.1 * k)
    engine.step([Observation(2, new_x, y, 0.0, 0.0, heading_known=False)], [], 10.7)
    return engine.gid_of(1), engine.gid_of(2)


def test_a_standing_car_seen_just_outside_the_calibrated_view_is_continued():
    # Drift put the sighting 0.6 m past the calibrated edge; its prediction is no farther out.
    assert _gids_at_the_frame_edge(x=200.6, speed=0.0, new_x=200.4) == ("uav1-1", "uav1-1")


def test_a_car_predicted_to_have_driven_out_of_view_is_not_continued():
    # Last seen whole, 7 m from the edge, at 15 m/s: it should be 3.5 m past the edge by now,
    # so whatever starts at the edge is another vehicle.
    assert _gids_at_the_frame_edge(x=193.0, speed=15.0, new_x=199.5) == ("uav1-1", "uav1-2")


def _standing_then_new_track(
    agent: str, x: float, lost_s: float, new_x: float, speed: float = 0.0,
    live_successor: bool = False, seen_s: float = 1.0,
) -> tuple[str | None, str | None]:
    """Car 1 stands at ``x`` in the first eastbound lane (creeping at ``speed``) for
    ``seen_s`` and is lost; ``lost_s`` later track 2 starts at ``new_x``. With
    ``live_successor`` the car drove on first and track 3 continued it; it is still seen.
    Runs long enough for every entry to be decided without an upstream (its wait runs out)."""
    engine = HandoverEngine(agent, swarm(), HandoverParams())
    y, t = EAST_LANES[0], 10.0
    for k in range(round(seen_s / 0.1)):
        engine.step([Observation(1, x, y, speed, 0.0, moving=speed > 0)], [], t + 0.1 * k)
    t_lost = t + seen_s
    t_new = t_lost - 0.1 + lost_s
    times = [round(t_lost + 0.1 * k, 6) for k in range(int((lost_s + 40.0) / 0.1))]
    for now in times:
        seen = []
        if live_successor and now < t_new + 1.0:
            seen.append(Observation(3, x + 3.0 + 2.0 * (now - t_lost), y, 2.0, 0.0))
        if t_new <= now < t_new + 1.0:
            seen.append(Observation(2, new_x, y, 0.0, 0.0, moving=False))
        engine.step(seen, [], now)
    engine.flush(times[-1])
    gids = {a.local_id: a.gid for a in engine.take_assignments()}  # the last one counts
    return gids.get(1), gids.get(2)


def test_a_car_lost_standing_is_re_entered_by_the_new_track_where_it_stood():
    # Far past the continuation window and the engine's memory of tracks (track_forget_s).
    first, second = _standing_then_new_track("uav1", x=60.0, lost_s=12.0, new_x=60.8)
    assert first == "uav1-1" and second == "uav1-1"


def test_a_car_standing_at_an_entry_edge_re_enters_when_no_upstream_offers_it():
    # uav2's eastbound entry lies at its frame edge (x 150): both tracks are entries and no
    # offer from uav1 comes. The first gets a new ID once its wait runs out (about 50 s for
    # a standing car, seen all along), the second takes the first's.
    first, second = _standing_then_new_track("uav2", x=151.0, lost_s=8.0, new_x=151.5,
                                             seen_s=60.0)
    assert first == second is not None


def test_no_re_entry_a_car_length_away_after_the_window_or_when_the_car_drove_on():
    params = HandoverParams()
    away = _standing_then_new_track("uav1", x=60.0, lost_s=5.0, new_x=60.0 + 6.5)
    late = _standing_then_new_track("uav1", x=60.0, lost_s=params.reentry_window_s + 1,
                                    new_x=60.0)
    fast = _standing_then_new_track("uav1", x=60.0, lost_s=5.0, new_x=60.0, speed=4.0)
    drove_on = _standing_then_new_track("uav1", x=60.0, lost_s=5.0, new_x=60.0,
                                        live_successor=True)
    assert away == late == fast == drove_on == ("uav1-1", "uav1-2")


def test_a_car_cut_by_the_frame_edge_may_stand_where_it_was_seen():
    # Its cut box made it seem to drive out at 3 m/s: by its speed it left the view, but it
    # stood there, and the new track where it was seen continues it; 3 m away is another.
    assert _gids_at_the_frame_edge(x=199.0, speed=3.0, new_x=199.3) == ("uav1-1", "uav1-1")
    assert _gids_at_the_frame_edge(x=199.0, speed=3.0, new_x=196.0) == ("uav1-1", "uav1-2")
