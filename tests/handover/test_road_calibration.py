"""A drone's own yaw and lateral error from its roads' traffic (handover/road_calibration.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover.road import RoadFrame
from handover.pending_entry import PendingEntry
from handover.records import Observation
from handover.matching import Entry
from handover.road_calibration import (PoseCorrection, RoadCalibration, apply,
                                       corrected_points, estimate_correction, moved,
                                       recorrected, recorrected_entry, rotate,
                                       two_way_segments)
from handover.road_network import RoadMap, RoadNetwork
from handover.zones import Zone, ZoneSet

from corridor import EAST_LANES, WEST_LANES, swarm

PIVOT = (250.0, 0.0)


def traffic(rng: np.random.Generator, east: int, west: int, east_lanes=EAST_LANES,
            west_lanes=WEST_LANES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vehicles sampled every 0.5 s across a footprint 200-300 m: ids, ground xy, headings
    (true), each in a lane of its direction, 0.2 m of lateral and 1 degree of heading noise;
    one eastbound vehicle in ten changes lanes (4 degrees off the road, either way)."""
    ids, xy, heading = [], [], []
    for v in range(east + west):
        eastbound = v < east
        lanes = east_lanes if eastbound else west_lanes
        y = lanes[v % len(lanes)]
        turn = math.radians(4.0 if v % 20 == 9 else -4.0) if eastbound and v % 10 == 9 else 0.0
        for k in range(12):
            x = 150.0 + 17.0 * k + rng.normal(0, 1.0) if eastbound else 350.0 - 17.0 * k
            ids.append(v)
            xy.append((x, y + rng.normal(0, 0.2)))
            heading.append((0.0 if eastbound else math.pi) + turn + rng.normal(0, math.radians(1)))
    return np.array(ids, float), np.array(xy), np.array(heading)


def measured(xy, heading, yaw: float, shift: tuple[float, float]):
    """What a drone with a compass off by ``yaw`` (rad) and a GNSS off by ``shift`` sees."""
    turned, h = rotate(xy, heading, yaw, PIVOT)
    return turned + np.array(shift), h


@pytest.mark.parametrize("yaw_deg, shift", [(2.5, (1.2, -1.4)), (-3.0, (-0.5, 2.0)),
                                            (1.0, (0.0, 0.8))])
def test_a_known_yaw_and_lateral_error_is_recovered(yaw_deg, shift):
    roads = swarm().map
    ids, xy, heading = traffic(np.random.default_rng(3), 20, 20)
    seen_xy, seen_h = measured(xy, heading, math.radians(yaw_deg), shift)
    correction = estimate_correction(roads, PIVOT, ids, seen_xy, seen_h, two_way_segments(roads))
    assert math.degrees(correction.yaw) == pytest.approx(yaw_deg, abs=0.25)
    # The centreline as this drone puts it: the shift across the road, and the rotation's
    # own about the pivot (none at the pivot itself).
    assert correction.lateral[0] == pytest.approx(shift[1], abs=0.3)


def test_exact_poses_give_no_correction():
    roads = swarm().map
    ids, xy, heading = traffic(np.random.default_rng(4), 20, 20)
    correction = estimate_correction(roads, PIVOT, ids, xy, heading, two_way_segments(roads))
    assert correction.yaw == 0.0 and correction.lateral == {}
    assert not correction.moves


def test_too_few_vehicles_give_no_estimate():
    roads = swarm().map
    for east, west, yaw_found in ((1, 1, False), (2, 2, True)):  # 3 vehicles, 3 per stream
        ids, xy, heading = traffic(np.random.default_rng(5), east, west)
        seen_xy, seen_h = measured(xy, heading, math.radians(3.0), (0.0, 2.0))
        correction = estimate_correction(roads, PIVOT, ids, seen_xy, seen_h,
                                         two_way_segments(roads))
        assert (correction.yaw != 0.0) == yaw_found and correction.lateral == {}


def test_one_direction_gives_the_yaw_but_no_lateral_estimate():
    roads = swarm().map
    ids, xy, heading = traffic(np.random.default_rng(6), 20, 0)
    seen_xy, seen_h = measured(xy, heading, math.radians(2.0), (0.0, 2.0))
    correction = estimate_correction(roads, PIVOT, ids, seen_xy, seen_h, two_way_segments(roads))
    assert math.degrees(correction.yaw) == pytest.approx(2.0, abs=0.25)
    assert correction.lateral == {}


