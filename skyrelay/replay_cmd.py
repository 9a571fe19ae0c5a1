"""``skyrelay replay``: a recorded survey's videos and flight logs through the swarm's agents.

    skyrelay replay --swarm survey.toml --out runs/survey \\
        --drone uav1=uav1.mp4,uav1.SRT --drone uav2=uav2.mp4,uav2.bin \\
        --video-start uav2=1767225601.25

One video and one flight log per drone of the swarm file (``agent.flight_logs``: .tlog, .bin,
.ulg, .srt). Each video's start on the logs' common clock comes from ``--video-start
ID=UNIX_S``, else from the log where it says it (a DJI .srt: its clock at video time 0); a
log that does not (.tlog, .bin, .ulg) needs ``--video-start``. Data time 0 is the earliest
video start: frame k of a video that started ``d`` s later is at data time ``d + k / fps``,
and its pose is the log's at ``start + k / fps`` (``--telemetry-epoch``).

The agents run as the fleet runs them, one ``skyrelay agent`` process each, over Zenoh on
loopback (the swarm file's endpoints moved onto free local ports), started together and paced
at ``--speed``, every frame detected however late. The run folder is the fleet's
(``sim_fleet.fleet.run_dir``): ``run.json`` (``"replay": true``, the drones' inputs and
``epoch_unix_s``: UTC of data time 0), ``swarm.toml``, ``agents/<id>/``; ``skyrelay export``
reads it. A recorded survey has no ground truth, so ``od`` and ``render-run`` say they need a
simulated run.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from agent.command import CliError

NAME = "replay"
HELP = "run the swarm's agents on a recorded survey's videos and flight logs"
START_LEAD_S = 1.0  # wall s from every agent ready to data time 0
MARGIN_S = 30.0  # wall s past the expected end before the agents are stopped


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True, type=Path, help="the survey's swarm file")
    parser.add_argument("--drone", action="append", required=True, metavar="ID=VIDEO,LOG",
                        help="one drone's video file and flight log (one per agent)")
    parser.add_argument("--video-start", action="append", default=[], metavar="ID=UNIX_S",
                        help="UTC (unix s) of the first frame of ID's video (needed unless "
                        "its log is a DJI .srt)")
    parser.add_argument("--out", required=True, type=Path, help="the run folder to write")
    parser.add_argument("--overwrite", action="store_true",
                        help="--out may hold an earlier run: its files are removed first")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="data seconds per wall second (default 1)")
    parser.add_argument("--detector", help="detector of every agent (default: each agent's "
                        "`detector` in the swarm file, else bundled)")
    parser.add_argument("--detector-input", type=int, default=1280, metavar="PX",
                        help="the detector's input long side (default 1280)")
    parser.add_argument("--detector-threads", type=int, default=1, metavar="N",
                        help="ONNX Runtime threads per agent (default 1)")
    parser.add_argument("--startup-timeout", type=float, default=60.0, metavar="S",
                        help="seconds the agents may take to start and meet (default 60)")


@dataclass(frozen=True)
class DroneInput:
    agent: str
    video: Path
    pose_log: Path
    video_start_unix_s: float
    frames: int
    frame_rate_hz: float


def _pairs(values: list[str], option: str) -> dict[str, str]:
    out = {}
    for value in values:
        agent, sep, rest = value.partition("=")
        if not sep or not agent.strip() or not rest.strip():
            raise CliError(f"{option} {value!r}: expected ID=...")
        if agent in out:
            raise CliError(f"{option} {value!r}: {agent} given twice")
        out[agent.strip()] = rest.strip()
    return out


def _video_frames(video: Path) -> tuple[int, float]:
    """(frame count, frame rate) of a video file, from its container."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise CliError(f"{video}: cannot open video")
        count, fps = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0), float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    if count <= 0 or not (math.isfinite(fps) and fps > 0):
        raise CliError(f"{video}: the video does not say its frame count and rate "
                       f"({count} frames, {fps:g} fps)")
    return count, fps


def drone_inputs(swarm, args) -> dict[str, DroneInput]:
    """Every agent's video and log, its video start on the logs' clock; ``CliError``."""
    from agent.flight_logs import FlightLogError, read_pose_log

    drones = _pairs(args.drone, "--drone")
    starts = _pairs(args.video_start, "--video-start")
    missing, unknown = set(swarm.agents) - set(drones), set(drones) - set(swarm.agents)
    if unknown or missing:
        raise CliError(f"{args.swarm}: --drone must name each agent once (agents: "
                       f"{sorted(swarm.agents)}; unknown: {sorted(unknown)}, missing: "
                       f"{sorted(missing)})")
    for agent in set(starts) - set(drones):
        raise CliError(f"--video-start {agent}: no such --drone")
    out = {}
    for agent, spec in sorted(drones.items()):
        video, sep, log_path = spec.partition(",")
        if not sep:
            raise CliError(f"--drone {agent}={spec}: expected ID=VIDEO,LOG")
        frames, fps = _video_frames(Path(video))
        try:
            log = read_pose_log(log_path, swarm.origin)
        except FlightLogError as e:
            raise CliError(str(e)) from e
        if agent in starts:
            try:
                start = float(starts[agent])
            except ValueError:
                start = math.nan
            if not math.isfinite(start):
                raise CliError(f"--video-start {agent}={starts[agent]}: not a unix time (s)")
        elif log.video_epoch_s is not None:
            start = log.video_epoch_s
        else:
            raise CliError(f"{log_path}: the log does not say when {agent}'s video started: "
                           f"give --video-start {agent}=UNIX_S")
        out[agent] = DroneInput(agent, Path(video), Path(log_path), start, frames, fps)
    return out


