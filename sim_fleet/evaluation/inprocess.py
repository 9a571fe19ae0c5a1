"""Run one handover engine per drone in one process, over the in-memory network.

This is the reference run: the fleet launcher's parity is measured against it, and the
evaluation harness and the unit tests drive it. Every agent steps at the same data times;
messages take the network's (simulated) delay.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from handover.drain import drain_times
from handover.engine import HandoverEngine
from handover.records import Assignment, Observation
from handover.messages import Watermark
from handover.params import HandoverParams
from handover.topology import Swarm
from protocol.memory_bus import InMemoryNetwork

ObserveFn = Callable[[str, float], list[Observation]]


@dataclass
class SwarmRun:
    """Global IDs given by each agent: ``gids[agent][local_id]``, with every assignment.

    ``watermark_lag_s``: the most any agent's watermark trailed its frame time (data s):
    vehicles still waiting for their ID hold it back, for ``max_hold_s`` at most.
    """

    gids: dict[str, dict[int, str]] = field(default_factory=dict)
    assignments: dict[str, list[Assignment]] = field(default_factory=dict)
    messages_sent: int = 0
    watermark_lag_s: float = 0.0


def neighbours(swarm: Swarm, agent: str) -> set[str]:
    return {e.target for e in swarm.downstream_edges(agent)} | {
        e.source for e in swarm.upstream_edges(agent)
    }


def run_in_process(
    swarm: Swarm,
    params: HandoverParams,
    times: Iterable[float],
    observe: ObserveFn,
    network: InMemoryNetwork | None = None,
    on_assignment: Callable[[str, Assignment], None] | None = None,
) -> SwarmRun:
    """Step every agent at each of ``times`` with ``observe(agent, t)``; return the global IDs."""
    network = network or InMemoryNetwork()
    agents = sorted(swarm.agents)
    engines = {a: HandoverEngine(a, swarm, params) for a in agents}
    buses = {a: network.endpoint(a, neighbours(swarm, a)) for a in agents}
    run = SwarmRun(gids={a: {} for a in agents}, assignments={a: [] for a in agents})

    def collect(agent: str) -> None:
        for assignment in engines[agent].take_assignments():
            run.assignments[agent].append(assignment)
            run.gids[agent][assignment.local_id] = assignment.gid
            if on_assignment is not None:
                on_assignment(agent, assignment)

    now = 0.0
    for now in times:
        network.advance(now)
        for agent in agents:
            outbox = engines[agent].step(observe(agent, now), buses[agent].receive(now), now)
            for message in outbox:
                if isinstance(message, Watermark):
                    run.watermark_lag_s = max(run.watermark_lag_s, now - message.t)
                buses[agent].publish(message)
            collect(agent)
    # Let in-flight messages arrive and entries resolve as they would in a live swarm.
    for now in drain_times(now, params, network.max_delay_s):
        network.advance(now)
        for agent in agents:
            for message in engines[agent].step([], buses[agent].receive(now), now):
                buses[agent].publish(message)
            collect(agent)
    for agent in agents:
        engines[agent].flush(now)
        collect(agent)
    run.messages_sent = network.stats.sent
    return run
