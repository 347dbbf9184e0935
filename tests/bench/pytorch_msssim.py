"""Throwaway comparison for BENCHMARKS.md: pytorch-msssim 1.0 (PyPI) on the CPU, image pairs per
second at 360x480 with 6 channels per pair (as `refpose bench msssim`), batches of 1, 100, 1000.

Not a project dependency. Setup: pip install torch pytorch-msssim (the CPU wheel from PyPI).
Batches above --chunk images run in chunks of --chunk (1000 pairs of 6x360x480 with
pytorch-msssim's intermediates do not fit in memory at once); the time is the sum.
"""

import argparse
import os
import statistics
import sys
import time

# This file shares the package's name: keep its own folder off the import path.
_here = os.path.dirname(os.path.abspath(__file__))
sys.path = [p for p in sys.path if os.path.abspath(p or ".") != _here]

import torch  # noqa: E402
from pytorch_msssim import ms_ssim  # noqa: E402


def time_batch(n, chunk, height, width, channels):
    torch.manual_seed(n)
    y = torch.rand(1, channels, height, width)
    total = 0.0
    done = 0
    while done < n:
        m = min(chunk, n - done)
        x = torch.rand(m, channels, height, width)
        yy = y.expand(m, -1, -1, -1).contiguous()
        start = time.perf_counter()
        with torch.no_grad():
            v = ms_ssim(x, yy, data_range=1.0, size_average=False)
        total += time.perf_counter() - start
        assert v.shape == (m,)
        done += m
    return total


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--reps", type=int, default=3, help="repetitions for batches below 100")
    p.add_argument("--chunk", type=int, default=50)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 100, 1000])
    args = p.parse_args()
    height, width, channels = 360, 480, 6
    print(f"pytorch-msssim on CPU, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'size':<9} {'batch':>6} {'reps':>5} {'median s':>12} {'pairs/s':>10}")
    time_batch(1, args.chunk, height, width, channels)  # warm-up
    for n in args.batches:
        reps = args.reps if n < 100 else 1
        t = statistics.median(time_batch(n, args.chunk, height, width, channels) for _ in range(reps))
        print(f"{height}x{width:<5} {n:>6} {reps:>5} {t:>12.4f} {n / t:>10.1f}", flush=True)


if __name__ == "__main__":
    main()
