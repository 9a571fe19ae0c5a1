"""Where the detector's time goes, and what a candidate network would cost, before training it.

ONNX Runtime's profile of the bundled model (and of each architecture of
``perception.train.network.ARCHITECTURES``, random weights, exported as ``train-detector``
exports) on a 1280x736 input, its kernel time summed by sub-network; then, in one process and
interleaved, ms of ``session.run`` on that input and ms of ``OnnxDetector.detect`` on rendered
1280x720 frames at 1280 px (``bench.detector``'s case "1280x720 frame at 1280 px"). A
network's speed does not depend on its weights, so the choice of architecture is made on
these figures. Needs the ``train`` extra (torch). Run from the repository root:

    .venv/bin/python -m bench.detector_arch [--threads 2] [--rounds 5] [--no-profile]
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

from perception.factory import BUNDLED_MODEL
from perception.onnx_detector import DetectorParams, OnnxDetector
from sim_fleet.render.training_set import CLASS_NAMES, TrainingSetConfig, sample_frame

SEED = 4242  # bench.detector's frames
INPUT_HW = (736, 1280)


def session(model: Path, threads: int, profile_prefix: str | None = None
            ) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    if profile_prefix is not None:
        options.enable_profiling, options.profile_file_prefix = True, profile_prefix
    return ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])


def profile(model: Path, threads: int, x: np.ndarray, prefix: str, runs: int = 10
            ) -> tuple[float, dict[str, float]]:
    """Kernel ms per run, and ms per run by sub-network (the node name's first parts)."""
    s = session(model, threads, prefix)
    s.run(None, {"images": x})
    for _ in range(runs):
        s.run(None, {"images": x})
    events = json.loads(Path(s.end_profiling()).read_text())
    by_part: dict[str, float] = collections.defaultdict(float)
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        name = e["name"][:-len("_kernel_time")]
        parts = name.strip("/").split("/")
        by_part["/".join(parts[1:3]) if len(parts) > 2 else "other"] += e["dur"]
    total = sum(by_part.values())
    # The first run (warm-up) is in the profile too: divide by every run.
    return total / (runs + 1) / 1e3, {k: v / (runs + 1) / 1e3 for k, v in by_part.items()}


def main(threads: int, rounds: int, do_profile: bool) -> None:
    import torch

    from perception.train.export import export_onnx
    from perception.train.network import ARCHITECTURES, CenterNet

    tmp = Path(tempfile.mkdtemp(prefix="detector_arch_"))
    models = {f"bundled ({BUNDLED_MODEL.name})": BUNDLED_MODEL}
    torch.manual_seed(0)
    for name, kwargs in ARCHITECTURES.items():
        net = CenterNet(len(CLASS_NAMES), **kwargs)
        path = tmp / f"{name}.onnx"
        export_onnx(net, path, CLASS_NAMES, {"gsd_m_per_px": "0.1400",
                                             "gsd_range_m_per_px": "[0.05, 0.16]"})
        models[f"{name} (random weights)"] = path
        print(f"{name}: {sum(p.numel() for p in net.parameters())} parameters, {kwargs}")
    x = np.random.default_rng(SEED).random((1, 3, *INPUT_HW), dtype=np.float32)
    if do_profile:
        for name, path in models.items():
            total, parts = profile(path, threads, x, str(tmp / path.stem))
            print(f"profile of {name}: {total:.1f} ms kernel time per "
                  f"{INPUT_HW[1]}x{INPUT_HW[0]} run")
            for part, ms in sorted(parts.items(), key=lambda t: -t[1])[:12]:
                print(f"  {ms:6.2f} ms  {100 * ms / total:5.1f} %  {part}")
    sessions = {name: session(path, threads) for name, path in models.items()}
    config = TrainingSetConfig(altitude_m=(100.0, 120.0))
    frames = [sample_frame(np.random.default_rng([SEED, i]), config, (1280, 720))[0]
              for i in range(3)]
    detectors = {name: OnnxDetector(path, DetectorParams(auto_gsd=False), threads=threads)
                 for name, path in models.items()}
    for name in models:
        sessions[name].run(None, {"images": x})
        detectors[name].detect(frames[0])
    run_ms = dict.fromkeys(models, float("inf"))
    detect_ms = dict.fromkeys(models, float("inf"))
    for _ in range(rounds):  # interleaved: load from elsewhere falls on every model alike
        for name in models:
            start = time.perf_counter()
            sessions[name].run(None, {"images": x})
            run_ms[name] = min(run_ms[name], 1e3 * (time.perf_counter() - start))
            start = time.perf_counter()
            for frame in frames:
                detectors[name].detect(frame)
            detect_ms[name] = min(detect_ms[name],
                                  1e3 * (time.perf_counter() - start) / len(frames))
    print(f"best of {rounds} rounds, {threads} threads: session.run on 1x3x{INPUT_HW[0]}x"
          f"{INPUT_HW[1]}, and detect on a 1280x720 frame at 1280 px")
    for name in models:
        print(f"  {name:32s} {run_ms[name]:7.1f} ms run  {detect_ms[name]:7.1f} ms detect")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--no-profile", action="store_true")
    args = parser.parse_args()
    main(args.threads, args.rounds, not args.no_profile)
