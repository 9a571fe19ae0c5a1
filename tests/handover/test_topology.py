import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from agent.config import ConfigError, load_swarm_file
from handover.camera import CameraSpec, Pose
from handover.params import HandoverParams
from handover.topology import AgentSpec, Edge, Swarm, TopologyError, parse_swarm

SWARM_3 = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"


def base() -> dict:
    with SWARM_3.open("rb") as f:
        return tomllib.load(f)


def names(edges) -> list[str]:
    return [e.name for e in edges]


def test_swarm_3_file():
    swarm = load_swarm_file(SWARM_3)
    assert swarm.name == "corridor3"
    assert swarm.origin == (35.1856, 33.3823, 160.0)
    assert swarm.road.length_m == 500.0 and swarm.road.width_m == 14.0
    assert swarm.zones.ids == ("eastbound", "westbound")
    assert list(swarm.agents) == ["uav1", "uav2", "uav3"]
    uav2 = swarm.agents["uav2"]
    assert uav2.camera == CameraSpec(3840, 2160, 84.0)
    assert uav2.pose == Pose(250.0, 0.0, 111.1, 0.0)
    assert uav2.endpoint == "tcp/127.0.0.1:7448"
    assert names(swarm.upstream_edges("uav1")) == ["uav2->uav1"]
    assert names(swarm.downstream_edges("uav1")) == ["uav1->uav2"]
    assert sorted(names(swarm.upstream_edges("uav2"))) == ["uav1->uav2", "uav3->uav2"]
    assert sorted(names(swarm.downstream_edges("uav2"))) == ["uav2->uav1", "uav2->uav3"]
    assert names(swarm.upstream_edges("uav3")) == ["uav2->uav3"]
    east = swarm.edge("uav1", "uav2")
    assert east.zones == ("eastbound",)
    assert east.polygon.bounds == (150.0, -7.0, 200.0, 0.0)
    assert swarm.edge("uav3", "uav2").zones == ("westbound",)
    # Footprints ~200 m along the road; neighbours overlap ~50 m.
    x0, _, x1, _ = swarm.footprint("uav1").bounds
    assert x1 - x0 == pytest.approx(200.0, abs=0.5)
    overlap = swarm.footprint("uav1").intersection(swarm.footprint("uav2"))
    assert overlap.bounds[2] - overlap.bounds[0] == pytest.approx(50.0, abs=0.5)
    # Each polygon lies on its zone's side of the road.
    for edge in swarm.edges:
        (side,) = {swarm.zones.side_of(z) for z in edge.zones}
        _, d = swarm.road.to_road(np.array(edge.polygon.representative_point().coords))
        assert np.sign(d[0]) == side
    assert swarm.handover == HandoverParams() and swarm.network == {}
    with pytest.raises(KeyError, match="uav1->uav3"):
        swarm.edge("uav1", "uav3")
    with pytest.raises(KeyError, match="uav9"):
        swarm.upstream_edges("uav9")


def merge_diverge() -> dict:
    """A side road joins from the south at x = 250, under uav4."""
    m = base()
    m["agents"].append(
        {"id": "uav4", "pose": {"x": 250.0, "y": -100.0, "altitude_m": 111.1, "yaw_deg": 0.0}}
    )
    side_mouth = [[246.0, -55.0], [254.0, -55.0], [254.0, -45.0], [246.0, -45.0]]
    m["edges"] += [
        {"from": "uav4", "to": "uav2", "zones": ["westbound"], "polygon": side_mouth},
        {"from": "uav2", "to": "uav4", "zones": ["eastbound"], "polygon": side_mouth},
    ]
    return m


