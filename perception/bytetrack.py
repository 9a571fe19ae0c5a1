"""ByteTrack (Zhang et al., ECCV 2022): associate every detection box, the weak ones too.

The steps of one frame follow the reference ``BYTETracker.update``:

1. predict the confirmed and lost tracks one frame ahead (Kalman filter, ``kalman.py``);
2. associate the high-score detections with them by IoU fused with the detection score;
3. associate the low-score detections with the confirmed tracks left over, by IoU alone;
   the confirmed tracks still unmatched become lost;
4. associate the high-score detections left over with the unconfirmed tracks (those seen on
   one frame only); unmatched unconfirmed tracks are removed;
5. start tracks from the high-score detections still left over, if they score enough;
6. remove lost tracks older than the buffer, then duplicates between tracked and lost ones.

Tracks are rows of arrays, not objects, so each step is a few vectorised numpy calls.
Association is class-agnostic; a track takes the class and score of its last detection.
Differences from the reference, all at boundaries: a score equal to ``track_high_thresh``
counts as high (the reference drops it), boxes with zero width or height are ignored (they
have no aspect ratio), and IoU uses continuous coordinates (no ``+1`` pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.box_pairs import assign, iou_pairs
from perception.camera_sway import CameraSway
from perception.detections import Detections
from perception.kalman import KalmanXYAH, xyah_to_xyxy, xyxy_to_xyah

_TRACKED, _LOST = 1, 2


@dataclass(frozen=True)
class ByteTrackParams:
    """Thresholds of ByteTrack, defaults those of the reference for MOT17.

    Scores are detection confidences in ``[0, 1]``. Match thresholds are the largest
    accepted cost, a distance in ``[0, 1)``: ``1 - IoU``, or ``1 - IoU * score`` when
    ``fuse_score`` is set (the reference's ``mot20=False``).
    """

    track_high_thresh: float = 0.5  # score >= this: first association
    track_low_thresh: float = 0.1  # low < score < high: second association; below: ignored
    new_track_thresh: float = 0.6  # an unmatched high detection scoring >= this starts a track
    match_thresh: float = 0.8  # first association, high detections vs confirmed + lost
    low_match_thresh: float = 0.5  # second association, low detections vs confirmed (IoU)
    unconfirmed_match_thresh: float = 0.7  # high detections left vs unconfirmed tracks
    duplicate_thresh: float = 0.15  # tracked and lost tracks closer than this are duplicates
    track_buffer: int = 30  # frames at 30 fps that a lost track is kept
    frame_rate: float = 30.0  # frames per second of the input, scales track_buffer
    fuse_score: bool = True
    # The reference does not predict unconfirmed tracks, so their first update cannot learn a
    # velocity; where objects move far per frame (4K drone video at a low detection rate) the
    # third detection then misses the lagging box and the track breaks. True predicts them.
    predict_unconfirmed: bool = False
    # Frames a lost track's predicted box is still reported by ``coasted`` (0: never), so a
    # detector missing a vehicle for a frame or two leaves no gap in what is shown.
    coast_frames: int = 0
    # A track lost before it was seen over this many frames is never re-found, nor kept over
    # a new track as its duplicate (0: any lost track may be): its velocity came from a box or
    # two, often cut at the frame edge, so its prediction drifts into the next lane and takes
    # the vehicle driving in there. A new track takes its own vehicle over.
    young_frames: int = 0

    def __post_init__(self) -> None:
        for name in ("track_high_thresh", "track_low_thresh", "new_track_thresh"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"bytetrack {name} must be in [0, 1], got {value!r}")
        # Below 1, so boxes that do not overlap (cost 1) never match.
        for name in ("match_thresh", "low_match_thresh", "unconfirmed_match_thresh",
                     "duplicate_thresh"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value < 1.0):
                raise ValueError(f"bytetrack {name} must be in [0, 1), got {value!r}")
        if not self.track_low_thresh < self.track_high_thresh:
            raise ValueError(
                f"bytetrack track_low_thresh {self.track_low_thresh!r} must be below "
                f"track_high_thresh {self.track_high_thresh!r}"
            )
        if self.new_track_thresh < self.track_high_thresh:
            raise ValueError(
                f"bytetrack new_track_thresh {self.new_track_thresh!r} must be at least "
                f"track_high_thresh {self.track_high_thresh!r} (only high detections start tracks)"
            )
        if isinstance(self.track_buffer, bool) or not (
            isinstance(self.track_buffer, int) and self.track_buffer >= 0
        ):
            raise ValueError(
                f"bytetrack track_buffer must be a non-negative int, got {self.track_buffer!r}"
            )
        for name in ("coast_frames", "young_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 0):
                raise ValueError(f"bytetrack {name} must be a non-negative int, got {value!r}")
        if not (isinstance(self.frame_rate, (int, float)) and math.isfinite(self.frame_rate)
                and self.frame_rate > 0.0):
            raise ValueError(f"bytetrack frame_rate must be positive, got {self.frame_rate!r}")
        for name in ("fuse_score", "predict_unconfirmed"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"bytetrack {name} must be a bool, got {getattr(self, name)!r}")

    @property
    def coast_s(self) -> float:
        """How long (s) after its last sighting a track is coasted, half a frame of slack."""
        return (self.coast_frames + 0.5) / self.frame_rate

    @property
    def max_frames_lost(self) -> int:
        """Frames a lost track is kept, ``track_buffer`` rescaled to ``frame_rate``."""
        return int(self.frame_rate / 30.0 * self.track_buffer)


@dataclass(frozen=True, eq=False)
class TrackSet:
    """The confirmed tracks seen on this frame, one column per field, ordered by ID.

    ``xyxy`` is the filtered box (pixels); ``det_index`` is the row of the input
    ``Detections`` that the track matched on this frame.
    """

    track_id: np.ndarray  # (N,) int64, from 1, per tracker
    xyxy: np.ndarray  # (N, 4) float64
    score: np.ndarray  # (N,) float64
    class_id: np.ndarray  # (N,) int64
    tracklet_len: np.ndarray  # (N,) int64, frames since the track started or was re-found
    det_index: np.ndarray  # (N,) int64

    def __len__(self) -> int:
        return self.track_id.shape[0]

    def subset(self, keep: np.ndarray) -> TrackSet:
        """The rows where ``keep`` (a bool mask) is True."""
        return TrackSet(self.track_id[keep], self.xyxy[keep], self.score[keep],
                        self.class_id[keep], self.tracklet_len[keep], self.det_index[keep])


_TRACK = np.dtype([
    ("mean", np.float64, (8,)),
    ("cov", np.float64, (4, 3)),  # covariance in 2x2 blocks, see kalman.py
    ("track_id", np.int64),
    ("state", np.int8),
    ("activated", np.bool_),  # confirmed: matched on two frames, or started on frame 1
    ("score", np.float64),
    ("class_id", np.int64),
    ("tracklet_len", np.int64),
    ("start_frame", np.int64),
    ("last_frame", np.int64),  # last frame with a matched detection
    ("det_index", np.int64),  # detection matched on this frame, or -1
    ("first_xyxy", np.float64, (4,)),  # the box of the detection that started the track
])
_IGNORED, _LOW, _HIGH = 0, 1, 2


@dataclass(eq=False)
class _Frame:
    """One update's association state: overlapping pairs and what is already taken."""

    detections: Detections
    category: np.ndarray  # per detection: _IGNORED, _LOW or _HIGH
    track: np.ndarray  # the overlapping (track row, detection row) pairs and their IoU
    det: np.ndarray
    iou: np.ndarray
    track_matched: np.ndarray
    det_used: np.ndarray
    matched_tracks: list[np.ndarray]
    matched_dets: list[np.ndarray]

    def match(self, pairs: np.ndarray, fuse: bool, thresh: float) -> None:
        """Assign among the selected pairs on ``1 - IoU`` (times the score if ``fuse``)."""
        track, det, similarity = self.track[pairs], self.det[pairs], self.iou[pairs]
        if fuse:
            similarity = similarity * self.detections.confidence[det]
        rows, cols = assign(track, det, 1.0 - similarity, thresh)
        self.track_matched[rows] = True
        self.det_used[cols] = True
        self.matched_tracks.append(rows)
        self.matched_dets.append(cols)


class ByteTrack:
    """One camera's ByteTrack. ``update`` once per frame, in order."""

    def __init__(self, params: ByteTrackParams | None = None, kalman: KalmanXYAH | None = None,
                 sway: CameraSway | None = None):
        """``sway``: take each frame's camera sway out of the predictions before associating
        (``perception.camera_sway``); None predicts in pixels alone, as the reference."""
        self.params = params if params is not None else ByteTrackParams()
        self._kf = kalman if kalman is not None else KalmanXYAH()
        self._sway = sway
        self._tracks = np.empty(0, dtype=_TRACK)  # live tracks, in creation (so ID) order
        self._frame = 0
        self._next_id = 1

    @property
    def frame(self) -> int:
        """Frames seen so far."""
        return self._frame

    def update(self, detections: Detections) -> TrackSet:
        self._frame += 1
        tracks = self._tracks
        tracks["det_index"] = -1
        was_lost = tracks["state"] == _LOST
        frame = self._begin(detections, self._turned(self._predict(), detections))
        self._associate_high(frame)
        self._associate_low(frame)
        dropped = self._associate_unconfirmed(frame)
        self._apply_matches(frame, was_lost)
        expired = was_lost & (tracks["state"] == _LOST) & (
            self._frame - tracks["last_frame"] > self.params.max_frames_lost
        )
        self._tracks = tracks[~(expired | dropped)]
        self._init_new(frame)
        self._remove_duplicates()
        return self._output()

    def _predict(self) -> np.ndarray:
        """Predict confirmed and lost tracks; return every track's box ``(T, 4)``.

        Unconfirmed tracks are not predicted, as in the reference, unless
        ``predict_unconfirmed``. A lost track's height velocity is zeroed first, so its box
        does not keep growing or shrinking.
        """
        tracks = self._tracks
        rows = np.flatnonzero(tracks["activated"] | self.params.predict_unconfirmed)
        if rows.size:
            mean = tracks["mean"][rows]
            mean[tracks["state"][rows] != _TRACKED, 7] = 0.0
            tracks["mean"][rows], tracks["cov"][rows] = self._kf.predict_blocks(
                mean, tracks["cov"][rows]
            )
        return xyah_to_xyxy(tracks["mean"][:, :4])

    def _turned(self, boxes: np.ndarray, detections: Detections) -> np.ndarray:
        """The predicted boxes turned by the frame's camera sway, fit on the tracks matched
        on the frame before and the high detections (``CameraSway.rotation``)."""
        if self._sway is None or not len(boxes):
            return boxes
        tracks = self._tracks
        followed = tracks["activated"] & (tracks["state"] == _TRACKED)
        high = detections.confidence >= self.params.track_high_thresh
        theta = self._sway.rotation(boxes[followed], detections.xyxy[high])
        if theta == 0.0:
            return boxes
        tracks["mean"] = self._sway.turn(tracks["mean"], theta)
        return xyah_to_xyxy(tracks["mean"][:, :4])

    def _begin(self, detections: Detections, boxes: np.ndarray) -> _Frame:
        """Sort detections by score (boxes without area are ignored); pair them with tracks."""
        p = self.params
        score, xyxy = detections.confidence, detections.xyxy
        usable = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
        category = np.where(score >= p.track_high_thresh, _HIGH,
                            np.where(score > p.track_low_thresh, _LOW, _IGNORED))
        category[~usable] = _IGNORED
        track, det, iou = iou_pairs(boxes, xyxy)
        n_tracks, n_dets = len(self._tracks), len(detections)
        return _Frame(detections, category, track, det, iou, np.zeros(n_tracks, dtype=bool),
                      np.zeros(n_dets, dtype=bool), [], [])

    def _associate_high(self, frame: _Frame) -> None:
        """Step 2: high detections vs confirmed and lost tracks (the activated ones)."""
        matchable = self._tracks["activated"] & ~self._young_lost()
        pairs = (frame.category[frame.det] == _HIGH) & matchable[frame.track]
        frame.match(pairs, self.params.fuse_score, self.params.match_thresh)

    def _young_lost(self) -> np.ndarray:
        """Lost tracks seen over fewer than ``young_frames`` frames: never re-found, nor a
        duplicate kept over a tracked one; they are only coasted, then expire."""
        tracks = self._tracks
        return (tracks["state"] == _LOST) & (
            tracks["last_frame"] - tracks["start_frame"] < self.params.young_frames)

    def _associate_low(self, frame: _Frame) -> None:
        """Step 3: low detections vs confirmed tracks left; the unmatched ones become lost."""
        tracks = self._tracks
        confirmed = tracks["activated"] & (tracks["state"] == _TRACKED)
        pairs = ((frame.category[frame.det] == _LOW) & confirmed[frame.track]
                 & ~frame.track_matched[frame.track])
        frame.match(pairs, False, self.params.low_match_thresh)
        tracks["state"][confirmed & ~frame.track_matched] = _LOST

    def _associate_unconfirmed(self, frame: _Frame) -> np.ndarray:
        """Step 4: high detections left vs unconfirmed tracks; return those to drop."""
        unconfirmed = ~self._tracks["activated"]
        pairs = (unconfirmed[frame.track] & (frame.category[frame.det] == _HIGH)
                 & ~frame.det_used[frame.det])
        frame.match(pairs, self.params.fuse_score, self.params.unconfirmed_match_thresh)
        return unconfirmed & ~frame.track_matched

    def _apply_matches(self, frame: _Frame, was_lost: np.ndarray) -> None:
        """Kalman-update every matched track at once; a re-found track restarts its length."""
        rows = np.concatenate(frame.matched_tracks)
        dets = np.concatenate(frame.matched_dets)
        if rows.size == 0:
            return
        tracks, detections = self._tracks, frame.detections
        tracks["mean"][rows], tracks["cov"][rows] = self._kf.update_blocks(
            tracks["mean"][rows], tracks["cov"][rows], xyxy_to_xyah(detections.xyxy[dets])
        )
        tracks["tracklet_len"][rows] = np.where(was_lost[rows], 0,
                                                tracks["tracklet_len"][rows] + 1)
        tracks["state"][rows] = _TRACKED
        tracks["activated"][rows] = True
        tracks["last_frame"][rows] = self._frame
        tracks["score"][rows] = detections.confidence[dets]
        tracks["class_id"][rows] = detections.class_id[dets]
        tracks["det_index"][rows] = dets

    def _init_new(self, frame: _Frame) -> None:
        """Step 5: a track per high detection left that scores >= new_track_thresh.

        New tracks are unconfirmed until matched again, except on the first frame.
        """
        confidence = frame.detections.confidence
        dets = np.flatnonzero((frame.category == _HIGH) & ~frame.det_used
                              & (confidence >= self.params.new_track_thresh))
        if dets.size == 0:
            return
        new = np.zeros(dets.size, dtype=_TRACK)
        new["mean"], new["cov"] = self._kf.initiate_blocks(
            xyxy_to_xyah(frame.detections.xyxy[dets])
        )
        new["track_id"] = np.arange(self._next_id, self._next_id + dets.size)
        new["state"] = _TRACKED
        new["activated"] = self._frame == 1
        new["score"] = confidence[dets]
        new["class_id"] = frame.detections.class_id[dets]
        new["start_frame"] = new["last_frame"] = self._frame
        new["det_index"] = dets
        new["first_xyxy"] = frame.detections.xyxy[dets]
        tracks = np.empty(len(self._tracks) + dets.size, dtype=_TRACK)
        tracks[: len(self._tracks)] = self._tracks  # faster than concatenating records
        tracks[len(self._tracks) :] = new
        self._tracks = tracks
        self._next_id += dets.size

    def _remove_duplicates(self) -> None:
        """Step 6: a tracked and a lost track on the same box: keep the longer-lived one."""
        tracks = self._tracks
        tracked = np.flatnonzero(tracks["state"] == _TRACKED)
        lost = np.flatnonzero((tracks["state"] == _LOST) & ~self._young_lost())
        if tracked.size == 0 or lost.size == 0:
            return
        boxes = xyah_to_xyxy(tracks["mean"][:, :4])
        p, q, iou = iou_pairs(boxes[tracked], boxes[lost])
        close = 1.0 - iou < self.params.duplicate_thresh
        if not close.any():
            return
        p, q = tracked[p[close]], lost[q[close]]
        age = tracks["last_frame"] - tracks["start_frame"]
        lost_is_younger = age[p] > age[q]
        drop = np.zeros(len(tracks), dtype=bool)
        drop[q[lost_is_younger]] = True
        drop[p[~lost_is_younger]] = True
        self._tracks = tracks[~drop]

    def coasted(self, image_size: tuple[float, float]) -> TrackSet:
        """This frame's coasting tracks: confirmed tracks lost for at most ``coast_frames``
        frames, at their Kalman-predicted boxes (``det_index`` -1), ordered by ID.

        Call after ``update``. A box not wholly inside the image ``(width, height)`` px is left
        out (the vehicle drove out of view), and so is one overlapping a box ``update``
        returned: that is likely the vehicle re-found under a new track, and showing both
        would give one vehicle two boxes.
        """
        tracks = self._tracks
        coasting = tracks[tracks["activated"] & (tracks["state"] == _LOST)
                          & (self._frame - tracks["last_frame"] <= self.params.coast_frames)]
        boxes = xyah_to_xyxy(coasting["mean"][:, :4])
        width, height = image_size
        keep = ((boxes[:, 0] >= 0.0) & (boxes[:, 1] >= 0.0) & (boxes[:, 2] <= width)
                & (boxes[:, 3] <= height))
        shown = tracks[tracks["activated"] & (tracks["state"] == _TRACKED)]
        on_shown, _, _ = iou_pairs(boxes, xyah_to_xyxy(shown["mean"][:, :4]))
        keep[on_shown] = False
        kept = coasting[keep]
        return TrackSet(
            track_id=kept["track_id"], xyxy=boxes[keep], score=kept["score"],
            class_id=kept["class_id"], tracklet_len=kept["tracklet_len"],
            det_index=np.full(len(kept), -1, dtype=np.int64),
        )

    def restart(self, track_ids: np.ndarray) -> np.ndarray:
        """Give these tracks (shown on this frame) new IDs, as tracks started now, with no
        velocity: the caller found each on an object its own could not have become. Return
        the new IDs, in the order given."""
        ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
        tracks = self._tracks
        moved = np.array([np.flatnonzero(tracks["track_id"] == i)[0] for i in ids.tolist()],
                         dtype=np.int64)
        restarted = tracks[moved]
        new_ids = np.arange(self._next_id, self._next_id + len(restarted))
        self._next_id += len(restarted)
        restarted["track_id"] = new_ids
        restarted["mean"], restarted["cov"] = self._kf.initiate_blocks(restarted["mean"][:, :4])
        restarted["start_frame"] = self._frame
        restarted["tracklet_len"] = 0
        keep = np.ones(len(tracks), dtype=bool)
        keep[moved] = False
        self._tracks = np.concatenate([tracks[keep], restarted])  # still in ID order
        return new_ids

    def born(self, shown_before: np.ndarray) -> TrackSet:
        """The tracks confirmed on this frame, at the box of the detection that started each
        on the frame before (``det_index`` -1), ordered by ID: call after ``update``.

        ``update`` leaves a new track out until a second detection confirms it; this gives its
        first frame, one frame late. A first box overlapping one of ``shown_before`` (the boxes
        shown on the frame before, ``(N, 4)``) is left out: that vehicle was shown already,
        most likely under the lost track this one replaces.
        """
        tracks = self._tracks
        new = tracks[tracks["activated"] & (tracks["start_frame"] == self._frame - 1)
                     & (tracks["start_frame"] > 1) & (tracks["last_frame"] == self._frame)]
        on_shown, _, _ = iou_pairs(new["first_xyxy"], shown_before)
        keep = np.ones(len(new), dtype=bool)
        keep[on_shown] = False
        new = new[keep]
        return TrackSet(
            track_id=new["track_id"], xyxy=new["first_xyxy"].copy(), score=new["score"],
            class_id=new["class_id"], tracklet_len=np.zeros(len(new), dtype=np.int64),
            det_index=np.full(len(new), -1, dtype=np.int64),
        )

    def _output(self) -> TrackSet:
        shown = self._tracks[self._tracks["activated"] & (self._tracks["state"] == _TRACKED)]
        return TrackSet(
            track_id=shown["track_id"],
            xyxy=xyah_to_xyxy(shown["mean"][:, :4]),
            score=shown["score"],
            class_id=shown["class_id"],
            tracklet_len=shown["tracklet_len"],
            det_index=shown["det_index"],
        )
