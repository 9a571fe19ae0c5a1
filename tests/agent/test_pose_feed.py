"""Telemetry health: a stale pose holds the handover, no pose at the start stops the agent with
one line and exit code 2, and the health goes out on ``<A>/telemetry``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from agent.journal import JOURNAL_FILE
from agent.pose_feed import PoseFeed, PoseFeedParams, PoseState, TelemetryStartError
from agent.telemetry import TelemetryReader
from handover.camera import Pose
from handover.messages import TelemetryHealth
from protocol.zenoh_bus import SwarmListener
from sim_fleet.drones.noise import write_drone_output
from sim_fleet.drones.recording import EPOCH_UNIX_S, telemetry_emitter
from sim_fleet.drones.swarm_layout import toml_text
from sim_fleet.drones.telemetry import MavlinkEmitter, TelemetryRates
from sim_fleet.fleet.launcher import free_ports
from sim_fleet.world import WorldConfig, build_world

ROOT = Path(__file__).resolve().parents[2]
ORIGIN = (35.1856, 33.3823, 160.0)
NOMINAL = Pose(0.0, 0.0, 100.0, 0.0)


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def hover_tlog(path: Path, t1: float, rates: TelemetryRates = TelemetryRates()) -> None:
    times = np.arange(0.0, t1 + 1e-9, 0.1)
    MavlinkEmitter(1, ORIGIN, epoch_unix_s=EPOCH_UNIX_S, rng=np.random.default_rng(0),
                   rates=rates).write_tlog(path, times, [Pose(10.0, 0.0, 100.0, 0.0)] * len(times))


def test_a_pose_older_than_the_bound_is_stale(tmp_path):
    hover_tlog(tmp_path / "t.tlog", 3.0)  # poses for data times 0..3 s only
    clock, lines = FakeClock(), []
    reader = TelemetryReader(str(tmp_path / "t.tlog"), ORIGIN, clock=clock)
    feed = PoseFeed(reader, NOMINAL, telemetry_epoch_s=EPOCH_UNIX_S,
                    params=PoseFeedParams(max_pose_age_s=2.0), clock=clock, log=lines.append)
    feed.check_start()
    states = {}
    for k in range(81):  # frames at 10 Hz over 8 s, 0.1 wall s apart
        t = round(0.1 * k, 1)
        states[t] = feed.pose(t)[0]
        clock.now += 0.1
    assert all(states[t] is PoseState.OK for t in states if t <= 5.0)
    assert all(states[t] is PoseState.STALE for t in states if t > 5.0)
    assert feed.counts["frames_stale_pose"] == 30 and feed.counts["stale_spells"] == 1
    # 3.6..5 s, past the reader's 0.5 s hold of the newest pose: that pose, counted.
    assert feed.counts["frames_without_pose"] == 15
    assert len(lines) == 1 and "telemetry stale at data t=5.10 s" in lines[0]
    [health] = feed.health("uav1", 8.0)
    assert health.stale and health.stale_frames == 30
    assert health.pose_age_s == pytest.approx(5.0)
    assert health.frame_rate_hz == pytest.approx(10.0)
    assert health.rx_age_s == pytest.approx(8.1)  # the recording was read at the start
    assert feed.health("uav1", 8.0) == []  # one per interval
    clock.now += 1.0
    assert len(feed.health("uav1", 9.0)) == 1


def test_a_live_link_without_a_pose_stops_the_agent_after_the_bound():
    clock = FakeClock()
    with TelemetryReader("udpin:127.0.0.1:0", ORIGIN, clock=clock) as reader:
        feed = PoseFeed(reader, NOMINAL, params=PoseFeedParams(pose_wait_s=0.0,
                                                               first_pose_wait_s=10.0),
                        clock=clock, log=print)
        for _ in range(100):  # 10 s of frames with nothing on the link
            assert feed.pose(0.0)[0] is PoseState.BEFORE
            clock.now += 0.1
        clock.now += 0.1
        with pytest.raises(TelemetryStartError,
                           match=r"^udpin:127.0.0.1:0: no valid pose on GPS time within 10 s of "
                                 r"the first frame \(0 messages, 0 pose samples, 0 bad packets\)$"):
            feed.pose(0.0)


def test_without_telemetry_every_frame_has_the_nominal_pose_and_no_health():
    feed = PoseFeed(None, NOMINAL, clock=FakeClock(), log=print)
    assert feed.pose(5.0) == (PoseState.OK, NOMINAL)
    assert feed.health("uav1", 5.0) == []


@pytest.fixture(scope="module")
def world():
    return build_world(WorldConfig(scenario="overtaking", duration_s=10.0))


def swarm_file(tmp_path: Path, extra: dict | None = None) -> Path:
    mapping = tomllib.loads((ROOT / "deploy" / "swarm-3.toml").read_text())
    for agent, port in zip(mapping["agents"], free_ports(3)):
        agent["endpoint"] = f"tcp/127.0.0.1:{port}"
    mapping.update(extra or {})
    path = tmp_path / "swarm.toml"
    path.write_text(toml_text(mapping))
    return path


def agent_command(swarm: Path, det: Path, tlog: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "skyrelay.cli", "agent", "--swarm", str(swarm), "--id", "uav1",
            "--detections", str(det), "--mavlink", str(tlog), "--telemetry-epoch",
            repr(EPOCH_UNIX_S), "--peer-wait", "0.2", "--out", str(out), *extra]


@pytest.mark.parametrize(("content", "why"), [
    (b"\x00garbage" * 300, r"0 messages, 0 pose samples, \d+ bad packets"),
    ("no-system-time", r"\d+ messages, \d+ pose samples, 0 bad packets, no SYSTEM_TIME"),
], ids=["garbage", "no-gps-time"])
def test_a_tlog_without_a_pose_is_one_line_and_exit_2(world, tmp_path, content, why):
    tlog = tmp_path / "t.tlog"
    if content == "no-system-time":
        hover_tlog(tlog, 3.0, TelemetryRates(system_time_hz=0.0))
    else:
        tlog.write_bytes(content)
    det = write_drone_output(world.outputs["uav1"], tmp_path / "drones") / "det" / "det.txt"
    run = subprocess.run(agent_command(swarm_file(tmp_path), det, tlog, tmp_path / "out"),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith(f"skyrelay agent: error: {tlog}: no valid pose on GPS time in "
                               "the whole file (")
    assert re.search(why, lines[0])
    assert not (tmp_path / "out").exists()  # stopped before it joined the swarm


def test_telemetry_that_stops_mid_flight_holds_the_handover_and_says_so(world, tmp_path):
    # uav1's telemetry ends at data time 2 s of 10: from 4 s on (the 2 s bound) its frames are
    # held. Its health on uav1/telemetry, heard by a monitor's listener, says so.
    poses = world.poses["uav1"]
    keep = poses.t <= 2.0
    tlog = tmp_path / "t.tlog"
    telemetry_emitter(world, 0).write_tlog(tlog, poses.t[keep],
                                           [p for p, k in zip(poses.poses(), keep) if k])
    det = write_drone_output(world.outputs["uav1"], tmp_path / "drones") / "det" / "det.txt"
    swarm = swarm_file(tmp_path)
    out, start = tmp_path / "out", tmp_path / "start"
    # Every frame, however late (a loaded machine), so that the counts below are exact.
    process = subprocess.Popen(agent_command(swarm, det, tlog, out, "--speed", "4", "--no-drain",
                                             "--max-late", "inf", "--start-file", str(start)),
                               stderr=subprocess.PIPE, text=True)
    endpoint = tomllib.loads(swarm.read_text())["agents"][0]["endpoint"]
    listener = SwarmListener("corridor3", [endpoint])
    health: list[TelemetryHealth] = []
    try:
        deadline = time.monotonic() + 60.0
        while not (out / "ready").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        start.write_text(repr(time.time() + 0.5))
        while process.poll() is None and time.monotonic() < deadline:
            health += [m for m in listener.poll() if isinstance(m, TelemetryHealth)]
            time.sleep(0.05)
        assert process.wait(timeout=30) == 0
        stderr = process.stderr.read()
    finally:
        listener.close()
        if process.poll() is None:
            process.kill()
            process.wait()
    summary = json.loads((out / "summary.json").read_text())
    frame_times = world.frame_times
    assert summary["frames_stale_pose"] == int(np.sum(frame_times > 4.0 + 1e-9))
    assert summary["frames"] == int(np.sum(frame_times <= 4.0 + 1e-9))
    assert summary["stale_spells"] == 1
    assert "telemetry stale at data t=4.10 s" in stderr
    rows = (out / "tracks.csv").read_text().splitlines()
    header = rows[0].split(",")
    times = [float(r.split(",")[header.index("t")]) for r in rows[1:]]
    assert times and max(times) <= 4.0 + 1e-9  # no position placed with a stale pose
    journal = (out / "state" / JOURNAL_FILE).read_text().splitlines()
    offers = [o for line in journal if (o := json.loads(line).get("offer"))]
    assert offers and max(o["t"] for o in offers) <= 4.0 + 1e-9  # nor offered downstream
    # The listener may join after the first messages; it hears the stale spell (1.5 s wall).
    assert health and all(h.sender == "uav1" and h.stale == (h.t > 4.0) for h in health)
    stale = [h for h in health if h.stale]
    assert stale and all(h.pose_age_s > 2.0 and h.stale_frames > 0 for h in stale)


def test_the_monitor_says_when_a_drones_telemetry_goes_stale_and_comes_back():
    from agent.monitor import Monitor, event_line
    from handover.messages import PeerState

    def health(t: float, stale: bool) -> TelemetryHealth:
        return TelemetryHealth("uav2", t, 3.5 if stale else 0.1, 0.2, 10.0, stale,
                               12 if stale else 0, 0, 4, 0)

    monitor = Monitor()
    monitor.ingest([PeerState("uav2", True)])
    lines = [event_line(e) for e in monitor.ingest([health(1.0, False), health(2.0, True)])]
    assert lines == [None, "t=     2.00  drone uav2 telemetry stale (pose 3.5 s old)"]
    assert "uav2:up,STALE" in monitor.table()
    events = monitor.ingest([health(3.0, True), health(4.0, False)])
    assert [event_line(e) for e in events] == [None, "t=     4.00  drone uav2 telemetry back"]
    assert events[0]["unsigned_packets"] == 4 and events[0]["stale_frames"] == 12
    assert "STALE" not in monitor.table()
