"""The appearance-only baseline (``reid``): colour histograms of rendered crops, cosine matched.

No road topology: an entry of drone B (a track starting near an overlap with upstream A) takes
the ID of the most similar A track seen in that overlap within ``TIME_WINDOW_S``, if the
similarity passes ``MIN_SIMILARITY``. This is what a Re-ID handover does without a learnt
embedding; like FastReID or DeepSORT on nadir views it fails when vehicles look alike, which
most do (white, grey and black cars).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import shapely

from handover.camera import CameraSpec, NadirCamera
from handover.records import Assignment
from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.render.frames import NadirRenderer, RenderStyle
from sim_fleet.world import World

CROP_PX = 48  # square crop around the box centre, at the drone's own ground resolution
HIST_BINS = (8, 4, 4)  # hue, saturation, value
TIME_WINDOW_S = 3.0
MIN_SIMILARITY = 0.8
ENTRY_MARGIN_M = 25.0  # as the engine's entry area


def colour_embedding(crop_rgb: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(crop_rgb, cv2.COLOR_RGB2HSV)
    hist = cv2.calcHist([hsv], [0, 1, 2], None, list(HIST_BINS), [0, 180, 0, 256, 0, 256])
    vector = hist.reshape(-1).astype(np.float64)
    return vector / (np.linalg.norm(vector) or 1.0)


class _Cropper:
    def __init__(self, world: World) -> None:
        self._world = world
        self._renderer = NadirRenderer(world.scene, RenderStyle(), rng_seed=world.config.seed)
        self._embedded: dict[tuple[str, int], np.ndarray] = {}  # a track row is often asked again

    def embedding(self, agent: str, tracks: DroneTracks, row: int) -> np.ndarray:
        """Render what drone ``agent`` saw around track row ``row`` and embed it."""
        key = (agent, row)
        if key not in self._embedded:
            self._embedded[key] = self._embed(agent, tracks, row)
        return self._embedded[key]

    def _embed(self, agent: str, tracks: DroneTracks, row: int) -> np.ndarray:
        world = self._world
        frame = int(tracks.frame[row])
        pose = world.poses[agent].pose(frame - 1)
        spec = world.outputs[agent].camera
        gsd = 2.0 * pose.altitude_m * math.tan(math.radians(spec.hfov_deg) / 2.0) / spec.width_px
        hfov = math.degrees(2.0 * math.atan(CROP_PX * gsd / (2.0 * pose.altitude_m)))
        crop_pose = type(pose)(float(tracks.x[row]), float(tracks.y[row]), pose.altitude_m,
                               pose.yaw_rad)
        t = float(world.frame_times[frame - 1])
        vehicles = world.truth.at(t)
        camera = NadirCamera(CameraSpec(CROP_PX, CROP_PX, hfov), crop_pose)
        return colour_embedding(self._renderer.render(camera, vehicles, t))


def run_reid(
    world: World, tracks: dict[str, DroneTracks]
) -> tuple[dict[str, dict[int, str]], dict[str, list[Assignment]]]:
    swarm, cropper = world.swarm, _Cropper(world)
    gids = {a: {int(t): f"{a}-{int(t)}" for t in np.unique(tr.track_id)}
            for a, tr in tracks.items()}
    assignments: dict[str, list[Assignment]] = {a: [] for a in tracks}
    entries = []  # (t, agent, track, upstream, row of first sighting)
    for agent, tr in tracks.items():
        first = {int(t): int(np.flatnonzero(tr.track_id == t)[0]) for t in np.unique(tr.track_id)}
        for edge in swarm.upstream_edges(agent):
            area = edge.polygon.buffer(ENTRY_MARGIN_M)
            for tid, row in first.items():
                if shapely.contains_xy(area, tr.x[row], tr.y[row]):
                    entries.append((float(tr.t[row]), agent, tid, edge, row))
    taken: set[tuple[str, int]] = set()
    for t_entry, agent, tid, edge, row in sorted(entries, key=lambda e: (e[0], e[1], e[2])):
        up = tracks[edge.source]
        near = (np.abs(up.t - t_entry) <= TIME_WINDOW_S) & shapely.contains_xy(
            edge.polygon, up.x, up.y)
        best, best_sim = None, MIN_SIMILARITY
        query = cropper.embedding(agent, tracks[agent], row)
        for up_tid in np.unique(up.track_id[near]):
            if (edge.source, int(up_tid)) in taken:
                continue
            rows = np.flatnonzero(near & (up.track_id == up_tid))
            sim = float(query @ cropper.embedding(edge.source, up, int(rows[len(rows) // 2])))
            if sim > best_sim:
                best, best_sim = int(up_tid), sim
        if best is not None:
            taken.add((edge.source, best))
            gids[agent][tid] = gids[edge.source][best]
            assignments[agent].append(Assignment(tid, gids[agent][tid], t_entry, t_entry,
                                                 edge.source, 1.0 - best_sim))
    for agent, tr in tracks.items():
        handed = {a.local_id for a in assignments[agent]}
        assignments[agent] += [Assignment(tid, g, 0.0, 0.0, None, 0.0)
                               for tid, g in gids[agent].items() if tid not in handed]
    return gids, assignments
