"""The online view: each frame scored with the ID it showed then, beside the hindsight IDF1."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from handover.records import Assignment
from sim_fleet.evaluation.handover_metrics import global_mot, latency_summary
from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.evaluation.motformat import MotTable
from sim_fleet.evaluation.online_ids import ShownIds, corrected_share

FRAMES = 10
TIMES = [round(0.1 * k, 6) for k in range(FRAMES)]  # frame k + 1 at TIMES[k]


def one_car() -> tuple[dict, dict, dict]:
    """One drone sees one car on ten frames, its one local track exactly on it."""
    frame = np.arange(1, FRAMES + 1)
    boxes = np.column_stack([10.0 * frame, np.full(FRAMES, 50.0), np.full(FRAMES, 40.0),
                             np.full(FRAMES, 20.0)])
    gt = MotTable.build(frame, np.ones(FRAMES), *boxes.T, visibility=np.ones(FRAMES))
    xyxy = np.column_stack([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]])
    no = np.zeros(FRAMES, dtype=bool)
    tracks = DroneTracks("uav2", frame, np.array(TIMES), np.full(FRAMES, 7), xyxy,
                         *(np.zeros(FRAMES),) * 4, ~no, ~no, no, no)
    return {"uav2": tracks}, {"uav2": gt}, {"uav2": {1: 101}}


def test_a_corrected_provisional_id_costs_online_idf1_but_not_hindsight_idf1():
    """Frames 1-5 showed the wrong guess, frames 6-10 the final ID: online, the car's frames
    split between two IDs (IDF1 2 * 5 / 20); with hindsight, one ID all along."""
    tracks, gts, vehicles = one_car()
    assignments = {"uav2": [Assignment(7, "uav1-1", 0.0, 0.5, "uav1", 0.1, "uav1-9")]}
    gids = {"uav2": {7: "uav1-1"}}
    mot, _, online = global_mot(tracks, gts, vehicles, gids, FRAMES, ShownIds(assignments),
                                TIMES)
    assert mot.idf1 == 1.0
    assert online == 0.5
    assert corrected_share(assignments, gids) == 1.0


def test_a_right_guess_scores_online_as_with_hindsight():
    tracks, gts, vehicles = one_car()
    assignments = {"uav2": [Assignment(7, "uav1-1", 0.0, 0.5, "uav1", 0.1, "uav1-1")]}
    gids = {"uav2": {7: "uav1-1"}}
    mot, _, online = global_mot(tracks, gts, vehicles, gids, FRAMES, ShownIds(assignments),
                                TIMES)
    assert mot.idf1 == online == 1.0
    assert corrected_share(assignments, gids) == 0.0
    _, _, none = global_mot(tracks, gts, vehicles, gids, FRAMES)
    assert none is None


def test_frames_before_any_id_count_as_an_id_of_their_own():
    """No provisional ID: the first five frames showed none."""
    tracks, gts, vehicles = one_car()
    assignments = {"uav2": [Assignment(7, "uav1-1", 0.0, 0.5, "uav1", 0.1)]}
    _, _, online = global_mot(tracks, gts, vehicles, {"uav2": {7: "uav1-1"}}, FRAMES,
                              ShownIds(assignments), TIMES)
    assert online == 0.5
    assert math.isnan(corrected_share(assignments, {"uav2": {7: "uav1-1"}}))


def test_a_late_first_box_is_scored_with_the_id_it_was_output_with():
    """The track's first box (frame 1) is output with frame 2's rows, once the engine gave
    it its ID on frame 2."""
    tracks, gts, vehicles = one_car()
    late = tracks["uav2"].late.copy()
    late[0] = True
    tracks = {"uav2": replace(tracks["uav2"], late=late)}
    assignments = {"uav2": [Assignment(7, "uav2-7", 0.1, 0.1, None, 0.0)]}
    _, _, online = global_mot(tracks, gts, vehicles, {"uav2": {7: "uav2-7"}}, FRAMES,
                              ShownIds(assignments), TIMES)
    assert online == 1.0


def test_shown_ids_follow_every_assignment_of_a_track():
    """A provisional guess, its decision, then a flicker's new ID."""
    shown = ShownIds({"uav2": [Assignment(3, "uav1-4", 2.0, 3.0, "uav1", 0.1, "uav1-5"),
                               Assignment(3, "uav2-3", 2.0, 9.0, None, 0.0)]})
    assert [shown.at("uav2", 3, t) for t in (1.9, 2.0, 2.9, 3.0, 8.9, 9.0)] == [
        None, "uav1-5", "uav1-5", "uav1-4", "uav1-4", "uav2-3"]
    assert shown.at("uav2", 4, 5.0) is None and shown.at("uav3", 3, 5.0) is None


def test_latency_summary_gives_p50_p95_and_p99():
    summary = latency_summary([float(v) for v in range(1, 101)])
    assert summary == {"p50_s": 50.5, "p95_s": 95.05, "p99_s": 99.01}
    assert all(math.isnan(v) for v in latency_summary([]).values())
