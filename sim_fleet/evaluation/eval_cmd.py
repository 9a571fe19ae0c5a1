"""``skyrelay eval``: one scenario (or a trajectory file), every method, one table."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from agent.command import CliError

SCENARIOS = ("free-flow", "congestion", "overtaking", "merge", "intersection", "roundabout",
             "arterial")
METHOD_CHOICES = ("none", "fifo", "paper", "reid", "skyrelay", "all")
MODES = ("detections", "frames")
DETECTION_SOURCES = ("noise", "ideal")


def frame_size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    if not (sep and width.isdigit() and height.isdigit() and int(width) >= 32
            and int(height) >= 32):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels (>= 32), got {text!r}")
    return int(width), int(height)


def _workers(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return int(text)


def add_pose_error_arguments(parser: argparse.ArgumentParser) -> None:
    """``--pose-error`` and ``--gnss``, shared by ``eval`` and ``fleet``."""
    parser.add_argument("--pose-error", default="standard", metavar="SPEC",
                        help="the drones' pose and timing errors: standard (default), none, or "
                        "a factor on the standard sizes, then any ,NAME=VALUE overrides "
                        "(docs/poses.md)")
    parser.add_argument("--gnss", default="standard", metavar="RECEIVER",
                        help="GNSS receiver: standard (about 1.5 m, default) or rtk (about 2 cm)")


def pose_error(args: argparse.Namespace):
    """The ``PoseErrorParams`` of ``--pose-error`` and ``--gnss``; a bad value stops the
    command with one line."""
    from sim_fleet.drones.pose_error import parse_pose_error

    try:
        return parse_pose_error(args.pose_error, args.gnss)
    except ValueError as error:
        raise CliError(str(error)) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=SCENARIOS, default="free-flow")
    parser.add_argument("--trajectories", type=Path, metavar="FILE.csv",
                        help="real trajectories (skyrelay trajectory CSV) instead of SUMO")
    parser.add_argument("--roads", type=Path, metavar="MAP",
                        help="with --trajectories: their road map (SUMO .net.xml or "
                        "OpenStreetMap .osm) instead of roads fitted to the traffic")
    parser.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--drones", type=int, default=None,
                        help="default: 3 along a corridor, 4 (a 2x2 grid) over traffic of "
                        "any other shape")
    parser.add_argument("--overlap", type=float, default=None,
                        help="footprint overlap, m (default: 50 along a corridor, 30 in a grid)")
    parser.add_argument("--misalign", type=float, default=0.0,
                        help="shift the calibrated overlap polygons by this many metres")
    add_pose_error_arguments(parser)
    parser.add_argument("--method", choices=METHOD_CHOICES, default="all")
    parser.add_argument("--mode", choices=MODES, default="detections",
                        help="detections: the noise model's boxes; frames: rendered frames "
                        "through --detector (slow: one detector run per frame and drone)")
    parser.add_argument("--detections", choices=DETECTION_SOURCES, default="noise",
                        help="detections mode: noise (the noise model: misses, jitter, false "
                        "positives, trees) or ideal (the paper's conditions: every vehicle in "
                        "view once, its exact box, no false positives; poses are exact either "
                        "way)")
    parser.add_argument("--detector", default="bundled",
                        help="frames mode: bundled, motion or yolo:PATH.onnx (default bundled)")
    parser.add_argument("--render-size", type=frame_size, default=(1280, 720), metavar="WxH",
                        help="frames mode: rendered frame size, the camera's aspect ratio "
                        "(default 1280x720, the paper's detector input; boxes are scaled to "
                        "the camera's 4K pixels)")
    parser.add_argument("--workers", type=_workers, default=None, metavar="N",
                        help="processes for the local stages and the methods (default: every "
                        "CPU this process may use; the results do not depend on it)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results as JSON")
    parser.add_argument("--report", type=Path, metavar="DIR", help="markdown summary and plots")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="predictions and ground truth in MOTChallenge format")


def run(args: argparse.Namespace) -> int:
    from sim_fleet.evaluation.harness import METHODS, evaluate, nan_to_none, splits_tracks
    from sim_fleet.evaluation.parallel import available_workers
    from sim_fleet.evaluation.report import results_table, write_report
    from sim_fleet.world import WorldConfig, build_world

    from sim_fleet.drones.noise import DetectionNoise

    if args.trajectories is not None and not args.trajectories.is_file():
        raise CliError(f"cannot read trajectory file {args.trajectories}")
    if args.detections == "ideal" and args.mode == "frames":
        raise CliError("--detections ideal replaces the detector: use it with --mode detections, "
                       "not --mode frames")
    noise = DetectionNoise.ideal() if args.detections == "ideal" else DetectionNoise()
    try:
        config = WorldConfig(
            scenario=args.scenario, duration_s=args.duration, seed=args.seed, drones=args.drones,
            overlap_m=args.overlap, misalign_m=args.misalign, trajectories=args.trajectories,
            roads=args.roads, noise=noise, pose_error=pose_error(args),
        )
    except ValueError as error:
        raise CliError(str(error)) from None
    methods = METHODS if args.method == "all" else (args.method,)
    name = str(args.trajectories) if args.trajectories else args.scenario
    detect = _frames_detector(args) if args.mode == "frames" else None
    progress = _Progress(len(methods) + 1)
    progress.step(f"building {name}: traffic, drones, detections")
    started = time.perf_counter()
    try:
        world = build_world(config)
    except ValueError as error:  # a bad trajectory file, or a layout that cannot cover it
        raise CliError(f"{name}: {error}") from None
    progress.add(len({splits_tracks(world, m) for m in methods})  # local stages to run
                 + (len(world.outputs) if detect else 0))
    detections = None
    if detect is not None:
        from perception.factory import looks_at_roads

        detections = _detect_rendered(world, detect, args.render_size,
                                      looks_at_roads(args.detector), progress)
    workers = args.workers or available_workers()
    results = evaluate(world, methods, progress=progress.step, detections=detections,
                       workers=workers)
    progress.done(time.perf_counter() - started)
    metrics = {m: r.metrics for m, r in results.items()}
    source = (f"frames {args.render_size[0]}x{args.render_size[1]} through {args.detector}"
              if detect else _DETECTION_SOURCE[args.detections])
    print(f"\n{name}: {config.duration_s:g} s, {world.describe_layout()}, misalign "
          f"{config.misalign_m:g} m, pose error {args.pose_error} (GNSS {args.gnss}), seed "
          f"{config.seed}, {source}")
    print("\n".join(results_table(metrics)))
    settings = {"duration_s": config.duration_s, "seed": config.seed,
                "drones": len(world.swarm.agents), "overlap_m": world.layout.overlap_m,
                "roads": world.roads_fit, "misalign_m": config.misalign_m, "mode": args.mode,
                "pose_error": args.pose_error, "gnss": args.gnss}
    if detect is None:
        settings["detections"] = args.detections
    else:
        settings |= {"detector": args.detector, "render_size": list(args.render_size)}
    if args.json:
        document = {**{m: nan_to_none(v) for m, v in metrics.items()}, "scenario": name,
                    "settings": settings}
        args.json.write_text(json.dumps(document, indent=2))
    if args.report:
        write_report(args.report, name, metrics, settings)
    if args.out:
        from sim_fleet.evaluation.export_mot import export_mot

        export_mot(args.out, world, results)
    return 0


_DETECTION_SOURCE = {
    "noise": "detections of the noise model",
    "ideal": "ideal detections (every vehicle in view, exact boxes, no false positives)",
}


def _frames_detector(args: argparse.Namespace):
    """The frames-mode detector, built before any work so that a bad spec stops at once."""
    from perception.factory import make_detector
    from sim_fleet.drones.swarm_layout import DEFAULT_CAMERA

    try:
        DEFAULT_CAMERA.scale_from(*args.render_size)
    except ValueError as error:
        raise CliError(f"--render-size {args.render_size[0]}x{args.render_size[1]}: "
                       f"{error}") from None
    try:
        return make_detector(args.detector, input_size_px=max(args.render_size)).detect
    except (ValueError, OSError) as error:  # ModelError is a ValueError
        raise CliError(f"--detector {args.detector}: {error}") from None


def _detect_rendered(world, detect, size: tuple[int, int], roads_only: bool,
                     progress: _Progress) -> dict:
    from sim_fleet.render.frame_detections import rendered_detections

    detections = {}
    for agent in sorted(world.outputs):
        progress.step(f"frames of {agent}: render, detect ({len(world.frame_times)} frames)")
        detections[agent] = rendered_detections(world, agent, detect, size, roads_only)
    return detections


class _Progress:
    """A one-line progress bar on stderr (plain lines when stderr is not a terminal)."""

    def __init__(self, total: int) -> None:
        self._total, self._done = total, 0
        self._tty = sys.stderr.isatty()

    def add(self, steps: int) -> None:
        self._total += steps

    def step(self, label: str) -> None:
        bar = "#" * self._done + "." * (self._total - self._done)
        text = f"[{bar}] {label}"
        print(f"\r{text:<70}" if self._tty else text, end="" if self._tty else "\n",
              file=sys.stderr, flush=True)
        self._done += 1

    def done(self, seconds: float) -> None:
        end = "\n" if self._tty else ""
        print(f"{end}done in {seconds:.1f} s", file=sys.stderr)
