"""The detection noise model: ground-truth vehicles to one drone's MOTChallenge det and gt rows.

Each vehicle is the rectangle ``length x width`` at its heading; its box is the axis-aligned
box of that rectangle projected through the drone's TRUE pose at the frame. A vehicle whose
centre projects inside the image is in the ground truth, its box clipped to the image (the
detector cannot see beyond it) and its visibility ``visible_fraction * (1 - canopy_cover)``.
The detector then:

- never detects a vehicle with less than ``min_visible`` of its box inside the image;
- misses one under canopy with a probability ramping from 0 at ``occlusion_onset_cover`` to 1
  at ``occluded_cover``, and otherwise with ``miss_prob``;
- jitters every box edge by a normal error of ``box_jitter_px + box_jitter_rel * side``;
- scores most hits in ``conf_high_range`` (a skewed Beta) and some in ``conf_low_range``
  (ByteTrack's second stage), more of them the more the vehicle is occluded or cut;
- adds Poisson ``false_positive_rate`` boxes per frame of vehicle size on or near the road,
  mostly with low scores.

Pixels are full resolution, frames number from 1, class ids are COCO's (what YOLO emits).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from perception.class_map import VEHICLE_CLASS_IDS
from sim_fleet.evaluation.motformat import MotTable, write_mot
from sim_fleet.render.scene import Scene
from sim_fleet.traffic.trajectories import TrajectoryTable

COCO_CLASS_IDS = VEHICLE_CLASS_IDS  # what a YOLO detector emits for each vehicle class
FP_LENGTH_RANGE_M = (3.5, 6.0)  # false positives look like cars and vans
FP_WIDTH_RANGE_M = (1.6, 2.2)
FP_HEADING_STD_RAD = 0.1  # about the road tangent
FP_CANDIDATES_PER_BOX = 4  # drawn per wanted false positive; those outside the image are dropped
MIN_BOX_PX = 1.0  # a jittered box keeps at least this width and height
PIXEL_DECIMALS = 2  # boxes are rounded to 0.01 px, scores to 1e-4: short, exact text files
CONF_DECIMALS = 4
VISIBILITY_DECIMALS = 4
GT_COLUMNS = 9  # frame, id, x, y, w, h, consider, class, visibility
DET_COLUMNS = 10


@dataclass(frozen=True)
class DetectionNoise:
    """Detector error parameters (probabilities in [0, 1], pixels, metres, per-frame rates)."""

    miss_prob: float = 0.03
    box_jitter_px: float = 1.5  # std of each box edge (px) ...
    box_jitter_rel: float = 0.03  # ... plus this share of the box's side
    false_positive_rate: float = 0.2  # mean false positives per frame
    fp_road_margin_m: float = 3.0  # false positives lie within this distance of the road edge
    occlusion_onset_cover: float = 0.2  # canopy cover below which occlusion does not matter
    occluded_cover: float = 0.6  # canopy cover from which the vehicle is always missed
    min_visible: float = 0.5  # share of the box inside the image needed to be detected
    low_conf_prob: float = 0.1  # share of unhindered hits scored in conf_low_range
    conf_high_range: tuple[float, float] = (0.5, 0.95)
    conf_high_beta: tuple[float, float] = (2.5, 1.5)  # Beta shape on conf_high_range
    conf_low_range: tuple[float, float] = (0.1, 0.5)
    fp_high_conf_prob: float = 0.15  # share of false positives scored in conf_high_range
    canopy_hides: bool = True  # False: canopy cover never causes a miss (``ideal``)

    def __post_init__(self) -> None:
        for name in ("miss_prob", "occlusion_onset_cover", "occluded_cover", "min_visible",
                     "low_conf_prob", "fp_high_conf_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        for name in ("box_jitter_px", "box_jitter_rel", "false_positive_rate",
                     "fp_road_margin_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.occlusion_onset_cover > self.occluded_cover:
            raise ValueError(f"occlusion_onset_cover={self.occlusion_onset_cover!r} must not "
                             f"exceed occluded_cover={self.occluded_cover!r}")
        for name in ("conf_high_range", "conf_low_range"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(f"{name} must be (lo, hi) with 0 <= lo <= hi <= 1, "
                                 f"got {(lo, hi)!r}")
        if not all(math.isfinite(a) and a > 0.0 for a in self.conf_high_beta):
            raise ValueError(f"conf_high_beta shapes must be > 0, got {self.conf_high_beta!r}")

    @classmethod
    def perfect(cls) -> DetectionNoise:
        """A detector that sees every vehicle whose centre is in view and not fully under a
        canopy, with its exact ground-truth box and score 1."""
        return cls(miss_prob=0.0, box_jitter_px=0.0, box_jitter_rel=0.0,
                   false_positive_rate=0.0, occlusion_onset_cover=1.0, occluded_cover=1.0,
                   min_visible=0.0, low_conf_prob=0.0, conf_high_range=(1.0, 1.0),
                   conf_low_range=(1.0, 1.0))

    @classmethod
    def ideal(cls) -> DetectionNoise:
        """The paper's conditions (``eval --detections ideal``): every vehicle whose centre is
        in view, under a canopy or not, detected once with its exact box and score 1; no
        false positives."""
        return replace(cls.perfect(), canopy_hides=False)

    def occlusion(self, cover: np.ndarray) -> np.ndarray:
        """Occlusion level 0..1 from canopy cover: the probability it alone causes a miss."""
        if not self.canopy_hides:
            return np.zeros_like(cover, dtype=float)
        lo, hi = self.occlusion_onset_cover, self.occluded_cover
        if hi == lo:
            return (cover >= hi).astype(float)
        return np.clip((cover - lo) / (hi - lo), 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class DroneOutput:
    """One drone's simulated detector output and ground truth.

    ``det``: frame, -1, x, y, w, h, conf, COCO class, -1, -1 (per frame by decreasing conf).
    ``gt``: frame, local id, x, y, w, h, 1, COCO class, visibility. ``gt_to_vehicle``: local
    gt id -> global vehicle id. ``det_vehicle``: the vehicle id behind each det row, -1 for a
    false positive. ``frame_times``: frame ``k + 1`` is at ``frame_times[k]`` (s).
    ``visible_vehicles``: per frame, the vehicle ids in ``gt`` (centre in the image).
    """

    drone_id: str
    camera: CameraSpec
    frame_times: np.ndarray
    det: MotTable
    gt: MotTable
    gt_to_vehicle: dict[int, int]
    det_vehicle: np.ndarray
    visible_vehicles: tuple[np.ndarray, ...]


def simulate_drone(
    camera: CameraSpec,
    poses: Sequence[Pose],
    frame_times: np.ndarray,
    table: TrajectoryTable,
    scene: Scene,
    noise: DetectionNoise,
    rng: np.random.Generator,
    *,
    drone_id: str,
    time_tolerance_s: float = 1e-6,
) -> DroneOutput:
    """Detections and ground truth of the drone flying ``poses`` (its true pose per frame).

    Frame ``k + 1`` shows the rows of ``table`` whose time is within ``time_tolerance_s`` (s)
    of ``frame_times[k]`` (none if there are none: only false positives then).
    """
    times = np.asarray(frame_times, dtype=float).reshape(-1)
    if len(poses) != len(times):
        raise ValueError(f"got {len(poses)} poses for {len(times)} frame times")
    table_times = table.times()
    starts = np.searchsorted(table.t, table_times, side="left")
    ends = np.searchsorted(table.t, table_times, side="right")
    local_ids: dict[int, int] = {}
    det_parts: list[np.ndarray] = []
    gt_parts: list[np.ndarray] = []
    visible: list[np.ndarray] = []
    for k, (t, pose) in enumerate(zip(times.tolist(), poses)):
        j = int(np.searchsorted(table_times, t - time_tolerance_s))
        rows = (table[int(starts[j]):int(ends[j])]
                if j < len(table_times) and abs(table_times[j] - t) <= time_tolerance_s
                else table[0:0])
        gt, det = _frame(NadirCamera(camera, pose), rows, scene, noise, rng, local_ids)
        frame = np.full((len(gt), 1), k + 1.0)
        gt_parts.append(np.hstack([frame, gt]))
        det_parts.append(np.hstack([np.full((len(det), 1), k + 1.0), det]))
        visible.append(rows.vehicle_id[gt[:, -1].astype(int)] if len(gt) else np.zeros(0, int))
    gt_all = np.vstack(gt_parts) if gt_parts else np.zeros((0, 9))
    det_all = np.vstack(det_parts) if det_parts else np.zeros((0, 8))
    gt_table = MotTable.build(gt_all[:, 0], gt_all[:, 1], *gt_all[:, 2:6].T,
                              conf=np.ones(len(gt_all)), class_id=gt_all[:, 6],
                              visibility=gt_all[:, 7])
    det_table = MotTable.build(det_all[:, 0], np.full(len(det_all), -1), *det_all[:, 1:5].T,
                               conf=det_all[:, 5], class_id=det_all[:, 6])
    return DroneOutput(drone_id, camera, times, det_table, gt_table,
                       {v: k for k, v in local_ids.items()}, det_all[:, 7].astype(np.int64),
                       tuple(visible))


def _frame(
    cam: NadirCamera, rows: TrajectoryTable, scene: Scene, noise: DetectionNoise,
    rng: np.random.Generator, local_ids: dict[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """One frame: gt rows ``(id, x, y, w, h, class, visibility, row index)`` and det rows
    ``(x, y, w, h, conf, class, vehicle id)``."""
    spec = cam.spec
    centre = cam.ground_to_pixel(np.column_stack([rows.x, rows.y]))
    inside = ((centre[:, 0] >= 0.0) & (centre[:, 0] < spec.width_px)
              & (centre[:, 1] >= 0.0) & (centre[:, 1] < spec.height_px))
    v = rows[inside]  # a mask: the table skips re-validating
    boxes = _project_boxes(cam, v.x, v.y, v.heading, v.length, v.width)
    clipped, fraction = _clip(boxes, spec)
    cover = scene.canopy_cover(v.x, v.y, np.sqrt(v.length * v.width / math.pi))
    classes = np.array([COCO_CLASS_IDS[c] for c in v.vehicle_class.tolist()], dtype=float)
    ids = np.array([local_ids.setdefault(int(vid), len(local_ids) + 1)
                    for vid in v.vehicle_id.tolist()], dtype=float)
    gt = np.column_stack([ids, _xywh(clipped), classes,
                          np.round(fraction * (1.0 - cover), VISIBILITY_DECIMALS),
                          np.flatnonzero(inside).astype(float)])

    occlusion = noise.occlusion(cover)
    p_detect = (1.0 - noise.miss_prob) * (1.0 - occlusion) * (fraction >= noise.min_visible)
    hit = np.flatnonzero(rng.random(len(v)) < p_detect)
    degradation = np.maximum(occlusion[hit], 1.0 - fraction[hit])
    p_low = noise.low_conf_prob + (1.0 - noise.low_conf_prob) * degradation
    conf = _scores(noise, rng.random(len(hit)) < p_low, rng)
    det_boxes = _jitter(clipped[hit], boxes[hit], noise, spec, rng)
    det = np.column_stack([_xywh(det_boxes), conf, classes[hit], v.vehicle_id[hit]])

    fp = _false_positives(cam, scene, noise, rng)
    det = np.vstack([det, fp])
    det = det[np.argsort(-det[:, 4], kind="stable")]
    return gt, det


def _project_boxes(cam: NadirCamera, x: np.ndarray, y: np.ndarray, heading: np.ndarray,
                   length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Pixel ``(x1, y1, x2, y2)`` of each oriented ground rectangle's axis-aligned image box."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    along = np.array([1.0, 1.0, -1.0, -1.0]) * (length / 2.0)[:, None]
    across = np.array([1.0, -1.0, -1.0, 1.0]) * (width / 2.0)[:, None]
    gx = x[:, None] + along * c - across * s
    gy = y[:, None] + along * s + across * c
    uv = cam.ground_to_pixel(np.stack([gx, gy], axis=-1).reshape(-1, 2)).reshape(-1, 4, 2)
    return np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)


def _clip(boxes: np.ndarray, spec: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """Boxes clipped to the image, and the share of each box's area left."""
    limits = np.array([spec.width_px, spec.height_px, spec.width_px, spec.height_px])
    clipped = np.clip(boxes, 0.0, limits)
    area = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
    kept = np.prod(clipped[:, 2:] - clipped[:, :2], axis=1)
    return clipped, np.divide(kept, area, out=np.zeros(len(area)), where=area > 0.0)


