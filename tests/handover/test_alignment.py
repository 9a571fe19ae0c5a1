"""Online alignment of an upstream's offers with a drone's own view (handover/alignment.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from handover.alignment import EdgeAlignment, FrameShift, Offset, fit_offset
from handover.matching import Entry
from handover.params import HandoverParams
from handover.road_calibration import rotate
from handover.upstream_alignments import UpstreamAlignments
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

from corridor import EAST_LANES, FRAME_S, WEST_LANES, swarm, vehicle_gids


def pairs_of(true_ds: float, a: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """Rows t, s own, ds, dd, vehicle: 10 vehicles sampled 4 times each across the overlap,
    each also paired with the car 8 m ahead in its queue and with two strangers."""
    rows = []
    for vehicle in range(10):
        for k in range(4):
            s = 155.0 + 12.0 * k + rng.normal(0.0, 1.0)
            noise = rng.normal(0.0, 0.1, 2)
            rows.append((vehicle + k, s, true_ds + noise[0], a + b * (s - 175.0) + noise[1],
                         vehicle))
            if vehicle < 8:
                rows.append((vehicle + k, s, true_ds + 8.0 + noise[0] + rng.normal(0.0, 0.5),
                             a + b * (s - 175.0) + noise[1], vehicle))
            for _ in range(2):
                rows.append((vehicle + k, s, rng.uniform(-15, 15), rng.uniform(-15, 15), vehicle))
    return np.array(rows)


@pytest.mark.parametrize("true_ds, a, b", [(2.0, 3.0, 0.05), (-1.0, -8.5, -0.03), (0.0, 0.0, 0.0)])
def test_the_offset_most_vehicles_share_is_found_among_queue_gaps_and_strangers(true_ds, a, b):
    offset = fit_offset(pairs_of(true_ds, a, b, np.random.default_rng(5)))
    assert offset is not None and offset.vehicles == 10
    assert offset.ds == pytest.approx(true_ds, abs=0.15)
    for s in (155.0, 175.0, 195.0):
        assert offset.dd(s) == pytest.approx(a + b * (s - 175.0), abs=0.2)


def test_no_estimate_without_agreeing_pairs():
    rng = np.random.default_rng(1)
    strangers = np.column_stack([np.arange(6.0), rng.uniform(150, 200, 6),
                                 rng.uniform(-15, 15, 6), rng.uniform(-15, 15, 6), np.arange(6)])
    assert fit_offset(strangers) is None
    assert fit_offset(strangers[:1]) is None


def test_offer_samples_pair_with_own_observations_at_their_time_and_heading():
    edge = EdgeAlignment()
    for k in range(5):
        t = 10.0 + k
        # Own: the vehicle 3 m further and 2 m to the left; a car the other way beside it.
        edge.observe(t, [(0, 0.0, 160.0 + 10.0 * k + 3.0, -3.25), (0, 3.1, 160.0 + 10.0 * k, 3.0)])
        edge.offer("uav1-1", t, 0, 0.05, 160.0 + 10.0 * k, -5.25)
        edge.offer("uav1-1", t, 0, 0.05, 160.0 + 10.0 * k, -5.25)  # delivered twice: once
    edge.observe(20.0, [])
    offset = edge.estimate_for(20.0, 20.0)
    assert offset is not None and offset.inliers == 5
    assert (offset.ds, offset.dd(180.0)) == pytest.approx((3.0, 2.0), abs=1e-9)



@pytest.mark.parametrize("speed, pairs", [(25.0, 5), (0.0, 0)])
def test_a_moving_vehicle_pairs_up_to_its_clocks_offset_along_a_stopped_one_within_5_m(
        speed, pairs):
    # Drone clocks 400 ms apart put a car at 25 m/s 10 m along: still paired, so the
    # estimate absorbs it; a stopped car 10 m along is another car of its queue.
    edge = EdgeAlignment()
    for k in range(5):
        t = 10.0 + k
        edge.observe(t, [(0, 0.0, 160.0 + 2.0 * k + 10.0, -5.25)])
        edge.offer("uav1-1", t, 0, 0.0, 160.0 + 2.0 * k, -5.25, speed=speed)
    edge.observe(20.0, [])
    offset = edge.estimate_for(20.0, 20.0)
    assert (offset.inliers if offset else 0) == pairs
    if pairs:
        assert offset.ds == pytest.approx(10.0, abs=1e-9)


def test_a_restart_follows_the_alignment_of_the_run_before():
    # A restarted agent (its journal's estimate): before its first pair it corrects with the
    # restored offset, not with none, and its first checkpoints follow it, not a false lock
    # that the first pairs of a neighbouring lane would vote for.
    restored = Offset(ds=3.0, a=-1.5, b=0.0, s0=180.0, inliers=40, vehicles=8)
    fresh, restarted = EdgeAlignment(), EdgeAlignment(restored)
    assert fresh.estimate_for(20.0, 20.0) is None
    assert restarted.estimate_for(20.0, 20.0) == restored
    for edge in (fresh, restarted):
        for k in range(3):  # one vehicle, paired with its neighbour one lane over
            t = 21.0 + k
            edge.observe(t, [(0, 0.0, 160.0 + 10.0 * k + 3.0, -1.75)])
            edge.offer("uav1-1", t, 0, 0.0, 160.0 + 10.0 * k, -5.25)
        edge.observe(26.0, [])
    assert fresh.estimate_for(26.0, 26.0).dd(180.0) == pytest.approx(3.5)  # the lane's gap
    assert restarted.estimate_for(26.0, 26.0) == restored  # locked: no pair near it, kept


def _paired(edge: EdgeAlignment, gid: str, t: float, s: float, ds: float, dd: float) -> None:
    """One offer sample of ``gid`` and the own observation ``(ds, dd)`` from it."""
    edge.observe(t, [(0, 0.0, s + ds, -5.25 + dd)])
    edge.offer(gid, t, 0, 0.0, s, -5.25)


def test_a_restart_carries_the_estimate_and_its_pairs_by_how_this_drone_moved_its_frame():
    # Locked on 6 vehicles at (2, 1); the drone then corrects its own pose, which moves its
    # positions here 0.5 m along and 1 m across: the first pairs after it are one vehicle's
    # (two samples) at the new offset and two vehicles' of the next lane over. Told of the
    # move, the estimate and the six vehicles' pairs move with it; not told, those pairs
    # outvote the one vehicle at the new offset.
    shift = FrameShift(ds=0.5, dd0=-1.0, db=0.0, s0=175.0)
    estimates = {}
    for told in (True, False):
        edge = EdgeAlignment()
        for v in range(6):
            _paired(edge, f"uav1-{v}", 10.0 + v, 160.0 + 5.0 * v, 2.0, 1.0)
        edge.observe(17.0, [])
        assert edge.estimate_for(17.0, 17.0).vehicles == 6
        if told:
            edge.restart(18.5, shift)
        for t in (19.0, 19.5):
            _paired(edge, "uav1-10", t, 170.0, 2.5, 0.0)
        for v in (11, 12):
            _paired(edge, f"uav1-{v}", 19.0 + 0.1 * (v - 10), 160.0, 2.5 + 1.5, 3.5)
        edge.observe(21.0, [])
        estimates[told] = edge.estimate_for(20.0, 21.0)
    assert (estimates[True].ds, estimates[True].dd(175.0)) == pytest.approx((2.5, 0.0), abs=1e-6)
    assert estimates[True].vehicles == 7
    assert (estimates[False].ds, estimates[False].dd(175.0)) == pytest.approx((2.0, 1.0), abs=1e-6)


def test_a_run_s_first_moves_keep_its_first_pairs():
    # No estimate yet: one vehicle paired once, then the drone's first own correction moves
    # its positions 0.5 m along and 1 m across, then the same vehicle pairs again at the new
    # offset. The pair before, moved, and the one after make the two an estimate needs.
    edge = EdgeAlignment()
    _paired(edge, "uav1-0", 1.0, 160.0, 2.0, 1.0)
    edge.restart(1.5, FrameShift(ds=0.5, dd0=-1.0, db=0.0, s0=175.0))
    _paired(edge, "uav1-0", 1.8, 170.0, 2.5, 0.0)
    edge.observe(2.1, [])
    offset = edge.estimate_for(2.0, 2.1)
    assert offset is not None and offset.inliers == 2
    assert (offset.ds, offset.dd(170.0)) == pytest.approx((2.5, 0.0), abs=1e-6)


def _paired_in(edge: EdgeAlignment, gid: str, t: float, s: float, ds: float, dd: float,
               frame: tuple[float, float]) -> None:
    """``_paired``, the offer sample taken in the upstream's own ``frame``."""
    edge.observe(t, [(0, 0.0, s + ds, -5.25 + dd)])
    edge.offer(gid, t, 0, 0.0, s, -5.25, frame=frame)


