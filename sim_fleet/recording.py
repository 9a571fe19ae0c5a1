"""Write a simulated world to disk: what each drone would have recorded, and the truth.

    <out>/trajectories.csv                 ground-frame truth (skyrelay trajectory CSV)
    <out>/swarm.toml                       the swarm file the agents get (calibrated overlaps)
    <out>/<drone>/det/det.txt, gt/...      MOTChallenge det and gt (sim_fleet.noise)
    <out>/<drone>/telemetry.tlog           MAVLink of the true pose (sim_fleet.telemetry)
    <out>/<drone>/video.mp4                rendered nadir video (optional, slow)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handover.camera import NadirCamera
from sim_fleet.noise import write_drone_output
from sim_fleet.render import NadirRenderer, RenderStyle
from sim_fleet.telemetry import MavlinkEmitter
from sim_fleet.trajectories import write_trajectory_csv
from sim_fleet.video import write_mp4
from sim_fleet.world import FRAME_RATE_HZ, World

EPOCH_UNIX_S = 1_767_225_600.0  # GPS time of data time 0 in the simulated telemetry (2026-01-01)


def telemetry_emitter(world: World, index: int) -> MavlinkEmitter:
    """Drone ``index``'s MAVLink emitter: system id ``index + 1``, seeded noise."""
    return MavlinkEmitter(index + 1, world.swarm.origin, epoch_unix_s=EPOCH_UNIX_S,
                          rng=np.random.default_rng([world.config.seed, index]))


def drone_frames(world: World, agent: str, out_size: tuple[int, int]):
    """The drone's rendered frames, one per frame time, at ``out_size`` (width, height)."""
    renderer = NadirRenderer(world.scene, RenderStyle(), rng_seed=world.config.seed,
                             extra_roads=world.extra_roads)
    spec = world.outputs[agent].camera
    for k, t in enumerate(world.frame_times):
        rows = world.truth[np.abs(world.truth.t - t) < 1e-6]
        yield renderer.render(NadirCamera(spec, world.poses[agent].pose(k)), rows, float(t),
                              out_size)


def record_world(world: World, directory: Path, swarm_toml: str,
                 video_size: tuple[int, int] | None = None) -> list[Path]:
    """Write everything listed in the module docstring; return the files written."""
    directory.mkdir(parents=True, exist_ok=True)
    written = [directory / "trajectories.csv", directory / "swarm.toml"]
    write_trajectory_csv(world.truth, written[0])
    written[1].write_text(swarm_toml)
    for index, (agent, output) in enumerate(sorted(world.outputs.items())):
        drone_dir = write_drone_output(output, directory)
        poses = world.poses[agent]
        tlog = drone_dir / "telemetry.tlog"
        telemetry_emitter(world, index).write_tlog(tlog, poses.t, poses.poses())
        written += [drone_dir / "det" / "det.txt", drone_dir / "gt" / "gt.txt", tlog]
        if video_size is not None:
            video = drone_dir / "video.mp4"
            write_mp4(drone_frames(world, agent, video_size), video, FRAME_RATE_HZ)
            written.append(video)
    return written