def test_merge_and_diverge():
    swarm = parse_swarm(merge_diverge())
    assert sorted(names(swarm.upstream_edges("uav2"))) == ["uav1->uav2", "uav3->uav2", "uav4->uav2"]
    assert sorted(names(swarm.downstream_edges("uav2"))) == [
        "uav2->uav1",
        "uav2->uav3",
        "uav2->uav4",
    ]
    eastbound_out = [e.name for e in swarm.downstream_edges("uav2") if "eastbound" in e.zones]
    assert sorted(eastbound_out) == ["uav2->uav3", "uav2->uav4"]  # diverge
    westbound_in = [e.name for e in swarm.upstream_edges("uav2") if "westbound" in e.zones]
    assert sorted(westbound_in) == ["uav3->uav2", "uav4->uav2"]  # merge
    assert swarm.agents["uav4"].endpoint is None


def test_non_convex_polygon_and_closed_ring_accepted():
    m = base()
    notched = [[150, -7], [200, -7], [200, 0], [180, 0], [180, -4], [170, -4], [170, 0], [150, 0]]
    m["edges"][0]["polygon"] = notched
    m["edges"][1]["polygon"] = m["edges"][1]["polygon"] + [m["edges"][1]["polygon"][0]]
    swarm = parse_swarm(m)
    poly = swarm.edge("uav1", "uav2").polygon
    assert not poly.equals(poly.convex_hull)
    assert poly.area == pytest.approx(50 * 7 - 10 * 4)
    assert len(swarm.edge("uav2", "uav3").polygon.exterior.coords) == 5


def test_polygon_slightly_outside_footprint_is_tolerated():
    m = base()
    m["edges"][0]["polygon"] = [[150, -7], [203, -7], [203, 0], [150, 0]]  # 3 m past uav1
    parse_swarm(m)
    with pytest.raises(TopologyError, match="footprint of 'uav1'"):
        parse_swarm(m, footprint_tolerance_m=1.0)


def test_the_handover_table_is_parsed_once_and_the_network_table_copied():
    m = base()
    m["handover"] = {"time_gate_s": 2.0, "mode": "paper", "reentry_window_s": 9.0}
    m["network"] = {"mode": "peer", "buffers": {"ttl_s": 30.0}}
    swarm = parse_swarm(m)
    m["network"]["buffers"]["ttl_s"] = 1.0
    assert swarm.handover == HandoverParams.from_mapping(m["handover"])
    assert swarm.handover.identity.reentry_window_s == 9.0
    assert swarm.handover.to_mapping() == m["handover"]
    assert swarm.network == {"mode": "peer", "buffers": {"ttl_s": 30.0}}
    m["handover"] = {"dt_s": 2.0}
    with pytest.raises(TopologyError, match=r"\[handover\] unknown handover parameter\(s\): dt_s"):
        parse_swarm(m)
    m["handover"] = {"time_gate_s": -1.0}
    with pytest.raises(TopologyError, match="time_gate_s must be finite and >= 0, got -1.0"):
        parse_swarm(m)


def test_defaults_and_overrides():
    m = base()
    m["agents"][0]["camera"] = {"hfov_deg": 86}
    del m["defaults"]["camera"]["height_px"]
    m["agents"][0]["camera"]["height_px"] = 1080
    m["agents"][1]["camera"] = {"height_px": 2160}
    m["agents"][2]["camera"] = {"height_px": 2160}
    del m["swarm"]["origin"]
    swarm = parse_swarm(m)
    assert swarm.agents["uav1"].camera == CameraSpec(3840, 1080, 86.0)
    assert swarm.agents["uav2"].camera == CameraSpec(3840, 2160, 84.0)
    assert swarm.origin is None
    m["agents"][0]["pose"]["yaw_deg"] = 180.0
    assert parse_swarm(m).agents["uav1"].pose.yaw_rad == pytest.approx(math.pi)


def _set(path, value):
    def apply(m):
        *head, last = path
        for key in head:
            m = m[key]
        m[last] = value

    return apply


def _delete(path):
    def apply(m):
        *head, last = path
        for key in head:
            m = m[key]
        del m[last]

    return apply


def _append_copy_of_first_edge(m):
    m["edges"].append(copy.deepcopy(m["edges"][0]))


_BOWTIE = [[150, -7], [200, 0], [200, -7], [150, 0]]

