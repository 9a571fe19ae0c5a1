"""MAVLink 2 signed telemetry: key files, signed and unsigned streams, and a spoofer in another
process that cannot move the pose of an agent that checks signatures."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from agent.mavlink_key import KeyFileError, read_key
from agent.telemetry import TelemetryReader
from handover.camera import Pose
from sim_fleet.drones.telemetry import MavlinkEmitter

ORIGIN = (35.1856, 33.3823, 160.0)
EPOCH_UNIX_S = 1_700_000_000.0
KEY = bytes(range(1, 33))
SPOOF_OFFSET_M = 500.0  # where the spoofer claims the drone is: far off its true pose


def truth(t: float) -> Pose:
    return Pose(100.0 + 0.5 * t, -50.0, 110.0, 0.3)


def series(t1: float = 3.0, rate_hz: float = 20.0):
    times = np.arange(0.0, t1 + 1e-9, 1.0 / rate_hz)
    return times, [truth(float(t)) for t in times]


def emitter(key: bytes | None = KEY) -> MavlinkEmitter:
    return MavlinkEmitter(3, ORIGIN, epoch_unix_s=EPOCH_UNIX_S, boot_time_s=-30.0,
                          rng=np.random.default_rng(5), signing_key=key)


def off_truth_m(sample) -> float:
    want = truth(sample.t - EPOCH_UNIX_S)
    return math.dist((sample.pose.x, sample.pose.y), (want.x, want.y))


@pytest.mark.parametrize("content", [KEY, KEY.hex().encode() + b"\n", b"  " + KEY.hex().upper()
                                     .encode() + b"\r\n"])
def test_a_key_file_is_32_raw_bytes_or_64_hex_characters(tmp_path, content):
    path = tmp_path / "swarm.key"
    path.write_bytes(content)
    assert read_key(path) == KEY


@pytest.mark.parametrize(("content", "why"), [
    (b"", "got 0 bytes"), (KEY[:31], "got 31 bytes"), (KEY.hex()[:-1].encode(), "got 63 bytes"),
    (b"z" * 64, "got 64 bytes"), (KEY + b"\n" + KEY, "got 65 bytes")])
def test_a_bad_key_file_is_named_with_its_size(tmp_path, content, why):
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(KeyFileError, match=rf"^{path}: a MAVLink key file holds 32 raw bytes or "
                                           rf"64 hex characters, {why}$"):
        read_key(path)
    with pytest.raises(KeyFileError, match="cannot read MAVLink key file"):
        read_key(tmp_path / "missing.key")


@pytest.mark.parametrize(("written_with", "read_with", "samples", "unsigned", "bad_signed"), [
    (KEY, KEY, 31, 0, 0),  # signed and checked (LOCAL_POSITION_NED at 10 Hz)
    (KEY, None, 31, 0, 0),  # signed, not checked
    (None, KEY, 0, "all", 0),  # unsigned: every packet dropped
    (bytes(32), KEY, 0, 0, "all"),  # signed with another key
])
def test_a_tlog_is_read_through_the_signature_check(tmp_path, written_with, read_with, samples,
                                                    unsigned, bad_signed):
    path = str(tmp_path / "uav3.tlog")
    packets = emitter(written_with).write_tlog(path, *series())
    with TelemetryReader(path, ORIGIN, signing_key=read_with) as reader:
        got = reader.poll()
        assert len(got) == samples and all(off_truth_m(s) < 0.01 for s in got)
        assert reader.unsigned_packets == (packets if unsigned == "all" else unsigned)
        assert reader.bad_signatures == (packets if bad_signed == "all" else bad_signed)
        assert reader.bad_packets == 0  # refused packets are counted apart, not as garbage


def test_a_replayed_signed_packet_is_refused(tmp_path):
    packets = emitter().packets(*series(1.0))
    with TelemetryReader("udpin:127.0.0.1:0", ORIGIN, signing_key=KEY) as reader:
        url = f"udpout:127.0.0.1:{reader.local_port}"
        emitter().send_packets(url, packets, realtime=False)
        emitter().send_packets(url, packets[:10], realtime=False)  # the same bytes again
        got = []
        deadline = time.monotonic() + 5.0
        while reader.bad_signatures < 10 and time.monotonic() < deadline:
            got += reader.poll(timeout_s=0.05)
        assert reader.bad_signatures == 10 and reader.unsigned_packets == 0
        assert len(got) == 11 and all(off_truth_m(s) < 0.01 for s in got)


SPOOFER = r"""
import os, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

port, count, offset = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
class Last:
    buf = b""
    def write(self, b):
        self.buf = bytes(b)
