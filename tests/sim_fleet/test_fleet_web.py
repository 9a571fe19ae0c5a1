"""``skyrelay fleet --web``: the live map of real agent processes, read over HTTP while they
run (the page itself is tested in a browser in tests/agent/test_web_browser.py)."""

from __future__ import annotations

import json
import re
import threading
import urllib.request

import pytest

from sim_fleet.fleet.fleet_cmd import run_fleet
from sim_fleet.fleet.launcher import FleetConfig
from sim_fleet.world import WorldConfig

POLL_S = 0.5


@pytest.mark.slow
def test_the_fleet_serves_the_live_map_while_its_agents_run(tmp_path):
    lines: list[str] = []
    states: list[dict] = []
    stop = threading.Event()

    def poll() -> None:  # as the page does, every 500 ms once the URL is announced
        while not stop.wait(POLL_S):
            urls = [m.group(1) for line in lines if (m := re.search(r"live map: (\S+)", line))]
            if urls:
                try:
                    with urllib.request.urlopen(urls[0] + "api/state", timeout=5) as r:
                        states.append(json.load(r))
                except OSError:
                    pass  # the server closes with the fleet's end

    poller = threading.Thread(target=poll, daemon=True)
    poller.start()
    try:
        report = run_fleet(WorldConfig(scenario="free-flow", duration_s=20.0),
                           FleetConfig(tmp_path, speed=4.0), progress=lines.append,
                           web="127.0.0.1:0")
    finally:
        stop.set()
        poller.join(timeout=10)
    assert states, f"no state was read from the live map; progress: {lines}"
    busiest = max(states, key=lambda s: s["counts"]["vehicles"])
    assert busiest["counts"]["drones"] == report["settings"]["drones"]
    assert busiest["counts"]["vehicles"] > 0
    assert any(all(d["alive"] for d in s["drones"]) for s in states)
    handovers = max(s["counts"]["handovers"] for s in states)
    claimed = sum(a["handovers"] for a in report["fleet"]["agents"].values() if a)
    assert 0 < handovers <= claimed  # each handover the agents made, seen once at most
