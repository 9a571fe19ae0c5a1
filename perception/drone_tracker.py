"""ByteTrack set up for nadir drone video of vehicles (``drone_video_tracker``)."""

from __future__ import annotations

from handover.identity import IdentityParams
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.camera_sway import CameraSway
from perception.kalman import KalmanXYAH

DRONE_VIDEO_LOST_S = 2.0  # how long a lost vehicle is kept, in seconds of video
DRONE_ASPECT_STD = 0.1  # initial and per-frame noise of the box's aspect ratio (w / h)
DRONE_HEIGHT_VELOCITY_WEIGHT = 1.0 / 160.0  # initial height velocity std, share of the height
DRONE_COAST_S = 0.3  # how long a lost vehicle's predicted box is still shown
# New tracks have no velocity yet: a car at 90 km/h moves over half its length in a frame at
# 10 Hz, and its second box overlaps its first at IoU 0.27; IoU >= 0.1 confirms it.
DRONE_UNCONFIRMED_MATCH = 0.9


def drone_video_tracker(frame_rate_hz: float, params: ByteTrackParams | None = None, *,
                        young_frames: int | None = None,
                        image_size: tuple[float, float] | None = None) -> ByteTrack:
    """ByteTrack set up for nadir drone video of vehicles at ``frame_rate_hz`` detections/s.

    At 4K and a low detection rate a vehicle moves a third of its length between frames, so
    unconfirmed tracks are predicted and the first velocity is learnt from the second
    detection (wide initial velocity uncertainty); score fusion is off because it breaks
    tracks on a single weak detection of a fast mover. A vehicle driving in at the frame edge
    is first seen cut (a square box that widens over a few frames): the aspect ratio must
    follow the detections (the reference's 1e-2 lets it move 1 % a frame, so the track keeps
    the cut box, misses the next detection and breaks), while the height, which a vehicle
    seen from above keeps, gets no wide velocity prior. A vehicle the detector misses for a
    frame or two (``DRONE_COAST_S``) is shown at its predicted box meanwhile (``coasted``).
    A fast vehicle's second box barely overlaps its first, so a looser IoU confirms a new
    track (``DRONE_UNCONFIRMED_MATCH``); a track lost within its first ``young_frames``
    (default: the identity policy's ``IdentityParams.young_track_s``) has a velocity from a
    box or two and is never re-found (0, for a handover method that cannot continue the track
    this breaks: any is). With the ``image_size`` (px) known, each frame's camera sway is
    taken out of the predictions before they are matched (``perception.camera_sway``).
    """
    params = params or ByteTrackParams(
        frame_rate=frame_rate_hz, track_buffer=round(30 * DRONE_VIDEO_LOST_S),
        fuse_score=False, predict_unconfirmed=True,
        coast_frames=round(DRONE_COAST_S * frame_rate_hz),
        young_frames=(IdentityParams().young_frames(frame_rate_hz) if young_frames is None
                      else young_frames),
        unconfirmed_match_thresh=DRONE_UNCONFIRMED_MATCH,
    )
    return ByteTrack(params, KalmanXYAH(
        initial_velocity_weight=1.0, initial_height_velocity_weight=DRONE_HEIGHT_VELOCITY_WEIGHT,
        std_aspect_position=DRONE_ASPECT_STD,
    ), None if image_size is None else CameraSway((image_size[0] / 2.0, image_size[1] / 2.0)))

