"""Road networks from maps: an OpenStreetMap extract through netconvert, a SUMO .net.xml of
its own metres, movements chained through short edges, and `plan --roads`."""

from __future__ import annotations

import math
import numpy as np
import pytest
from shapely.geometry import LineString

from handover.geodesy import geodetic_to_enu
from handover.road_network import RoadMap
from sim_fleet.traffic.net_import import import_roads, run_netconvert
from skyrelay.cli import main as cli

# A crossroads in Madison: a four-lane primary street east-west (nodes 1-2-3), a two-way
# secondary street to the north (4), a one-way residential street to the south (5), and a
# footway from 4 to 3 that carries no vehicles.
OSM = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="skyrelay test">
  <node id="1" lat="43.0730" lon="-89.4010" version="1"/>
  <node id="2" lat="43.0730" lon="-89.3990" version="1"/>
  <node id="3" lat="43.0730" lon="-89.3970" version="1"/>
  <node id="4" lat="43.0745" lon="-89.3990" version="1"/>
  <node id="5" lat="43.0715" lon="-89.3990" version="1"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/>
    <tag k="highway" v="primary"/><tag k="lanes" v="4"/></way>
  <way id="11" version="1"><nd ref="2"/><nd ref="3"/>
    <tag k="highway" v="primary"/><tag k="lanes" v="4"/></way>
  <way id="12" version="1"><nd ref="4"/><nd ref="2"/><tag k="highway" v="secondary"/></way>
  <way id="13" version="1"><nd ref="2"/><nd ref="5"/>
    <tag k="highway" v="residential"/><tag k="oneway" v="yes"/></way>
  <way id="14" version="1"><nd ref="4"/><nd ref="3"/><tag k="highway" v="footway"/></way>
