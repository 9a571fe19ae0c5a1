"""GSD-aware inference: the scale and tiles a frame gets, and the detector that follows them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from onnx_graphs import columns, constant_model, scene_model

from perception.gsd_scale import TILE_OVERLAP_M, check_gsd, estimate_gsd, plan_scale
from perception.onnx_detector import DetectorParams, OnnxDetector

VEHICLES = ("car", "van", "truck", "bus")
FREE = (1, 3, "height", "width")


def test_a_small_fine_frame_is_shrunk_to_the_models_gsd_in_one_run():
    plan = plan_scale((640, 640), 0.046, 0.1, None, 1920, "given")
    assert plan.scale == pytest.approx(0.46) and plan.slices == ((0, 0, 640, 640),)
    assert "frame GSD 0.046 m/px, model 0.1 m/px" in plan.describe()


def test_a_frame_too_large_for_one_run_is_tiled_with_a_bus_length_of_overlap():
    plan = plan_scale((3840, 2160), 0.1, 0.1, None, 1920, "given")
    assert plan.scale == 1.0 and len(plan.slices) == 3 * 2
    xs = sorted({(x0, x1) for x0, _, x1, _ in plan.slices})
    ys = sorted({(y0, y1) for _, y0, _, y1 in plan.slices})
    for spans, length in ((xs, 3840), (ys, 2160)):
        assert spans[0][0] == 0 and spans[-1][1] == length
        assert all(b[1] - b[0] <= 1920 for b in spans)
        overlaps = [a[1] - b[0] for a, b in zip(spans, spans[1:])]
        assert min(overlaps) >= TILE_OVERLAP_M / 0.1
    # A fixed 640 x 640 input at scale 0.5 takes 1280 x 1280 frame pixels a tile.
    fixed = plan_scale((3840, 2160), 0.05, 0.1, (640, 640), 1920, "given")
    assert fixed.scale == 0.5 and len(fixed.slices) == 4 * 2
    assert all(x1 - x0 <= 1280 and y1 - y0 <= 1280 for x0, y0, x1, y1 in fixed.slices)


def test_a_gsd_out_of_range_is_named():
    for bad in (0.0, -0.1, math.nan, 12.0, "0.1"):
        with pytest.raises(ValueError, match="frame gsd must be a GSD in"):
            check_gsd("frame gsd", bad)
    with pytest.raises(ValueError, match="model_gsd_m_per_px"):
        DetectorParams(model_gsd_m_per_px=0.0)


def test_the_gsd_of_a_frame_is_read_off_its_vehicles():
    boxes = np.array([[0, 0, 45, 18], [100, 0, 118, 45], [200, 0, 250, 20.0]])
    assert estimate_gsd(boxes) == pytest.approx(0.1)
    assert estimate_gsd(boxes[:2]) is None  # too few to tell


def model(tmp_path, rows, input_shape=FREE, gsd="0.1"):
    out = columns(4, rows)
    return constant_model(tmp_path / "m.onnx", out, input_shape, VEHICLES,
                          metadata={"gsd_m_per_px": gsd})


def test_the_detector_scales_a_frame_of_known_gsd_to_its_models(tmp_path):
    # The graph puts a 40 x 20 box at (100, 100) of whatever input it gets.
    detector = OnnxDetector(model(tmp_path, [(100, 100, 40, 20, 0, 0.9)]))
    assert detector.model_gsd_m_per_px == 0.1
    det = detector.detect(np.zeros((640, 640, 3), np.uint8), gsd_m_per_px=0.05)
    assert detector.last_plan.scale == 0.5
    np.testing.assert_allclose(det.xyxy, [[160, 180, 240, 220]])  # input px / 0.5


def test_a_fixed_input_is_letterboxed_at_the_scale_not_filled(tmp_path):
    # 640 x 640 input, a 640 x 640 frame at scale 0.5: 320 px of image, 160 px of padding.
    path = model(tmp_path, [(320, 320, 40, 20, 0, 0.9)], input_shape=(1, 3, 640, 640))
    det = OnnxDetector(path).detect(np.zeros((640, 640, 3), np.uint8), gsd_m_per_px=0.05)
    np.testing.assert_allclose(det.xyxy, [[280, 300, 360, 340]])


def test_a_frame_of_unknown_gsd_is_probed_until_two_scales_agree_on_its_gsd(tmp_path):
    # Three 90 px cars of a 640 px frame (GSD 0.05): found at every scale, so the first two
    # probes (0.25, 0.5) agree, and the frame is run at 0.05 / 0.1 = 0.5.
    rows = [(100 + 120 * k, 100, 90, 36, 0, 0.9) for k in range(3)]
    path = scene_model(tmp_path / "scene.onnx", columns(4, rows), 640, VEHICLES,
                       metadata={"gsd_m_per_px": "0.1"})
    detector = OnnxDetector(path)
    det = detector.detect(np.zeros((640, 640, 3), np.uint8))
    assert detector.last_plan.scale == pytest.approx(0.5)
    assert detector.last_plan.reason.startswith("estimated from 3 vehicles")
    np.testing.assert_allclose(det.xyxy[0], [55, 82, 145, 118], atol=0.5)
    # A blank frame: nothing to agree on, the GSD the last frame agreed on.
    detector.detect(np.zeros((640, 640, 3), np.uint8) + 1)
    assert detector.last_plan.scale == pytest.approx(0.5)


def test_without_agreement_a_frame_is_never_enlarged(tmp_path):
    # A constant graph: its boxes keep their input size at every scale, so no two probes
    # read the same GSD; the frame gets its own pixels (not enlarged to 1280).
    rows = [(100 + 60 * k, 100, 45, 18, 0, 0.9) for k in range(3)]
    detector = OnnxDetector(model(tmp_path, rows))
    detector.detect(np.zeros((640, 640, 3), np.uint8))
    assert detector.last_plan.scale == 1.0 and detector.last_plan.reason == "GSD unknown"
    fixed_scale = OnnxDetector(model(tmp_path, rows), DetectorParams(auto_gsd=False))
    fixed_scale.detect(np.zeros((640, 640, 3), np.uint8))
    assert fixed_scale.last_plan.scale == 1.0


def test_the_scale_holds_through_altitude_jitter_and_follows_a_climb(tmp_path):
    detector = OnnxDetector(model(tmp_path, [(100, 100, 40, 20, 0, 0.9)]))
    image = np.zeros((720, 1280, 3), np.uint8)
    scales = []
    for gsd in (0.08, 0.082, 0.0785, 0.095, 0.08):
        detector.detect(image, gsd_m_per_px=gsd)
        scales.append(detector.last_plan.scale)
    assert scales == pytest.approx([0.8, 0.8, 0.8, 0.95, 0.8])


def test_a_model_without_a_gsd_takes_one_from_the_user(tmp_path):
    path = model(tmp_path, [(100, 100, 40, 20, 0, 0.9)], gsd="0.1")
    own = OnnxDetector(path, DetectorParams(model_gsd_m_per_px=0.2))
    own.detect(np.zeros((640, 640, 3), np.uint8), gsd_m_per_px=0.1)
    assert own.model_gsd_m_per_px == 0.2 and own.last_plan.scale == 0.5


def test_a_coarser_frame_is_enlarged_only_past_what_the_model_reads():
    # Model at 0.1 m/px reading up to 0.2: 0.05 is shrunk, 0.15 left alone, 0.3 enlarged to 0.2.
    scales = [plan_scale((1280, 720), g, 0.1, None, 1920, "given", coarsest_gsd=0.2).scale
              for g in (0.05, 0.15, 0.3)]
    assert scales == pytest.approx([0.5, 1.0, 1.5])
    assert plan_scale((1280, 720), 0.15, 0.1, None, 1920, "given").scale == pytest.approx(1.5)


def test_the_models_gsd_range_comes_from_its_metadata(tmp_path):
    out = columns(4, [(100, 100, 40, 20, 0, 0.9)])
    path = constant_model(tmp_path / "r.onnx", out, FREE, VEHICLES,
                          metadata={"gsd_m_per_px": "0.1", "gsd_range_m_per_px": "[0.05, 0.2]"})
    detector = OnnxDetector(path)
    assert detector.coarsest_gsd_m_per_px == 0.2
    detector.detect(np.zeros((720, 1280, 3), np.uint8), gsd_m_per_px=0.16)
    assert detector.last_plan.scale == 1.0
    bad = constant_model(tmp_path / "bad.onnx", out, FREE, VEHICLES,
                         metadata={"gsd_m_per_px": "0.1", "gsd_range_m_per_px": "fine"})
    with pytest.raises(ValueError, match="gsd_range_m_per_px metadata 'fine'"):
        OnnxDetector(bad)
