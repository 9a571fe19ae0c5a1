"""The fleet launcher: the simulated world, one real agent process per drone, scored.

    world -> per drone: det/det.txt, frame_times.csv, MAVLink (live UDP or .tlog) of the pose
             it believes (``World.believed_poses``: the true one through its pose errors)
          -> swarm.toml (free loopback endpoints) -> `skyrelay agent` x N over Zenoh
          -> gather tracks and assignments -> the eval harness's metrics + parity

Every agent is started with the same ``--start-file`` and ``--speed``: once all of them are
up and have met their neighbours, the launcher writes the start time (data time 0,
``start_lead_s`` later) there, so a slow start on a loaded machine costs no frame.
Live telemetry is sent by one thread per drone, ``telemetry_lead_s`` ahead of the frames, so
the pose of a frame is there when the frame is. ``parity`` is the share of (drone, local
track) global IDs equal to the in-process run on the same input. What the agents wrote is read
back and compared in ``sim_fleet.fleet.fleet_results``.

Hooks for fault benchmarks: ``FleetConfig.common_args`` / ``agent_args`` add agent command-line
options (all agents / one agent, restarts included); ``connect_via(agent, peer, endpoint)``
makes ``agent`` reach ``peer`` at another endpoint (a proxy in front of the peer's), through a
swarm file of its own that differs only in that endpoint; ``send_signal`` sends a signal without
waiting (SIGSTOP, SIGCONT).

The default pace is 4x real time: neighbours then stay far within the watermark's 5 s of data
time of each other (1.25 s of wall time), which keeps the decentralised run equal to the
in-process one; at much higher speeds the wait bound may be passed on a loaded machine.
"""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Self

from agent.mavlink_key import KeyFileError, read_key
from handover.drain import drain_duration_s
from handover.topology import Swarm, parse_swarm
from sim_fleet.drones.noise import write_drone_output
from sim_fleet.drones.swarm_layout import DEFAULT_FOOTPRINT_TOLERANCE_M, toml_text
from sim_fleet.drones.recording import EPOCH_UNIX_S, drone_frames, telemetry_emitter
from sim_fleet.fleet.progress import FrameProgress
from sim_fleet.fleet.relief_runs import with_reliefs
from sim_fleet.render.video import write_mp4
from sim_fleet.world import World

TELEMETRY_MODES = ("udp", "tlog")
SOURCE_MODES = ("detections", "frames")
EPOCH_TRACK_STRIDE = 1_000_000  # a restarted agent's local track k is scored as epoch * this + k
MANIFEST_NAME = "run.json"  # in the work folder: the world's settings (see run_manifest)
STOP_GRACE_S = 5.0  # after SIGTERM, how long an agent may take to flush and leave
READY_POLL_S = 0.05  # how often the launcher looks for the agents' ready files