</osm>
"""


@pytest.fixture(scope="module")
def osm(tmp_path_factory):
    path = tmp_path_factory.mktemp("map") / "crossroads.osm"
    path.write_text(OSM, encoding="utf-8")
    return path


def _plain_net(tmp_path, nodes: dict[str, tuple[float, float]],
               edges: list[tuple[str, str, str]]):
    """A .net.xml of its own metres (no projection) from plain nodes and edges."""
    nod, edg, net = tmp_path / "n.nod.xml", tmp_path / "n.edg.xml", tmp_path / "n.net.xml"
    nod.write_text("<nodes>" + "".join(f'<node id="{k}" x="{x}" y="{y}"/>'
                                       for k, (x, y) in nodes.items()) + "</nodes>")
    edg.write_text("<edges>" + "".join(f'<edge id="{e}" from="{a}" to="{b}" numLanes="1"/>'
                                       for e, a, b in edges) + "</edges>")
    run_netconvert(["--node-files", str(nod), "--edge-files", str(edg), "-o", str(net),
                    "--no-turnarounds", "true", "--offset.disable-normalization", "true"])
    return net


def test_an_osm_extract_becomes_roads_with_their_lanes_turns_and_ground_frame(osm):
    roads = import_roads(osm)
    network = roads.network
    # Six directed roads for vehicles and the one-way street; the footway is not a road.
    assert sorted(roads.edge_of_zone.values()) == ["-10", "-11", "-12", "10", "11", "12", "13"]
    assert network.frame("10").width_m == pytest.approx(6.4)  # two of the four lanes
    assert network.frame("12").width_m == pytest.approx(3.2)
    # The origin defaults to the map's centre: node 2, the crossing.
    assert roads.origin == pytest.approx((43.073, -89.399, 0.0))
    east_end = np.array(geodetic_to_enu(43.0730, -89.3970, 0.0, roads.origin)[:2])
    eastbound = network.frame("11").centreline
    assert eastbound[-1] == pytest.approx(east_end, abs=8.0)  # a lane's length off the node
    heading = math.atan2(*(eastbound[-1] - eastbound[0])[::-1])
    assert abs(heading) < math.radians(2.0)  # eastbound runs east in the ENU frame
    movements = {m for j in network.junctions for m in j.movements}
    assert ("10", "11") in movements and ("10", "13") in movements  # straight on, right turn
    assert ("13", "10") not in movements  # the one-way street leads nowhere back
    # A car turning right from the primary street may take the offers made for it there.
    roadmap = RoadMap(network, roads.zones)
    assert "10" in roadmap.accepts("13")
    z = roadmap.locate(np.array([[-60.0, -1.6]]), np.array([0.0]), np.array([True])).zone
    assert roads.zones.zones[int(z[0])].id == "10"


def test_a_network_without_projection_keeps_its_own_metres(tmp_path):
    net = _plain_net(tmp_path, {"a": (0, 0), "b": (200, 0), "c": (200, 150)},
                     [("ab", "a", "b"), ("bc", "b", "c")])
    roads = import_roads(net)
    assert roads.origin is None
    ab = roads.network.frame("ab").centreline
    assert ab[:, 1] == pytest.approx([-1.6, -1.6], abs=0.05)  # one lane right of a-b
    assert ab[:, 0] == pytest.approx([0.0, 200.0], abs=10.0)  # the nodes, less a junction


@pytest.mark.parametrize("chain_m, chained", [(60.0, True), (10.0, False)])
def test_movements_chain_through_short_edges_only(tmp_path, chain_m, chained):
    net = _plain_net(tmp_path, {"a": (0, 0), "b": (150, 0), "c": (170, 0), "d": (170, 150)},
                     [("in", "a", "b"), ("short", "b", "c"), ("out", "c", "d")])
    movements = {m for j in import_roads(net, chain_m=chain_m).network.junctions
                 for m in j.movements}
    assert {("in", "short"), ("short", "out")} <= movements
    assert (("in", "out") in movements) is chained


@pytest.mark.parametrize("name, text, message", [
    ("bad.net.xml", "<net><edge", "not XML"),
    ("bad.net.xml", "<nodes/>", "not a SUMO network"),
    ("map.geojson", "{}", "must be a SUMO .net.xml or an OpenStreetMap .osm"),
])
def test_a_bad_map_is_one_error_naming_the_file(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        import_roads(path)


def test_a_map_of_footways_only_has_no_road(tmp_path):
    path = tmp_path / "paths.osm"
    path.write_text(OSM.replace('"primary"', '"footway"').replace('"secondary"', '"footway"')
                    .replace('"residential"', '"footway"'))
    with pytest.raises(ValueError, match="netconvert failed|no edge that motor vehicles"):
        import_roads(path)


def test_plan_lays_drones_over_a_map(osm, tmp_path, capsys):
    from agent.config import load_swarm_file

    out = tmp_path / "swarm.toml"
    assert cli(["plan", "--roads", str(osm), "--drones", "6", "--overlap", "30",
                "--out", str(out)]) == 0
    swarm = load_swarm_file(out)
    assert len(swarm.agents) == 6 and len(swarm.roads.segments) == 7
    assert swarm.origin == pytest.approx((43.073, -89.399, 0.0))
    # Each edge carries only zones whose road reaches into its overlap.
    for edge in swarm.edges:
        for zone_id in edge.zones:
            frame = swarm.roads.frame(swarm.map.zones.zone(zone_id).segment)
            assert LineString(frame.centreline).buffer(frame.width_m).intersects(edge.polygon)
    assert "map crossroads.osm" in capsys.readouterr().out


def test_plan_without_a_map_or_traffic_says_so_in_one_line(tmp_path, capsys):
    assert cli(["plan", "--out", str(tmp_path / "s.toml")]) == 2
    assert "--roads" in capsys.readouterr().err


def test_eval_refuses_a_map_without_trajectories(capsys):
    assert cli(["eval", "--roads", "x.net.xml", "--duration", "10"]) == 2
    assert "--trajectories" in capsys.readouterr().err

