"""Hover motion: bounded, mean-reverting, deterministic per seed, independent per drone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover.camera import Pose
from sim_fleet.drones.poses import DroneMotion, fleet_tracks, motion_rngs

NOMINAL = Pose(250.0, 0.0, 111.0, 0.3)
TIMES = np.arange(0.0, 600.0, 0.1)


def angle_error(a: np.ndarray, b: float) -> np.ndarray:
    return np.abs(np.remainder(a - b + math.pi, 2.0 * math.pi) - math.pi)


def test_a_gusty_drone_stays_within_its_bounds():
    motion = DroneMotion(NOMINAL, drift_std_m_per_sqrt_s=3.0, drift_bound_m=2.5,
                         yaw_jitter_deg=2.0, yaw_time_constant_s=1.0, altitude_jitter_m=0.4)
    track = motion.sample(TIMES, np.random.default_rng(0))
    offset = np.hypot(track.x - NOMINAL.x, track.y - NOMINAL.y)
    assert offset.max() <= 2.5 + 1e-12
    assert offset.max() > 2.4  # the bound is reached, so it is what holds the drone
    yaw_error = angle_error(track.yaw_rad, NOMINAL.yaw_rad)
    assert yaw_error.max() <= math.radians(2.0) + 1e-12
    assert yaw_error.max() > math.radians(1.5)
    assert np.abs(track.altitude_m - NOMINAL.altitude_m).max() <= 0.4 + 1e-12


def test_drift_has_the_ornstein_uhlenbeck_spread_and_reverts_to_nominal():
    motion = DroneMotion(NOMINAL, drift_std_m_per_sqrt_s=0.3, drift_bound_m=100.0,
                         drift_time_constant_s=5.0)
    track = motion.sample(np.arange(0.0, 3000.0, 0.5), np.random.default_rng(1))
    expected = 0.3 * math.sqrt(5.0 / 2.0)
    assert np.std(track.x - NOMINAL.x) == pytest.approx(expected, rel=0.15)
    assert abs(np.mean(track.y - NOMINAL.y)) < 0.2 * expected
    # Correlated over the time constant, nearly independent well beyond it.
    dx = track.x - NOMINAL.x
    assert np.corrcoef(dx[:-2], dx[2:])[0, 1] == pytest.approx(math.exp(-1.0 / 5.0), abs=0.05)
    assert abs(np.corrcoef(dx[:-100], dx[100:])[0, 1]) < 0.1


def test_the_same_seed_gives_the_same_poses_and_another_seed_others():
    motion = DroneMotion(NOMINAL)
    a = motion.sample(TIMES[:500], np.random.default_rng(7))
    b = motion.sample(TIMES[:500], np.random.default_rng(7))
    c = motion.sample(TIMES[:500], np.random.default_rng(8))
    for name in ("x", "y", "altitude_m", "yaw_rad"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert not np.array_equal(getattr(a, name), getattr(c, name))
    assert motion.poses(TIMES[:500], np.random.default_rng(7)) == a.poses()


def test_each_drone_of_a_fleet_has_its_own_stream_and_keeps_it_as_the_fleet_grows():
    motions = [DroneMotion(Pose(100.0 + 150.0 * i, 0.0, 111.0)) for i in range(3)]
    three = fleet_tracks(motions, TIMES[:300], base_seed=42)
    two = fleet_tracks(motions[:2], TIMES[:300], base_seed=42)
    assert np.array_equal(three[1].x, two[1].x)
    drift = [track.x - m.nominal.x for track, m in zip(three, motions)]
    assert not np.array_equal(drift[0], drift[1])
    assert abs(np.corrcoef(drift[0], drift[1])[0, 1]) < 0.5
    alone = motions[2].sample(TIMES[:300], motion_rngs(42, 3)[2])
    assert np.array_equal(alone.yaw_rad, three[2].yaw_rad)


def test_no_jitter_is_the_nominal_pose():
    still = DroneMotion(NOMINAL, drift_std_m_per_sqrt_s=0.0, yaw_jitter_deg=0.0,
                        altitude_jitter_m=0.0)
    assert set(still.poses(TIMES[:50], np.random.default_rng(0))) == {NOMINAL}


def test_yaw_near_the_wrap_stays_in_range_and_close_to_nominal():
    nominal = Pose(0.0, 0.0, 80.0, math.pi - 0.01)
    track = DroneMotion(nominal, yaw_jitter_deg=3.0).sample(TIMES, np.random.default_rng(3))
    assert np.all((track.yaw_rad > -math.pi) & (track.yaw_rad <= math.pi))
    assert (track.yaw_rad < 0.0).any()
    assert angle_error(track.yaw_rad, nominal.yaw_rad).max() <= math.radians(3.0) + 1e-12


def test_irregular_times_are_sampled_and_decreasing_ones_refused():
    times = np.array([0.0, 0.05, 0.05, 0.3, 2.0, 2.1])
    track = DroneMotion(NOMINAL).sample(times, np.random.default_rng(0))
    assert np.array_equal(track.t, times)
    assert track.pose(1) == track.pose(2)  # no time passes, no motion
    with pytest.raises(ValueError, match=r"times\[2\]"):
        DroneMotion(NOMINAL).sample(np.array([0.0, 1.0, 0.5]), np.random.default_rng(0))


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"drift_bound_m": -1.0}, "drift_bound_m"),
    ({"yaw_jitter_deg": math.nan}, "yaw_jitter_deg"),
    ({"drift_time_constant_s": 0.0}, "drift_time_constant_s"),
    ({"altitude_jitter_m": 200.0}, "altitude_jitter_m"),
])
def test_bad_parameters_are_named(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DroneMotion(NOMINAL, **kwargs)
