"""The bundled detector on the whole frame against the roads only (``view=roads``): ms per
frame, the share of pixels looked at, and the recall of the rendered vehicles either way.

    .venv/bin/python -m bench.road_regions [--scenarios free-flow,merge,intersection]
        [--frames 10] [--threads 2] [--repeats 3]

Each scenario's drones film ``--frames`` frames of 1280x720 (every tenth of a 10 Hz run, so
the traffic differs), each run at its GSD as frames mode does; the regions come from each
drone's believed pose (default pose errors), as an agent's from its telemetry. The two ways
alternate repeat by repeat, so load from elsewhere falls on both. Recall: a vehicle at least
half visible whose box centre some detection's box holds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from perception.factory import make_detector
from perception.road_regions import covered_share
from sim_fleet.drones.recording import drone_frames
from sim_fleet.render.frame_detections import camera_gsds, frame_regions
from sim_fleet.world import WorldConfig, build_world

SIZE = (1280, 720)
EVERY = 10  # frames between two timed ones


def _found(truth, detections) -> int:
    centres = truth[:, :2] + truth[:, 2:] / 2
    boxes = detections.xyxy
    return int(sum(np.any((boxes[:, 0] <= cx) & (cx <= boxes[:, 2]) & (boxes[:, 1] <= cy)
                          & (cy <= boxes[:, 3])) for cx, cy in centres))


def scenario(name: str, n_frames: int, threads: int, repeats: int) -> dict:
    world = build_world(WorldConfig(scenario=name, duration_s=n_frames * EVERY / 10.0, seed=7))
    cases = []  # (frame, its GSD, its road regions, its vehicles' boxes in frame pixels)
    for agent in sorted(world.outputs):
        camera, gt = world.outputs[agent].camera, world.outputs[agent].gt
        scale = camera.scale_from(*SIZE)
        gsds = camera_gsds(world, agent)
        roads = frame_regions(world, agent, SIZE, roads_only=True)
        for k, frame in enumerate(drone_frames(world, agent, SIZE)):
            if k % EVERY:
                continue
            rows = gt.select((gt.frame == k + 1) & (gt.visibility >= 0.5))
            truth = np.column_stack([rows.x, rows.y, rows.w, rows.h]) / scale
            cases.append((frame, gsds[k] * scale, roads[k], truth))
    detector = make_detector("bundled", threads=threads)
    ways = {"frame": lambda case: None, "roads": lambda case: case[2]}
    found = {way: sum(_found(case[3], detector.detect(case[0], gsd_m_per_px=case[1],
                                                        regions=regions(case)))
                      for case in cases) for way, regions in ways.items()}
    ms = {way: float("inf") for way in ways}
    for _ in range(repeats):
        for way, regions in ways.items():
            start = time.perf_counter()
            for case in cases:
                detector.detect(case[0], gsd_m_per_px=case[1], regions=regions(case))
            ms[way] = min(ms[way], 1e3 * (time.perf_counter() - start) / len(cases))
    vehicles = sum(len(case[3]) for case in cases)
    share = float(np.mean([covered_share(case[2], SIZE) for case in cases]))
    return {"ms": ms, "recall": {w: found[w] / max(vehicles, 1) for w in found},
            "vehicles": vehicles, "share": share}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="free-flow,merge,intersection")
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"bundled model, {args.threads} threads, {SIZE[0]}x{SIZE[1]} frames at their GSD, "
          f"{args.frames} frames a drone, best of {args.repeats}")
    print("| scenario | vehicles | pixels looked at | whole frame ms | roads ms | speed-up "
          "| recall whole / roads |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in args.scenarios.split(","):
        r = scenario(name, args.frames, args.threads, args.repeats)
        ms = r["ms"]
        print(f"| {name} | {r['vehicles']} | {100 * r['share']:.0f} % | {ms['frame']:.1f} | "
              f"{ms['roads']:.1f} | {ms['frame'] / ms['roads']:.2f}x | "
              f"{r['recall']['frame']:.3f} / {r['recall']['roads']:.3f} |")


if __name__ == "__main__":
    main()
