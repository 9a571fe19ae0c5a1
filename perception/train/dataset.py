"""Training batches from YOLO training sets: skyrelay's renders and real labelled frames.

A sample is a square crop of a frame: centred near a labelled vehicle most of the time (the
rest anywhere, for background; the vehicle drawn with weight 1 / sqrt(count of its class in the
frame), so trucks and buses among many cars are centred more often), often turned by up to 45
degrees, then under a random one of the 8 flips and quarter turns (a nadir view has no up). Its
scale brings the frame to a ground sampling distance (GSD) drawn from ``gsd_range_m_per_px``:
the model learns vehicles at the sizes they have at those GSDs, and the detector scales each
frame to the model's GSD when it knows the frame's (so one model serves every altitude and
camera). A sample of unknown GSD gets ``scale_range`` instead.

Real footage differs from renders in ways the crop imitates: colour and exposure, blur,
sensor noise and JPEG artefacts, and road clutter (markings, curbs, people) drawn away from
the vehicles. A share of the crops is pure noise or texture with no vehicle, so the model
learns to leave such frames empty.

Targets are CenterNet's at stride 8: per class a heatmap with an elliptic gaussian at each box
centre (TTFNet's sigma: ``alpha * side / 6``), and at the centre cell the log size in stride
units and the centre's offset within the cell. A vehicle the crop cuts (less than
``KEEP_VISIBLE`` of its box inside) is neither a vehicle nor background: its cells are -1,
ignored by the loss, so the front half of a bus is not taught as a vehicle of its own.

numpy and OpenCV only (no torch): the arrays become tensors in ``perception.train.loop``.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from perception.gsd_scale import estimate_gsd as gsd_from_boxes

STRIDE_PX = 8
GAUSSIAN_ALPHA = 0.54  # TTFNet's
MIN_SIGMA_CELLS = 0.5  # small vehicles still get a peak wider than one cell
CENTRE_JITTER = 0.25  # object-centred crops: the centre moves this share of the crop
MIN_BOX_PX = 2.0  # boxes smaller than this after cropping are dropped from the targets
KEEP_VISIBLE = 0.7  # share of a box inside the crop for it to be a target (less: ignored)
IGNORE = -1  # class of a cut vehicle, and its heatmap cells
IGNORE_CLEAR_HEAT = 0.01  # a cut vehicle's cells nearer another vehicle's centre stay its
PAD_GREY = 114


@dataclass(frozen=True)
class AugmentParams:
    """Crop side (px, a multiple of 8), GSD and scale ranges, shares and jitters."""

    crop_px: int = 320
    # Log-uniform; a car 22..56 px, a bus 60..150. The detector runs frames at the calibrated
    # GSD (0.14 m/px) or their own up to 0.16 (perception.gsd_scale), and probes unknown ones
    # at 1/4 and 1/2 of their size: 0.05-0.2 before spent training on sizes it never sees
    # (buses up to 240 px, cut by the 320 px crops).
    gsd_range_m_per_px: tuple[float, float] = (0.08, 0.2)
    scale_range: tuple[float, float] = (0.8, 1.25)  # for samples of unknown GSD
    object_centred_share: float = 0.8
    rotate_share: float = 0.5  # of crops turned by up to 45 deg
    brightness_jitter: float = 0.25  # multiplicative, +-
    contrast_jitter: float = 0.25
    hue_jitter_deg: float = 10.0
    saturation_jitter: float = 0.35
    blur_share: float = 0.25  # of crops blurred (gaussian, sigma up to 1.5 px)
    noise_share: float = 0.25  # of crops with sensor noise (sigma up to 8 DN)
    jpeg_share: float = 0.3  # of crops compressed again (quality 30..90)
    clutter_share: float = 0.5  # of crops with markings, curbs and small blobs drawn in
    negative_share: float = 0.05  # of crops that are noise or texture with no vehicle
    mosaic_share: float = 0.5  # of crops of four frames of one GSD side by side

    def __post_init__(self) -> None:
        if not (isinstance(self.crop_px, int) and self.crop_px >= 64
                and self.crop_px % STRIDE_PX == 0):
            raise ValueError(f"augment crop_px must be an int >= 64, a multiple of "
                             f"{STRIDE_PX}, got {self.crop_px!r}")
        lo, hi = self.scale_range
        if not 0.1 <= lo <= hi <= 10.0:
            raise ValueError(f"augment scale_range must be 0.1 <= lo <= hi <= 10, "
                             f"got {self.scale_range!r}")
        lo, hi = self.gsd_range_m_per_px
        if not 0.005 <= lo <= hi <= 1.0:
            raise ValueError(f"augment gsd_range_m_per_px must be 0.005 <= lo <= hi <= 1, "
                             f"got {self.gsd_range_m_per_px!r}")
        if not 0.0 <= self.hue_jitter_deg <= 90.0:
            raise ValueError(f"augment hue_jitter_deg must be in [0, 90], "
                             f"got {self.hue_jitter_deg!r}")
        for name in ("object_centred_share", "rotate_share", "brightness_jitter",
                     "contrast_jitter",
                     "saturation_jitter", "blur_share", "noise_share", "jpeg_share",
                     "clutter_share", "negative_share", "mosaic_share"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"augment {name} must be in [0, 1], got {value!r}")


@dataclass(frozen=True)
class Sample:
    """A labelled frame: its path, labels ``(K, 5)`` (class cx cy w h, normalised), ground
    sampling distance (m per pixel; None: unknown), and whether its classes are unknown (a
    real set that labels every vehicle alike: any class will do for its boxes)."""

    path: Path
    labels: np.ndarray
    gsd_m_per_px: float | None
    class_agnostic: bool = False


def read_split(root: Path, split: str) -> list[Sample]:
    """The samples of a split of a training set ``sim_fleet.render.training_set`` wrote, with the
    per-image GSD of its manifest."""
    manifest = root / "dataset.json"
    gsd = json.loads(manifest.read_text()).get("gsd_m_per_px", {}) if manifest.is_file() else {}
    return [Sample(path, labels, gsd.get(path.stem))
            for path, labels in _labelled(root / "images" / split, root / "labels" / split)]


def read_real_set(root: Path, tiles: set[str] | None = None,
                  gsd_m_per_px: float | None = None) -> list[Sample]:
    """Frames of a real YOLO set laid out as ``images/<tile>_<frame>.jpg`` and
    ``labels/<tile>_<frame>.txt``, those of ``tiles`` only (None: all; frames of one tile
    are near-duplicates, so sets are split by tile). Every class is taken as class 0 (car:
    such sets label every vehicle alike). The GSD is ``gsd_m_per_px``, else estimated from
    the boxes (``estimate_gsd``)."""
    pairs = [(path, labels) for path, labels in _labelled(root / "images", root / "labels")
             if tiles is None or path.stem.rsplit("_", 1)[0] in tiles]
    if not pairs:
        raise ValueError(f"{root}: no labelled images" + (f" of tiles {sorted(tiles)}"
                                                           if tiles else ""))
    for _, labels in pairs:
        labels[:, 0] = 0.0
    gsd = gsd_m_per_px if gsd_m_per_px is not None else estimate_gsd(
        [(labels, read_rgb(path).shape[1::-1]) for path, labels in pairs[:50]])
    return [Sample(path, labels, gsd, class_agnostic=True) for path, labels in pairs]


def estimate_gsd(frames: list[tuple[np.ndarray, tuple[int, int]]]) -> float:
    """GSD (m per px) of frames ``(labels, (width, height))`` from their pooled boxes
    (``perception.gsd_scale.estimate_gsd``)."""
    boxes = [labels_to_xyxy(labels, w, h) for labels, (w, h) in frames]
    gsd = gsd_from_boxes(np.vstack(boxes)) if boxes else None
    if gsd is None:
        raise ValueError("cannot estimate a GSD from frames with so few boxes")
    return gsd


def _labelled(images: Path, labels: Path) -> list[tuple[Path, np.ndarray]]:
    out = []
    for path in sorted(images.glob("*.jpg")):
        label_path = labels / f"{path.stem}.txt"
        rows = [line.split() for line in label_path.read_text().splitlines() if line.strip()]
        out.append((path, np.array(rows, dtype=np.float64).reshape(-1, 5)))
    return out


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise OSError(f"cannot read training image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


# Training reads each frame thousands of times and decoding was half of a batch's time: the
# decoded frames are kept (about 3 GB for 900 renders of 1280x720 and 500 real 640x640 tiles).
# Read-only: crops and mosaics are copies.
@functools.lru_cache(maxsize=4096)
def _training_rgb(path: Path) -> np.ndarray:
    image = read_rgb(path)
    image.flags.writeable = False
    return image


def labels_to_xyxy(labels: np.ndarray, width: int, height: int) -> np.ndarray:
    """Normalised ``cx cy w h`` columns of YOLO labels to pixel ``xyxy``."""
    c = labels[:, 1:3] * [width, height]
    half = labels[:, 3:5] * [width, height] / 2.0
    return np.hstack([c - half, c + half]).reshape(-1, 4)


def sample_crop(rng: np.random.Generator, image: np.ndarray, xyxy: np.ndarray,
                classes: np.ndarray, params: AugmentParams, gsd_m_per_px: float | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One augmented crop ``(S, S, 3)`` uint8 and its boxes ``(K, 4)`` and classes ``(K,)``."""
    h, w = image.shape[:2]
    side = params.crop_px
    if gsd_m_per_px is None:
        scale = math.exp(rng.uniform(*np.log(params.scale_range)))
    else:
        scale = gsd_m_per_px / math.exp(rng.uniform(*np.log(params.gsd_range_m_per_px)))
    window = side / scale  # source pixels covered by the crop
    if len(xyxy) and rng.random() < params.object_centred_share:
        centre = (xyxy[_centre_vehicle(rng, classes)].reshape(2, 2).mean(axis=0)
                  + rng.uniform(-CENTRE_JITTER, CENTRE_JITTER, 2) * window)
    else:
        centre = rng.uniform([0.0, 0.0], [w, h])
    # Source point p lands at scale * R (p - centre) + side / 2: a road at any angle, not
    # only those of the training frames (the quarter turns come after).
    angle = rng.uniform(-math.pi / 4, math.pi / 4) if rng.random() < params.rotate_share else 0.0
    linear = scale * np.array([[math.cos(angle), -math.sin(angle)],
                               [math.sin(angle), math.cos(angle)]])
    affine = np.hstack([linear, (side / 2.0 - linear @ centre)[:, None]])
    # Area averaging when shrinking, as a camera at that GSD would see it.
    flags = cv2.INTER_AREA if scale < 1.0 and angle == 0.0 else cv2.INTER_LINEAR
    crop = cv2.warpAffine(image, affine, (side, side), flags=flags,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(PAD_GREY,) * 3)
    boxes = _warp_boxes(xyxy, affine)
    clipped = np.clip(boxes, 0.0, side)
    seen = ((clipped[:, 2] - clipped[:, 0] >= MIN_BOX_PX)
            & (clipped[:, 3] - clipped[:, 1] >= MIN_BOX_PX))
    whole = seen & (_area(clipped) >= KEEP_VISIBLE * _area(boxes))
    crop, boxes = _dihedral(crop, clipped[seen], int(rng.integers(8)))
    if rng.random() < params.clutter_share:
        draw_clutter(rng, crop, boxes)
    return photometric(rng, crop, params), boxes, np.where(whole, classes, IGNORE)[seen]


