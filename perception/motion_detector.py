"""A detector that needs no weights: background subtraction for a hovering drone.

Each frame, in grey and scaled to ``work_width_px``, is first registered to the previous one:
by the telemetry pose when the caller passes the frame-to-frame warp (``pose_warp`` makes it
from two ``NadirCamera`` poses), else by image alignment: ORB features and a RANSAC similarity
(the default: on rendered 960 px frames it was both faster and closer than ECC), or OpenCV's
ECC (affine). The background and a short history of frames are warped by that motion,
so the ground stays put under a drifting, yawing camera. Then:

- foreground: pixels differing from the background by more than ``threshold_dn``, cleaned by a
  morphological opening and closing, split into connected blobs of plausible vehicle area;
- a blob counts only if it moved: some of its pixels differ from the frame ``motion_lag_frames``
  back, which rejects the ghost a departed vehicle leaves in the background;
- the background follows each frame at ``learning_rate`` (``foreground_learning_rate`` under
  foreground, so a slowly moving vehicle is not absorbed); ghosts are healed at once.

A vehicle that stops fades into the background: this finds moving vehicles. Boxes include
the vehicle's shadow. Every detection has class ``class_id`` and a confidence growing with
its contrast to the background.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from handover.camera import NadirCamera
from perception.detections import Detections
from perception.onnx_detector import check_frame

REGISTRATIONS = ("features", "ecc", "none")
ORB_FEATURES = 1500
RATIO_TEST = 0.8  # Lowe's ratio for feature matches
RANSAC_REPROJECTION_PX = 2.0
MIN_FEATURE_MATCHES = 12
REBASE_COVER_SHARE = 0.8  # of the reference frame still in view
BLUR_SIGMA_PX = 1.0  # against sensor noise, at work scale


class RegistrationError(RuntimeError):
    """Two frames could not be aligned."""


@dataclass(frozen=True)
class MotionParams:
    """Sizes in pixels at the working scale (the frame resized to ``work_width_px``), grey
    levels in digital numbers (0..255), rates as shares per frame."""

    work_width_px: int = 960
    registration: str = "features"  # "features", "ecc" or "none" (a fixed camera)
    ecc_scale: float = 0.5  # ECC runs on the working frame scaled by this
    ecc_iterations: int = 60
    ecc_epsilon: float = 1e-5
    threshold_dn: float = 22.0
    learning_rate: float = 0.05
    foreground_learning_rate: float = 0.005
    open_px: int = 3
    close_px: int = 5
    min_area_px: int = 60
    max_area_px: int = 6000
    motion_lag_frames: int = 1
    min_moving_share: float = 0.03  # of a blob's pixels differing from the lagged frame
    full_confidence_dn: float = 80.0  # mean contrast at which confidence reaches 1
    warmup_frames: int = 3  # frames learnt before the first detections
    class_id: int = 2  # COCO car: motion says nothing of the class

    def __post_init__(self) -> None:
        if self.registration not in REGISTRATIONS:
            raise ValueError(f"motion registration must be one of {REGISTRATIONS}, "
                             f"got {self.registration!r}")
        ints = (("work_width_px", 64), ("ecc_iterations", 1), ("open_px", 1), ("close_px", 1),
                ("min_area_px", 1), ("max_area_px", 1), ("motion_lag_frames", 1),
                ("warmup_frames", 1), ("class_id", 0))
        for name, lo in ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= lo):
                raise ValueError(f"motion {name} must be an int >= {lo}, got {value!r}")
        for name in ("ecc_scale", "learning_rate", "foreground_learning_rate",
                     "min_moving_share"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0 and not (name == "min_moving_share" and value == 0.0):
                raise ValueError(f"motion {name} must be in (0, 1], got {value!r}")
        for name in ("ecc_epsilon", "threshold_dn", "full_confidence_dn"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"motion {name} must be positive, got {getattr(self, name)!r}")
        if self.max_area_px < self.min_area_px:
            raise ValueError(f"motion max_area_px {self.max_area_px!r} must be at least "
                             f"min_area_px {self.min_area_px!r}")


def pose_warp(previous: NadirCamera, current: NadirCamera) -> np.ndarray:
    """Affine ``(2, 3)`` taking pixels of the previous frame to the current one (flat ground,
    continuous pixel coordinates of the cameras' resolution)."""
    src = np.array([[0.0, 0.0], [previous.spec.width_px, 0.0], [0.0, previous.spec.height_px]])
    dst = current.ground_to_pixel(previous.pixel_to_ground(src))
    return cv2.getAffineTransform(src.astype(np.float32), dst.astype(np.float32)).astype(float)


class MotionDetector:
    """``detect(frame_rgb, warp_from_previous=None) -> Detections``, one call per frame in
    order. ``warp_from_previous``: ``(2, 3)`` affine, previous frame pixels to this frame's
    (full resolution, continuous coordinates), e.g. from ``pose_warp``; None aligns images.

    The background lives in the pixels of a reference frame and each frame is warped into
    them once: warping the background along every frame would blur it a little more each
    time, and the edges of parked vehicles would turn into foreground. The reference moves
    to the current frame when the drone has drifted so far that less than
    ``REBASE_COVER_SHARE`` of the reference is still in view.
    """

    def __init__(self, params: MotionParams | None = None) -> None:
        self.params = params if params is not None else MotionParams()
        self._background: np.ndarray | None = None
        self._history: deque[np.ndarray] = deque(maxlen=self.params.motion_lag_frames)
        self._previous: np.ndarray | None = None  # last working frame, its own pixels
        self._to_reference = np.eye(3)  # working pixel indices: current frame -> reference
        self._frames = 0
        self._size: tuple[int, int] | None = None  # full-resolution (W, H)
        self.registration_failures = 0

    def reset(self) -> None:
        """Forget the background: the next frame starts a new one."""
        self._background = self._previous = None
        self._history.clear()
        self._frames = 0

    def detect(self, frame: np.ndarray, warp_from_previous: np.ndarray | None = None, *,
               gsd_m_per_px: float | None = None,
               regions: tuple[tuple[int, int, int, int], ...] | None = None) -> Detections:
        # A moving blob has no trained size: every scale is the same. The background is
        # learnt and registered on the whole frame, so ``regions`` would save nothing.
        del gsd_m_per_px, regions
        check_frame(frame)
        h, w = frame.shape[:2]
        if self._size != (w, h):
            self.reset()
            self._size = (w, h)
        scale = self.params.work_width_px / w
        grey = self._grey(frame, scale)
        if self._background is None:
            self._start(grey)
            return Detections.empty()
        try:
            step = self._registration(grey, scale, warp_from_previous)
        except RegistrationError:
            self.registration_failures += 1
            self._start(grey)
            return Detections.empty()
        self._previous = grey
        self._to_reference = self._to_reference @ np.vstack([step, [0.0, 0.0, 1.0]])
        seen, covered = _warp(grey, np.linalg.inv(self._to_reference)[:2])
        if covered.mean() < REBASE_COVER_SHARE:
            self._rebase()
            seen, covered = grey, np.ones_like(covered)
        boxes, conf = self._update(seen, covered)
        self._frames += 1
        if self._frames < self.params.warmup_frames or not len(boxes):
            return Detections.empty()
        xyxy = np.clip(_map_boxes(np.linalg.inv(self._to_reference), boxes) / scale, 0.0,
                       [w, h, w, h])
        keep = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
        return Detections(xyxy[keep], conf[keep],
                          np.full(int(keep.sum()), self.params.class_id, np.int64))

    def _update(self, seen: np.ndarray, covered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foreground of ``seen`` (reference pixels), its moving blobs, and learning."""
        background = self._background
        diff = cv2.absdiff(seen, background)
        diff[covered == 0] = 0
        foreground = self._clean(diff > self.params.threshold_dn)
        boxes, conf, ghosts = self._blobs(foreground, diff, seen, self._history[0], covered)
        foreground[ghosts] = 0
        p = self.params
        rate = np.where(foreground > 0, p.foreground_learning_rate, p.learning_rate)
        rate[ghosts | (covered == 0)] = 1.0  # heal ghosts, take newly seen ground as is
        self._background = background + rate.astype(np.float32) * (seen - background)
        self._history.append(np.where(covered > 0, seen, background))
        return boxes, conf

    def _grey(self, frame: np.ndarray, scale: float) -> np.ndarray:
        size = (self.params.work_width_px, max(1, round(frame.shape[0] * scale)))
        grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA).astype(np.float32)
        return cv2.GaussianBlur(grey, (0, 0), BLUR_SIGMA_PX)

    def _start(self, grey: np.ndarray) -> None:
        self._background = grey.copy()
        self._previous = grey
        self._history = deque([grey], maxlen=self.params.motion_lag_frames)
        self._to_reference = np.eye(3)
        self._frames = 1

    def _rebase(self) -> None:
        """Make the current frame the reference: background and history warped there once."""
        to_reference = self._to_reference[:2]
        self._background = _warp(self._background, to_reference)[0]
        self._history = deque((_warp(f, to_reference)[0] for f in self._history),
                              maxlen=self.params.motion_lag_frames)
        self._to_reference = np.eye(3)

    def _registration(self, grey: np.ndarray, scale: float,
                      warp: np.ndarray | None) -> np.ndarray:
        """``(2, 3)`` map from this frame's working pixel indices to the previous frame's."""
        if warp is not None:
            return _pose_to_index_map(np.asarray(warp, float), scale)
        if self.params.registration == "none":
            return np.eye(2, 3)
        if self.params.registration == "features":
            return _feature_map(grey, self._previous)
        return _ecc_map(grey, self._previous, self.params)

    def _clean(self, mask: np.ndarray) -> np.ndarray:
        p = self.params
        mask = mask.astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((p.open_px, p.open_px), np.uint8))
        return cv2.morphologyEx(mask, cv2.MORPH_CLOSE,
                                np.ones((p.close_px, p.close_px), np.uint8))

    def _blobs(self, foreground: np.ndarray, diff: np.ndarray, seen: np.ndarray,
               lagged: np.ndarray, covered: np.ndarray):
        """Boxes ``(K, 4)`` (reference pixels, continuous) and confidences of the moving
        blobs, and the mask of the ghost blobs."""
        p = self.params
        n, labels, stats, _ = cv2.connectedComponentsWithStats(foreground, connectivity=8)
        area = stats[1:, cv2.CC_STAT_AREA]
        moved = (cv2.absdiff(seen, lagged) > p.threshold_dn) & (covered > 0)
        flat = labels.ravel()
        moving = np.bincount(flat, weights=moved.ravel(), minlength=n)[1:]
        contrast = np.bincount(flat, weights=diff.ravel(), minlength=n)[1:] / np.maximum(area, 1)
        sized = (area >= p.min_area_px) & (area <= p.max_area_px)
        is_moving = moving >= p.min_moving_share * area
        keep = sized & is_moving
        ghosts = np.isin(labels, np.arange(1, n)[sized & ~is_moving])
        s = stats[1:][keep]
        x, y = s[:, cv2.CC_STAT_LEFT], s[:, cv2.CC_STAT_TOP]
        boxes = np.column_stack([x, y, x + s[:, cv2.CC_STAT_WIDTH],
                                 y + s[:, cv2.CC_STAT_HEIGHT]]).astype(float)
        conf = np.clip(contrast[keep] / p.full_confidence_dn, 0.0, 1.0)
        return boxes.reshape(-1, 4), conf, ghosts


def _warp(image: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``image`` resampled through ``m`` (``(2, 3)``, output pixel index -> input pixel index),
    and the mask of the output pixels it covers."""
    h, w = image.shape
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    out = cv2.warpAffine(image, m, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    covered = cv2.warpAffine(np.ones((h, w), np.uint8), m, (w, h), flags=flags,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out, covered


def _map_boxes(m: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Axis-aligned boxes (continuous pixels) through the pixel-index affine ``m`` (3x3)."""
    corners = boxes[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2) - 0.5  # to indices
    mapped = corners @ m[:2, :2].T + m[:2, 2] + 0.5
    return np.concatenate([mapped.min(axis=1), mapped.max(axis=1)], axis=1)


def _pose_to_index_map(warp: np.ndarray, scale: float) -> np.ndarray:
    """A full-resolution continuous ``previous -> current`` affine as the working-scale
    pixel-index map ``current -> previous`` that ``cv2.warpAffine`` inverse-maps with."""
    if warp.shape != (2, 3) or not np.isfinite(warp).all():
        raise ValueError(f"warp_from_previous must be a finite (2, 3) affine, got {warp!r}")
    s = np.diag([scale, scale, 1.0])
    full = np.vstack([warp, [0.0, 0.0, 1.0]])
    to_index = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
    forward = to_index @ s @ full @ np.linalg.inv(s) @ np.linalg.inv(to_index)
    return np.linalg.inv(forward)[:2]


def _ecc_map(grey: np.ndarray, previous: np.ndarray, p: MotionParams) -> np.ndarray:
    """ECC alignment (affine) on frames scaled by ``ecc_scale``."""
    small = (max(8, round(grey.shape[1] * p.ecc_scale)), max(8, round(grey.shape[0] * p.ecc_scale)))
    a = cv2.resize(grey, small, interpolation=cv2.INTER_AREA)
    b = cv2.resize(previous, small, interpolation=cv2.INTER_AREA)
    m = np.eye(2, 3, dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, p.ecc_iterations, p.ecc_epsilon)
    try:
        _, m = cv2.findTransformECC(a, b, m, cv2.MOTION_AFFINE, criteria, None, 5)
    except cv2.error as e:
        raise RegistrationError(f"ECC did not converge: {e}") from e
    # Back to working-scale indices: i_small = k (i + 0.5) - 0.5.
    k = small[0] / grey.shape[1]
    to_small = np.array([[k, 0.0, 0.5 * k - 0.5], [0.0, k, 0.5 * k - 0.5], [0.0, 0.0, 1.0]])
    full = np.linalg.inv(to_small) @ np.vstack([m.astype(float), [0.0, 0.0, 1.0]]) @ to_small
    return full[:2]


def _feature_map(grey: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """ORB features matched between the frames, a RANSAC similarity through them."""
    orb = cv2.ORB_create(ORB_FEATURES)
    a8, b8 = grey.astype(np.uint8), previous.astype(np.uint8)
    ka, da = orb.detectAndCompute(a8, None)
    kb, db = orb.detectAndCompute(b8, None)
    if da is None or db is None or len(ka) < MIN_FEATURE_MATCHES:
        raise RegistrationError("too few ORB features")
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(da, db, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < RATIO_TEST * m[1].distance]
    if len(good) < MIN_FEATURE_MATCHES:
        raise RegistrationError(f"only {len(good)} ORB matches")
    src = np.float32([ka[g.queryIdx].pt for g in good])
    dst = np.float32([kb[g.trainIdx].pt for g in good])
    m, inliers = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                             ransacReprojThreshold=RANSAC_REPROJECTION_PX)
    if m is None or int(inliers.sum()) < MIN_FEATURE_MATCHES:
        raise RegistrationError("no consistent motion among the ORB matches")
    return m.astype(float)