@pytest.mark.parametrize("followed", [True, False])
def test_an_upstream_that_moves_its_own_frame_keeps_the_estimate_true(followed):
    # Six vehicles agree on (2, 1) while uav1 has no correction of its own; at 18.5 s uav1
    # takes a lateral offset of 1 m out of its positions on the road (it had put the
    # centreline 1 m left), so its vehicles' d drops by 1 m and own minus upstream is (2, 2)
    # from then on, which one vehicle's two samples show. Followed through its offers'
    # frames (the swarm's own road and uav1's station), the pairs before are moved with it;
    # taken as one frame, the six outvote the one and the estimate stays 1 m off.
    topology = swarm()
    edge_12 = next(e for e in topology.edges if (e.source, e.target) == ("uav1", "uav2"))
    station = topology.agents["uav1"].pose
    alignments = UpstreamAlignments(topology.map, {"uav1": edge_12.polygon},
                                    pivots={"uav1": (station.x, station.y)} if followed else {})
    edge = alignments.edges["uav1"]
    for v in range(6):
        _paired_in(edge, f"uav1-{v}", 10.0 + v, 160.0 + 5.0 * v, 2.0, 1.0, (0.0, 0.0))
    edge.observe(17.0, [])
    assert edge.estimate_for(17.0, 17.0).dd(175.0) == pytest.approx(1.0)
    for t in (19.0, 19.5):
        _paired_in(edge, "uav1-10", t, 170.0, 2.0, 2.0, (0.0, 1.0))
    edge.observe(21.0, [])
    offset = edge.estimate_for(20.0, 21.0)
    assert offset.ds == pytest.approx(2.0, abs=0.01)
    assert offset.dd(175.0) == pytest.approx(2.0 if followed else 1.0, abs=0.01)


