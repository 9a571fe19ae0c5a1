"""ONNX export of the trained network in the ultralytics YOLO layout, with its metadata.

The graph takes ``images`` ``1x3xHxW`` (H and W free, multiples of 32) and gives ``output0``
``1x(4+nc)xN``; the metadata carries what ultralytics writes (``names`` as a dict literal,
``stride``, ``task``, ``imgsz``) so ``perception.onnx_detector`` and other YOLO tools read it.
"""

from __future__ import annotations

from pathlib import Path

import onnx
import torch

from perception.train.network import CenterNet, ExportWrapper

OPSET = 17  # run by onnxruntime >= 1.14
EXPORT_SIZE_PX = (736, 1280)  # (H, W) of the example input; the axes stay free


def export_onnx(net: CenterNet, path: Path, class_names: tuple[str, ...],
                metadata: dict[str, str], score_power: float = 1.0) -> None:
    """Write ``net`` to ``path`` with ``class_names`` and extra ``metadata`` strings, its
    scores raised to ``score_power``."""
    net.eval()
    example = torch.zeros(1, 3, *EXPORT_SIZE_PX)
    torch.onnx.export(ExportWrapper(net, score_power), (example,), str(path), dynamo=False,
                      opset_version=OPSET, input_names=["images"], output_names=["output0"],
                      dynamic_axes={"images": {2: "height", 3: "width"},
                                    "output0": {2: "anchors"}})
    model = onnx.load(str(path))
    props = {"names": repr(dict(enumerate(class_names))), "stride": "32", "task": "detect",
             "imgsz": repr(list(EXPORT_SIZE_PX)), **metadata}
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
