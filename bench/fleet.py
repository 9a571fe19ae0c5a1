"""Fleet scaling: per-agent CPU, memory, traffic and latency for 3 to 50 real agent processes.

    nice -n 10 .venv/bin/python -m bench.fleet --drones 3,10,30,50 --duration 20 --speed 1

Per drone count, a chain of drones over free-flow lane traffic (``sim_fleet.traffic.lane_traffic``):
the road grows with the swarm so that every drone has the same 120 m footprint, 40 m of overlap
with each neighbour and the same traffic, whatever the number of drones. Each drone runs
``skyrelay agent`` in detections mode over Zenoh on loopback (``sim_fleet.fleet.launcher``), all on
this machine. The claim checked: each agent talks to its neighbours only, so per-agent figures
stay flat as the swarm grows (until the machine's cores run out).

Figures, over the replay (data time 0 to the last frame), per agent (mean and max over agents):
- CPU %: utime + stime from /proc/<pid>/stat over the replay's wall time (100 % = one core);
- RSS (MB): VmRSS of /proc/<pid>/status, sampled every ``SAMPLE_S``, the agent's mean;
- messages and bytes per wall second, sent and received (the bus's counters over the
  agent's replay and drain);
- one-hop latency: put to receive over Zenoh, from send stamps (one machine, one clock): the
  median over agents of each agent's p50 and p99, and the worst p99;
- handover decision latency: entry to decision in data time (``t_decided - t_entry`` of the
  handed-over assignments), pooled: by design about the time gate plus the joint window, so a
  growth here would be waiting for watermarks;
- the wire against the video: an agent's sent and received payload bytes per second of data
  time, as a share of the bitrate of the drone's own video (``--video-mbps``, default 40: a
  4K30 H.264 stream), which the handover never has to carry;
- max lag: how late (wall s) the most-lagging agent processed a frame; frames skipped as too
  late, and frames skipped for want of a pose (no telemetry yet), summed over agents: either
  changes the local track IDs, so parity;
- HOSR of the fleet, and parity with the in-process run on the same input.
The machine's load (1-min average at the end of the replay) and whole-machine CPU busy %.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench.markdown import markdown_table
from sim_fleet.evaluation.harness import MethodResult, local_stage, run_method, score
from sim_fleet.traffic.lane_traffic import free_flow, road_length_for
from sim_fleet.fleet.fleet_results import fleet_stage, gather, parity
from sim_fleet.fleet.launcher import Fleet, FleetConfig
from sim_fleet.traffic.trajectories import write_trajectory_csv
from sim_fleet.world import WorldConfig, build_world

FOOTPRINT_M = 120.0  # along the road, each drone (67 m altitude with the default camera)
OVERLAP_M = 40.0
SAMPLE_S = 1.0  # RSS sampling period
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_ticks(pid: int) -> int | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat)


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def machine_busy() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine."""
    values = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = values[3] + values[4]
    return sum(values) - idle, sum(values)


