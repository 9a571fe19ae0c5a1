"""A YOLO training set of rendered nadir frames for skyrelay's own detector, made without SUMO.

Every frame is a fresh random world: a straight or gently curved road (1 to 3 lanes per
direction), sometimes a side road, trees along the verges, vehicles sampled directly along the
lanes in both directions, a camera at a random altitude, position and yaw, and a random look
(sun, clouds, light, colours, noise). Frame ``i`` depends only on ``(seed, i)``.

Layout written under ``out_dir``::

    images/{train,val}/NNNNNN.jpg    labels/{train,val}/NNNNNN.txt    dataset.json

A label line is ``class cx cy w h``, the box centre and size normalised by the image size
(YOLO), class indices into ``CLASS_NAMES``; a frame without labels has an empty file.

Label rule: a vehicle is labelled if its visible share is at least ``min_visible_fraction``
(0.4: hidden by trees or the frame edge by at most 60 %). The visible share is
``sim_fleet.render.frames.vehicle_visibility``: the share of its outline inside the frame times one
minus the scene's ``canopy_cover`` of its disc, the notion the detection noise model uses.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.road import RoadFrame
from sim_fleet.render.frames import NadirRenderer, RenderStyle, vehicle_boxes, vehicle_visibility
from sim_fleet.render.render_ground import GroundStyle, require_in
from sim_fleet.render.render_vehicles import VehicleStyle
from sim_fleet.traffic.scenarios import DEFAULT_COLOUR_MIX
from sim_fleet.render.scene import Scene, generate_scene
from sim_fleet.traffic.trajectories import DEFAULT_DIMENSIONS_M, TrajectoryTable

CLASS_NAMES = ("car", "van", "truck", "bus")
ROAD_LENGTH_M = 600.0
SIDE_ROAD_LENGTH_M = 200.0
SIDE_ROAD_WIDTH_M = 7.0
CURVE_STEP_M = 10.0  # vertex spacing of a curved centreline
LANE_WIDTH_M = 3.5
MIN_GAP_M = 1.0  # bumper to bumper
TREE_CLEARANCE_M = 1.0  # a tree's centre stays this far outside any other road's carriageway
COLOUR_JITTER = (8.0, 3.0)  # RGB units: common to the three channels, then per channel
CAMERA_OFFSET_M = (60.0, 30.0)  # camera centre: up to this far along / across the main road
# Lateral and heading noise of a vehicle in its lane; a few cars and vans change lanes.
LATERAL_JITTER_M = 0.15
HEADING_JITTER_RAD = 0.015
LANE_CHANGE_SHARE = 0.05
LANE_CHANGE_RAD = 0.07
DIMENSION_JITTER = {"car": 0.1, "van": 0.12, "truck": 0.35, "bus": 0.12}  # share of length


@dataclass(frozen=True)
class TrainingSetConfig:
    """Ranges the frames are drawn from; shares are probabilities per frame."""

    camera: CameraSpec = field(default_factory=lambda: CameraSpec(3840, 2160, 84.0))
    altitude_m: tuple[float, float] = (80.0, 150.0)
    # Heavy classes are oversampled against a real fleet so the detector sees enough of them.
    class_mix: tuple[tuple[str, float], ...] = (
        ("car", 0.64), ("van", 0.16), ("truck", 0.11), ("bus", 0.09))
    mean_gap_m: tuple[float, float] = (2.0, 60.0)  # from queues to free flow, log-uniform
    empty_lane_share: float = 0.15
    lanes_per_direction: tuple[tuple[int, float], ...] = ((1, 0.25), (2, 0.6), (3, 0.15))
    curved_share: float = 0.3
    side_road_share: float = 0.4
    trees_per_km: tuple[float, float] = (0.0, 60.0)
    min_visible_fraction: float = 0.4
    jpeg_quality: int = 92

    def __post_init__(self) -> None:
        lo, hi = self.altitude_m
        if not 10.0 <= lo <= hi <= 1000.0:
            raise ValueError(f"training set altitude_m must be (lo, hi) in 10..1000 m, "
                             f"got {self.altitude_m!r}")
        lo, hi = self.mean_gap_m
        if not 0.0 < lo <= hi:
            raise ValueError(f"training set mean_gap_m must be 0 < lo <= hi, "
                             f"got {self.mean_gap_m!r}")
        lo, hi = self.trees_per_km
        if not 0.0 <= lo <= hi <= 500.0:
            raise ValueError(f"training set trees_per_km must be 0 <= lo <= hi <= 500, "
                             f"got {self.trees_per_km!r}")
        bad = [name for name, _ in self.class_mix if name not in CLASS_NAMES]
        if bad or not self.class_mix or min(share for _, share in self.class_mix) < 0.0:
            raise ValueError(f"training set class_mix must share >= 0 among {CLASS_NAMES}, "
                             f"got {self.class_mix!r}")
        if not all(n in (1, 2, 3) and p >= 0.0 for n, p in self.lanes_per_direction):
            raise ValueError(f"training set lanes_per_direction must give 1..3 lanes shares "
                             f">= 0, got {self.lanes_per_direction!r}")
        for name in ("empty_lane_share", "curved_share", "side_road_share",
                     "min_visible_fraction"):
            require_in("training set", name, getattr(self, name), 0.0, 1.0)
        if not (isinstance(self.jpeg_quality, int) and 1 <= self.jpeg_quality <= 100):
            raise ValueError(f"training set jpeg_quality must be an int in 1..100, "
                             f"got {self.jpeg_quality!r}")


def write_training_set(out_dir: Path, n_frames: int, seed: int,
                       image_size: tuple[int, int] = (1280, 720), val_fraction: float = 0.1,
                       config: TrainingSetConfig | None = None) -> dict:
    """Render ``n_frames`` labelled frames under ``out_dir``; return the manifest written."""
    config = config or TrainingSetConfig()
    if not (isinstance(n_frames, int) and n_frames >= 1):
        raise ValueError(f"n_frames must be an int >= 1, got {n_frames!r}")
    require_in("training set", "val_fraction", val_fraction, 0.0, 1.0)
    out_dir = Path(out_dir)
    n_val = round(n_frames * val_fraction)
    val = set(np.random.default_rng([seed]).permutation(n_frames)[:n_val].tolist())
    counts = {split: {"images": 0, "boxes": dict.fromkeys(CLASS_NAMES, 0)}
              for split in ("train", "val")}
    for split in counts:
        (out_dir / "images" / split).mkdir(parents=True, exist_ok=True)
        (out_dir / "labels" / split).mkdir(parents=True, exist_ok=True)
    gsd_by_image: dict[str, float] = {}
    for i in range(n_frames):
        split = "val" if i in val else "train"
        image, labels, gsd = sample_frame(np.random.default_rng([seed, i]), config, image_size)
        name = f"{i:06d}"
        gsd_by_image[name] = round(gsd, 5)
        path = out_dir / "images" / split / f"{name}.jpg"
        ok = cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                         [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality])
        if not ok:
            raise OSError(f"could not write training image {path}")
        lines = [f"{int(c)} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}" for c, cx, cy, w, h in labels]
        (out_dir / "labels" / split / f"{name}.txt").write_text(
            "".join(line + "\n" for line in lines))
        counts[split]["images"] += 1
        for c in labels[:, 0].astype(int).tolist():
            counts[split]["boxes"][CLASS_NAMES[c]] += 1
    manifest = {
        "format": "yolo: one 'class cx cy w h' line per box, normalised to [0, 1]",
        "names": list(CLASS_NAMES), "nc": len(CLASS_NAMES),
        "train": "images/train", "val": "images/val",
        "image_size": list(image_size), "seed": seed,
        "min_visible_fraction": config.min_visible_fraction,
        "label_rule": "labelled if visible share (in frame x not under canopy) >= "
                      "min_visible_fraction",
        "counts": counts,
        "gsd_m_per_px": gsd_by_image,
    }
    (out_dir / "dataset.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def sample_frame(rng: np.random.Generator, config: TrainingSetConfig,
                 image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, float]:
    """One random frame: RGB uint8 image, its labels ``(K, 5)`` (class, cx, cy, w, h) and
    its ground sampling distance (m per image pixel)."""
    roads = _random_roads(rng, config)
    scene = _random_scene(rng, config, roads)
    main = roads[0]
    s_cam = main.length_m / 2.0 + rng.uniform(-1.0, 1.0) * CAMERA_OFFSET_M[0]
    centre = main.to_ground(s_cam, rng.uniform(-1.0, 1.0) * CAMERA_OFFSET_M[1])[0]
    pose = Pose(float(centre[0]), float(centre[1]), float(rng.uniform(*config.altitude_m)),
                float(rng.uniform(0.0, 2.0 * math.pi)))
    camera = NadirCamera(config.camera, pose)
    reach_m = float(np.max(np.hypot(*(camera.footprint() - centre).T))) + 20.0
    vehicles = _random_vehicles(rng, config, roads, centre, reach_m)
    renderer = NadirRenderer(scene, _random_style(rng), int(rng.integers(2**31)), roads[1:],
                             cache_entries=1)
    image = renderer.render(camera, vehicles, float(rng.uniform(0.0, 3600.0)), image_size)
    xyxy, _ = vehicle_boxes(camera, vehicles, image_size)
    visible = vehicle_visibility(camera, scene, vehicles, image_size)
    keep = (visible >= config.min_visible_fraction) & (visible > 0.0)
    w, h = image_size
    boxes = xyxy[keep]
    classes = np.array([CLASS_NAMES.index(c) for c in vehicles.vehicle_class[keep].tolist()])
    labels = np.column_stack([
        classes.reshape(-1), (boxes[:, 0] + boxes[:, 2]) / (2 * w),
        (boxes[:, 1] + boxes[:, 3]) / (2 * h), (boxes[:, 2] - boxes[:, 0]) / w,
        (boxes[:, 3] - boxes[:, 1]) / h]).reshape(-1, 5)
    return image, labels, camera.gsd_m * config.camera.width_px / w


def _random_roads(rng: np.random.Generator, config: TrainingSetConfig) -> list[RoadFrame]:
    """The main road (through the origin) and, sometimes, a side road joining it."""
    lanes = _choice(rng, config.lanes_per_direction)
    heading = rng.uniform(0.0, math.pi)
    s = np.arange(0.0, ROAD_LENGTH_M + CURVE_STEP_M / 2, CURVE_STEP_M) - ROAD_LENGTH_M / 2
    curvature = rng.uniform(-1.0, 1.0) / 400.0 if rng.random() < config.curved_share else 0.0
    angle = heading + curvature * s  # a circular arc, or a straight line
    step = np.column_stack([np.cos(angle), np.sin(angle)]) * CURVE_STEP_M
    points = np.cumsum(np.vstack([[0.0, 0.0], step[:-1]]), axis=0)
    main = RoadFrame(points - points[len(points) // 2], 2.0 * lanes * LANE_WIDTH_M)
    roads = [main]
    if rng.random() < config.side_road_share:
        s_join = main.length_m / 2.0 + rng.uniform(-80.0, 80.0)
        side = rng.choice([-1.0, 1.0])
        far = main.to_ground(s_join, side * SIDE_ROAD_LENGTH_M)[0]
        roads.append(RoadFrame(np.array([far, main.to_ground(s_join, 0.0)[0]]),
                               SIDE_ROAD_WIDTH_M))
    return roads


def _random_scene(rng: np.random.Generator, config: TrainingSetConfig,
                  roads: list[RoadFrame]) -> Scene:
    """Trees along every road, none standing on another road's carriageway."""
    density = rng.uniform(*config.trees_per_km)
    trees = []
    for i, road in enumerate(roads):
        own = generate_scene(road, rng, trees_per_km=density,
                             overhang_m=rng.uniform(0.0, 3.0)).trees
        for j, other in enumerate(roads):
            if j != i and len(own):
                s, d = other.to_road(own[:, :2])
                on = ((np.abs(d) < other.width_m / 2.0 + TREE_CLEARANCE_M)
                      & (s > -TREE_CLEARANCE_M) & (s < other.length_m + TREE_CLEARANCE_M))
                own = own[~on]
        trees.append(own)
    return Scene(roads[0], np.vstack(trees).reshape(-1, 3))


