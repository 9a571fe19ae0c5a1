"""Faults on a running fleet, and what they cost: real agent processes over real Zenoh.

    plan = Fault("kill uav2, back in 2 s", kill="uav2", at_s=20.0, down_s=2.0)
    result = run_fault(world, plan, work_dir, speed=4.0, baseline=reference_gids)

A ``Fault`` says what happens to a three-drone chain (``sim_fleet.fleet.launcher``), at data time
``at_s`` for ``down_s`` wall seconds:
- ``kill``: kill -9 of that agent, restarted after ``down_s``;
- ``hang``: SIGSTOP of that agent, SIGCONT after ``down_s``;
- ``cut``: the link between two neighbours (both directions run through ``LinkProxy``s)
  closed and refused for ``down_s``, then healed;
- ``delay_s`` / ``jitter_s``: that link delays every byte for the whole run;
- ``impair``: every agent duplicates and reorders what it publishes (``--impair``);
- ``clock_offsets_s``: per-agent data-clock errors, with or without ``clock_sync``;
- ``mute``: that drone's telemetry sends nothing from ``at_s`` for ``mute_s`` of data time
  (the agent holds its handover on the stale pose, ``agent.pose_feed``).

The result: the run's HOSR and IDF1, its parity with a baseline (share of (agent, local track)
global IDs equal to it; a restarted agent's new tracks never match), offers lost (numbered
offers a downstream gave up waiting for), messages rejected (decode errors), agent restarts,
and the transits (vehicle across an edge) that the baseline handed over and this run did not,
split into those whose downstream entry lies in the fault's window (from ``WINDOW_BEFORE_S``
before it starts to ``WINDOW_AFTER_S`` after it ends, data time) and the others: outside the
bounds only vehicles in transit during the fault may lose their IDs.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_fleet.evaluation.handover_metrics import transits
from sim_fleet.evaluation.harness import LocalStage, MethodResult, score
from sim_fleet.fleet.fleet_results import fleet_stage, gather, parity
from sim_fleet.fleet.launcher import Fleet, FleetConfig
from sim_fleet.fleet.link_proxy import LinkProxy
from sim_fleet.world import World

WINDOW_BEFORE_S = 5.0  # data s before a fault in which a transit may already be affected
# Data s after a fault ends: the neighbours' decisions in flight (time gate, joint window,
# settling) plus the restarted agent's first tracks.
WINDOW_AFTER_S = 10.0


@dataclass(frozen=True)
class Fault:
    name: str
    at_s: float = 0.0  # data time the fault starts
    down_s: float = 0.0  # wall s it lasts (kill, hang, cut)
    kill: str | None = None
    hang: str | None = None
    cut: tuple[str, str] | None = None
    link: tuple[str, str] = ("uav1", "uav2")  # the proxied link (cut, delay)
    delay_s: float = 0.0
    jitter_s: float = 0.0
    impair: str | None = None
    clock_offsets_s: Mapping[str, float] = field(default_factory=dict)
    clock_sync: bool = False
    mute: str | None = None
    mute_s: float = 0.0

    def __post_init__(self) -> None:
        if sum(x is not None for x in (self.kill, self.hang, self.cut)) > 1:
            raise ValueError(f"fault {self.name!r}: one of kill, hang, cut at a time")
        if self.cut is not None and set(self.cut) != set(self.link):
            raise ValueError(f"fault {self.name!r}: the cut link {self.cut} must be the "
                             f"proxied link {self.link}")
        if not (self.at_s >= 0 and self.down_s >= 0):
            raise ValueError(f"fault {self.name!r}: at_s and down_s must be >= 0")

    @property
    def proxied(self) -> bool:
        return self.cut is not None or self.delay_s > 0 or self.jitter_s > 0


@dataclass
class FaultResult:
    fault: Fault
    codes: dict[str, int | None]
    metrics: dict
    parity: float
    offers_lost: int
    rejected: int
    restarts: int
    lost_in_window: int
    lost_outside: int
    window_s: tuple[float, float] | None
    gids: dict[str, dict[int, str]]
    stage: LocalStage
    summaries: dict[str, list[dict]]
    wall_s: float

    def row(self) -> dict:
        return {"fault": self.fault.name, "hosr": self.metrics["hosr"],
                "idf1": self.metrics["idf1"], "parity": self.parity,
                "offers_lost": self.offers_lost, "rejected": self.rejected,
                "restarts": self.restarts, "lost_in_window": self.lost_in_window,
                "lost_outside": self.lost_outside, "exit_ok": all(
                    c == 0 for c in self.codes.values()), "wall_s": round(self.wall_s, 1)}


def _agent_args(fault: Fault) -> dict[str, tuple[str, ...]]:
    args: dict[str, tuple[str, ...]] = {}
    for agent, offset in fault.clock_offsets_s.items():
        args[agent] = ("--clock-offset", repr(float(offset)))
    return args


def _common_args(fault: Fault) -> tuple[str, ...]:
    out: tuple[str, ...] = ()
    if fault.impair:
        out += ("--impair", fault.impair)
    if fault.clock_sync:
        out += ("--clock-sync",)
    return out


def run_fault(world: World, fault: Fault, work_dir: Path, *, speed: float,
              baseline: Mapping[str, Mapping[int, str]] | None = None,
              baseline_stage: LocalStage | None = None) -> FaultResult:
    """One fleet run under ``fault``; ``baseline``: the gids the parity and the lost transits
    are counted against (None: this is the baseline), with its ``baseline_stage``."""
    gaps = {} if fault.mute is None else {fault.mute: (fault.at_s, fault.at_s + fault.mute_s)}
    config = FleetConfig(work_dir, speed=speed, agent_args=_agent_args(fault),
                         common_args=_common_args(fault), telemetry_gaps=gaps)
    proxies: list[LinkProxy] = []
    wall0 = time.time()
    with Fleet(world, config) as fleet:
        try:
            if fault.proxied:
                a, b = fault.link
                for src, dst in ((a, b), (b, a)):
                    port = int(fleet.endpoints[dst].rsplit(":", 1)[1])
                    proxy = LinkProxy(port, delay_s=fault.delay_s, jitter_s=fault.jitter_s,
                                      seed=len(proxies))
                    proxies.append(proxy)
                    fleet.connect_via(src, dst, proxy.endpoint)
            start_at = fleet.start()
            window = _inject(fleet, fault, proxies, start_at, speed)
            codes = fleet.wait()
        finally:
            for proxy in proxies:
                proxy.close()
    wall_s = time.time() - wall0
    output = gather(fleet)
    stage = fleet_stage(fleet)
    gids = output.all_gids()
    metrics = score(world, stage, MethodResult("skyrelay", gids, output.all_assignments()))
    last = {a: s[-1] for a, s in output.summaries.items() if s}
    in_window = outside = 0
    if baseline is not None:
        handed = {(t.edge, t.vehicle): t.t_entry for t in _transits(world, baseline_stage,
                                                                    baseline) if t.success}
        for t in _transits(world, stage, gids):
            if (t.edge, t.vehicle) in handed and not t.success:
                entry = handed[t.edge, t.vehicle]
                if window is not None and window[0] <= entry <= window[1]:
                    in_window += 1
                else:
                    outside += 1
    return FaultResult(
        fault, codes, metrics, parity(baseline, gids) if baseline is not None else 1.0,
        sum(s["offers_lost"] for s in last.values()),
        sum(s["bus"]["decode_errors"] for s in last.values()),
        sum(r.starts - 1 for r in fleet.runs.values()), in_window, outside, window, gids,
        stage, output.summaries, wall_s)


def _transits(world: World, stage: LocalStage, gids: Mapping[str, Mapping[int, str]]):
    """The transits of a run (only whether each succeeded is used, not the assignments)."""
    return transits(world.swarm, stage.truth, dict(gids), {a: [] for a in gids}, world.truth)


def _inject(fleet: Fleet, fault: Fault, proxies: list[LinkProxy], start_at: float,
            speed: float) -> tuple[float, float] | None:
    """Run the fault at its time; returns its window in data time (None: the whole run)."""
    if fault.mute is not None:  # the gap is in the stream already
        return fault.at_s - WINDOW_BEFORE_S, fault.at_s + fault.mute_s + WINDOW_AFTER_S
    if fault.kill is None and fault.hang is None and fault.cut is None:
        return None
    _sleep_until(start_at + fault.at_s / speed)
    if fault.kill is not None:
        fleet.kill(fault.kill, signal.SIGKILL)
        time.sleep(fault.down_s)
        fleet.start_agent(fault.kill)
    elif fault.hang is not None:
        fleet.send_signal(fault.hang, signal.SIGSTOP)
        time.sleep(fault.down_s)
        fleet.send_signal(fault.hang, signal.SIGCONT)
    else:
        for proxy in proxies:
            proxy.cut()
        time.sleep(fault.down_s)
        for proxy in proxies:
            proxy.heal()
    end = (time.time() - start_at) * speed
    if fault.kill is not None:  # down until the new process runs: its first frame
        end = max(end, _resumed_at(fleet, fault.kill, start_at, speed))
    return fault.at_s - WINDOW_BEFORE_S, end + WINDOW_AFTER_S


def _resumed_at(fleet: Fleet, agent: str, start_at: float, speed: float) -> float:
    """Data time of the restarted agent's first frame (waits for it up to a while)."""
    path = fleet.runs[agent].out_dir / "tracks.csv"
    deadline = time.time() + 30.0
    while time.time() < deadline:
        for line in path.read_text(encoding="utf-8").splitlines()[1:]:
            epoch, _, t, *_ = line.split(",")
            if epoch.isdigit() and int(epoch) > 0:
                return float(t)
        time.sleep(0.2)
    return (time.time() - start_at) * speed


def _sleep_until(wall: float) -> None:
    threading.Event().wait(max(0.0, wall - time.time()))


def bound_s(world: World, speed: float) -> float:
    """The network delay (wall s) below which the watermark keeps the run deterministic:
    ``max_wait_s`` of data time less a frame (what arrives must be there by the frame at the
    bound) at this pace. An upstream's watermark held back by vehicles waiting for their ID
    (``max_hold_s``) does not take from it: the downstream's wait starts after the hold."""
    frame_s = float(np.median(np.diff(world.frame_times)))
    max_wait_s = world.swarm.handover.max_wait_s
    return (max_wait_s - frame_s) / speed

