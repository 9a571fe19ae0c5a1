"""Relief and gaps in the pure core (docs/relief.md): the edges a swarm file implies, and
engines handing vehicles to a relief and across an empty station."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from handover.engine import HandoverEngine
from handover.matching import Candidate, Entry, pair_cost
from handover.messages import PeerState
from handover.offers import InboundOffer, OfferSample
from handover.relief import GAP_SPEED_TOLERANCE, gap_params
from handover.swarm_file import parse_swarm
from handover.topology import TopologyError
from sim_fleet.traffic.scripted import IdealTracker, cruise
from corridor import EAST_LANES, FRAME_S, SWARM_FILE


def mapping(relief: bool = False, gaps: tuple[str, ...] = ()) -> dict:
    with open(SWARM_FILE, "rb") as f:
        m = tomllib.load(f)
    if relief:
        station = next(a for a in m["agents"] if a["id"] == "uav2")
        m["agents"].append({**station, "id": "uav2r", "relieves": "uav2",
                            "endpoint": "tcp/127.0.0.1:7450"})
    if gaps:
        m["swarm"]["gaps"] = list(gaps)
    return m


def test_a_swarm_file_without_reliefs_or_gaps_has_exactly_its_declared_edges():
    swarm = parse_swarm(mapping())
    assert swarm.edges == swarm.declared_edges and len(swarm.edges) == 4
    assert swarm.reliefs == {}


def test_a_relief_copies_its_stations_edges_and_gets_a_handoff_edge_over_its_view():
    swarm = parse_swarm(mapping(relief=True))
    derived = {(e.source, e.target): e for e in swarm.edges if e.kind != "overlap"}
    assert set(derived) == {("uav1", "uav2r"), ("uav2r", "uav3"), ("uav3", "uav2r"),
                            ("uav2r", "uav1"), ("uav2", "uav2r")}
    assert derived["uav1", "uav2r"].polygon.equals(swarm.edge("uav1", "uav2").polygon)
    handoff = derived["uav2", "uav2r"]
    assert handoff.kind == "handoff" and set(handoff.zones) == {"eastbound", "westbound"}
    assert handoff.polygon.area == pytest.approx(swarm.footprint("uav2").area)
    assert swarm.reliefs == {"uav2r": "uav2"}


def test_a_gap_station_gives_its_neighbours_an_edge_across_it():
    swarm = parse_swarm(mapping(gaps=("uav2",)))
    gaps = {(e.source, e.target): e for e in swarm.edges if e.kind == "gap"}
    assert set(gaps) == {("uav1", "uav3"), ("uav3", "uav1")}
    east = gaps["uav1", "uav3"]
    assert east.via == "uav2" and east.zones == ("eastbound",)
    assert east.polygon.equals(swarm.edge("uav1", "uav2").polygon)  # uav1's exit
    assert east.entrance.equals(swarm.edge("uav2", "uav3").polygon)  # uav3's entrance
    assert east.gap_m == pytest.approx(100.0)


@pytest.mark.parametrize("change, message", [
    (lambda m: m["agents"].append({**m["agents"][0], "id": "uav9", "relieves": "uav7"}),
     "'uav9' relieves 'uav7', an unknown agent"),
    (lambda m: m["agents"].append({**m["agents"][0], "id": "uav9", "relieves": "uav9"}),
     "'uav9' relieves itself"),
    (lambda m: m["agents"].append({**m["agents"][0], "id": "uav9", "relieves": "uav2r"}),
     "relieves 'uav2r', itself a relief"),
    (lambda m: m["swarm"].update(gaps=["uav7"]), "gaps names 'uav7', which is not a station"),
    (lambda m: m["swarm"].update(gaps="uav2"), "swarm.gaps must be an array"),
])
def test_bad_reliefs_and_gaps_are_named(change, message):
    m = mapping(relief=True)
    change(m)
    with pytest.raises(TopologyError, match=message):
        parse_swarm(m)


def test_across_a_gap_the_time_and_longitudinal_gates_grow_with_its_length():
    params = parse_swarm(mapping()).handover
    offer = InboundOffer("uav1-1", "eastbound", 10.0,
                         [OfferSample(12.0, 195.0, -0.12, 15.0, 0.0)])
    # 8 s later across a 100 m gap, 6 m behind where its last speed would have put it.
    entry = Entry(7, 20.0, 309.0, -0.12, "eastbound", 0.0, 14.0, 1, ("uav1",))
    candidate = Candidate("uav1", offer)
    assert pair_cost(entry, candidate, params, 21.0) == np.inf  # past the overlap's time gate
    across = gap_params(params, 100.0)
    assert pair_cost(entry, candidate, across, 21.0) < params.new_id_cost
    assert across.longitudinal_gate_m == params.longitudinal_gate_m + GAP_SPEED_TOLERANCE * 100
    predicted = 195.0 + 15.0 * 8.0
    far = Entry(7, 20.0, predicted + across.longitudinal_gate_m + 1.0, -0.12, "eastbound", 0.0,
                14.0, 1, ("uav1",))
    assert pair_cost(far, candidate, across, 21.0) == np.inf


class Swarmlet:
    """Engines of some agents of a swarm, their messages routed at once; an agent not started
    yet gets what was sent to it when it starts (as its resync would), one that left nothing."""

    def __init__(self, swarm, agents, vehicles, starts=None, leaves=None):
        self.swarm, self.vehicles = swarm, vehicles
        self.engines = {a: HandoverEngine(a, swarm, swarm.handover) for a in agents}
        self.trackers = {a: IdealTracker(a, swarm.footprint(a)) for a in agents}
        self.starts, self.leaves = starts or {}, leaves or {}
        self.inbox = {a: [] for a in agents}
        self.assignments = {a: [] for a in agents}

    def tell(self, agent, message):
        if agent in self.engines and agent not in self._left:
            self.inbox[agent].append(message)

    def run(self, until_s, peer_events=()):
        self._left = set()
        events = sorted(peer_events, key=lambda e: e[0])
        for t in np.round(np.arange(0.0, until_s, FRAME_S), 6):
            while events and events[0][0] <= t:
                _, to, state = events.pop(0)
                self.tell(to, state)
            for agent, engine in self.engines.items():
                if agent in self._left or t < self.starts.get(agent, 0.0):
                    continue
                if t >= self.leaves.get(agent, np.inf):
                    self._route(agent, engine.flush(t))
                    self._left.add(agent)
                    continue
                inbox, self.inbox[agent] = self.inbox[agent], []
                seen = self.trackers[agent].observe(self.vehicles, t)
                self._route(agent, engine.step(seen, inbox, t))
                self.assignments[agent] += engine.take_assignments()
        return self

    def _route(self, sender, outbox):
        for message in outbox:
            receiver = getattr(message, "receiver", None)
            for agent in self.engines:
                if agent != sender and receiver in (None, agent):
                    self.tell(agent, message)

    def gids(self, agent):
        """Each scripted vehicle's global ID at ``agent``."""
        truth = self.trackers[agent].truth
        return {truth[a.local_id]: a.gid for a in self.assignments[agent]}


