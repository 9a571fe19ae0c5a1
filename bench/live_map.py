"""The live map's cost in the monitor's loop, and the size of what the page fetches.

    .venv/bin/python -m bench.live_map [--seconds 60]

Three drones of deploy/swarm-3.toml each publish 10 track updates per data second, each
vehicle seen by one drone, at 30 (a busy corridor) and 300 vehicles. Every update is one
drain of the monitor's loop (``Monitor.ingest`` then ``LiveMap.update``, at 0.1 s of wall time
per data 0.1 s); a drain that takes a snapshot (every ``SNAPSHOT_S``) is timed apart. The
size is ``/api/state``'s JSON once the time-space window is full.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from agent.live_map import LiveMap, main_road
from agent.monitor import Monitor
from bench.markdown import markdown_table
from handover.messages import TrackState, TrackUpdate

SWARM = load_swarm_file(Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml")
UPDATE_S = 0.1
VEHICLE_COUNTS = (30, 300)
SPEED_MPS = 15.0


def updates(t: float, vehicles: int) -> list[TrackUpdate]:
    """Each drone's tracks at ``t``: vehicles spread along the 500 m road, eastbound."""
    drones = sorted(SWARM.agents)
    per = vehicles // len(drones)
    return [TrackUpdate(d, t, tuple(
        TrackState(i, f"{d}-{i}", (i * 500.0 / per + SPEED_MPS * t) % 500.0, -1.75,
                   SPEED_MPS, 0.0, True) for i in range(per))) for d in drones]


def run(vehicles: int, seconds: float) -> dict:
    live = LiveMap(SWARM.name, tuple(SWARM.agents), main_road(SWARM.roads.segments))
    monitor = Monitor()
    drains, snapshots = [], []
    for k in range(round(seconds / UPDATE_S)):
        t = k * UPDATE_S
        items = updates(t, vehicles)
        before = live.state()
        start = time.perf_counter()
        live.update(monitor, monitor.ingest(items), t)
        (snapshots if live.state() is not before else drains).append(time.perf_counter() - start)
    body = json.dumps(live.state()).encode()
    return {"vehicles": vehicles, "drain_ms": 1e3 * float(np.median(drains)),
            "snapshot_ms": 1e3 * float(np.median(snapshots)), "state_kb": len(body) / 1e3}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="data seconds per count")
    args = parser.parse_args()
    rows = [run(n, args.seconds) for n in VEHICLE_COUNTS]
    print(markdown_table(
        [["vehicles", "drain, median (ms)", "drain with a snapshot, median (ms)",
          "/api/state (kB)"],
         *([str(r["vehicles"]), f"{r['drain_ms']:.2f}", f"{r['snapshot_ms']:.1f}",
            f"{r['state_kb']:.0f}"] for r in rows)]))


if __name__ == "__main__":
    main()
