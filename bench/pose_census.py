"""Why transits kept with exact poses are lost with pose errors (or with other handover
parameters): each loss by its cause.

    .venv/bin/python -m bench.pose_census --scenario congestion [--duration 120] [--seed 11]
        [--pose-error standard] [--params NAME=VALUE,...] [--verbose] [--every-loss]

Runs the same world twice, the ``skyrelay`` method in process on each: with exact poses at
the swarm's handover parameters, then with ``--pose-error`` and those parameters changed by
``--params`` (``--pose-error none --params first_horizon_s=0.5``: what earlier decisions
lose). ``--every-loss`` runs only the second world and gives every transit it loses a cause
(the maps' losses with exact poses: ``--pose-error none --every-loss``). In the second run
it records, for each entry's last decision, its entry as measured and as corrected, the
alignment estimate it used, both drones' own corrections, and the vehicle's own offer (the
upstream ID it carried). Each transit that succeeds with exact poses and fails with the
errors gets the first cause that holds, in this order:

- not decided: the entry never reached a decision (continued, or taken by local identity);
- taken or expired / never offered: its own offer was not among the candidates at the
  decision, though it was earlier / never was (which track holds its ID is printed);
- warm-up (own correction): the entry was measured before one of the two drones' own
  corrections first moved anything;
- warm-up (alignment): no alignment estimate, or a drone whose compass bias is beyond the
  deadband had no yaw correction yet;
- zone or direction gate: its own offer fails even with every distance gate open;
- false offset: the estimate is more than ``FALSE_M`` from this vehicle's own offset
  (entry as measured minus its offer, moved to the entry's time), along or across;
- lateral, longitudinal, time gate: the gate that alone rejects its own offer;
- outbid: its own offer passed every gate and another cost less.

Each row also prints the vehicle's own offset, the estimate and the residual (corrected
entry minus its own offer, m), both drones' yaw corrections against their true compass
errors, their lateral corrections, the zones and the headings and speeds of the entry and
its offer, and what the same vehicle's entry read with exact poses.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from handover.engine import HandoverEngine
from handover.matching import CandidatePool, pair_costs
from bench.params import parse_changes, skyrelay_params
from sim_fleet.drones.pose_error import parse_pose_error
from sim_fleet.evaluation.handover_metrics import transits
from sim_fleet.evaluation.harness import local_stage, run_method
from sim_fleet.evaluation.eval_cmd import SCENARIOS
from sim_fleet.world import WorldConfig, build_world

FALSE_M = 1.0  # an estimate this far from the vehicle's own offset did not fit it
OPEN = 1e6  # a gate opened


@dataclass
class Decision:
    agent: str
    local_id: int
    horizon: float
    upstream: str | None
    raw: object  # the entry as measured (after the drone's own correction)
    entry: object  # as matched (alignment applied)
    offset: object  # the alignment estimate, or None
    own_yaw: float  # this drone's yaw correction then (rad)
    up_yaw: float | None  # the upstream's
    own_lateral: dict
    up_lateral: dict | None
    candidates: dict  # gid -> (offer, cost, cost with each gate opened)


def _record(sink: dict) -> None:
    """Wrap ``HandoverEngine._decide`` to keep every entry's last decision in
    ``sink["log"]`` (and what ``sink["offered"]`` and ``sink["corrected_from"]`` say)."""
    decide = HandoverEngine._decide
    engines: dict[str, HandoverEngine] = {}
    original_init = HandoverEngine.__init__

    def init(self, agent_id, *args, **kwargs):
        original_init(self, agent_id, *args, **kwargs)
        engines[agent_id] = self

    def hooked(self, pending, views, key, now, force):
        log, offered, corrected_from = sink["log"], sink["offered"], sink["corrected_from"]
        horizon = key[0]
        roads = self._swarm.map
        pool = CandidatePool.of_views(views)
        opened = {
            "lateral": replace(self.params, lateral_gate=OPEN),
            "longitudinal": replace(self.params, longitudinal_gate_m=OPEN),
            "time": replace(self.params, time_gate_s=OPEN, max_gap_s=OPEN, ttl_max_s=OPEN,
                            ttl_static_s=OPEN),
        }
        opened["all"] = replace(opened["time"], lateral_gate=OPEN, longitudinal_gate_m=OPEN)
        poses = self._poses
        shift = poses.shift(horizon)
        for name, other in engines.items():  # when each drone's own correction first acted
            own = other._poses._own
            if own is not None and own.correction.moves:
                corrected_from.setdefault(name, now)
        for p in pending:
            raw = p.frozen(roads)
            upstream = self._flying(p) or (raw.upstreams[0] if len(raw.upstreams) == 1
                                           else None)
            entry = poses._alignments.correct(raw, horizon, now, self._flying(p))
            edge = poses._alignments.edges.get(upstream) if upstream else None
            offset = edge.estimate_for(horizon, now) if edge else None
            costs = {name: pair_costs([entry], pool, params, horizon, roads, self._gap_params,
                                      shift)[0] for name, params in
                     [("cost", self.params), *opened.items()]}
            candidates = {pool[c].offer.gid: (pool[c].offer, *(costs[n][c] for n in costs))
                          for c in range(len(pool))}
            own = poses._own
            up = engines.get(upstream)
            up_own = up._poses._own if up else None
            log[self.agent_id, p.local_id] = Decision(
                self.agent_id, p.local_id, horizon, upstream, raw, entry, offset,
                own.correction.yaw if own else 0.0,
                up_own.correction.yaw if up_own else None,
                {g: round(v, 2) for g, v in own.correction.lateral.items()} if own else {},
                {g: round(v, 2) for g, v in up_own.correction.lateral.items()}
                if up_own else None, candidates)
            offered.setdefault((self.agent_id, upstream), set()).update(candidates)
        return decide(self, pending, views, key, now, force)

    HandoverEngine.__init__ = init
    HandoverEngine._decide = hooked


def _own_offset(decision: Decision, offer, entry, scale: float) -> tuple[float, float]:
    """``entry`` minus ``offer``'s sample nearest in time, moved to the entry's time (m)."""
    sample = min(offer.samples, key=lambda x: abs(x.t - entry.t))
    s = sample.s + entry.direction * sample.speed * (entry.t - sample.t)
    return entry.s - s, (entry.y_rel - sample.y_rel) * scale


def _cause(d: Decision | None, gids_up, yaw_error: dict, scale: float,
           offered: dict, corrected_from: dict, holder, exact: bool) -> tuple[str, str]:
    """The first cause that holds; with exact poses (``exact``) nothing warms up."""
    if d is None:
        return "not decided", ""
    own = [gid for gid in gids_up if gid in d.candidates]
    if not own:
        seen = [g for g in gids_up if g in offered.get((d.agent, d.upstream), set())]
        return ("taken or expired" if seen else "never offered"), (
            f"entry zone {d.raw.zone}, upstream gids {sorted(gids_up)}, held by "
            f"{[holder(d.agent, g) for g in gids_up]}")
    offer, cost, lateral, longitudinal, time, everything = d.candidates[own[0]]
    raw_ds, raw_dd = _own_offset(d, offer, d.raw, scale)
    res_ds, res_dd = _own_offset(d, offer, d.entry, scale)
    o = d.offset
    est = (o.ds, o.dd(d.raw.s)) if o is not None else (0.0, 0.0)
    detail = (f"own offset {raw_ds:+.2f}/{raw_dd:+.2f} m, estimate {est[0]:+.2f}/{est[1]:+.2f}"
              f"{'' if o else ' (none)'}, residual {res_ds:+.2f}/{res_dd:+.2f} m, yaw corr "
              f"{math.degrees(d.own_yaw):+.2f}/{math.degrees(d.up_yaw or 0.0):+.2f} deg of "
              f"{yaw_error[d.agent]:+.2f}/{yaw_error.get(d.upstream, 0.0):+.2f}; lateral corr "
              f"{d.own_lateral}/{d.up_lateral}; zones {d.raw.zone}->{d.entry.zone} offer "
              f"{offer.zone}; heading {d.raw.heading} speed {d.raw.speed} offer heading "
              f"{offer.samples[-1].heading:.2f} speed {offer.samples[-1].speed:.2f}")
    late = [a for a in (d.agent, d.upstream) if a and corrected_from.get(a, math.inf) > d.raw.t]
    if late and not exact:
        return "warm-up (own correction)", detail
    if not exact and (o is None or any(abs(yaw_error[a]) >= 0.3 and y == 0.0 for a, y in
                                       [(d.agent, d.own_yaw), (d.upstream, d.up_yaw or 0.0)]
                                       if a)):
        return "warm-up (alignment)", detail
    if math.isinf(everything):
        return "zone or direction gate", detail
    if abs(raw_ds - est[0]) > FALSE_M or abs(raw_dd - est[1]) > FALSE_M:
        return "false offset", detail
    for name, value in (("lateral", lateral), ("longitudinal", longitudinal),
                        ("time gate", time)):
        if math.isinf(cost) and math.isfinite(value):
            return name, detail
    return ("outbid" if math.isfinite(cost) else "several gates"), detail


def _exact_reading(exact_log: dict, exact_stage, target: str, vehicle: int) -> str:
    """What the same vehicle's entry read in the exact-pose run, where one ran."""
    if exact_stage is None:
        return ""
    before = exact_log.get((target, exact_stage.truth[target].tracks_of(vehicle)[0]))
    return (f"; exact poses: heading {before.raw.heading if before else None} speed "
            f"{before.raw.speed if before else None}")