sink = Last()
mav = mavlink2.MAVLink(sink, srcSystem=3, srcComponent=1)  # the drone's ids, no key
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for k in range(count):
    boot_ms = 33_500 + 15 * k  # just after the true stream's: each looks the newest
    for msg in (mav.attitude_encode(boot_ms, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0),
                mav.local_position_ned_encode(boot_ms, offset, offset, -60.0, 0, 0, 0),
                mav.global_position_int_encode(boot_ms, 351000000, 333000000, 200000, 60000,
                                               0, 0, 0, 9000)):
        mav.send(msg)
        sock.sendto(sink.buf, ("127.0.0.1", port))
    time.sleep(0.01)
print(3 * count)
"""


def spoof_while_signed_stream_runs(signing_key: bytes | None) -> tuple[TelemetryReader, list,
                                                                       int]:
    """The true stream (signed) from a thread and the spoofer's unsigned one from another
    process into one reader, which polls until both are done."""
    packets = emitter().packets(*series(3.0))
    reader = TelemetryReader("udpin:127.0.0.1:0", ORIGIN, signing_key=signing_key)
    url = f"udpout:127.0.0.1:{reader.local_port}"
    sender = threading.Thread(target=emitter().send_packets, args=(url, packets),
                              kwargs={"speed": 2.0}, daemon=True)
    sender.start()
    spoofer = subprocess.Popen([sys.executable, "-c", SPOOFER, str(reader.local_port), "100",
                                str(SPOOF_OFFSET_M)], stdout=subprocess.PIPE, text=True)
    got = []
    while sender.is_alive() or spoofer.poll() is None:
        got += reader.poll(timeout_s=0.02)
    got += reader.poll(timeout_s=0.1)
    sent = int(spoofer.stdout.read())
    reader.close()
    return reader, got, sent


def test_spoofed_unsigned_poses_from_another_process_do_not_move_a_checking_reader():
    reader, got, sent = spoof_while_signed_stream_runs(KEY)
    assert len(got) == 31  # the true stream went on, every one of its 10 Hz positions
    assert max(off_truth_m(s) for s in got) < 0.01  # and only it placed the drone
    assert reader.unsigned_packets == sent == 300
    assert reader.bad_signatures == 0 and reader.bad_packets == 0


def test_without_a_key_the_same_spoofer_moves_the_pose():
    # What the check prevents: the spoofer's datagrams, unchecked, are taken as the drone's.
    reader, got, _ = spoof_while_signed_stream_runs(None)
    assert max(off_truth_m(s) for s in got) > SPOOF_OFFSET_M / 2
    assert reader.unsigned_packets == 0


def swarm_with(tmp_path, telemetry: dict):
    import tomllib
    from pathlib import Path

    from sim_fleet.drones.swarm_layout import toml_text

    root = Path(__file__).resolve().parents[2]
    mapping = tomllib.loads((root / "deploy" / "swarm-3.toml").read_text())
    path = tmp_path / "swarm.toml"
    path.write_text(toml_text({**mapping, "telemetry": telemetry}))
    return path


def test_the_swarm_files_telemetry_table_names_the_key_and_the_bounds(tmp_path):
    from agent.config import ConfigError, load_swarm_file, telemetry_settings

    path = swarm_with(tmp_path, {"key_file": "keys/swarm.key", "max_pose_age_s": 3})
    settings = telemetry_settings(load_swarm_file(path), path)
    assert settings.key_file == str(tmp_path / "keys" / "swarm.key")  # from the file's folder
    assert (settings.max_pose_age_s, settings.first_pose_wait_s) == (3.0, None)
    for table, why in (({"key": "x"}, "unknown key 'key'"),
                       ({"max_pose_age_s": -1}, "max_pose_age_s must be a number >= 0 s, got -1"),
                       ({"key_file": 7}, "key_file must be a path, got 7")):
        where = re.escape(f"{swarm_with(tmp_path, table)}: [telemetry] ")
        with pytest.raises(ConfigError, match=f"^{where}{why}"):
            load_swarm_file(tmp_path / "swarm.toml")


def test_a_bad_key_file_named_by_the_swarm_file_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "swarm.key").write_text("not a key\n")
    path = swarm_with(tmp_path, {"key_file": "swarm.key"})
    (tmp_path / "det").mkdir()
    (tmp_path / "det" / "det.txt").write_text("")
    (tmp_path / "frame_times.csv").write_text("frame,t\n1,0.0\n")
    run = subprocess.run([sys.executable, "-m", "skyrelay.cli", "agent", "--swarm", str(path),
                          "--id", "uav1", "--detections", str(tmp_path / "det" / "det.txt"),
                          "--mavlink", "udpin:127.0.0.1:0"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"skyrelay agent: error: {tmp_path / 'swarm.key'}: a MAVLink key file holds 32 raw "
        "bytes or 64 hex characters, got 10 bytes"]
