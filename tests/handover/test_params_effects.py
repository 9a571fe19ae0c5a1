"""Each handover parameter changes what a scripted case gives, the way its comment says.

Per parameter: a case through the engines (the three-drone corridor of deploy/ with ideal
trackers, or one engine fed what its upstream would send), its outcome with the defaults
and its outcome with only that parameter changed. The last test makes a new parameter that
no test names fail until it has a row here.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from handover.engine import HandoverEngine
from handover.records import Observation
from handover.messages import Offer, TrackUpdate, Watermark
from handover.params import HandoverParams
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import ScriptedVehicle, cruise, ideal_trackers
from sim_fleet.traffic.trajectories import TrajectoryTable

from corridor import EAST_LANES, FRAME_S, swarm, vehicle_gids

Y, NEXT_LANE = EAST_LANES
NEVER = 1e9  # the end of a hidden span that lasts the whole run

# uav1 offers from x 140 (the uav1->uav2 overlap, x 150..200, less offer_margin_m), uav2
# sees from x 150, and its entries start within entry_margin_m of the overlap (x 125..225).
KEPT = {1: ["uav1-1"]}
NEW_AT_UAV2 = {1: ["uav1-1", "uav2-1"]}


def _corridor(vehicles: list[ScriptedVehicle], duration_s: float, params: HandoverParams,
              first_frame_unknown: bool = False) -> dict[int, list[str]]:
    """``run_script``, optionally with trackers that, as real ones, know neither speed nor
    heading on a track's first frame."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    known: dict[str, set[int]] = {agent: set() for agent in trackers}

    def observe(agent: str, t: float) -> list[Observation]:
        observations = trackers[agent].observe(vehicles, t)
        if not first_frame_unknown:
            return observations
        fresh = {o.local_id for o in observations} - known[agent]
        known[agent] |= fresh
        return [replace(o, speed=0.0, heading=0.0, heading_known=False)
                if o.local_id in fresh else o for o in observations]

    times = np.round(np.arange(0.0, duration_s, FRAME_S), 6)
    run = run_in_process(topology, params, times, observe)
    return vehicle_gids(run, {agent: tracker.truth for agent, tracker in trackers.items()})


def swerve(speed: float, t_swerve: float, along_m: float) -> list[ScriptedVehicle]:
    """A car in the first lane swerves into the next one at ``t_swerve``, over ``along_m``,
    just after uav2 first sees it and after uav1's sample nearest that moment: the heading
    uav2 takes for the entry is off from the one offered."""
    x_swerve = 150.5 + speed * (t_swerve - 5.0)  # at x 150.5 at t 5, in uav2's view
    t_out = t_swerve + np.hypot(along_m, Y - NEXT_LANE) / speed
    x_out = x_swerve + along_m
    return [ScriptedVehicle(1, ((0.0, 150.5 - 5.0 * speed, Y), (t_swerve, x_swerve, Y),
                                (t_out, x_out, NEXT_LANE),
                                (t_out + 10.0 / speed, x_out + 10.0, NEXT_LANE)))]


def drifts_while_hidden() -> list[ScriptedVehicle]:
    """A truck hides a car from uav1 once it is offered (x 140.5); it drifts 1 m across its
    lane before uav2 sees it."""
    return [ScriptedVehicle(1, ((0.0, 100.5, Y), (4.0, 140.5, Y), (5.0, 150.5, Y - 1.0),
                                (16.0, 260.5, Y - 1.0)), hidden=(("uav1", 4.05, NEVER),))]


def stands_hidden() -> list[ScriptedVehicle]:
    """A car stops in the overlap (x 170.5) where a bridge hides it from both drones; uav2
    sees it 25 s later, still standing, then it drives off."""
    return [ScriptedVehicle(1, ((0.0, 100.5, Y), (7.0, 170.5, Y), (34.0, 170.5, Y),
                                (43.0, 260.5, Y)),
                            hidden=(("uav1", 7.5, NEVER), ("uav2", 0.0, 32.0)))]


def queue_stopped_in_overlap() -> list[ScriptedVehicle]:
    """Three cars stop 30 s in the overlap, half out of uav2's frame (uav2 sees them only
    once they go); uav1 sees them standing all along, and loses them as they go (so only
    its samples of them standing can tell uav2 who they are)."""
    cars = []
    for i, x_stop in enumerate((176.0, 168.0, 160.0)):
        t_go = 42.0 + 0.8 * i  # the queue starts from its head
        cars.append(ScriptedVehicle(
            i, ((0.0, 60.0, Y), ((x_stop - 60.0) / 10.0, x_stop, Y), (t_go, x_stop, Y),
                (t_go + (260.0 - x_stop) / 10.0, 260.0, Y)),
            hidden=(("uav2", 0.0, t_go), ("uav1", t_go, NEVER))))
    return cars


