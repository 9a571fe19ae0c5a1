"""The live map's state (``LiveMap`` fed by a ``Monitor``, as the watch loop feeds it) and its
server's routes and address checks (a real HTTP server on loopback)."""

from __future__ import annotations

import json
import tomllib
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from agent.command import CliError
from agent.live_map import SNAPSHOT_S, TIME_SPACE_S, TRAIL_S, LiveMap, main_road
from agent.monitor import Monitor, start_web_map
from agent.web_map import WebMap, parse_web_address, swarm_geometry
from handover.messages import Claim, PeerState, TelemetryHealth, TrackState, TrackUpdate
from handover.swarm_file import parse_swarm
from swarm_maps import corridor_with_an_unbounded_road

SWARM_3 = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"


def swarm_3():
    return parse_swarm(tomllib.loads(SWARM_3.read_text()))


def track(local_id: int, gid: str | None, x: float, y: float = -1.75, speed: float = 10.0):
    return TrackState(local_id, gid, x, y, speed, 0.0, True)


def fed(live: LiveMap, monitor: Monitor, items: list, wall: float) -> dict:
    """The state after ``items``, as a client of /api/state reads it (strict JSON)."""
    live.update(monitor, monitor.ingest(items), wall)
    return json.loads(json.dumps(live.state(), allow_nan=False))


def test_vehicles_drones_and_their_health_from_what_the_monitor_received():
    swarm = swarm_3()
    live = LiveMap("corridor3", tuple(swarm.agents), main_road(swarm.roads.segments))
    monitor = Monitor()
    fed(live, monitor, [PeerState("uav1", True), PeerState("uav2", True),
                        TrackUpdate("uav1", 10.0, (track(1, "uav1-1", 160.0),
                                                   track(2, None, 60.0))),
                        TrackUpdate("uav2", 9.5, (track(4, "uav1-1", 161.0),))], wall=100.0)
    state = fed(live, monitor, [Claim("uav2", "uav1", "uav1-1", 9.0, 4)], wall=101.5)
    assert state["counts"] == {"vehicles": 2, "drones": 3, "handovers": 1}
    by_key = {v["key"]: v for v in state["vehicles"]}
    assert by_key["uav1-1"]["drone"] == "uav1"  # the newer sighting of the two
    assert by_key["uav1:2"]["gid"] is None  # pending: no global ID yet
    assert all(v["provisional"] is False for v in state["vehicles"])
    assert by_key["uav1-1"]["speed_kmh"] == 36.0 and by_key["uav1-1"]["handovers"] == 1
    drones = {d["id"]: d for d in state["drones"]}
    assert drones["uav1"] == {"id": "uav1", "alive": True, "last_message_age_s": 1.5,
                              "lag_s": 0.0, "pose_age_s": None, "telemetry_stale": None,
                              "frame_rate_hz": None, "vehicles": 2}
    assert drones["uav2"]["lag_s"] == 0.5 and drones["uav2"]["last_message_age_s"] == 0.0
    assert drones["uav3"]["alive"] is None and drones["uav3"]["lag_s"] is None  # never heard
    assert [e["event"] for e in state["events"]] == ["handover", "peer", "peer"]


def health(drone: str, t: float, pose_age_s: float | None, stale: bool) -> TelemetryHealth:
    return TelemetryHealth(drone, t, pose_age_s, 0.05, 10.0, stale, 0, 0, 0, 0)


def test_pose_age_and_stale_telemetry_come_from_the_drones_health_messages():
    live, monitor = LiveMap("s", ("uav1", "uav2")), Monitor()
    fed(live, monitor, [health("uav1", 5.0, 0.1, False), health("uav2", 5.0, 0.1, False)], 0.0)
    state = fed(live, monitor, [health("uav1", 6.0, 0.1, False), health("uav2", 6.0, 2.5, True)],
                1.0)
    drones = {d["id"]: d for d in state["drones"]}
    assert (drones["uav1"]["pose_age_s"], drones["uav1"]["telemetry_stale"]) == (0.1, False)
    assert (drones["uav2"]["pose_age_s"], drones["uav2"]["telemetry_stale"]) == (2.5, True)
    assert drones["uav2"]["frame_rate_hz"] == 10.0 and drones["uav2"]["last_message_age_s"] == 0
    assert state["events"] == [{"event": "telemetry", "t": 6.0, "drone": "uav2", "stale": True,
                                "pose_age_s": 2.5}]  # a change only


def test_a_track_whose_global_id_changes_is_a_correction_event():
    live, monitor = LiveMap("s"), Monitor()
    fed(live, monitor, [TrackUpdate("uav2", 1.0, (track(7, "uav2-7", 0.0),))], 0.0)
    fed(live, monitor, [TrackUpdate("uav2", 1.1, (track(7, "uav2-7", 1.0),))], 1.0)
    state = fed(live, monitor, [TrackUpdate("uav2", 1.2, (track(7, "uav1-3", 2.0),))], 2.0)
    assert state["events"] == [{"event": "correction", "t": 1.2, "drone": "uav2",
                                "local_id": 7, "from_gid": "uav2-7", "to_gid": "uav1-3"}]


