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
LIVE_WAIT_S = 60.0  # for the fleet's swarm file to appear


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    work = tmp_path_factory.mktemp("run")
    live: dict = {}

    def listen():
        deadline = time.monotonic() + LIVE_WAIT_S
        while not (work / "swarm.toml").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        live["code"] = cli(["export", "--live", "--swarm", str(work / "swarm.toml"),
                            "--duration", "15", "--out", str(work / "live")])

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    code = cli(["fleet", "--scenario", "merge", "--duration", str(DURATION_S), "--speed", "4",
                "--work", str(work), "--no-monitor", "--video", str(work / "out.mp4")])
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


@pytest.mark.parametrize("argv, message", [
    (["export", "/nonexistent"], "not a fleet run folder"),
    (["export", "--live", "--out", "x"], "needs --swarm"),
    (["od", "--methods", "bogus"], "unknown 'bogus'"),
    (["render-run", "/nonexistent", "--stride", "0"], "--stride must be >= 1"),
])
def test_bad_arguments_give_one_line_and_exit_code_2(argv, message, capsys, tmp_path):
    if "--out" not in argv and argv[0] == "export":
        argv = [*argv, "--out", str(tmp_path / "x")]
    assert cli(argv) == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