def _xywh(boxes: np.ndarray) -> np.ndarray:
    return np.round(np.column_stack([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]]), PIXEL_DECIMALS)


def _jitter(clipped: np.ndarray, full: np.ndarray, noise: DetectionNoise, spec: CameraSpec,
            rng: np.random.Generator) -> np.ndarray:
    """Every edge moved by its own normal error, scaled to the full box's side, then clipped."""
    size = full[:, 2:] - full[:, :2]
    std = noise.box_jitter_px + noise.box_jitter_rel * np.hstack([size, size])
    moved = clipped + std * rng.standard_normal(clipped.shape)
    limits = np.array([spec.width_px, spec.height_px])
    lo = np.clip(moved[:, :2], 0.0, limits - MIN_BOX_PX)
    hi = np.clip(np.maximum(moved[:, 2:], lo + MIN_BOX_PX), 0.0, limits)
    return np.hstack([lo, hi])


def _scores(noise: DetectionNoise, low: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    hi_lo, hi_hi = noise.conf_high_range
    lo_lo, lo_hi = noise.conf_low_range
    high = hi_lo + (hi_hi - hi_lo) * rng.beta(*noise.conf_high_beta, size=len(low))
    weak = rng.uniform(lo_lo, lo_hi, size=len(low))
    return np.round(np.where(low, weak, high), CONF_DECIMALS)


def _false_positives(cam: NadirCamera, scene: Scene, noise: DetectionNoise,
                     rng: np.random.Generator) -> np.ndarray:
    """Det rows of this frame's false positives: car-sized boxes on or near the road."""
    wanted = int(rng.poisson(noise.false_positive_rate))
    if wanted == 0:
        return np.zeros((0, 7))
    road = scene.road
    n = FP_CANDIDATES_PER_BOX * wanted
    s_view, _ = road.to_road(cam.footprint())
    s = rng.uniform(s_view.min(), s_view.max(), n)
    d = rng.uniform(-1.0, 1.0, n) * (road.width_m / 2.0 + noise.fp_road_margin_m)
    xy = road.to_ground(s, d)
    heading = (np.asarray(road.tangent_heading(s)) + FP_HEADING_STD_RAD * rng.standard_normal(n)
               + math.pi * (rng.random(n) < 0.5))
    length = rng.uniform(*FP_LENGTH_RANGE_M, n)
    width = rng.uniform(*FP_WIDTH_RANGE_M, n)
    spec = cam.spec
    centre = cam.ground_to_pixel(xy)
    boxes = _project_boxes(cam, xy[:, 0], xy[:, 1], heading, length, width)
    clipped, fraction = _clip(boxes, spec)
    ok = ((centre[:, 0] >= 0.0) & (centre[:, 0] < spec.width_px) & (centre[:, 1] >= 0.0)
          & (centre[:, 1] < spec.height_px) & (fraction >= noise.min_visible))
    keep = np.flatnonzero(ok)[:wanted]
    conf = _scores(noise, rng.random(len(keep)) >= noise.fp_high_conf_prob, rng)
    car = float(COCO_CLASS_IDS["car"])
    return np.column_stack([_xywh(clipped[keep]), conf, np.full(len(keep), car),
                            np.full(len(keep), -1.0)])


def write_drone_output(output: DroneOutput, directory: Path) -> Path:
    """Write ``directory/<drone>/``: ``det/det.txt``, ``gt/gt.txt``, ``gt/gt_to_vehicle.csv``,
    ``frame_times.csv`` (frame, t) and a MOTChallenge ``seqinfo.ini``; return that folder."""
    root = Path(directory) / output.drone_id
    (root / "det").mkdir(parents=True, exist_ok=True)
    (root / "gt").mkdir(parents=True, exist_ok=True)
    write_mot(output.det, root / "det" / "det.txt", DET_COLUMNS)
    write_mot(output.gt, root / "gt" / "gt.txt", GT_COLUMNS)
    with open(root / "gt" / "gt_to_vehicle.csv", "w", encoding="utf-8") as f:
        f.write("gt_id,vehicle_id\n")
        f.writelines(f"{g},{v}\n" for g, v in sorted(output.gt_to_vehicle.items()))
    with open(root / "frame_times.csv", "w", encoding="utf-8") as f:
        f.write("frame,t\n")
        f.writelines(f"{k + 1},{t!r}\n" for k, t in enumerate(output.frame_times.tolist()))
    steps = np.diff(output.frame_times)
    rate = round(1.0 / float(np.median(steps))) if len(steps) and np.median(steps) > 0 else 0
    spec = output.camera
    (root / "seqinfo.ini").write_text(
        f"[Sequence]\nname={output.drone_id}\nimDir=img1\nframeRate={rate}\n"
        f"seqLength={len(output.frame_times)}\nimWidth={spec.width_px}\n"
        f"imHeight={spec.height_px}\nimExt=.jpg\n", encoding="utf-8")
    return root

