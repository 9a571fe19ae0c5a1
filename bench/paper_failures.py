"""Why the ``paper`` baseline fails the transits it fails: each failure by its cause.

    .venv/bin/python -m bench.paper_failures --scenario free-flow --detections ideal \\
        [--duration 300] [--seed 11] [--time-gate 3.0] [--demand VEH_H]

Runs the evaluation's world and local stage, then the ``paper`` method in process while
recording every offer sent, and for each transit that did not get its own upstream ID says
which rule of Algorithm 1 lost it, checked in this order:

- no offer: the upstream never offered the vehicle;
- time gate: its own offer's first sighting lies ``time_gate_s`` or more from the entry;
- static TTL: the entry came more than ``ttl_static_s`` after that first sighting;
- taken earlier: another entry had already taken its own offer (a knock-on of an earlier
  error: the vehicle it belonged to took the wrong one);
- lateral argmin: its own offer was there, and another vehicle's offered a lateral offset
  closer to the entry's (the first error of a chain); "same lane" where the two offers lay
  less than ``SAME_LANE_Y_REL`` apart across the road;
- other gates: missed with its own offer there (the direction or lateral gate).

It also counts the "exposed" transits: those whose vehicle had a rival, another vehicle's
offer in the same zone passing the time and lateral gates of the entry, so that the lateral
term alone had to tell them apart.
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace

from handover.messages import Offer
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.drones.noise import DetectionNoise
from sim_fleet.evaluation.handover_metrics import Transit, transits
from sim_fleet.evaluation.harness import local_stage
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scenarios import SCENARIOS
from sim_fleet.world import WorldConfig, build_world


SAME_LANE_Y_REL = 0.1  # 1.4 m on the 14 m corridor: less than half its 3.5 m lanes


class _RecordingNetwork(InMemoryNetwork):
    """The in-memory network, keeping the first sample of every offer sent."""

    def __init__(self) -> None:
        super().__init__()
        self.first_offers: dict[tuple[str, str, str], Offer] = {}

    def endpoint(self, agent, neighbours=(), **kwargs):
        bus = super().endpoint(agent, neighbours, **kwargs)
        publish = bus.publish

        def recording(message):
            if isinstance(message, Offer):
                self.first_offers.setdefault((message.sender, message.receiver, message.gid),
                                             message)
            publish(message)

        bus.publish = recording
        return bus


def _with_demand(name: str, veh_h: float) -> str:
    """A variant of scenario ``name`` with ``veh_h`` vehicles/h entering in each direction,
    registered beside the others for ``build_world`` (this process only)."""
    base = SCENARIOS[name]
    variant = f"{name}-{veh_h:g}veh_h"
    SCENARIOS[variant] = replace(base, name=variant, demand=replace(
        base.demand, eastbound_veh_h=veh_h, westbound_veh_h=veh_h))
    return variant


def _cause(transit: Transit, own: Offer | None, taken: dict[str, float],
           picked: Offer | None, params) -> str:
    assignment = transit.assignment
    if own is None:
        return "no offer of the vehicle"
    if abs(own.t_first - transit.t_entry) >= params.time_gate_s:
        return "time gate: own offer first seen >= time_gate_s from the entry"
    if transit.t_entry - own.t_first > params.ttl_static_s:
        return "static TTL: own offer expired"
    decided = assignment.t_decided if assignment is not None else transit.t_entry
    if taken.get(own.gid, decided) < decided:
        return "taken earlier: own offer already given to another entry"
    if assignment is not None and assignment.upstream is not None:
        lane = ("same lane" if picked is not None
                and abs(picked.y_rel - own.y_rel) < SAME_LANE_Y_REL else "other lane")
        return f"lateral argmin: another vehicle's offer closer across the road ({lane})"
    return "other gates (direction, lateral)"


def _rival(transit: Transit, own: Offer, offers: list[Offer], params) -> bool:
    return any(o.gid not in transit.gids_up and o.zone == own.zone
               and abs(o.t_first - transit.t_entry) < params.time_gate_s
               and abs(o.y_rel - own.y_rel) < params.lateral_gate for o in offers)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.paper_failures",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="free-flow")
    parser.add_argument("--detections", choices=("noise", "ideal"), default="ideal")
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--time-gate", type=float, default=None, metavar="S",
                        help="the paper's dt instead of the swarm file's (3 s)")
    parser.add_argument("--demand", type=float, default=None, metavar="VEH_H",
                        help="the scenario with this demand in each direction, vehicles/h")
    args = parser.parse_args(argv)
    scenario = args.scenario if args.demand is None else _with_demand(args.scenario, args.demand)
    noise = DetectionNoise.ideal() if args.detections == "ideal" else DetectionNoise()
    world = build_world(WorldConfig(scenario=scenario, duration_s=args.duration,
                                    seed=args.seed, noise=noise))
    stage = local_stage(world, split_tracks=False)  # as the harness gives ``paper``
    params = replace(world.swarm.handover, mode="paper", track_update_interval_s=0.0)
    if args.time_gate is not None:
        params = replace(params, time_gate_s=args.time_gate)
    observations = {a: tr.observations_by_time() for a, tr in stage.tracks.items()}
    network = _RecordingNetwork()
    run = run_in_process(world.swarm, params, [float(t) for t in world.frame_times],
                         lambda agent, t: observations[agent].get(t, []), network=network)
    taken = {a: {} for a in run.assignments}  # per drone: gid -> when it was first handed over
    for agent, items in run.assignments.items():
        for x in items:
            if x.upstream is not None:
                taken[agent][x.gid] = min(x.t_decided, taken[agent].get(x.gid, x.t_decided))
    offers_by_edge: dict[tuple[str, str], list[Offer]] = {}
    for (sender, receiver, _), offer in network.first_offers.items():
        offers_by_edge.setdefault((sender, receiver), []).append(offer)
    causes: Counter[str] = Counter()
    exposed = Counter()  # (rival?, success?) -> transits
    every = transits(world.swarm, stage.truth, run.gids, run.assignments, world.truth)
    for transit in every:
        up, down = transit.edge.split("->")
        own = min((network.first_offers[up, down, g] for g in transit.gids_up
                   if (up, down, g) in network.first_offers), key=lambda o: o.t_first,
                  default=None)
        rival = own is not None and _rival(transit, own, offers_by_edge[up, down], params)
        exposed[rival, transit.success] += 1
        if not transit.success:
            picked = (network.first_offers.get((up, down, transit.assignment.gid))
                      if transit.assignment is not None else None)
            causes[_cause(transit, own, taken[down], picked, params)] += 1
    ok = sum(t.success for t in every)
    print(f"{scenario}, {args.detections} detections, {args.duration:g} s, seed "
          f"{args.seed}, time gate {params.time_gate_s:g} s: paper HOSR {ok / len(every):.1%} "
          f"({ok} of {len(every)} transits)")
    for rival in (True, False):
        n = exposed[rival, True] + exposed[rival, False]
        print(f"  {'with' if rival else 'without'} a rival in the gates: {n} transits, "
              f"{exposed[rival, True]} handed over" + (f" ({exposed[rival, True] / n:.1%})"
                                                       if n else ""))
    for cause, n in causes.most_common():
        print(f"  {n:5d}  {cause}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
