"""``skyrelay render-run``: the operational dashboard of a fleet run, as MP4 and a PNG.

    skyrelay render-run RUN_DIR [--video OUT.mp4] [--snapshot OUT.png] [--at T]
                        [--start S] [--duration S] [--stride K] [--tile 640x360]

The drones' frames are rendered again from the run's world (``run.json``; the renderer of
``sim_fleet.render.frames`` without its sensor noise, which is for detectors, not for people) and
annotated with what the agents wrote (``analysis.dashboard``): their boxes and final global
IDs, speed, heading and status, the overlap polygons, and the trails of the global
trajectories. It writes what it is asked for: ``--video``, ``--snapshot`` or both; with
neither, both, as ``RUN_DIR/dashboard.mp4`` and ``RUN_DIR/dashboard.png``. The video is H.264
(``sim_fleet.render.video.write_h264``, plays in browsers), the whole run at the frame rate;
the snapshot is the frame with the most vehicles in view, or ``--at``.
``skyrelay fleet --video OUT.mp4`` calls the same at the end of the run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agent.command import CliError

NAME = "render-run"
HELP = "the dashboard video and snapshot of a fleet run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, help="a fleet run folder (skyrelay fleet --work)")
    parser.add_argument("--video", type=Path, metavar="OUT.mp4",
                        help="write the video (H.264) here")
    parser.add_argument("--snapshot", type=Path, metavar="OUT.png",
                        help="write the snapshot here (with neither option: both, as "
                        "RUN_DIR/dashboard.mp4 and RUN_DIR/dashboard.png)")
    parser.add_argument("--at", type=float, metavar="T", help="snapshot time (data s)")
    parser.add_argument("--start", type=float, default=0.0, metavar="S",
                        help="first data second of the video (default 0)")
    parser.add_argument("--duration", type=float, metavar="S", help="data seconds of video")
    parser.add_argument("--stride", type=int, default=1, metavar="K",
                        help="every K-th frame (default 1)")
    parser.add_argument("--tile", default="960x240", metavar="WxH",
                        help="pixels per drone: the frame's width, a band around the road")
    parser.add_argument("--columns", type=int, default=1, help="tiles per row (default 1)")


class _Overlay:
    """What the agents wrote, indexed for drawing one frame at a time."""

    def __init__(self, run, trajectories) -> None:
        self.run = run
        self.gids = run.output.all_gids()
        self.handed = {a: {x.local_id: x.t_decided for x in items if x.upstream is not None}
                       for a, items in run.output.all_assignments().items()}
        self.handover_times = np.sort([t for h in self.handed.values() for t in h.values()])
        self.trajectories = trajectories
        self.rows = {}
        for agent, tracks in run.tracks.items():
            order = np.argsort(tracks.frame, kind="stable")
            self.rows[agent] = (tracks, order, tracks.frame[order])

    def boxes(self, agent: str, frame: int, t: float, flash_s: float):
        from analysis.dashboard import VehicleBox
        from handover.geodesy import bearing_deg

        tracks, order, frames = self.rows[agent]
        rows = order[np.searchsorted(frames, frame):np.searchsorted(frames, frame, "right")]
        out = []
        for i in rows.tolist():
            local = int(tracks.track_id[i])
            decided = self.handed[agent].get(local)
            out.append(VehicleBox(
                tuple(tracks.xyxy[i].tolist()), self.gids[agent].get(local), local,
                float(tracks.speed[i]) * 3.6, float(bearing_deg(tracks.heading[i])),
                bool(tracks.moving[i]), decided is not None and 0.0 <= t - decided <= flash_s))
        return out

    def trails(self, t: float, trail_s: float) -> list[tuple[str, np.ndarray]]:
        tr = self.trajectories
        keep = (tr.t <= t + 1e-9) & (tr.t >= t - trail_s)
        gid, xy = tr.gid[keep], np.column_stack([tr.x[keep], tr.y[keep]])
        if len(gid) == 0:
            return []
        starts = np.flatnonzero(np.r_[True, gid[1:] != gid[:-1]])
        return [(str(gid[a]), xy[a:b]) for a, b in zip(starts, np.r_[starts[1:], len(gid)])]


def render_dashboard(run, world, video: Path | None, snapshot: Path | None, *,
                     start_s: float = 0.0, duration_s: float | None = None, stride: int = 1,
                     at_s: float | None = None, style=None, progress=None) -> dict:
    """Write the dashboard video and/or snapshot; returns ``{"frames", "size", ...}``."""
    from sim_fleet.fleet.progress import FrameProgress

    from analysis.dashboard import DashboardStyle, crop_to_road, draw_tile, mosaic, road_band
    from analysis.global_tracks import global_trajectories
    from handover.camera import NadirCamera
    from sim_fleet.render.frames import NadirRenderer, RenderStyle
    from sim_fleet.render.video import write_h264

    style = style or DashboardStyle()
    times = world.frame_times
    end = times[-1] if duration_s is None else start_s + duration_s
    picked = np.flatnonzero((times >= start_s - 1e-9) & (times <= end + 1e-9))[::stride]
    if len(picked) == 0:
        raise CliError(f"no frame between {start_s:g} s and {end:g} s "
                       f"(the run has {times[0]:g} to {times[-1]:g} s)")
    overlay = _Overlay(run, global_trajectories(run.rows(), run.swarm))
    agents = sorted(run.tracks)
    if at_s is not None:
        snap_k = int(np.argmin(np.abs(times - at_s)))
    else:  # the busiest frame of the selection
        counts = sum(np.bincount(overlay.rows[a][2], minlength=len(times) + 1)[picked + 1]
                     for a in agents)
        snap_k = int(picked[int(np.argmax(counts))])
    renderer = NadirRenderer(world.scene, RenderStyle(sensor_noise_dn=0.0),
                             rng_seed=world.config.seed, extra_roads=world.extra_roads)
    polygons = [np.asarray(e.polygon.exterior.coords) for e in run.swarm.edges]
    road = run.swarm.road
    centres = {a: road.to_ground(road.to_road(np.array([p.pose.x, p.pose.y]))[0], 0.0)
               for a, p in run.swarm.agents.items()}
    truth = world.truth
    scenario = run.manifest.get("scenario", "")

    def frame(k: int) -> np.ndarray:
        t = float(times[k])
        lo, hi = np.searchsorted(truth.t, t - 1e-6), np.searchsorted(truth.t, t + 1e-6)
        vehicles = truth[lo:hi]
        trails = overlay.trails(t, style.trail_s)
        tiles, gids = [], set()
        for agent in agents:
            spec = world.outputs[agent].camera
            camera = NadirCamera(spec, world.poses[agent].pose(k))
            size = (style.tile_size[0], 2 * round(style.tile_size[0] * spec.height_px
                                                  / spec.width_px / 2))
            image = renderer.render(camera, vehicles, t, size)
            boxes = overlay.boxes(agent, k + 1, t, style.flash_s)
            gids |= {b.gid for b in boxes if b.gid}
            band = road_band(image.shape[0], camera, centres[agent], style)
            draw_tile(image, camera, agent, boxes, polygons, trails, style, rows=band)
            tiles.append(crop_to_road(image, camera, centres[agent], agent, style))
        handovers = int(np.searchsorted(overlay.handover_times, t, "right"))
        header = (f"skyrelay  {scenario}   t = {t:6.1f} s   {len(gids)} vehicles in view   "
                  f"{handovers} handovers   yellow: overlap polygons")
        return mosaic(tiles, header, style)

    out = {"frames": 0, "snapshot_t": float(times[snap_k])}
    snap = {}

    counter = FrameProgress(progress or (lambda line: None), "drawing the dashboard video",
                            len(picked))

    def frames():
        for k in picked.tolist():
            image = frame(k)
            counter.add()
            if k == snap_k:
                snap["image"] = image
            yield image

    if video is not None:
        video.parent.mkdir(parents=True, exist_ok=True)
        out["frames"] = write_h264(frames(), video, world.frame_rate_hz / stride)
        counter.done()
    if snapshot is not None:
        image = snap.get("image")
        if image is None:
            image = frame(snap_k)
        write_png(image, snapshot)
        out["size"] = (image.shape[1], image.shape[0])
    return out


def write_png(image: np.ndarray, path: Path) -> None:
    """An RGB image as a 256-colour PNG: the rendered ground's texture makes a full-colour
    PNG four times larger, and the dashboard's colours survive an octree palette."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    palette = Image.fromarray(image).quantize(256, method=Image.Quantize.FASTOCTREE,
                                              dither=Image.Dither.NONE)
    try:
        palette.save(path, optimize=True)
    except OSError as e:
        raise CliError(f"cannot write {path}: {e.strerror or e}") from e


