"""The identity policy in one engine: a broken track's successor keeps its ID, a track lost
standing is re-entered; and each of its parameters changes what a scripted case gives."""

from __future__ import annotations

import numpy as np
import pytest

from handover.engine import HandoverEngine
from handover.records import Observation
from handover.identity import IdentityParams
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
    rules = params.identity
    for gap_m in (rules.continuation_along_m + 0.4 * rules.continuation_unknown_speed_mps + 1,
                  -rules.continuation_along_m - 1):
        stub, successor = _gids_of_a_stub_then_its_successor(params, gap_m)
        assert stub == "uav1-1" and successor == "uav1-2", gap_m


def test_without_the_unknown_speed_allowance_the_stub_breaks():
    params = HandoverParams.from_mapping({"continuation_unknown_speed_mps": 0.0})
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


def _continue_then_see_again(returning_x: float, params: HandoverParams = HandoverParams()
                             ) -> tuple[str, str]:
    """Car 1 stands at x 60 and is lost; track 2 starts beside where it stood and continues
    it; 0.5 s later track 2 is lost in turn and track 1 is seen again at ``returning_x``."""
    engine = HandoverEngine("uav1", swarm(), params)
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


def _gids_at_the_frame_edge(x: float, speed: float, new_x: float,
                            params: HandoverParams = HandoverParams()) -> tuple[str, str]:
    """uav1's calibrated view ends at x 200 (eastbound exit). Car 1, last seen at ``x``
    with ``speed``, is lost; 0.5 s later a new track starts at ``new_x`` in its lane."""
    engine = HandoverEngine("uav1", swarm(), params)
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
    live_successor: bool = False, seen_s: float = 1.0, params: HandoverParams = HandoverParams(),
) -> tuple[str | None, str | None]:
    """Car 1 stands at ``x`` in the first eastbound lane (creeping at ``speed``) for
    ``seen_s`` and is lost; ``lost_s`` later track 2 starts at ``new_x``. With
    ``live_successor`` the car drove on first and track 3 continued it; it is still seen.
    Runs long enough for every entry to be decided without an upstream (its wait runs out)."""
    engine = HandoverEngine(agent, swarm(), params)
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
    late = _standing_then_new_track("uav1", x=60.0, lost_s=params.identity.reentry_window_s + 1,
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


def _gids_of_a_break(params: HandoverParams, lost_s: float, along_m: float = 0.0,
                     across_m: float = 0.0) -> tuple[str, str]:
    """Car 1 drives east at 10 m/s and is lost; ``lost_s`` later track 2 starts ``along_m``
    ahead of where it should be by then and ``across_m`` beside it."""
    engine = HandoverEngine("uav1", swarm(), params)
    y = EAST_LANES[0]
    for k in range(5):
        engine.step([Observation(1, 60.0 + k, y, 10.0, 0.0)], [], 10.0 + 0.1 * k)
    due_x = 64.0 + 10.0 * lost_s
    engine.step([Observation(2, due_x + along_m, y + across_m, 10.0, 0.0)], [], 10.4 + lost_s)
    return engine.gid_of(1), engine.gid_of(2)


def _gids_of_a_track_lost_heading_across(seen_s: float) -> tuple[str, str]:
    """Car 1, seen for ``seen_s``, heads 17 degrees across the road at 5 m/s and is lost;
    1.3 s later track 2 starts where that heading puts it, 1.9 m across from its lane."""
    engine = HandoverEngine("uav1", swarm(), HandoverParams())
    heading, speed = -0.3, 5.0
    frames = round(seen_s / 0.1) + 1
    for k in range(frames):
        travel = speed * 0.1 * k
        engine.step([Observation(1, 60.0 + travel * np.cos(heading),
                                 EAST_LANES[0] + travel * np.sin(heading), speed, heading)],
                    [], 10.0 + 0.1 * k)
    last_t, travel = 10.0 + 0.1 * (frames - 1), speed * (0.1 * (frames - 1) + 1.3)
    engine.step([Observation(2, 60.0 + travel * np.cos(heading),
                             EAST_LANES[0] + travel * np.sin(heading), speed, heading)],
                [], round(last_t + 1.3, 6))
    return engine.gid_of(1), engine.gid_of(2)


def test_a_young_track_is_predicted_along_its_road_not_its_first_heading():
    # Two boxes' heading (a car entering at the frame edge, under compass jitter) is noise:
    # the new track it would lead to is another car, a lane over. Seen for 1.5 s, the same
    # heading is a lane change, and the new track continues it.
    assert _gids_of_a_track_lost_heading_across(seen_s=0.1) == ("uav1-1", "uav1-2")
    assert _gids_of_a_track_lost_heading_across(seen_s=1.5) == ("uav1-1", "uav1-1")


def _gids_after_a_restart(params: HandoverParams, gap_s: float, along_m: float = 0.0,
                          across_m: float = 0.0, speed: float = 10.0,
                          new_ids: tuple[int, ...] = (2,)) -> tuple[str, ...]:
    """Car 1 drives east in uav1's view for 1 s and gets its ID; uav1 is killed, and its
    restart (an engine given the journal's last sightings) sees new track 2 start ``gap_s``
    later, ``along_m`` ahead of where the car should be by then and ``across_m`` beside it
    (and ``new_ids`` beyond 2 at the same spot). The new engine's own IDs stay ``uav1-<n>``
    here, so that a new ID reads ``uav1-2``."""
    y = EAST_LANES[0]
    before = HandoverEngine("uav1", swarm(), params)
    for k in range(10):
        before.step([Observation(1, 40.0 + speed * 0.1 * k, y, speed, 0.0)], [], 10.0 + 0.1 * k)
    after = HandoverEngine("uav1", swarm(), params, journaled=tuple(before.last_seen()))
    due_x = 40.0 + speed * (0.9 + gap_s)
    after.step([Observation(i, due_x + along_m, y + across_m, speed, 0.0) for i in new_ids],
               [], 10.9 + gap_s)
    return (before.gid_of(1), *(after.gid_of(i) for i in new_ids))


def _with(**identity) -> HandoverParams:
    """The default parameters but ``identity``'s, set as a swarm file's flat keys."""
    return HandoverParams.from_mapping(identity)


CONTINUED, NEW_ID = ("uav1-1", "uav1-1"), ("uav1-1", "uav1-2")

# Per identity parameter: a scripted case the default continues (or re-enters), and a value of
# that parameter under which the same case gets a new ID.
CASES = {
    "continuation_window_s": (lambda p: _gids_of_a_break(p, lost_s=1.5), 1.0),
    "continuation_along_m": (lambda p: _gids_of_a_break(p, lost_s=0.5, along_m=7.5), 4.0),
    "continuation_along_s": (lambda p: _gids_of_a_break(p, lost_s=0.5, along_m=7.5), 0.1),
    "continuation_lateral_m": (lambda p: _gids_of_a_break(p, lost_s=0.5, across_m=1.0), 0.5),
    "continuation_unknown_speed_mps": (
        lambda p: _gids_of_a_stub_then_its_successor(p, gap_m=6.8), 0.0),
    "continuation_edge_m": (
        lambda p: _gids_at_the_frame_edge(x=199.0, speed=3.0, new_x=199.3, params=p), 0.5),
    "continuation_edge_along_m": (
        lambda p: _gids_at_the_frame_edge(x=199.0, speed=3.0, new_x=199.3, params=p), 0.2),
    "reentry_window_s": (
        lambda p: _standing_then_new_track("uav1", 60.0, lost_s=12.0, new_x=60.8, params=p),
        10.0),
    "reentry_max_speed_mps": (
        lambda p: _standing_then_new_track("uav1", 60.0, lost_s=5.0, new_x=60.0, speed=1.5,
                                           params=p), 1.0),
    "reentry_along_m": (
        lambda p: _standing_then_new_track("uav1", 60.0, lost_s=5.0, new_x=64.0, params=p),
        3.0),
    "restart_window_s": (lambda p: _gids_after_a_restart(p, gap_s=12.0, speed=2.0), 10.0),
    "restart_speed_error_mps": (lambda p: _gids_after_a_restart(p, gap_s=5.0, along_m=10.0),
                                0.0),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_identity_parameter_decides_its_case(name):
    case, breaking_value = CASES[name]
    assert case(HandoverParams()) == CONTINUED
    assert case(_with(**{name: breaking_value})) == NEW_ID


def test_a_flicker_is_one_vehicle_only_within_a_lane_of_the_successor():
    # Track 1 comes back 0.2 m from its successor: one vehicle at the default lateral 1.5 m,
    # two (the successor gets a new ID) when a lane is taken to be 0.1 m.
    assert _continue_then_see_again(60.1) == CONTINUED
    assert _continue_then_see_again(60.1, _with(continuation_lateral_m=0.1)) == NEW_ID


def test_the_identity_keys_stay_flat_in_the_handover_table():
    params = HandoverParams.from_mapping({"mode": "paper", "reentry_window_s": 12.0})
    assert params.mode == "paper" and params.identity.reentry_window_s == 12.0
    assert HandoverParams().identity == IdentityParams()
    with pytest.raises(ValueError, match="handover continuation_window_s must be finite"):
        HandoverParams.from_mapping({"continuation_window_s": -1.0})
    with pytest.raises(ValueError, match="unknown handover parameter.*: identity"):
        HandoverParams.from_mapping({"identity": {}})


def test_a_re_found_track_changed_vehicles_past_its_off_course_allowance():
    # 2 m off course after 0.5 s lost: past the default 1.5 m + 0.5 m/s, within either raised.
    off, lost = np.array([2.0, np.nan]), np.array([0.5, 0.5])
    assert IdentityParams().changed_vehicle(off, lost).tolist() == [True, False]
    assert not IdentityParams(refound_off_course_m=2.0).changed_vehicle(off, lost).any()
    assert not IdentityParams(refound_off_course_mps=1.0).changed_vehicle(off, lost).any()


def test_the_young_track_rule_counts_frames_at_the_frame_rate():
    assert IdentityParams().young_frames(10.0) == 10
    assert IdentityParams(young_track_s=0.5).young_frames(30.0) == 15


def test_a_restarted_agent_takes_its_vehicles_back_where_they_should_be():
    # 5 s after its last sighting at 10 m/s, 50 m on: the gate along the road is 6 m + 0.3 s
    # of travel + 1 m/s of the outage (14 m), across it 1.5 m.
    assert _gids_after_a_restart(HandoverParams(), gap_s=5.0) == CONTINUED
    assert _gids_after_a_restart(HandoverParams(), gap_s=5.0, along_m=-13.0) == CONTINUED
    assert _gids_after_a_restart(HandoverParams(), gap_s=5.0, along_m=15.0) == NEW_ID
    assert _gids_after_a_restart(HandoverParams(), gap_s=5.0, across_m=2.0) == NEW_ID


def test_a_journaled_id_is_taken_back_once_and_not_from_out_of_view():
    # Two new tracks where the car should be: the first takes its ID, the second is another.
    assert _gids_after_a_restart(HandoverParams(), gap_s=5.0, new_ids=(2, 3)) == (
        "uav1-1", "uav1-1", "uav1-3")
    # At 15 m/s for 10 s the car is past uav1's edge (x 200): whatever starts at 195 is
    # another vehicle, though within the gate along the road.
    assert _gids_after_a_restart(HandoverParams(), gap_s=10.0, speed=15.0,
                                 along_m=-8.5) == NEW_ID


def test_without_a_journal_nothing_is_taken_back():
    engine = HandoverEngine("uav1", swarm(), HandoverParams())
    engine.step([Observation(2, 99.0, EAST_LANES[0], 10.0, 0.0)], [], 15.9)
    assert engine.gid_of(2) == "uav1-2" and engine.last_seen()[0].gid == "uav1-2"