@pytest.mark.parametrize("heading, zone", [(None, "westbound"), (math.pi, "eastbound")])
def test_a_standing_entry_takes_its_side_in_its_upstreams_frame(heading, zone):
    # uav1 sees everything 1.5 m further south than uav2 does: a westbound car standing in
    # the inner lane (1.3 m north of the centreline for uav2) stands 0.2 m south of it here,
    # on the eastbound side. With no heading its zone is its side, which the correction into
    # uav2's frame puts north again; a heading, not the side, decides a moving car's zone
    # (within the zoning's deadband), which is kept.
    topology = swarm()
    edge_21 = next(e for e in topology.edges if (e.source, e.target) == ("uav2", "uav1"))
    restored = Offset(ds=0.0, a=-1.5, b=0.0, s0=175.0, inliers=40, vehicles=8)
    alignments = UpstreamAlignments(topology.map, {"uav2": edge_21.polygon}, {"uav2": restored})
    scale = topology.map.frame(0).lateral_scale_m
    entry = Entry(7, 20.0, 175.0, -0.2 / scale, "eastbound", heading, 0.0, 1, ("uav2",), 0)
    corrected = alignments.correct(entry, 20.0, 20.0)
    assert corrected.y_rel * scale == pytest.approx(1.3)
    assert corrected.zone == zone
    assert corrected.direction == topology.map.zones.direction_of(zone)


