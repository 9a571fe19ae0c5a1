"""CLEAR MOT and IDF1: py-motmetrics' figures on TUD, hand-made cases, a literal oracle."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from sim_fleet.evaluation.mot_metrics import (
    MotAccumulator,
    accumulate,
    accumulate_boxes,
    combine_summaries,
    euclidean_distance,
    iou_distance,
    summarize,
)
from sim_fleet.evaluation.motformat import read_mot
from shared_data import shared_data

MOT_TUD = shared_data() / "mot_tud"
SEQUENCES = ("TUD-Campus", "TUD-Stadtmitte")
NAN = float("nan")

# Figures reference_results.txt does not print, from py-motmetrics 1.4.0 on the same files
# (IDP, IDR, PT, FM as in its tests/test_metrics.py::test_motchallenge_files; the other counts
# from running its compute_many once, with the scipy solver).
EXTRA = {
    "TUD-Campus": {
        "idp": "0.729730",
        "idr": "0.451253",
        "partially_tracked": 6,
        "num_fragmentations": 7,
        "num_matches": 202,
        "num_transfer": 2,
        "num_ascend": 7,
        "num_migrate": 2,
        "num_objects": 359,
        "num_predictions": 222,
        "idtp": 162,
    },
    "TUD-Stadtmitte": {
        "idp": "0.819760",
        "idr": "0.531142",
        "partially_tracked": 4,
        "num_fragmentations": 6,
        "num_matches": 697,
        "num_transfer": 5,
        "num_ascend": 4,
        "num_migrate": 2,
        "num_objects": 1156,
        "num_predictions": 749,
        "idtp": 614,
    },
    "OVERALL": {
        "idp": "0.799176",
        "idr": "0.512211",
        "partially_tracked": 10,
        "num_fragmentations": 13,
        "num_matches": 899,
        "num_transfer": 7,
        "num_ascend": 11,
        "num_migrate": 4,
        "num_objects": 1515,
        "num_predictions": 971,
        "idtp": 776,
    },
}


def tud_summaries():
    if not MOT_TUD.is_dir():
        pytest.skip(f"shared MOTChallenge data not found at {MOT_TUD}")
    per_seq = {
        name: summarize(
            accumulate_boxes(
                read_mot(MOT_TUD / name / "gt.txt"), read_mot(MOT_TUD / name / "test.txt")
            )
        )
        for name in SEQUENCES
    }
    return {**per_seq, "OVERALL": combine_summaries(list(per_seq.values()))}


def read_reference(path: Path) -> dict[str, dict[str, str]]:
    header, *lines = path.read_text().splitlines()
    columns = header.split()
    rows = {}
    for line in lines:
        name, *values = line.split()
        assert len(values) == len(columns), line
        rows[name] = dict(zip(columns, values))
    return rows


def assert_printed(value, text: str, what: str):
    """``value`` shows as ``text`` at the precision ``text`` is printed with."""
    if "." in text:
        decimals = len(text.split(".")[1])
        assert f"{value:.{decimals}f}" == text, f"{what}: {value} vs printed {text}"
    else:
        assert isinstance(value, int) and value == int(text), f"{what}: {value} vs {text}"


def test_reproduces_every_reference_figure_of_both_tud_sequences():
    ours = tud_summaries()
    reference = read_reference(MOT_TUD / "reference_results.txt")
    assert set(reference) == {*SEQUENCES, "OVERALL"}
    for name, row in reference.items():
        for metric, text in row.items():
            assert_printed(getattr(ours[name], metric), text, f"{name} {metric}")


def test_reproduces_the_figures_motmetrics_gives_beyond_the_reference_file():
    ours = tud_summaries()
    for name, figures in EXTRA.items():
        for metric, expected in figures.items():
            assert_printed(getattr(ours[name], metric), str(expected), f"{name} {metric}")
        s = ours[name]
        assert s.idfn == s.num_objects - s.idtp and s.idfp == s.num_predictions - s.idtp


def diag(n, value=0.0):
    d = np.full((n, n), NAN)
    np.fill_diagonal(d, value)
    return d


def run(frames, **kw):
    acc = MotAccumulator(**kw)
    for gt, pred, dist in frames:
        acc.update(gt, pred, dist)
    return summarize(acc)


def test_perfect_tracking_scores_one():
    s = run([([1, 2, 3], ["a", "b", "c"], diag(3, 0.1))] * 20)
    assert (s.mota, s.idf1, s.idp, s.idr, s.recall, s.precision) == (1, 1, 1, 1, 1, 1)
    assert s.motp == pytest.approx(0.1)
    assert (s.num_switches, s.num_false_positives, s.num_misses, s.num_fragmentations) == (0,) * 4
    assert (s.mostly_tracked, s.partially_tracked, s.mostly_lost) == (3, 0, 0)
    assert (s.num_frames, s.num_objects, s.num_unique_objects) == (20, 60, 3)


def test_one_id_switch_is_counted_once_and_halves_idf1():
    frames = [([1], ["a"], [[0.0]])] * 5 + [([1], ["b"], [[0.0]])] * 5
    s = run(frames)
    assert s.num_switches == 1 and s.num_ascend == 1 and s.num_matches == 9
    assert s.mota == pytest.approx(1 - 1 / 10)
    assert s.idtp == 5 and s.idf1 == pytest.approx(0.5)


def test_false_positives_and_misses():
    frames = [
        ([1, 2], ["a"], [[0.2], [NAN]]),  # 2 missed
        ([1, 2], ["a", "x"], [[0.2, NAN], [NAN, NAN]]),  # 2 missed, x false
        ([], ["x", "y"], np.empty((0, 2))),  # two false positives, nothing to track
        ([1], [], np.empty((1, 0))),  # 1 missed
    ]
    s = run(frames)
    assert (s.num_misses, s.num_false_positives, s.num_matches) == (3, 3, 2)
    assert s.num_objects == 5 and s.num_predictions == 5
    assert s.mota == pytest.approx(1 - 6 / 5) and s.recall == pytest.approx(2 / 5)
    assert s.precision == pytest.approx(2 / 5) and s.num_frames == 4


def test_string_ids_on_ground_points_with_a_metre_threshold():
    gt = np.array([[0.0, 0.0], [10.0, 0.0]])
    pred = np.array([[1.5, 0.0], [10.0, 2.5]])  # 1.5 m and 2.5 m off their vehicles
    d = euclidean_distance(gt, pred, max_d=2.0)
    assert d[0, 0] == pytest.approx(1.5) and np.isnan(d[1, 1]) and np.isnan(d[0, 1])
    s = run([(["veh-1", "veh-2"], ["uav1-3", "uav2-7"], d)])
    assert (s.num_matches, s.num_misses, s.num_false_positives) == (1, 1, 1)
    assert s.motp == pytest.approx(1.5)
    assert euclidean_distance(gt[:1], gt[:1] + [2.0, 0.0], max_d=2.0)[0, 0] == 2.0  # inclusive


def test_a_previous_match_is_kept_over_a_closer_prediction():
    frames = [([1], ["a"], [[0.1]]), ([1], ["a", "b"], [[0.4, 0.0]])]
    s = run(frames)
    assert (s.num_switches, s.num_matches, s.num_false_positives) == (0, 2, 1)


def test_two_objects_last_matched_to_one_prediction_the_first_keeps_it():
    frames = [
        ([1], ["a"], [[0.1]]),
        ([2], ["a"], [[0.1]]),  # a taken over by 2: a transfer; object 2 had never matched
        ([2, 1], ["a"], [[0.3], [0.1]]),  # both last had a: 2 comes first and keeps it
    ]
    s = run(frames)
    assert (s.num_transfer, s.num_migrate, s.num_switches) == (1, 1, 0)
    assert s.num_misses == 1 and s.motp == pytest.approx((0.1 + 0.1 + 0.3) / 3)


def test_assignment_pairs_as_many_as_possible_then_minimises_distance():
    # Greedy nearest would pair 1-a and leave 2 alone; the assignment pairs both.
    s = run([([1, 2], ["a", "b"], [[0.1, 0.2], [0.15, NAN]])])
    assert s.num_matches == 2 and s.motp == pytest.approx((0.2 + 0.15) / 2)
    s = run([([1, 2], ["a", "b"], [[0.1, 0.3], [0.3, 0.1]])])
    assert s.motp == pytest.approx(0.1)


def test_fragmentations_count_interruptions_inside_the_tracked_span():
    hit, miss = ([1], ["a"], [[0.0]]), ([1], ["a"], [[NAN]])
    s = run([miss, hit, miss, miss, hit, miss, hit, miss])
    assert s.num_fragmentations == 2 and s.num_switches == 0
    assert (
        s.num_fragmentations
        == run([miss, hit, miss, miss, hit, miss, hit, miss], flush_frames=3).num_fragmentations
    )


def test_track_ratio_thresholds_for_mostly_tracked_and_lost():
    def seq(tracked_of_10):
        return [([1], ["a"], [[0.0 if k < tracked_of_10 else NAN]]) for k in range(10)]

    assert run(seq(8)).mostly_tracked == 1 and run(seq(7)).partially_tracked == 1
    assert run(seq(2)).partially_tracked == 1 and run(seq(1)).mostly_lost == 1


def drone_frames(rng: np.random.Generator):
    """Two drones, keys (drone, frame), global vehicle IDs seen by both, one bad handover."""
    frames = []
    for drone, ids in (("uav1", ["g1", "g2"]), ("uav2", ["g1", "uav2-5"])):
        for k in range(12):
            d = rng.uniform(0.0, 1.5, (2, 2))
            d[0, 1] = d[1, 0] = NAN
            frames.append(((drone, k), ["veh-a", "veh-b"], ids, d))
    return frames


def test_result_does_not_depend_on_the_order_frames_are_given_in():
    rng = np.random.default_rng(7)
    frames = drone_frames(rng)
    expected = asdict(summarize(accumulate(frames)))
    for _ in range(3):
        shuffled = [frames[i] for i in rng.permutation(len(frames))]
        assert asdict(summarize(accumulate(shuffled))) == expected
    assert expected["num_switches"] == 1 and expected["idtp"] == 36  # veh-b: 12 of 24 frames


def test_identity_metrics_do_not_depend_on_frame_order_even_when_clear_mot_does():
    rng = np.random.default_rng(3)
    frames = [f[1:] for f in drone_frames(rng)]
    forward, backward = run(frames), run(frames[::-1])
    for name in ("idtp", "idf1", "idp", "idr", "num_objects", "num_predictions"):
        assert getattr(forward, name) == getattr(backward, name)


def test_bad_frames_are_rejected_and_leave_the_accumulator_unchanged():
    acc = MotAccumulator()
    acc.update([1], ["a"], [[0.1]], frame=5)
    before = asdict(summarize(acc))
    with pytest.raises(ValueError, match="shape"):
        acc.update([1, 2], ["a"], [[0.1]], frame=6)
    with pytest.raises(ValueError, match="negative"):
        acc.update([1], ["a"], [[-0.1]], frame=6)
    with pytest.raises(ValueError, match="repeats"):
        acc.update([1, 1], ["a"], [[0.1], [0.2]], frame=6)
    with pytest.raises(ValueError, match="does not sort after"):
        acc.update([1], ["a"], [[0.1]], frame=5)
    with pytest.raises(ValueError, match="does not sort after"):
        acc.update([1], ["a"], [[0.1]], frame=("uav1", 6))
    assert asdict(summarize(acc)) == before and acc.num_frames == 1
    with pytest.raises(ValueError, match="flush_frames"):
        MotAccumulator(flush_frames=0)


def test_iou_distance_matches_hand_computed_overlaps():
    gt = np.array([[0.0, 0.0, 2.0, 2.0]])
    pred = np.array(
        [[0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 2.0, 2.0], [0.0, 0.0, 2.0, 4.0], [5.0, 5.0, 1.0, 1.0]]
    )
    np.testing.assert_allclose(iou_distance(gt, pred, max_iou=1.0), [[0.0, 2 / 3, 0.5, 1.0]])
    d = iou_distance(gt, pred)  # IoU >= 0.5 needed: exactly 0.5 passes
    assert d[0, 0] == 0.0 and d[0, 2] == 0.5 and np.isnan(d[0, [1, 3]]).all()
    assert iou_distance(np.empty((0, 4)), pred).shape == (0, 4)
    assert euclidean_distance(np.empty((0, 2)), np.zeros((3, 2)), 1.0).shape == (0, 3)
    with pytest.raises(ValueError, match="max_iou"):
        iou_distance(gt, pred, max_iou=1.5)
    with pytest.raises(ValueError, match="shape"):
        iou_distance(gt[:, :3], pred)


def test_combine_adds_counts_and_recomputes_rates():
    a = run([([1], ["a"], [[0.2]])] * 3)
    b = run([([1, 2], ["a"], [[0.4], [NAN]])])
    both = combine_summaries([a, b])
    assert (both.num_frames, both.num_objects, both.num_misses) == (4, 5, 1)
    assert both.motp == pytest.approx((0.6 + 0.4) / 4) and both.mota == pytest.approx(0.8)
    assert both.idf1 == pytest.approx(2 * 4 / (5 + 4))


def oracle(frames):
    """py-motmetrics 1.4.0's MOTAccumulator.update and metrics, transcribed literally."""
    m, res_m, last_match, hyp_history = {}, {}, set(), set()
    events, raw, c = [], Counter(), Counter()
    for oids, hids, dists in frames:
        d = np.array(dists, float).reshape(len(oids), len(hids))
        raw.update((oids[i], hids[j]) for i, j in zip(*np.nonzero(np.isfinite(d))))
        om, hm = np.zeros(len(oids), bool), np.zeros(len(hids), bool)
        if len(oids) and len(hids):
            for i, o in enumerate(oids):
                js = [j for j, h in enumerate(hids) if o in m and not hm[j] and h == m[o]]
                if js and np.isfinite(d[i, js[0]]):
                    om[i] = hm[js[0]] = True
                    last_match.add(o)
                    hyp_history.add(hids[js[0]])
                    events.append((o, "MATCH", d[i, js[0]]))
            d[om, :] = NAN
            d[:, hm] = NAN
            valid = np.isfinite(d)
            big = 2 * min(d.shape) * (np.abs(d[valid]).max() + 1) + 1 if valid.any() else 0
            for i, j in zip(*linear_sum_assignment(np.where(valid, d, big))):
                if not valid[i, j]:
                    continue
                o, h = oids[i], hids[j]
                switch = o in m and m[o] != h
                c["ascend"] += switch and h not in hyp_history
                if h in res_m and res_m[h] != o:
                    c["migrate"] += o not in last_match
                    c["transfer"] += 1
                hyp_history.add(h)
                last_match.add(o)
                events.append((o, "SWITCH" if switch else "MATCH", d[i, j]))
                om[i] = hm[j] = True
                m[o], res_m[h] = h, o
        events += [(o, "MISS", NAN) for o, done in zip(oids, om) if not done]
        c["fp"] += int((~hm).sum())
        c["preds"] += len(hids)
    types = Counter(t for _, t, _ in events)
    per_obj: dict = {}
    for o, t, _ in events:
        per_obj.setdefault(o, []).append(t != "MISS")
    frag = 0
    for seq in per_obj.values():
        if any(seq):
            span = seq[seq.index(True) : len(seq) - seq[::-1].index(True)]
            frag += sum(1 for a, b in pairwise(span) if a and not b)
    ratios = [sum(seq) / len(seq) for seq in per_obj.values()]
    return {
        "num_frames": len(frames),
        "num_matches": types["MATCH"],
        "num_switches": types["SWITCH"],
        "num_misses": types["MISS"],
        "num_false_positives": c["fp"],
        "num_transfer": c["transfer"],
        "num_ascend": c["ascend"],
        "num_migrate": c["migrate"],
        "num_fragmentations": frag,
        "num_objects": len(events),
        "num_predictions": c["preds"],
        "num_unique_objects": len(per_obj),
        "mostly_tracked": sum(r >= 0.8 for r in ratios),
        "mostly_lost": sum(r < 0.2 for r in ratios),
        "total_distance": sum(x for _, t, x in events if t != "MISS"),
        "idtp": oracle_idtp(per_obj, frames, raw),
    }


