"""Training batches from a YOLO training set (``sim_fleet.training_set`` writes one).

A sample is a square crop of a frame: centred near a labelled vehicle most of the time (the
rest anywhere, for background), scaled by a random factor, under a random one of the 8
flips and quarter turns (a nadir view has no up), with a little brightness and contrast
jitter. Targets are CenterNet's at stride 8: per class a heatmap with an elliptic gaussian at
each box centre (TTFNet's sigma: ``alpha * side / 6``), and at the centre cell the log size
in stride units and the centre's offset within the cell.

numpy and OpenCV only (no torch): the arrays become tensors in ``perception.train.loop``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

STRIDE_PX = 8
GAUSSIAN_ALPHA = 0.54  # TTFNet's
MIN_SIGMA_CELLS = 0.5  # small vehicles still get a peak wider than one cell
CENTRE_JITTER = 0.25  # object-centred crops: the centre moves this share of the crop
MIN_BOX_PX = 2.0  # boxes smaller than this after cropping are dropped from the targets


@dataclass(frozen=True)
class AugmentParams:
    """Crop side (px, a multiple of 8), scale range (factor), shares and jitters."""

    crop_px: int = 320
    scale_range: tuple[float, float] = (0.8, 1.25)
    object_centred_share: float = 0.8
    brightness_jitter: float = 0.15  # multiplicative, +-
    contrast_jitter: float = 0.15

    def __post_init__(self) -> None:
        if not (isinstance(self.crop_px, int) and self.crop_px >= 64
                and self.crop_px % STRIDE_PX == 0):
            raise ValueError(f"augment crop_px must be an int >= 64, a multiple of "
                             f"{STRIDE_PX}, got {self.crop_px!r}")
        lo, hi = self.scale_range
        if not 0.1 <= lo <= hi <= 10.0:
            raise ValueError(f"augment scale_range must be 0.1 <= lo <= hi <= 10, "
                             f"got {self.scale_range!r}")
        for name in ("object_centred_share", "brightness_jitter", "contrast_jitter"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"augment {name} must be in [0, 1], got {value!r}")


def read_split(root: Path, split: str) -> list[tuple[Path, np.ndarray]]:
    """``(image path, labels (K, 5) class cx cy w h normalised)`` of a split of a YOLO set."""
    images = sorted((root / "images" / split).glob("*.jpg"))
    out = []
    for path in images:
        label_path = root / "labels" / split / f"{path.stem}.txt"
        rows = [line.split() for line in label_path.read_text().splitlines() if line.strip()]
        out.append((path, np.array(rows, dtype=np.float64).reshape(-1, 5)))
    return out


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise OSError(f"cannot read training image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def labels_to_xyxy(labels: np.ndarray, width: int, height: int) -> np.ndarray:
    """Normalised ``cx cy w h`` columns of YOLO labels to pixel ``xyxy``."""
    c = labels[:, 1:3] * [width, height]
    half = labels[:, 3:5] * [width, height] / 2.0
    return np.hstack([c - half, c + half]).reshape(-1, 4)


def sample_crop(rng: np.random.Generator, image: np.ndarray, xyxy: np.ndarray,
                classes: np.ndarray, params: AugmentParams
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One augmented crop ``(S, S, 3)`` uint8 and its boxes ``(K, 4)`` and classes ``(K,)``."""
    h, w = image.shape[:2]
    side = params.crop_px
    scale = math.exp(rng.uniform(*np.log(params.scale_range)))
    window = side / scale  # source pixels covered by the crop
    if len(xyxy) and rng.random() < params.object_centred_share:
        centre = (xyxy[rng.integers(len(xyxy))].reshape(2, 2).mean(axis=0)
                  + rng.uniform(-CENTRE_JITTER, CENTRE_JITTER, 2) * window)
    else:
        centre = rng.uniform([0.0, 0.0], [w, h])
    x0, y0 = centre - window / 2.0
    affine = np.array([[scale, 0.0, -x0 * scale], [0.0, scale, -y0 * scale]])
    crop = cv2.warpAffine(image, affine, (side, side), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(114, 114, 114))
    boxes = (xyxy - [x0, y0, x0, y0]) * scale
    clipped = np.clip(boxes, 0.0, side)
    keep = ((clipped[:, 2] - clipped[:, 0] >= MIN_BOX_PX)
            & (clipped[:, 3] - clipped[:, 1] >= MIN_BOX_PX)
            & (_area(clipped) >= 0.4 * _area(boxes)))
    crop, boxes = _dihedral(crop, clipped[keep], int(rng.integers(8)))
    gain = rng.uniform(1 - params.contrast_jitter, 1 + params.contrast_jitter)
    bias = (rng.uniform(1 - params.brightness_jitter, 1 + params.brightness_jitter) - gain) * 128
    crop = cv2.convertScaleAbs(crop, alpha=gain, beta=bias)
    return crop, boxes, classes[keep]


