"""SUMO traffic: each scenario shows its defining property, in skyrelay's ground frame."""

from __future__ import annotations

import dataclasses
import itertools
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sim_fleet.traffic.network import VTYPES_FILE, build_network
from sim_fleet.traffic.scenarios import (
    DEFAULT_COLOUR_MIX,
    SCENARIOS,
    ColourShare,
    Demand,
    Drivers,
    JunctionSignalPlan,
    Scenario,
    SignalPlan,
    plan_departures,
)
from sim_fleet.traffic.sumo import SIDE_ROAD_LANE, run_traffic
from sim_fleet.traffic.trajectories import DEFAULT_DIMENSIONS_M, TrajectoryTable

OVERLAPS_X = ((150.0, 200.0), (300.0, 350.0))
COVERAGE_X = (0.0, 500.0)
JUNCTION_X = (340.0, 400.0)  # turning vehicles leave the lane centres here
STOPPED_MPS = 0.5
STATIC_TTL_S = 10.0
KMH = 1.0 / 3.6
RECORD_S = 0.1


# Recorded seconds per scenario: enough for its property, short enough for one core.
DURATIONS_S = {"free-flow": 90.0, "congestion": 60.0, "overtaking": 90.0, "merge": 120.0}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One run per scenario (seed 0), made on first use and shared by this module's tests."""
    cache: dict[str, TrajectoryTable] = {}

    def get(name: str) -> TrajectoryTable:
        if name not in cache:
            cache[name] = run_traffic(
                SCENARIOS[name], DURATIONS_S[name], 0, work_dir=tmp_path_factory.mktemp(name)
            )
        return cache[name]

    return get


def in_coverage(table: TrajectoryTable) -> np.ndarray:
    return (table.x >= COVERAGE_X[0]) & (table.x <= COVERAGE_X[1]) & (table.lane >= 0)


def in_overlap(x: np.ndarray) -> np.ndarray:
    return np.logical_or.reduce([(x >= lo) & (x <= hi) for lo, hi in OVERLAPS_X])


def eastbound(table: TrajectoryTable) -> np.ndarray:
    return np.cos(table.heading) > 0.0