def _random_vehicles(rng: np.random.Generator, config: TrainingSetConfig,
                     roads: list[RoadFrame], centre: np.ndarray, reach_m: float
                     ) -> TrajectoryTable:
    """Vehicles in every lane of both directions, within ``reach_m`` of ``centre``."""
    mean_gap = math.exp(rng.uniform(*np.log(config.mean_gap_m)))
    rows: dict[str, list] = {k: [] for k in ("x", "y", "heading", "cls", "length", "width")}
    for i, road in enumerate(roads):
        s_centre = float(road.to_road(centre)[0][0])
        lanes = max(1, round(road.width_m / 2.0 / LANE_WIDTH_M))
        for k in range(lanes):
            for direction in (1.0, -1.0):  # with s on the right (d < 0), against it on the left
                if rng.random() < config.empty_lane_share:
                    continue
                s = s_centre - reach_m + rng.uniform(0.0, mean_gap)
                while s < s_centre + reach_m:
                    cls = _choice(rng, config.class_mix)
                    length, width = _dimensions(rng, cls)
                    s += length / 2.0
                    if 0.0 <= s <= road.length_m:
                        d = (-direction * (k + 0.5) * LANE_WIDTH_M
                             + rng.normal(0.0, LATERAL_JITTER_M))
                        xy = road.to_ground(s, d)[0]
                        if i == 0 or _off_road(roads[0], xy):
                            rows["x"].append(xy[0])
                            rows["y"].append(xy[1])
                            turn = rng.normal(0.0, HEADING_JITTER_RAD)
                            if cls in ("car", "van") and rng.random() < LANE_CHANGE_SHARE:
                                turn += rng.choice([-1.0, 1.0]) * LANE_CHANGE_RAD
                            rows["heading"].append(road.tangent_heading(s) + turn
                                                   + (0.0 if direction > 0 else math.pi))
                            rows["cls"].append(cls)
                            rows["length"].append(length)
                            rows["width"].append(width)
                    s += length / 2.0 + MIN_GAP_M + rng.exponential(mean_gap)
    n = len(rows["x"])
    palette = np.array([c.rgb for c in DEFAULT_COLOUR_MIX], float)
    shares = np.array([c.share for c in DEFAULT_COLOUR_MIX])
    colour = palette[rng.choice(len(palette), n, p=shares / shares.sum())]
    colour += rng.normal(0.0, COLOUR_JITTER[0], (n, 1)) + rng.normal(0.0, COLOUR_JITTER[1], (n, 3))
    colour = np.clip(colour, 0, 255)
    return TrajectoryTable(
        t=np.zeros(n), vehicle_id=np.arange(n), x=rows["x"], y=rows["y"],
        heading=rows["heading"], speed=np.zeros(n), length=rows["length"],
        width=rows["width"], vehicle_class=np.array(rows["cls"], dtype=np.str_),
        lane=np.zeros(n, np.int64), colour=colour.round().astype(np.uint8))