def test_a_lock_moves_only_where_its_recent_vehicles_agree():
    # Twelve vehicles agree on (0.5, 1) and each also pairs with a car a lane over and a car
    # length along, (1.5, 4.5): the lane's cluster has twelve vehicles too. Then eight
    # vehicles come whose own partners this drone does not see (only the lane's neighbours):
    # no recent vehicle is near the lock, but most do not agree on another offset, so it is
    # kept. Eight that all sit at (-0.5, -2.5) (a pose jumped) move it.
    def run(last_four: list[tuple[float, float]]) -> Offset:
        edge = EdgeAlignment()
        for v in range(12):
            t = 10.0 + v
            edge.observe(t, [(0, 0.0, 170.5, -5.25 + 1.0), (0, 0.0, 171.5, -5.25 + 4.5)])
            edge.offer(f"uav1-{v}", t, 0, 0.0, 170.0, -5.25)
        for v, (ds, dd) in enumerate(last_four, start=12):
            _paired(edge, f"uav1-{v}", 10.0 + v, 150.0 + 2.0 * v, ds, dd)
        edge.observe(34.0, [])
        return edge.estimate_for(32.0, 34.0)

    kept = run([(1.5 + 0.7 * k, 4.5 - 0.9 * (k % 4)) for k in range(8)])
    assert (kept.ds, kept.dd(175.0)) == pytest.approx((0.5, 1.0), abs=1e-6)
    moved = run([(-0.5, -2.5)] * 8)
    assert (moved.ds, moved.dd(175.0)) == pytest.approx((-0.5, -2.5), abs=1e-6)


def test_an_estimate_is_carried_to_its_horizon_by_the_drones_own_moves():
    # Locked at checkpoint 18 s on (2, 1); the drone moves its own frame at 18.7 s. An entry
    # decided at 19.5 s is measured in the new frame (as its horizon's correction has it),
    # so the checkpoint's estimate is carried by the move; one at 18.5 s is not.
    edge = EdgeAlignment()
    for v in range(6):
        _paired(edge, f"uav1-{v}", 10.0 + v, 160.0 + 5.0 * v, 2.0, 1.0)
    edge.observe(18.0, [])
    shift = FrameShift(ds=0.5, dd0=-1.0, db=0.0, s0=175.0)
    edge.restart(18.7, shift)
    edge.observe(20.0, [])
    before, after = edge.estimate_for(18.5, 20.0), edge.estimate_for(19.5, 20.0)
    assert (before.ds, before.dd(175.0)) == pytest.approx((2.0, 1.0))
    assert (after.ds, after.dd(175.0)) == pytest.approx((2.5, 0.0))


def carried(self, offset):
        return None


def test_a_false_lock_is_left_once_the_vehicles_since_outvote_it():
    # The first three vehicles pair only with their neighbours a lane over and a car along;
    # the next twelve pair with themselves, one in four also with a neighbour at the false
    # offset, so the lock always has a pair among the last four vehicles (it never "moved")
    # and six vehicles in all: the twelve outvote it at the last checkpoint.
    edge = EdgeAlignment()
    for v in range(3):
        _paired(edge, f"uav1-{v}", 10.0 + v, 165.0, 4.0, 3.5)
    edge.observe(13.0, [])
    assert edge.estimate_for(14.0, 14.0).dd(175.0) == pytest.approx(3.5)
    for v in range(3, 15):
        t = 15.0 + v
        own = [(0, 0.0, 165.0 - 1.5, -5.25 + 0.5)]
        if v in (6, 10, 14):
            own.append((0, 0.0, 165.0 + 4.0, -5.25 + 3.5))
        edge.observe(t, own)
        edge.offer(f"uav1-{v}", t, 0, 0.0, 165.0, -5.25)
    edge.observe(31.0, [])
    offset = edge.estimate_for(30.5, 31.0)
    assert (offset.ds, offset.dd(175.0)) == pytest.approx((-1.5, 0.5), abs=1e-6)
    assert offset.vehicles == 12