def _area(xyxy: np.ndarray) -> np.ndarray:
    return np.prod(xyxy[:, 2:] - xyxy[:, :2], axis=1)


def _dihedral(image: np.ndarray, xyxy: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Transform ``k`` of the square's 8 symmetries: ``k & 4`` transposes, then ``k & 1``
    flips left-right and ``k & 2`` up-down."""
    side = image.shape[0]
    boxes = xyxy.copy()
    if k & 4:
        image = np.ascontiguousarray(image.transpose(1, 0, 2))
        boxes = boxes[:, [1, 0, 3, 2]]
    if k & 1:
        image = image[:, ::-1]
        boxes[:, [0, 2]] = side - boxes[:, [2, 0]]
    if k & 2:
        image = image[::-1]
        boxes[:, [1, 3]] = side - boxes[:, [3, 1]]
    return np.ascontiguousarray(image), boxes


def centernet_targets(xyxy: np.ndarray, classes: np.ndarray, num_classes: int,
                      size_px: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Targets of one image of ``size_px = (W, H)``: heatmap ``(nc, H/8, W/8)``, regression
    ``(4, H/8, W/8)`` (log w, log h in stride units; offset x, y in cells) and its mask."""
    gw, gh = size_px[0] // STRIDE_PX, size_px[1] // STRIDE_PX
    heat = np.zeros((num_classes, gh, gw), np.float32)
    reg = np.zeros((4, gh, gw), np.float32)
    mask = np.zeros((gh, gw), np.float32)
    ys, xs = np.mgrid[0:gh, 0:gw].astype(np.float32)
    for box, c in zip(xyxy, classes.astype(int), strict=True):
        centre = 0.5 * (box[:2] + box[2:]) / STRIDE_PX
        size = (box[2:] - box[:2]) / STRIDE_PX
        ix, iy = (min(int(v), n - 1) for v, n in zip(centre, (gw, gh), strict=True))
        sx, sy = np.maximum(GAUSSIAN_ALPHA * size / 6.0, MIN_SIGMA_CELLS)
        # The peak sits on the centre cell exactly, as the decoder reads the peak's cell.
        g = np.exp(-((xs - ix) ** 2 / (2 * sx * sx) + (ys - iy) ** 2 / (2 * sy * sy)))
        np.maximum(heat[c], g, out=heat[c])
        reg[:, iy, ix] = (math.log(size[0]), math.log(size[1]), centre[0] - ix, centre[1] - iy)
        mask[iy, ix] = 1.0
    return heat, reg, mask


def make_batch(rng: np.random.Generator, samples: list[tuple[Path, np.ndarray]],
               batch_size: int, num_classes: int, params: AugmentParams
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Images ``(B, 3, S, S)`` float32 in [0, 1], heatmaps, regression targets, masks."""
    images, heats, regs, masks = [], [], [], []
    for k in rng.integers(len(samples), size=batch_size):
        path, labels = samples[int(k)]
        image = read_rgb(path)
        xyxy = labels_to_xyxy(labels, image.shape[1], image.shape[0])
        crop, boxes, classes = sample_crop(rng, image, xyxy, labels[:, 0], params)
        heat, reg, mask = centernet_targets(boxes, classes, num_classes,
                                            (params.crop_px, params.crop_px))
        images.append(crop.transpose(2, 0, 1))
        heats.append(heat)
        regs.append(reg)
        masks.append(mask)
    return (np.stack(images).astype(np.float32) / 255.0, np.stack(heats), np.stack(regs),
            np.stack(masks))
