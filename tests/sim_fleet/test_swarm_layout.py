"""Generated corridor layouts and the swarm topologies built from them."""

from __future__ import annotations

import math
import tomllib
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString

from handover.camera import CameraSpec, NadirCamera
from handover.road import RoadFrame
from handover.topology import TopologyError, parse_swarm
from handover.zones import Zone, ZoneSet
from sim_fleet.drones.swarm_layout import build_swarm, build_swarm_mapping, layout_corridor

SWARM_3 = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"
STRAIGHT = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
TWO_WAY = ZoneSet((Zone("eastbound", -1, 1), Zone("westbound", 1, -1)))


def along_extent(road: RoadFrame, polygon) -> tuple[float, float]:
    """The s-interval of the road centreline inside ``polygon``."""
    s, _ = road.to_road(np.array(polygon.intersection(LineString(road.centreline)).coords))
    return float(s.min()), float(s.max())


@pytest.mark.parametrize(("n_drones", "overlap_m", "start_s", "end_s"),
                         [(3, 50.0, 0.0, 500.0), (5, 30.0, 10.0, 610.0)])
def test_footprints_overlap_by_the_requested_length_and_cover_the_span(
        n_drones, overlap_m, start_s, end_s):
    road = RoadFrame(np.array([[-100.0, 0.0], [700.0, 0.0]]), 14.0)
    layout = layout_corridor(road, n_drones, overlap_m, start_s=start_s + 100.0,
                             end_s=end_s + 100.0)
    along = (end_s - start_s + (n_drones - 1) * overlap_m) / n_drones
    assert layout.footprint_along_m == pytest.approx(along)
    assert layout.altitude_m == pytest.approx(along / 2.0 / math.tan(math.radians(42.0)))
    assert [a.id for a in layout] == [f"uav{i + 1}" for i in range(n_drones)]
    footprints = [a.footprint() for a in layout]
    for a, b in pairwise(footprints):
        lo, hi = along_extent(road, a.intersection(b))
        assert hi - lo == pytest.approx(overlap_m)
    lo, _ = along_extent(road, footprints[0])
    _, hi = along_extent(road, footprints[-1])
    assert (lo, hi) == (pytest.approx(start_s + 100.0), pytest.approx(end_s + 100.0))


def test_three_drones_on_the_default_road_sit_where_swarm_3_puts_them():
    layout = layout_corridor(STRAIGHT)
    assert layout.s_m == pytest.approx((100.0, 250.0, 400.0))
    for agent in layout:
        assert (agent.pose.y, agent.pose.yaw_rad) == (0.0, 0.0)
        assert agent.pose.altitude_m == pytest.approx(111.1, abs=0.05)


def test_the_image_u_axis_runs_along_a_slanted_road():
    heading = math.radians(30.0)
    end = 600.0 * np.array([math.cos(heading), math.sin(heading)])
    road = RoadFrame(np.array([[0.0, 0.0], end]), 10.0)
    for agent in layout_corridor(road, 4, 40.0):
        cam = NadirCamera(agent.camera, agent.pose)
        left, right = cam.pixel_to_ground(np.array([[0.0, 1080.0], [3840.0, 1080.0]]))
        assert math.atan2(*(right - left)[::-1]) == pytest.approx(heading)
        _, d = road.to_road(np.array([agent.pose.x, agent.pose.y]))
        assert abs(d[0]) < 1e-9


def test_a_polyline_road_gets_drones_on_its_centreline_chaining_their_footprints():
    road = RoadFrame(np.array([[0.0, 0.0], [200.0, 100.0], [400.0, 50.0], [600.0, 80.0]]), 14.0)
    layout = layout_corridor(road, 4, 60.0)
    centreline = LineString(road.centreline)
    for a, b in pairwise(layout):
        assert abs(road.to_road(np.array([a.pose.x, a.pose.y]))[1][0]) < 1e-9
        shared = a.footprint().intersection(b.footprint()).intersection(centreline)
        assert shared.length > 20.0
    swarm = build_swarm(TWO_WAY, layout)
    assert len(swarm.edges) == 6


