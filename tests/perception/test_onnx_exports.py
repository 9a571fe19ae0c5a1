"""Every ultralytics detection export a user brings: end-to-end outputs, class maps, names
files, fp16, and the errors that name a model of another task. Tiny graphs built here."""

from __future__ import annotations

import numpy as np
import pytest
from onnx_graphs import columns, constant_model

from perception.class_map import ClassMapError, parse_class_map, read_names_file
from perception.factory import ModelOptions, make_detector, split_spec
from perception.onnx_detector import DetectorParams, ModelError, OnnxDetector

VEHICLES = ("car", "van", "truck", "bus")


def frame(w=640, h=640) -> np.ndarray:
    return np.full((h, w, 3), 90, np.uint8)


def end_to_end(rows: list[tuple[float, float, float, float, float, int]], k: int = 300):
    """Output ``(1, k, 6)``: the rows, then zero rows (no box), as an end2end export pads."""
    out = np.zeros((1, k, 6), np.float32)
    out[0, :len(rows)] = rows
    return out


def test_an_end_to_end_export_is_read_from_its_shape(tmp_path):
    out = end_to_end([(100, 100, 140, 120, 0.9, 2),    # car
                      (200, 200, 260, 230, 0.8, 7),    # truck
                      (300, 300, 310, 320, 0.95, 0),   # person: not a vehicle
                      (400, 400, 440, 420, 0.2, 2)])   # below 0.25
    path = constant_model(tmp_path / "e2e.onnx", out, names=COCO_LIKE)
    detector = OnnxDetector(path)
    assert detector.end_to_end
    det = detector.detect(frame())
    assert det.class_id.tolist() == [2, 7]
    np.testing.assert_allclose(det.xyxy, [[100, 100, 140, 120], [200, 200, 260, 230]])
    np.testing.assert_allclose(det.confidence, [0.9, 0.8], rtol=1e-6)


def test_the_end2end_metadata_marks_an_export_of_any_shape(tmp_path):
    # Six classes make the classic layout 1 x 10 x N; a flagged 1 x 10 x 6 is end-to-end.
    out = end_to_end([(10, 10, 50, 30, 0.7, 3)], k=10)
    names = ("person", "bike", "x", "car", "y", "z")
    flagged = constant_model(tmp_path / "flagged.onnx", out, names=names,
                             metadata={"end2end": "True"})
    det = OnnxDetector(flagged).detect(frame())
    assert det.class_id.tolist() == [2] and len(det) == 1


def test_end_to_end_boxes_map_back_through_the_letterbox(tmp_path):
    # A 1280x720 frame into 640x640: scale 0.5, 140 px of padding on top.
    out = end_to_end([(100, 200, 140, 220, 0.9, 2)])
    path = constant_model(tmp_path / "e2e.onnx", out, names=COCO_LIKE)
    det = OnnxDetector(path).detect(frame(1280, 720))
    np.testing.assert_allclose(det.xyxy, [[200, 120, 280, 160]])


def test_fp16_models_take_and_give_half_floats(tmp_path):
    out = columns(4, [(100, 100, 40, 20, 0, 0.9)]).astype(np.float16)
    path = constant_model(tmp_path / "half.onnx", out.astype(np.float32), names=VEHICLES)
    import onnx
    from onnx import TensorProto

    model = onnx.load(str(path))  # make the input and output fp16 with casts around the graph
    graph = model.graph
    graph.input[0].type.tensor_type.elem_type = TensorProto.FLOAT16
    graph.node[0].input[0] = "images32"
    graph.node.insert(0, onnx.helper.make_node("Cast", ["images"], ["images32"],
                                               to=TensorProto.FLOAT))
    graph.node[-1].output[0] = "output32"
    graph.node.append(onnx.helper.make_node("Cast", ["output32"], ["output0"],
                                            to=TensorProto.FLOAT16))
    graph.output[0].type.tensor_type.elem_type = TensorProto.FLOAT16
    onnx.save(model, str(path))
    det = OnnxDetector(path).detect(frame())
    np.testing.assert_allclose(det.xyxy, [[80, 90, 120, 110]], atol=0.1)


def test_a_class_map_names_the_vehicle_classes_of_a_model_with_meaningless_names(tmp_path):
    names = tuple(str(i) for i in range(10))
    out = columns(10, [(100, 100, 40, 20, 2, 0.9), (200, 100, 40, 20, 7, 0.8),
                       (300, 100, 40, 20, 0, 0.9)])
    path = constant_model(tmp_path / "digits.onnx", out, names=names)
    with pytest.raises(ModelError, match=r"no vehicle class.*class map such as car=0"):
        OnnxDetector(path)
    detector = OnnxDetector(path, DetectorParams(class_map=parse_class_map("car=2,truck=7")))
    assert detector.detect(frame()).class_id.tolist() == [2, 7]
    by_name = OnnxDetector(path, DetectorParams(class_map=(("bus", "0"),)))
    assert by_name.detect(frame()).class_id.tolist() == [5]