def _off_road(main: RoadFrame, xy: np.ndarray) -> bool:
    """Whether a side-road vehicle at ``xy`` is clear of the main carriageway."""
    _, d = main.to_road(xy)
    return bool(abs(d[0]) > main.width_m / 2.0 + LANE_WIDTH_M)


def _dimensions(rng: np.random.Generator, cls: str) -> tuple[float, float]:
    length, width = DEFAULT_DIMENSIONS_M[cls]
    jitter = DIMENSION_JITTER[cls]
    return (length * rng.uniform(1.0 - jitter, 1.0 + jitter),
            width * rng.uniform(0.95, 1.05))


def _random_style(rng: np.random.Generator) -> RenderStyle:
    def tint(rgb: tuple[int, int, int], spread: float) -> tuple[int, int, int]:
        scaled = np.asarray(rgb) * rng.uniform(1.0 - spread, 1.0 + spread, 3)
        return tuple(int(c) for c in np.clip(scaled, 0, 255).round())

    base, vehicle = GroundStyle(), VehicleStyle()
    grey = int(rng.uniform(62, 125))
    ground = replace(base, grass_rgb=tint(base.grass_rgb, 0.18),
                     dry_grass_rgb=tint(base.dry_grass_rgb, 0.15),
                     asphalt_rgb=tint((grey, grey, grey + 3), 0.03),
                     canopy_rgb=tint(base.canopy_rgb, 0.2),
                     marking_wear=float(rng.uniform(0.0, 0.6)),
                     tree_shadow_strength=float(rng.uniform(0.25, 0.6)))
    vehicles = replace(vehicle, shadow_strength=float(rng.uniform(0.25, 0.65)))
    return RenderStyle(
        ground=ground, vehicles=vehicles,
        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
        sun_elevation_deg=float(rng.uniform(25.0, 85.0)),
        cloud_count=int(rng.integers(0, 9)), cloud_darkness=float(rng.uniform(0.0, 0.45)),
        brightness=float(rng.uniform(0.75, 1.25)),
        light_amplitude=float(rng.uniform(0.0, 0.1)),
        sensor_noise_dn=float(rng.uniform(1.0, 5.0)))


def _choice(rng: np.random.Generator, mix: tuple[tuple, ...]):
    names = [name for name, _ in mix]
    shares = np.array([share for _, share in mix], float)
    return names[int(rng.choice(len(names), p=shares / shares.sum()))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT in pixels")
    parser.add_argument("--val-fraction", type=float, default=0.1)
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    manifest = write_training_set(args.out_dir, args.frames, args.seed, (w, h),
                                  args.val_fraction)
    print(json.dumps(manifest["counts"]))


if __name__ == "__main__":
    main()
