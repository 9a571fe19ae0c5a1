"""Flight-log readers: each format written from known poses gives them back on UTC; logs
without a common clock or a pose say so; the agent takes ``--pose-log``."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from agent.flight_logs import FlightLogError, RecordedPoses, read_pose_log
from agent.pose_feed import PoseFeed, PoseState
from handover.camera import Pose
from handover.geodesy import enu_to_geodetic, geodetic_to_enu
from sim_fleet.drones.swarm_layout import toml_text
from sim_fleet.drones.telemetry import MavlinkEmitter
from flight_log_writers import write_dataflash, write_srt, write_ulog

ROOT = Path(__file__).resolve().parents[2]
ORIGIN = (35.1856, 33.3823, 160.0)
UTC0 = 1_767_225_600.0  # 2026-01-01 00:00:00 UTC
POS_TOL_M = 0.03  # 1e-7 degree (DataFlash, SRT's 7 decimals) is about 1 cm
YAW_TOL_RAD = math.radians(0.06)  # SRT writes gb_yaw with one decimal


def truth(t: float) -> tuple[float, float, float, float]:
    """ENU x, y, height, compass yaw (deg) of a drone flying north-east, its yaw past 180."""
    return 100.0 + 3.0 * t, -50.0 + 2.0 * t, 100.0 + 0.5 * math.sin(t), 170.0 + 4.0 * t


def records(n: int = 50, rate_hz: float = 5.0):
    out = []
    for k in range(n):
        x, y, height, yaw = truth(k / rate_hz)
        lat, lon, _ = enu_to_geodetic(x, y, 0.0, ORIGIN)
        out.append((UTC0 + k / rate_hz, float(lat), float(lon), height, yaw))
    return out


def assert_matches(log, recs) -> None:
    assert len(log.samples) == len(recs)
    for sample, (utc, lat, lon, height, yaw) in zip(log.samples, recs):
        x, y, _ = geodetic_to_enu(lat, lon, 0.0, ORIGIN)
        assert sample.t == pytest.approx(utc, abs=1e-6)
        assert math.dist((sample.pose.x, sample.pose.y), (x, y)) < POS_TOL_M
        assert sample.pose.altitude_m == pytest.approx(height, abs=1e-3)
        assert abs(math.remainder(sample.pose.yaw_rad - math.radians(yaw), 2 * math.pi)) \
            < YAW_TOL_RAD


@pytest.mark.parametrize("suffix", [".bin", ".ulg", ".srt"])
def test_each_format_gives_back_the_poses_written_on_utc(tmp_path, suffix):
    recs, path = records(), tmp_path / f"flight{suffix}"
    if suffix == ".bin":
        write_dataflash(path, recs)
    elif suffix == ".ulg":
        write_ulog(path, recs)
    else:
        write_srt(path, recs, video_start_utc=UTC0 - 2.0, fps=5.0)
    log = read_pose_log(str(path), ORIGIN)
    assert_matches(log, recs)
    assert log.bad_records == 0 and log.rejected_samples == 0
    assert log.video_epoch_s == (pytest.approx(UTC0 - 2.0) if suffix == ".srt" else None)


def test_a_tlog_gives_its_global_positions_on_gps_time(tmp_path):
    times = np.arange(0.0, 10.0, 0.1)
    poses = [Pose(*truth(t)[:3], math.radians(truth(t)[3])) for t in times]
    path = tmp_path / "flight.tlog"
    MavlinkEmitter(1, ORIGIN, epoch_unix_s=UTC0, rng=np.random.default_rng(0)).write_tlog(
        path, times, poses)
    log = read_pose_log(str(path), ORIGIN)
    assert {s.source_msg for s in log.samples} == {"GLOBAL_POSITION_INT"}
    sample = log.samples[len(log.samples) // 2]
    want = Pose(*truth(sample.t - UTC0)[:3], math.radians(truth(sample.t - UTC0)[3]))
    assert math.dist((sample.pose.x, sample.pose.y), (want.x, want.y)) < 0.05
    assert sample.pose.altitude_m == pytest.approx(want.altitude_m, abs=0.01)


def test_dataflash_without_pos_takes_the_gps_fix_above_the_first(tmp_path):
    recs = [(t, lat, lon, height + 2.0 * k, yaw)  # climbing from the first fix
            for k, (t, lat, lon, height, yaw) in enumerate(records())]
    write_dataflash(tmp_path / "gps.bin", recs, with_pos=False)
    log = read_pose_log(str(tmp_path / "gps.bin"), ORIGIN)
    assert {s.source_msg for s in log.samples} == {"GPS"}
    heights = [s.pose.altitude_m for s in log.samples]
    assert heights == pytest.approx([r[3] - recs[0][3] for r in recs[1:]], abs=1e-3)
    assert log.rejected_samples == 1  # the first fix: on the ground, height 0


def test_srt_older_form_and_course_over_ground_without_gimbal_yaw(tmp_path):
    recs = records()
    write_srt(tmp_path / "old.srt", recs, video_start_utc=UTC0, fps=5.0, older=True)
    log = read_pose_log(str(tmp_path / "old.srt"), ORIGIN)
    course = math.atan2(3.0, 2.0)  # flying 3 m/s east, 2 m/s north
    # 0.72 m per block: the course is taken over 3 blocks (2.2 m), the first ones have none
    assert [s.pose.yaw_rad for s in log.samples[:3]] == [0.0, 0.0, 0.0]
    assert all(abs(s.pose.yaw_rad - course) < 0.01 for s in log.samples[3:])
    assert log.samples[3].pose.altitude_m == pytest.approx(recs[3][3], abs=0.06)


def test_srt_blocks_without_a_position_are_counted(tmp_path):
    path = tmp_path / "torn.srt"
    write_srt(path, records(10), video_start_utc=UTC0, fps=5.0)
    text = path.read_text().replace("[latitude:", "[lat_missing:", 3) + "\n\n99\ngarbage\n"
    path.write_text(text)
    log = read_pose_log(str(path), ORIGIN)
    assert (len(log.samples), log.bad_records) == (7, 4)


@pytest.mark.parametrize(("name", "write", "why"), [
    ("no_gps_week.bin", lambda p: write_dataflash(p, records(), with_gps_time=False),
     "no valid pose on a common clock"),
    ("no_utc.ulg", lambda p: write_ulog(p, records(), with_utc=False),
     "no valid pose on a common clock"),
    ("garbage.ulg", lambda p: p.write_bytes(b"\x00not a ulog" * 50), "1 unreadable records"),
    ("empty.srt", lambda p: p.write_text("nothing here\n"), "1 unreadable records"),
    ("flight.csv", lambda p: p.write_text("t,lat\n"), "not a flight log"),
    ("missing.bin", lambda p: None, "no such flight log"),
])
def test_a_log_without_a_usable_pose_names_itself(tmp_path, name, write, why):
    path = tmp_path / name
    write(path)
    with pytest.raises(FlightLogError, match=rf"^{path}: .*{why}"):
        read_pose_log(str(path), ORIGIN)


def test_recorded_poses_feed_the_agent_like_a_read_through_tlog(tmp_path):
    write_ulog(tmp_path / "f.ulg", records())
    reader = RecordedPoses(read_pose_log(str(tmp_path / "f.ulg"), ORIGIN))
    feed = PoseFeed(reader, Pose(0.0, 0.0, 100.0), telemetry_epoch_s=UTC0,
                    clock=lambda: 0.0, log=print)
    feed.check_start()
    assert feed.pose(-1.0)[0] is PoseState.BEFORE
    state, pose = feed.pose(1.1)  # between the records at 1.0 and 1.2 s
    x, y, height, _ = truth(1.1)
    assert state is PoseState.OK
    assert math.dist((pose.x, pose.y), (x, y)) < POS_TOL_M
    assert feed.pose(30.0)[0] is PoseState.STALE  # the log ends at 9.8 s


def test_the_agent_refuses_a_log_without_a_pose_in_one_line(tmp_path):
    swarm = tomllib.loads((ROOT / "deploy" / "swarm-3.toml").read_text())
    (tmp_path / "swarm.toml").write_text(toml_text(swarm))
    (tmp_path / "det").mkdir()
    (tmp_path / "det" / "det.txt").write_text("")
    (tmp_path / "frame_times.csv").write_text("frame,t\n1,0.0\n")
    log = tmp_path / "empty.srt"
    log.write_text("1\n00:00:00,000 --> 00:00:00,033\nno telemetry\n")
    run = subprocess.run([sys.executable, "-m", "skyrelay.cli", "agent", "--swarm",
                          str(tmp_path / "swarm.toml"), "--id", "uav1", "--detections",
                          str(tmp_path / "det" / "det.txt"), "--pose-log", str(log)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"skyrelay agent: error: {log}: no valid pose on a common clock in the whole log "
        "(1 unreadable records, 0 rejected poses)"]