def oracle_idtp(per_obj, frames, raw) -> int:
    """motmetrics' id_global_assignment: one (no + nh) square min-cost problem."""
    ocs = {o: len(seq) for o, seq in per_obj.items()}
    hcs = Counter(h for _, hids, _ in frames for h in hids)
    oids, hids = list(ocs), list(hcs)
    no, nh = len(oids), len(hids)
    if not no + nh:
        return 0
    fp, fn = np.zeros((no + nh, no + nh)), np.zeros((no + nh, no + nh))
    fp[no:, :nh] = NAN
    fn[:no, nh:] = NAN
    for r, o in enumerate(oids):
        fn[r, :nh] = ocs[o]
        fn[r, nh + r] = ocs[o]
    for k, h in enumerate(hids):
        fp[:no, k] = hcs[h]
        fp[k + no, k] = hcs[h]
    for (o, h), ex in raw.items():
        fp[oids.index(o), hids.index(h)] -= ex
        fn[oids.index(o), hids.index(h)] -= ex
    costs = fp + fn
    valid = np.isfinite(costs)
    big = 2 * len(costs) * (np.abs(costs[valid]).max() + 1) + 1
    rows, cols = linear_sum_assignment(np.where(valid, costs, big))
    return int(sum(ocs.values()) - fn[rows, cols].sum())


@st.composite
def sequences(draw):
    n_gt, n_pred = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    frames = []
    for _ in range(draw(st.integers(1, 25))):
        gt = draw(st.lists(st.integers(0, n_gt - 1), unique=True, max_size=n_gt))
        pred = draw(st.lists(st.sampled_from("abcde"[:n_pred]), unique=True, max_size=n_pred))
        # A coarse grid of distances makes ties common; NaN and inf forbid a pair.
        cells = st.sampled_from([0.0, 0.25, 0.5, 0.75, NAN, NAN, math.inf])
        d = [[draw(cells) for _ in pred] for _ in gt]
        frames.append((gt, pred, np.array(d, float).reshape(len(gt), len(pred))))
    return frames


@settings(max_examples=150, deadline=None)
@given(sequences())
def test_agrees_with_a_literal_transcription_of_motmetrics(frames):
    expected = oracle(frames)
    for flush_frames in (4096, 2):
        got = asdict(run(frames, flush_frames=flush_frames))
        for name, value in expected.items():
            assert got[name] == pytest.approx(value), name
