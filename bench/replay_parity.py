"""Does a survey replayed from DJI .srt, DataFlash .bin and ULog .ulg logs give the global IDs
that the same videos give from MAVLink .tlogs (the telemetry path the fleet already used)?

    .venv/bin/python -m bench.replay_parity [--duration 10] [--seed 3] [--speed 0.5]

Renders the simulated world's videos once (960x540), writes each drone's poses as a .tlog (the
simulator's emitter) and as the other formats (uav1 .srt, uav2 .bin, uav3 .ulg, round-robin
beyond), runs ``skyrelay replay`` on each set and compares the global ID of every (drone,
local track): parity is the share that are equal.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.markdown import markdown_table
from handover.geodesy import enu_to_geodetic
from sim_fleet.drones.recording import drone_frames
from sim_fleet.drones.swarm_layout import toml_text
from sim_fleet.drones.telemetry import MavlinkEmitter
from sim_fleet.fleet.fleet_results import read_output
from sim_fleet.fleet.launcher import fleet_swarm_mapping
from sim_fleet.render.video import write_mp4
from sim_fleet.world import WorldConfig, build_world
from tests.flight_log_writers import write_dataflash, write_srt, write_ulog

ORIGIN = (35.1856, 33.3823, 160.0)
SURVEY_UTC = 1_780_000_000.25
RENDER_SIZE = (960, 540)


def write_logs(world, folder: Path) -> dict[str, tuple[Path, Path]]:
    """Per drone: (its .tlog, its log of another format)."""
    out = {}
    writers = [".srt", ".bin", ".ulg"]
    for i, agent in enumerate(sorted(world.swarm.agents)):
        track = world.poses[agent]
        poses = track.poses()
        tlog = folder / f"{agent}.tlog"
        MavlinkEmitter(i + 1, ORIGIN, epoch_unix_s=SURVEY_UTC,
                       rng=np.random.default_rng([world.config.seed, i])).write_tlog(
            tlog, world.frame_times, poses)
        records = []
        for t, pose in zip(world.frame_times.tolist(), poses):
            lat, lon, _ = enu_to_geodetic(pose.x, pose.y, 0.0, ORIGIN)
            records.append((SURVEY_UTC + t, float(lat), float(lon), pose.altitude_m,
                            math.degrees(pose.yaw_rad)))
        suffix = writers[i % len(writers)]
        other = folder / f"{agent}{suffix}"
        if suffix == ".srt":
            write_srt(other, records, SURVEY_UTC + float(world.frame_times[0]),
                      world.frame_rate_hz)
        else:
            (write_dataflash if suffix == ".bin" else write_ulog)(other, records)
        out[agent] = (tlog, other)
    return out


def replay(folder: Path, name: str, videos, logs, video_start: float, speed: float) -> dict:
    run = folder / name
    command = [sys.executable, "-m", "skyrelay.cli", "replay", "--swarm",
               str(folder / "survey.toml"), "--out", str(run), "--speed", repr(speed),
               "--detector-input", str(max(RENDER_SIZE))]
    for agent, log in logs.items():
        command += ["--drone", f"{agent}={videos[agent]},{log}"]
        if log.suffix != ".srt":
            command += ["--video-start", f"{agent}={video_start!r}"]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return read_output({a: run / "agents" / a for a in logs}).all_gids()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--scenario", default="overtaking")
    parser.add_argument("--speed", type=float, default=0.5)
    args = parser.parse_args()
    world = build_world(WorldConfig(scenario=args.scenario, duration_s=args.duration,
                                    seed=args.seed))
    with tempfile.TemporaryDirectory(prefix="skyrelay-replay-") as tmp:
        folder = Path(tmp)
        mapping = fleet_swarm_mapping(world, ["tcp/192.0.2.1:7447"] * len(world.swarm.agents))
        mapping["swarm"]["origin"] = dict(zip(("lat", "lon", "alt"), ORIGIN))
        (folder / "survey.toml").write_text(toml_text(mapping), encoding="utf-8")
        videos = {}
        for agent in sorted(world.swarm.agents):
            videos[agent] = folder / f"{agent}.mp4"
            write_mp4(drone_frames(world, agent, RENDER_SIZE), videos[agent],
                      world.frame_rate_hz)
        logs = write_logs(world, folder)
        start = SURVEY_UTC + float(world.frame_times[0])
        base = replay(folder, "tlog", videos, {a: p[0] for a, p in logs.items()}, start,
                      args.speed)
        other = replay(folder, "formats", videos, {a: p[1] for a, p in logs.items()}, start,
                       args.speed)
    keys = {(a, t) for a, ids in base.items() for t in ids} | {
        (a, t) for a, ids in other.items() for t in ids}
    same = sum(base.get(a, {}).get(t) == other.get(a, {}).get(t) for a, t in keys)
    rows = [["logs", "local tracks", "global IDs"]] + [
        [name, str(sum(len(ids) for ids in gids.values())),
         str(len({g for ids in gids.values() for g in ids.values()}))]
        for name, gids in (("MAVLink .tlog", base),
                           ("DJI .srt / DataFlash .bin / ULog .ulg", other))]
    print(markdown_table(rows, label_column=True))
    print(f"\nparity: {same}/{len(keys)} (drone, local track) global IDs equal "
          f"({100.0 * same / max(1, len(keys)):.1f} %)")


if __name__ == "__main__":
    main()
