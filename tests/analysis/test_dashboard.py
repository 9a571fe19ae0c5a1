"""The dashboard's drawing: polygons where the ground puts them, boxes in the ID's colour."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.colours import gid_colour
from analysis.dashboard import (
    DashboardStyle,
    VehicleBox,
    crop_to_road,
    draw_tile,
    legible,
    mosaic,
)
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


def test_labels_are_12_px_text_on_a_dark_halo_and_stay_inside_the_band_and_width():
    style = DashboardStyle(tile_size=(960, 240))
    asphalt = np.full((540, 960, 3), 90, np.uint8)
    # A box at the right edge and near the band's top: the label must move inside both.
    box = VehicleBox((3780.0, 620.0, 3836.0, 660.0), "uav3-12", 12, 53.0, 90.0, True)
    band = (150, 390)
    draw_tile(asphalt, CAMERA, "uav3", [box], [], [], style, rows=band)
    changed = np.flatnonzero((asphalt != 90).any(axis=2).any(axis=0))
    assert changed.max() <= 959 and changed.min() > 960 - 200  # the label ends at the edge
    dark = (asphalt < 40).all(axis=2)  # the halo: black at 70 % over grey 90
    rows = np.flatnonzero(dark.any(axis=1))
    assert band[0] <= rows.min() and rows.max() < band[1]
    colour = np.array(legible(tuple(round(255 * c) for c in gid_colour("uav3-12"))))
    ink = np.abs(asphalt.astype(int) - colour).sum(axis=2) < 60
    ink_rows = np.flatnonzero(ink[rows.min():rows.max() + 1].any(axis=1))
    first_line = ink_rows[ink_rows < ink_rows.min() + style.label_px + 2]
    assert first_line.max() - first_line.min() + 1 >= 12  # the ID's glyphs, at 1:1


def test_dark_id_colours_are_lifted_to_read_on_the_halo_and_light_ones_kept():
    assert legible((255, 215, 0)) == (255, 215, 0)
    lifted = legible((40, 40, 200))
    assert 0.299 * lifted[0] + 0.587 * lifted[1] + 0.114 * lifted[2] >= 149.5
    assert lifted[2] > lifted[0]  # still blue


def test_stopped_shows_for_slow_tracks_and_labels_do_not_overlap_when_there_is_room():
    from analysis.dashboard import label_size, place_label
    from analysis.status import status_word

    assert status_word(0.0, True) == "stopped"  # a track that began standing
    assert status_word(40.0, True) == "moving" and status_word(40.0, False) == "stopped"
    taken: list = []
    size = label_size(["uav1-1", "50 km/h E"], 13)
    spots = [place_label(size, (100, 120, 140, 136), 960, (0, 240), taken) for _ in range(3)]
    assert len(set(spots)) == 3 and len(taken) == 3  # three cars at one place
    ys = sorted(y for _, y in spots)
    assert all(b - a >= size[1] for a, b in zip(ys, ys[1:]))  # no label on another
    with pytest.raises(ValueError, match="label_px"):
        DashboardStyle(label_px=8)
