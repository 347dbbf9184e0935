#!/usr/bin/env python3
"""Builds tests/models/tiny_cnn_f8.onnx: a tiny stand-in for a CNN with a single strided map, as XFeat's dense
descriptors are exported (one output `f8`, no `f16` or `f32`), and tests/models/tiny_cnn_f8_expected.json: its
feature grid on a fixed input (each cell L2-normalised, as the extractor makes it), computed here in numpy.

Interface: input `image` float32 [1, 3, H, W] (RGB in [0, 1]), H and W dynamic multiples of 8; output `f8`
float32 [1, 8, H/8, W/8]: one Conv of kernel = stride = 8 and 8 channels plus a bias. Weights are random with
a fixed seed.

Run: python3 tests/models/make_tiny_cnn.py   (needs `pip install onnx`; numpy)
"""

import json
import pathlib

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from make_tiny_vit import pattern

HERE = pathlib.Path(__file__).resolve().parent
C = 8
STRIDE = 8
SIDE = 64  # the test's working size: an 8 x 8 grid


def main():
    rng = np.random.default_rng(11)
    w = (rng.standard_normal((C, 3, STRIDE, STRIDE)) * 0.1).astype(np.float32)
    b = (rng.standard_normal(C) * 0.1).astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("Conv", ["image", "w", "b"], ["f8"], kernel_shape=[STRIDE, STRIDE],
                          strides=[STRIDE, STRIDE])],
        "tiny_cnn_f8",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, "h", "w"])],
        [helper.make_tensor_value_info("f8", TensorProto.FLOAT, [1, C, "h8", "w8"])],
        [numpy_helper.from_array(w, "w"), numpy_helper.from_array(b, "b")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, HERE / "tiny_cnn_f8.onnx")

    img = pattern(SIDE)[0].astype(np.float64)  # [3, SIDE, SIDE]
    n = SIDE // STRIDE
    patches = img.reshape(3, n, STRIDE, n, STRIDE).transpose(1, 3, 0, 2, 4).reshape(n, n, -1)
    out = patches @ w.reshape(C, -1).T.astype(np.float64) + b  # [n, n, C]
    out /= np.linalg.norm(out, axis=2, keepdims=True)
    cells = [{"row": int(r), "column": int(c), "values": [float(v) for v in out[r, c]]}
             for r, c in [(0, 0), (3, 5), (7, 7)]]
    json.dump({"side": SIDE, "grid": n, "channels": C, "cells": cells},
              open(HERE / "tiny_cnn_f8_expected.json", "w"), indent=1)


if __name__ == "__main__":
    main()
