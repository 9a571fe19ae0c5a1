"""``skyrelay agent``: one drone's agent process (one per onboard computer).

    skyrelay agent --swarm SWARM.toml --id uav1 --detections runs/uav1/det/det.txt \\
        --mavlink udpin:127.0.0.1:14551 --speed 4 --start-at 1767225600

Frames come from ``--video`` (a file, an rtsp:// URL or a camera index, through the detector
of ``--detector``) or from ``--detections`` (a MOT det file replayed against its
``frame_times.csv``). Poses come from ``--mavlink`` (``udpin:HOST:PORT``, a serial device or a
.tlog) or ``--pose-log`` (a recorded .tlog, DataFlash .bin, ULog .ulg or DJI .srt,
``agent.flight_logs``); without either the swarm file's nominal pose is used. With
``--mavlink-key`` (or the swarm file's ``[telemetry] key_file``) only packets signed with that
key count. No pose at the start (none in a whole recording, none within
``--first-pose-wait`` s on a live link) is one line and exit code 2; a pose older than
``--max-pose-age`` holds the handover. A replay is paced at ``--speed`` times real time from
``--start-at`` (unix s); live sources are not paced. SIGINT and SIGTERM stop the agent
cleanly: it flushes, publishes, writes its summary and leaves the network.
"""

from __future__ import annotations

import argparse
import signal
import threading
from dataclasses import replace
from pathlib import Path

from agent.command import CliError
from agent.config import ConfigError, detector_spec, load_swarm_file, telemetry_settings

NAME = "agent"
HELP = "run one drone's agent: detect, track and hand IDs over to its neighbours over Zenoh"
TLOG_HISTORY = 1_000_000  # a .tlog is read at once: keep every pose sample of the flight


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True, help="the swarm file (TOML)")
    parser.add_argument("--id", required=True, help="this agent's id in the swarm file")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--video", help="video file, rtsp:// URL or camera index")
    source.add_argument("--detections", help="MOT det file to replay (det/det.txt)")
    parser.add_argument("--frame-times", help="frame,t CSV of the data times of the frames "
                        "(default for --detections: frame_times.csv next to its det/ folder; "
                        "for a video file: frame index / fps)")
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument("--mavlink", help="telemetry: udpin:HOST:PORT, a serial device or a .tlog")
    poses.add_argument("--pose-log", metavar="FILE",
                       help="poses from a recorded flight log: MAVLink .tlog, ArduPilot "
                       "DataFlash .bin, PX4 ULog .ulg or DJI .srt (positions through the swarm "
                       "origin; see docs/telemetry.md)")
    parser.add_argument("--position-source", choices=("auto", "local", "global"), default="auto",
                        help="pose from LOCAL_POSITION_NED or GLOBAL_POSITION_INT (real flights: "
                        "global, the EKF origin is not the swarm's)")
    parser.add_argument("--mavlink-key", metavar="FILE",
                        help="MAVLink 2 signing key (32 raw bytes or 64 hex characters): "
                        "unsigned and wrongly signed packets are dropped and counted "
                        "(default: the swarm file's [telemetry] key_file, else no check)")
    parser.add_argument("--max-pose-age", type=float, metavar="S",
                        help="a pose older than S data seconds is stale: the agent holds its "
                        "tracks and hands nothing over (default: [telemetry] max_pose_age_s, "
                        "else 2)")
    parser.add_argument("--first-pose-wait", type=float, metavar="S",
                        help="a live link without a valid pose S wall seconds after the first "
                        "frame stops the agent (default: [telemetry] first_pose_wait_s, "
                        "else 10)")
    parser.add_argument("--telemetry-epoch", type=float, metavar="UNIX_S",
                        help="telemetry (GPS) time of data time 0 (default: for a DJI .srt "
                        "--pose-log its clock at video time 0, else 0: data time is GPS time)")
    parser.add_argument("--detector",
                        help="detector for --video: bundled, motion or yolo:PATH[;gsd=...] "
                        "(default: the agent's `detector` in the swarm file, else bundled)")
    parser.add_argument("--detector-input", type=int, default=1280, metavar="PX",
                        help="long side of the detector's input for a model whose input size "
                        "is free and that knows no GSD of its own (a GSD-aware model gets "
                        "each frame scaled to its GSD instead; default 1280, the paper's)")
    parser.add_argument("--detector-threads", type=int, metavar="N",
                        help="ONNX Runtime threads of the detector (default: all cores)")
    parser.add_argument("--out", help="output folder (default runs/<id>)")
    parser.add_argument("--state", help="state folder of the journal (default <out>/state)")
    parser.add_argument("--start-at", type=float, metavar="UNIX_S",
                        help="wall time of data time 0 for a paced replay (default: now)")
    parser.add_argument("--start-file", type=Path, metavar="PATH",
                        help="once ready, write <out>/ready and wait for PATH to hold the start "
                        "time (unix s): a launcher's barrier")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="replay pace in data seconds per wall second (default 1)")
    parser.add_argument("--max-late", type=float, default=1.0, metavar="S",
                        help="skip a paced frame due more than S wall seconds ago, to rejoin "
                        "the present after a stall (default 1; inf: process every frame)")
    parser.add_argument("--join-at", type=float, metavar="T",
                        help="stay off the network until data time T of the paced replay: "
                        "a drone that relieves a station (`relieves` in the swarm file) joins "
                        "then, and the station's drone hands it its vehicles and leaves")
    parser.add_argument("--zenoh-config", help="Zenoh config profile (JSON5), e.g. deploy/ TLS")
    parser.add_argument("--peer-wait", type=float, default=10.0, metavar="S",
                        help="seconds to wait at start for the neighbours (default 10)")
    parser.add_argument("--footprint-tolerance", type=float, default=5.0, metavar="M",
                        help="how far (m) an overlap may reach outside a footprint (default 5)")
    parser.add_argument("--stats-every", type=float, metavar="S",
                        help="write <out>/stats.jsonl every S wall seconds: memory, journal, "
                        "buffers, message counters (long runs; default never)")
    parser.add_argument("--no-drain", action="store_true",
                        help="stop at the last frame instead of letting pending entries resolve")
    parser.add_argument("--clock-sync", action="store_true",
                        help="estimate each neighbour's clock offset (NTP-style probes) and "
                        "correct the times of its messages (drones without GPS time)")
    faults = parser.add_argument_group("fault injection (tests and benchmarks)")
    faults.add_argument("--clock-offset", type=float, default=0.0, metavar="S",
                        help="error of this agent's data clock in a replay (s, default 0)")
    faults.add_argument("--impair", metavar="SPEC",
                        help="duplicate and reorder what this agent publishes: "
                        "dup=P,reorder=P[,seed=N]")


