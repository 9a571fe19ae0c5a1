"""ByteTrack speed: ms per frame at 50 and 300 detections, ours against roboflow ``trackers``.

Both trackers get the same synthetic frames: vehicles with constant velocity on a 4K nadir
view, box noise, missed detections, weak scores and false positives, from a seeded generator.
Agreement is the share of frames on which both output the same tracks: the same set of
boxes (the detection each track matched; boxes paired at IoU > 0.99) with a consistent
correspondence of IDs over the whole run. The two are not the same algorithm (``trackers``
has no unconfirmed-track stage nor score fusion, and filters ``xyxy``), so some disagreement
is expected; the figure says how much.

``trackers`` is no dependency of skyrelay; install it apart (see bench/requirements.txt):

    python3.11 -m venv .venv-bench
    .venv-bench/bin/pip install -e . -r bench/requirements.txt
    .venv-bench/bin/python -m bench.bytetrack

(as a module, from the repository root: run as a script, bench/handover.py would shadow
the handover package).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from perception.box_pairs import iou_pairs
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.detections import Detections

WIDTH, HEIGHT = 3840, 2160


def make_frames(rng: np.random.Generator, n_objects: int, n_frames: int) -> list[Detections]:
    """Constant-velocity boxes wrapping around the image, about ``n_objects`` per frame."""
    pos = rng.uniform([0, 0], [WIDTH, HEIGHT], (n_objects, 2))
    vel = rng.normal(0, 6, (n_objects, 2))
    size = rng.uniform([30, 30], [90, 90], (n_objects, 2))
    frames = []
    for t in range(n_frames):
        centre = (pos + vel * t) % [WIDTH, HEIGHT]
        seen = rng.random(n_objects) < 0.95  # 5 % missed
        centre = centre[seen] + rng.normal(0, 1.5, (seen.sum(), 2))
        wh = size[seen] * rng.normal(1, 0.03, (seen.sum(), 2))
        n_fp = rng.poisson(0.02 * n_objects)
        centre = np.vstack([centre, rng.uniform([0, 0], [WIDTH, HEIGHT], (n_fp, 2))])
        wh = np.vstack([wh, rng.uniform([30, 30], [90, 90], (n_fp, 2))])
        n = len(centre)
        score = np.where(rng.random(n) < 0.8, rng.uniform(0.5, 1.0, n), rng.uniform(0.1, 0.5, n))
        xyxy = np.clip(np.hstack([centre - wh / 2, centre + wh / 2]), 0, [WIDTH, HEIGHT] * 2)
        frames.append(Detections(xyxy, score, np.zeros(n, dtype=np.int64)))
    return frames


def run_ours(frames: list[Detections]) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    tracker = ByteTrack(ByteTrackParams())
    outputs = []
    start = time.perf_counter()
    for frame in frames:
        outputs.append(tracker.update(frame))
    elapsed = time.perf_counter() - start
    boxes = [(f.xyxy[o.det_index], o.track_id) for f, o in zip(frames, outputs, strict=True)]
    return elapsed, boxes


def run_theirs(frames: list[Detections]) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    import supervision as sv
    from trackers import ByteTrackTracker

    # Closest settings to ByteTrackParams(): buffer 30 at 30 fps, new tracks >= 0.6,
    # confirmed on the second frame, IoU >= 0.2 (our cost 0.8), high scores >= 0.5.
    tracker = ByteTrackTracker(
        lost_track_buffer=30,
        frame_rate=30.0,
        track_activation_threshold=0.6,
        minimum_consecutive_frames=2,
        minimum_iou_threshold=0.2,
        high_conf_det_threshold=0.5,
    )
    inputs = [sv.Detections(xyxy=f.xyxy.copy(), confidence=f.confidence.copy(),
                            class_id=f.class_id.copy()) for f in frames]
    outputs = []
    start = time.perf_counter()
    for d in inputs:
        outputs.append(tracker.update(d))
    elapsed = time.perf_counter() - start
    boxes = [(o.xyxy[o.tracker_id >= 0], o.tracker_id[o.tracker_id >= 0]) for o in outputs]
    return elapsed, boxes


def agreement(ours, theirs) -> tuple[float, float]:
    """Share of frames with the same tracks, and share of output boxes paired with one ID."""
    mapping: dict[int, int] = {}  # our ID -> their ID, as last seen
    reverse: dict[int, int] = {}
    same_frames = paired = total = 0
    for (a_box, a_id), (b_box, b_id) in zip(ours, theirs, strict=True):
        total += max(len(a_id), len(b_id))
        rows, cols, iou = iou_pairs(a_box, b_box)
        rows, cols = rows[iou > 0.99], cols[iou > 0.99]
        consistent = len(rows) == len(a_id) == len(b_id)
        for ours_id, their_id in zip(a_id[rows].tolist(), b_id[cols].tolist(), strict=True):
            if mapping.get(ours_id, their_id) == their_id and reverse.get(their_id) in (
                None, ours_id
            ):
                paired += 1
            else:  # one of the two switched IDs: pair them anew
                consistent = False
                reverse.pop(mapping.pop(ours_id, None), None)
                mapping.pop(reverse.pop(their_id, None), None)
            mapping[ours_id], reverse[their_id] = their_id, ours_id
        same_frames += consistent
    return same_frames / len(ours), paired / max(total, 1)


def main(n_frames: int, repeats: int, seed: int) -> None:
    try:
        import trackers  # noqa: F401
        have_theirs = True
    except ImportError as error:
        have_theirs = False
        print(f"roboflow trackers not importable ({error}): our figures only")
    for n_objects in (50, 300):
        frames = make_frames(np.random.default_rng(seed), n_objects, n_frames)
        mean_dets = np.mean([len(f) for f in frames])
        ours_s, ours_out = min((run_ours(frames) for _ in range(repeats)), key=lambda r: r[0])
        line = f"{mean_dets:5.0f} dets/frame: ours {1e3 * ours_s / n_frames:6.3f} ms/frame"
        if have_theirs:
            theirs_s, theirs_out = min((run_theirs(frames) for _ in range(repeats)),
                                       key=lambda r: r[0])
            same, paired = agreement(ours_out, theirs_out)
            line += (f", trackers {1e3 * theirs_s / n_frames:6.3f} ms/frame,"
                     f" ours {theirs_s / ours_s:4.1f}x faster;"
                     f" same tracks on {100 * same:5.1f} % of frames,"
                     f" {100 * paired:5.1f} % of boxes with a consistent ID")
        print(line, flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per sequence")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.frames, args.repeats, args.seed)
