"""What users take away from a fleet run: the dashboard video, the exports, the OD.

One short real fleet (agent processes over Zenoh on loopback, through the CLI) with
``--video``, and a live export listening to it; then the run folder re-opened by ``export``,
``od`` and ``render-run``. Every process is stopped by the launcher (``Fleet.close``).
"""

from __future__ import annotations

import csv
import json
import threading
import time

import cv2
import pyarrow.parquet as pq
import pytest
import shapely.geometry

from skyrelay.cli import main as cli

DURATION_S = 6.0
# 3 s of wall time for the live export to hear, from when the agents are ready (the
# launcher's start file): started on the swarm file, its 15 s were over before three agents
# under a load average of 10 were ready.
SPEED = 2
LIVE_WAIT_S = 120.0  # for the fleet's agents to be ready


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    work = tmp_path_factory.mktemp("run")
    live: dict = {}

    def listen():
        deadline = time.monotonic() + LIVE_WAIT_S
        while not (work / "start").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        live["code"] = cli(["export", "--live", "--swarm", str(work / "swarm.toml"),
                            "--duration", "15", "--out", str(work / "live")])

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    code = cli(["fleet", "--scenario", "merge", "--duration", str(DURATION_S),
                "--speed", str(SPEED), "--work", str(work), "--no-monitor",
                "--video", str(work / "out.mp4")])
    thread.join(timeout=LIVE_WAIT_S)
    assert code == 0
    return work, live


def read_video(path):
    capture = cv2.VideoCapture(str(path))
    try:
        size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        frames = 0
        while capture.read()[0]:
            frames += 1
        return size, frames
    finally:
        capture.release()


def test_fleet_video_has_every_frame_and_render_run_a_chosen_few(run, capsys):
    work, _ = run
    manifest = json.loads((work / "run.json").read_text())
    assert manifest["scenario"] == "merge" and manifest["agents"] == ["uav1", "uav2", "uav3"]
    # Three 960x240 tiles under a 28 px header; one mosaic per frame at 10 Hz.
    assert read_video(work / "out.mp4") == ((960, 28 + 3 * 240), round(DURATION_S * 10))
    assert (work / "out.png").stat().st_size > 10_000
    assert cli(["render-run", str(work), "--start", "2", "--duration", "0.5", "--stride", "2",
                "--tile", "640x160", "--columns", "3"]) == 0
    assert read_video(work / "dashboard.mp4") == ((3 * 640, 28 + 160), 3)  # 2.0, 2.2, 2.4 s
    snapshot = cv2.imread(str(work / "dashboard.png"))
    assert snapshot.shape == (28 + 160, 3 * 640, 3)
    assert "3 frames" in capsys.readouterr().out


