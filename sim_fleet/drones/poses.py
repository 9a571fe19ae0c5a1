"""Hovering drones: the true pose over time, wandering around the nominal one.

Wind drift, altitude and yaw each follow an Ornstein-Uhlenbeck process (mean-reverting to the
nominal pose), sampled exactly at arbitrary times and clipped to a bound after every step, so
the pose never strays further than the bound. Randomness comes from the generator passed in;
``motion_rngs`` gives each drone of a fleet its own independent stream from one base seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from handover.camera import Pose


@dataclass(frozen=True)
class PoseTrack:
    """True poses at ``t`` (s): ground ``x``, ``y`` (m), ``altitude_m``, ``yaw_rad`` (MAVLink,
    wrapped to (-pi, pi])."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    altitude_m: np.ndarray
    yaw_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def pose(self, k: int) -> Pose:
        return Pose(float(self.x[k]), float(self.y[k]), float(self.altitude_m[k]),
                    float(self.yaw_rad[k]))

    def poses(self) -> list[Pose]:
        return [self.pose(k) for k in range(len(self))]


@dataclass(frozen=True)
class DroneMotion:
    """Bounded hover motion around ``nominal``.

    Horizontal drift: OU with diffusion ``drift_std_m_per_sqrt_s`` (m/sqrt(s)) per axis and
    reversion time ``drift_time_constant_s`` (s), its offset clipped to ``drift_bound_m`` (m)
    from the nominal position. Yaw: OU with stationary std ``yaw_jitter_deg / 2``, clipped to
    ``+-yaw_jitter_deg``; altitude likewise with ``altitude_jitter_m`` (m). Zero values give
    the nominal pose exactly.
    """

    nominal: Pose
    drift_std_m_per_sqrt_s: float = 0.3
    drift_bound_m: float = 3.0
    drift_time_constant_s: float = 20.0
    yaw_jitter_deg: float = 2.0
    yaw_time_constant_s: float = 5.0
    altitude_jitter_m: float = 0.3
    altitude_time_constant_s: float = 20.0

    def __post_init__(self) -> None:
        if not isinstance(self.nominal, Pose):
            raise TypeError(f"nominal must be a Pose, got {type(self.nominal).__name__}")
        for name in ("drift_std_m_per_sqrt_s", "drift_bound_m", "yaw_jitter_deg",
                     "altitude_jitter_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("drift_time_constant_s", "yaw_time_constant_s", "altitude_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.altitude_jitter_m >= self.nominal.altitude_m:
            raise ValueError(f"altitude_jitter_m={self.altitude_jitter_m!r} must stay below the "
                             f"nominal altitude {self.nominal.altitude_m!r} m")

    def sample(self, times: np.ndarray, rng: np.random.Generator) -> PoseTrack:
        """The true poses at ``times`` (s, non-decreasing); the first drawn from the
        stationary distribution, so there is no warm-up."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError("times must be finite")
        if np.any(np.diff(t) < 0.0):
            k = int(np.argmax(np.diff(t) < 0.0))
            raise ValueError(f"times must be non-decreasing: times[{k + 1}]={t[k + 1]} < "
                             f"times[{k}]={t[k]}")
        dt = np.diff(t, prepend=t[:1])
        z = rng.standard_normal((len(t), 4))  # drift x, drift y, altitude, yaw
        drift_std = self.drift_std_m_per_sqrt_s * math.sqrt(self.drift_time_constant_s / 2.0)
        dx, dy = _ou_2d(dt, z[:, :2], drift_std, self.drift_time_constant_s, self.drift_bound_m)
        alt = _ou(dt, z[:, 2], self.altitude_jitter_m / 2.0, self.altitude_time_constant_s,
                  self.altitude_jitter_m)
        yaw_bound = math.radians(self.yaw_jitter_deg)
        yaw = _ou(dt, z[:, 3], yaw_bound / 2.0, self.yaw_time_constant_s, yaw_bound)
        n = self.nominal
        yaw_abs = n.yaw_rad + yaw
        # Wrap to (-pi, pi] only where needed: in-range yaws stay bit-exact.
        outside = (yaw_abs <= -math.pi) | (yaw_abs > math.pi)
        yaw_abs[outside] = math.pi - np.remainder(math.pi - yaw_abs[outside], 2.0 * math.pi)
        return PoseTrack(t, n.x + dx, n.y + dy, n.altitude_m + alt, yaw_abs)

    def poses(self, times: np.ndarray, rng: np.random.Generator) -> list[Pose]:
        """``sample(times, rng).poses()``."""
        return self.sample(times, rng).poses()


def _decay(dt: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact OU step factors: the mean's decay and the innovation's share of the variance."""
    a = np.exp(-dt / tau)
    return a, np.sqrt(1.0 - a * a)


def _ou(dt: np.ndarray, z: np.ndarray, std: float, tau: float, bound: float) -> np.ndarray:
    a, b = _decay(dt, tau)
    out = np.empty(len(dt))
    value = 0.0
    for k, (ak, bk, zk) in enumerate(zip(a.tolist(), b.tolist(), z.tolist())):
        value = std * zk if k == 0 else ak * value + std * bk * zk
        value = min(max(value, -bound), bound)
        out[k] = value
    return out


def _ou_2d(dt: np.ndarray, z: np.ndarray, std: float, tau: float,
           bound: float) -> tuple[np.ndarray, np.ndarray]:
    """Two OU axes with their offset's length clipped to ``bound`` (a disc, not a square)."""
    a, b = _decay(dt, tau)
    out = np.empty((len(dt), 2))
    x = y = 0.0
    for k, (ak, bk, (zx, zy)) in enumerate(zip(a.tolist(), b.tolist(), z.tolist())):
        if k == 0:
            x, y = std * zx, std * zy
        else:
            x, y = ak * x + std * bk * zx, ak * y + std * bk * zy
        r = math.hypot(x, y)
        if r > bound:
            x, y = x * bound / r, y * bound / r
        out[k] = x, y
    return out[:, 0], out[:, 1]


def motion_rngs(base_seed: int, n_drones: int) -> list[np.random.Generator]:
    """One independent generator per drone, spawned from ``base_seed``."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(base_seed).spawn(n_drones)]


def fleet_tracks(motions: Sequence[DroneMotion], times: np.ndarray,
                 base_seed: int) -> list[PoseTrack]:
    """Every drone's poses at ``times``, drone ``i`` on the ``i``-th stream of ``base_seed``."""
    return [m.sample(times, rng) for m, rng in zip(motions, motion_rngs(base_seed, len(motions)))]