def _impairment(text: str | None):
    """``(Impairment, seed)`` of ``--impair``, or None."""
    if not text:
        return None
    from protocol.impaired_bus import Impairment

    parts = [p for p in text.split(",") if not p.strip().startswith("seed=")]
    seeds = [p.strip()[len("seed="):] for p in text.split(",") if p.strip().startswith("seed=")]
    if seeds and not seeds[-1].isdigit():
        raise CliError(f"--impair {text}: seed {seeds[-1]!r} is not a non-negative integer")
    try:
        return Impairment.parse(",".join(parts)), int(seeds[-1]) if seeds else 0
    except ValueError as e:
        raise CliError(f"--impair {text}: {e}") from e


def _bus_factory(swarm, args):
    import time

    import numpy as np

    from protocol.impaired_bus import ImpairedBus
    from protocol.zenoh_bus import NetworkParams, ZenohBus, ZenohBusConfig, ZenohOpenError

    base = None
    if args.zenoh_config:
        try:
            base = Path(args.zenoh_config).read_text(encoding="utf-8")
        except OSError as e:
            raise CliError(f"{args.zenoh_config}: cannot read zenoh config: "
                           f"{e.strerror or e}") from e
    try:
        config = ZenohBusConfig.from_swarm(swarm, args.id, base_json5=base,
                                           params=NetworkParams.from_mapping(swarm.network))
    except ValueError as e:
        raise CliError(f"{args.swarm}: {e}") from e
    impairment = _impairment(args.impair)

    def open_bus() -> ZenohBus:
        try:
            bus = ZenohBus(config, stamp_clock=time.time)  # one-hop latency in the summary
        except ZenohOpenError as e:
            raise CliError(str(e)) from e
        if impairment is None:
            return bus
        return ImpairedBus(bus, impairment[0], np.random.default_rng(impairment[1]))

    return open_bus


def _frames(swarm, args):
    from agent.frames import DetectionReplay, FrameSourceError, VideoSource

    if args.detections:
        try:
            return DetectionReplay(args.detections, args.frame_times), None, False
        except FrameSourceError as e:
            raise CliError(str(e)) from e
    from perception.factory import looks_at_roads, make_detector  # the video path only

    named = detector_spec(swarm, args.id, args.swarm)
    spec = args.detector or named or "bundled"
    where = "--detector" if args.detector else f"{args.swarm}: {args.id}'s detector"
    try:
        detect = make_detector(spec, input_size_px=args.detector_input,
                               threads=args.detector_threads).detect
    except (ValueError, OSError) as e:
        raise CliError(f"{where} {spec}: {e}") from e
    try:
        return VideoSource(args.video, frame_times=args.frame_times), detect, looks_at_roads(spec)
    except FrameSourceError as e:
        raise CliError(str(e)) from e


