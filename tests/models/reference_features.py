#!/usr/bin/env python3
"""Writes tests/models/efficientnet_reference.json: onnxruntime's output of the bundled default model
(www/models/efficientnet-lite0-dense.onnx) on a fixed 224x224 pattern image, for tests/features.rs to compare
tract against: chosen entries and sums of the raw `f16` and `f32` outputs, and chosen entries of the 432-channel
feature grid (f16 and f32 bilinearly upsampled to the f16 grid, each L2-normalised per cell, concatenated).

Run once: python3 tests/models/reference_features.py   (needs `pip install onnxruntime`; numpy)
"""

import json
import pathlib

import numpy as np
import onnxruntime as ort

from make_tiny_vit import pattern

HERE = pathlib.Path(__file__).resolve().parent
MODEL = HERE.parent.parent / "www/models/efficientnet-lite0-dense.onnx"
SIDE = 224


def upsample_bilinear(x, out_h, out_w):
    """[C, H, W] -> [C, out_h, out_w], half-pixel centres, edge samples clamped (torch align_corners=False)."""
    _, h, w = x.shape

    def axis(n_in, n_out):
        s = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
        s = np.clip(s, 0.0, n_in - 1)
        lo = np.floor(s).astype(int)
        hi = np.minimum(lo + 1, n_in - 1)
        return lo, hi, (s - lo)

    y0, y1, fy = axis(h, out_h)
    x0, x1, fx = axis(w, out_w)
    rows = x[:, y0, :] * (1 - fy)[None, :, None] + x[:, y1, :] * fy[None, :, None]
    return rows[:, :, x0] * (1 - fx)[None, None, :] + rows[:, :, x1] * fx[None, None, :]


def l2_cells(x):
    return x / np.maximum(np.linalg.norm(x, axis=0, keepdims=True), 1e-12)


def main():
    session = ort.InferenceSession(str(MODEL), providers=["CPUExecutionProvider"])
    f16, f32 = session.run(["f16", "f32"], {"image": pattern(SIDE)})
    f16, f32 = f16[0].astype(np.float64), f32[0].astype(np.float64)  # [112, 14, 14], [320, 7, 7]
    grid = np.concatenate([l2_cells(f16), l2_cells(upsample_bilinear(f32, *f16.shape[1:]))])  # [432, 14, 14]
    rng = np.random.default_rng(7)

    def picks(shape, n):
        return [tuple(int(rng.integers(0, d)) for d in shape) for _ in range(n)]

    def entries(a, idx):
        return [{"index": list(i), "value": float(a[i])} for i in idx]

    out = {
        "note": "onnxruntime %s, CPU, on the 224x224 pattern of make_tiny_vit.pattern (no mask, no resize); "
                "indices are [channel, row, column]" % ort.__version__,
        "side": SIDE,
        "f16": {"shape": [1, *f16.shape], "sum": float(f16.sum()), "abs_sum": float(np.abs(f16).sum()),
                "entries": entries(f16, picks(f16.shape, 10))},
        "f32": {"shape": [1, *f32.shape], "sum": float(f32.sum()), "abs_sum": float(np.abs(f32).sum()),
                "entries": entries(f32, picks(f32.shape, 10))},
        "grid": {"shape": list(grid.shape), "entries": entries(grid, picks(grid.shape, 10))
                 + entries(grid, [(200, 0, 0), (431, 13, 13), (150, 0, 13), (300, 13, 0)])},
    }
    (HERE / "efficientnet_reference.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: out[k] for k in ("f16", "f32")}, indent=1)[:1500])


if __name__ == "__main__":
    main()