def test_a_lock_follows_its_recent_vehicles_as_the_biases_wander():
    # Ten vehicles agree on (2, 1) over 40 s; after a gap in the traffic the relative bias
    # has wandered 1.5 m each way (within FOLLOW_M), and the next five agree on (3.5, 2.5).
    # Fitted on all the window's pairs near it, the ten held it where it was; its recent
    # vehicles move it, and it keeps the strength of all ten.
    edge = EdgeAlignment()
    for v in range(10):
        _paired(edge, f"uav1-{v}", 10.0 + 4.0 * v, 160.0 + 3.0 * v, 2.0, 1.0)
    edge.observe(51.0, [])
    assert edge.estimate_for(51.0, 51.0).ds == pytest.approx(2.0)
    for v in range(10, 15):
        _paired(edge, f"uav1-{v}", 70.0 + 3.0 * (v - 10), 160.0 + 3.0 * (v - 10), 3.5, 2.5)
    edge.observe(90.0, [])
    offset = edge.estimate_for(90.0, 90.0)
    assert (offset.ds, offset.dd(175.0)) == pytest.approx((3.5, 2.5), abs=1e-6)
    assert offset.vehicles == 10


def queue_samples(rng: np.random.Generator):
    """Own observations (t, rows) and offer samples (gid, t, s, d, published_after) of a
    slow eastbound queue, 7.5 m apart, seen 2.5 m further and 1.5 m left by this drone."""
    own, offers = [], []
    for k in range(120):
        t = round(k * 0.5, 6)
        rows = []
        for car in range(12):
            s = 150.0 + 2.0 * t - 7.5 * car
            if 150.0 <= s <= 200.0:
                noise = rng.normal(0, 0.1, 2)
                rows.append((0, 0.0, s + 2.5 + noise[0], -1.75 + 1.5 + noise[1]))
                if k % 2 == 0:
                    offers.append((f"uav1-{car}", t, s, -1.75, -np.inf if car % 3 else t - 1.0))
        own.append((t, rows))
    return own, offers


