"""Detector selection from the agent config's ``detector`` string."""

from __future__ import annotations

import pytest

from perception.factory import make_detector
from perception.motion_detector import MotionDetector
from perception.onnx_detector import ModelError, OnnxDetector
from perception.gsd_scale import TileGrid


def test_specs_build_their_detectors(tmp_path):
    bundled = make_detector("bundled", conf_threshold=0.4, tiles=TileGrid(2, 2), threads=1)
    assert isinstance(bundled, OnnxDetector)
    assert bundled.params.conf_threshold == 0.4 and bundled.params.tiles == TileGrid(2, 2)
    assert isinstance(make_detector("motion"), MotionDetector)
    yolo = make_detector(f"yolo:{bundled.path}", input_size_px=960)
    assert isinstance(yolo, OnnxDetector) and yolo.path == bundled.path
    assert yolo.params.input_size_px == 960 and bundled.params.input_size_px == 1280


@pytest.mark.parametrize("spec", ["yolo", "yolo:", "bundle", "motion:x", "onnx:m.onnx", ""])
def test_a_bad_spec_is_named(spec):
    with pytest.raises(ValueError, match=f"detector spec {spec!r} is not one of"):
        make_detector(spec)


def test_a_missing_model_names_the_file(tmp_path):
    with pytest.raises(ModelError, match="nothere.onnx: no such model file"):
        make_detector(f"yolo:{tmp_path / 'nothere.onnx'}")