@dataclass(frozen=True)
class FleetConfig:
    """speed: data s per wall s. start_lead_s: wall s from the moment every agent is ready
    (up, neighbours met) to data time 0. startup_timeout_s: how long the agents may take to
    get ready. telemetry: "udp" (live, paced) or "tlog". telemetry_lead_s: wall s the live
    telemetry runs ahead of the frames. margin_s: wall s allowed past the expected end before
    agents are stopped. python: the interpreter of the agent processes. mode: what the agents
    get, "detections" (MOT det files of the noise model) or "frames" (an MP4 per drone,
    rendered at render_size, through their detector; detector_threads: ONNX Runtime threads
    per agent, so that N agents share the cores without oversubscribing them). common_args /
    agent_args: extra ``skyrelay agent`` options for every agent / per agent id.
    mavlink_key: a MAVLink 2 signing key file (``agent.mavlink_key``): the simulated drones
    sign their telemetry with it and the agents get it as ``--mavlink-key``.
    telemetry_gaps: per agent, a span of data time ``(from_s, to_s)`` in which its drone's
    live telemetry sends nothing (a fault: telemetry that stops mid-flight).
    reliefs: relief drone -> the station it may take over (docs/relief.md): in the swarm file,
    with the station's pose, detections and telemetry; relief_join_s: the data time each joins
    (``agent --join-at``; a relief without one is started by the caller, ``start_agent``).
    gaps: the stations that may be left empty (the swarm file's ``[swarm] gaps``)."""

    work_dir: Path
    speed: float = 4.0
    start_lead_s: float = 1.0
    startup_timeout_s: float = 60.0
    telemetry: str = "udp"
    telemetry_lead_s: float = 0.5
    margin_s: float = 30.0
    python: str = sys.executable
    env: Mapping[str, str] = field(default_factory=dict)
    mode: str = "detections"
    render_size: tuple[int, int] = (960, 540)
    detector: str = "bundled"
    detector_threads: int = 1
    common_args: tuple[str, ...] = ()
    agent_args: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    mavlink_key: Path | None = None
    telemetry_gaps: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    reliefs: Mapping[str, str] = field(default_factory=dict)
    relief_join_s: Mapping[str, float] = field(default_factory=dict)
    gaps: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0 < self.speed <= 50):
            raise ValueError(f"fleet speed must be in (0, 50], got {self.speed!r}")
        if self.telemetry not in TELEMETRY_MODES:
            raise ValueError(f"fleet telemetry must be one of {TELEMETRY_MODES}, "
                             f"got {self.telemetry!r}")
        for name in ("start_lead_s", "startup_timeout_s", "telemetry_lead_s", "margin_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"fleet {name} must be >= 0 s, got {getattr(self, name)!r}")
        if self.mode not in SOURCE_MODES:
            raise ValueError(f"fleet mode must be one of {SOURCE_MODES}, got {self.mode!r}")
        if not (len(self.render_size) == 2 and all(
                isinstance(v, int) and v >= 32 and v % 2 == 0 for v in self.render_size)):
            raise ValueError(f"fleet render_size must be two even ints >= 32 (MP4), got "
                             f"{self.render_size!r}")
        if isinstance(self.detector_threads, bool) or not (
                isinstance(self.detector_threads, int) and self.detector_threads >= 1):
            raise ValueError(f"fleet detector_threads must be an int >= 1, got "
                             f"{self.detector_threads!r}")
        if self.telemetry_gaps and self.telemetry != "udp":
            raise ValueError("fleet telemetry_gaps need live telemetry (udp)")
        if not all(0 <= a <= b for a, b in self.telemetry_gaps.values()):
            raise ValueError(f"fleet telemetry_gaps must be (from_s, to_s) spans, got "
                             f"{dict(self.telemetry_gaps)!r}")
        if self.telemetry_lead_s > self.start_lead_s:
            raise ValueError(f"fleet telemetry_lead_s ({self.telemetry_lead_s!r}) must not "
                             f"exceed start_lead_s ({self.start_lead_s!r})")


def free_ports(n: int, kind: int = socket.SOCK_STREAM) -> list[int]:
    """``n`` distinct loopback ports free right now (TCP or UDP)."""
    sockets = [socket.socket(socket.AF_INET, kind) for _ in range(n)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


def fleet_swarm_mapping(world: World, endpoints: list[str]) -> dict[str, Any]:
    """The world's swarm as a file mapping, agent ``i`` listening on ``endpoints[i]``."""
    mapping = copy.deepcopy(world.swarm_mapping)
    if handover := world.swarm.handover.to_mapping():
        mapping["handover"] = handover
    if world.swarm.network:
        mapping["network"] = copy.deepcopy(world.swarm.network)
    if world.swarm.telemetry:
        mapping["telemetry"] = copy.deepcopy(world.swarm.telemetry)
    for agent, endpoint in zip(mapping["agents"], endpoints):
        agent["endpoint"] = endpoint
    return mapping


def run_manifest(world: World, config: FleetConfig) -> dict[str, Any]:
    """What re-opens a run folder later (``skyrelay od``, ``render-run``): the world's
    settings, from which ``build_world`` makes the same world again, and the run's pace."""
    c = world.config
    return {"scenario": c.scenario, "duration_s": c.duration_s, "seed": c.seed,
            "drones": c.drones, "overlap_m": c.overlap_m, "misalign_m": c.misalign_m,
            "trajectories": None if c.trajectories is None else str(Path(c.trajectories).resolve()),
            "noise": asdict(c.noise), "pose_error": asdict(c.pose_error),
            "frame_rate_hz": world.frame_rate_hz,
            "agents": sorted(world.swarm.agents), "speed": config.speed,
            "telemetry": config.telemetry, "mode": config.mode,
            **({"detector": config.detector, "render_size": list(config.render_size)}
               if config.mode == "frames" else {})}


def wait_until_ready(runs: Mapping[str, tuple[subprocess.Popen, Path]],
                     timeout_s: float) -> None:
    """Wait until every agent (its process, its ``--out`` folder) has written ``ready``;
    ``RuntimeError`` when one exits first or ``timeout_s`` passes."""
    deadline = time.time() + timeout_s
    waiting = set(runs)
    while waiting:
        for agent in sorted(waiting):
            process, out_dir = runs[agent]
            if (out_dir / "ready").exists():
                waiting.discard(agent)
            elif process.poll() is not None:
                raise RuntimeError(f"agent {agent} exited with {process.returncode} "
                                   f"before it was ready; see {out_dir}")
        if waiting and time.time() > deadline:
            raise RuntimeError(f"agents {sorted(waiting)} not ready after {timeout_s:g} s")
        time.sleep(READY_POLL_S)


def write_start_time(path: Path, start_at: float) -> None:
    """Data time 0 of every agent waiting on ``--start-file path``."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(repr(start_at), encoding="utf-8")
    tmp.replace(path)  # whole, or not at all, for the agents polling it


def footprint_tolerance_m(world: World) -> float:
    return max(DEFAULT_FOOTPRINT_TOLERANCE_M, world.config.misalign_m + 1.0)


def _same_edges(a: Swarm, b: Swarm) -> bool:
    return [(e.source, e.target, e.zones, e.polygon.wkt) for e in a.declared_edges] == [
        (e.source, e.target, e.zones, e.polygon.wkt) for e in b.declared_edges]


@dataclass
class AgentRun:
    """One agent's process and files."""

    agent: str
    out_dir: Path
    source_args: tuple[str, ...]  # --detections FILE, or --video FILE --frame-times CSV ...
    mavlink_in: str
    mavlink_out: str | None
    process: subprocess.Popen | None = None
    starts: int = 0


class Fleet:
    """The files and processes of one fleet run; ``close()`` stops everything it started."""

    def __init__(self, world: World, config: FleetConfig,
                 progress: Callable[[str], None] | None = None) -> None:
        self.world = world
        self.config = config
        self._say = progress or (lambda line: None)
        self.agents = sorted(world.swarm.agents)
        root = Path(config.work_dir)
        root.mkdir(parents=True, exist_ok=True)
        self.root = root
        self.reliefs = dict(config.reliefs)
        endpoints = [f"tcp/127.0.0.1:{p}"
                     for p in free_ports(len(self.agents) + len(self.reliefs))]
        mapping = with_reliefs(fleet_swarm_mapping(world, endpoints), self.reliefs,
                               tuple(config.gaps),
                               dict(zip(self.reliefs, endpoints[len(self.agents):])))
        swarm = parse_swarm(mapping, footprint_tolerance_m=footprint_tolerance_m(world))
        if not _same_edges(swarm, world.swarm):
            raise RuntimeError("the regenerated swarm file differs from the world's swarm")
        self.swarm = swarm
        self.mapping = mapping
        self.swarm_path = root / "swarm.toml"
        self.swarm_path.write_text(toml_text(mapping), encoding="utf-8")
        (root / MANIFEST_NAME).write_text(json.dumps(run_manifest(world, config), indent=1) + "\n",
                                          encoding="utf-8")
        self._connect: dict[str, dict[str, str]] = {}  # agent -> peer -> endpoint (connect_via)
        self._swarm_paths: dict[str, Path] = {}  # the swarm files of those agents
        self.endpoints = dict(zip([*self.agents, *self.reliefs], endpoints))
        try:
            self.signing_key = None if config.mavlink_key is None else read_key(config.mavlink_key)
        except KeyFileError as e:
            raise ValueError(str(e)) from e
        udp_ports = free_ports(len(self.agents) + len(self.reliefs), socket.SOCK_DGRAM)
        self.runs: dict[str, AgentRun] = {}
        for i, agent in enumerate(self.agents):
            drone_dir = write_drone_output(world.outputs[agent], root / "drones")
            if config.telemetry == "tlog":
                tlog = drone_dir / "telemetry.tlog"
                poses = world.believed_poses[agent]
                emitter = telemetry_emitter(world, i, self.signing_key)
                emitter.write_tlog(tlog, poses.t, poses.poses())
                mav_in, mav_out = str(tlog), None
            else:
                port = udp_ports[i]
                mav_in, mav_out = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
            self.runs[agent] = AgentRun(agent, root / "agents" / agent,
                                        self._source(agent, drone_dir), mav_in, mav_out)
        # A relief drone flies its station: the same camera at the same place sees the same.
        for port, (relief, station) in zip(udp_ports[len(self.agents):], self.reliefs.items()):
            mav = ((f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}")
                   if config.telemetry == "udp" else (self.runs[station].mavlink_in, None))
            self.runs[relief] = AgentRun(relief, root / "agents" / relief,
                                         self.runs[station].source_args, *mav)
        self.start_file = root / "start"
        self.start_at: float | None = None
        self._stop = threading.Event()
        self._started = threading.Event()  # set once the start time is written
        self._threads: list[threading.Thread] = []

    def _source(self, agent: str, drone_dir: Path) -> tuple[str, ...]:
        """The agent's frame source arguments; in frames mode its MP4 is rendered here."""
        if self.config.mode == "detections":
            return ("--detections", str(drone_dir / "det" / "det.txt"))
        video = drone_dir / "video.mp4"
        counter = FrameProgress(self._say, f"rendering {agent}'s video",
                                len(self.world.frame_times))

        def frames():
            for image in drone_frames(self.world, agent, self.config.render_size):
                counter.add()
                yield image

        write_mp4(frames(), video, self.world.frame_rate_hz)
        counter.done()
        c = self.config
        # Every frame, however late: a detector that falls behind for a moment (a loaded
        # machine) then costs lag, which the watermarks absorb, not frames, which they cannot.
        return ("--video", str(video), "--frame-times", str(drone_dir / "frame_times.csv"),
                "--detector", c.detector, "--detector-input", str(max(c.render_size)),
                "--detector-threads", str(c.detector_threads), "--max-late", "inf")

    def video(self, agent: str) -> Path:
        """Frames mode: the MP4 the agent reads."""
        return Path(self.runs[agent].source_args[1])

    @property
    def last_data_t(self) -> float:
        return float(self.world.frame_times[-1])

    @property
    def expected_end(self) -> float:
        """Wall time by which every agent should have drained, flushed and left."""
        drain_s = drain_duration_s(self.swarm.handover)
        return self.start_at + (self.last_data_t + drain_s) / self.config.speed + 1.0

    # -- processes ------------------------------------------------------------------------

    def start(self) -> float:
        """Launch every agent, wait until all are ready, then set data time 0
        ``start_lead_s`` ahead and start the telemetry; returns the start time (unix s)."""
        self.start_file.unlink(missing_ok=True)
        # The telemetry is encoded while the agents start: 50 drones' streams encoded after
        # the start time is set would miss their first frames.
        for agent in [*self.agents, *self.reliefs]:
            if self.runs[agent].mavlink_out is not None:
                station = self.reliefs.get(agent, agent)
                thread = threading.Thread(target=self._send_telemetry,
                                          args=(self.agents.index(station), agent, station),
                                          name=f"mavlink-{agent}", daemon=True)
                thread.start()
                self._threads.append(thread)
        for agent in self.agents:
            (self.runs[agent].out_dir / "ready").unlink(missing_ok=True)
            self.start_agent(agent)
        for relief, join_at_s in self.config.relief_join_s.items():  # off the network till then
            self.start_agent(relief, ("--join-at", repr(join_at_s)))
        wait_until_ready({a: (self.runs[a].process, self.runs[a].out_dir) for a in self.agents},
                         self.config.startup_timeout_s)
        self.start_at = time.time() + self.config.start_lead_s
        write_start_time(self.start_file, self.start_at)
        self._started.set()
        return self.start_at

    def connect_via(self, agent: str, peer: str, endpoint: str) -> None:
        """From the next (re)start on, ``agent`` reaches ``peer`` at ``endpoint``."""
        if agent not in self.endpoints or peer not in self.endpoints or agent == peer:
            raise ValueError(f"connect_via: need two agents of {self.agents}, got "
                             f"{agent!r} and {peer!r}")
        self._connect.setdefault(agent, {})[peer] = endpoint
        mapping = {**self.mapping, "agents": [
            {**table, "endpoint": self._connect[agent].get(table["id"], table["endpoint"])}
            for table in self.mapping["agents"]]}
        path = self.root / f"swarm.{agent}.toml"
        path.write_text(toml_text(mapping), encoding="utf-8")
        self._swarm_paths[agent] = path

    def start_agent(self, agent: str, extra_args: tuple[str, ...] = ()) -> subprocess.Popen:
        """Start (or restart) one agent; it waits for the start file, or reads it at once."""
        run = self.runs[agent]
        run.out_dir.mkdir(parents=True, exist_ok=True)
        swarm_path = self._swarm_paths.get(agent, self.swarm_path)
        command = [
            self.config.python, "-m", "skyrelay.cli", "agent", "--swarm", str(swarm_path),
            "--id", agent, *run.source_args, "--mavlink", run.mavlink_in,
            "--telemetry-epoch", repr(EPOCH_UNIX_S), "--speed", repr(self.config.speed),
            "--start-file", str(self.start_file), "--out", str(run.out_dir),
            "--peer-wait", repr(self.config.startup_timeout_s),
            "--footprint-tolerance", repr(footprint_tolerance_m(self.world)),
            *(() if self.config.mavlink_key is None
              else ("--mavlink-key", str(Path(self.config.mavlink_key).resolve()))),
            *self.config.common_args, *self.config.agent_args.get(agent, ()), *extra_args,
        ]
        log = open(run.out_dir / f"agent.{run.starts}.log", "w", encoding="utf-8")  # noqa: SIM115
        env = {**os.environ, **self.config.env}
        run.process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()  # the child has its own descriptor
        run.starts += 1
        return run.process

    def _send_telemetry(self, i: int, agent: str, station: str) -> None:
        """Drone ``i``'s telemetry (of ``station``'s poses) to ``agent``'s port."""
        poses = self.world.believed_poses[station]
        emitter = telemetry_emitter(self.world, i, self.signing_key)
        packets = emitter.packets(poses.t, poses.poses())
        if agent in self.config.telemetry_gaps:
            gap_from, gap_to = self.config.telemetry_gaps[agent]
            packets = [(t, buf) for t, buf in packets if not gap_from <= t < gap_to]
        while not self._started.wait(READY_POLL_S):
            if self._stop.is_set():
                return
        emitter.send_packets(self.runs[agent].mavlink_out, packets, speed=self.config.speed,
                             stop=self._stop, clock=time.time,
                             start_at=self.start_at - self.config.telemetry_lead_s)

    def send_signal(self, agent: str, sig: int) -> None:
        """Send ``sig`` to a running agent and return at once (SIGSTOP, SIGCONT)."""
        process = self.runs[agent].process
        if process is not None and process.poll() is None:
            process.send_signal(sig)

    def kill(self, agent: str, sig: int = signal.SIGKILL) -> None:
        process = self.runs[agent].process
        if process is not None and process.poll() is None:
            process.send_signal(sig)
            process.wait(timeout=STOP_GRACE_S)

    def wait(self, timeout_s: float | None = None) -> dict[str, int | None]:
        """Wait for every agent to exit (by ``expected_end + margin_s`` at the latest, then
        they are stopped; in frames mode agents work off every frame however late, so they
        get the replay's wall time again on top); returns their exit codes."""
        margin = self.config.margin_s
        if self.config.mode == "frames":
            margin += self.last_data_t / self.config.speed
        deadline = (self.expected_end + margin) if timeout_s is None else (
            time.time() + timeout_s)
        for run in self.runs.values():
            if run.process is None:
                continue
            try:
                run.process.wait(timeout=max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                self._terminate(run.process)
        return {a: r.process.returncode if r.process else None for a, r in self.runs.items()}

    def _terminate(self, process: subprocess.Popen) -> None:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def close(self) -> None:
        self._stop.set()
        for run in self.runs.values():
            if run.process is not None:
                self._terminate(run.process)
        for thread in self._threads:
            thread.join(timeout=STOP_GRACE_S)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