def _outcomes(world, changes: dict | None = None):
    stage = local_stage(world)
    result = run_method(world, stage, "skyrelay", skyrelay_params(world, changes or {}))
    found = transits(world.swarm, stage.truth, result.gids, result.assignments, world.truth)
    return {(t.edge, t.vehicle): t for t in found}, stage, result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", choices=SCENARIOS, default="congestion")
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--pose-error", default="standard")
    parser.add_argument("--params", type=parse_changes, default={},
                        help="the second run's handover parameters, NAME=VALUE,...")
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--every-loss", action="store_true",
                        help="run only the second world and explain every transit it loses")
    args = parser.parse_args(argv)
    config = WorldConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed)
    exact_log: dict = {}
    log: dict = {}
    offered: dict = {}  # (agent, upstream) -> every gid among its candidates
    corrected_from: dict = {}  # agent -> data time its own correction first moved anything
    sink = {"log": exact_log, "offered": {}, "corrected_from": {}}
    _record(sink)
    exact, exact_stage = {}, None
    if not args.every_loss:
        exact, exact_stage, _ = _outcomes(build_world(replace(
            config, pose_error=parse_pose_error("none"))))
    sink.update(log=log, offered=offered, corrected_from=corrected_from)
    world = build_world(replace(config, pose_error=parse_pose_error(args.pose_error)))
    errored, stage, result = _outcomes(world, args.params)

    def holder(agent: str, gid: str) -> list[tuple[int, int | None]]:
        """The local tracks of ``agent`` that took ``gid``, with their vehicles."""
        return [(tid, stage.truth[agent].vehicle_of.get(tid))
                for tid, g in result.gids[agent].items() if g == gid]
    yaw_error = {a: math.degrees(float(np.median(np.angle(np.exp(1j * (
        world.believed_poses[a].yaw_rad - world.poses[a].yaw_rad)))))) for a in world.poses}
    scale = world.swarm.map.frame(0).lateral_scale_m
    causes: Counter = Counter()
    for key, t in sorted(errored.items(), key=lambda item: item[1].t_entry):
        if t.success or not args.every_loss and (key not in exact or not exact[key].success):
            continue
        target = t.edge.split("->")[1]
        first = stage.truth[target].tracks_of(t.vehicle)[0]
        cause, detail = _cause(log.get((target, first)), t.gids_up, yaw_error, scale,
                               offered, corrected_from, holder,
                               args.pose_error == "none")
        causes[cause] += 1
        if args.verbose:
            print(f"{t.edge} vehicle {t.vehicle} at {t.t_entry:.1f} s: {cause}; got "
                  f"{t.gid_down}, own {sorted(t.gids_up)}; {detail}"
                  + _exact_reading(exact_log, exact_stage, target, t.vehicle))
    changed = "".join(f", {k}={v}" for k, v in args.params.items())
    line = (f"{args.scenario} {args.duration:g} s seed {args.seed}, {args.pose_error}{changed}: "
            f"HOSR {sum(t.success for t in errored.values()) / max(1, len(errored)):.1%} of "
            f"{len(errored)}")
    if args.every_loss:
        print(f"{line}; lost: {sum(causes.values())}")
    else:
        kept = sum(t.success for t in exact.values())
        print(f"{line} (exact poses, default parameters: {kept / max(1, len(exact)):.1%} of "
              f"{len(exact)}); lost only in the second run: {sum(causes.values())}")
    for cause, n in causes.most_common():
        print(f"  {cause}: {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
