"""The detection noise model: boxes through the true pose, misses, occlusion, edges, FPs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.road import RoadFrame
from sim_fleet.evaluation.motformat import read_mot
from sim_fleet.drones.noise import (
    COCO_CLASS_IDS, DetectionNoise, simulate_drone, write_drone_output)
from sim_fleet.render.scene import Scene
from sim_fleet.traffic.trajectories import TrajectoryTable

CAMERA = CameraSpec(3840, 2160, 84.0)
ALTITUDE_M = 100.0 / math.tan(math.radians(42.0))  # a 200 m x 112.5 m footprint
POSE = Pose(250.0, 0.0, ALTITUDE_M, 0.0)
GSD_M = 200.0 / 3840.0
ROAD = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
OPEN = Scene(ROAD, np.zeros((0, 3)))
LANES = (-5.25, -1.75, 1.75, 5.25)
NO_FP = dataclasses.replace(DetectionNoise(), false_positive_rate=0.0)


def parked(vehicles: list[tuple[float, float, float]], times: np.ndarray,
           classes: list[str] | None = None) -> TrajectoryTable:
    """Vehicles ``(x, y, heading)`` standing still at every time; ids 1.. in list order."""
    n, k = len(vehicles), len(times)
    xyh = np.tile(np.array(vehicles, dtype=float), (k, 1))
    cls = np.tile(np.array(classes or ["car"] * n), k)
    dims = {"car": (4.5, 1.8), "truck": (11.0, 2.5), "motorcycle": (2.2, 0.8)}
    return TrajectoryTable.from_unsorted(
        t=np.repeat(times, n), vehicle_id=np.tile(np.arange(1, n + 1), k), x=xyh[:, 0],
        y=xyh[:, 1], heading=xyh[:, 2], speed=np.zeros(n * k),
        length=np.array([dims[c][0] for c in cls]), width=np.array([dims[c][1] for c in cls]),
        vehicle_class=cls, lane=np.zeros(n * k, dtype=int), colour=np.zeros((n * k, 3)))


def run(table, noise, seed=0, times=None, poses=None, scene=OPEN):
    times = table.times() if times is None else times
    poses = [POSE] * len(times) if poses is None else poses
    return simulate_drone(CAMERA, poses, times, table, scene, noise,
                          np.random.default_rng(seed), drone_id="uav2")


def rows_of(table, frame):
    rows = table.frame == frame
    return table.select(rows)


def test_with_zero_noise_every_vehicle_in_view_is_detected_with_its_gt_box():
    grid = [(x, y, h) for x in range(130, 371, 7) for y in LANES + (-55.0, 55.5)
            for h in (0.3 * (x % 3),)]
    table = parked(grid, np.array([0.0, 0.1]), ["car", "truck", "motorcycle"] * (len(grid) // 3))
    out = run(table, DetectionNoise.perfect())
    centre = NadirCamera(CAMERA, POSE).ground_to_pixel(np.array(grid)[:, :2])
    in_view = ((centre[:, 0] >= 0) & (centre[:, 0] < 3840) & (centre[:, 1] >= 0)
               & (centre[:, 1] < 2160))
    assert 0 < in_view.sum() < len(grid)
    for frame in (1, 2):
        gt, det = rows_of(out.gt, frame), rows_of(out.det, frame)
        vehicles = np.array([out.gt_to_vehicle[i] for i in gt.id])
        assert sorted(vehicles) == sorted(np.flatnonzero(in_view) + 1)
        assert np.array_equal(out.visible_vehicles[frame - 1], vehicles)
        det_vehicles = out.det_vehicle[out.det.frame == frame]
        order = np.argsort(det_vehicles)
        assert np.array_equal(det_vehicles[order], np.sort(vehicles))
        assert np.array_equal(det.xywh()[order], gt.xywh()[np.argsort(vehicles)])
        assert np.all(det.conf == 1.0)
    expected_class = [COCO_CLASS_IDS[c] for c in ["car", "truck", "motorcycle"]]
    assert set(out.gt.class_id.tolist()) == set(expected_class)


def test_a_box_is_the_rectangle_projected_through_the_true_pose():
    table = parked([(250.0, -1.75, 0.0)], np.array([0.0, 0.1, 0.2]))
    poses = [POSE, dataclasses.replace(POSE, x=253.0),
             dataclasses.replace(POSE, yaw_rad=math.pi / 2)]
    gt = run(table, DetectionNoise.perfect(), poses=poses).gt
    # Centred, 4.5 m x 1.8 m along the image; 3 m of drift east moves it 3 m left in the image.
    for k, (cu, cv, w, h) in enumerate([(1920.0, 1080 + 1.75 / GSD_M, 4.5 / GSD_M, 1.8 / GSD_M),
                                        (1920 - 3.0 / GSD_M, 1080 + 1.75 / GSD_M, 4.5 / GSD_M,
                                         1.8 / GSD_M),
                                        (1920 + 1.75 / GSD_M, 1080.0, 1.8 / GSD_M,
                                         4.5 / GSD_M)]):
        x, y, bw, bh = gt.xywh()[k]
        assert (x + bw / 2, y + bh / 2, bw, bh) == pytest.approx((cu, cv, w, h), abs=0.02)
    assert np.array_equal(gt.frame, [1, 2, 3]) and np.all(gt.visibility == 1.0)


def test_misses_happen_at_the_requested_rate():
    vehicles = [(170.0 + 8.0 * i, LANES[i % 4], 0.0) for i in range(20)]
    times = np.round(np.arange(500) * 0.1, 6)
    out = run(parked(vehicles, times), dataclasses.replace(NO_FP, miss_prob=0.2))
    assert len(out.gt) == 20 * 500
    assert 1.0 - len(out.det) / len(out.gt) == pytest.approx(0.2, abs=0.025)


def test_vehicles_under_canopy_are_missed_and_half_covered_ones_often():
    radius_m = math.sqrt(4.5 * 1.8 / math.pi)  # the vehicle disc the scene uses
    # Canopy cover (R + r - dist) / 2r: 1 for the first car, 0.4 for the second, 0 for the third.
    trees = np.array([[200.0, -5.25, 6.0], [300.0, -5.25 - (4.0 + 0.2 * radius_m), 4.0]])
    vehicles = [(200.0, -5.25, 0.0), (300.0, -5.25, 0.0), (250.0, 1.75, math.pi)]
    times = np.round(np.arange(600) * 0.1, 6)
    out = run(parked(vehicles, times), NO_FP, scene=Scene(ROAD, trees))
    hits = {v: np.sum(out.det_vehicle == v) / 600 for v in (1, 2, 3)}
    assert hits[1] == 0.0
    # Occlusion ramps from 0 at cover 0.2 to 1 at 0.6: half the hits at 0.4.
    assert hits[2] == pytest.approx(0.5 * 0.97, abs=0.06)
    assert hits[3] == pytest.approx(0.97, abs=0.025)
    visibility = {out.gt_to_vehicle[i]: v for i, v in zip(out.gt.id, out.gt.visibility)}
    assert visibility == pytest.approx({1: 0.0, 2: 0.6, 3: 1.0}, abs=1e-3)
    occluded = out.det.conf[out.det_vehicle == 2]
    clear = out.det.conf[out.det_vehicle == 3]
    assert np.mean(occluded < 0.5) > np.mean(clear < 0.5) + 0.3


def test_vehicles_cut_by_the_frame_edge_get_clipped_boxes_or_are_not_detected():
    inside_x = 250.0 + 1900.0 * GSD_M  # centre 20 px inside the right edge
    vehicles = [(inside_x, -1.75, 0.0), (250.0 + 1930.0 * GSD_M, 1.75, 0.0), (250.0, -5.25, 0.0)]
    table = parked(vehicles, np.array([0.0]))
    out = run(table, dataclasses.replace(DetectionNoise.perfect(), min_visible=0.5))
    assert sorted(out.gt_to_vehicle.values()) == [1, 3]  # the second's centre is outside
    cut = out.det.select(out.det_vehicle == 1)
    x, _, w, _ = cut.xywh()[0]
    assert x + w == pytest.approx(3840.0)
    assert w == pytest.approx(20.0 + 2.25 / GSD_M, abs=0.02)  # not the full 86.4 px
    fraction = w * GSD_M / 4.5
    gt_vis = out.gt.visibility[[out.gt_to_vehicle[i] == 1 for i in out.gt.id]]
    assert gt_vis == pytest.approx([fraction], abs=1e-3)
    strict = run(table, dataclasses.replace(DetectionNoise.perfect(), min_visible=0.8))
    assert sorted(strict.det_vehicle.tolist()) == [3]
    assert len(strict.gt) == 2


def test_jitter_and_scores_look_like_a_detector():
    vehicles = [(170.0 + 8.0 * i, LANES[i % 4], 0.0) for i in range(20)]
    times = np.round(np.arange(300) * 0.1, 6)
    table = parked(vehicles, times)
    noise = dataclasses.replace(NO_FP, miss_prob=0.0)
    out = run(table, noise)
    truth = run(table, DetectionNoise.perfect())
    key = out.det.frame * 100 + out.det_vehicle
    ref_key = truth.det.frame * 100 + truth.det_vehicle
    dx = out.det.x[np.argsort(key)] - truth.det.x[np.argsort(ref_key)]
    expected = noise.box_jitter_px + noise.box_jitter_rel * 4.5 / GSD_M
    assert np.std(dx) == pytest.approx(expected, rel=0.1)
    assert abs(np.mean(dx)) < 0.2
    conf = out.det.conf
    assert conf.min() >= 0.1 and conf.max() <= 0.95
    assert np.mean(conf < 0.5) == pytest.approx(noise.low_conf_prob, abs=0.03)
    assert 0.7 < np.mean(conf[conf >= 0.5]) < 0.85


def test_false_positives_come_at_the_requested_rate_on_the_road_with_low_scores():
    noise = dataclasses.replace(DetectionNoise(), false_positive_rate=2.0)
    times = np.round(np.arange(1000) * 0.1, 6)
    out = run(TrajectoryTable.empty(), noise, times=times)
    assert len(out.gt) == 0 and np.all(out.det_vehicle == -1)
    assert len(out.det) / 1000 == pytest.approx(2.0, abs=0.15)
    boxes = out.det.xywh()
    assert np.all((boxes[:, 0] >= 0) & (boxes[:, 0] + boxes[:, 2] <= 3840))
    centres = NadirCamera(CAMERA, POSE).pixel_to_ground(boxes[:, :2] + boxes[:, 2:] / 2)
    assert np.abs(centres[:, 1]).max() <= 7.0 + noise.fp_road_margin_m + 0.01
    assert np.mean(out.det.conf >= 0.5) == pytest.approx(noise.fp_high_conf_prob, abs=0.04)
    assert set(out.det.class_id.tolist()) == {COCO_CLASS_IDS["car"]}


def moving_fleet() -> TrajectoryTable:
    """Cars driving through the view both ways, some entering late."""
    times = np.round(np.arange(0.0, 20.0, 0.1), 6)
    rows = []
    for vid, (t0, lane, speed) in enumerate([(0.0, -1.75, 15.0), (2.0, -5.25, 12.0),
                                             (1.0, 1.75, 14.0), (5.0, 5.25, 16.0)], start=1):
        direction = 1.0 if lane < 0 else -1.0
        for t in times[times >= t0]:
            x = 250.0 - direction * 140.0 + direction * speed * (t - t0)
            rows.append((t, vid, x, lane, 0.0 if direction > 0 else math.pi, speed))
    a = np.array(rows)
    n = len(a)
    return TrajectoryTable.from_unsorted(
        t=a[:, 0], vehicle_id=a[:, 1].astype(int), x=a[:, 2], y=a[:, 3], heading=a[:, 4],
        speed=a[:, 5], length=np.full(n, 4.5), width=np.full(n, 1.8),
        vehicle_class=np.full(n, "car"), lane=np.zeros(n, dtype=int), colour=np.zeros((n, 3)))


def test_gt_ids_are_stable_per_vehicle_and_numbered_from_one_by_first_appearance():
    table = moving_fleet()
    out = run(table, DetectionNoise())
    assert out.gt.frame.min() >= 1 and out.gt.frame.max() <= len(table.times())
    assert sorted(out.gt_to_vehicle) == list(range(1, len(out.gt_to_vehicle) + 1))
    assert sorted(out.gt_to_vehicle.values()) == [1, 2, 3, 4]
    first_frame = {i: out.gt.frame[out.gt.id == i].min() for i in out.gt_to_vehicle}
    assert [first_frame[i] for i in sorted(first_frame)] == sorted(first_frame.values())
    for frame, visible in enumerate(out.visible_vehicles, start=1):
        ids = out.gt.id[out.gt.frame == frame]
        assert [out.gt_to_vehicle[i] for i in ids] == visible.tolist()
    # A detection's vehicle is one the gt of that frame holds.
    for frame, vehicle in zip(out.det.frame, out.det_vehicle):
        assert vehicle == -1 or vehicle in out.visible_vehicles[frame - 1]


def test_the_same_seed_gives_the_same_files_and_another_seed_others():
    table = moving_fleet()
    a, b, c = run(table, DetectionNoise(), 5), run(table, DetectionNoise(), 5), run(
        table, DetectionNoise(), 6)
    for name in ("frame", "x", "y", "w", "h", "conf", "class_id"):
        assert np.array_equal(getattr(a.det, name), getattr(b.det, name))
    assert np.array_equal(a.gt.xywh(), c.gt.xywh())  # the truth does not depend on the seed
    assert len(a.det) != len(c.det) or not np.array_equal(a.det.xywh(), c.det.xywh())


def test_frames_without_trajectory_rows_are_empty_but_numbered():
    table = parked([(250.0, -1.75, 0.0)], np.array([0.0, 0.2]))
    out = run(table, DetectionNoise.perfect(), times=np.array([0.0, 0.1, 0.2]))
    assert out.gt.frame.tolist() == [1, 3]
    assert [v.tolist() for v in out.visible_vehicles] == [[1], [], [1]]


def test_written_files_read_back(tmp_path):
    out = run(moving_fleet(), DetectionNoise())
    root = write_drone_output(out, tmp_path)
    assert root == tmp_path / "uav2"
    det, gt = read_mot(root / "det" / "det.txt"), read_mot(root / "gt" / "gt.txt")
    for name in ("frame", "id", "x", "y", "w", "h", "conf", "class_id", "visibility"):
        assert np.array_equal(getattr(det, name), getattr(out.det, name)), name
        assert np.array_equal(getattr(gt, name), getattr(out.gt, name)), name
    lines = (root / "gt" / "gt_to_vehicle.csv").read_text().splitlines()
    assert lines[0] == "gt_id,vehicle_id"
    assert {int(g): int(v) for g, v in (line.split(",") for line in lines[1:])} == \
        out.gt_to_vehicle
    assert "frameRate=10\n" in (root / "seqinfo.ini").read_text()
    times = (root / "frame_times.csv").read_text().splitlines()
    assert times[1] == "1,0.0" and len(times) == len(out.frame_times) + 1


def test_a_pose_per_frame_is_required():
    table = parked([(250.0, -1.75, 0.0)], np.array([0.0, 0.1]))
    with pytest.raises(ValueError, match="1 poses for 2 frame times"):
        run(table, DetectionNoise(), poses=[POSE])


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"miss_prob": 1.5}, "miss_prob"),
    ({"box_jitter_px": -1.0}, "box_jitter_px"),
    ({"occlusion_onset_cover": 0.7}, "occlusion_onset_cover"),
    ({"conf_low_range": (0.6, 0.2)}, "conf_low_range"),
    ({"false_positive_rate": math.inf}, "false_positive_rate"),
])
def test_bad_noise_parameters_are_named(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DetectionNoise(**kwargs)