INVALID = [
    (_delete(["edges", 1, "polygon"]), "missing field edges[1].polygon"),
    (_delete(["road"]), "missing field road"),
    (_delete(["agents", 0, "pose", "altitude_m"]), "missing field agents[0].pose.altitude_m"),
    (_delete(["defaults", "camera", "hfov_deg"]), "missing field agents[0].camera.hfov_deg"),
    (_delete(["zones", 1, "direction"]), "missing field zones[1].direction"),
    (_set(["road", "width_m"], "14"), "road.width_m must be a number, got a string"),
    (_set(["edges", 0, "zones"], "eastbound"), "edges[0].zones must be an array"),
    (_set(["agents", 0, "pose", "x"], True), "agents[0].pose.x must be a number, got a boolean"),
    (_set(["defaults", "camera", "width_px"], 3840.0), "agents[0].camera.width_px must be an int"),
    (_set(["edges", 2, "polygon"], "square"), "edges[2].polygon must be an array of [x, y]"),
    (_set(["edges", 2, "polygon", 1], [1.0]), "edges[2].polygon[1] must be an [x, y] pair"),
    (_set(["agents"], {"id": "uav1"}), "agents must be an array of tables, got a table"),
    (_set(["road", "centreline"], [[0.0, 0.0]]), "road.centreline has 1 points"),
    (_set(["road", "centreline"], [[0, 0], [0, 0]]), "road: road centreline segment 0 has zero"),
    (_set(["road", "width_m"], -1.0), "road: road width_m must be a positive"),
    (_set(["edges", 0, "polygon"], _BOWTIE), "edges[0]: edge uav1->uav2 polygon is self-inter"),
    (_set(["edges", 0, "polygon"], [[150, -7], [200, -7]]), "edges[0].polygon has 2 points"),
    (_set(["edges", 0, "polygon"], [[150, -7], [175, -7], [200, -7]]), "zero area"),
    (_set(["edges", 0, "to"], "uav9"), "edges[0] (uav1->uav9): to = 'uav9' is an unknown agent"),
    (_set(["edges", 0, "from"], "uav0"), "edges[0] (uav0->uav2): from = 'uav0' is an unknown"),
    (_set(["edges", 0, "to"], "uav1"), "edges[0]: edge uav1->uav1 is a self-edge"),
    (_set(["agents", 2, "id"], "uav1"), "agents[2].id 'uav1' duplicates agents[0].id"),
    (_append_copy_of_first_edge, "edges[4] (uav1->uav2): duplicate edge"),
    (_set(["edges", 3, "zones"], ["northbound"]), "edges[3] (uav2->uav1): unknown zone 'north"),
    (_set(["edges", 3, "zones"], []), "edges[3]: edge uav2->uav1 zones is empty"),
    (_set(["edges", 3, "zones"], ["westbound"] * 2), "zones lists westbound more than once"),
    (
        _set(["edges", 0, "polygon"], [[190, -7], [240, -7], [240, 0], [190, 0]]),
        (
            "edges[0] (uav1->uav2): overlap polygon is not inside the nominal footprint of "
            "'uav1': it reaches 40.0 m outside (279.8 m^2"
        ),
    ),
    (
        _set(["edges", 0, "polygon"], [[150, -70], [200, -70], [200, 0], [150, 0]]),
        "footprint of 'uav1': it reaches 13.7 m outside",
    ),
    (_set(["edge"], []), "unknown key 'edge' in the swarm file"),
    (_set(["edge"], []), "did you mean 'edges'?"),
    (_set(["edges", 0, "polygn"], []), "unknown key 'polygn' in edges[0]"),
    (_set(["agents", 1, "pose", "yaw"], 0.0), "unknown key 'yaw' in agents[1].pose"),
    (_set(["defaults", "camera", "fov"], 0.0), "unknown key 'fov' in defaults.camera"),
    (_set(["swarm", "origin", "lat"], 95.0), "swarm.origin.lat must be in [-90, 90]"),
    (_set(["swarm", "name"], "a/b"), "swarm name must match"),
    (_set(["agents", 0, "id"], "uav 1"), "agents[0]: agent id must match"),
    (_set(["agents", 0, "endpoint"], 7447), "agents[0].endpoint must be a string"),
    (_set(["agents", 0, "detector"], 3), "agents[0].detector must be a string"),
    (_set(["agents", 0, "detector"], " "), "agent 'uav1' detector must be a non-empty string"),
    (_set(["defaults", "detector"], True), "defaults.detector must be a string"),
    (_set(["agents", 0, "pose", "altitude_m"], 0.0), "agents[0].pose: pose altitude_m"),
    (_set(["defaults", "camera", "hfov_deg"], 190.0), "agents[0].camera: camera hfov_deg"),
    (_set(["zones", 0, "side"], 2), "zones[0]: zone 'eastbound' side must be -1 or 0 or +1"),
    (_set(["zones", 1, "id"], "eastbound"), "zones: duplicate zone id 'eastbound'"),
    (_set(["zones"], []), "zones is empty"),
    (_set(["zoning"], {"cos_min": 2.0}), "zones: cos_min must be in [0, 1)"),
    (_set(["handover"], 3), "handover must be a table, got int"),
]


