"""Who waits for whom where two drones offer each other the same traffic.

A grid's motion frames carry every zone both ways (a heading sector cannot tell which way a
vehicle crosses an overlap), so a vehicle two drones first see at once (in view at the
start, out of an occlusion, appearing inside an overlap) has each asking the other. Without
a rule each waited for the other's ID until its second horizon (time gate plus calibration
slack, 5-30 s), held its watermark towards its other neighbours meanwhile, and then both
minted an ID. The rules, from the swarm file's order of drones alone:

- the earlier drone mints at its first decision and holds its watermark towards the later
  one until then, so the later one finds that ID at its own first decision;
- an entry whose asked upstreams all offer both ways decides at its first horizon: an
  earlier one that had the vehicle held its watermark for it, and a later one's offer that
  comes after the decision is the agreement checks' (``handover/agreement.py``: an ID minted
  after asking is checked against the late offers);
- a vehicle waiting for its ID never holds its watermark towards an earlier drone that feeds
  this one its zone, asked or not (this drone's decisions may wait on that one's). So a
  watermark waits only for a later drone, or for one the vehicle came from, and along any
  circle of waits the order would have to fall all the way round: none closes.

Where a zone's edges run one way (a corridor, a map's roads) none of this applies.
"""

from __future__ import annotations

from handover.topology import Swarm


class WaitOrder:
    """The rules above for one agent of ``swarm``."""

    def __init__(self, swarm: Swarm, agent_id: str) -> None:
        self._rank = {agent: i for i, agent in enumerate(swarm.agents)}
        self._me = self._rank[agent_id]
        self._inbound = {e.source: frozenset(e.zones) for e in swarm.upstream_edges(agent_id)}
        self._outbound = {e.target: frozenset(e.zones)
                          for e in swarm.downstream_edges(agent_id)}
        self._earlier_feeders: dict[str, tuple[str, ...]] = {}
        for source, zones in self._inbound.items():
            if self._rank[source] < self._me:
                for zone in zones:
                    self._earlier_feeders[zone] = (*self._earlier_feeders.get(zone, ()), source)

    def both_ways(self, upstream: str, zone: str | None) -> bool:
        """Whether ``upstream`` and this agent offer each other vehicles of ``zone``; for a
        vehicle of no zone yet, whether the edge back carries every zone the edge in does."""
        inbound, outbound = self._inbound[upstream], self._outbound.get(upstream, frozenset())
        return inbound <= outbound if zone is None else zone in inbound and zone in outbound

    def mints_before(self, upstream: str, zone: str | None) -> bool:
        """Whether this agent mints the ID of a vehicle of ``zone`` it and ``upstream`` may
        both have first seen at once (it is the earlier of the two)."""
        return self._me < self._rank[upstream] and self.both_ways(upstream, zone)

    def mints_first(self, upstreams: tuple[str, ...], zone: str | None) -> bool:
        """Whether an entry that asked ``upstreams`` and found no candidate at its first
        decision takes a new ID then, rather than wait for its second horizon."""
        return all(self.both_ways(u, zone) for u in upstreams)

    def never_waited_for(self, upstreams: tuple[str, ...], zone: str | None
                         ) -> tuple[str, ...]:
        """Of the upstreams an entry asked, those towards which its watermark never waits
        for its ID: all but those it mints before."""
        return tuple(u for u in upstreams if not self.mints_before(u, zone))

    def earlier_feeders(self, zone: str | None) -> tuple[str, ...]:
        """The upstreams earlier in the order that offer this agent ``zone``."""
        return self._earlier_feeders.get(zone, ()) if zone is not None else ()
