"""``--out DIR``: predictions with global IDs and ground truth in MOTChallenge format.

Per method and drone: ``<method>/<drone>/pred.txt`` (global IDs as integers) and
``<drone>/gt.txt`` with ``gt_ids.csv`` (local gt ID -> vehicle ID), plus ``<method>/ids.csv``
mapping each integer to the string global ID. Any MOT evaluator can score a run from these.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from sim_fleet.evaluation.harness import MethodResult
from sim_fleet.evaluation.motformat import MotTable, write_mot
from sim_fleet.world import World


def export_mot(directory: Path, world: World, results: dict[str, MethodResult]) -> None:
    """Each method's tracks (``evaluate``'s results: each knows its local stage)."""
    for agent, output in world.outputs.items():
        target = directory / "gt" / agent
        target.mkdir(parents=True, exist_ok=True)
        gt = output.gt
        vehicle = np.array([output.gt_to_vehicle[int(i)] for i in gt.id], dtype=np.int64)
        write_mot(MotTable.build(gt.frame, vehicle, gt.x, gt.y, gt.w, gt.h, gt.conf, gt.class_id,
                                 gt.visibility), target / "gt.txt", n_columns=9)
    for method, result in results.items():
        numbers: dict[str, int] = {}
        for agent, tracks in result.stage.tracks.items():
            ids = np.array([numbers.setdefault(result.gids[agent].get(int(t), f"{agent}-?{t}"),
                                               len(numbers) + 1) for t in tracks.track_id])
            xywh = np.hstack([tracks.xyxy[:, :2], tracks.xyxy[:, 2:] - tracks.xyxy[:, :2]])
            target = directory / method / agent
            target.mkdir(parents=True, exist_ok=True)
            write_mot(MotTable.build(tracks.frame, ids, *xywh.T), target / "pred.txt",
                      n_columns=7)
        with open(directory / method / "ids.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["mot_id", "global_id"])
            writer.writerows((number, gid) for gid, number in numbers.items())
