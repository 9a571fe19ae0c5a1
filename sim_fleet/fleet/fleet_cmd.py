"""``skyrelay fleet``: the simulated swarm with one real agent process per drone, scored.

    skyrelay fleet --drones 3 --scenario free-flow --duration 60 --speed 4 --json fleet.json

Builds the world (SUMO traffic, drones, detections, telemetry), starts ``skyrelay agent`` per
drone over Zenoh on loopback (``sim_fleet.fleet.launcher``), shows the monitor while they run, then
gathers their global IDs and scores them with the evaluation harness. The JSON has the shape
of ``skyrelay eval --json`` (``{"skyrelay": {...metrics}, "scenario": ...}``) plus
``"parity"``, the share of global IDs equal to the in-process run on the same input, and
``"fleet"``, the run's own figures (wall time, per-agent counters).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import TextIO

from agent.command import CliError
from sim_fleet.evaluation.eval_cmd import (
    add_pose_error_arguments, frame_size, pose_error)

NAME = "fleet"
HELP = "run the simulated fleet: one agent process per drone over Zenoh, scored"
MODES = ("detections", "frames")
LOG_TAIL_CHARS = 2000


class FleetError(Exception):
    """An agent process failed; the message carries the end of its log."""


def run_fleet(world_config, fleet_config, *, monitor_out: TextIO | None = None,
              live_table: bool = False, progress=None) -> dict:
    """Run the fleet once and return the report (see the module doc)."""
    from agent.monitor import Monitor, watch
    from protocol.zenoh_bus import SwarmListener
    from sim_fleet.evaluation.harness import (
        MethodResult, local_stage, nan_to_none, run_method, score)
    from sim_fleet.fleet.fleet_results import fleet_stage, frames_detections, gather, parity
    from sim_fleet.fleet.launcher import Fleet
    from sim_fleet.world import build_world

    say = progress or (lambda line: None)
    say("building the world")
    world = build_world(world_config)
    frames = fleet_config.mode == "frames"
    monitor, stop, thread = Monitor(), threading.Event(), None
    if frames:
        say(f"rendering {len(world.frame_times)} frames per drone")
    with Fleet(world, fleet_config) as fleet:
        if frames:
            say(f"the in-process reference: {fleet_config.detector} on every drone's video")
        stage = local_stage(world, frames_detections(fleet))
        reference = run_method(world, stage, "skyrelay")
        say(f"starting {len(fleet.agents)} agents in {fleet_config.work_dir}")
        wall0 = time.time()
        fleet.start()
        if monitor_out is not None:
            listener = SwarmListener(world.swarm.name, list(fleet.endpoints.values()))
            thread = threading.Thread(target=_watch, daemon=True, args=(
                watch, listener, monitor, stop, monitor_out, live_table))
            thread.start()
        try:
            codes = fleet.wait()
        finally:
            stop.set()
            if thread is not None:
                thread.join(timeout=5.0)
        wall_s = time.time() - wall0
    failed = {a: c for a, c in codes.items() if c != 0}
    if failed:
        agent = min(failed)
        log = max(fleet.runs[agent].out_dir.glob("agent.*.log"))
        tail = log.read_text(encoding="utf-8", errors="replace")[-LOG_TAIL_CHARS:]
        raise FleetError(f"agent {agent} exited with {failed[agent]} ({log}):\n{tail}")
    output = gather(fleet)
    metrics = score(world, fleet_stage(fleet),
                    MethodResult("skyrelay", output.all_gids(), output.all_assignments()))
    reference_metrics = score(world, stage, reference)
    c = world_config
    return {
        "skyrelay": nan_to_none(metrics),
        "scenario": str(c.trajectories) if c.trajectories else c.scenario,
        "settings": {"duration_s": c.duration_s, "seed": c.seed,
                     "drones": len(world.swarm.agents), "overlap_m": world.layout.overlap_m,
                     "roads": world.roads_fit, "misalign_m": c.misalign_m,
                     "pose_error": asdict(c.pose_error),
                     "mode": fleet_config.mode,
                     **({"detector": fleet_config.detector,
                         "render_size": list(fleet_config.render_size)} if frames else {})},
        "parity": parity(reference.gids, output.gids()),
        "fleet": {
            "drones": len(fleet.agents), "speed": fleet_config.speed,
            "telemetry": fleet_config.telemetry, "wall_s": round(wall_s, 2),
            "work_dir": str(fleet_config.work_dir),
            "inprocess": nan_to_none(reference_metrics),
            "monitor_events": monitor.events,
            "agents": {a: s[-1] if s else None for a, s in output.summaries.items()},
        },
    }


def _watch(watch, listener, monitor, stop, out, live_table) -> None:
    try:
        watch(listener, monitor, stop, out=out, live_table=live_table)
    finally:
        listener.close()


def table(report: dict) -> str:
    from sim_fleet.evaluation.report import results_table

    f = report["fleet"]
    rows = results_table({"fleet": report["skyrelay"], "inprocess": f["inprocess"]})
    parity = report["parity"]
    rows.append(f"parity with the in-process run: {100.0 * parity:.1f} %   ({f['drones']} "
                f"agents, {report['settings']['duration_s']:g} s of traffic at {f['speed']:g}x, "
                f"{f['wall_s']:.1f} s wall)")
    return "\n".join(rows)


def write_report(report: dict, directory: Path) -> Path:
    """The eval report (markdown and plots) of the fleet and the in-process run, plus
    ``fleet.md`` with the parity and each agent's counters."""
    from sim_fleet.evaluation.report import write_report as write_eval_report

    f = report["fleet"]
    write_eval_report(directory, report["scenario"],
                      {"fleet": report["skyrelay"], "inprocess": f["inprocess"]},
                      report["settings"])
    lines = [f"# skyrelay fleet: {report['scenario']}", "", "```", table(report), "```", "",
             "| agent | frames | handovers | sent | received | bad messages | max lag (s) |",
             "|---|---|---|---|---|---|---|"]
    for agent, s in f["agents"].items():
        if s is not None:
            lines.append(f"| {agent} | {s['frames']} | {s['handovers']} | {s['bus']['sent']} | "
                         f"{s['bus']['delivered']} | {s['bus']['decode_errors']} | "
                         f"{s['max_lag_s']} |")
    path = directory / "fleet.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drones", type=int, default=None,
                        help="default: 3 along a corridor, 4 (a 2x2 grid) over other traffic")
    parser.add_argument("--scenario", default="free-flow")
    parser.add_argument("--duration", type=float, default=60.0, metavar="S",
                        help="seconds of traffic (default 60)")
    parser.add_argument("--trajectories", type=Path, metavar="CSV",
                        help="real trajectories (skyrelay's trajectory CSV) instead of SUMO")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overlap", type=float, default=None, metavar="M",
                        help="default: 50 along a corridor, 30 in a grid")
    parser.add_argument("--misalign", type=float, default=0.0, metavar="M")
    add_pose_error_arguments(parser)
    parser.add_argument("--mode", choices=MODES, default="detections",
                        help="what the agents get: detections (MOT det files of the noise "
                        "model) or frames (a rendered MP4 per drone, through the detector)")
    parser.add_argument("--detector", default="bundled",
                        help="frames mode: the agents' detector (bundled, motion, yolo:PATH)")
    parser.add_argument("--render-size", type=frame_size, default=(960, 540), metavar="WxH",
                        help="frames mode: size of the rendered MP4s (default 960x540)")
    parser.add_argument("--speed", type=float, default=4.0,
                        help="replay pace, data s per wall s (default 4: well within the "
                        "watermark's wait bound)")
    parser.add_argument("--telemetry", choices=("udp", "tlog"), default="udp",
                        help="MAVLink live over UDP (default) or a .tlog per drone")
    parser.add_argument("--startup-timeout", type=float, default=60.0, metavar="S",
                        help="wall seconds the agents may take to start (default 60)")
    parser.add_argument("--work", help="folder for the run's files (default: a temporary one)")
    parser.add_argument("--no-monitor", action="store_true", help="do not show the monitor")
    parser.add_argument("--json", metavar="OUT", help="write the report as JSON")
    parser.add_argument("--report", metavar="DIR", help="write a markdown summary")
    parser.add_argument("--video", type=Path, metavar="OUT.mp4",
                        help="write the dashboard video (and OUT.png, a snapshot) of the run")


