"""Detections: validation names the bad value; indexing keeps the columns together."""

from __future__ import annotations

import numpy as np
import pytest

from perception.detections import Detections


def make(n=3):
    xyxy = np.array([[0, 0, 10, 20], [5, 5, 6, 9], [100, 50, 140, 80]], dtype=float)[:n]
    return Detections(xyxy, np.array([0.9, 0.2, 0.5])[:n], np.array([2, 7, 2])[:n])


def test_columns_have_the_declared_dtypes_and_are_read_only():
    d = Detections([[0, 0, 1, 1]], [1], [3])
    assert d.xyxy.dtype == np.float64 and d.xyxy.shape == (1, 4)
    assert d.confidence.dtype == np.float64
    assert d.class_id.dtype == np.int64
    with pytest.raises(ValueError):
        d.xyxy[0, 0] = 5.0


def test_input_arrays_are_copied():
    xyxy = np.array([[0.0, 0.0, 1.0, 1.0]])
    d = Detections(xyxy, [0.5], [0])
    xyxy[0, 0] = 9.0
    assert d.xyxy[0, 0] == 0.0


@pytest.mark.parametrize(
    ("xyxy", "conf", "cls", "message"),
    [
        ([[0, 0, 1]], [0.5], [0], r"shape \(N, 4\)"),
        ([[0, 0, 1, 1]], [0.5, 0.6], [0], r"confidence must have shape \(1,\)"),
        ([[0, 0, 1, 1]], [0.5], [0, 1], r"class_id must have shape \(1,\)"),
        ([[0, 0, 1, 1], [0, np.nan, 1, 1]], [0.5, 0.5], [0, 0], r"detection 1 .*non-finite"),
        ([[0, 0, 1, 1], [0, 0, np.inf, 1]], [0.5, 0.5], [0, 0], r"detection 1 .*non-finite"),
        ([[5, 0, 4, 1]], [0.5], [0], r"\[5.0, 0.0, 4.0, 1.0\] has x2 < x1"),
        ([[0, 5, 1, 4]], [0.5], [0], r"y2 < y1"),
        ([[0, 0, 1, 1]], [1.5], [0], r"confidence must be in \[0, 1\], got 1.5"),
        ([[0, 0, 1, 1]], [-0.1], [0], r"got -0.1"),
        ([[0, 0, 1, 1]], [np.nan], [0], r"got nan"),
        ([[0, 0, 1, 1]], [0.5], [1.5], r"class_id must be integers"),
    ],
)
def test_validation_names_the_bad_value(xyxy, conf, cls, message):
    with pytest.raises(ValueError, match=message):
        Detections(np.array(xyxy, dtype=float), np.array(conf), np.array(cls))


def test_scaled_multiplies_boxes_only():
    d = make()
    big = d.scaled(2.0)
    assert np.array_equal(big.xyxy, 2.0 * d.xyxy)
    assert np.array_equal(big.confidence, d.confidence)
    assert np.array_equal(big.class_id, d.class_id)


def test_zero_size_boxes_are_valid_detections():
    assert len(Detections([[3, 3, 3, 3]], [0.5], [0])) == 1


def test_mask_index_and_slice():
    d = make()
    picked = d[np.array([True, False, True])]
    np.testing.assert_array_equal(picked.class_id, [2, 2])
    np.testing.assert_array_equal(picked.confidence, [0.9, 0.5])
    reordered = d[np.array([2, 0])]
    np.testing.assert_array_equal(reordered.xyxy[0], [100, 50, 140, 80])
    np.testing.assert_array_equal(reordered.class_id, [2, 2])
    assert len(d[1:]) == 2
    assert len(d[2]) == 1 and d[2].class_id.tolist() == [2]
    assert len(d[np.array([], dtype=np.int64)]) == 0
    assert len(d[[]]) == 0


def test_bad_index_is_refused():
    d = make()
    with pytest.raises(IndexError, match=r"mask must have shape \(3,\)"):
        d[np.array([True, False])]
    with pytest.raises(IndexError):
        d[np.array([0.5])]


def test_empty_and_derived_columns():
    e = Detections.empty()
    assert len(e) == 0 and e.xyxy.shape == (0, 4) and e.centres.shape == (0, 2)
    d = make()
    np.testing.assert_array_equal(d.xywh[0], [0, 0, 10, 20])
    np.testing.assert_array_equal(d.centres[2], [120, 65])
    back = Detections.from_xywh(d.xywh, d.confidence, d.class_id)
    np.testing.assert_array_equal(back.xyxy, d.xyxy)
    assert Detections.from_xywh([[1, 2, 3, 4]], [1.0]).class_id.tolist() == [0]
