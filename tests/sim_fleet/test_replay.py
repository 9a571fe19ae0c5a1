"""``skyrelay replay``: rendered videos beside flight logs of three formats (DJI .srt, DataFlash
.bin, ULog .ulg) written from the drones' poses, one agent process per drone over Zenoh, and
the run folder read back by ``skyrelay export``."""

from __future__ import annotations

import itertools
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

import pytest
from flight_log_writers import write_dataflash, write_srt, write_ulog

from mcap.reader import make_reader

from handover.geodesy import enu_to_geodetic
from sim_fleet.drones.recording import EPOCH_UNIX_S, drone_frames
from sim_fleet.drones.swarm_layout import toml_text
from sim_fleet.fleet.launcher import fleet_swarm_mapping
from sim_fleet.render.video import write_mp4
from sim_fleet.world import WorldConfig, build_world

ROOT = Path(__file__).resolve().parents[2]
ORIGIN = (35.1856, 33.3823, 160.0)
SURVEY_UTC = 1_780_000_000.25  # not the simulator's epoch: the logs alone set the clock
LATE_FRAMES = {"uav3": 5}  # uav3's camera started 0.5 s after the others
RENDER_SIZE = (960, 540)  # the fleet's frames mode: what the bundled detector is checked at


def pose_records(world, agent: str, origin) -> list[tuple]:
    """The drone's pose as a flight log records it: UTC, lat, lon, height, compass yaw."""
    out = []
    for t, pose in zip(world.frame_times.tolist(), world.poses[agent].poses()):
        lat, lon, _ = enu_to_geodetic(pose.x, pose.y, 0.0, origin)
        out.append((SURVEY_UTC + t, float(lat), float(lon), pose.altitude_m,
                    math.degrees(pose.yaw_rad)))
    return out


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """Three drones' videos and logs, as a survey without an onboard computer leaves them."""
    root = tmp_path_factory.mktemp("survey")
    world = build_world(WorldConfig(scenario="overtaking", duration_s=10.0, seed=3))
    # The drones' own addresses (replay moves them onto loopback) and the survey's origin.
    mapping = fleet_swarm_mapping(world, ["tcp/192.0.2.1:7447"] * len(world.swarm.agents))
    mapping["swarm"]["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN))
    (root / "survey.toml").write_text(toml_text(mapping), encoding="utf-8")
    origin = ORIGIN
    drones = {}
    for agent, (suffix, write) in zip(sorted(world.swarm.agents), [
            (".srt", None), (".bin", write_dataflash), (".ulg", write_ulog)]):
        late = LATE_FRAMES.get(agent, 0)
        video = root / f"{agent}.mp4"
        write_mp4(itertools.islice(drone_frames(world, agent, RENDER_SIZE), late, None), video,
                  world.frame_rate_hz)
        video_start = SURVEY_UTC + float(world.frame_times[late])
        records = pose_records(world, agent, origin)
        log = root / f"{agent}{suffix}"
        if write is None:
            write_srt(log, records[late:], video_start, world.frame_rate_hz)
        else:
            write(log, records)  # the log runs from take-off, before the video
        drones[agent] = (video, log, video_start)
    return root, world, drones


@pytest.mark.slow  # about 90 s on two cores: three videos rendered, then detected
def test_replay_writes_a_run_folder_that_export_reads(survey, tmp_path):
    root, world, drones = survey
    run = tmp_path / "run"
    command = [sys.executable, "-m", "skyrelay.cli", "replay", "--swarm", str(root / "survey.toml"),
               "--out", str(run), "--speed", "0.5",
               "--detector-input", str(max(RENDER_SIZE))]
    for agent, (video, log, video_start) in drones.items():
        command += ["--drone", f"{agent}={video},{log}"]
        if log.suffix != ".srt":  # the .srt says it itself
            command += ["--video-start", f"{agent}={video_start!r}"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr + done.stdout
    manifest = json.loads((run / "run.json").read_text())
    assert manifest["replay"] and manifest["epoch_unix_s"] == pytest.approx(
        SURVEY_UTC + float(world.frame_times[0]))
    handovers = 0
    for agent in drones:
        summary = json.loads((run / "agents" / agent / "summary.json").read_text())
        assert summary["frames"] == len(world.frame_times) - LATE_FRAMES.get(agent, 0), agent
        assert summary["frames_before_telemetry"] == 0 and summary["frames_stale_pose"] == 0
        assert summary["frames_without_pose"] == 0, agent
        handovers += summary["handovers"]
    assert handovers >= 5  # as the fleet's frames mode on this world, from true poses
    exported = subprocess.run([sys.executable, "-m", "skyrelay.cli", "export", str(run),
                               "--out", str(tmp_path / "tracks")],
                              capture_output=True, text=True, timeout=120)
    assert exported.returncode == 0, exported.stderr
    rows, gids = re.match(r"(\d+) rows, (\d+) global IDs", exported.stdout).groups()
    assert int(rows) > 0 and 0 < int(gids)
    mcap = tmp_path / "run.mcap"
    assert subprocess.run([sys.executable, "-m", "skyrelay.cli", "export", str(run), "--mcap",
                           str(mcap)], capture_output=True, timeout=120).returncode == 0
    with open(mcap, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages()]
    assert SURVEY_UTC * 1e9 <= min(times) and max(times) < (SURVEY_UTC + 20) * 1e9  # UTC, ns
    od = subprocess.run([sys.executable, "-m", "skyrelay.cli", "od", str(run)],
                        capture_output=True, text=True, timeout=60)
    assert od.returncode == 2 and "has no ground truth" in od.stderr


def tiny_video(path: Path) -> Path:
    write_mp4((np.zeros((64, 64, 3), np.uint8) for _ in range(5)), path, 10.0)
    return path


def replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skyrelay.cli", "replay", *args],
                          capture_output=True, text=True, timeout=60)


def test_a_log_that_does_not_say_when_its_video_started_needs_video_start(tmp_path):
    swarm = ROOT / "deploy" / "swarm-3.toml"
    video = tiny_video(tmp_path / "v.mp4")
    write_dataflash(tmp_path / "f.bin", [(EPOCH_UNIX_S, *ORIGIN[:2], 100.0, 0.0)] * 1)
    drones = [f"--drone=uav{k}={video},{tmp_path / 'f.bin'}" for k in (1, 2, 3)]
    done = replay("--swarm", str(swarm), "--out", str(tmp_path / "run"), *drones)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"skyrelay replay: error: {tmp_path / 'f.bin'}: the log does not say when uav1's video "
        "started: give --video-start uav1=UNIX_S"]
    done = replay("--swarm", str(swarm), "--out", str(tmp_path / "run"), *drones[:2])
    assert done.returncode == 2 and "missing: ['uav3']" in done.stderr
    assert not (tmp_path / "run").exists()