def _tile(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--tile must be WxH, e.g. 640x360, got {text!r}") from None
    return w, h


def run(args: argparse.Namespace) -> int:
    from analysis.dashboard import DashboardStyle

    if args.stride < 1:
        raise CliError(f"--stride must be >= 1, got {args.stride}")
    if args.duration is not None and not args.duration > 0:
        raise CliError(f"--duration must be > 0 s, got {args.duration!r}")
    try:
        style = DashboardStyle(tile_size=_tile(args.tile), columns=args.columns)
    except ValueError as e:
        raise CliError(str(e)) from e
    video, snapshot = args.video, args.snapshot
    if video is None and snapshot is None:
        video, snapshot = args.run_dir / "dashboard.mp4", args.run_dir / "dashboard.png"
    render_run_dir(args.run_dir, video, snapshot, start_s=args.start,
                   duration_s=args.duration, stride=args.stride, at_s=args.at, style=style)
    return 0


def render_run_dir(path: Path, video: Path | None, snapshot: Path | None,
                   progress=None, **options) -> dict:
    """Open a run folder, rebuild its world and write its dashboard (``render_dashboard``);
    ``progress(line)`` hears how the drawing goes."""
    from sim_fleet.fleet.run_dir import open_run

    run_dir = open_run(path)
    done = render_dashboard(run_dir, run_dir.build_world(), video, snapshot,
                            progress=progress, **options)
    wrote = []
    if video is not None:
        wrote.append(f"{video}: {done['frames']} frames")
    if snapshot is not None:
        wrote.append(f"{snapshot}: t = {done['snapshot_t']:.1f} s")
    print("dashboard: " + "; ".join(wrote))
    return done