@pytest.mark.parametrize(("mutate", "message"), INVALID, ids=[m for _, m in INVALID])
def test_invalid(mutate, message):
    m = base()
    mutate(m)
    with pytest.raises(TopologyError) as err:
        parse_swarm(m)
    assert message in str(err.value)


def test_detector_defaults_and_overrides():
    m = base()
    assert {a.detector for a in parse_swarm(m).agents.values()} == {None}
    m["defaults"]["detector"] = "motion"
    m["agents"][1]["detector"] = "yolo:models/visdrone.onnx"
    swarm = parse_swarm(m)
    assert [swarm.agents[a].detector for a in ("uav1", "uav2", "uav3")] == [
        "motion", "yolo:models/visdrone.onnx", "motion"]


def test_camera_scale_from_a_smaller_stream():
    camera = CameraSpec(3840, 2160, 84.0)
    assert camera.scale_from(1920, 1080) == 2.0
    assert camera.scale_from(1920, 1088) == 2.0  # codecs round heights to 16
    with pytest.raises(ValueError, match="a 1280x1024 image is not the 3840x2160 camera"):
        camera.scale_from(1280, 1024)


def test_zoning_parameters():
    m = base()
    m["zoning"] = {"lateral_deadband_m": 0.0, "cos_min": 0.5}
    zones = parse_swarm(m).zones
    assert (zones.lateral_deadband_m, zones.cos_min) == (0.0, 0.5)


def test_programmatic_construction_is_validated():
    swarm = load_swarm_file(SWARM_3)
    a = swarm.agents["uav1"]
    far = Polygon([(400, -7), (450, -7), (450, 0), (400, 0)])
    with pytest.raises(TopologyError, match="footprint of 'uav1'"):
        Swarm(
            "s",
            None,
            swarm.road,
            swarm.zones,
            {"uav1": a, "uav3": swarm.agents["uav3"]},
            (Edge("uav1", "uav3", far, ("eastbound",)),),
        )
    with pytest.raises(TopologyError, match="must be the AgentSpec with id 'uav2'"):
        Swarm("s", None, swarm.road, swarm.zones, {"uav2": a}, ())
    with pytest.raises(TopologyError, match="endpoint"):
        AgentSpec("uav1", a.camera, a.pose, endpoint="")


def test_load_swarm_file_errors(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read swarm file"):
        load_swarm_file(missing)
    broken = tmp_path / "broken.toml"
    broken.write_text("[swarm\nname = 1\n")
    with pytest.raises(ConfigError, match=r"broken\.toml: TOML syntax error"):
        load_swarm_file(broken)
    typo = tmp_path / "typo.toml"
    typo.write_text(SWARM_3.read_text().replace("width_m = 14.0", "widht_m = 14.0"))
    with pytest.raises(ConfigError) as err:
        load_swarm_file(str(typo))
    assert "typo.toml: invalid swarm: unknown key 'widht_m' in road" in str(err.value)
    assert isinstance(err.value.__cause__, TopologyError)
