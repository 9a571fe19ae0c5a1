"""``skyrelay train-detector``: render a training set, train the bundled CenterNet, export it.

Steps: write a YOLO training set of rendered frames under ``--data`` if that folder is empty
(``sim_fleet.training_set``); train for ``--minutes`` of wall clock (``perception.train``);
export to ``--out`` in the ultralytics ONNX layout; score it with ``OnnxDetector`` on the
held-out (val) frames; write the facts next to the model as ``<out>.json``.

Training saves ``<data>/checkpoint.pt`` every minute (weights, optimiser, where the schedule
stands, totals so far). ``--resume`` goes on from it: an interrupted run finishes its own
budget; a finished one gets ``--minutes`` more with a fresh warm-up and cosine decay.

Needs the ``train`` extra (torch, CPU build): ``pip install -e '.[train]'``.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from agent.cli import CliError

IMAGE_SIZE = (1280, 720)  # a 4K camera rendered at the size the detector letterboxes it to
# Wider than the sim's ~111 m: 50 m gives the vehicle sizes of a 4K frame cut in 2x2 tiles.
TRAIN_ALTITUDE_M = (50.0, 150.0)
VAL_FRACTION = 0.1
CHECKPOINT = "checkpoint.pt"


def add_arguments(parser) -> None:
    parser.add_argument("--data", type=Path, required=True,
                        help="training set folder (written there first if empty)")
    parser.add_argument("--out", type=Path, required=True, help="ONNX model to write")
    parser.add_argument("--minutes", type=float, default=10.0, help="training wall clock")
    parser.add_argument("--frames", type=int, default=1000,
                        help="frames to render when --data is empty")
    parser.add_argument("--seed", type=int, default=0, help="training set and training seed")
    parser.add_argument("--threads", type=int, default=2, help="torch and ONNX Runtime threads")
    parser.add_argument("--resume", action="store_true",
                        help=f"go on from <data>/{CHECKPOINT} of an earlier run")


def run(args) -> int:
    try:
        import torch
    except ImportError as e:
        raise CliError("torch is missing: install the train extra, "
                       "pip install -e '.[train]'") from e

    if not args.minutes > 0:
        raise CliError(f"--minutes must be positive, got {args.minutes}")
    if args.frames < 10:
        raise CliError(f"--frames must be at least 10, got {args.frames}")
    command = "skyrelay train-detector " + " ".join(sys.argv[2:])
    manifest = _training_set(args.data, args.frames, args.seed)
    facts = train_and_export(args.data, args.out, args.minutes * 60.0, args.seed, args.threads,
                             args.resume, command)
    facts["training_set"] = {k: manifest[k] for k in ("image_size", "seed", "counts", "note")
                             if k in manifest}
    facts["training_set"]["altitude_m"] = list(TRAIN_ALTITUDE_M)
    facts["torch"] = torch.__version__
    meta_path = args.out.with_suffix(".json")
    meta_path.write_text(json.dumps(facts, indent=2) + "\n")
    e = facts["evaluation"]
    print(f"wrote {args.out} ({facts['model_bytes'] / 1e6:.2f} MB) and {meta_path}: "
          f"AP50 {e['ap50']:.3f}, recall {e['recall']:.3f} at conf {e['conf_threshold']} "
          f"on {e['frames']} held-out frames ({e['boxes']} vehicles)")
    return 0


def _training_set(data: Path, frames: int, seed: int) -> dict:
    from sim_fleet.training_set import TrainingSetConfig, write_training_set

    manifest_path = data / "dataset.json"
    if manifest_path.is_file():
        return json.loads(manifest_path.read_text())
    if data.exists() and any(data.iterdir()):
        raise CliError(f"{data} is neither empty nor a training set (no dataset.json)")
    print(f"rendering {frames} frames into {data} ...", flush=True)
    start = time.monotonic()
    manifest = write_training_set(data, frames, seed, IMAGE_SIZE, VAL_FRACTION,
                                  TrainingSetConfig(altitude_m=TRAIN_ALTITUDE_M))
    print(f"rendered in {time.monotonic() - start:.0f} s", flush=True)
    return manifest


def train_and_export(data: Path, out: Path, budget_s: float, seed: int, threads: int,
                     resume: bool, command: str) -> dict:
    import torch

    from perception.train.dataset import read_split
    from perception.train.export import OPSET, export_onnx
    from perception.train.loop import TrainParams, train
    from perception.train.network import CenterNet
    from sim_fleet.training_set import CLASS_NAMES

    samples = read_split(data, "train")
    if not samples:
        raise CliError(f"{data}: no training images under images/train")
    net = CenterNet(len(CLASS_NAMES))
    totals = {"seconds": 0.0, "steps": 0, "crops": 0, "runs": []}
    params, optimizer_state = TrainParams(budget_s=budget_s, threads=threads), None
    path = data / CHECKPOINT
    if resume:
        if not path.is_file():
            raise CliError(f"--resume: no {path} from an earlier run")
        saved = torch.load(path, weights_only=True)
        net.load_state_dict(saved["state_dict"])
        totals = saved["totals"]
        if saved["schedule_s"] < saved["budget_s"]:  # interrupted: finish its schedule
            params = TrainParams(budget_s=saved["budget_s"], start_s=saved["schedule_s"],
                                 threads=threads)
            optimizer_state = saved["optimizer"]
    n_params = sum(p.numel() for p in net.parameters())
    print(f"training {n_params} parameters on {len(samples)} frames, "
          f"{(params.budget_s - params.start_s) / 60:.1f} min", flush=True)
    before = dict(totals)

    def checkpoint(stats, optimizer: dict) -> None:
        totals.update(seconds=round(before["seconds"] + stats.seconds, 1),
                      steps=before["steps"] + stats.steps, crops=before["crops"] + stats.crops,
                      runs=[*before["runs"], {"command": command,
                                              "seconds": round(stats.seconds, 1)}])
        torch.save({"state_dict": net.state_dict(), "optimizer": optimizer, "totals": totals,
                    "schedule_s": stats.schedule_s, "budget_s": params.budget_s}, path)

    stats = train(net, samples, params, np.random.default_rng([seed, 1, len(totals["runs"])]),
                  time.monotonic, checkpoint, optimizer_state)
    out.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(net, out, CLASS_NAMES, {
        "description": "skyrelay vehicle detector (CenterNet, stride 8) trained on renders",
        "author": "skyrelay", "license": "Apache-2.0"})
    blob = out.read_bytes()
    return {
        "model": out.name, "model_bytes": len(blob),
        "sha256": hashlib.sha256(blob).hexdigest(), "opset": OPSET,
        "architecture": "CenterNet, stride 8, peak picking in the graph, ultralytics layout",
        "parameters": n_params, "class_names": list(CLASS_NAMES),
        "training": {**totals, "crop_px": params.augment.crop_px,
                     "batch_size": params.batch_size, "final_loss": round(stats.final_loss, 4),
                     "threads": threads},
        "evaluation": evaluate_on_split(out, data, "val", threads),
    }


def evaluate_on_split(model: Path, data: Path, split: str, threads: int) -> dict:
    """AP50 and recall at conf 0.25 of ``model`` on one split of a training set."""
    from perception.onnx_detector import DetectorParams, OnnxDetector
    from perception.train.dataset import labels_to_xyxy, read_rgb, read_split
    from perception.train.evaluate import FrameTruth, evaluate
    from perception.yolo_decode import VEHICLE_CLASS_IDS
    from sim_fleet.training_set import CLASS_NAMES

    params = DetectorParams()
    detector = OnnxDetector(model, params, threads=threads)
    coco = np.array([VEHICLE_CLASS_IDS[name] for name in CLASS_NAMES])
    predictions, truths, seconds = [], [], 0.0
    for path, labels in read_split(data, split):
        image = read_rgb(path)
        start = time.perf_counter()
        predictions.append(detector.detect(image))
        seconds += time.perf_counter() - start
        truths.append(FrameTruth(labels_to_xyxy(labels, image.shape[1], image.shape[0]),
                                 coco[labels[:, 0].astype(int)]))
    if not truths:
        raise CliError(f"{data}: no held-out images under images/{split}")
    scores = evaluate(predictions, truths, 0.5, params.conf_threshold)
    return {"split": split, "frames": len(truths), "boxes": scores.n_truth,
            "iou_threshold": 0.5, "conf_threshold": params.conf_threshold,
            "ap50": round(scores.ap50, 4), "recall": round(scores.recall, 4),
            "precision": round(scores.precision, 4),
            "per_class_ap50": {str(k): round(v, 4) for k, v in scores.per_class_ap50.items()},
            "ms_per_frame": round(1000.0 * seconds / len(truths), 1)}
