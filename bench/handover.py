"""Handover engine speed: microseconds per entry decision, and events per second.

    .venv/bin/python -m bench.handover

Decisions are timed through the engine (uav2 of deploy/swarm-3.toml) with 10, 100 and 1000
pending offers from uav1 in the entry's zone; throughput runs a busy scripted corridor
through three engines without the codec.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from handover.engine import HandoverEngine, Observation
from handover.messages import Offer, Watermark
from handover.params import HandoverParams
from protocol.memory_bus import InMemoryNetwork
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.traffic.scripted import cruise, ideal_trackers

SWARM = load_swarm_file(Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml")


def decision_us(pending: int, params: HandoverParams, trials: int = 30) -> float:
    rng = np.random.default_rng(0)
    timings = []
    for trial in range(trials):
        engine = HandoverEngine("uav2", SWARM, params)
        t_entry = 100.0
        offers = [
            Offer("uav1", "uav2", i + 1, f"uav1-{i}", "eastbound", t_entry - rng.uniform(0, 8),
                  t_entry - rng.uniform(0, 2), float(rng.uniform(150, 200)),
                  float(rng.uniform(-0.45, -0.05)), 10.0, 0.0)
            for i in range(pending)
        ]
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


def throughput(params: HandoverParams, duration_s: float = 120.0) -> tuple[float, int]:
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
    start = time.perf_counter()
    run = run_in_process(SWARM, params, times, lambda a, t: frames[a].get(t, []), network)
    elapsed = time.perf_counter() - start
    return (events + run.messages_sent) / elapsed, run.messages_sent


def main() -> None:
    print("entry decision, median over 30 trials (one entry, N pending offers in its zone)")
    print(f"{'offers':>8} {'skyrelay us':>12} {'paper us':>10}")
    for pending in (10, 100, 1000):
        sky = decision_us(pending, HandoverParams())
        paper = decision_us(pending, HandoverParams(mode="paper"))
        print(f"{pending:>8} {sky:>12.0f} {paper:>10.0f}")
    rate, messages = throughput(HandoverParams())
    print(f"\nthroughput: {rate:,.0f} events/s (observations + messages) through three engines, "
          f"{messages} messages")


if __name__ == "__main__":
    main()
