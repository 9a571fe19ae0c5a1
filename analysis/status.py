"""The status shown to people for a vehicle: moving or stopped.

A track's ``moving`` flag (``perception.kinematics``) starts True and needs two samples and a
speed under its stop threshold to turn False, so a vehicle standing when its track begins (a
queue, a re-found track) would read ``0 km/h moving``. What is shown also counts a speed under
the same threshold as stopped.
"""

from __future__ import annotations

STOPPED_BELOW_KMH = 3.0  # perception.kinematics.KinematicsParams.stop_speed_kmh's default


def is_stopped(speed_kmh: float, moving: bool) -> bool:
    return not moving or speed_kmh < STOPPED_BELOW_KMH


def status_word(speed_kmh: float, moving: bool) -> str:
    return "stopped" if is_stopped(speed_kmh, moving) else "moving"