def test_estimates_depend_on_data_time_not_on_the_order_offers_arrive_in():
    own, offers = queue_samples(np.random.default_rng(2))

    def run(delivery: str) -> list:
        edge, rng, estimates = EdgeAlignment(), np.random.default_rng(9), []
        pending = list(offers)
        for t, rows in own:
            if delivery == "at once":
                due = [o for o in pending if o[1] <= t]
            else:  # up to 3 s late, shuffled, some twice
                due = [o for o in pending if o[1] <= t - rng.uniform(0.0, 3.0)]
                due = [*due, *due[: len(due) // 3]]
                rng.shuffle(due)
            for o in due:
                edge.offer(o[0], o[1], 0, 0.0, o[2], o[3], o[4])
            pending = [o for o in pending if o not in due]
            edge.observe(t, rows)
            if t >= 4.0 and t % 2.0 == 0.0:  # a decision whose upstream is complete to t - 3
                estimates.append(edge.estimate_for(t - 3.0, t))
        return estimates

    at_once, late = run("at once"), run("late")
    assert at_once == late
    found = [e for e in at_once if e is not None]
    assert len(found) > 20
    assert found[-1].ds == pytest.approx(2.5, abs=0.15)
    assert found[-1].dd(175.0) == pytest.approx(1.5, abs=0.15)


def biased_run(params: HandoverParams, shift_xy: tuple[float, float], yaw_deg: float = 0.0,
               network: InMemoryNetwork | None = None, both_ways: bool = False):
    """An eastbound platoon on the outer lane (and a westbound one on the inner lane); uav2
    sees everything turned by ``yaw_deg`` about itself and ``shift_xy`` (m) off."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    cars = [cruise(i, 0.0, -20.0 - 25.0 * i, 520.0, EAST_LANES[1], 12.0) for i in range(6)]
    if both_ways:
        cars += [cruise(10 + i, 0.0, 520.0 + 20.0 * i, -20.0, WEST_LANES[0], 14.0)
                 for i in range(6)]
    pivot = (topology.agents["uav2"].pose.x, topology.agents["uav2"].pose.y)

    def observe(agent, t):
        seen = trackers[agent].observe(cars, t)
        if agent != "uav2" or not seen:
            return seen
        xy, heading = rotate(np.array([[o.x, o.y] for o in seen]),
                             np.array([o.heading for o in seen]), math.radians(yaw_deg), pivot)
        return [replace(o, x=x + shift_xy[0], y=y + shift_xy[1], heading=h)
                for o, (x, y), h in zip(seen, xy.tolist(), heading.tolist())]

    times = np.round(np.arange(0.0, 75.0, FRAME_S), 6)
    run = run_in_process(topology, params, times, observe, network)
    return vehicle_gids(run, {a: tr.truth for a, tr in trackers.items()}), run


def test_a_drone_3_m_off_keeps_every_id_only_with_the_alignment():
    shift = (2.0, 3.0)  # past the lateral gate (2.1 m), not past the centreline
    aligned, _ = biased_run(HandoverParams(), shift)
    assert all(len(ids) == 1 for ids in aligned.values()), aligned
    plain, _ = biased_run(HandoverParams(mode="paper"), shift)
    assert sum(len(ids) > 1 for ids in plain.values()) >= 5, plain


@pytest.mark.parametrize("seed", [1, 2])
def test_with_a_drone_off_the_ids_and_costs_do_not_depend_on_the_network(seed):
    # uav2 turned 2.5 degrees and 1.5 m off: its own correction and its alignment with both
    # neighbours learn from offers that arrive late, reordered and twice.
    network = InMemoryNetwork(delay_s=0.5, jitter_s=1.0, duplicate_prob=0.3, reorder=True,
                              rng=np.random.default_rng(seed))
    ids, run = biased_run(HandoverParams(), (1.0, 1.5), 2.5, both_ways=True)
    delayed_ids, delayed = biased_run(HandoverParams(), (1.0, 1.5), 2.5, network, both_ways=True)
    assert delayed_ids == ids
    # Once uav2 has seen three cars each way (its own correction), every car keeps its ID.
    assert all(len(ids[v]) == 1 for v in (3, 4, 5, 13, 14, 15)), ids
    def costs(swarm_run):  # decided in another order under delay, but the same way (the
        # offers' order, which is arrival, changes the sums' last bits)
        return {a: sorted((x.local_id, x.gid, round(x.cost, 9)) for x in items)
                for a, items in swarm_run.assignments.items()}

    assert costs(delayed) == costs(run)


def test_an_edge_warms_up_until_its_first_estimate_or_a_restored_one():
    fresh, restored = EdgeAlignment(), EdgeAlignment(Offset(1.0, 0.5, 0.0, 160.0, 4, 2))
    for edge in (fresh, restored):
        _paired(edge, "uav1-0", 1.0, 160.0, 2.0, 1.0)
        edge.observe(2.1, [])
    assert fresh.first_estimate_due(2.0, 2.1) == 4.0  # the next checkpoint's time
    assert restored.first_estimate_due(2.0, 2.1) is None
    _paired(fresh, "uav1-0", 2.5, 170.0, 2.0, 1.0)
    fresh.observe(4.1, [])
    assert fresh.first_estimate_due(4.0, 4.1) is None
    # An estimate lost later (no pairs in the window) is no warm-up: those entries wait not.
    fresh.observe(200.0, [])
    assert fresh.estimate_for(200.0, 200.0) is None
    assert fresh.first_estimate_due(200.0, 200.0) is None
    assert fresh.first_estimate_due(2.0, 200.0) == 4.0  # an earlier horizon's answer stays
