"""One agent's per-frame cost: tracker, kinematics and handover engine, at 50 to 300 vehicles.

    .venv/bin/python -m bench.agent_step [--frames 150] [--repeats 3]

uav2 of deploy/swarm-3.toml films a synthetic scene at 10 Hz: vehicles in lanes 3.5 m apart
across the whole 4K view (the corridor's four lanes cannot hold 300 cars), driving east
south of the centreline and west north of it, each wrapping round to re-enter the view when
it leaves (a new vehicle for the tracker). Detections are their boxes, exact. Each stage is
timed alone on the previous stage's outputs (``tracker``: ByteTrack as the agent sets it up;
``kinematics``: ground points, speed and heading; ``engine``: ``HandoverEngine.step``), then
the agent's whole frame (``perception.local_stage.LocalStage.step``, which also splits tracks and
reports coasted ones, plus the engine step). Best of ``--repeats`` runs, milliseconds per frame.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agent.config import load_swarm_file
from perception.local_stage import LocalStage
from bench.markdown import markdown_table
from handover.camera import NadirCamera
from handover.engine import HandoverEngine
from handover.records import Observation
from handover.params import HandoverParams
from perception.detections import Detections
from perception.drone_tracker import drone_video_tracker
from perception.kinematics import KinematicsEstimator, box_ground_points

SWARM = load_swarm_file(Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml")
AGENT = "uav2"
FRAME_RATE_HZ = 10.0
CAR_M = (4.5, 1.8)  # length, width
LANE_M = 3.5
VEHICLE_COUNTS = (50, 100, 300)
GOAL_MS_AT_300 = 5.0


def scene(n_vehicles: int, n_frames: int, seed: int = 0) -> list[Detections]:
    """Exact boxes of ``n_vehicles`` driving through the view, one ``Detections`` per frame."""
    spec, pose = SWARM.agents[AGENT].camera, SWARM.agents[AGENT].pose
    camera = NadirCamera(spec, pose)
    ground = camera.footprint()
    (x0, y0), (x1, y1) = ground.min(axis=0), ground.max(axis=0)
    rng = np.random.default_rng(seed)
    lanes = np.arange(y0 + LANE_M, y1 - LANE_M, LANE_M)
    y = rng.choice(lanes, n_vehicles)
    direction = np.where(y < 0, 1.0, -1.0)  # right-hand traffic, as the corridor's zones
    speed = rng.uniform(3.0, 15.0, n_vehicles)
    start = rng.uniform(x0, x1, n_vehicles)
    half = np.array(CAR_M) / 2
    frames = []
    for k in range(n_frames):
        t = k / FRAME_RATE_HZ
        x = x0 + (start - x0 + direction * speed * t) % (x1 - x0)
        centre = np.stack([x, y], axis=1)
        corners = np.vstack([camera.ground_to_pixel(centre - half),
                             camera.ground_to_pixel(centre + half)]).reshape(2, -1, 2)
        xyxy = np.hstack([corners.min(axis=0), corners.max(axis=0)])
        inside = (xyxy[:, 0] >= 0) & (xyxy[:, 2] <= spec.width_px)
        xyxy = xyxy[inside]
        frames.append(Detections(xyxy, np.full(len(xyxy), 0.9), np.zeros(len(xyxy), np.int64)))
    return frames


def best_ms(run: Callable[[], float], repeats: int) -> float:
    return min(run() for _ in range(repeats)) * 1e3


def per_frame_s(frames: list, step: Callable[[int, object], object]) -> float:
    start = time.perf_counter()
    for k, frame in enumerate(frames):
        step(k, frame)
    return (time.perf_counter() - start) / len(frames)


def stage_times(n_vehicles: int, n_frames: int, repeats: int) -> dict[str, float]:
    frames = scene(n_vehicles, n_frames)
    spec, pose = SWARM.agents[AGENT].camera, SWARM.agents[AGENT].pose
    camera = NadirCamera(spec, pose)
    params = HandoverParams()
    times = [k / FRAME_RATE_HZ for k in range(n_frames)]

    # Each stage's inputs, from one untimed pass of the stages before it.
    tracker = drone_video_tracker(FRAME_RATE_HZ)
    tracks = [tracker.update(f) for f in frames]
    stage = LocalStage(spec, FRAME_RATE_HZ, split_tracks=params.continues_tracks)
    observations: list[list[Observation]] = [
        stage.step(t, f, pose).observations for t, f in zip(times, frames)]

    def tracker_run() -> float:
        fresh = drone_video_tracker(FRAME_RATE_HZ)
        return per_frame_s(frames, lambda k, f: fresh.update(f))

    def kinematics_run() -> float:
        fresh = KinematicsEstimator()
        return per_frame_s(tracks, lambda k, tr: (
            fresh.update(times[k], tr.track_id, box_ground_points(tr.xyxy, camera))))

    def engine_run() -> float:
        engine = HandoverEngine(AGENT, SWARM, params)
        return per_frame_s(observations, lambda k, obs: engine.step(obs, [], times[k]))

    def agent_run() -> float:
        stage = LocalStage(spec, FRAME_RATE_HZ, split_tracks=params.continues_tracks)
        engine = HandoverEngine(AGENT, SWARM, params)

        def frame(k: int, detections: Detections) -> None:
            local = stage.step(times[k], detections, pose)
            engine.step(local.observations, [], times[k])

        return per_frame_s(frames, frame)

    return {
        "detections": float(np.mean([len(f) for f in frames])),
        "tracker": best_ms(tracker_run, repeats),
        "kinematics": best_ms(kinematics_run, repeats),
        "engine": best_ms(engine_run, repeats),
        "agent frame": best_ms(agent_run, repeats),
    }


def main(n_frames: int, repeats: int) -> None:
    header = ["vehicles", "boxes/frame", "tracker ms", "kinematics ms", "engine ms",
              "agent frame ms"]
    rows = [header]
    for n in VEHICLE_COUNTS:
        r = stage_times(n, n_frames, repeats)
        rows.append([str(n), f"{r['detections']:.0f}"] + [
            f"{r[k]:.2f}" for k in ("tracker", "kinematics", "engine", "agent frame")])
        print(f"{n} vehicles: agent frame {r['agent frame']:.2f} ms", flush=True)
    print(f"\nms per frame, best of {repeats} runs of {n_frames} frames "
          f"(goal: <= {GOAL_MS_AT_300:g} ms per frame at 300)\n")
    print(markdown_table(rows))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames per run (10 Hz)")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    main(args.frames, args.repeats)