def test_build_swarm_matches_deploy_swarm_3():
    with open(SWARM_3, "rb") as f:
        reference = parse_swarm(tomllib.load(f))
    for margin_m, area_tolerance in ((0.0, 1e-6), (1.0, 0.15)):
        built = build_swarm(TWO_WAY, layout_corridor(STRAIGHT), road_margin_m=margin_m)
        assert [(e.source, e.target, e.zones) for e in built.edges] == [
            (e.source, e.target, e.zones) for e in reference.edges]
        for ours, theirs in zip(built.edges, reference.edges):
            assert ours.polygon.area == pytest.approx(theirs.polygon.area, rel=area_tolerance)
            assert ours.polygon.buffer(1e-6).contains(theirs.polygon)
            assert ours.polygon.intersection(theirs.polygon).area == pytest.approx(
                theirs.polygon.area, rel=1e-6)
        for agent in reference.agents.values():
            pose = built.agents[agent.id].pose
            assert (pose.x, pose.y, pose.yaw_rad) == pytest.approx(
                (agent.pose.x, agent.pose.y, agent.pose.yaw_rad))
            assert pose.altitude_m == pytest.approx(agent.pose.altitude_m, abs=0.05)
            assert built.agents[agent.id].endpoint == agent.endpoint


def test_misalignment_shifts_each_polygon_along_the_road_by_the_distance():
    layout = layout_corridor(STRAIGHT)
    nominal = build_swarm(TWO_WAY, layout)
    signs = set()
    for seed in range(4):
        shifted = build_swarm(TWO_WAY, layout, 17.5, np.random.default_rng(seed))
        for a, b in zip(nominal.edges, shifted.edges):
            dx = b.polygon.centroid.x - a.polygon.centroid.x
            assert abs(dx) == pytest.approx(17.5)
            assert b.polygon.centroid.y == pytest.approx(a.polygon.centroid.y)
            assert b.polygon.area == pytest.approx(a.polygon.area)
            signs.add(math.copysign(1.0, dx))
    assert signs == {-1.0, 1.0}
    again = build_swarm(TWO_WAY, layout, 17.5, np.random.default_rng(3))
    assert [e.polygon.wkt for e in again.edges] == [e.polygon.wkt for e in shifted.edges]


def test_misaligned_polygons_need_the_raised_footprint_tolerance():
    mapping = build_swarm_mapping(TWO_WAY, layout_corridor(STRAIGHT), 20.0,
                                  np.random.default_rng(0))
    with pytest.raises(TopologyError, match="not inside the nominal footprint"):
        parse_swarm(mapping)
    assert build_swarm(TWO_WAY, layout_corridor(STRAIGHT), 20.0,
                       np.random.default_rng(0)).footprint_tolerance_m == 21.0


def test_zones_of_one_direction_share_one_edge_over_the_whole_road():
    one_way = ZoneSet((Zone("right", -1, 1), Zone("left", 1, 1)))
    swarm = build_swarm(one_way, layout_corridor(STRAIGHT), road_margin_m=0.0)
    assert [(e.name, e.zones) for e in swarm.edges] == [
        ("uav1->uav2", ("right", "left")), ("uav2->uav3", ("right", "left"))]
    assert swarm.edges[0].polygon.area == pytest.approx(50.0 * 14.0)


def test_the_mapping_carries_camera_zoning_and_pass_through_tables():
    zones = ZoneSet(TWO_WAY.zones, lateral_deadband_m=0.5, cos_min=0.2)
    camera = CameraSpec(1920, 1080, 70.0)
    swarm = build_swarm(zones, layout_corridor(STRAIGHT, 4, 40.0, camera), name="c4",
                        base_port=None, origin=(35.0, 33.0, 10.0), handover={"ttl_static_s": 9.0})
    assert swarm.name == "c4" and swarm.origin == (35.0, 33.0, 10.0)
    assert swarm.handover.ttl_static_s == 9.0
    assert (swarm.zones.lateral_deadband_m, swarm.zones.cos_min) == (0.5, 0.2)
    assert all(a.camera == camera and a.endpoint is None for a in swarm.agents.values())


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"n_drones": 0}, "n_drones"),
    ({"overlap_m": 500.0}, "overlap_m"),
    ({"overlap_m": -1.0}, "overlap_m"),
    ({"start_s": 300.0, "end_s": 200.0}, "end_s"),
    ({"n_drones": 40, "overlap_m": 0.0}, "across"),
])
def test_bad_layouts_are_refused_naming_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        layout_corridor(STRAIGHT, **kwargs)


def test_misalignment_without_a_generator_is_refused():
    with pytest.raises(ValueError, match="rng"):
        build_swarm_mapping(TWO_WAY, layout_corridor(STRAIGHT), 10.0)
