"""What a drone believes its pose is: the true pose through a GNSS, a barometer, a compass and a
telemetry link, as its MAVLink reports it.

The world renders and observes with the true pose (``sim_fleet.drones.poses``); the agent (and
the in-process harness) projects its detections with the believed one, built here per frame:

- latency: the pose stamped at frame time ``t`` is the true pose at ``t - L``, with ``L``
  drawn per frame uniformly in ``latency_s +- latency_jitter_s`` (never below 0): the autopilot's
  estimate and the camera's clock do not line up;
- GNSS: a horizontal bias wandering as a first-order Gauss-Markov process (stationary RMS
  ``gnss_bias_m`` over both axes, time constant ``gnss_bias_time_constant_s``) plus white noise
  ``gnss_noise_m`` per axis and sample;
- barometer: an altitude bias, Gauss-Markov with std ``baro_bias_m`` and its own time constant;
- compass: a yaw bias fixed per flight, its size uniform in ``compass_bias_deg`` (lo, hi) with
  a random sign, plus white jitter ``compass_jitter_deg`` per sample.

Presets: ``standard`` (a standard GNSS receiver, about 1.5 m), ``none`` (the true pose, bit
for bit), and the ``rtk`` receiver (about 2 cm) for ``--gnss``. ``parse_pose_error`` reads the
command line's ``--pose-error`` value: a preset, a factor on the standard sizes, and overrides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from sim_fleet.drones.poses import PoseTrack

GNSS_RECEIVERS = ("standard", "rtk")
POSE_ERROR_PRESETS = ("standard", "none")


@dataclass(frozen=True)
class PoseErrorParams:
    """Error sizes (m, deg, s); every zero: the believed pose is the true one."""

    gnss_noise_m: float = 0.1  # white, per axis and sample
    gnss_bias_m: float = 1.5  # stationary RMS of the horizontal bias (both axes together)
    gnss_bias_time_constant_s: float = 300.0
    baro_bias_m: float = 1.0  # std of the altitude bias
    baro_bias_time_constant_s: float = 900.0
    compass_bias_deg: tuple[float, float] = (1.0, 3.0)  # the bias's size, a random sign
    compass_jitter_deg: float = 0.2  # white, per sample
    latency_s: float = 0.1  # telemetry stamped this much after the pose it carries ...
    latency_jitter_s: float = 0.05  # ... +- this (uniform), against the frame times

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "compass_bias_deg":
                continue
            value = getattr(self, f.name)
            positive = f.name.endswith("time_constant_s")
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and (value > 0.0 if positive else value >= 0.0)):
                bound = "> 0" if positive else ">= 0"
                raise ValueError(f"pose error {f.name} must be a finite number {bound}, "
                                 f"got {value!r}")
        lo, hi = self.compass_bias_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= 45.0):
            raise ValueError(f"pose error compass_bias_deg must be (lo, hi) with "
                             f"0 <= lo <= hi <= 45, got {self.compass_bias_deg!r}")

    @classmethod
    def none(cls) -> PoseErrorParams:
        return cls(gnss_noise_m=0.0, gnss_bias_m=0.0, baro_bias_m=0.0, compass_bias_deg=(0.0, 0.0),
                   compass_jitter_deg=0.0, latency_s=0.0, latency_jitter_s=0.0)

    @property
    def is_none(self) -> bool:
        return self == replace(PoseErrorParams.none(), **{
            name: getattr(self, name) for name in ("gnss_bias_time_constant_s",
                                                   "baro_bias_time_constant_s")})

    def scaled(self, factor: float) -> PoseErrorParams:
        """Every error size times ``factor`` (the time constants stay)."""
        if not (math.isfinite(factor) and factor >= 0.0):
            raise ValueError(f"pose error factor must be a finite number >= 0, got {factor!r}")
        lo, hi = self.compass_bias_deg
        return replace(self, gnss_noise_m=self.gnss_noise_m * factor,
                       gnss_bias_m=self.gnss_bias_m * factor,
                       baro_bias_m=self.baro_bias_m * factor,
                       compass_bias_deg=(lo * factor, hi * factor),
                       compass_jitter_deg=self.compass_jitter_deg * factor,
                       latency_s=self.latency_s * factor,
                       latency_jitter_s=self.latency_jitter_s * factor)

    def with_gnss(self, receiver: str) -> PoseErrorParams:
        """The same errors with ``receiver``'s GNSS (``rtk``: about 2 cm), kept at zero when
        they are zero."""
        if receiver not in GNSS_RECEIVERS:
            raise ValueError(f"unknown GNSS receiver {receiver!r}; choose from {GNSS_RECEIVERS}")
        if receiver == "standard" or (self.gnss_noise_m == 0.0 and self.gnss_bias_m == 0.0):
            return self
        return replace(self, gnss_noise_m=0.01, gnss_bias_m=0.02)


def parse_pose_error(text: str, gnss: str = "standard") -> PoseErrorParams:
    """``--pose-error`` (``standard``, ``none`` or a factor on the standard sizes, then any
    ``,NAME=VALUE`` overrides; ``compass_bias_deg=LO:HI`` or one size) with ``--gnss``'s
    receiver. A ``ValueError`` names what is wrong."""
    base, *overrides = text.split(",")
    base = base.strip().lower()
    if base == "none":
        params = PoseErrorParams.none()
    elif base == "standard":
        params = PoseErrorParams()
    else:
        try:
            factor = float(base)
        except ValueError:
            raise ValueError(f"--pose-error {text!r}: expected standard, none or a factor "
                             f">= 0, then ,NAME=VALUE overrides") from None
        params = PoseErrorParams().scaled(factor)
    params = params.with_gnss(gnss)
    names = {f.name for f in fields(PoseErrorParams)}
    changes: dict[str, object] = {}
    for item in overrides:
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or name not in names:
            raise ValueError(f"--pose-error {text!r}: {item!r} is not NAME=VALUE with NAME one "
                             f"of {sorted(names)}")
        try:
            if name == "compass_bias_deg":
                lo, _, hi = value.partition(":")
                changes[name] = (float(lo), float(hi or lo))
            else:
                changes[name] = float(value)
        except ValueError:
            raise ValueError(f"--pose-error {text!r}: {name} needs a number, got "
                             f"{value!r}") from None
    try:
        return replace(params, **changes)
    except ValueError as error:
        raise ValueError(f"--pose-error {text!r}: {error}") from None


def gauss_markov(times: np.ndarray, std: float, tau: float,
                 rng: np.random.Generator) -> np.ndarray:
    """A first-order Gauss-Markov process at ``times`` (s, non-decreasing): stationary
    ``std``, correlation ``exp(-lag / tau)``, sampled exactly; the first value drawn from the
    stationary distribution."""
    t = np.asarray(times, dtype=float)
    z = rng.standard_normal(len(t))
    if std == 0.0 or len(t) == 0:
        return np.zeros(len(t))
    a = np.exp(-np.diff(t, prepend=t[:1]) / tau)
    b = np.sqrt(1.0 - a * a)
    out = np.empty(len(t))
    value = 0.0
    for k, (ak, bk, zk) in enumerate(zip(a.tolist(), b.tolist(), z.tolist())):
        value = std * zk if k == 0 else ak * value + std * bk * zk
        out[k] = value
    return out


def latencies(n: int, params: PoseErrorParams, rng: np.random.Generator) -> np.ndarray:
    """Per frame, how old the pose stamped at it is (s)."""
    u = rng.uniform(-1.0, 1.0, n)
    return np.maximum(0.0, params.latency_s + params.latency_jitter_s * u)


def believed_track(true: PoseTrack, params: PoseErrorParams,
                   rng: np.random.Generator) -> PoseTrack:
    """The poses the drone's telemetry reports at ``true.t``: ``true`` itself when
    ``params`` has no error, so exact runs stay bit for bit what they were."""
    if params.is_none:
        return true
    t, n = true.t, len(true)
    at = t - latencies(n, params, rng)
    yaw_true = np.unwrap(true.yaw_rad)
    x, y, alt, yaw = (np.interp(at, t, col) for col in (true.x, true.y, true.altitude_m,
                                                         yaw_true))
    axis_std = params.gnss_bias_m / math.sqrt(2.0)
    x = x + gauss_markov(t, axis_std, params.gnss_bias_time_constant_s, rng)
    y = y + gauss_markov(t, axis_std, params.gnss_bias_time_constant_s, rng)
    x = x + params.gnss_noise_m * rng.standard_normal(n)
    y = y + params.gnss_noise_m * rng.standard_normal(n)
    alt = alt + gauss_markov(t, params.baro_bias_m, params.baro_bias_time_constant_s, rng)
    lo, hi = params.compass_bias_deg
    bias = math.radians(rng.uniform(lo, hi)) * (1.0 if rng.random() < 0.5 else -1.0)
    yaw = yaw + bias + math.radians(params.compass_jitter_deg) * rng.standard_normal(n)
    yaw = math.pi - np.remainder(math.pi - yaw, 2.0 * math.pi)  # to (-pi, pi]
    # A barometer a metre off cannot put a drone under the ground.
    return PoseTrack(t.copy(), x, y, np.maximum(alt, 1.0), yaw)