def _centre_vehicle(rng: np.random.Generator, classes: np.ndarray) -> int:
    """Index of the vehicle a crop is centred on, weighted 1 / sqrt(count of its class)."""
    _, inverse, counts = np.unique(classes, return_inverse=True, return_counts=True)
    weights = 1.0 / np.sqrt(counts[inverse])
    return int(rng.choice(len(classes), p=weights / weights.sum()))


def photometric(rng: np.random.Generator, crop: np.ndarray, params: AugmentParams
                ) -> np.ndarray:
    """Colour, exposure, blur, sensor noise and JPEG artefacts of another camera."""
    hsv = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-1, 1) * params.hue_jitter_deg / 2.0) % 180.0
    hsv[..., 1] *= rng.uniform(1 - params.saturation_jitter, 1 + params.saturation_jitter)
    crop = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB)
    gain = rng.uniform(1 - params.contrast_jitter, 1 + params.contrast_jitter)
    bias = (rng.uniform(1 - params.brightness_jitter, 1 + params.brightness_jitter) - gain) * 128
    crop = cv2.convertScaleAbs(crop, alpha=gain, beta=bias)
    if rng.random() < params.blur_share:
        crop = cv2.GaussianBlur(crop, (0, 0), rng.uniform(0.3, 1.5))
    if rng.random() < params.noise_share:
        noise = rng.normal(0.0, rng.uniform(1.0, 8.0), crop.shape)
        crop = np.clip(crop + noise, 0, 255).astype(np.uint8)
    if rng.random() < params.jpeg_share:
        ok, blob = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY,
                                               int(rng.integers(30, 91))])
        crop = cv2.imdecode(blob, cv2.IMREAD_UNCHANGED) if ok else crop
    return np.ascontiguousarray(crop)