def test_an_empty_inner_lane_or_a_median_gives_no_lateral_estimate():
    # Eastbound all on the outer lane: the streams' gap is 7 m, its middle no centreline.
    roads = swarm().map
    ids, xy, heading = traffic(np.random.default_rng(7), 20, 20, east_lanes=(EAST_LANES[1],))
    seen_xy, seen_h = measured(xy, heading, 0.0, (0.0, 2.0))
    assert estimate_correction(roads, PIVOT, ids, seen_xy, seen_h,
                               two_way_segments(roads)).lateral == {}


def test_a_one_way_road_has_no_two_way_segment():
    frame = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 10.5)
    one_way = RoadMap(RoadNetwork.corridor(frame), ZoneSet((Zone("east", 0, 1),)))
    assert two_way_segments(one_way) == {}
    assert two_way_segments(swarm().map) == {0: 1}  # the corridor: eastbound on the right



def frames(yaw_deg: float, shift: tuple[float, float], heading_noise_deg: float, seed: int):
    """Per 0.1 s frame (0 to 2.5 s) the observations of 12 vehicles driving at 10 m/s in
    both directions across the footprint, as a drone off by ``yaw_deg`` and ``shift``
    measures them, each frame's heading with ``heading_noise_deg`` of white noise (a
    track's first frames)."""
    rng = np.random.default_rng(seed)
    starts = [(170.0 + 15.0 * v, EAST_LANES[v % 2], 0.0) for v in range(6)]
    starts += [(330.0 - 15.0 * v, WEST_LANES[v % 2], math.pi) for v in range(6)]
    out = []
    for k in range(26):
        t = 0.1 * k
        xy = np.array([(x + 10.0 * t * math.cos(h), y) for x, y, h in starts])
        heading = np.array([h for _, _, h in starts])
        seen_xy, seen_h = measured(xy, heading, math.radians(yaw_deg), shift)
        seen_h = seen_h + rng.normal(0.0, math.radians(heading_noise_deg), len(seen_h))
        out.append((t, [Observation(v, float(p[0]), float(p[1]), 10.0, float(h),
                                    heading_known=k > 0)
                        for v, (p, h) in enumerate(zip(seen_xy, seen_h))]))
    return out


def corrections(yaw_deg, shift, heading_noise_deg, seed=0) -> dict[float, PoseCorrection]:
    calibration = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0)
    seen = {}
    for t, observations in frames(yaw_deg, shift, heading_noise_deg, seed):
        calibration.correct(observations, t)
        seen[round(t, 1)] = calibration.correction
    return seen


def test_a_clear_error_is_corrected_before_the_first_regular_estimate():
    # Vehicles in view from the first frame: before, nothing was corrected until 2 s.
    seen = corrections(2.5, (0.0, 2.5), heading_noise_deg=5.0)
    assert seen[0.5].yaw == 0.0  # a single sample per vehicle: no evidence yet
    early = seen[0.6]  # its way over 0.5 s, not its first frames' noisy headings
    assert math.degrees(early.yaw) == pytest.approx(2.5, abs=0.3)
    assert early.lateral[0] == pytest.approx(2.5, abs=0.3)
    assert seen[2.0].moves  # the regular estimate, from the frames' own headings


def test_the_correction_of_each_frames_time_is_kept():
    # What an entry measured at 0.3 s and decided at 1.0 s needs: the correction of each.
    calibration = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0)
    assert calibration.correction_at(0.0) is None  # before this run's first frame
    kept = []
    for t, observations in frames(2.5, (0.0, 2.5), 5.0, seed=0):
        calibration.correct(observations, t)
        kept.append((t, calibration.correction))
    assert calibration.correction_at(-0.1) is None
    for t, correction in kept:  # at each frame's time, and until the next
        assert calibration.correction_at(t) == correction == calibration.correction_at(t + 0.05)
    assert calibration.correction_at(0.3) != calibration.correction_at(1.0)


def test_an_entry_measured_before_a_correction_is_decided_as_after_it_measures_it():
    roads = swarm().map
    frame = roads.frame(0)
    scale = frame.lateral_scale_m
    before = PoseCorrection(0.0, PIVOT, {})
    after = PoseCorrection(math.radians(2.0), PIVOT, {0: 0.8})
    seen = np.array([[180.0, -2.4]])  # as measured, so as ``before`` leaves it
    (s,), (d,) = frame.to_road(seen)
    entry = Entry(4, 0.3, float(s), float(d) / scale, "eastbound", 0.05, 10.0, 1, ("uav1",))
    moved_entry = recorrected_entry(roads, before, after, entry)
    want_xy, want_h = corrected_points(roads, after, seen, np.array([0.05]),
                                       np.ones(1, dtype=bool))
    (want_s,), (want_d,) = frame.to_road(want_xy)
    assert (moved_entry.s, moved_entry.y_rel * scale) == pytest.approx((want_s, want_d))
    assert moved_entry.heading == pytest.approx(float(want_h[0]))
    assert abs(moved_entry.y_rel - entry.y_rel) * scale > 1.0  # 2 degrees at 70 m, and 0.8 m
    assert recorrected_entry(roads, after, after, entry) is entry