def density_veh_km(table: TrajectoryTable, mask: np.ndarray) -> float:
    length_km = (COVERAGE_X[1] - COVERAGE_X[0]) / 1000.0
    return mask.sum() / len(table.times()) / length_km


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of consecutive True values."""
    edges = np.diff(np.r_[0, flags.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((ends - starts).max()) if starts.size else 0


def standstills_in_overlaps_s(table: TrajectoryTable) -> dict[int, float]:
    """Per vehicle, its longest unbroken standstill inside one overlap."""
    out = {}
    for vid in table.vehicle_ids().tolist():
        v = table.for_vehicle(vid)
        out[vid] = (
            max(
                longest_run((v.speed < STOPPED_MPS) & (v.x >= lo) & (v.x <= hi))
                for lo, hi in OVERLAPS_X
            )
            * RECORD_S
        )
    return out


def through_ids(table: TrajectoryTable) -> np.ndarray:
    """Vehicles never on the side road."""
    return np.setdiff1d(table.vehicle_ids(), table.vehicle_id[table.lane == SIDE_ROAD_LANE])


def test_free_flow_is_sparse_and_fast(runs):
    table = runs("free-flow")
    cov = in_coverage(table)
    for direction in (eastbound(table), ~eastbound(table)):
        assert 1.0 < density_veh_km(table, cov & direction) < 10.0
    through = cov & np.isin(table.vehicle_id, through_ids(table))
    assert np.percentile(table.speed[through], 5) > 50.0 * KMH
    assert not any(s > 2.0 for s in standstills_in_overlaps_s(table).values())


def test_congestion_is_dense_and_stands_still_in_both_overlaps_past_the_ttl(runs):
    table = runs("congestion")
    cov = in_coverage(table)
    for direction in (eastbound(table), ~eastbound(table)):
        assert density_veh_km(table, cov & direction) > 50.0
    for lo, hi in OVERLAPS_X:
        long_stops = 0
        for vid in table.vehicle_ids().tolist():
            v = table.for_vehicle(vid)
            stopped_here = (v.speed < STOPPED_MPS) & (v.x >= lo) & (v.x <= hi)
            long_stops += longest_run(stopped_here) * RECORD_S > STATIC_TTL_S
        assert long_stops >= 3, f"overlap [{lo}, {hi}]: {long_stops} vehicles stopped > TTL"
    # Stop-and-go: many vehicles stop, drive off (> 10 km/h) and stop again inside the coverage.
    stop_and_go = 0
    for vid in table.vehicle_ids().tolist():
        v = table[(table.vehicle_id == vid) & cov]
        state = np.where(v.speed < STOPPED_MPS, -1, np.where(v.speed > 10.0 * KMH, 1, 0))
        state = state[state != 0]
        stop_and_go += np.count_nonzero(np.diff(state) == -2) >= 2  # go -> stop, twice
    assert stop_and_go >= 20


def count_overtakes(table: TrajectoryTable) -> int:
    """Pairs of same-direction through vehicles whose order along the road flips while both
    are seen."""
    table = table[np.isin(table.vehicle_id, through_ids(table))]
    times = table.times()
    ids = table.vehicle_ids()
    xs = np.full((times.size, ids.size), np.nan)
    xs[np.searchsorted(times, table.t), np.searchsorted(ids, table.vehicle_id)] = table.x
    direction = np.array([np.cos(table.for_vehicle(v).heading[0]) > 0 for v in ids])
    overtakes = 0
    for i in range(ids.size):
        ahead = xs[:, [i]] - xs[:, i + 1 :]  # NaN where either is absent
        for j in np.flatnonzero(direction[i + 1 :] == direction[i]):
            d = ahead[:, j]
            d = d[np.isfinite(d)]
            overtakes += d.size > 1 and np.sign(d[0]) != np.sign(d[-1])
    return overtakes


def side_by_side_pairs(table: TrajectoryTable) -> int:
    """Distinct vehicle pairs ever level (bodies overlapping along x) in the two lanes of an
    overlap, same direction."""
    pairs = set()
    rows = in_overlap(table.x) & (table.lane >= 0)
    for _, frame in table[rows].frames():
        for direction in (eastbound(frame), ~eastbound(frame)):
            right, left = frame[direction & (frame.lane == 0)], frame[direction & (frame.lane == 1)]
            reach = (right.length[:, None] + left.length[None, :]) / 2
            level = np.abs(right.x[:, None] - left.x[None, :]) < reach
            for a, b in zip(*np.nonzero(level)):
                pairs.add((int(right.vehicle_id[a]), int(left.vehicle_id[b])))
    return len(pairs)


def lane_changes(table: TrajectoryTable) -> int:
    total = 0
    for vid in table.vehicle_ids().tolist():
        lanes = table.lane[(table.vehicle_id == vid) & (table.lane >= 0)]
        total += np.count_nonzero(np.diff(lanes))
    return total


def test_overtaking_changes_lanes_and_passes_side_by_side(runs):
    table = runs("overtaking")
    calm = runs("free-flow")
    assert lane_changes(table) >= 50
    assert lane_changes(table) > 5 * lane_changes(calm)
    assert count_overtakes(table) >= 40
    assert side_by_side_pairs(table) >= 15 > side_by_side_pairs(calm)


def test_merge_vehicles_enter_and_leave_by_the_side_road(runs):
    table = runs("merge")
    entered = left = 0
    for vid in table.vehicle_ids().tolist():
        v = table.for_vehicle(vid)
        on_side = (v.lane == SIDE_ROAD_LANE) & (v.y > 15.0)
        on_main = (v.lane >= 0) & (np.abs(v.y) < 7.0)
        entered += on_side[0] and on_main[-1]
        left += on_main[0] and on_side[-1]
    assert entered >= 10
    assert left >= 5
    side = table[(table.lane == SIDE_ROAD_LANE) & (table.y > 20.0)]  # past the junction curve
    # Right-hand traffic on the side road: southbound (into the junction) west of x=370.
    southbound = np.sin(side.heading) < 0
    assert np.allclose(side.x[southbound], 368.25, atol=0.05)
    assert np.allclose(side.x[~southbound], 371.75, atol=0.05)


@pytest.mark.parametrize("name", ["free-flow", "overtaking", "merge"])
def test_ground_frame_right_hand_traffic(runs, name):
    table = runs(name)
    main = (table.lane >= 0) & ((table.x < JUNCTION_X[0]) | (table.x > JUNCTION_X[1]))
    east = main & eastbound(table)
    west = main & ~eastbound(table)
    assert east.any() and west.any()
    assert (table.y[east] < 0).all() and (table.y[west] > 0).all()
    # Heading follows the lane, tilting only while changing lanes (no sideways creep).
    east_tilt = np.abs(table.heading[east])
    west_tilt = np.pi - np.abs(table.heading[west])
    for tilt in (east_tilt, west_tilt):
        assert np.percentile(tilt, 80) < 0.02 and tilt.max() < 0.4
    assert ((table.heading > -np.pi) & (table.heading <= np.pi)).all()
    # Lane 0 is the rightmost: outer lane centres at |y| = 5.25, inner at 1.75 (3.5 m lanes).
    for lane, centre in ((0, 5.25), (1, 1.75)):
        at = np.abs(np.abs(table.y[main & (table.lane == lane)]) - centre) < 0.05
        assert at.mean() > 0.8  # the rest are changing lanes


def test_positions_are_vehicle_centres_not_front_bumpers(runs):
    table = runs("free-flow")
    checked = 0
    for vid in table.vehicle_ids().tolist():
        v = table.for_vehicle(vid)
        if v.t[0] > 0.0 and eastbound(v)[0] and v.x[0] < -100.0:  # inserted at x=-150
            assert -150.0 + v.length[0] / 2 <= v.x[0] <= -150.0 + v.length[0] / 2 + 0.5
            checked += 1
    assert checked >= 3


def test_classes_dimensions_and_colours(runs):
    table = runs("congestion")
    assert set(table.vehicle_class.tolist()) == {"car", "van", "truck", "bus"}
    for cls, (length, width) in DEFAULT_DIMENSIONS_M.items():
        rows = table.vehicle_class == cls
        assert (table.length[rows] == length).all() and (table.width[rows] == width).all()
    first = np.unique(table.vehicle_id, return_index=True)[1]
    palette = {c.rgb: c.name for c in DEFAULT_COLOUR_MIX}
    names = [palette[tuple(rgb)] for rgb in table.colour[first].tolist()]
    assert np.mean([n in ("white", "black", "grey", "silver") for n in names]) > 0.6


def test_vtypes_file_matches_the_default_dimensions():
    for vtype in ET.parse(VTYPES_FILE).getroot().iter("vType"):
        length, width = DEFAULT_DIMENSIONS_M[vtype.get("id")]
        assert (float(vtype.get("length")), float(vtype.get("width"))) == (length, width)


def test_same_seed_same_table_other_seed_other_table(runs, tmp_path):
    again = run_traffic(
        SCENARIOS["free-flow"], DURATIONS_S["free-flow"], 0, work_dir=tmp_path / "again"
    )
    assert again == runs("free-flow")  # also: libsumo restarts cleanly in one process
    other = run_traffic(SCENARIOS["free-flow"], DURATIONS_S["free-flow"], 1, work_dir=tmp_path)
    assert other != again and len(other) != len(again)


def test_record_step_subsamples_the_same_simulation(runs, tmp_path):
    fine = runs("free-flow")
    coarse = run_traffic(
        SCENARIOS["free-flow"], DURATIONS_S["free-flow"], 0, work_dir=tmp_path, record_step_s=0.5
    )
    assert np.allclose(np.diff(coarse.times()), 0.5)
    keep = np.isclose(np.round(fine.t / 0.5) * 0.5, fine.t)
    assert coarse == fine[keep]


def test_network_build_is_cached(tmp_path):
    net = build_network(tmp_path)
    stamp = net.stat().st_mtime_ns
    assert build_network(tmp_path) == net and net.stat().st_mtime_ns == stamp
    assert 'netOffset="0.00,0.00"' in net.read_text()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"duration_s": 0.0}, "duration_s"),
        ({"seed": -1}, "seed"),
        ({"step_s": 0.1, "record_step_s": 0.15}, "record_step_s"),
        ({"step_s": 2.0}, "step_s"),
    ],
)
def test_run_arguments_are_checked(tmp_path, kwargs, message):
    args = {"duration_s": 1.0, "seed": 0} | kwargs
    with pytest.raises(ValueError, match=message):
        run_traffic(
            SCENARIOS["free-flow"],
            args.pop("duration_s"),
            args.pop("seed"),
            work_dir=tmp_path,
            **args,
        )


def test_plan_is_seeded_poisson_with_the_scenario_mix():
    scenario = SCENARIOS["merge"]
    plan = plan_departures(scenario, 3600.0, np.random.default_rng(7))
    assert plan == plan_departures(scenario, 3600.0, np.random.default_rng(7))
    assert [p.vehicle_id for p in plan] == list(range(len(plan)))
    assert all(a.depart_s <= b.depart_s for a, b in itertools.pairwise(plan))
    expected = sum(scenario.demand.route_rates_veh_h().values())
    assert abs(len(plan) - expected) < 4 * np.sqrt(expected)
    side = sum(p.route.startswith("side") for p in plan)
    assert abs(side - scenario.demand.side_in_veh_h) < 4 * np.sqrt(scenario.demand.side_in_veh_h)
    cars = np.mean([p.vehicle_class == "car" for p in plan])
    assert abs(cars - dict(scenario.vehicle_mix)["car"]) < 0.03


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Demand(eastbound_veh_h=-1.0, westbound_veh_h=0.0), "eastbound_veh_h"),
        (lambda: Demand(1.0, 1.0, westbound_turn_off_share=1.5), "westbound_turn_off_share"),
        (lambda: Drivers(sigma=2.0), "sigma"),
        (lambda: SignalPlan(green_s=0.0, yellow_s=3.0, red_s=30.0), "green_s"),
        (lambda: ColourShare("pink", (300, 0, 0), 0.1), "pink"),
        (lambda: Scenario("x", Demand(1.0, 1.0), vehicle_mix=(("car", 0.5),)), "vehicle_mix"),
        (lambda: Scenario("x", Demand(1.0, 1.0), vehicle_mix=(("tram", 1.0),)), "tram"),
        (lambda: dataclasses.replace(SCENARIOS["merge"], speed_limit_mps=0.0), "speed_limit_mps"),
    ],
)
def test_bad_scenario_parameters_are_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_signal_plan_cycles_green_yellow_red():
    plan = SignalPlan(green_s=30.0, yellow_s=3.0, red_s=27.0)
    assert [plan.phase_at(t) for t in (0.0, 29.9, 30.0, 33.0, 59.9, 60.0)] == list("GGyrrG")


def test_junction_plan_never_gives_main_and_side_road_green_together():
    plan = JunctionSignalPlan(main_green_s=35.0, side_green_s=25.0, yellow_s=3.0)
    phases = [(plan.main_phase_at(t), plan.side_phase_at(t)) for t in np.arange(0.0, 132.0, 0.5)]
    assert all("r" in pair for pair in phases)
    assert phases[0] == ("G", "r") and phases[int(36 / 0.5)] == ("y", "r")
    assert phases[int(40 / 0.5)] == ("r", "G") and phases[int(64 / 0.5)] == ("r", "y")
    assert phases[int(66 / 0.5)] == ("G", "r")  # the 66 s cycle starts again