CLUTTER_COLOURS = ((235, 235, 230), (225, 195, 60), (150, 150, 145), (40, 40, 40),
                   (200, 60, 50), (60, 120, 200))


def draw_clutter(rng: np.random.Generator, crop: np.ndarray, boxes: np.ndarray) -> None:
    """Draw, in place and clear of ``boxes``, what real roads have and renders lack: long
    markings and curbs, crosswalk bars, and small blobs (people, bikes, manholes)."""
    side = crop.shape[0]
    occupied = np.zeros(crop.shape[:2], np.uint8)
    for x1, y1, x2, y2 in boxes.round().astype(int):
        occupied[max(y1 - 2, 0):y2 + 3, max(x1 - 2, 0):x2 + 3] = 1
    layer = crop.copy()
    for _ in range(int(rng.integers(1, 7))):
        colour = tuple(int(c) for c in CLUTTER_COLOURS[int(rng.integers(len(CLUTTER_COLOURS)))])
        kind = rng.random()
        if kind < 0.45:  # a marking or curb: a long thin line
            p, q = rng.uniform(-0.2, 1.2, (2, 2)) * side
            cv2.line(layer, tuple(p.astype(int)), tuple(q.astype(int)), colour,
                     int(rng.integers(1, 5)), cv2.LINE_AA)
        elif kind < 0.7:  # crosswalk or stop-line bars
            centre = rng.uniform(0, side, 2)
            angle, bar, gap = rng.uniform(0, math.pi), rng.uniform(4, 25), rng.uniform(3, 10)
            for k in range(int(rng.integers(2, 8))):
                offset = centre + k * (gap + 4) * np.array([math.cos(angle), math.sin(angle)])
                rect = ((float(offset[0]), float(offset[1])), (4.0, bar), math.degrees(angle))
                cv2.fillPoly(layer, [cv2.boxPoints(rect).astype(np.int32)], colour)
        else:  # a person, a bike, a manhole, a bush
            centre = tuple(rng.uniform(0, side, 2).astype(int))
            axes = tuple(rng.uniform(1.5, 7.0, 2).astype(int))
            cv2.ellipse(layer, centre, axes, rng.uniform(0, 180), 0, 360, colour, -1,
                        cv2.LINE_AA)
    free = occupied == 0
    crop[free] = layer[free]


