"""One drone's local stage, as its agent runs it (``perception.local_stage.LocalStage``),
over a whole det file: detections -> ByteTrack -> ground -> kinematics.

Rows flagged ``coasted`` are tracks ByteTrack lost a frame or two ago, at their predicted
boxes with their last motion; rows flagged ``late`` are the first boxes of new tracks, added
when the next frame confirmed them. Both are output only (scored by the global MOT metrics):
the engine, the ground-truth matching and the trajectories get ``seen()``, the rows of
tracks confirmed and seen on their frame, as the engine saw them then.

The harness runs it once per drone and shares the result between all handover methods, so the
methods differ only in how they hand IDs over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.local_stage import LocalStage
from handover.camera import CameraSpec
from handover.records import Observation
from handover.identity import IdentityParams
from perception.bytetrack import ByteTrackParams
from perception.detections import Detections
from perception.kinematics import KinematicsParams
from sim_fleet.drones.poses import PoseTrack
from sim_fleet.evaluation.motformat import MotTable


@dataclass(frozen=True, eq=False)
class DroneTracks:
    """Local tracks of one drone, one row per track per frame (frames from 1): per frame, the
    confirmed tracks seen on it, then those coasted over it, then the late first boxes of the
    frame before."""

    drone_id: str
    frame: np.ndarray  # (N,) int64
    t: np.ndarray  # (N,) float64, s
    track_id: np.ndarray  # (N,) int64
    xyxy: np.ndarray  # (N, 4) float64, pixels
    x: np.ndarray  # ground metres
    y: np.ndarray
    speed: np.ndarray  # m/s
    heading: np.ndarray  # rad
    moving: np.ndarray  # bool
    estimated: np.ndarray  # bool: speed and heading come from an estimate
    coasted: np.ndarray  # bool: not seen on the frame, its predicted box (ByteTrack.coasted)
    late: np.ndarray  # bool: a new track's first box, output a frame late (ByteTrack.born)

    def seen(self) -> DroneTracks:
        """The rows of tracks confirmed and seen on their frame (no coasted or late ones)."""
        keep = self._seen_rows()
        return DroneTracks(self.drone_id, *(getattr(self, name)[keep] for name in _COLUMNS))

    def _seen_rows(self) -> np.ndarray:
        return ~self.coasted & ~self.late

    def observations_by_time(self) -> dict[float, list[Observation]]:
        """The engine's input: every frame's observations (the ``seen()`` rows), keyed by
        frame time."""
        out: dict[float, list[Observation]] = {}
        for i in np.flatnonzero(self._seen_rows()):
            out.setdefault(float(self.t[i]), []).append(Observation(
                int(self.track_id[i]), float(self.x[i]), float(self.y[i]), float(self.speed[i]),
                float(self.heading[i]), bool(self.moving[i]), bool(self.estimated[i]),
            ))
        return out


_COLUMNS = ("frame", "t", "track_id", "xyxy", "x", "y", "speed", "heading", "moving", "estimated",
            "coasted", "late")


def detections_of_frame(det: MotTable, rows: np.ndarray) -> Detections:
    """MOT det rows (x, y, w, h, conf, class) to a ``Detections``."""
    sel = det.select(rows)
    conf = np.clip(sel.conf, 0.0, 1.0)
    return Detections.from_xywh(sel.xywh(), conf, sel.class_id.astype(np.int64))


def track_drone(
    drone_id: str,
    camera: CameraSpec,
    poses: PoseTrack,
    det: MotTable,
    frame_rate_hz: float,
    tracker: ByteTrackParams | None = None,
    kinematics: KinematicsParams | None = None,
    split_tracks: bool = True,
    identity: IdentityParams | None = None,
) -> DroneTracks:
    """Run the drone's local stage over its detections; ``poses.t[k]`` is frame ``k + 1``."""
    stage = LocalStage(camera, frame_rate_hz, tracker, kinematics, split_tracks, identity)
    order = np.argsort(det.frame, kind="stable")
    bounds = np.searchsorted(det.frame[order], np.arange(1, len(poses.t) + 2))
    columns: dict[str, list] = {k: [] for k in _COLUMNS}
    for k, t in enumerate(poses.t.tolist()):
        tracks = stage.step(t, detections_of_frame(det, order[bounds[k]:bounds[k + 1]]),
                            poses.pose(k))
        parts = ((tracks.observations, tracks.xyxy, k, False, False),
                 (tracks.coasted, tracks.coasted_xyxy, k, True, False),
                 (tracks.born, tracks.born_xyxy, k - 1, False, True))
        for rows, boxes, frame, coasted, late in parts:
            for o, box in zip(rows, boxes):
                for name, value in (
                    ("frame", frame + 1), ("t", poses.t[frame]), ("track_id", o.local_id),
                    ("xyxy", box), ("x", o.x), ("y", o.y), ("speed", o.speed),
                    ("heading", o.heading), ("moving", o.moving), ("estimated", o.heading_known),
                    ("coasted", coasted), ("late", late),
                ):
                    columns[name].append(value)
    dtypes = {"frame": np.int64, "track_id": np.int64, "moving": bool, "estimated": bool,
              "coasted": bool, "late": bool}
    joined = {k: np.array(v, dtype=dtypes.get(k, np.float64)) for k, v in columns.items()}
    joined["xyxy"] = joined["xyxy"].reshape(-1, 4)
    return DroneTracks(drone_id, **joined)