def _loopback_swarm(path: Path, agents: list[str]) -> str:
    """The swarm file's text with every agent on a free local port (the run's Zenoh)."""
    from sim_fleet.drones.swarm_layout import toml_text
    from sim_fleet.fleet.launcher import free_ports

    mapping = tomllib.loads(path.read_text(encoding="utf-8"))
    ports = dict(zip(agents, free_ports(len(agents))))
    for table in mapping["agents"]:
        table["endpoint"] = f"tcp/127.0.0.1:{ports[table['id']]}"
    return toml_text(mapping)


def _agent_command(args, run: Path, drone: DroneInput, epoch: float) -> list[str]:
    folder = run / "drones" / drone.agent
    folder.mkdir(parents=True, exist_ok=True)
    offset = drone.video_start_unix_s - epoch
    times = folder / "frame_times.csv"
    times.write_text("frame,t\n" + "".join(f"{k + 1},{offset + k / drone.frame_rate_hz!r}\n"
                                           for k in range(drone.frames)), encoding="utf-8")
    return [sys.executable, "-m", "skyrelay.cli", "agent", "--swarm", str(run / "swarm.toml"),
            "--id", drone.agent, "--video", str(drone.video), "--frame-times", str(times),
            "--pose-log", str(drone.pose_log), "--telemetry-epoch", repr(epoch),
            "--speed", repr(args.speed), "--max-late", "inf",
            "--start-file", str(run / "start"), "--out", str(run / "agents" / drone.agent),
            "--peer-wait", repr(args.startup_timeout),
            "--detector-input", str(args.detector_input),
            "--detector-threads", str(args.detector_threads),
            *(("--detector", args.detector) if args.detector else ())]


def _claim(out: Path, overwrite: bool) -> None:
    from sim_fleet.fleet.run_dir import claim_run_folder

    try:
        claim_run_folder(out, overwrite, "--out")
    except ValueError as e:
        raise CliError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)


def run(args: argparse.Namespace) -> int:
    from agent.config import ConfigError, load_swarm_file
    from handover.drain import drain_duration_s
    from sim_fleet.fleet.launcher import wait_until_ready, write_start_time

    if not (math.isfinite(args.speed) and 0 < args.speed <= 50):
        raise CliError(f"--speed {args.speed:g}: must be in (0, 50]")
    try:
        swarm = load_swarm_file(args.swarm)
    except ConfigError as e:
        raise CliError(str(e)) from e
    drones = drone_inputs(swarm, args)
    _claim(args.out, args.overwrite)
    epoch = min(d.video_start_unix_s for d in drones.values())
    agents = sorted(drones)
    (args.out / "swarm.toml").write_text(_loopback_swarm(args.swarm, agents), encoding="utf-8")
    manifest = {"replay": True, "agents": agents, "epoch_unix_s": epoch, "speed": args.speed,
                "drones": {a: {"video": str(d.video.resolve()),
                               "pose_log": str(d.pose_log.resolve()),
                               "video_start_unix_s": d.video_start_unix_s, "frames": d.frames,
                               "frame_rate_hz": d.frame_rate_hz} for a, d in drones.items()}}
    (args.out / "run.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    processes = {}
    try:
        for agent in agents:
            out_dir = args.out / "agents" / agent
            out_dir.mkdir(parents=True, exist_ok=True)
            with open(out_dir / "agent.0.log", "w", encoding="utf-8") as log:
                processes[agent] = subprocess.Popen(
                    _agent_command(args, args.out, drones[agent], epoch), stdout=log,
                    stderr=subprocess.STDOUT)
        try:
            wait_until_ready({a: (p, args.out / "agents" / a) for a, p in processes.items()},
                             args.startup_timeout)
        except RuntimeError as e:
            raise CliError(str(e)) from e
        write_start_time(args.out / "start", time.time() + START_LEAD_S)
        last_t = max(d.video_start_unix_s - epoch + (d.frames - 1) / d.frame_rate_hz
                     for d in drones.values())
        # Every frame is detected however late: the replay's wall time again on top.
        deadline = (time.time() + START_LEAD_S + MARGIN_S
                    + (2.0 * last_t + drain_duration_s(swarm.handover)) / args.speed)
        for agent, process in processes.items():
            try:
                process.wait(timeout=max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                raise CliError(f"agent {agent} still running at the deadline; see "
                               f"{args.out / 'agents' / agent / 'agent.0.log'}") from None
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.terminate()
                process.wait()
    failed = {a: p.returncode for a, p in processes.items() if p.returncode != 0}
    if failed:
        raise CliError(f"agents exited with {failed}; see {args.out}/agents/<id>/agent.0.log")
    for agent in agents:
        summary = json.loads((args.out / "agents" / agent / "summary.json").read_text())
        print(f"{agent}: {summary.get('frames')} frames, "
              f"{summary.get('frames_before_telemetry', 0)} before its log, "
              f"{summary.get('frames_stale_pose', 0)} past it")
    print(f"run folder {args.out}: skyrelay export {args.out} --out PREFIX")
    return 0