def negative_crop(rng: np.random.Generator, side: int) -> np.ndarray:
    """A crop with no vehicle: white, coloured or low-frequency noise, or a flat colour."""
    kind = rng.integers(4)
    if kind == 0:
        image = rng.integers(0, 256, (side, side, 3))
    elif kind == 1:
        image = rng.normal(rng.uniform(40, 200), rng.uniform(5, 80), (side, side, 3))
    elif kind == 2:
        cells = int(rng.integers(4, 41))
        coarse = rng.uniform(0, 255, (cells, cells, 3)).astype(np.float32)
        image = cv2.resize(coarse, (side, side), interpolation=cv2.INTER_CUBIC)
        image = image + rng.normal(0.0, rng.uniform(0, 20), image.shape)
    else:
        image = np.broadcast_to(rng.uniform(0, 255, 3), (side, side, 3))
    return np.ascontiguousarray(np.clip(image, 0, 255).astype(np.uint8))


def _warp_boxes(xyxy: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """The axis-aligned boxes of ``xyxy`` boxes under ``affine`` (a vehicle seen from above
    fills its box, so the box of its turned box is its own)."""
    corners = xyxy[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2)
    moved = corners @ affine[:, :2].T + affine[:, 2]
    return np.hstack([moved.min(axis=1), moved.max(axis=1)]).reshape(-1, 4)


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
    ``(4, H/8, W/8)`` (log w, log h in stride units; offset x, y in cells) and its mask.
    Boxes of class ``IGNORE`` set the cells they cover, away from other vehicles, to -1."""
    gw, gh = size_px[0] // STRIDE_PX, size_px[1] // STRIDE_PX
    heat = np.zeros((num_classes, gh, gw), np.float32)
    reg = np.zeros((4, gh, gw), np.float32)
    mask = np.zeros((gh, gw), np.float32)
    ys, xs = np.mgrid[0:gh, 0:gw].astype(np.float32)
    classes = classes.astype(int)
    for box, c in zip(xyxy[classes != IGNORE], classes[classes != IGNORE], strict=True):
        centre = 0.5 * (box[:2] + box[2:]) / STRIDE_PX
        size = (box[2:] - box[:2]) / STRIDE_PX
        ix, iy = (min(int(v), n - 1) for v, n in zip(centre, (gw, gh), strict=True))
        sx, sy = np.maximum(GAUSSIAN_ALPHA * size / 6.0, MIN_SIGMA_CELLS)
        # The peak sits on the centre cell exactly, as the decoder reads the peak's cell.
        g = np.exp(-((xs - ix) ** 2 / (2 * sx * sx) + (ys - iy) ** 2 / (2 * sy * sy)))
        np.maximum(heat[c], g, out=heat[c])
        reg[:, iy, ix] = (math.log(size[0]), math.log(size[1]), centre[0] - ix, centre[1] - iy)
        mask[iy, ix] = 1.0
    clear = heat.max(axis=0) < IGNORE_CLEAR_HEAT
    for x1, y1, x2, y2 in xyxy[classes == IGNORE] / STRIDE_PX:
        cells = np.zeros_like(clear)
        cells[int(y1):math.ceil(y2), int(x1):math.ceil(x2)] = True
        heat[:, cells & clear] = IGNORE
    return heat, reg, mask


def mosaic(samples: list[Sample]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four frames of one GSD side by side, 2 x 2 (YOLO's mosaic): a shrunk small frame fills
    a crop with vehicles instead of padding. Image, boxes ``(K, 4)`` in its pixels, labels."""
    images = [_training_rgb(s.path) for s in samples]
    cell_h = max(i.shape[0] for i in images)
    cell_w = max(i.shape[1] for i in images)
    canvas = np.full((2 * cell_h, 2 * cell_w, 3), PAD_GREY, np.uint8)
    boxes, labels = [], []
    for k, (image, sample) in enumerate(zip(images, samples, strict=True)):
        y0, x0 = (k // 2) * cell_h, (k % 2) * cell_w
        h, w = image.shape[:2]
        canvas[y0:y0 + h, x0:x0 + w] = image
        boxes.append(labels_to_xyxy(sample.labels, w, h) + [x0, y0, x0, y0])
        labels.append(sample.labels)
    return canvas, np.vstack(boxes), np.vstack(labels)


def make_batch(rng: np.random.Generator, pools: list[tuple[list[Sample], float]],
               batch_size: int, num_classes: int, params: AugmentParams
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Images ``(B, 3, S, S)`` float32 in [0, 1], heatmaps, regression targets, masks, and
    which crops are class-agnostic ``(B,)``.

    ``pools``: ``(samples, share)``, each crop drawn from a pool by share (renders and real
    frames, say), after ``params.negative_share`` of them are made negatives."""
    shares = np.array([share for _, share in pools], float)
    side = params.crop_px
    images, heats, regs, masks, agnostic = [], [], [], [], []
    for _ in range(batch_size):
        agnostic.append(False)
        if rng.random() < params.negative_share:
            crop, boxes, classes = negative_crop(rng, side), np.zeros((0, 4)), np.zeros(0)
        else:
            samples = pools[int(rng.choice(len(pools), p=shares / shares.sum()))][0]
            picked = [samples[int(k)] for k in rng.integers(len(samples), size=4)]
            if rng.random() < params.mosaic_share and len({s.gsd_m_per_px for s in picked}) == 1:
                image, xyxy, labels = mosaic(picked)
            else:
                image, labels = _training_rgb(picked[0].path), picked[0].labels
                xyxy = labels_to_xyxy(labels, image.shape[1], image.shape[0])
            crop, boxes, classes = sample_crop(rng, image, xyxy, labels[:, 0], params,
                                               picked[0].gsd_m_per_px)
            agnostic[-1] = picked[0].class_agnostic
        heat, reg, mask = centernet_targets(boxes, classes, num_classes, (side, side))
        images.append(crop.transpose(2, 0, 1))
        heats.append(heat)
        regs.append(reg)
        masks.append(mask)
    return (np.stack(images).astype(np.float32) / 255.0, np.stack(heats), np.stack(regs),
            np.stack(masks), np.array(agnostic))
