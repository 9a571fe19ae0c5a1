"""The nadir renderer: size, determinism, vehicles where their boxes say, canopies on top, MP4."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.road import RoadFrame
from sim_fleet.render.frames import (
    NadirRenderer,
    RenderStyle,
    render_frame,
    vehicle_boxes,
    vehicle_visibility,
)
from sim_fleet.render.scene import Scene
from sim_fleet.traffic.trajectories import DEFAULT_DIMENSIONS_M, TrajectoryTable
from sim_fleet.render.video import VideoWriteError, write_mp4

SPEC = CameraSpec(3840, 2160, 84.0)
SIZE = (480, 270)
ROAD = RoadFrame(np.array([[-100.0, 0.0], [300.0, 0.0]]), 14.0)
SIDE = RoadFrame(np.array([[110.0, 60.0], [110.0, 0.0]]), 7.0)
STYLE = RenderStyle()
POSE = Pose(97.0, 0.0, 60.0, 0.0)  # footprint about 108 m x 61 m, 0.23 m per pixel at SIZE


def table(rows: list[tuple[str, float, float, float]],
          colour: tuple[int, int, int] = (235, 235, 235)) -> TrajectoryTable:
    """Vehicles ``(class, x, y, heading)`` at t = 0."""
    n = len(rows)
    cls = [r[0] for r in rows]
    return TrajectoryTable(
        t=np.zeros(n), vehicle_id=np.arange(n), x=[r[1] for r in rows], y=[r[2] for r in rows],
        heading=[r[3] for r in rows], speed=np.zeros(n),
        length=[DEFAULT_DIMENSIONS_M[c][0] for c in cls],
        width=[DEFAULT_DIMENSIONS_M[c][1] for c in cls], vehicle_class=np.array(cls),
        lane=np.zeros(n, np.int64), colour=np.tile(colour, (n, 1)))


FLEET = table([("car", 90.0, -5.25, 0.0), ("van", 100.0, -1.75, 0.1),
               ("truck", 80.0, 1.75, np.pi), ("bus", 110.0, 5.25, np.pi),
               ("motorcycle", 70.0, -1.75, 0.0)])
NO_TREES = Scene(ROAD, np.zeros((0, 3)))


def frame(vehicles: TrajectoryTable, scene: Scene = NO_TREES, style: RenderStyle = STYLE,
          pose: Pose = POSE, t: float = 5.0, seed: int = 3) -> np.ndarray:
    return render_frame(NadirCamera(SPEC, pose), scene, vehicles, t, style, SIZE, rng_seed=seed)


def changed(a: np.ndarray, b: np.ndarray, threshold: int = 12) -> np.ndarray:
    return np.abs(a.astype(int) - b.astype(int)).max(axis=2) > threshold


def box_slice(box: np.ndarray) -> tuple[slice, slice]:
    x0, y0, x1, y1 = box
    return slice(int(np.floor(y0)), int(np.ceil(y1))), slice(int(np.floor(x0)), int(np.ceil(x1)))


def test_frame_has_the_requested_size_and_dtype():
    img = frame(FLEET)
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    small = CameraSpec(64, 36, 84.0)
    native = render_frame(NadirCamera(small, POSE), NO_TREES, FLEET, 0.0, STYLE, rng_seed=0)
    assert native.shape == (36, 64, 3)


def test_same_seed_and_time_give_the_same_frame_and_others_do_not():
    a = frame(FLEET)
    assert np.array_equal(a, frame(FLEET))
    assert not np.array_equal(a, frame(FLEET, t=6.0))
    assert not np.array_equal(a, frame(FLEET, seed=4))


def test_clouds_drift_with_the_wind_and_the_light_changes_slowly():
    quiet = replace(STYLE, sensor_noise_dn=0.0, light_amplitude=0.0, cloud_count=30,
                    cloud_darkness=0.45)
    still = replace(quiet, wind_mps=(0.0, 0.0))
    assert np.array_equal(frame(FLEET, style=still, t=0.0), frame(FLEET, style=still, t=60.0))
    moved = np.abs(frame(FLEET, style=quiet, t=0.0).astype(int)
                   - frame(FLEET, style=quiet, t=60.0)).mean()
    assert moved > 1.0
    light = replace(STYLE, sensor_noise_dn=0.0, cloud_count=0, light_amplitude=0.2)
    means = [frame(FLEET, style=light, t=t).mean() for t in np.arange(4) * light.light_period_s / 4]
    assert max(means) / min(means) > 1.15
    assert frame(FLEET, style=light, t=0.0).mean() == pytest.approx(
        frame(FLEET, style=light, t=0.5).mean(), rel=0.01)


def test_a_cached_canvas_gives_the_frame_a_fresh_render_gives():
    renderer = NadirRenderer(NO_TREES, STYLE, 3)
    jitter = [(0.0, 0.0, 0.0), (0.3, -0.2, 0.004), (-0.25, 0.3, -0.005), (0.1, 0.1, 0.002)]
    frames = [renderer.render(NadirCamera(SPEC, replace(POSE, x=POSE.x + dx, y=dy, yaw_rad=yaw)),
                              FLEET, 5.0, SIZE) for dx, dy, yaw in jitter]
    assert renderer.canvases_painted == 1  # the drift and yaw jitter reuse one canvas
    dx, dy, yaw = jitter[2]
    fresh = frame(FLEET, pose=replace(POSE, x=POSE.x + dx, y=dy, yaw_rad=yaw))
    assert np.array_equal(frames[2], fresh)


def test_vehicles_change_the_pixels_in_their_boxes_and_nowhere_far_from_them():
    empty = frame(FLEET[np.zeros(len(FLEET), bool)])
    img = frame(FLEET)
    diff = changed(img, empty)
    xyxy, visible = vehicle_boxes(NadirCamera(SPEC, POSE), FLEET, SIZE)
    assert np.all(visible == 1.0)
    near = np.zeros(diff.shape, bool)
    pad_px = 12  # shadows and their blur: a few metres
    for box in xyxy:
        rows, cols = box_slice(box)
        assert diff[rows, cols].mean() > 0.5
        near[max(rows.start - pad_px, 0):rows.stop + pad_px,
             max(cols.start - pad_px, 0):cols.stop + pad_px] = True
    assert not np.any(img[~near] != empty[~near])


def test_boxes_match_the_drawn_outlines():
    no_shadow = replace(STYLE, vehicles=replace(STYLE.vehicles, shadow_strength=0.0))
    vehicles = table([("car", 95.0, -5.25, 0.6), ("truck", 105.0, 1.75, 2.5)], (200, 40, 40))
    diff = changed(frame(vehicles, style=no_shadow),
                   frame(vehicles[np.zeros(2, bool)], style=no_shadow), threshold=30)
    xyxy, _ = vehicle_boxes(NadirCamera(SPEC, POSE), vehicles, SIZE)
    for box in xyxy:
        rows, cols = box_slice(box + np.array([-3, -3, 3, 3]))
        ys, xs = np.nonzero(diff[rows, cols])
        drawn = np.array([xs.min() + cols.start, ys.min() + rows.start,
                          xs.max() + cols.start + 1, ys.max() + rows.start + 1])
        assert np.all(np.abs(drawn - box) <= 1.0), (drawn, box)


def test_a_vehicle_under_a_canopy_is_mostly_hidden():
    car = table([("car", 100.0, -5.25, 0.0)], (200, 30, 30))
    none = car[np.zeros(1, bool)]
    shaded = Scene(ROAD, np.array([[100.0, -6.0, 5.0]]))
    camera = NadirCamera(SPEC, POSE)
    rows, cols = box_slice(vehicle_boxes(camera, car, SIZE)[0][0])
    hidden = changed(frame(car, shaded), frame(none, shaded))[rows, cols].mean()
    seen = changed(frame(car), frame(none))[rows, cols].mean()
    assert hidden < 0.1 and seen > 0.7
    assert vehicle_visibility(camera, shaded, car, SIZE)[0] < 0.4
    assert vehicle_visibility(camera, NO_TREES, car, SIZE)[0] == 1.0


def test_boxes_clip_at_the_frame_edge():
    camera = NadirCamera(SPEC, POSE)
    left_edge_x = float(camera.pixel_to_ground(np.array([[0.0, 1080.0]]))[0, 0])
    vehicles = table([("bus", left_edge_x, -5.25, 0.0), ("car", 100.0, -1.75, 0.0),
                      ("car", left_edge_x - 30.0, 1.75, 0.0)])
    xyxy, visible = vehicle_boxes(camera, vehicles, SIZE)
    assert xyxy[0, 0] == 0.0 and 0.4 < visible[0] < 0.6  # half of the bus is outside
    assert visible[1] == 1.0 and visible[2] == 0.0
    assert np.all((xyxy >= 0.0) & (xyxy <= [SIZE[0], SIZE[1]] * 2))
    full, _ = vehicle_boxes(camera, vehicles)  # the camera's own resolution: same share
    assert np.allclose(full / (SPEC.width_px / SIZE[0]), xyxy)


def test_the_side_road_is_drawn():
    camera = NadirCamera(SPEC, POSE)
    u, v = camera.ground_to_pixel(np.array([[110.0, 25.0]]))[0] * (SIZE[0] / SPEC.width_px)
    with_side = render_frame(camera, NO_TREES, FLEET, 5.0, STYLE, SIZE, rng_seed=3,
                             extra_roads=[SIDE])
    grass, asphalt = frame(FLEET)[int(v), int(u)], with_side[int(v), int(u)]
    assert grass[1] > grass[2] + 15  # green
    assert abs(int(asphalt[1]) - int(asphalt[2])) < 15  # grey


def test_style_names_a_bad_value():
    with pytest.raises(ValueError, match="sun_elevation_deg"):
        RenderStyle(sun_elevation_deg=0.0)
    with pytest.raises(ValueError, match="out_size"):
        render_frame(NadirCamera(SPEC, POSE), NO_TREES, FLEET, 0.0, STYLE, (0, 10), rng_seed=0)


def test_video_reads_back_with_its_frame_count_and_size(tmp_path):
    renderer = NadirRenderer(NO_TREES, STYLE, 3)
    frames = [renderer.render(NadirCamera(SPEC, replace(POSE, x=POSE.x + 0.1 * k)), FLEET,
                              0.1 * k, (160, 90)) for k in range(6)]
    path = tmp_path / "uav1.mp4"
    assert write_mp4(iter(frames), path, 10.0) == 6
    capture = cv2.VideoCapture(str(path))
    read = []
    while True:
        ok, img = capture.read()
        if not ok:
            break
        read.append(img)
    capture.release()
    assert len(read) == 6 and read[0].shape == (90, 160, 3)
    # Colour order survives the round trip (RGB in, BGR in OpenCV's reader).
    assert np.abs(cv2.cvtColor(read[3], cv2.COLOR_BGR2RGB).astype(int) - frames[3]).mean() < 8


def test_video_errors_name_the_path(tmp_path):
    frame_ = np.zeros((90, 160, 3), np.uint8)
    missing = tmp_path / "no" / "such" / "dir.mp4"
    with pytest.raises(VideoWriteError, match="dir.mp4"):
        write_mp4([frame_], missing, 10.0)
    with pytest.raises(ValueError, match="even"):
        write_mp4([np.zeros((91, 160, 3), np.uint8)], tmp_path / "odd.mp4", 10.0)
    with pytest.raises(ValueError, match="no frames"):
        write_mp4([], tmp_path / "empty.mp4", 10.0)
