"""INT8 against fp32: ONNX Runtime static quantization of the bundled model, timed in one run.

The bundled model is quantized (QOperator and QDQ formats, per-channel weights, convolutions
only) with calibration frames rendered by ``sim_fleet.render.training_set`` and, with
``--real DIR``, real frames; then both models run the same 1280x720 input at the same thread
count, and on real tiles their recall is compared. Run from the repository root (needs the
``dev`` extra's onnx):

    .venv/bin/python -m bench.quantize [--threads 2] [--real DIR --tiles 2,6]

Whether INT8 pays depends on the CPU: without VNNI (AVX-512 VNNI or AVX-VNNI) ONNX Runtime's
integer convolutions are no faster than its fp32 ones.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from perception.factory import BUNDLED_MODEL
from perception.yolo_decode import letterbox, to_input_tensor
from sim_fleet.render.training_set import TrainingSetConfig, sample_frame

SEED = 5151  # not a training seed
INPUT_HW = (736, 1280)


def calibration_frames(n: int, real: Path | None) -> list[np.ndarray]:
    frames = [sample_frame(np.random.default_rng([SEED, i]), TrainingSetConfig(),
                           (1280, 720))[0] for i in range(n)]
    if real is not None:
        import cv2

        for path in sorted((real / "images").glob("*.jpg"))[::40][:n]:
            frames.append(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
    return [to_input_tensor(letterbox(f, INPUT_HW)[0], np.float32) for f in frames]


def quantize(source: Path, target: Path, inputs: list[np.ndarray], operator_format: bool
             ) -> None:
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._inputs = iter(inputs)

        def get_next(self):
            tensor = next(self._inputs, None)
            return None if tensor is None else {"images": tensor}

    prepared = target.with_name("prepared.onnx")
    quant_pre_process(str(source), str(prepared), skip_symbolic_shape=True)
    quantize_static(str(prepared), str(target), Reader(),
                    quant_format=QuantFormat.QOperator if operator_format else QuantFormat.QDQ,
                    activation_type=QuantType.QUInt8,
                    weight_type=QuantType.QUInt8 if operator_format else QuantType.QInt8,
                    per_channel=True, op_types_to_quantize=["Conv"])


def ms_per_run(model: Path, tensor: np.ndarray, threads: int, repeats: int) -> float:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    session.run(None, {"images": tensor})
    start = time.perf_counter()
    for _ in range(repeats):
        session.run(None, {"images": tensor})
    return 1e3 * (time.perf_counter() - start) / repeats


def main(threads: int, repeats: int, real: Path | None, tiles: set[str]) -> None:
    inputs = calibration_frames(8, real)
    with tempfile.TemporaryDirectory() as folder:
        models = {"fp32": BUNDLED_MODEL}
        for name, operator_format in (("int8 QOperator", True), ("int8 QDQ", False)):
            models[name] = Path(folder) / f"{name.split()[1]}.onnx"
            quantize(BUNDLED_MODEL, models[name], inputs, operator_format)
        base = None
        print(f"{BUNDLED_MODEL.name}, input {INPUT_HW[1]}x{INPUT_HW[0]}, {threads} threads, "
              f"mean of {repeats}")
        for name, model in models.items():
            ms = ms_per_run(model, inputs[0], threads, repeats)
            base = base or ms
            line = f"  {name:15s} {ms:7.1f} ms/run  ({base / ms:.2f}x fp32)"
            if real is not None:
                from bench.detector import real_scores
                from perception.train.dataset import read_real_set

                line += "  " + real_scores(model, read_real_set(real, tiles), threads, True)
            print(line)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--real", type=Path, help="real labelled frames (YOLO, by tile)")
    parser.add_argument("--tiles", default="2,6", help="tiles of --real to score")
    args = parser.parse_args()
    main(args.threads, args.repeats, args.real, {t.strip() for t in args.tiles.split(",")})