def test_export_round_trips_and_writes_valid_geojson(run):
    work, live = run
    assert cli(["export", str(work), "--out", str(work / "traj"),
                "--origin", "35.1856,33.3823,160"]) == 0
    with open(work / "traj.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    table = pq.read_table(work / "traj.parquet").to_pydict()
    assert list(rows[0]) == list(table) == ["gid", "t", "x", "y", "lat", "lon", "s", "d",
                                            "speed_kmh", "heading_deg", "lane", "moving",
                                            "drone"]
    assert len(rows) == len(table["gid"]) > 100
    for name, column in table.items():
        parsed = [type(column[0])(r[name]) if not isinstance(column[0], bool)
                  else r[name] == "1" for r in rows]
        assert parsed == column, name
    assert all(34.0 < v < 36.0 for v in table["lat"])
    geo = json.loads((work / "traj.geojson").read_text())
    assert geo["type"] == "FeatureCollection" and "skyrelay_frame" not in geo  # lon/lat
    kinds = {}
    for feature in geo["features"]:
        assert feature["type"] == "Feature" and isinstance(feature["properties"], dict)
        geometry = shapely.geometry.shape(feature["geometry"])
        assert geometry.is_valid and not geometry.is_empty, feature["properties"]
        if feature["geometry"]["type"] == "Polygon":
            ring = feature["geometry"]["coordinates"][0]
            assert ring[0] == ring[-1] and len(ring) >= 4
            assert shapely.geometry.LinearRing(ring).is_ccw  # RFC 7946 exterior winding
        lon, lat = geometry.centroid.coords[0]
        assert 33.0 < lon < 34.0 and 35.0 < lat < 35.5
        kinds[feature["properties"]["kind"]] = kinds.get(feature["properties"]["kind"], 0) + 1
    assert kinds["footprint"] == 3 and kinds["overlap"] == 4 and kinds["zone"] == 2
    moved = {g for g in table["gid"]
             if len({(x, y) for g2, x, y in zip(table["gid"], table["lon"], table["lat"])
                     if g2 == g}) >= 2}
    assert kinds["trajectory"] == len(moved) >= len(set(table["gid"])) - 3
    # The live export heard the same agents: its global IDs are among the run's.
    assert live.get("code") == 0
    with open(work / "live.csv", newline="") as f:
        live_gids = {r["gid"] for r in csv.DictReader(f)}
    assert live_gids and live_gids <= set(table["gid"])


def test_od_of_the_run_folder_equals_the_in_process_run(run):
    work, _ = run
    out = work / "od.json"
    assert cli(["od", str(work), "--methods", "skyrelay", "--json", str(out),
                "--plots", str(work / "plots")]) == 0
    regime = json.loads(out.read_text())["regimes"][0]
    fleet, sky = regime["methods"]["fleet"], regime["methods"]["skyrelay"]
    assert fleet["od"] == sky["od"]  # parity: the same global IDs, so the same trips
    for name in ("time_space.png", "hosr_by_regime.png", "latency_histogram.png"):
        assert (work / "plots" / name).stat().st_size > 5_000


def test_export_mcap_holds_the_run_in_foxglove_schemas(run):
    from mcap.reader import make_reader

    work, _ = run
    out = work / "run.mcap"
    assert cli(["export", str(work), "--mcap", str(out), "--origin", "35.1856,33.3823,160"]) == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        messages: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            messages.setdefault(channel.topic, []).append(
                (message.log_time, json.loads(message.data)))
    assert {t: s.name for t, s in schemas.items()} == {
        "/swarm/scene": "foxglove.SceneUpdate", "/swarm/map": "foxglove.GeoJSON",
        "/vehicles/scene": "foxglove.SceneUpdate", "/vehicles/fix": "foxglove.LocationFix",
        "/drones/fix": "foxglove.LocationFix"}
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    swarm = messages["/swarm/scene"][0][1]["entities"]
    assert sorted(e["id"] for e in swarm) == [
        "footprint/uav1", "footprint/uav2", "footprint/uav3",
        *sorted(e["id"] for e in swarm if e["id"].startswith("overlap/"))]
    assert sum(e["id"].startswith("overlap/") for e in swarm) == 4
    assert all(len(e["lines"][0]["points"]) >= 4 for e in swarm)
    scenes = messages["/vehicles/scene"]
    assert len(scenes) == round(DURATION_S * 10)  # one scene per frame time
    gids = {e["id"] for _, scene in scenes for e in scene["entities"]}
    fixes = messages["/vehicles/fix"]
    assert {fix["frame_id"] for _, fix in fixes} == gids
    assert all(34.0 < fix["latitude"] < 36.0 and 33.0 < fix["longitude"] < 34.0
               for _, fix in fixes)
    first = scenes[0][1]["entities"][0]
    assert first["cubes"][0]["size"]["x"] > 0 and first["id"] in first["texts"][0]["text"]
    drones = {fix["frame_id"] for _, fix in messages["/drones/fix"]}
    assert drones == {"uav1", "uav2", "uav3"}
    times = [t for topic in messages.values() for t, _ in topic]
    assert min(times) >= 1_767_225_600 * 10**9  # the simulated flight's epoch, in ns
    from sim_fleet.fleet.run_dir import open_run

    assert gids == {g for ids in open_run(work).output.all_gids().values() for g in ids.values()}
    # Without an origin there are no lat/lon for the fixes: one line, exit code 2.
    assert cli(["export", str(work), "--mcap", str(work / "no.mcap")]) == 2


def test_render_run_writes_only_what_it_is_asked_for(run, tmp_path):
    work, _ = run
    before = sorted((p.name, p.stat().st_mtime_ns) for p in work.iterdir() if p.is_file())
    snapshot = tmp_path / "only.png"
    assert cli(["render-run", str(work), "--snapshot", str(snapshot), "--at", "3"]) == 0
    assert snapshot.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["only.png"]
    assert sorted((p.name, p.stat().st_mtime_ns) for p in work.iterdir() if p.is_file()) \
        == before  # no video, no default snapshot


def test_overwrite_removes_the_earlier_runs_files_and_nothing_else(tmp_path):
    from sim_fleet.fleet.run_dir import clear_run, holds_run

    (tmp_path / "agents" / "uav1").mkdir(parents=True)
    (tmp_path / "agents" / "uav1" / "tracks.csv").write_text("old rows\n")
    for name in ("run.json", "swarm.toml", "swarm.uav2.toml", "notes.txt"):
        (tmp_path / name).write_text("x")
    assert holds_run(tmp_path)
    clear_run(tmp_path)
    assert not holds_run(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_the_fleet_video_is_h264_that_browsers_play(run):
    work, _ = run
    data = (work / "out.mp4").read_bytes()
    assert data[4:8] == b"ftyp" and b"avc1" in data[:4096]  # H.264, not FMP4
    assert data.index(b"moov") < data.index(b"mdat")  # the index first: plays while loading


def test_fleet_refuses_a_work_folder_that_holds_a_run(run, capsys):
    work, _ = run
    before = (work / "run.json").read_text()
    assert cli(["fleet", "--scenario", "merge", "--duration", "2", "--work", str(work),
                "--no-monitor"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "already holds a run" in err[-1] and "--overwrite" in err[-1]
    assert (work / "run.json").read_text() == before  # nothing touched


@pytest.mark.parametrize("argv, message", [
    (["export", "/nonexistent"], "not a fleet run folder"),
    (["export", "--live", "--out", "x"], "needs --swarm"),
    (["od", "--methods", "bogus"], "unknown 'bogus'"),
    (["render-run", "/nonexistent", "--stride", "0"], "--stride must be >= 1"),
    (["export", "/nonexistent"], "nothing to write"),
])
def test_bad_arguments_give_one_line_and_exit_code_2(argv, message, capsys, tmp_path):
    if "--out" not in argv and argv[0] == "export" and message != "nothing to write":
        argv = [*argv, "--out", str(tmp_path / "x")]
    assert cli(argv) == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
