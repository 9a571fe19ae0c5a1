"""``skyrelay demo``: a scripted corridor through three handover engines, printing each handover.

No SUMO, no camera: vehicles on scripted paths, ideal trackers, the real engines and codec
over the in-memory network with a little delay and jitter.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from handover.records import Assignment
from handover.params import HandoverParams
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import ScriptedVehicle, cruise, ideal_trackers

DEMO_SWARM = Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml"
FRAME_S = 0.1


def demo_vehicles() -> list[ScriptedVehicle]:
    """An overtaking pair, a platoon, opposing traffic and a side-road entry."""
    return [
        cruise(1, 0.0, -20.0, 520.0, -1.75, 13.0),
        cruise(2, 0.0, -45.0, 520.0, -5.25, 16.0),
        *(cruise(10 + i, 4.0, -20.0 - 8.0 * i, 520.0, -1.75, 12.0) for i in range(4)),
        cruise(20, 1.0, 520.0, -20.0, 1.75, 14.0),
        ScriptedVehicle(30, ((24.0, 340.0, -40.0), (26.0, 342.0, -5.25), (32.0, 450.0, -5.25))),
    ]


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=50.0, help="seconds of traffic")


def run(args) -> int:
    return main(duration_s=args.duration)


def main(duration_s: float = 50.0, out=sys.stdout) -> int:
    swarm = load_swarm_file(DEMO_SWARM)
    vehicles = demo_vehicles()
    trackers = ideal_trackers(swarm)
    network = InMemoryNetwork(delay_s=0.05, jitter_s=0.05, rng=np.random.default_rng(7))

    def report(agent: str, a: Assignment) -> None:
        vehicle = trackers[agent].truth[a.local_id]
        if a.upstream is None:
            print(f"t={a.t_decided:6.1f}s  {agent} track {a.local_id:<3d} new ID   {a.gid:<10s}"
                  f" (vehicle {vehicle})", file=out)
        else:
            print(f"t={a.t_decided:6.1f}s  {agent} track {a.local_id:<3d} handover {a.gid:<10s}"
                  f" from {a.upstream} (vehicle {vehicle}, cost {a.cost:.3f})", file=out)

    times = np.round(np.arange(0.0, duration_s, FRAME_S), 6)
    run = run_in_process(
        swarm, HandoverParams(), times, lambda agent, t: trackers[agent].observe(vehicles, t),
        network, on_assignment=report,
    )
    handovers = sum(a.upstream is not None for items in run.assignments.values() for a in items)
    print(f"\n{handovers} handovers, {run.messages_sent} messages on the bus", file=out)
    return 0