def _check_detector(args: argparse.Namespace) -> None:
    """A detector the agents could not load stops the fleet before anything is built."""
    from perception.factory import make_detector
    from sim_fleet.drones.swarm_layout import DEFAULT_CAMERA

    try:
        DEFAULT_CAMERA.scale_from(*args.render_size)
        make_detector(args.detector, input_size_px=max(args.render_size), threads=1)
    except (ValueError, OSError) as e:
        raise CliError(f"--detector {args.detector} at {args.render_size[0]}x"
                       f"{args.render_size[1]}: {e}") from e


def run(args: argparse.Namespace) -> int:
    from sim_fleet.fleet.launcher import FleetConfig
    from sim_fleet.world import WorldConfig

    try:
        world_config = WorldConfig(scenario=args.scenario, duration_s=args.duration,
                                   seed=args.seed, drones=args.drones, overlap_m=args.overlap,
                                   misalign_m=args.misalign, trajectories=args.trajectories,
                                   pose_error=pose_error(args))
    except ValueError as e:
        raise CliError(str(e)) from e
    if args.mode == "frames":
        _check_detector(args)
    with tempfile.TemporaryDirectory(prefix="skyrelay-fleet-") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        try:
            fleet_config = FleetConfig(work, speed=args.speed,
                                       startup_timeout_s=args.startup_timeout,
                                       telemetry=args.telemetry, mode=args.mode,
                                       render_size=args.render_size, detector=args.detector)
            report = run_fleet(
                world_config, fleet_config,
                monitor_out=None if args.no_monitor else sys.stdout,
                live_table=sys.stdout.isatty(),
                progress=lambda line: print(f"fleet: {line}", file=sys.stderr, flush=True))
        except ValueError as e:
            raise CliError(str(e)) from e
        except (FleetError, RuntimeError) as e:  # an agent failed to start or to finish
            print(f"skyrelay fleet: {e}", file=sys.stderr)
            return 1
        if args.video:  # before a temporary work folder goes
            from sim_fleet.fleet.render_run import render_run_dir

            render_run_dir(work, args.video, args.video.with_suffix(".png"))
    print(table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    if args.report:
        write_report(report, Path(args.report))
    return 0
