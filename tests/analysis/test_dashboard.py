"""The dashboard's drawing: polygons where the ground puts them, boxes in the ID's colour."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.colours import gid_colour
from analysis.dashboard import DashboardStyle, VehicleBox, crop_to_road, draw_tile, mosaic
from handover.camera import CameraSpec, NadirCamera, Pose

CAMERA = NadirCamera(CameraSpec(3840, 2160, 84.0), Pose(100.0, 0.0, 111.0, 0.0))


def test_overlap_polygon_and_boxes_land_where_the_ground_and_the_camera_put_them():
    style = DashboardStyle(tile_size=(960, 240))
    image = np.zeros((540, 960, 3), np.uint8)
    square = np.array([[140.0, -7.0], [180.0, -7.0], [180.0, 7.0], [140.0, 7.0]])
    box = VehicleBox((1800.0, 1000.0, 1900.0, 1040.0), "uav1-3", 3, 50.0, 90.0, True)
    draw_tile(image, CAMERA, "uav1", [box], [square], [], style)
    centre = (CAMERA.ground_to_pixel(np.array([[160.0, 0.0]]))[0] / 4).astype(int)
    pixel = image[centre[1], centre[0]]
    assert pixel[0] > 40 and pixel[1] > 40 and pixel[2] < 5  # yellow tint, no blue
    assert image[10, 10].tolist() == [0, 0, 0]  # outside: untouched
    colour = [round(255 * c) for c in gid_colour("uav1-3")]
    edge = image[1000 // 4, (1800 // 4 + 1900 // 4) // 2].tolist()
    assert edge == colour  # the box's top edge, at a quarter of the camera's pixels
    tile = crop_to_road(image, CAMERA, np.array([[100.0, 0.0]]), "uav1", style)
    assert tile.shape == (240, 960, 3)
    assert np.array_equal(tile[200], image[150 + 200])  # centred on the road: rows 150..390


def test_mosaic_stacks_tiles_under_the_header_and_refuses_other_sizes():
    style = DashboardStyle(tile_size=(64, 64), columns=2, header_px=20)
    tiles = [np.full((64, 64, 3), v, np.uint8) for v in (10, 20, 30)]
    out = mosaic(tiles, "t = 1 s", style)
    assert out.shape == (20 + 2 * 64, 128, 3)
    assert out[20 + 64 + 5, 5].tolist() == [30, 30, 30]  # third tile: second row, left
    with pytest.raises(ValueError, match="want 64x64"):
        mosaic([np.zeros((32, 64, 3), np.uint8)], "", style)
    with pytest.raises(ValueError, match="tile_size"):
        DashboardStyle(tile_size=(65, 64))