def test_early_estimates_leave_exact_poses_and_small_errors_alone():
    # Noisy first headings moved exact poses up to 1.5 degrees before the early estimates
    # looked at each vehicle's way; an error within 4 deadbands waits for the regular one.
    for yaw_deg in (0.0, 0.8):
        seen = corrections(yaw_deg, (0.0, 0.0), heading_noise_deg=10.0, seed=1)
        assert all(not seen[t].moves for t in seen if t < 2.0)


def test_a_restart_goes_on_from_the_samples_of_the_run_before():
    # A restarted agent's tracks are all young: on their first frames' headings alone its
    # first estimate read 1.4-1.8 degrees of yaw off exact poses, and moved its entries a
    # lane (the fleet's kill -9 test). From the journaled samples it goes on where it was.
    before = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0)
    for t, observations in frames(2.5, (0.0, 2.5), heading_noise_deg=1.0, seed=2):
        before.correct(observations, t)
    learnt = before.correction
    assert math.degrees(learnt.yaw) == pytest.approx(2.5, abs=0.3)
    # Keyed apart from the restart's own ids, as the journal does (``agent.journal``).
    journaled = [(t, -1 - i, x, y, h) for t, i, x, y, h in before.take_new_samples()]
    assert len(journaled) > 12 and before.take_new_samples() == []
    after = [(t + 3.0, observations)
             for t, observations in frames(2.5, (0.0, 2.5), heading_noise_deg=20.0, seed=3)]
    fresh = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0)
    restarted = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0,
                                restored=journaled)
    for t, observations in after:  # the first 2.5 s after the restart
        fresh.correct(observations, t)
        restarted.correct(observations, t)
        assert not moved(learnt, restarted.correction), t
    # Without them, its first regular estimate (4 s) read the young tracks' headings: astray.
    assert abs(math.degrees(fresh.correction.yaw - learnt.yaw)) > 1.0


def test_a_heading_against_its_zone_is_dropped_where_the_compass_reads_off():
    calibration = RoadCalibration(swarm().map, PIVOT, heading_min_speed_mps=3.0)
    crosswise, along = math.radians(70.0), math.radians(10.0)

    def heading(zone, value):
        entry = PendingEntry(1, 0.0, 200.0, 0.0, 0.0, 0, ("uav1",), zone=zone, heading=value)
        return calibration.entry_heading(entry)

    assert heading("eastbound", crosswise) == crosswise  # exact poses
    calibration.correction = PoseCorrection(math.radians(2.0), PIVOT, {})
    assert heading("eastbound", crosswise) is None
    assert heading("eastbound", along) == along
    assert heading("westbound", math.pi - along) == math.pi - along
    assert heading("westbound", along) is None
    assert heading(None, crosswise) == crosswise  # no zone yet


def test_points_corrected_once_are_recorrected_as_the_new_correction_corrects_them():
    # What the alignment's restart carries its estimate by: the old correction undone, the
    # new one applied, the same as the new one on the measurements themselves.
    roads = swarm().map
    rng = np.random.default_rng(4)
    xy = np.column_stack([rng.uniform(150, 350, 30), rng.choice([*EAST_LANES, *WEST_LANES], 30)])
    seen = [Observation(i, float(x), float(y), 10.0, 0.0, True, True)
            for i, (x, y) in enumerate(xy.tolist())]
    before = PoseCorrection(math.radians(1.5), PIVOT, {0: -0.8})
    after = PoseCorrection(math.radians(-0.5), PIVOT, {0: 0.4})
    trusted = np.ones(len(seen), dtype=bool)
    old = np.array([[o.x, o.y] for o in apply(roads, before, seen, trusted)])
    new = np.array([[o.x, o.y] for o in apply(roads, after, seen, trusted)])
    np.testing.assert_allclose(recorrected(roads, before, after, old), new, atol=1e-9)
    np.testing.assert_allclose(recorrected(roads, after, after, new), new, atol=1e-9)
