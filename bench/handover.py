"""Handover engine speed: microseconds per entry decision, and events per second.

    .venv/bin/python -m bench.handover [--profile]

Decisions are timed through the engine (uav2 of deploy/swarm-3.toml) with 10, 100 and 1000
pending offers from uav1 in the entry's zone, and the pair costs alone against the scalar
code they replaced (bench/reference_costs.py), on the same offers in the same run: the
ratio is what the vectorised costs gained, whatever the machine's load. Throughput runs a
busy scripted corridor through three engines without the codec; ``--profile`` shows where
its engine steps spend their time.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from bench.markdown import markdown_table
from bench.reference_costs import reference_costs
from handover.engine import HandoverEngine
from handover.records import Observation
from handover.matching import Candidate, CandidatePool, Entry, pair_costs
from handover.messages import Offer, Watermark
from handover.offers import UpstreamView
from handover.params import HandoverParams
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

SWARM = load_swarm_file(Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml")


T_ENTRY = 100.0


def pending_offers(rng: np.random.Generator, pending: int) -> list[Offer]:
    """Offers from uav1 sighted in the 8 s before the entry, spread over 50 m of the overlap."""
    return [
        Offer("uav1", "uav2", i + 1, f"uav1-{i}", "eastbound", T_ENTRY - rng.uniform(0, 8),
              T_ENTRY - rng.uniform(0, 2), float(rng.uniform(150, 200)),
              float(rng.uniform(-0.45, -0.05)), 10.0, 0.0)
        for i in range(pending)
    ]


def decision_us(pending: int, params: HandoverParams, trials: int = 30) -> float:
    rng = np.random.default_rng(0)
    timings = []
    for trial in range(trials):
        engine = HandoverEngine("uav2", SWARM, params)
        t_entry = T_ENTRY
        offers = pending_offers(rng, pending)
        horizon = t_entry + 10.0
        engine.step([], [*offers, Watermark("uav1", horizon, {"uav2": pending})], t_entry - 1)
        entry = Observation(10_000 + trial, 160.0, -1.75, 10.0, 0.0)
        engine.step([entry], [], t_entry)
        # Past the entry's horizon it is decided, at the first or (no candidate in the first
        # horizon) at the second, speed-dependent stage: time the step that decides it.
        for now in (horizon, horizon + 1.0):
            start = time.perf_counter()
            engine.step([], [], now)
            elapsed = time.perf_counter() - start
            if engine.take_assignments():
                timings.append(elapsed)
                break
        else:
            raise AssertionError("the entry was not decided")
    return float(np.median(timings)) * 1e6


def costs_us(pending: int, params: HandoverParams, repeats: int = 200) -> tuple[float, float]:
    """Microseconds to cost one entry against ``pending`` offers: vectorised, and with the
    scalar reference (best of interleaved rounds, so that both see the same load)."""
    view = UpstreamView("uav1", "uav2", params.max_offers_per_upstream,
                        params.max_samples_per_offer)
    for offer in pending_offers(np.random.default_rng(0), pending):
        view.ingest_offer(offer)
    entries = [Entry(1, T_ENTRY, 160.0, -0.125, "eastbound", 0.0, 10.0, 1, ("uav1",))]
    listed = [Candidate(view.name, offer) for offer in view.offers.values()]
    horizon = T_ENTRY + 10.0
    vectorised, scalar = [], []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            pair_costs(entries, CandidatePool.of_views([view]), params, horizon)
        vectorised.append((time.perf_counter() - start) / repeats)
        start = time.perf_counter()
        for _ in range(max(1, repeats // 10)):
            reference_costs(entries, listed, params, horizon)
        scalar.append((time.perf_counter() - start) / max(1, repeats // 10))
    return min(vectorised) * 1e6, min(scalar) * 1e6


def throughput(params: HandoverParams, duration_s: float = 120.0,
               profile: cProfile.Profile | None = None) -> tuple[float, int]:
    vehicles = [
        cruise(i, 2.0 * (i // 2), -20.0, 520.0, (-1.75, -5.25)[i % 2], 12.0 + (i % 5))
        for i in range(60)
    ] + [cruise(100 + i, 2.0 * i, 520.0, -20.0, 1.75, 14.0) for i in range(30)]
    trackers = ideal_trackers(SWARM)
    frames = {a: {} for a in SWARM.agents}
    times = np.round(np.arange(0.0, duration_s, 0.1), 6)
    for t in times:  # precompute observations: only the engines are timed
        for agent, tracker in trackers.items():
            frames[agent][t] = tracker.observe(vehicles, t)
    events = sum(len(obs) for per_agent in frames.values() for obs in per_agent.values())
    network = InMemoryNetwork(through_codec=False)
    if profile is not None:
        profile.enable()
    start = time.perf_counter()
    run = run_in_process(SWARM, params, times, lambda a, t: frames[a].get(t, []), network)
    elapsed = time.perf_counter() - start
    if profile is not None:
        profile.disable()
    return (events + run.messages_sent) / elapsed, run.messages_sent


def main(profile: bool) -> None:
    print("one entry against N pending offers in its zone: the engine step that decides it "
          "(median of 30 trials), and the pair costs alone, vectorised and scalar (best of 5)")
    rows = [["offers", "mode", "step us", "costs us", "scalar costs us", "costs speed-up"]]
    for pending in (10, 100, 1000):
        for mode in ("skyrelay", "paper"):
            params = HandoverParams(mode=mode)
            vectorised, scalar = costs_us(pending, params)
            rows.append([str(pending), mode, f"{decision_us(pending, params):.0f}",
                         f"{vectorised:.1f}", f"{scalar:.1f}", f"{scalar / vectorised:.1f}x"])
    print("\n" + markdown_table(rows))
    profiler = cProfile.Profile() if profile else None
    rate, messages = throughput(HandoverParams(), profile=profiler)
    print(f"\nthroughput: {rate:,.0f} events/s (observations + messages) through three engines, "
          f"{messages} messages")
    if profiler is not None:
        print("\nwhere the engine steps of the throughput run spend their time (cProfile):")
        pstats.Stats(profiler).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", action="store_true",
                        help="profile the throughput run's engine steps")
    main(parser.parse_args().profile)