def test_user_model_words_are_understood_without_a_map(tmp_path):
    out = columns(2, [(100, 100, 40, 20, 0, 0.9), (200, 100, 40, 20, 1, 0.8)])
    path = constant_model(tmp_path / "user.onnx", out, names=("Vehicle", "Pedestrian"))
    assert OnnxDetector(path).detect(frame()).class_id.tolist() == [2]


@pytest.mark.parametrize("text", ["car", "car=", "plane=2", "car=2,,truck=7", "=2"])
def test_a_bad_class_map_is_named(text):
    with pytest.raises(ClassMapError, match=f"class map entry .* of {text!r}"):
        parse_class_map(text)


def test_a_class_map_to_a_class_the_model_lacks_is_refused(tmp_path):
    path = constant_model(tmp_path / "m.onnx", columns(4, []), names=VEHICLES)
    with pytest.raises(ModelError, match=r"class map car=9: the model has no class '9'"):
        OnnxDetector(path, DetectorParams(class_map=(("car", "9"),)))
    with pytest.raises(ModelError, match="mapped twice"):
        OnnxDetector(path, DetectorParams(class_map=(("car", "0"), ("bus", "car"))))


def test_a_names_file_replaces_the_models_names(tmp_path):
    lines = tmp_path / "names.txt"
    lines.write_text("# my classes\npedestrian\nauto\ncar\n")
    keyed = tmp_path / "keyed.txt"
    keyed.write_text("0: pedestrian\n1: 'auto'\n2: car\n")
    assert read_names_file(lines) == read_names_file(keyed) == ("pedestrian", "auto", "car")
    gap = tmp_path / "gap.txt"
    gap.write_text("0: a\n2: b\n")
    with pytest.raises(ClassMapError, match="indices must run 0..1"):
        read_names_file(gap)
    out = columns(3, [(100, 100, 40, 20, 2, 0.9), (200, 100, 40, 20, 1, 0.9)])
    path = constant_model(tmp_path / "nameless.onnx", out)
    detector = OnnxDetector(path, class_names=read_names_file(lines))
    assert detector.detect(frame()).class_id.tolist() == [2]


@pytest.mark.parametrize("task, words", [("pose", "a pose model"),
                                         ("segment", "a segmentation model"),
                                         ("obb", "an oriented-box"),
                                         ("classify", "a classification model")])
def test_a_model_of_another_task_is_named_as_such(tmp_path, task, words):
    path = constant_model(tmp_path / f"{task}.onnx", columns(4, []), names=VEHICLES,
                          metadata={"task": task})
    with pytest.raises(ModelError, match=f"{words} .*task={task}.*needs a detection export"):
        OnnxDetector(path)


def test_other_tasks_are_recognised_by_their_outputs_without_metadata(tmp_path):
    seg = constant_model(tmp_path / "seg.onnx", columns(4, []), names=VEHICLES,
                         extra_outputs=[np.zeros((1, 32, 160, 160))])
    with pytest.raises(ModelError, match="a segmentation model .*mask prototypes"):
        OnnxDetector(seg)
    cls = constant_model(tmp_path / "cls.onnx", np.zeros((1, 1000), np.float32))
    with pytest.raises(ModelError, match="a classification model"):
        OnnxDetector(cls)


def test_a_spec_carries_the_models_options(tmp_path):
    names = tmp_path / "names.txt"
    names.write_text("a\nb\n")
    kind, path, options = split_spec(f"yolo:m.onnx;classes=car=1;gsd=0.05;names={names}")
    assert (kind, path) == ("yolo", "m.onnx")
    assert options == ModelOptions((("car", "1"),), 0.05, ("a", "b"))
    with pytest.raises(ValueError, match=r"option 'size=3' is not one of classes=\.\.\."):
        split_spec("yolo:m.onnx;size=3")
    with pytest.raises(ValueError, match="model gsd must be metres per pixel"):
        split_spec("yolo:m.onnx;gsd=fine")
    with pytest.raises(ValueError, match="class map entry 'jet=1'"):
        make_detector("yolo:m.onnx;classes=jet=1")
    out = columns(2, [(100, 100, 40, 20, 1, 0.9)])
    model = constant_model(tmp_path / "ab.onnx", out)
    detector = make_detector(f"yolo:{model};classes=truck=b;names={names}")
    assert detector.detect(frame()).class_id.tolist() == [7]


COCO_LIKE = ("person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck")
