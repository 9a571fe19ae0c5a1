"""``skyrelay detect``: files, folders and videos in, YOLO txt and JSON out, one-line errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from skyrelay.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "perception"))
from onnx_graphs import columns, constant_model  # noqa: E402

VEHICLES = ("car", "van", "truck", "bus")


@pytest.fixture()
def model(tmp_path):
    # A car and a bus at fixed input pixels of a 640 x 640 model.
    out = columns(4, [(160, 320, 64, 32, 0, 0.9), (480, 160, 40, 120, 3, 0.6)])
    return constant_model(tmp_path / "two.onnx", out, names=VEHICLES)


def write_image(path: Path, w=640, h=640) -> Path:
    cv2.imwrite(str(path), np.full((h, w, 3), 100, np.uint8))
    return path


def test_save_txt_round_trips_the_boxes_in_ultralytics_lines(tmp_path, model, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for name in ("a.jpg", "b.png"):
        write_image(folder / name, 1280, 1280)  # scale 0.5 into the 640 input
    (folder / "notes.txt").write_text("not an image")
    assert main(["detect", str(folder), "--model", str(model), "--save-txt",
                 str(tmp_path / "labels")]) == 0
    assert sorted(p.name for p in (tmp_path / "labels").iterdir()) == ["a.txt", "b.txt"]
    rows = np.loadtxt(tmp_path / "labels" / "a.txt", ndmin=2)
    # cls cx cy w h conf, normalised: the input's pixels / 640.
    np.testing.assert_allclose(rows, [[2, 0.25, 0.5, 0.1, 0.05, 0.9],
                                      [5, 0.75, 0.25, 0.0625, 0.1875, 0.6]], atol=1e-5)
    out = capsys.readouterr().out
    assert "a: 2 vehicles" in out and "2 images" in out


def test_json_prints_one_object_per_image_with_its_scale(tmp_path, model, capsys):
    image = write_image(tmp_path / "one.jpg")
    assert main(["detect", str(image), "--model", str(model), "--json", "--gsd", "0.05",
                 "--model-gsd", "0.1"]) == 0
    record = json.loads(capsys.readouterr().out.strip())
    assert record["image"] == "one" and record["scale"] == 0.5 and record["tiles"] == 1
    assert [b["class"] for b in record["boxes"]] == ["car", "bus"]
    # Letterboxed at 0.5 into 640 x 640: 160 px of padding each side; the car's left half
    # falls in the padding and is clipped off.
    np.testing.assert_allclose(record["boxes"][0]["xyxy"], [0, 288, 64, 352], atol=0.1)


def test_a_video_gives_a_txt_per_frame(tmp_path, model):
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (640, 640))
    for _ in range(3):
        writer.write(np.full((640, 640, 3), 80, np.uint8))
    writer.release()
    assert main(["detect", str(video), "--model", str(model), "--save-txt",
                 str(tmp_path / "labels"), "--out", str(tmp_path / "boxes.mp4")]) == 0
    assert sorted(p.name for p in (tmp_path / "labels").iterdir()) == [
        "clip_1.txt", "clip_2.txt", "clip_3.txt"]
    assert (tmp_path / "boxes.mp4").stat().st_size > 0


def test_a_model_of_another_task_is_one_line_and_exit_2(tmp_path, capsys):
    pose = constant_model(tmp_path / "pose.onnx", columns(4, []), names=VEHICLES,
                          metadata={"task": "pose"})
    image = write_image(tmp_path / "x.jpg")
    assert main(["detect", str(image), "--model", str(pose)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "a pose model (task=pose): skyrelay needs a detection export" in err


@pytest.mark.parametrize("value, words", [("car=99", "the model has no class '99'"),
                                          ("plane=2", "class map entry 'plane=2'"),
                                          ("car", "class map entry 'car'")])
def test_a_bad_classes_value_is_one_line_and_exit_2(tmp_path, model, capsys, value, words):
    image = write_image(tmp_path / "x.jpg")
    assert main(["detect", str(image), "--model", str(model), "--classes", value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err


def test_gsd_flags_are_checked(tmp_path, model, capsys):
    image = write_image(tmp_path / "x.jpg")
    assert main(["detect", str(image), "--model", str(model), "--altitude", "100"]) == 2
    assert "--altitude and --hfov go together" in capsys.readouterr().err
    assert main(["detect", str(image), "--model", str(model), "--gsd", "0"]) == 2
    assert "--gsd must be in (0, 10)" in capsys.readouterr().err
    # 640 px across 2 * 100 m * tan(45 deg): 0.3125 m per pixel, 3.125x the model's 0.1:
    # enlarged, in tiles of 640 / 3.125 = 204 frame pixels.
    assert main(["detect", str(image), "--model", str(model), "--altitude", "100", "--hfov",
                 "90", "--model-gsd", "0.1", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["scale"] == pytest.approx(3.125) and record["tiles"] == 25
