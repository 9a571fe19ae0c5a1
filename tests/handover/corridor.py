"""Shared fixture for scripted handover scenarios on the three-drone corridor of deploy/."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from handover.params import HandoverParams
from sim_fleet.evaluation.inprocess import SwarmRun, run_in_process
from sim_fleet.traffic.scripted import ScriptedVehicle, ideal_trackers
from protocol.memory_bus import InMemoryNetwork

SWARM_FILE = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"
FRAME_S = 0.1
EAST_LANES = (-1.75, -5.25)
WEST_LANES = (1.75, 5.25)


def swarm():
    return load_swarm_file(SWARM_FILE)


def run_script(
    vehicles: list[ScriptedVehicle],
    duration_s: float,
    params: HandoverParams | None = None,
    network: InMemoryNetwork | None = None,
) -> dict[int, list[str]]:
    """Run the script through three engines; return each vehicle's global IDs, upstream first."""
    topology = swarm()
    trackers = ideal_trackers(topology)
    times = np.round(np.arange(0.0, duration_s, FRAME_S), 6)
    run = run_in_process(
        topology, params or HandoverParams(), times,
        lambda agent, t: trackers[agent].observe(vehicles, t), network,
    )
    return vehicle_gids(run, {a: tr.truth for a, tr in trackers.items()})


def vehicle_gids(run: SwarmRun, truth: dict[str, dict[int, int]]) -> dict[int, list[str]]:
    """Per vehicle, the distinct global IDs it carried, in order of first assignment time."""
    carried: dict[int, list[tuple[float, str]]] = defaultdict(list)
    for agent, assignments in run.assignments.items():
        for a in assignments:
            carried[truth[agent][a.local_id]].append((a.t_entry, a.gid))
    result = {}
    for vehicle, items in carried.items():
        ordered: list[str] = []
        for _, gid in sorted(items):
            if gid not in ordered:
                ordered.append(gid)
        result[vehicle] = ordered
    return result