class ProcSampler:
    """Samples every agent's RSS while the replay runs, and CPU ticks at its two ends."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.rss: dict[str, list[float]] = {a: [] for a in pids}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def begin(self) -> None:
        self.t0 = time.time()
        self.ticks0 = {a: cpu_ticks(p) for a, p in self.pids.items()}
        self.busy0 = machine_busy()
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(SAMPLE_S):
            for agent, pid in self.pids.items():
                value = rss_mb(pid)
                if value is not None:
                    self.rss[agent].append(value)

    def end(self) -> dict:
        wall = time.time() - self.t0
        ticks1 = {a: cpu_ticks(p) for a, p in self.pids.items()}
        busy1 = machine_busy()
        self._stop.set()
        self._thread.join()
        cpu = {a: 100.0 * (ticks1[a] - self.ticks0[a]) / CLK_TCK / wall
               for a in self.pids if ticks1[a] is not None and self.ticks0[a] is not None}
        busy = 100.0 * (busy1[0] - self.busy0[0]) / max(1, busy1[1] - self.busy0[1])
        return {"cpu_pct": cpu, "rss_mb": {a: statistics.fmean(v) for a, v in self.rss.items()
                                           if v},
                "machine_busy_pct": busy, "load1": os.getloadavg()[0], "wall_s": wall}


def world_for(n: int, duration_s: float, seed: int, work: Path):
    length = road_length_for(n, FOOTPRINT_M, OVERLAP_M)
    csv_path = work / f"traffic-{n}.csv"
    write_trajectory_csv(free_flow(length, duration_s, np.random.default_rng(seed)), csv_path)
    return build_world(WorldConfig(duration_s=duration_s, seed=seed, drones=n,
                                   overlap_m=OVERLAP_M, trajectories=csv_path))


def quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def run_size(n: int, args: argparse.Namespace, work: Path) -> dict:
    world = world_for(n, args.duration, args.seed, work)
    stage = local_stage(world)
    reference = run_method(world, stage, "skyrelay")
    config = FleetConfig(work / f"fleet-{n}", speed=args.speed, start_lead_s=2.0,
                         startup_timeout_s=args.startup_timeout, telemetry_lead_s=0.5)
    wall0 = time.time()
    with Fleet(world, config) as fleet:
        start_at = fleet.start()
        startup_s = time.time() - wall0
        sampler = ProcSampler({a: r.process.pid for a, r in fleet.runs.items()})
        time.sleep(max(0.0, start_at - time.time()))
        sampler.begin()
        time.sleep(max(0.0, start_at + fleet.last_data_t / args.speed - time.time()))
        proc = sampler.end()
        codes = fleet.wait()
    failed = {a: c for a, c in codes.items() if c != 0}
    if failed:
        raise RuntimeError(f"{n} drones: agents failed {failed}; see {config.work_dir}")
    output = gather(fleet)
    metrics = score(world, fleet_stage(fleet),
                    MethodResult("skyrelay", output.all_gids(), output.all_assignments()))
    summaries = {a: s[-1] for a, s in output.summaries.items()}
    # The bus counts over replay and drain: the same data span for every agent.
    span_wall_s = max(s["last_data_t"] for s in summaries.values()) / args.speed

    def per_agent(key: str) -> list[float]:
        return [s["bus"][key] / span_wall_s for s in summaries.values()]

    hops = [s["one_hop_ms"] for s in summaries.values() if s["one_hop_ms"]]
    decisions = [a.t_decided - a.t_entry for items in output.epoch_assignments().values()
                 for a in items if a.upstream is not None]
    cpu, rss = list(proc["cpu_pct"].values()), list(proc["rss_mb"].values())
    return {
        "drones": n, "road_m": round(world.swarm.road.length_m, 1),
        "vehicles": int(len(np.unique(world.truth.vehicle_id))),
        "startup_s": round(startup_s, 1), "replay_wall_s": round(proc["wall_s"], 1),
        "cpu_pct_mean": statistics.fmean(cpu), "cpu_pct_max": max(cpu),
        "rss_mb_mean": statistics.fmean(rss), "rss_mb_max": max(rss),
        "sent_msg_s": statistics.fmean(per_agent("sent")),
        "recv_msg_s": statistics.fmean(per_agent("delivered")),
        "sent_kb_s": statistics.fmean(per_agent("bytes_sent")) / 1e3,
        "recv_kb_s": statistics.fmean(per_agent("bytes_received")) / 1e3,
        # Per second of data time (wall s x speed), in bits, against the video's bitrate.
        "video_share": statistics.fmean(
            (s["bus"]["bytes_sent"] + s["bus"]["bytes_received"]) * 8.0
            / (span_wall_s * args.speed) for s in summaries.values()) / (args.video_mbps * 1e6),
        "hop_p50_ms": statistics.median(h["p50"] for h in hops),
        "hop_p99_ms": statistics.median(h["p99"] for h in hops),
        "hop_p99_worst_ms": max(h["p99"] for h in hops),
        "decision_p50_s": quantile(decisions, 0.5), "decision_p99_s": quantile(decisions, 0.99),
        "handovers": len(decisions),
        "max_lag_s": max(s["max_lag_s"] for s in summaries.values()),
        "frames_skipped": sum(s["frames_skipped_late"] for s in summaries.values()),
        "frames_no_pose": sum(s["frames_before_telemetry"] + s["frames_without_pose"]
                              for s in summaries.values()),
        "hosr": metrics["hosr"], "parity": parity(reference.gids, output.gids()),
        "machine_busy_pct": proc["machine_busy_pct"], "load1": proc["load1"],
    }


COLUMNS = (
    ("drones", "drones", "{:d}"), ("road_m", "road m", "{:.0f}"),
    ("startup_s", "start s", "{:.1f}"),
    ("cpu_pct_mean", "CPU %", "{:.1f}"), ("cpu_pct_max", "CPU max", "{:.1f}"),
    ("rss_mb_mean", "RSS MB", "{:.0f}"), ("sent_msg_s", "sent/s", "{:.1f}"),
    ("recv_msg_s", "recv/s", "{:.1f}"), ("sent_kb_s", "sent kB/s", "{:.2f}"),
    ("recv_kb_s", "recv kB/s", "{:.2f}"), ("video_share", "of video", "{:.3%}"),
    ("hop_p50_ms", "hop p50 ms", "{:.2f}"),
    ("hop_p99_ms", "hop p99 ms", "{:.2f}"), ("hop_p99_worst_ms", "worst p99", "{:.1f}"),
    ("decision_p50_s", "decide p50 s", "{:.2f}"), ("decision_p99_s", "decide p99 s", "{:.2f}"),
    ("max_lag_s", "max lag s", "{:.2f}"), ("frames_skipped", "late frames", "{:d}"),
    ("frames_no_pose", "no-pose frames", "{:d}"), ("hosr", "HOSR %", "{:.1%}"),
    ("parity", "parity", "{:.1%}"), ("machine_busy_pct", "machine %", "{:.0f}"),
    ("load1", "load", "{:.1f}"),
)


def table(rows: list[dict]) -> str:
    cells = [[title for _, title, _ in COLUMNS]]
    for row in rows:
        cells.append(["-" if row[k] is None else fmt.format(row[k]).replace("%", "")
                      for k, _, fmt in COLUMNS])
    return markdown_table(cells)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drones", default="3,10,30,50",
                        help="comma-separated drone counts (default 3,10,30,50)")
    parser.add_argument("--duration", type=float, default=20.0, help="s of traffic (default 20)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="replay pace, data s per wall s (default 1: 50 agents fit 2 cores)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--video-mbps", type=float, default=40.0,
                        help="bitrate of a drone's video to compare the wire with (default 40 "
                        "Mbit/s, 4K30 H.264)")
    parser.add_argument("--startup-timeout", type=float, default=300.0, metavar="S")
    parser.add_argument("--json", metavar="OUT", help="write the rows as JSON")
    args = parser.parse_args(argv)
    counts = [int(c) for c in args.drones.split(",") if c.strip()]
    rows = []
    with tempfile.TemporaryDirectory(prefix="skyrelay-bench-fleet-") as tmp:
        for n in counts:
            print(f"bench.fleet: {n} drones ...", file=sys.stderr, flush=True)
            rows.append(run_size(n, args, Path(tmp)))
            print(table(rows[-1:]), file=sys.stderr, flush=True)
    print(f"fleet scaling: {args.duration:g} s of free-flow traffic at {args.speed:g}x, "
          f"{FOOTPRINT_M:g} m footprints, {OVERLAP_M:g} m overlaps, {os.cpu_count()} CPUs")
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
