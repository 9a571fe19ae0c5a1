"""Faults on the three-drone fleet: HOSR, IDF1 and parity under each, real processes, real Zenoh.

    nice -n 10 .venv/bin/python -m bench.faults --duration 120 --speed 4

One fault-free run is the baseline; then each fault of ``faults()`` runs on the same input
(``sim_fleet.fleet.faults``): kill -9 of each agent restarted after 2 s and after 20 s, a hung agent
(SIGSTOP 5 s), the uav1-uav2 link cut for 10 s, delay and jitter on that link inside and beyond
the watermark's bound (``max_wait_s`` of data time less a frame, 1.225 s of wall time at
4x), duplicated and reordered messages, and data clocks off by +-200 ms without and with the
clock offset estimate, and uav2's telemetry silent for 10 s of data time. The table: HOSR,
IDF1, parity with the baseline, offers lost, messages rejected, agent restarts, and the
transits the baseline handed over that were lost, inside and outside the fault's window (data
time). Free-flow lane traffic
(``sim_fleet.traffic.lane_traffic``) on 120 m footprints with 40 m overlaps, as in ``bench.fleet``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.markdown import markdown_table
from sim_fleet.fleet.faults import Fault, bound_s, run_fault
from sim_fleet.evaluation.harness import local_stage, run_method
from sim_fleet.traffic.lane_traffic import free_flow, road_length_for
from sim_fleet.fleet.fleet_results import parity
from sim_fleet.traffic.trajectories import write_trajectory_csv
from sim_fleet.world import WorldConfig, build_world

FOOTPRINT_M, OVERLAP_M = 120.0, 40.0
CLOCKS = {"uav1": 0.2, "uav2": -0.2, "uav3": 0.2}  # neighbours 400 ms apart


def faults(bound: float, only: set[str] | None = None) -> list[Fault]:
    at = 20.0  # data s: traffic in every overlap by then
    out = []
    for agent in ("uav1", "uav2", "uav3"):
        for down in (2.0, 20.0):
            out.append(Fault(f"kill -9 {agent}, back in {down:g} s", at, down, kill=agent))
    out += [
        Fault("SIGSTOP uav2 5 s", at, 5.0, hang="uav2"),
        Fault("cut uav1-uav2 10 s", at, 10.0, cut=("uav1", "uav2")),
        Fault(f"delay {0.6 * bound:.2f} s + jitter {0.3 * bound:.2f} s (inside)",
              delay_s=0.6 * bound, jitter_s=0.3 * bound),
        Fault(f"delay {1.6 * bound:.2f} s + jitter {0.4 * bound:.2f} s (beyond the bound)",
              delay_s=1.6 * bound, jitter_s=0.4 * bound),
        Fault("dup 20 % + reorder 20 %", impair="dup=0.2,reorder=0.2,seed=1"),
        Fault("clocks +-200 ms, no sync", clock_offsets_s=CLOCKS),
        Fault("clocks +-200 ms, sync", clock_offsets_s=CLOCKS, clock_sync=True),
        Fault("uav2 telemetry stops 10 s", at, mute="uav2", mute_s=10.0),
    ]
    return [f for f in out if only is None or any(o in f.name for o in only)]


def fmt(row: dict) -> list[str]:
    return [row["fault"], f"{100 * row['hosr']:.1f}", f"{100 * row['idf1']:.1f}",
            f"{100 * row['parity']:.1f}", str(row["offers_lost"]), str(row["rejected"]),
            str(row["restarts"]), str(row["lost_in_window"]), str(row["lost_outside"]),
            "yes" if row["exit_ok"] else "NO"]


HEADER = ["fault", "HOSR %", "IDF1 %", "parity %", "offers lost", "rejected", "restarts",
          "lost in window", "lost outside", "exit 0"]


def table(rows: list[dict]) -> str:
    return markdown_table([HEADER] + [fmt(r) for r in rows], label_column=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=120.0, help="s of traffic (120)")
    parser.add_argument("--speed", type=float, default=4.0, help="replay pace (default 4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", help="comma-separated parts of fault names to run")
    parser.add_argument("--json", metavar="OUT")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="skyrelay-bench-faults-") as tmp:
        work = Path(tmp)
        csv_path = work / "traffic.csv"
        length = road_length_for(3, FOOTPRINT_M, OVERLAP_M)
        write_trajectory_csv(free_flow(length, args.duration, np.random.default_rng(args.seed)),
                             csv_path)
        world = build_world(WorldConfig(duration_s=args.duration, seed=args.seed, drones=3,
                                        overlap_m=OVERLAP_M, trajectories=csv_path))
        stage = local_stage(world)
        reference = run_method(world, stage, "skyrelay")
        base = run_fault(world, Fault("none (baseline)"), work / "baseline", speed=args.speed)
        base_row = base.row()
        base_row["parity"] = parity(reference.gids, base.gids)  # against the in-process run
        rows = [base_row]
        print(table(rows), file=sys.stderr, flush=True)
        only = {o.strip() for o in args.only.split(",")} if args.only else None
        for i, fault in enumerate(faults(bound_s(world, args.speed), only)):
            result = run_fault(world, fault, work / f"fault-{i}", speed=args.speed,
                               baseline=base.gids, baseline_stage=base.stage)
            rows.append(result.row())
            print(table(rows[-1:]), file=sys.stderr, flush=True)
    print(f"faults: 3 drones, {args.duration:g} s of free-flow traffic at {args.speed:g}x "
          f"(watermark bound {bound_s(world, args.speed):.2f} s wall); baseline parity is "
          f"with the in-process run, the others with the baseline")
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
