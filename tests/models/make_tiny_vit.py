#!/usr/bin/env python3
"""Builds tests/models/tiny_vit.onnx: a tiny stand-in with the interface of a DINOv2 ONNX export, and
tests/models/tiny_vit_expected.json: a few of its output values on a fixed input, computed here in numpy.

Interface (as a DINOv2 ViT-S/14 export): input `pixel_values` float32 [1, 3, H, W] (already normalised), H and W
multiples of 14; output `last_hidden_state` float32 [1, 1 + N, C] with the CLS token first, N = (H/14) * (W/14)
patch tokens in row-major order. Here C = 32 and the graph is: patch embedding (Conv, kernel = stride = 14),
flatten + transpose to [1, N, C], a learned position term (Add), CLS token prepended (Concat with a constant),
LayerNormalization, one linear layer (MatMul + Add). Weights are random with a fixed seed.

Run: python3 tests/models/make_tiny_vit.py   (needs `pip install onnx`; numpy)
"""

import json
import pathlib

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

HERE = pathlib.Path(__file__).resolve().parent
C = 32
PATCH = 14
SIDE = 42  # the test's working size: a 3 x 3 token grid
GRID = SIDE // PATCH
N = GRID * GRID
MEAN, STD = 0.5, 0.2  # the normalisation the Rust extractor applies before the model (the paper's)


def pattern(side):
    """The test image: channel c of pixel (x, y) is ((7x + 13y + 29c) mod 37) / 36 (also built in Rust)."""
    y, x = np.mgrid[0:side, 0:side]
    img = np.stack([((7 * x + 13 * y + 29 * c) % 37) / 36.0 for c in range(3)])
    return img.astype(np.float32)[None]  # [1, 3, side, side]


def build(rng):
    conv_w = (rng.standard_normal((C, 3, PATCH, PATCH)) * 0.05).astype(np.float32)
    conv_b = (rng.standard_normal(C) * 0.1).astype(np.float32)
    pos = (rng.standard_normal((1, N, C)) * 0.1).astype(np.float32)
    cls = (rng.standard_normal((1, 1, C)) + 3.0).astype(np.float32)  # far from the patch tokens
    ln_scale = (1.0 + 0.1 * rng.standard_normal(C)).astype(np.float32)
    ln_bias = (0.1 * rng.standard_normal(C)).astype(np.float32)
    lin_w = (rng.standard_normal((C, C)) / np.sqrt(C)).astype(np.float32)
    lin_b = (0.1 * rng.standard_normal(C)).astype(np.float32)
    weights = dict(conv_w=conv_w, conv_b=conv_b, pos=pos, cls=cls, ln_scale=ln_scale, ln_bias=ln_bias,
                   lin_w=lin_w, lin_b=lin_b)
    inits = [numpy_helper.from_array(v, k) for k, v in weights.items()]
    inits.append(numpy_helper.from_array(np.array([1, C, -1], dtype=np.int64), "flat_shape"))
    nodes = [
        helper.make_node("Conv", ["pixel_values", "conv_w", "conv_b"], ["patches"],
                         kernel_shape=[PATCH, PATCH], strides=[PATCH, PATCH]),
        helper.make_node("Reshape", ["patches", "flat_shape"], ["flat"]),
        helper.make_node("Transpose", ["flat"], ["tokens"], perm=[0, 2, 1]),
        helper.make_node("Add", ["tokens", "pos"], ["tokens_pos"]),
        helper.make_node("Concat", ["cls", "tokens_pos"], ["with_cls"], axis=1),
        helper.make_node("LayerNormalization", ["with_cls", "ln_scale", "ln_bias"], ["normed"],
                         axis=-1, epsilon=1e-6),
        helper.make_node("MatMul", ["normed", "lin_w"], ["projected"]),
        helper.make_node("Add", ["projected", "lin_b"], ["last_hidden_state"]),
    ]
    graph = helper.make_graph(
        nodes, "tiny_vit",
        [helper.make_tensor_value_info("pixel_values", TensorProto.FLOAT, [1, 3, SIDE, SIDE])],
        [helper.make_tensor_value_info("last_hidden_state", TensorProto.FLOAT, [1, 1 + N, C])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                              producer_name="refpose tests/models/make_tiny_vit.py")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model, weights


def forward(x, w):
    """The graph above in numpy."""
    patches = x.reshape(1, 3, GRID, PATCH, GRID, PATCH).transpose(0, 2, 4, 1, 3, 5).reshape(1, N, -1)
    tokens = patches.astype(np.float64) @ w["conv_w"].reshape(C, -1).T.astype(np.float64) + w["conv_b"]
    tokens = np.concatenate([w["cls"], tokens + w["pos"]], axis=1)
    mu = tokens.mean(-1, keepdims=True)
    var = tokens.var(-1, keepdims=True)
    normed = (tokens - mu) / np.sqrt(var + 1e-6) * w["ln_scale"] + w["ln_bias"]
    return normed @ w["lin_w"].astype(np.float64) + w["lin_b"]


def main():
    model, weights = build(np.random.default_rng(20261213))
    onnx.save(model, HERE / "tiny_vit.onnx")
    x = (pattern(SIDE) - MEAN) / STD
    out = forward(x, weights)[0]  # [1 + N, C]
    picks = [(1, 0), (1, 31), (2, 5), (5, 17), (9, 30), (9, 0)]  # (token incl. CLS, channel)
    expected = {
        "note": "tiny_vit.onnx on the 42x42 pattern image normalised with mean 0.5 std 0.2; token 0 is CLS",
        "side": SIDE,
        "grid": GRID,
        "channels": C,
        "cls": [float(v) for v in out[0, :4]],
        "entries": [{"token": t, "channel": c, "value": float(out[t, c])} for t, c in picks],
        "patch_token_sum": float(out[1:].sum()),
    }
    (HERE / "tiny_vit_expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(json.dumps(expected, indent=1))


if __name__ == "__main__":
    main()
