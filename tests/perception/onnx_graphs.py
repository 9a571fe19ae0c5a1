"""Tiny ONNX graphs whose output is known exactly, for the detector's tests."""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def constant_model(path, output: np.ndarray, input_shape=(1, 3, 640, 640),
                   names: tuple[str, ...] | None = None, opset: int = 17,
                   metadata: dict[str, str] | None = None, extra_outputs=()):
    """A graph ``images -> output0`` that returns ``output`` whatever the image (plus 0 x its
    mean, so the input is used), with ultralytics' ``names`` and other ``metadata``;
    ``extra_outputs``: more constant outputs (a segmentation export's mask prototypes)."""
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(input_shape))
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT,
                                        list(output.shape))
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["mean"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["table", "nothing"], ["output0"]),
    ]
    inits = [numpy_helper.from_array(output.astype(np.float32), "table"),
             numpy_helper.from_array(np.zeros(1, np.float32), "zero")]
    outputs = [out]
    for k, extra in enumerate(extra_outputs):
        name = f"output{k + 1}"
        inits.append(numpy_helper.from_array(extra.astype(np.float32), f"table{k + 1}"))
        nodes.append(helper.make_node("Identity", [f"table{k + 1}"], [name]))
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(extra.shape)))
    graph = helper.make_graph(nodes, "constant", [images], outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    return save_with_metadata(model, path, names, metadata)


def columns(nc: int, rows: list[tuple[float, float, float, float, int, float]]) -> np.ndarray:
    """Output ``(1, 4+nc, N)`` with one column per ``(cx, cy, w, h, class, score)``."""
    out = np.zeros((1, 4 + nc, len(rows)), np.float32)
    for k, (cx, cy, w, h, c, s) in enumerate(rows):
        out[0, :4, k] = cx, cy, w, h
        out[0, 4 + c, k] = s
    return out


def scene_model(path, output: np.ndarray, frame_width_px: int,
                names: tuple[str, ...] | None = None, metadata: dict[str, str] | None = None):
    """A free-input graph whose ``output`` (``1 x (4+nc) x N``) is a scene of a frame
    ``frame_width_px`` wide: its boxes scale with the input width, as real vehicles do when the
    frame is resized (scores stay), so every scale finds them at the same frame pixels."""
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, "h", "w"])
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(output.shape))
    rows = output.shape[1]
    gain = np.ones((1, rows, 1), np.float32)
    nodes = [
        helper.make_node("Shape", ["images"], ["shape"]),
        helper.make_node("Gather", ["shape", "width_axis"], ["width_int"]),
        helper.make_node("Cast", ["width_int"], ["width"], to=TensorProto.FLOAT),
        helper.make_node("Div", ["width", "frame_width"], ["zoom"]),
        # Box rows times the zoom, score rows times one: table * (1 + (zoom - 1) * box_rows).
        helper.make_node("Sub", ["zoom", "one"], ["zoom_less_one"]),
        helper.make_node("Mul", ["box_rows", "zoom_less_one"], ["extra"]),
        helper.make_node("Add", ["gain", "extra"], ["row_gain"]),
        helper.make_node("Mul", ["table", "row_gain"], ["output0"]),
    ]
    box_rows = np.zeros((1, rows, 1), np.float32)
    box_rows[0, :4] = 1.0
    inits = [numpy_helper.from_array(output.astype(np.float32), "table"),
             numpy_helper.from_array(np.array(3, np.int64), "width_axis"),
             numpy_helper.from_array(np.array(float(frame_width_px), np.float32),
                                     "frame_width"),
             numpy_helper.from_array(np.array(1.0, np.float32), "one"),
             numpy_helper.from_array(gain, "gain"),
             numpy_helper.from_array(box_rows, "box_rows")]
    graph = helper.make_graph(nodes, "scene", [images], [out], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    return save_with_metadata(model, path, names, metadata)


def save_with_metadata(model, path, names: tuple[str, ...] | None,
                       metadata: dict[str, str] | None):
    """Save ``model`` to ``path`` with ultralytics' ``names`` and other ``metadata``."""
    props = dict(metadata or {})
    if names is not None:
        props["names"] = repr(dict(enumerate(names)))
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(path))
    return path