def _pose_log(swarm, args):
    """The ``RecordedPoses`` of ``--pose-log``, read whole before the agent joins the swarm."""
    from agent.flight_logs import FlightLogError, RecordedPoses, read_pose_log

    try:
        return RecordedPoses(read_pose_log(args.pose_log, swarm.origin))
    except FlightLogError as e:
        raise CliError(str(e)) from e


def _telemetry(swarm, args, key_file: str | None):
    """The reader of ``--mavlink`` or ``--pose-log`` (None without either), a recording read
    through and checked."""
    if args.pose_log:
        return _pose_log(swarm, args)
    if not args.mavlink:
        return None
    from agent.mavlink_key import KeyFileError, read_key
    from agent.pose_feed import TelemetryStartError, read_recording
    from agent.telemetry import ReaderParams, TelemetryError, TelemetryReader

    try:
        key = None if key_file is None else read_key(key_file)
        tlog = args.mavlink.lower().endswith(".tlog")
        history = TLOG_HISTORY if tlog else ReaderParams().history_len
        params = ReaderParams(history_len=history, position_source=args.position_source)
        reader = TelemetryReader(args.mavlink, swarm.origin, params=params, signing_key=key)
    except (KeyFileError, TelemetryError, ValueError) as e:
        raise CliError(str(e)) from e
    if tlog:
        try:
            read_recording(reader)  # before the agent joins the swarm
        except TelemetryStartError as e:
            reader.close()
            raise CliError(str(e)) from e
    return reader


def _pose_params(args, settings):
    from agent.pose_feed import PoseFeedParams

    chosen = {"max_pose_age_s": args.max_pose_age, "first_pose_wait_s": args.first_pose_wait}
    for name, value in chosen.items():
        if value is None:
            chosen[name] = getattr(settings, name)
    try:
        return PoseFeedParams(**{k: v for k, v in chosen.items() if v is not None})
    except ValueError as e:
        raise CliError(str(e)) from e


def run(args: argparse.Namespace) -> int:
    from agent.agent_options import AgentOptions
    from agent.agent_process import AgentProcess
    from agent.frames import VideoSource
    from agent.pose_feed import TelemetryStartError

    try:
        swarm = load_swarm_file(args.swarm, footprint_tolerance_m=args.footprint_tolerance)
    except ConfigError as e:
        raise CliError(str(e)) from e
    if args.id not in swarm.agents:
        raise CliError(f"{args.swarm}: no agent {args.id!r} (agents: {sorted(swarm.agents)})")
    settings = telemetry_settings(swarm, args.swarm)
    try:
        options = AgentOptions(
            speed=None if args.video and VideoSource.is_live(args.video) else args.speed,
            start_at_unix_s=args.start_at, start_file=args.start_file,
            telemetry_epoch_s=args.telemetry_epoch or 0.0, max_late_s=args.max_late,
            peer_wait_s=args.peer_wait, drain=not args.no_drain,
            clock_offset_s=args.clock_offset, clock_sync=args.clock_sync,
            join_at_s=args.join_at, stats_every_s=args.stats_every,
            pose=_pose_params(args, settings))
    except ValueError as e:
        raise CliError(str(e)) from e
    bus_factory = _bus_factory(swarm, args)
    frames, detect, roads_only = _frames(swarm, args)
    options = replace(options, roads_only=roads_only)
    telemetry = _telemetry(swarm, args, args.mavlink_key or settings.key_file)
    video_epoch_s = getattr(telemetry, "video_epoch_s", None)
    if args.telemetry_epoch is None and video_epoch_s is not None:
        options = replace(options, telemetry_epoch_s=video_epoch_s)  # a DJI .srt's own clock
    out = Path(args.out or Path("runs") / args.id)
    agent = AgentProcess(swarm, args.id, frames, bus_factory, out_dir=out,
                         state_dir=Path(args.state) if args.state else out / "state",
                         telemetry=telemetry, detect=detect, options=options)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        agent.run(stop)
    except TelemetryStartError as e:
        raise CliError(str(e)) from e
    finally:
        if telemetry is not None:
            telemetry.close()
    return 0
