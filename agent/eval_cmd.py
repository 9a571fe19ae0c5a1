"""``skyrelay eval``: one scenario (or a trajectory file), every method, one table."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from agent.cli import CliError

SCENARIOS = ("free-flow", "congestion", "overtaking", "merge")
METHOD_CHOICES = ("none", "fifo", "paper", "reid", "skyrelay", "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=SCENARIOS, default="free-flow")
    parser.add_argument("--trajectories", type=Path, metavar="FILE.csv",
                        help="real trajectories (skyrelay trajectory CSV) instead of SUMO")
    parser.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--drones", type=int, default=3)
    parser.add_argument("--overlap", type=float, default=50.0, help="footprint overlap, m")
    parser.add_argument("--misalign", type=float, default=0.0,
                        help="shift the calibrated overlap polygons by this many metres")
    parser.add_argument("--method", choices=METHOD_CHOICES, default="all")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results as JSON")
    parser.add_argument("--report", type=Path, metavar="DIR", help="markdown summary and plots")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="predictions and ground truth in MOTChallenge format")


def run(args: argparse.Namespace) -> int:
    from sim_fleet.harness import METHODS, evaluate, local_stage, nan_to_none
    from sim_fleet.report import results_table, write_report
    from sim_fleet.trajectories import TrajectoryFormatError
    from sim_fleet.world import WorldConfig, build_world

    if args.trajectories is not None and not args.trajectories.is_file():
        raise CliError(f"cannot read trajectory file {args.trajectories}")
    try:
        config = WorldConfig(
            scenario=args.scenario, duration_s=args.duration, seed=args.seed, drones=args.drones,
            overlap_m=args.overlap, misalign_m=args.misalign, trajectories=args.trajectories,
        )
    except ValueError as error:
        raise CliError(str(error)) from None
    methods = METHODS if args.method == "all" else (args.method,)
    name = str(args.trajectories) if args.trajectories else args.scenario
    progress = _Progress(len(methods) + 2)
    progress.step(f"building {name}: traffic, drones, detections")
    started = time.perf_counter()
    try:
        world = build_world(config)
    except TrajectoryFormatError as error:
        raise CliError(str(error)) from None
    progress.step("local tracking on every drone")
    stage = local_stage(world)
    results = evaluate(world, methods, progress=lambda m: progress.step(f"method {m}"),
                       stage=stage)
    progress.done(time.perf_counter() - started)
    metrics = {m: r.metrics for m, r in results.items()}
    print(f"\n{name}: {config.duration_s:g} s, {config.drones} drones, overlap "
          f"{config.overlap_m:g} m, misalign {config.misalign_m:g} m, seed {config.seed}")
    print("\n".join(results_table(metrics)))
    settings = {"duration_s": config.duration_s, "seed": config.seed, "drones": config.drones,
                "overlap_m": config.overlap_m, "misalign_m": config.misalign_m}
    if args.json:
        document = {**{m: nan_to_none(v) for m, v in metrics.items()}, "scenario": name,
                    "settings": settings}
        args.json.write_text(json.dumps(document, indent=2))
    if args.report:
        write_report(args.report, name, metrics, settings)
    if args.out:
        from sim_fleet.export_mot import export_mot

        export_mot(args.out, world, stage, results)
    return 0


class _Progress:
    """A one-line progress bar on stderr (plain lines when stderr is not a terminal)."""

    def __init__(self, total: int) -> None:
        self._total, self._done = total, 0
        self._tty = sys.stderr.isatty()

    def step(self, label: str) -> None:
        bar = "#" * self._done + "." * (self._total - self._done)
        text = f"[{bar}] {label}"
        print(f"\r{text:<70}" if self._tty else text, end="" if self._tty else "\n",
              file=sys.stderr, flush=True)
        self._done += 1

    def done(self, seconds: float) -> None:
        end = "\n" if self._tty else ""
        print(f"{end}done in {seconds:.1f} s", file=sys.stderr)
