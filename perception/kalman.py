"""ByteTrack's constant-velocity Kalman filter on boxes ``(cx, cy, a, h)``, without state.

The state is ``(cx, cy, a, h, vcx, vcy, va, vh)``: box centre (px), aspect ratio ``w / h``,
height (px) and their velocities per frame. The box ``(cx, cy, a, h)`` is observed directly.
As in ByteTrack (and DeepSORT before it) the process and measurement noise scale with the box
height, so one filter fits near and far objects. Every method takes ``(mean, covariance)`` and
returns a new pair; the filter itself holds only its noise weights. The ``multi_*`` methods
run ``N`` filters at once: ``means (N, 8)``, ``covariances (N, 8, 8)``.

The ``*_blocks`` methods run the same filter faster, for a tracker's hot path. The motion,
observation and noise matrices act on each coordinate and its own velocity alone, so a
covariance that starts diagonal (as ``initiate`` makes it) stays made of four 2x2 blocks:
``blocks (N, 4, 3)`` holds, per coordinate ``k``, ``var(k)``, ``cov(k, vk)`` and ``var(vk)``.
Each step is then a dozen array operations instead of batched matrix products and solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_NDIM = 4
# x' = F x with dt = 1 frame: each position component advances by its velocity.
_MOTION = np.eye(2 * _NDIM) + np.eye(2 * _NDIM, k=_NDIM)


@dataclass(frozen=True)
class KalmanXYAH:
    """Noise model: standard deviations relative to the box height, as in ByteTrack.

    ``std_weight_position`` and ``std_weight_velocity`` are fractions of the height (per
    frame for the velocity); the aspect ratio has absolute standard deviations because it is
    unitless and nearly constant.
    """

    std_weight_position: float = 1.0 / 20.0
    std_weight_velocity: float = 1.0 / 160.0
    # Initial velocity uncertainty, a fraction of the height per frame (the reference: 10/160).
    # Raise it where objects move far per frame relative to their size (4K drone video at a
    # low detection rate), so that the second detection sets the velocity.
    initial_velocity_weight: float = 10.0 / 160.0
    # The same for the height's velocity; None: ``initial_velocity_weight``. Vehicles seen from
    # above keep their size, so a wide prior there only turns box jitter into a growth rate.
    initial_height_velocity_weight: float | None = None
    std_aspect_position: float = 1e-2  # initial and process noise on a
    std_aspect_velocity: float = 1e-5  # initial and process noise on va
    std_aspect_measurement: float = 1e-1  # measurement noise on a

    def __post_init__(self) -> None:
        for name in (
            "std_weight_position",
            "std_weight_velocity",
            "initial_velocity_weight",
            "std_aspect_position",
            "std_aspect_velocity",
            "std_aspect_measurement",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"kalman {name} must be positive and finite, got {value!r}")
        value = self.initial_height_velocity_weight
        if value is not None and not (np.isfinite(value) and value > 0.0):
            raise ValueError(
                f"kalman initial_height_velocity_weight must be positive and finite, got {value!r}"
            )

    def _noise_std(self, h: np.ndarray, weight: float, aspect: float) -> np.ndarray:
        """Per-coordinate standard deviations ``(N, 4)``: ``weight * h``, aspect absolute."""
        std = np.multiply.outer(h, [weight, weight, 0.0, weight])
        std[:, 2] = aspect
        return std

    def _initial_std(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        velocity = self._noise_std(h, self.initial_velocity_weight, self.std_aspect_velocity)
        if self.initial_height_velocity_weight is not None:
            velocity[:, 3] = self.initial_height_velocity_weight * h
        return (self._noise_std(h, 2.0 * self.std_weight_position, self.std_aspect_position),
                velocity)

    def _process_std(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (self._noise_std(h, self.std_weight_position, self.std_aspect_position),
                self._noise_std(h, self.std_weight_velocity, self.std_aspect_velocity))

    def _measurement_std(self, h: np.ndarray) -> np.ndarray:
        return self._noise_std(h, self.std_weight_position, self.std_aspect_measurement)

    # -- batched, full covariances ------------------------------------------------------

    def multi_initiate(self, measurements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New states from measurements ``(N, 4)``; velocities start at 0, uncertain."""
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, _NDIM)
        means = np.concatenate([z, np.zeros_like(z)], axis=1)
        return means, _diag(np.square(np.concatenate(self._initial_std(z[:, 3]), axis=1)))

    def multi_predict(
        self, means: np.ndarray, covariances: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One frame ahead: ``x = F x``, ``P = F P F^T + Q(h)``."""
        q = _diag(np.square(np.concatenate(self._process_std(means[:, 3]), axis=1)))
        return means @ _MOTION.T, _MOTION @ covariances @ _MOTION.T + q

    def multi_project(
        self, means: np.ndarray, covariances: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Measurement-space means ``(N, 4)`` and innovation covariances ``(N, 4, 4)``."""
        r = _diag(np.square(self._measurement_std(means[:, 3])))
        return means[:, :_NDIM].copy(), covariances[:, :_NDIM, :_NDIM] + r

    def multi_update(
        self, means: np.ndarray, covariances: np.ndarray, measurements: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct ``N`` predicted states with their measurements ``(N, 4)``."""
        projected, innovation_cov = self.multi_project(means, covariances)
        pht = covariances[:, :, :_NDIM]  # P H^T, (N, 8, 4)
        # K = P H^T S^-1; S is symmetric, so K^T = S^-1 (P H^T)^T.
        gain = np.linalg.solve(innovation_cov, pht.transpose(0, 2, 1)).transpose(0, 2, 1)
        innovation = np.asarray(measurements, dtype=np.float64) - projected
        new_means = means + np.einsum("nij,nj->ni", gain, innovation)
        new_covs = covariances - gain @ innovation_cov @ gain.transpose(0, 2, 1)
        return new_means, new_covs

    # -- batched, in 2x2 blocks (see the module docstring): the tracker's hot path --------

    def initiate_blocks(self, measurements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(measurements, dtype=np.float64).reshape(-1, _NDIM)
        std_pos, std_vel = self._initial_std(z[:, 3])
        blocks = np.zeros((z.shape[0], _NDIM, 3))
        blocks[:, :, 0] = np.square(std_pos)
        blocks[:, :, 2] = np.square(std_vel)
        return np.concatenate([z, np.zeros_like(z)], axis=1), blocks

    def predict_blocks(
        self, means: np.ndarray, blocks: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        std_pos, std_vel = self._process_std(means[:, 3])
        p0, p1, p2 = blocks[:, :, 0], blocks[:, :, 1], blocks[:, :, 2]
        new_means = means.copy()
        new_means[:, :_NDIM] += means[:, _NDIM:]
        new_blocks = np.empty_like(blocks)
        new_blocks[:, :, 0] = p0 + 2.0 * p1 + p2 + np.square(std_pos)
        new_blocks[:, :, 1] = p1 + p2
        new_blocks[:, :, 2] = p2 + np.square(std_vel)
        return new_means, new_blocks

    def update_blocks(
        self, means: np.ndarray, blocks: np.ndarray, measurements: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        r = np.square(self._measurement_std(means[:, 3]))
        p0, p1, p2 = blocks[:, :, 0], blocks[:, :, 1], blocks[:, :, 2]
        s = p0 + r  # innovation variance
        k0, k1 = p0 / s, p1 / s  # gains of the coordinate and of its velocity
        innovation = np.asarray(measurements, dtype=np.float64) - means[:, :_NDIM]
        new_means = np.concatenate([means[:, :_NDIM] + k0 * innovation,
                                    means[:, _NDIM:] + k1 * innovation], axis=1)
        new_blocks = np.empty_like(blocks)
        new_blocks[:, :, 0] = p0 - k0 * p0  # P - K S K^T, block by block
        new_blocks[:, :, 1] = p1 - k0 * p1
        new_blocks[:, :, 2] = p2 - k1 * p1
        return new_means, new_blocks

    # -- one filter --------------------------------------------------------------------

    def initiate(self, measurement: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.multi_initiate(np.asarray(measurement)[None])
        return means[0], covs[0]

    def predict(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.multi_predict(np.asarray(mean)[None], np.asarray(covariance)[None])
        return means[0], covs[0]

    def project(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.multi_project(np.asarray(mean)[None], np.asarray(covariance)[None])
        return means[0], covs[0]

    def update(
        self, mean: np.ndarray, covariance: np.ndarray, measurement: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        means, covs = self.multi_update(
            np.asarray(mean)[None], np.asarray(covariance)[None], np.asarray(measurement)[None]
        )
        return means[0], covs[0]

    def gating_distance(
        self,
        mean: np.ndarray,
        covariance: np.ndarray,
        measurements: np.ndarray,
        only_position: bool = False,
    ) -> np.ndarray:
        """Squared Mahalanobis distance ``(M,)`` of measurements ``(M, 4)`` to one state.

        It is chi-square distributed with 4 degrees of freedom (2 with ``only_position``):
        its 0.95 quantile, 9.4877 (5.9915), is the usual gate.
        """
        projected, cov = self.project(mean, covariance)
        d = np.asarray(measurements, dtype=np.float64).reshape(-1, _NDIM) - projected
        if only_position:
            d, cov = d[:, :2], cov[:2, :2]
        chol = np.linalg.cholesky(cov)
        z = np.linalg.solve(chol, d.T)
        return np.sum(z * z, axis=0)


def _diag(values: np.ndarray) -> np.ndarray:
    """Stack of diagonal matrices ``(N, D, D)`` from rows ``(N, D)``."""
    n, d = values.shape
    out = np.zeros((n, d, d))
    out[:, np.arange(d), np.arange(d)] = values
    return out


def blocks_to_covariance(blocks: np.ndarray) -> np.ndarray:
    """Full covariances ``(N, 8, 8)`` from 2x2 blocks ``(N, 4, 3)``."""
    n = blocks.shape[0]
    k = np.arange(_NDIM)
    out = np.zeros((n, 2 * _NDIM, 2 * _NDIM))
    out[:, k, k] = blocks[:, :, 0]
    out[:, k, k + _NDIM] = out[:, k + _NDIM, k] = blocks[:, :, 1]
    out[:, k + _NDIM, k + _NDIM] = blocks[:, :, 2]
    return out


def xyah_to_xyxy(xyah: np.ndarray) -> np.ndarray:
    """Boxes ``(cx, cy, a, h)`` rows to ``(x1, y1, x2, y2)`` rows."""
    half = 0.5 * xyah[:, 2:4]
    half[:, 0] *= xyah[:, 3]  # half width = a * h / 2
    return np.concatenate([xyah[:, :2] - half, xyah[:, :2] + half], axis=1)


def xyxy_to_xyah(xyxy: np.ndarray) -> np.ndarray:
    """Boxes ``(x1, y1, x2, y2)`` rows (positive height) to ``(cx, cy, a, h)`` rows."""
    wh = xyxy[:, 2:] - xyxy[:, :2]
    out = np.concatenate([xyxy[:, :2] + 0.5 * wh, wh], axis=1)
    out[:, 2] /= wh[:, 1]
    return out