def test_a_snapshot_is_taken_at_most_every_half_second_of_wall_time():
    live, monitor = LiveMap("s"), Monitor()
    assert fed(live, monitor, [TrackUpdate("a", 1.0, (track(1, "a-1", 0.0),))], 10.0)[
        "counts"]["vehicles"] == 1
    two = (track(1, "a-1", 1.0), track(2, "a-2", 5.0))
    assert fed(live, monitor, [TrackUpdate("a", 1.1, two)], 10.1)["counts"]["vehicles"] == 1
    assert fed(live, monitor, [], 10.1 + SNAPSHOT_S)["counts"]["vehicles"] == 2


def test_trails_and_the_time_space_diagram_follow_the_main_road_over_their_windows():
    swarm = swarm_3()
    live, monitor = LiveMap("corridor3", road=main_road(swarm.roads.segments)), Monitor()
    for k in range(0, 101):  # 100 s of one vehicle at 5 m/s, eastbound
        state = fed(live, monitor, [TrackUpdate("uav1", float(k), (track(1, "uav1-1", 5.0 * k),))],
                    float(k))
    (vehicle,) = state["vehicles"]
    assert len(vehicle["trail"]) == TRAIL_S + 1 and vehicle["trail"][-1] == [500.0, -1.75]
    (series,) = state["time_space"]["series"]
    assert state["time_space"]["road"] == "road"
    assert series["points"][0] == [100.0 - TIME_SPACE_S, 5.0 * (100.0 - TIME_SPACE_S)]
    assert series["points"][-1] == [100.0, 500.0]


def test_a_vehicle_off_the_main_road_is_on_the_map_but_not_on_the_time_space_diagram():
    swarm = swarm_3()  # a 14 m road along y = 0, x 0..500
    live, monitor = LiveMap("corridor3", road=main_road(swarm.roads.segments)), Monitor()
    for k in range(3):
        state = fed(live, monitor, [TrackUpdate("uav1", float(k), (
            track(1, "uav1-1", 10.0 * k), track(2, "uav1-2", 100.0, 20.0 + k),
            track(3, "uav1-3", 520.0 + k)))], float(k))
    assert state["counts"]["vehicles"] == 3
    assert [s["key"] for s in state["time_space"]["series"]] == ["uav1-1"]


def test_without_roads_the_time_space_distance_is_the_distance_travelled():
    live, monitor = LiveMap("s"), Monitor()
    for k, (x, y) in enumerate([(0.0, 0.0), (3.0, 4.0), (3.0, 10.0)]):
        state = fed(live, monitor, [TrackUpdate("a", float(k), (track(1, "a-1", x, y),))], k)
    assert state["time_space"]["road"] is None
    assert [d for _, d in state["time_space"]["series"][0]["points"]] == [0.0, 5.0, 11.0]


def test_the_geometry_leaves_out_unbounded_roads():
    geometry = swarm_geometry(corridor_with_an_unbounded_road())
    assert [r["id"] for r in geometry["roads"]] == ["main"]
    assert [f["drone"] for f in geometry["footprints"]] == ["uav1", "uav2", "uav3"]
    assert sorted(o["edge"] for o in geometry["overlaps"]) == [
        "uav1->uav2", "uav2->uav1", "uav2->uav3", "uav3->uav2"]


@pytest.mark.parametrize("text, address", [("8080", ("127.0.0.1", 8080)),
                                           ("0.0.0.0:0", ("0.0.0.0", 0))])
def test_web_addresses(text, address):
    assert parse_web_address(text) == address


@pytest.mark.parametrize("text", ["", "http", ":80", "host:", "h:70000", "h:-1"])
def test_a_bad_web_address_is_one_line_naming_it(text):
    with pytest.raises(CliError, match=f"--web must be \\[HOST:\\]PORT .*got {text!r}"):
        start_web_map(text, "s", None)


def test_the_server_serves_the_page_the_geometry_and_the_state_and_refuses_a_busy_port():
    live, monitor = LiveMap("s"), Monitor()
    fed(live, monitor, [TrackUpdate("a", 1.0, (track(1, "a-1", 0.0),))], 0.0)
    server = WebMap(("127.0.0.1", 0), swarm_geometry(None), live.state)
    try:
        page = urllib.request.urlopen(server.url, timeout=5).read().decode()
        assert 'id="vehicle-count"' in page and "https://" not in page  # nothing from outside
        swarm = json.load(urllib.request.urlopen(server.url + "api/swarm", timeout=5))
        assert swarm == {"swarm": None, "roads": [], "footprints": [], "overlaps": []}
        state = json.load(urllib.request.urlopen(server.url + "api/state", timeout=5))
        assert state["counts"]["vehicles"] == 1
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(server.url + "nothing", timeout=5)
        port = int(server.url.rsplit(":", 1)[1].strip("/"))
        with pytest.raises(ValueError, match=f"--web 127.0.0.1:{port}: cannot listen"):
            WebMap(("127.0.0.1", port), {}, live.state)
    finally:
        server.close()


@pytest.mark.parametrize("argv", [
    ["monitor", "--swarm", "s", "--connect", "tcp/127.0.0.1:1", "--web", "localhost:http"],
    ["fleet", "--no-monitor", "--web", "127.0.0.1:99999"],
])
def test_the_commands_refuse_a_bad_web_address_in_one_line_with_exit_code_2(argv, capsys):
    from skyrelay.cli import main as cli

    assert cli(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"got {argv[-1]!r}" in err[0], err
