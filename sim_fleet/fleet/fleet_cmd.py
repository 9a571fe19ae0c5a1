"""``skyrelay fleet``: the simulated swarm with one real agent process per drone, scored.

    skyrelay fleet --drones 3 --scenario free-flow --duration 60 --speed 4 --json fleet.json

Builds the world (SUMO traffic, drones, detections, telemetry), starts ``skyrelay agent`` per
drone over Zenoh on loopback (``sim_fleet.fleet.launcher``), shows the monitor while they run, then
gathers their global IDs and scores them with the evaluation harness. The JSON has the shape
of ``skyrelay eval --json`` (``{"skyrelay": {...metrics}, "scenario": ...}``) plus
``"parity"``, the share of global IDs equal to the in-process run on the same input, and
``"fleet"``, the run's own figures (wall time, per-agent counters).

``--work DIR`` keeps the run's folder (``sim_fleet.fleet.run_dir``); a folder that already
holds a run is refused (exit 2: its agents would restart on the old journals, its old rows
would be scored with the new) unless ``--overwrite``, which removes that run's files and only
those. Without ``--work`` the folder is temporary, and the first and last lines say so.
Progress lines (stderr, ``fleet: ...``) name each phase as it starts and, for the long ones
(rendering, the in-process reference's detector, the dashboard), count frames every 10 s.
``--web [HOST:]PORT`` serves the monitor's live map (``skyrelay monitor --web``) while the
agents run; a progress line gives its URL.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from contextlib import nullcontext
from dataclasses import asdict, replace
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
              live_table: bool = False, progress=None, web: str | None = None,
              event=None) -> dict:
    """Run the fleet once and return the report (see the module doc); with ``web``
    (``[HOST:]PORT``) the monitor also serves the live map there while the agents run;
    ``event``: a ``relief_runs.StationEvent`` (``--swap``, ``--gap``), whose station must be
    one of the world's (``ValueError``) and whose figures go under ``"relief"``."""
    from agent.monitor import Monitor, start_web_map, watch
    from protocol.zenoh_bus import SwarmListener
    from sim_fleet.evaluation.harness import (
        MethodResult, local_stage, nan_to_none, run_method, score)
    from sim_fleet.fleet.fleet_results import fleet_stage, frames_detections, gather, parity
    from sim_fleet.fleet.launcher import Fleet
    from sim_fleet.fleet.progress import FrameProgress
    from sim_fleet.world import build_world

    say = progress or (lambda line: None)
    say("building the world (traffic, drones, detections, telemetry)")
    world = build_world(world_config)
    if event is not None:
        fleet_config = _with_event(world, fleet_config, event)
    frames = fleet_config.mode == "frames"
    monitor, stop, thread = Monitor(), threading.Event(), None
    if frames:
        say(f"rendering {len(world.frame_times)} frames per drone")
    with Fleet(world, fleet_config, progress=say) as fleet:
        counter = None
        if frames:
            what = f"the in-process reference ({fleet_config.detector} on every drone's video)"
            counter = FrameProgress(say, what, len(fleet.agents) * len(world.frame_times))
        stage = local_stage(world, frames_detections(
            fleet, on_frame=None if counter is None else lambda _: counter.add()))
        if counter is not None:
            counter.done()
        say("the in-process reference: handing over")
        reference = run_method(world, stage, "skyrelay")
        say(f"starting {len(fleet.agents)} agents in {fleet_config.work_dir}")
        wall0 = time.time()
        fleet.start()
        live_map, server, banner = None, None, None
        if web is not None:
            live_map, server = start_web_map(web, world.swarm.name, world.swarm)
            banner = f"live map: {server.url}"
            say(f"{banner} (while the agents run)")
        if monitor_out is not None or server is not None:
            listener = SwarmListener(world.swarm.name, list(fleet.endpoints.values()))
            thread = threading.Thread(target=_watch, daemon=True, args=(
                watch, listener, monitor, stop, monitor_out, live_table),
                kwargs={"banner": banner,
                        "on_ingest": None if live_map is None else live_map.update})
            thread.start()
        try:
            if event is not None:
                _run_event(fleet, event, say)
            codes = fleet.wait()
        finally:
            stop.set()
            if thread is not None:
                thread.join(timeout=5.0)
            if server is not None:
                server.close()
        wall_s = time.time() - wall0
    say(f"the agents are done after {wall_s:.0f} s; scoring")
    failed = {a: c for a, c in codes.items() if c != 0}
    if failed:
        agent = min(failed)
        log = max(fleet.runs[agent].out_dir.glob("agent.*.log"))
        tail = log.read_text(encoding="utf-8", errors="replace")[-LOG_TAIL_CHARS:]
        raise FleetError(f"agent {agent} exited with {failed[agent]} ({log}):\n{tail}")
    output = gather(fleet)
    fleet_tracks_stage = fleet_stage(fleet)
    metrics = score(world, fleet_tracks_stage,
                    MethodResult("skyrelay", output.all_gids(), output.all_assignments()))
    reference_metrics = score(world, stage, reference)
    c = world_config
    relief = None if event is None else _event_figures(world, fleet_tracks_stage,
                                                       output.all_gids(), event)
    return {
        **({} if relief is None else {"relief": relief}),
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


def _with_event(world, fleet_config, event):
    """The fleet's settings for ``event``: a relief drone of its station, or a gap station."""
    from sim_fleet.fleet.relief_runs import check_event

    check_event(event, world.swarm)
    if event.kind == "swap":
        return replace(fleet_config, reliefs={event.relief: event.station},
                       relief_join_s={event.relief: _event_time(world, event)})
    return replace(fleet_config, gaps=(event.station,))


def _run_event(fleet, event, say) -> None:
    """A swap: the relief, started with the others, joins at its time by itself, and the
    station leaves once it has handed over. A gap: at its time, stop the station (SIGTERM:
    it leaves cleanly, its token goes)."""
    import signal

    if event.kind == "swap":
        say(f"{event.relief} comes to relieve {event.station} at {event.at_s:g} s")
        return
    at = _event_time(fleet.world, event)
    threading.Event().wait(max(0.0, fleet.start_at + at / fleet.config.speed - time.time()))
    say(f"{event.station} leaves at {event.at_s:g} s; nobody replaces it")
    fleet.send_signal(event.station, signal.SIGTERM)


def _event_time(world, event) -> float:
    """The event's data time: ``T`` s after the run's first frame."""
    return float(world.frame_times[0]) + event.at_s


def _event_figures(world, stage, gids, event) -> dict:
    from sim_fleet.fleet.relief_runs import gap_figures, swap_figures

    if event.kind == "swap":
        return {"swap": f"{event.station}@{event.at_s:g}", "relief": event.relief,
                **swap_figures(stage, gids, event.station)}
    return {"gap": f"{event.station}@{event.at_s:g}", **gap_figures(
        world.swarm, stage, gids, event.station, _event_time(world, event))}


def _watch(watch, listener, monitor, stop, out, live_table, **options) -> None:
    """The monitor's loop in its thread; with no ``out`` (the live map alone) nothing prints."""
    try:
        with open(os.devnull, "w", encoding="utf-8") if out is None else nullcontext(out) as to:
            watch(listener, monitor, stop, out=to, live_table=live_table, **options)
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
    relief = report.get("relief")
    if relief and "swap" in relief:
        rows.append(f"swap {relief['swap']}: {relief['relief']} took over; of {relief['in_view']} "
                    f"vehicles in view during the handoff, {relief['kept']} kept their ID, "
                    f"{relief['lost']} lost it, {relief['unseen']} not seen by the relief")
    elif relief:
        hosr = "n/a" if relief["hosr"] is None else f"{100.0 * relief['hosr']:.1f} %"
        rows.append(f"gap {relief['gap']}: HOSR across the empty station {hosr} "
                    f"({relief['kept']} of {relief['transits']} transits)")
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
    parser.add_argument("--roads", type=Path, metavar="MAP",
                        help="with --trajectories: their road map (SUMO .net.xml or "
                        "OpenStreetMap .osm) instead of roads fitted to the traffic")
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
    parser.add_argument("--mavlink-key", type=Path, metavar="FILE",
                        help="MAVLink 2 signing key (32 raw bytes or 64 hex characters): the "
                        "drones sign their telemetry, the agents check it")
    parser.add_argument("--startup-timeout", type=float, default=60.0, metavar="S",
                        help="wall seconds the agents may take to start (default 60)")
    parser.add_argument("--work", type=Path, metavar="DIR",
                        help="folder for the run's files, kept (default: a temporary one, "
                        "deleted at exit)")
    parser.add_argument("--overwrite", action="store_true",
                        help="--work DIR may hold an earlier run: its files are removed first")
    parser.add_argument("--no-monitor", action="store_true", help="do not show the monitor")
    parser.add_argument("--web", metavar="[HOST:]PORT",
                        help="serve the live map (skyrelay monitor --web) while the agents run")
    station = parser.add_mutually_exclusive_group()
    station.add_argument("--swap", metavar="AGENT@T",
                         help="T s into the run a relief drone takes over AGENT's station: "
                         "AGENT hands it its vehicles and lands (docs/relief.md)")
    station.add_argument("--gap", metavar="AGENT@T",
                         help="AGENT leaves T s into the run and nobody replaces it: its "
                         "neighbours hand over across the empty station")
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
                                   roads=args.roads, pose_error=pose_error(args))
    except ValueError as e:
        raise CliError(str(e)) from e
    event = None
    for kind in ("swap", "gap"):
        if getattr(args, kind) is not None:
            from sim_fleet.fleet.relief_runs import parse_event

            try:
                event = parse_event(kind, getattr(args, kind), args.duration, args.drones)
            except ValueError as e:
                raise CliError(str(e)) from e
    if args.web is not None:
        from agent.web_map import parse_web_address

        try:
            parse_web_address(args.web)
        except ValueError as e:
            raise CliError(str(e)) from e
    if args.mode == "frames":
        _check_detector(args)
    if args.mavlink_key is not None:  # before the world is built
        from agent.mavlink_key import KeyFileError, read_key

        try:
            read_key(args.mavlink_key)
        except KeyFileError as e:
            raise CliError(str(e)) from e
    if args.work is not None:
        _claim_work_dir(args.work, args.overwrite)
    say = _progress
    with tempfile.TemporaryDirectory(prefix="skyrelay-fleet-") as tmp:
        work = args.work if args.work else Path(tmp)
        say(f"run folder {work}" + ("" if args.work else
                                    " (temporary, deleted at exit: --work DIR keeps it)"))
        try:
            fleet_config = FleetConfig(work, speed=args.speed,
                                       startup_timeout_s=args.startup_timeout,
                                       telemetry=args.telemetry, mode=args.mode,
                                       render_size=args.render_size, detector=args.detector,
                                       mavlink_key=args.mavlink_key)
            report = run_fleet(
                world_config, fleet_config,
                monitor_out=None if args.no_monitor else sys.stdout,
                live_table=sys.stdout.isatty(),
                progress=say, web=args.web, event=event)
        except ValueError as e:
            raise CliError(str(e)) from e
        except (FleetError, RuntimeError) as e:  # an agent failed to start or to finish
            print(f"skyrelay fleet: {e}", file=sys.stderr)
            return 1
        if args.video:  # before a temporary work folder goes
            from sim_fleet.fleet.render_run import render_run_dir

            render_run_dir(work, args.video, args.video.with_suffix(".png"), progress=say)
    print(table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    if args.report:
        write_report(report, Path(args.report))
    if args.work:
        kept = sorted(p.name + ("/" if p.is_dir() else "") for p in work.iterdir())
        say(f"run folder {work}: {' '.join(kept)}")
    else:
        say("the temporary run folder is deleted: --work DIR keeps the next one")
    return 0


def _progress(line: str) -> None:
    print(f"fleet: {line}", file=sys.stderr, flush=True)


def _claim_work_dir(work: Path, overwrite: bool) -> None:
    from sim_fleet.fleet.run_dir import claim_run_folder

    try:
        claim_run_folder(work, overwrite, "--work")
    except ValueError as e:
        raise CliError(str(e)) from None
