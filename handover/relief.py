"""Relief and gaps: the edges a swarm file implies for a drone that takes over a station, and
for a station that may be left empty (docs/relief.md).

A relief ``R`` of station ``X`` (``relieves = "X"``) gets a copy of each of ``X``'s edges, and a
handoff edge ``X -> R`` over ``X``'s whole view. A gap station ``X`` (``[swarm] gaps``) gives
each pair of edges ``A -> X``, ``X -> B`` a gap edge ``A -> B`` across it, used by ``B`` only
once ``X`` is gone, and matched with the gap in its gates (``gap_params``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

from shapely.geometry import Polygon

from handover.params import HandoverParams

if TYPE_CHECKING:
    from handover.offers import UpstreamView
    from handover.topology import AgentSpec, Edge, Swarm

# The outgoing agent leaves once its relief claimed every vehicle it had in view, or this long
# (data s) after it saw the relief's token: the relief's entries are decided within about 5 s.
RELIEF_HANDOFF_S = 20.0
# How much a vehicle's speed may change (share) while it crosses a gap: it widens the
# longitudinal gate by this share of the gap's length.
GAP_SPEED_TOLERANCE = 0.15
# How much wider (road widths) the lateral gate is across a gap: no overlap aligns the two
# drones' frames there, and a compass error of 3 deg alone puts a point 100 m from a drone's
# centre 5 m across the road, up to 10 m between two drones (0.6 of a 14 m road: 8.4 m).
GAP_LATERAL_SLACK = 0.6


def check_stations(agents: Mapping[str, AgentSpec], gaps: Sequence[str]) -> None:
    """``ValueError`` naming a relief of an unknown agent or of another relief, or a gap
    station that is not a station."""
    for agent, spec in agents.items():
        station = spec.relieves
        if station is None:
            continue
        if station not in agents:
            raise ValueError(f"agent {agent!r} relieves {station!r}, an unknown agent "
                             f"(agents: {', '.join(agents)})")
        if agents[station].relieves is not None:
            raise ValueError(f"agent {agent!r} relieves {station!r}, itself a relief "
                             f"(of {agents[station].relieves!r}): relieve the station")
    if isinstance(gaps, str):
        raise ValueError(f"swarm gaps must be a list of agent ids, got {gaps!r}")
    stations = [a for a, spec in agents.items() if spec.relieves is None]
    for station in gaps:
        if station not in stations:
            raise ValueError(f"swarm gaps names {station!r}, which is not a station "
                             f"(stations: {', '.join(stations)})")


def derived_edges(agents: Mapping[str, AgentSpec], edges: Sequence[Edge], zone_ids: Sequence[str],
                  gaps: Sequence[str], footprints: Mapping[str, Polygon]) -> tuple[Edge, ...]:
    """The relief, handoff and gap edges of the declared ``edges`` (in that order)."""
    from handover.topology import Edge

    out: list[Edge] = []
    pairs = {(e.source, e.target) for e in edges}
    for relief, spec in agents.items():
        station = spec.relieves
        if station is None:
            continue
        for e in edges:
            if e.target == station and e.source != relief:
                out.append(Edge(e.source, relief, e.polygon, e.zones, kind="relief"))
            elif e.source == station and e.target != relief:
                out.append(Edge(relief, e.target, e.polygon, e.zones, kind="relief"))
        view = footprints[station].intersection(footprints[relief])
        if isinstance(view, Polygon) and view.area > 0 and (station, relief) not in pairs:
            out.append(Edge(station, relief, view, tuple(zone_ids), kind="handoff"))
    for station in gaps:
        for into in (e for e in edges if e.target == station):
            for out_of in (e for e in edges if e.source == station):
                zones = tuple(z for z in into.zones if z in out_of.zones)
                if into.source == out_of.target or not zones or (
                        into.source, out_of.target) in pairs:
                    continue
                out.append(Edge(into.source, out_of.target, into.polygon, zones, kind="gap",
                                via=station, entry_polygon=out_of.polygon,
                                gap_m=float(into.polygon.distance(out_of.polygon))))
    return tuple(out)


def edge_in_use(edge: Edge, views: Mapping[str, UpstreamView],
                reliefs: Mapping[str, str]) -> bool:
    """Whether a new track may come over ``edge`` now: from a relief once its token is seen,
    across a gap once the station it crosses has left (its token lost)."""
    if edge.source in reliefs:
        return views[edge.source].alive is True
    if edge.kind == "gap":
        station = views.get(edge.via)
        return station is not None and station.alive is False
    return True


def flying_upstream(upstreams: Sequence[str], reliefs: Mapping[str, str],
                    views: Mapping[str, UpstreamView]) -> str | None:
    """Of an entry's upstreams that are one station and its reliefs (one place), the one
    whose frame it is aligned with: the relief once the station is gone, else the station.
    None when the upstreams are not so (one upstream, or several places)."""
    if len(upstreams) < 2 or len({reliefs.get(u, u) for u in upstreams}) > 1:
        return None
    flying = [u for u in upstreams if views[u].alive is not False]
    stations = [u for u in flying if u not in reliefs]
    return (stations or flying or list(upstreams))[0]


def relief_and_gap_upstreams(swarm: Swarm, edges: Sequence[Edge],
                             views: Mapping[str, UpstreamView],
                             params: HandoverParams) -> dict[str, HandoverParams]:
    """An engine's upstreams (``edges`` into it, their ``views``): a relief's view starts
    gone (not waited for until its token is seen); returns the parameters of each upstream
    across a gap (``gap_params``), by its name."""
    for relief in swarm.reliefs.keys() & views.keys():
        views[relief].alive = False
    return {e.source: gap_params(params, e.gap_m) for e in edges if e.kind == "gap"}


def gap_params(params: HandoverParams, gap_m: float) -> HandoverParams:
    """The handover parameters across a gap of ``gap_m`` metres: the time gate grows by the
    time to cross it at the slowest speed a heading is trusted at (an entry's own speed is
    often not known yet when it is decided; the offer's speed carries its sample across, and
    the longitudinal gate judges that), the TTL by the distance (its time to clear), the
    longitudinal gate by ``GAP_SPEED_TOLERANCE`` of it and the lateral gate by
    ``GAP_LATERAL_SLACK``. A lateral error at its gate costs as much as a longitudinal one at
    its gate, and a candidate at both gates as much as a new ID (``new_id_cost``: matching
    weighs this upstream's costs in units of it)."""
    gate_m = params.longitudinal_gate_m + GAP_SPEED_TOLERANCE * gap_m
    lateral_gate = params.lateral_gate + GAP_LATERAL_SLACK
    crossing_s = gap_m / max(params.heading_min_speed_mps, params.slow_reference_mps)
    return replace(
        params,
        time_gate_s=params.time_gate_s + crossing_s,
        max_gap_s=params.max_gap_s + crossing_s,
        ttl_clear_distance_m=params.ttl_clear_distance_m + gap_m,
        longitudinal_gate_m=gate_m,
        lateral_gate=lateral_gate,
        longitudinal_weight_per_m=lateral_gate / gate_m,
        new_id_cost=2.0 * lateral_gate,
    )