def east(vehicle_id, t0, lane=0, x0=0.0, speed=15.0):
    return cruise(vehicle_id, t0, x0, 500.0, EAST_LANES[lane], speed)


def test_across_an_empty_station_uav3_takes_uav1s_ids_once_uav2_is_known_gone():
    swarm = parse_swarm(mapping(gaps=("uav2",)))
    vehicles = [east(1, 0.0), east(2, 1.5, lane=1), east(3, 4.0, speed=12.0)]
    gone = [(0.0, a, PeerState("uav2", False)) for a in ("uav1", "uav3")]
    run = Swarmlet(swarm, ["uav1", "uav3"], vehicles).run(60.0, gone)
    assert run.gids("uav3") == run.gids("uav1") == {1: "uav1-1", 2: "uav1-2", 3: "uav1-3"}
    # With uav2 not known gone, uav3 waits for it, then gives new IDs: no edge across.
    waited = Swarmlet(swarm, ["uav1", "uav3"], vehicles).run(60.0)
    assert not set(waited.gids("uav3").values()) & set(waited.gids("uav1").values())


def test_a_relief_takes_every_vehicle_in_the_stations_view_and_hands_them_on():
    swarm = parse_swarm(mapping(relief=True))
    # At 12 s, when uav2r comes: vehicle 1 mid-view, 2 in uav1 -> uav2; 3 comes after uav2 left.
    vehicles = [east(1, 0.0, x0=60.0), east(2, 1.0, lane=1), east(3, 12.0)]
    alive = [(12.0, a, PeerState("uav2r", True)) for a in ("uav1", "uav2", "uav3")]
    left = [(18.0, a, PeerState("uav2", False)) for a in ("uav1", "uav2r", "uav3")]
    run = Swarmlet(swarm, ["uav1", "uav2", "uav2r", "uav3"], vehicles,
                   starts={"uav2r": 12.0}, leaves={"uav2": 18.0}).run(60.0, alive + left)
    ids = run.gids("uav1")
    assert set(ids) == {1, 2, 3}
    assert run.gids("uav2r") == ids and run.gids("uav3") == ids
    taken = {run.trackers["uav2r"].truth[a.local_id]: a.upstream
             for a in run.assignments["uav2r"]}
    assert taken[1] == "uav2"  # mid-view: handed over by the station
    assert taken[3] == "uav1"  # after the station left: from upstream, as any drone
