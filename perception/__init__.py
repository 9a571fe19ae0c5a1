"""Perception: detections, ByteTrack, and ground kinematics of the tracks."""

from perception.bytetrack import ByteTrack, ByteTrackParams, TrackSet
from perception.detections import Detections
from perception.kalman import KalmanXYAH
from perception.kinematics import (
    GroundMapper,
    Homography,
    KinematicsEstimator,
    KinematicsParams,
    KinematicState,
    box_ground_points,
)

__all__ = [
    "ByteTrack",
    "ByteTrackParams",
    "Detections",
    "GroundMapper",
    "Homography",
    "KalmanXYAH",
    "KinematicState",
    "KinematicsEstimator",
    "KinematicsParams",
    "TrackSet",
    "box_ground_points",
]
