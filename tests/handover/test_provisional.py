"""Provisional IDs through the engines: every vehicle shows an ID from its first frame, and a
wrong first guess is corrected by the decision, with a ``Correction`` published."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handover.engine import HandoverEngine
from handover.records import Observation
from handover.messages import Correction, Offer, TrackUpdate, Watermark
from handover.params import HandoverParams
from sim_fleet.evaluation.inprocess import run_in_process
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, swarm

Y = EAST_LANES[0]
SPEED = 10.0


def one_track(now: float) -> list[Observation]:
    """uav2's track 1 of a car from x 150.5 at 10 s."""
    return [Observation(1, 150.5 + SPEED * (now - 10.0), Y, SPEED, 0.0)] if now >= 10.0 else []


def uav2_alone(params: HandoverParams, offers: list[tuple[str, float, float]],
               tracks=one_track) -> tuple[list, list, list]:
    """uav2 alone, fed uav1's offers ``(gid, t, x)`` of cars in the first lane at 10 m/s, a
    watermark every frame, and its own ``tracks(now)``; returns the (t, gid, provisional)
    its track updates showed, its corrections and its assignments."""
    topology = swarm()
    engine = HandoverEngine("uav2", topology, replace(params, track_update_interval_s=FRAME_S))
    y_rel = float(topology.road.y_rel(Y))
    shown, corrections, sent = [], [], 0
    for k in range(90):
        now = round(9.0 + FRAME_S * k, 6)
        inbox: list[Offer | Watermark] = []
        for gid, t, x in offers:
            if t == now:
                sent += 1
                inbox.append(Offer("uav1", "uav2", sent, gid, "eastbound", t, t, x, y_rel,
                                   SPEED, 0.0))
        inbox.append(Watermark("uav1", now, {"uav2": sent}))
        for message in engine.step(tracks(now), inbox, now):
            if isinstance(message, TrackUpdate):
                shown += [(message.t, s.gid, bool(s.provisional)) for s in message.tracks]
            elif isinstance(message, Correction):
                corrections.append(message)
    return shown, corrections, engine.take_assignments()


# A car 6 m behind the entering one (predicted 6 m off: cost 0.48, under a new ID's 0.5) is
# all uav2 knows on the entry's first frame; the entering car's own offer comes 0.2 s later
# (uav1 lost it behind a truck until then), and fits exactly.
BEHIND = ("uav1-9", 9.0, 150.5 - 6.0 - SPEED * 1.0)
EARLY = HandoverParams(first_horizon_s=0.5)  # decided within about a second
OWN_LATE = ("uav1-1", 10.2, 152.5)


def test_a_vehicle_shows_the_best_candidate_from_its_first_frame_until_its_decision():
    shown, corrections, (assignment,) = uav2_alone(HandoverParams(), [("uav1-1", 9.5, 145.5)])
    first_t, first_gid, first_provisional = shown[0]
    assert (first_t, first_gid, first_provisional) == (10.0, "uav1-1", True)
    assert assignment.gid == assignment.provisional == "uav1-1"
    assert all(provisional == (t < assignment.t_decided) for t, _, provisional in shown)
    assert {gid for _, gid, _ in shown} == {"uav1-1"}
    assert corrections == []


def test_a_wrong_first_guess_is_corrected_by_the_decision_and_published():
    shown, corrections, (assignment,) = uav2_alone(EARLY, [BEHIND, OWN_LATE])
    assert shown[0] == (10.0, "uav1-9", True)  # the only candidate on the first frame
    assert (assignment.gid, assignment.provisional, assignment.upstream) == (
        "uav1-1", "uav1-9", "uav1")
    (correction,) = corrections
    assert (correction.sender, correction.local_id, correction.provisional, correction.gid,
            correction.t_entry, correction.t) == ("uav2", 1, "uav1-9", "uav1-1", 10.0,
                                                  assignment.t_decided)
    after = [(gid, provisional) for t, gid, provisional in shown if t >= assignment.t_decided]
    assert after and set(after) == {("uav1-1", False)}


def test_with_no_candidate_the_provisional_id_is_the_one_it_would_be_minted():
    shown, corrections, (assignment,) = uav2_alone(HandoverParams(provisional_wait_s=0.0), [])
    assert shown[0] == (10.0, "uav2-1", True)
    assert (assignment.gid, assignment.provisional) == ("uav2-1", "uav2-1")
    assert corrections == []


def test_a_track_continuing_a_waiting_entry_shows_its_guess_and_is_corrected_with_it():
    """uav2 loses track 1 after 0.3 s and continues it as track 2 before the decision."""
    def broken(now: float) -> list[Observation]:
        local_id = 1 if now < 10.35 else 2
        return [replace(o, local_id=local_id) for o in one_track(now)]

    shown, corrections, assignments = uav2_alone(HandoverParams(), [BEHIND, OWN_LATE], broken)
    assert (10.4, "uav1-9", True) in [(round(t, 6), g, p) for t, g, p in shown]
    assert {(a.local_id, a.gid, a.provisional) for a in assignments} == {
        (1, "uav1-1", "uav1-9"), (2, "uav1-1", "uav1-9")}
    assert sorted((c.local_id, c.provisional, c.gid) for c in corrections) == [
        (1, "uav1-9", "uav1-1"), (2, "uav1-9", "uav1-1")]


