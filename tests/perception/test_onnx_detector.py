"""The ONNX YOLO detector against tiny graphs built here, whose output is known exactly."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper
from onnx_graphs import columns, constant_model

from perception.onnx_detector import (
    DetectorParams,
    FrameError,
    ModelError,
    OnnxDetector,
    TileGrid,
    select_providers,
)
from perception.class_map import VEHICLE_CLASS_IDS, vehicle_columns
from perception.yolo_decode import contained_in_other, letterbox, nms, parse_class_names

VISDRONE = ("pedestrian", "people", "bicycle", "car", "van", "truck", "tricycle",
            "awning-tricycle", "bus", "motor")


def frame(w=1280, h=720) -> np.ndarray:
    return np.full((h, w, 3), 90, np.uint8)


def test_coco_model_decodes_nms_and_maps_back_to_the_frame(tmp_path):
    # 640 input, 1280x720 frame: scale 0.5, 140 px of padding above and below.
    out = columns(80, [
        (100, 200, 40, 20, 2, 0.90),   # car
        (102, 201, 40, 20, 2, 0.80),   # the same car again: suppressed
        (104, 202, 40, 20, 7, 0.70),   # a truck on it: another class, kept
        (300, 300, 30, 30, 2, 0.20),   # below the 0.25 confidence
        (400, 400, 10, 20, 0, 0.95),   # a person: not a vehicle
        (500, 320, 60, 30, 5, 0.60),   # bus
    ])
    det = OnnxDetector(constant_model(tmp_path / "coco.onnx", out), threads=1).detect(frame())
    assert det.class_id.tolist() == [2, 7, 5]
    np.testing.assert_allclose(det.confidence, [0.9, 0.7, 0.6], rtol=1e-6)
    np.testing.assert_allclose(det.xyxy[0], [(100 - 20) * 2, (200 - 10 - 140) * 2,
                                             (100 + 20) * 2, (200 + 10 - 140) * 2])
    np.testing.assert_allclose(det.xyxy[2], [940, 330, 1060, 390])


def test_visdrone_model_with_another_class_count_and_input_size(tmp_path):
    # 10 classes, input 320 x 480 (H x W); a 960x640 frame fits at scale 0.5, 0 / 0 padding.
    out = columns(10, [(100, 100, 20, 10, 3, 0.9), (200, 100, 20, 10, 4, 0.8),
                       (300, 100, 20, 10, 0, 0.9), (400, 100, 8, 8, 9, 0.9),
                       (100, 250, 40, 12, 8, 0.5)])
    path = constant_model(tmp_path / "visdrone.onnx", out, (1, 3, 320, 480), VISDRONE)
    detector = OnnxDetector(path)
    assert detector.input_hw == (320, 480) and detector.class_names == VISDRONE
    det = detector.detect(frame(960, 640))
    # car and van are both cars; pedestrian and motor are dropped; bus is kept.
    assert det.class_id.tolist() == [2, 2, 5]
    np.testing.assert_allclose(det.xyxy[1], [380, 190, 420, 210])
    with_motor = OnnxDetector(path, DetectorParams(include_motorcycles=True)).detect(
        frame(960, 640))
    assert VEHICLE_CLASS_IDS["motorcycle"] in with_motor.class_id.tolist()


def test_free_input_size_is_letterboxed_to_the_long_side_on_the_stride(tmp_path):
    # 1280x720 at 1280 px: input 736 x 1280, 8 px of padding on top.
    out = columns(4, [(640, 108, 30, 12, 0, 0.9)])
    path = constant_model(tmp_path / "free.onnx", out, (1, 3, "height", "width"),
                          ("car", "van", "truck", "bus"))
    detector = OnnxDetector(path)
    assert detector.input_hw is None
    det = detector.detect(frame())
    np.testing.assert_allclose(det.xyxy, [[625, 94, 655, 106]])


def test_tiles_cover_the_frame_and_offset_their_boxes(tmp_path):
    grid = TileGrid(2, 2, overlap_px=256)
    slices = grid.slices(3840, 2160)
    assert slices == [(0, 0, 2048, 1208), (1792, 0, 3840, 1208),
                      (0, 952, 2048, 2160), (1792, 952, 3840, 2160)]
    # A box in the same place of every slice's input lands once per slice, shifted by the
    # slice's origin (the slices have the same size, so the same letterbox).
    out = columns(4, [(640, 640, 40, 20, 0, 0.9)])
    path = constant_model(tmp_path / "tile.onnx", out, (1, 3, 1280, 1280),
                          ("car", "van", "truck", "bus"))
    det = OnnxDetector(path, DetectorParams(tiles=grid)).detect(frame(3840, 2160))
    assert len(det) == 4
    centres = det.centres[np.lexsort(det.centres.T[::-1])]
    np.testing.assert_allclose(centres[1] - centres[0], [0, 952], atol=1e-6)
    np.testing.assert_allclose(centres[2] - centres[0], [1792, 0], atol=1e-6)


def test_cut_boxes_seen_whole_in_another_slice_are_dropped():
    xyxy = np.array([[100, 100, 160, 120], [130, 100, 160, 120], [400, 100, 430, 120.0]])
    cut = np.array([False, True, True])
    dup = contained_in_other(xyxy, cut, np.array([2, 2, 2]), 0.6)
    assert dup.tolist() == [False, True, False]
    assert not contained_in_other(xyxy, cut, np.array([2, 7, 2]), 0.6).any()


def naive_nms(xyxy, scores, classes, thr):
    keep = []
    for i in np.argsort(-scores, kind="stable"):
        ok = True
        for j in keep:
            if classes[i] != classes[j]:
                continue
            wh = np.clip(np.minimum(xyxy[i, 2:], xyxy[j, 2:])
                         - np.maximum(xyxy[i, :2], xyxy[j, :2]), 0, None)
            inter = wh.prod()
            union = np.prod(xyxy[i, 2:] - xyxy[i, :2]) + np.prod(xyxy[j, 2:] - xyxy[j, :2])
            if inter / (union - inter) > thr:
                ok = False
                break
        if ok:
            keep.append(i)
    return keep


def test_vectorised_nms_equals_the_greedy_reference():
    rng = np.random.default_rng(4)
    for _ in range(20):
        n = int(rng.integers(1, 60))
        xy = rng.uniform(0, 200, (n, 2))
        xyxy = np.hstack([xy, xy + rng.uniform(5, 60, (n, 2))])
        scores, classes = rng.random(n), rng.integers(0, 3, n)
        assert nms(xyxy, scores, classes, 0.45).tolist() == naive_nms(xyxy, scores, classes, 0.45)


def test_class_names_of_ultralytics_metadata():
    text = "{0: 'pedestrian', 1: 'people', 2: 'bicycle', 3: 'car', 4: 'van', 5: 'truck'}"
    assert parse_class_names(text)[4] == "van"
    cols, ids = vehicle_columns(VISDRONE, include_motorcycles=False)
    assert cols.tolist() == [3, 4, 5, 8] and ids.tolist() == [2, 2, 7, 5]
    with pytest.raises(ValueError, match="0..nc-1"):
        parse_class_names("{1: 'car'}")


def test_letterbox_keeps_the_aspect_ratio_with_grey_padding():
    image, box = letterbox(frame(1280, 720), (640, 640))
    assert image.shape == (640, 640, 3) and (box.scale, box.pad_x, box.pad_y) == (0.5, 0, 140)
    assert (image[:140] == 114).all() and (image[140:500] == 90).all()


def test_a_bad_model_file_is_named_with_what_was_expected(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model at all")
    with pytest.raises(ModelError, match=r"junk\.onnx.*expected input 1x3xHxW"):
        OnnxDetector(junk)
    with pytest.raises(ModelError, match=r"missing\.onnx: no such model file"):
        OnnxDetector(tmp_path / "missing.onnx")


def test_unexpected_output_shapes_are_refused(tmp_path):
    # Transposed (1, N, 84), and a 2-D output.
    path = constant_model(tmp_path / "transposed.onnx", np.zeros((1, 100, 84), np.float32))
    with pytest.raises(ModelError, match=r"transposed\.onnx: .*no 'names'"):
        OnnxDetector(path)
    path = constant_model(tmp_path / "names.onnx", np.zeros((1, 100, 84), np.float32),
                          names=VISDRONE)
    with pytest.raises(ModelError, match=r"names\.onnx: output has 100 rows.*4 \+ 10"):
        OnnxDetector(path)
    path = constant_model(tmp_path / "flat.onnx", np.zeros((84, 100), np.float32))
    with pytest.raises(ModelError, match=r"flat\.onnx: output shapes \[\[84, 100\]\]"):
        OnnxDetector(path)
    path = constant_model(tmp_path / "people.onnx", columns(2, []), names=("person", "dog"))
    with pytest.raises(ModelError, match="no vehicle class"):
        OnnxDetector(path)


def test_a_graph_that_cannot_take_the_input_names_the_file(tmp_path):
    # Free input axes declared, but a Reshape to 1 x 12 x 1024 that only fits a 64x64 image.
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, "h", "w"])
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 12, 1024])
    shape = numpy_helper.from_array(np.array([1, 12, 1024], np.int64), "shape")
    graph = helper.make_graph([helper.make_node("Reshape", ["images", "shape"], ["output0"])],
                              "rigid", [images], [out], [shape])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    entry = model.metadata_props.add()
    entry.key, entry.value = "names", repr(dict(enumerate(["car"] * 8)))
    path = tmp_path / "rigid.onnx"
    onnx.save(model, str(path))
    with pytest.raises(ModelError, match=r"rigid\.onnx: inference on a \[736, 1280, 3\] input"):
        OnnxDetector(path).detect(frame())


def test_an_unreadable_frame_is_refused(tmp_path):
    path = constant_model(tmp_path / "m.onnx", columns(80, [(1, 1, 1, 1, 2, 0.9)]))
    detector = OnnxDetector(path)
    for bad in (None, np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32),
                np.zeros((0, 10, 3), np.uint8)):
        with pytest.raises(FrameError, match=r"\(H, W, 3\) uint8"):
            detector.detect(bad)


def test_providers_prefer_tensorrt_then_cuda_then_cpu():
    assert select_providers(["CPUExecutionProvider", "CUDAExecutionProvider",
                             "TensorrtExecutionProvider"]) == [
        "TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]
    assert select_providers(["AzureExecutionProvider", "CPUExecutionProvider"]) == [
        "CPUExecutionProvider"]


def test_params_name_bad_values():
    with pytest.raises(ValueError, match="conf_threshold"):
        DetectorParams(conf_threshold=1.5)
    with pytest.raises(ValueError, match="overlap_px"):
        TileGrid(2, 2, -1)
