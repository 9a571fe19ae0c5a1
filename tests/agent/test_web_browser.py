"""The live web map end to end: three drones' buses publish over Zenoh on loopback, the
monitor runs as its own process (``skyrelay monitor --web``), ``/api/state`` is read over HTTP
and the page is loaded in headless Chromium (``make browser`` installs it), which must show
the right numbers of vehicles and drones. The screenshot is kept in test-artifacts/."""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from net_ports import ports
from handover.messages import Claim, TelemetryHealth, TrackState, TrackUpdate
from protocol.zenoh_bus import ZenohBus, ZenohBusConfig

ROOT = Path(__file__).resolve().parents[2]
SWARM_FILE = ROOT / "deploy" / "swarm-3.toml"
SWARM = "corridor3"  # the name in SWARM_FILE
ARTIFACTS = ROOT / "test-artifacts"
WINDOW = (1400, 900)
WAIT_S = 15.0

# What the drones see: uav1-2 is in the overlap of uav1 and uav2 (one vehicle, seen twice),
# uav3 has a vehicle with no global ID yet (and stale telemetry).
TRACKS = {
    "uav1": (TrackState(1, "uav1-1", 60.0, -1.75, 13.0, 0.0, True),
             TrackState(2, "uav1-2", 170.0, -5.25, 16.0, 0.0, True)),
    "uav2": (TrackState(5, "uav1-2", 171.0, -5.25, 16.0, 0.0, True),
             TrackState(6, "uav2-6", 240.0, 1.75, 14.0, 3.14159, True)),
    "uav3": (TrackState(3, None, 420.0, -1.75, 12.0, 0.0, True),),
}
VEHICLES = 4  # uav1-1, uav1-2, uav2-6 and uav3's pending track


def get_json(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as response:
        return json.load(response)


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def drones():
    endpoints = ports(3)
    names = ["uav1", "uav2", "uav3"]
    buses = []
    try:
        for i, name in enumerate(names):
            near = frozenset(names[j] for j in (i - 1, i + 1) if 0 <= j < 3)
            buses.append(ZenohBus(ZenohBusConfig(
                SWARM, name, near, near, (endpoints[i],),
                tuple(endpoints[j] for j in (i - 1, i + 1) if 0 <= j < 3))))
        yield buses
    finally:
        for bus in buses:
            bus.close()


@pytest.fixture(scope="module")
def monitor(drones):
    """``skyrelay monitor --web 127.0.0.1:0`` as a process; yields the page's URL."""
    command = [sys.executable, "-m", "skyrelay.cli", "monitor", "--swarm", str(SWARM_FILE),
               "--web", "127.0.0.1:0", "--duration", "60",
               *(f"--connect={b.config.listen[0]}" for b in drones)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, cwd=ROOT)
    try:
        line = process.stderr.readline()
        match = re.fullmatch(r"live map: (http://\S+)\n", line)
        assert match, f"the monitor's first line: {line!r}"
        yield match.group(1)
    finally:
        process.terminate()
        process.wait(timeout=10)


def publish_until_shown(drones, url: str) -> dict:
    """Each drone publishes its tracks every 0.2 s (as an agent does every frame) until the
    monitor's state shows them all, alive, and uav2's one claim of uav1-2 (sent once the
    monitor has uav2's tracks: its claims subscriber was declared with the tracks')."""
    deadline, t = time.monotonic() + WAIT_S, 10.0
    state = get_json(url + "api/state")
    claimed = state["counts"]["handovers"] > 0
    while time.monotonic() < deadline:
        t += 0.2
        for bus in drones:
            bus.publish(TrackUpdate(bus.agent, t, TRACKS[bus.agent]))
            stale = bus.agent == "uav3"  # its pose is late: it holds its tracks
            bus.publish(TelemetryHealth(bus.agent, t, 2.5 if stale else 0.1, 0.05, 10.0, stale,
                                        3 if stale else 0, 0, 0, 0))
        heard = {d["id"] for d in state["drones"] if d["lag_s"] is not None}
        if not claimed and "uav2" in heard:
            drones[1].publish(Claim("uav2", "uav1", "uav1-2", 9.0, 5))
            claimed = True
        time.sleep(0.2)
        state = get_json(url + "api/state")
        if (state["counts"]["vehicles"] == VEHICLES and state["counts"]["handovers"]
                and all(d["alive"] and d["lag_s"] is not None and d["pose_age_s"] is not None
                        for d in state["drones"])):
            return state
    raise AssertionError(f"the monitor's state never showed every drone's tracks: {state}")


def test_api_state_shows_every_drone_and_vehicle_received_over_zenoh(drones, monitor):
    state = publish_until_shown(drones, monitor)
    assert state["swarm"] == SWARM
    assert [d["id"] for d in state["drones"]] == ["uav1", "uav2", "uav3"]
    by_key = {v["key"]: v for v in state["vehicles"]}
    assert set(by_key) == {"uav1-1", "uav1-2", "uav2-6", "uav3:3"}
    assert by_key["uav1-2"]["handovers"] == 1 and not by_key["uav1-2"]["provisional"]
    assert by_key["uav2-6"]["speed_kmh"] == pytest.approx(50.4)
    assert any(e["event"] == "handover" and e["gid"] == "uav1-2" for e in state["events"])
    assert [(d["pose_age_s"], d["telemetry_stale"]) for d in state["drones"]] == [
        (0.1, False), (0.1, False), (2.5, True)]
    geometry = get_json(monitor + "api/swarm")
    assert [f["drone"] for f in geometry["footprints"]] == ["uav1", "uav2", "uav3"]


def test_the_page_shows_them_in_headless_chromium(drones, monitor):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        reason = "no chromium binary on PATH: `make browser` installs Debian's chromium"
        print(reason)
        pytest.skip(reason)
    publish_until_shown(drones, monitor)
    flags = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             "--no-first-run", f"--window-size={WINDOW[0]},{WINDOW[1]}",
             "--virtual-time-budget=4000"]  # the page's fetches and first polls complete
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "web_map.png"
    shot.unlink(missing_ok=True)
    dom = subprocess.run([*flags, "--dump-dom", f"--screenshot={shot}", monitor],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    shown = {name: re.search(rf'id="{name}-count">(\d+)<', dom) for name in ("vehicle", "drone")}
    assert shown["vehicle"] and int(shown["vehicle"].group(1)) == VEHICLES, dom[-2000:]
    assert shown["drone"] and int(shown["drone"].group(1)) == 3
    assert 'data-ready="1"' in dom
    assert len(re.findall(r'<tr data-drone="uav\d">', dom)) == 3
    assert re.search(r'<tr data-drone="uav3">.*?2\.5 s stale</td>', dom)  # its pose age
    assert png_size(shot) == WINDOW
    print(f"\nscreenshot of the live map: {shot}")