def platoon_with_head_unseen() -> list[ScriptedVehicle]:
    """Four cars 8 m apart at 12 m/s; uav1 never sees the head (car 0), so it is offered
    none: the nearest offer for it is its follower's, predicted 8 m behind."""
    return [cruise(i, 0.0, 100.3 - 8.0 * i, 260.0, Y, 12.0,
                   hidden=(("uav1", 0.0, NEVER),) if i == 0 else ()) for i in range(4)]


def brakes_while_hidden() -> list[ScriptedVehicle]:
    """A car hidden from uav1 right after it is offered at 10 m/s brakes to 6.5 m/s: uav2
    sees it 4.9 m behind where uav1's sample predicts it."""
    return [ScriptedVehicle(1, ((0.0, 100.5, Y), (4.05, 141.0, Y), (4.05 + 119.0 / 6.5, 260.0, Y)),
                            hidden=(("uav1", 4.1, NEVER),))]


def first_seen_at(x_uav1_last: float = NEVER, x_uav2_first: float = 0.0, speed: float = 10.0,
                  x0: float = 100.5, x_end: float = 260.0) -> list[ScriptedVehicle]:
    """A car from ``x0`` that uav1 loses at ``x_uav1_last`` and uav2 first sees at
    ``x_uav2_first`` (occlusions, or a misaligned overlap)."""
    hidden = (("uav1", (x_uav1_last - x0) / speed, NEVER),
              ("uav2", 0.0, (x_uav2_first - x0) / speed))
    return [cruise(1, 0.0, x0, x_end, Y, speed, hidden=hidden)]


def _uav2_with_offers(params: HandoverParams, offers: list[tuple[str, float, float, float]],
                      tracks: list[tuple[int, float, float]], speed: float) -> dict[int, str]:
    """uav2 alone, fed uav1's offers ``(gid, t, x, y)`` at their time with a watermark every
    frame, and its tracks ``(local id, t first seen at x 150.5 (or a fourth item), y)``, all
    at ``speed``."""
    topology = swarm()
    engine = HandoverEngine("uav2", topology, params)
    sent = 0
    for k in range(50):
        now = round(10.0 + FRAME_S * k, 6)
        inbox: list[Offer | Watermark] = []
        for gid, t, x, y in offers:
            if t == now:
                sent += 1
                inbox.append(Offer("uav1", "uav2", sent, gid, "eastbound", t, t, x,
                                   float(topology.road.y_rel(y)), speed, 0.0))
        inbox.append(Watermark("uav1", now, {"uav2": sent}))
        seen = [Observation(local_id, x0 + speed * (now - t), y, speed, 0.0)
                for local_id, t, y, x0 in ((*track, 150.5)[:4] for track in tracks)
                if t <= now]
        engine.step(seen, inbox, now)
    engine.flush(now)
    return {a.local_id: a.gid for a in engine.take_assignments()}


def crossed_pair(params: HandoverParams) -> dict[int, str]:
    """Two motorbikes ride side by side 1.4 m apart at 2 m/s; uav2 registers them 1.1 m
    north of where uav1 does, track 2 also 2 m further east (offsets that disagree: nothing
    to align, handover.alignment), and sees track 1 (uav1-2) 0.2 s before track 2 (uav1-1).
    Alone, track 1 fits uav1-1 best, but uav1-1 is the only fit for track 2."""
    offers = [("uav1-2", 10.0, 150.5, -2.8), ("uav1-1", 10.2, 150.5, -1.4)]
    return _uav2_with_offers(params, offers, [(1, 10.0, -2.8 + 1.12),
                                              (2, 10.2, -1.4 + 1.12, 152.5)], speed=2.0)