@pytest.mark.parametrize("first_horizon_s", [0.5, 3.0])
def test_provisional_ids_do_not_change_the_decision(first_horizon_s):
    """The same wrong guess at the full time gate's horizon: the decision is still the
    entering car's own ID, only later."""
    params = HandoverParams(first_horizon_s=first_horizon_s)
    _, corrections, (assignment,) = uav2_alone(params, [BEHIND, OWN_LATE])
    assert assignment.gid == "uav1-1" and len(corrections) == 1
    assert assignment.t_decided == pytest.approx(10.5 + first_horizon_s, abs=0.15)


def test_the_first_decision_waits_for_first_horizon_s_in_skyrelay_mode_only():
    def latency(**changes) -> float:
        _, _, (a,) = uav2_alone(HandoverParams(**changes), [("uav1-1", 9.5, 145.5)])
        return round(a.t_decided - a.t_entry, 1)

    assert latency() == 1.0  # window end 10.5 plus the first horizon (the default, 0.5)
    assert latency(first_horizon_s=3.0) == 3.5  # ... plus the time gate
    assert latency(first_horizon_s=2.0) == 2.5
    assert latency(mode="paper") == latency(mode="paper", first_horizon_s=0.0) == 3.5


def test_the_first_horizon_never_passes_the_time_gate():
    # A file that shortens the gate (paper's 2 s) shortens the first wait with it.
    assert HandoverParams(first_horizon_s=3.0, time_gate_s=2.0).first_wait_s == 2.0
    assert HandoverParams(time_gate_s=2.0).first_wait_s == 0.5
    with pytest.raises(ValueError, match="first_horizon_s"):
        HandoverParams(first_horizon_s=-1.0)


def test_two_cars_through_three_engines_show_ids_from_their_first_frames():
    """A platoon down the corridor: each car's tracks at uav2 and uav3 show an ID on their
    first frame (its upstream's, a guess that is right), and the final IDs carry through."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    cars = [cruise(i, 0.0, 100.3 - 12.0 * i, 460.0, Y, 12.0) for i in range(2)]
    times = np.round(np.arange(0.0, 35.0, FRAME_S), 6)
    run = run_in_process(topology, HandoverParams(first_horizon_s=0.5), times,
                         lambda agent, t: trackers[agent].observe(cars, t))
    for agent in ("uav2", "uav3"):
        entries = [a for a in run.assignments[agent] if a.upstream is not None]
        assert len(entries) == 2
        for a in entries:
            assert a.provisional == a.gid  # shown from the entry on, never corrected
            assert a.t_decided - a.t_entry <= 1.1
    assert {run.gids["uav3"][a.local_id] for a in run.assignments["uav3"]} == {
        "uav1-1", "uav1-2"}



def test_a_car_in_the_overlap_on_the_first_frame_waits_for_its_offer_rather_than_show_a_new_id():
    """uav1 and uav2 both see a car at x 170 from the first frame; uav1's offer takes a
    frame over the network (0.1 s), so on that frame uav2 has no candidate. It shows
    nothing until the offer is in, then uav1's ID, never corrected; with
    ``provisional_wait_s = 0`` it shows ``uav2-1`` at once and is corrected at the decision."""
    def uav2_entry(wait_s: float):
        topology = swarm()
        trackers = ideal_trackers(topology)
        cars = [cruise(0, 0.0, 170.0, 460.0, Y, SPEED)]
        times = np.round(np.arange(0.0, 12.0, FRAME_S), 6)
        run = run_in_process(topology, HandoverParams(provisional_wait_s=wait_s), times,
                             lambda agent, t: trackers[agent].observe(cars, t),
                             InMemoryNetwork(delay_s=FRAME_S))
        (entry,) = [a for a in run.assignments["uav2"] if a.upstream is not None]
        return entry

    waited = uav2_entry(0.5)
    assert (waited.gid, waited.provisional, waited.t_entry) == ("uav1-1", "uav1-1", 0.0)
    assert waited.provisional_since == pytest.approx(FRAME_S)  # one frame without an ID
    at_once = uav2_entry(0.0)
    assert (at_once.gid, at_once.provisional, at_once.provisional_since) == (
        "uav1-1", "uav2-1", 0.0)


def test_an_entry_no_offer_comes_for_shows_its_new_id_after_provisional_wait_s():
    shown, corrections, (assignment,) = uav2_alone(HandoverParams(provisional_wait_s=0.3), [])
    assert [(round(t, 6), gid) for t, gid, _ in shown[:4]] == [
        (10.0, None), (10.1, None), (10.2, None), (10.3, "uav2-1")]
    assert (assignment.gid, assignment.provisional) == ("uav2-1", "uav2-1")
    assert assignment.provisional_since == pytest.approx(10.3) and corrections == []
