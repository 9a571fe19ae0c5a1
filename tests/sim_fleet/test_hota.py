"""HOTA (``sim_fleet.evaluation.hota``) against the ``trackeval`` package on the MOTChallenge
TUD sequences, and on cases small enough to work out by hand."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from sim_fleet.evaluation.hota import ALPHAS, HotaAccumulator, box_iou, combine_hota
from sim_fleet.evaluation.motformat import read_mot
from shared_data import shared_data

MOT_TUD = shared_data() / "mot_tud"
SEQUENCES = ("TUD-Campus", "TUD-Stadtmitte")
FIELDS = ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA")


def ours_on_tud() -> dict:
    per_seq = {}
    for name in SEQUENCES:
        gt, tr = read_mot(MOT_TUD / name / "gt.txt"), read_mot(MOT_TUD / name / "test.txt")
        acc = HotaAccumulator()
        for frame in range(1, max(gt.frame.max(), tr.frame.max()) + 1):
            g, p = gt.frame == frame, tr.frame == frame
            acc.update(gt.id[g].tolist(), tr.id[p].tolist(),
                       box_iou(gt.xywh()[g], tr.xywh()[p]))
        per_seq[name] = acc.summarize()
    return {**per_seq, "COMBINED_SEQ": combine_hota(list(per_seq.values()))}


def trackeval_on_tud(tmp_path) -> dict:
    """TrackEval's own MOTChallenge loader and HOTA on a copy of the files in its layout."""
    trackeval = pytest.importorskip("trackeval", reason="the dev extra's trackeval is missing")
    lengths = {}
    for name in SEQUENCES:
        (tmp_path / "gt" / name / "gt").mkdir(parents=True)
        shutil.copy(MOT_TUD / name / "gt.txt", tmp_path / "gt" / name / "gt" / "gt.txt")
        (tmp_path / "trackers" / "test" / "data").mkdir(parents=True, exist_ok=True)
        shutil.copy(MOT_TUD / name / "test.txt", tmp_path / "trackers" / "test" / "data" /
                    f"{name}.txt")
        lengths[name] = int(max(read_mot(MOT_TUD / name / f).frame.max()
                                for f in ("gt.txt", "test.txt")))
    (tmp_path / "seqmap.txt").write_text("name\n" + "\n".join(SEQUENCES) + "\n")
    evaluator = trackeval.Evaluator({
        "USE_PARALLEL": False, "PRINT_RESULTS": False, "PRINT_CONFIG": False,
        "OUTPUT_SUMMARY": False, "OUTPUT_DETAILED": False, "PLOT_CURVES": False,
        "TIME_PROGRESS": False, "DISPLAY_LESS_PROGRESS": True})
    dataset = trackeval.datasets.MotChallenge2DBox({
        "GT_FOLDER": str(tmp_path / "gt"), "TRACKERS_FOLDER": str(tmp_path / "trackers"),
        "OUTPUT_FOLDER": str(tmp_path / "out"), "BENCHMARK": "MOT15", "SKIP_SPLIT_FOL": True,
        "SEQMAP_FILE": str(tmp_path / "seqmap.txt"), "SEQ_INFO": lengths,
        "TRACKERS_TO_EVAL": ["test"], "PRINT_CONFIG": False})
    results, messages = evaluator.evaluate(
        [dataset], [trackeval.metrics.HOTA({"PRINT_CONFIG": False})])
    assert messages["MotChallenge2DBox"]["test"] == "Success", messages
    return {name: r["pedestrian"]["HOTA"]
            for name, r in results["MotChallenge2DBox"]["test"].items()}


def test_matches_trackeval_on_both_tud_sequences_and_combined(tmp_path):
    if not MOT_TUD.is_dir():
        pytest.skip(f"shared MOTChallenge data not found at {MOT_TUD}")
    ours, theirs = ours_on_tud(), trackeval_on_tud(tmp_path)
    assert set(theirs) == set(ours)
    for name, summary in ours.items():
        per_alpha = summary.per_alpha()
        for field in FIELDS:
            np.testing.assert_allclose(per_alpha[field], theirs[name][field], rtol=0, atol=1e-6,
                                       err_msg=f"{name} {field}")
        for field in ("HOTA_TP", "HOTA_FN", "HOTA_FP"):
            short = field.removeprefix("HOTA_").lower()
            assert np.array_equal(getattr(summary, short), theirs[name][field]), (name, field)
    # A real tracker's figures, far from any trivial value.
    assert 0.3 < ours["COMBINED_SEQ"].hota < 0.5


def box(x: float) -> list[float]:
    return [x, 0.0, 10.0, 10.0]


def test_exact_boxes_and_ids_score_one():
    acc = HotaAccumulator()
    for _ in range(10):
        acc.update([1, 2], ["a", "b"], box_iou([box(0), box(50)], [box(0), box(50)]))
    means = acc.summarize().means()
    assert means["HOTA"] == pytest.approx(1.0) and means["LocA"] == pytest.approx(1.0)


def test_an_id_switch_halfway_halves_assa():
    acc = HotaAccumulator()
    for k in range(10):
        acc.update([1], ["a" if k < 5 else "b"], np.ones((1, 1)))
    means = acc.summarize().means()
    # Each TP: 5 frames matched of 10 (gt) + 5 (pred) - 5 = 10 frames in either.
    assert means["DetA"] == pytest.approx(1.0)
    assert means["AssA"] == pytest.approx(0.5)
    assert means["HOTA"] == pytest.approx(math.sqrt(0.5))


def test_a_half_overlapping_box_is_a_true_positive_up_to_alpha_one_half():
    acc = HotaAccumulator()
    acc.update([1], ["a"], np.full((1, 1), 0.5))
    summary = acc.summarize()
    assert np.array_equal(summary.tp, (ALPHAS <= 0.5 + 1e-9).astype(float))
    assert summary.means()["DetA"] == pytest.approx(10 / 19)
    assert summary.means()["LocA"] == pytest.approx((10 * 0.5 + 9 * 1.0) / 19)  # no TP: 1


def test_misses_and_false_positives_lower_deta_only():
    acc = HotaAccumulator()
    acc.update([1, 2], ["a"], np.array([[1.0], [0.0]]))  # 2 missed
    acc.update([1], ["a", "b"], np.array([[1.0, 0.0]]))  # b is a false positive
    means = acc.summarize().means()
    assert means["DetA"] == pytest.approx(2 / 4)
    assert means["AssA"] == pytest.approx(1.0)


def test_duplicate_ids_in_a_frame_are_rejected():
    with pytest.raises(ValueError, match="unique"):
        HotaAccumulator().update([1, 1], ["a"], np.ones((2, 1)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        HotaAccumulator().update([1], ["a"], np.full((1, 1), 1.5))
