"""What each simulated drone records: its MAVLink telemetry and its rendered frames."""

from __future__ import annotations

import numpy as np

from handover.camera import NadirCamera
from sim_fleet.render.frames import NadirRenderer, RenderStyle
from sim_fleet.drones.telemetry import MavlinkEmitter
from sim_fleet.world import World

EPOCH_UNIX_S = 1_767_225_600.0  # GPS time of data time 0 in the simulated telemetry (2026-01-01)


def telemetry_emitter(world: World, index: int,
                      signing_key: bytes | None = None) -> MavlinkEmitter:
    """Drone ``index``'s MAVLink emitter: system id ``index + 1``, seeded noise, its packets
    signed with ``signing_key`` when there is one."""
    return MavlinkEmitter(index + 1, world.swarm.origin, epoch_unix_s=EPOCH_UNIX_S,
                          rng=np.random.default_rng([world.config.seed, index]),
                          signing_key=signing_key)


def drone_frames(world: World, agent: str, out_size: tuple[int, int]):
    """The drone's rendered frames, one per frame time, at ``out_size`` (width, height)."""
    renderer = NadirRenderer(world.scene, RenderStyle(), rng_seed=world.config.seed,
                             extra_roads=world.extra_roads)
    spec = world.outputs[agent].camera
    for k, t in enumerate(world.frame_times):
        rows = world.truth.at(t)
        yield renderer.render(NadirCamera(spec, world.poses[agent].pose(k)), rows, float(t),
                              out_size)