def born_in_a_grid_overlap(params: HandoverParams) -> tuple[list[str], float]:
    """Two drones side by side over traffic of no known road (motion frames, edges both
    ways); a car appears in their overlap (x 110) driving west, towards uav1, seen by both at once.
    Its IDs, and how long uav2 took to decide its own: 10 m behind the car lies only in
    uav2's view, so uav2 waits for no one and mints (uav1 waits for uav2 and takes its ID);
    without looking back, uav2 asks uav1 too, which mints first (the earlier drone of the
    swarm file, ``handover/wait_order.py``), and uav2 takes uav1's ID."""
    from handover.swarm_file import parse_swarm
    from sim_fleet.drones.grid_layout import build_grid_swarm_mapping, layout_grid
    from sim_fleet.traffic.real_roads import fit_motion_frames

    points = np.column_stack([np.linspace(0.0, 200.0, 50), np.zeros(50)])
    crossing = TrajectoryTable.from_unsorted(
        t=np.zeros(4), vehicle_id=np.arange(4), x=np.array([0.0, 200.0, 100.0, 100.0]),
        y=np.array([0.0, 0.0, -50.0, 50.0]), heading=np.array([0.0, np.pi, np.pi / 2, 0.0]),
        speed=np.full(4, 10.0), length=np.full(4, 4.5), width=np.full(4, 1.8),
        vehicle_class=np.full(4, "car"), lane=np.zeros(4, dtype=int),
        colour=np.zeros((4, 3), dtype=np.uint8))
    roads, zones = fit_motion_frames(crossing)
    layout = layout_grid(points, np.array([1.0, 0.0]), 2, 30.0)
    grid = parse_swarm(build_grid_swarm_mapping(roads, zones, layout, base_port=None))
    car = ScriptedVehicle(1, ((0.0, 110.0, 0.0), (11.0, 0.0, 0.0)))
    trackers = ideal_trackers(grid)
    times = np.round(np.arange(0.0, 15.0, FRAME_S), 6)
    run = run_in_process(grid, params, times, lambda agent, t: trackers[agent].observe([car], t))
    (own,) = run.assignments["uav2"]
    gids = vehicle_gids(run, {agent: tracker.truth for agent, tracker in trackers.items()})
    return gids[1], round(own.t_decided - own.t_entry, 1)


def _published_times(params: HandoverParams, kind: type, x0: float, speed: float,
                     frames: int) -> list[float]:
    """When uav1 publishes messages of ``kind`` about one car it follows from ``x0``."""
    engine = HandoverEngine("uav1", swarm(), params)
    times = []
    for k in range(frames):
        now = round(FRAME_S * k, 6)
        outbox = engine.step([Observation(1, x0 + speed * now, Y, speed, 0.0)], [], now)
        times += [m.t for m in outbox if isinstance(m, kind)]
    return times


def track_update_times(params: HandoverParams) -> list[float]:
    """When uav1 publishes its tracks while it follows one car for 3 s."""
    return _published_times(params, TrackUpdate, 50.0, 10.0, 30)


def offer_sample_times(params: HandoverParams) -> list[float]:
    """When uav1 samples a car driving through its overlap with uav2 (x 150..200) at 30 m/s."""
    return _published_times(params, Offer, 150.0, 30.0, 20)


Case = Callable[[HandoverParams], object]

