"""``skyrelay train-detector``: render a training set, train the bundled CenterNet, export it.

Steps: write a YOLO training set of rendered frames under ``--data`` if that folder is empty
(``sim_fleet.render.training_set``); train for ``--minutes`` of wall clock (``perception.train``) on
crops of the renders and, with ``--real DIR``, of real labelled frames (split by tile: the
``--real-val-tiles`` are held out); export to ``--out`` in the ultralytics ONNX layout, with
the GSD the model was trained for in its metadata; score it with ``OnnxDetector`` on the
held-out renders and real tiles, each frame scaled by its GSD; write the facts next to the
model as ``<out>.json``. ``--evaluate-only`` scores an exported model again;
``--calibrate-only`` exports the checkpoint's network again, its GSD and score power chosen
anew (after a change of the calibration rule), and scores it.

Training saves ``<data>/checkpoint.pt`` every minute (weights, optimiser, where the schedule
stands, totals so far). ``--resume`` goes on from it: an interrupted run finishes its own
budget; a finished one gets ``--minutes`` more with a fresh warm-up and cosine decay.

Needs the ``train`` extra (torch, CPU build): ``pip install -e '.[train]'``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from agent.command import CliError

IMAGE_SIZE = (1280, 720)  # a 4K camera rendered at the size the detector letterboxes it to
# From 35 m (a car ~95 px at 1280 px) to 150 m (~21 px): the GSDs crops are drawn from.
TRAIN_ALTITUDE_M = (35.0, 150.0)
VAL_FRACTION = 0.1
CHECKPOINT = "checkpoint.pt"
DEFAULT_REAL_VAL_TILES = "2"  # calibration (GSD, scores)
DEFAULT_REAL_TEST_TILES = "6"  # reported only, never used for a choice
ARCHITECTURE_NAMES = ("plain48", "sep32")  # perception.train.network.ARCHITECTURES (no torch here)
CALIBRATION_RENDERS = 25  # held-out renders used for calibration (each costs up to ~1 s)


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
    parser.add_argument("--learning-rate", type=float, default=3e-3,
                        help="peak learning rate (lower to fine-tune a resumed model)")
    parser.add_argument("--architecture", choices=sorted(ARCHITECTURE_NAMES),
                        default="plain48", help="network (perception.train.network."
                        "ARCHITECTURES); --resume keeps the checkpoint's")
    parser.add_argument("--real", type=Path, metavar="DIR",
                        help="real labelled frames (images/<tile>_<frame>.jpg, labels/...txt)")
    parser.add_argument("--real-val-tiles", default=DEFAULT_REAL_VAL_TILES, metavar="T,T",
                        help="tiles of --real held out for calibration")
    parser.add_argument("--real-test-tiles", default=DEFAULT_REAL_TEST_TILES, metavar="T,T",
                        help="tiles of --real held out for the reported scores only")
    parser.add_argument("--real-share", type=float, default=0.5,
                        help="share of training crops taken from --real")
    parser.add_argument("--real-gsd", type=float, metavar="M_PER_PX",
                        help="GSD of --real (default: estimated from its boxes)")
    parser.add_argument("--evaluate-only", action="store_true",
                        help="score the model at --out again and rewrite its facts")
    parser.add_argument("--calibrate-only", action="store_true",
                        help=f"export the network of <data>/{CHECKPOINT} to --out again, "
                        "calibrate and score it (its training facts kept)")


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
    if not 0.0 < args.learning_rate < 1.0:
        raise CliError(f"--learning-rate must be in (0, 1), got {args.learning_rate}")
    if not 0.0 <= args.real_share < 1.0:
        raise CliError(f"--real-share must be in [0, 1), got {args.real_share}")
    if args.real_gsd is not None and not 0.0 < args.real_gsd < 10.0:
        raise CliError(f"--real-gsd must be in (0, 10) m per px, got {args.real_gsd}")
    command = "skyrelay train-detector " + " ".join(sys.argv[2:])
    real = _real_sets(args)
    meta_path = args.out.with_suffix(".json")
    if args.evaluate_only or args.calibrate_only:
        if not meta_path.is_file():
            raise CliError(f"--evaluate-only/--calibrate-only: no {meta_path} beside the model")
        facts = json.loads(meta_path.read_text())
        if args.calibrate_only:
            trained = tuple(facts["gsd_range_m_per_px"])
            net = export_checkpoint(args.data, args.out, real, trained)
            facts["calibration"] = calibrate_and_export(args.out, args.data, real, args.threads,
                                                        net, trained)
            meta_path.write_text(json.dumps(facts, indent=2) + "\n")
    else:
        manifest = _training_set(args.data, args.frames, args.seed)
        facts = train_and_export(args.data, args.out, args.minutes * 60.0, args.seed,
                                 args.threads, args.resume, command, real, args.real_share,
                                 args.learning_rate, args.architecture)
        facts["calibration"] = calibrate_and_export(args.out, args.data, real, args.threads,
                                                    facts.pop("net"),
                                                    tuple(facts["gsd_range_m_per_px"]))
        facts["training_set"] = {k: manifest[k] for k in ("image_size", "seed", "counts",
                                                          "note") if k in manifest}
        facts["training_set"]["altitude_m"] = list(TRAIN_ALTITUDE_M)
        facts["torch"] = torch.__version__
        meta_path.write_text(json.dumps(facts, indent=2) + "\n")  # kept if scoring fails
    facts["evaluation"] = evaluate_on_split(args.out, args.data, "val", args.threads)
    if real is not None:
        train, val, test, tiles = real
        facts["real"] = {"source": str(args.real.name), "train_frames": len(train),
                         "gsd_m_per_px": round(train[0].gsd_m_per_px, 4),
                         "val_tiles": tiles[0], "test_tiles": tiles[1],
                         "share": args.real_share}
        facts["evaluation_real_val"] = evaluate_samples(
            args.out, val, args.threads, f"{args.real.name} tiles {tiles[0]} (calibration)")
        facts["evaluation_real"] = evaluate_samples(
            args.out, test, args.threads, f"{args.real.name} tiles {tiles[1]} (test)")
    blob = args.out.read_bytes()
    facts.update(model_bytes=len(blob), sha256=hashlib.sha256(blob).hexdigest())
    meta_path.write_text(json.dumps(facts, indent=2) + "\n")
    for e in (facts["evaluation"], facts.get("evaluation_real_val"),
              facts.get("evaluation_real")):
        if e is not None:
            print(f"{e['split']}: AP50 {e['ap50']:.3f}, recall {e['recall']:.3f}, precision "
                  f"{e['precision']:.3f} at conf {e['conf_threshold']} on {e['frames']} "
                  f"held-out frames ({e['boxes']} vehicles)")
    print(f"wrote {args.out} ({facts['model_bytes'] / 1e6:.2f} MB) and {meta_path}")
    return 0


def _real_sets(args):
    """``(train, val, test samples, (val tiles, test tiles))`` of ``--real``, or None."""
    if args.real is None:
        return None
    from perception.train.dataset import read_real_set

    stems = [p.stem for p in (args.real / "images").glob("*.jpg")]
    tiles = {stem.rsplit("_", 1)[0] for stem in stems}
    if not tiles:
        raise CliError(f"--real {args.real}: no images/<tile>_<frame>.jpg there")
    held = []
    for flag, text in (("--real-val-tiles", args.real_val_tiles),
                       ("--real-test-tiles", args.real_test_tiles)):
        chosen = {t.strip() for t in text.split(",") if t.strip()}
        if not chosen or not chosen < tiles:
            raise CliError(f"{flag} {text!r} must be some, not all, of the tiles of "
                           f"{args.real}: {sorted(tiles)}")
        held.append(chosen)
    if held[0] & held[1] or held[0] | held[1] == tiles:
        raise CliError(f"--real-val-tiles and --real-test-tiles must be apart and leave "
                       f"tiles to train on, got {sorted(held[0])} and {sorted(held[1])}")
    try:
        train = read_real_set(args.real, tiles - held[0] - held[1], args.real_gsd)
        gsd = train[0].gsd_m_per_px
        val, test = (read_real_set(args.real, chosen, gsd) for chosen in held)
    except (OSError, ValueError) as e:
        raise CliError(f"--real {args.real}: {e}") from e
    return train, val, test, tuple(sorted(chosen) for chosen in held)


def _training_set(data: Path, frames: int, seed: int) -> dict:
    from sim_fleet.render.training_set import TrainingSetConfig, write_training_set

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
                     resume: bool, command: str, real, real_share: float,
                     learning_rate: float, architecture: str = "plain48") -> dict:
    import torch

    from perception.train.dataset import read_split
    from perception.train.export import OPSET, export_onnx
    from perception.train.loop import TrainParams, train
    from perception.train.network import ARCHITECTURES, CenterNet
    from sim_fleet.render.training_set import CLASS_NAMES

    samples = read_split(data, "train")
    if not samples:
        raise CliError(f"{data}: no training images under images/train")
    pools = [(samples, 1.0 - real_share)] + ([(real[0], real_share)] if real else [])
    path = data / CHECKPOINT
    if resume and path.is_file():  # the checkpoint's network, whatever --architecture says
        architecture = torch.load(path, weights_only=True).get("architecture", "plain48")
    net = CenterNet(len(CLASS_NAMES), **ARCHITECTURES[architecture])
    totals = {"seconds": 0.0, "steps": 0, "crops": 0, "runs": []}
    params = TrainParams(budget_s=budget_s, threads=threads, learning_rate=learning_rate)
    optimizer_state = None
    if resume:
        if not path.is_file():
            raise CliError(f"--resume: no {path} from an earlier run")
        saved = torch.load(path, weights_only=True)
        net.load_state_dict(saved["state_dict"])
        totals = saved["totals"]
        if saved["schedule_s"] < saved["budget_s"]:  # interrupted: finish its schedule
            params = TrainParams(budget_s=saved["budget_s"], start_s=saved["schedule_s"],
                                 threads=threads, learning_rate=learning_rate)
            optimizer_state = saved["optimizer"]
    n_params = sum(p.numel() for p in net.parameters())
    minutes = (params.budget_s - params.start_s) / 60
    print(f"training {architecture}, {n_params} parameters on "
          f"{sum(len(p) for p, _ in pools)} frames, {minutes:.1f} min", flush=True)
    before = dict(totals)

    def checkpoint(stats, optimizer: dict) -> None:
        totals.update(seconds=round(before["seconds"] + stats.seconds, 1),
                      steps=before["steps"] + stats.steps, crops=before["crops"] + stats.crops,
                      runs=[*before["runs"], {"command": command,
                                              "seconds": round(stats.seconds, 1)}])
        torch.save({"state_dict": net.state_dict(), "optimizer": optimizer, "totals": totals,
                    "schedule_s": stats.schedule_s, "budget_s": params.budget_s,
                    "architecture": architecture}, path)

    stats = train(net, pools, params, np.random.default_rng([seed, 1, len(totals["runs"])]),
                  time.monotonic, checkpoint, optimizer_state)
    out.parent.mkdir(parents=True, exist_ok=True)
    lo, hi = params.augment.gsd_range_m_per_px
    # Scores and GSD as trained; calibrate_and_export chooses both and exports again.
    export_onnx(net, out, CLASS_NAMES, model_metadata(math.sqrt(lo * hi), (lo, hi), real))
    return {
        "net": net, "model": out.name, "opset": OPSET,
        "architecture": f"CenterNet ({architecture}), stride 8, peak picking in the graph, "
                        "ultralytics layout",
        "parameters": n_params, "class_names": list(CLASS_NAMES),
        "gsd_range_m_per_px": [lo, hi],
        "training": {**totals, "crop_px": params.augment.crop_px,
                     "batch_size": params.batch_size, "final_loss": round(stats.final_loss, 4),
                     "threads": threads},
    }


def export_checkpoint(data: Path, out: Path, real, gsd_range: tuple[float, float]):
    """The network of ``<data>/checkpoint.pt``, exported to ``out`` with scores to the power 1
    and the GSD range it was trained for (what ``calibrate_and_export`` starts from)."""
    import torch

    from perception.train.export import export_onnx
    from perception.train.network import ARCHITECTURES, CenterNet
    from sim_fleet.render.training_set import CLASS_NAMES

    path = data / CHECKPOINT
    if not path.is_file():
        raise CliError(f"--calibrate-only: no {path}")
    saved = torch.load(path, weights_only=True)
    net = CenterNet(len(CLASS_NAMES), **ARCHITECTURES[saved.get("architecture", "plain48")])
    net.load_state_dict(saved["state_dict"])
    lo, hi = gsd_range
    export_onnx(net, out, CLASS_NAMES, model_metadata(math.sqrt(lo * hi), (lo, hi), real))
    return net


def model_metadata(gsd_m_per_px: float, gsd_range: tuple[float, float], real) -> dict:
    return {"description": "skyrelay vehicle detector (CenterNet, stride 8) trained on renders"
                           + (" and real drone frames" if real else ""),
            "author": "skyrelay", "license": "Apache-2.0",
            "gsd_m_per_px": f"{gsd_m_per_px:.4f}", "gsd_range_m_per_px": repr(list(gsd_range))}


def calibrate_and_export(out: Path, data: Path, real, threads: int, net,
                         gsd_range: tuple[float, float]) -> dict:
    """Choose the model's GSD and score power on held-out renders and real val tiles
    (``perception.train.calibrate``), export it again with them; the facts."""
    from perception.train.calibrate import calibrate
    from perception.train.dataset import read_split
    from perception.train.export import export_onnx
    from sim_fleet.render.training_set import CLASS_NAMES

    sets = [read_split(data, "val")[:CALIBRATION_RENDERS]] + ([real[1]] if real else [])
    print(f"calibrating on {' + '.join(str(len(s)) for s in sets)} held-out frames ...",
          flush=True)
    result = calibrate(out, sets, threads)
    read_range = (gsd_range[0], result.coarsest_gsd_m_per_px)
    export_onnx(net, out, CLASS_NAMES, model_metadata(result.gsd_m_per_px, read_range, real),
                score_power=result.score_power)
    return {"gsd_m_per_px": result.gsd_m_per_px, "gsd_range_m_per_px": list(read_range),
            "score_power": result.score_power,
            "best_f1_and_conf_by_gsd": {str(g): v for g, v in result.best_f1_by_gsd.items()},
            "frames": [len(s) for s in sets]}


def evaluate_on_split(model: Path, data: Path, split: str, threads: int) -> dict:
    """Scores of ``model`` on one split of a rendered training set."""
    from perception.train.dataset import read_split

    samples = read_split(data, split)
    if not samples:
        raise CliError(f"{data}: no held-out images under images/{split}")
    return evaluate_samples(model, samples, threads, f"renders {split}")


def evaluate_samples(model: Path, samples, threads: int, name: str) -> dict:
    """AP50, recall and precision at conf 0.25 of ``model`` on ``samples``, each frame
    scaled by its GSD, and the time per frame."""
    from perception.onnx_detector import DetectorParams, OnnxDetector
    from perception.train.dataset import labels_to_xyxy, read_rgb
    from perception.train.evaluate import FrameTruth, evaluate
    from perception.class_map import VEHICLE_CLASS_IDS
    from sim_fleet.render.training_set import CLASS_NAMES

    params = DetectorParams()
    detector = OnnxDetector(model, params, threads=threads)
    coco = np.array([VEHICLE_CLASS_IDS[name] for name in CLASS_NAMES])
    predictions, truths, seconds = [], [], 0.0
    for sample in samples:
        image = read_rgb(sample.path)
        start = time.perf_counter()
        predictions.append(detector.detect(image, gsd_m_per_px=sample.gsd_m_per_px))
        seconds += time.perf_counter() - start
        truths.append(FrameTruth(labels_to_xyxy(sample.labels, image.shape[1], image.shape[0]),
                                 coco[sample.labels[:, 0].astype(int)]))
    scores = evaluate(predictions, truths, 0.5, params.conf_threshold)
    return {"split": name, "frames": len(truths), "boxes": scores.n_truth,
            "iou_threshold": 0.5, "conf_threshold": params.conf_threshold,
            "ap50": round(scores.ap50, 4), "recall": round(scores.recall, 4),
            "precision": round(scores.precision, 4),
            "per_class_ap50": {str(k): round(v, 4) for k, v in scores.per_class_ap50.items()},
            "ms_per_frame": round(1000.0 * seconds / len(truths), 1)}