# name: (case, changed value, outcome with the defaults, outcome with the changed value)
CASES: dict[str, tuple[Case, float, object, object]] = {
    # The direction gate: 25 deg off passes cos > 0.5, not cos > 0.95 (18 deg).
    "cos_direction_min": (lambda p: _corridor(swerve(10.0, 5.2, 7.5), 16.0, p),
                          0.95, KEPT, NEW_AT_UAV2),
    # A 67 deg swerve at 2 m/s fails the direction gate, but only once a heading at that
    # speed is trusted.
    "heading_min_speed_mps": (lambda p: _corridor(swerve(2.0, 5.1, 1.5), 15.0, p),
                              1.0, KEPT, NEW_AT_UAV2),
    # 1 m across is 0.07 of the road's width: inside the 0.15 gate, outside 0.05.
    "lateral_gate": (lambda p: _corridor(drifts_while_hidden(), 16.0, p),
                     0.05, KEPT, NEW_AT_UAV2),
    # Standing, the offer lives 50 m / 0.5 m/s = 100 s; capped at 20 s it is gone at 25 s.
    "ttl_max_s": (lambda p: _corridor(stands_hidden(), 45.0, p), 20.0, KEPT, NEW_AT_UAV2),
    # A floor of 2.5 m/s gives the standing car 20 s of TTL (and 8 s of calibration slack).
    "slow_reference_mps": (lambda p: _corridor(stands_hidden(), 45.0, p),
                           2.5, KEPT, NEW_AT_UAV2),
    # 8 m to clear at 0.5 m/s: 16 s of TTL, short of the 25 s the car stood.
    "ttl_clear_distance_m": (lambda p: _corridor(stands_hidden(), 45.0, p),
                             8.0, KEPT, NEW_AT_UAV2),
    # Refreshed every second, the offers of the standing queue stay current; sampled every
    # 45 s, their last sample is 30 s older than the entries, past the time gate.
    "refresh_interval_s": (
        lambda p: _corridor(queue_stopped_in_overlap(), 70.0, p), 45.0,
        {0: ["uav1-1"], 1: ["uav1-2"], 2: ["uav1-3"]},
        {0: ["uav1-1", "uav2-1"], 1: ["uav1-2", "uav2-2"], 2: ["uav1-3", "uav2-3"]}),
    # 8 m behind costs 0.64 > new_id_cost at the default weight: the unseen head gets a new
    # ID. At 0.04 per metre it costs 0.32: the head takes its follower's ID, and every car
    # of the platoon shifts onto its follower's.
    "longitudinal_weight_per_m": (
        lambda p: _corridor(platoon_with_head_unseen(), 20.0, p), 0.04,
        {0: ["uav2-1"], 1: ["uav1-1"], 2: ["uav1-2"], 3: ["uav1-3"]},
        {0: ["uav1-1"], 1: ["uav1-1", "uav1-2"], 2: ["uav1-2", "uav1-3"],
         3: ["uav1-3", "uav2-4"]}),
    # Predicted 4.9 m off: inside the 40 m gate, outside a 3 m one.
    "longitudinal_gate_m": (lambda p: _corridor(brakes_while_hidden(), 20.0, p),
                            3.0, KEPT, NEW_AT_UAV2),
    # The same car costs 0.39: less than a new ID at 0.5, more than one at 0.3.
    "new_id_cost": (lambda p: _corridor(brakes_while_hidden(), 20.0, p),
                    0.3, KEPT, NEW_AT_UAV2),
    # A car uav2 first sees 15 m past the overlap is an entry within 25 m of it, not 10 m.
    "entry_margin_m": (lambda p: _corridor(first_seen_at(x_uav2_first=215.0), 20.0, p),
                       10.0, KEPT, NEW_AT_UAV2),
    # A car uav1 loses 4 m before the overlap was offered within 10 m of it, not 0 m.
    "offer_margin_m": (lambda p: _corridor(first_seen_at(x_uav1_last=146.0), 20.0, p),
                       0.0, KEPT, NEW_AT_UAV2),
    # A misaligned overlap: a car crawling at 2 m/s is unseen for 4.5 s between the drones;
    # 20 m of slack widens its time gate to 3 + 20 / 2 = 13 s, no slack leaves 3 s.
    "calibration_slack_m": (
        lambda p: _corridor(first_seen_at(141.0, 151.0, 2.0, 120.5, 170.0), 30.0, p),
        0.0, KEPT, NEW_AT_UAV2),
    # The same crawl, tracked as real trackers do: no speed on the first frame. The entry
    # takes its speed (and so its widened time gate) from the frames that follow within
    # entry_settle_s; from the first frame alone it has none, and the plain 3 s gate.
    "entry_settle_s": (
        lambda p: _corridor(first_seen_at(141.0, 151.0, 2.0, 120.5, 170.0), 30.0, p,
                            first_frame_unknown=True),
        0.05, KEPT, NEW_AT_UAV2),
    "entry_backtrack_m": (born_in_a_grid_overlap, 0.0, (["uav2-1"], 1.0),
                          (["uav1-1"], 1.1)),
    # At 25 m/s the car drives 10 m in 0.4 s: sampled that often, not once a second.
    "refresh_distance_m": (offer_sample_times, 1000.0, [0.0, 0.4, 0.8, 1.2, 1.6],
                           [0.0, 1.0]),
    # Within one 0.5 s window the pair is assigned jointly, each to its own ID; in 0.1 s
    # windows track 1 is decided alone first and takes uav1-1, leaving track 2 a new ID.
    "joint_window_s": (crossed_pair, 0.1, {1: "uav1-2", 2: "uav1-1"},
                       {1: "uav1-1", 2: "uav2-2"}),
    # Tracks are published from the first frame on, once per interval.
    "track_update_interval_s": (track_update_times, 0.5, [0.0, 1.0, 2.0],
                                [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_parameter_changes_its_case_as_documented(name):
    case, changed, default_outcome, changed_outcome = CASES[name]
    assert case(HandoverParams()) == default_outcome
    assert case(replace(HandoverParams(), **{name: changed})) == changed_outcome


def test_a_zero_track_update_interval_publishes_no_track_updates():
    assert track_update_times(HandoverParams(track_update_interval_s=0.0)) == []


def test_every_parameter_no_other_test_names_has_a_case():
    tests = Path(__file__).resolve().parents[1]
    others = "\n".join(path.read_text() for path in sorted(tests.rglob("*.py"))
                       if path.name != Path(__file__).name)
    names = {f.name for f in fields(HandoverParams)}
    unnamed = {name for name in names if not re.search(rf"\b{name}\b", others)}
    assert unnamed <= set(CASES), sorted(unnamed - set(CASES))
    assert set(CASES) <= names


def test_a_negative_direction_gate_is_a_valid_cosine_and_one_past_minus_one_is_refused():
    assert HandoverParams(cos_direction_min=-0.5).cos_direction_min == -0.5  # 120 deg apart
    with pytest.raises(ValueError, match=r"cos_direction_min must be in \[-1, 1\], got -1.5"):
        HandoverParams(cos_direction_min=-1.5)
