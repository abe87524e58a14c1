"""PyTorch's side of bidirnet's `conv_features` workload (issue #13): a batch of 32 RGB
64×64 images, K = 400 filters of 8×8×3 at stride 1, sigmoid, 2×2 mean pooling over the
57×57 maps (conv2d + sigmoid + adaptive_avg_pool2d, PyTorch's nearest equivalent of
bidirnet's g×g grid of nearly equal cells). bidirnet's transform does more per position
(contrast normalization as a rank-one correction and a scale, then standardization); the
matrix product, 2·32·57²·192·400 FLOP, dominates both.

usage: python benchmarks/conv_torch.py [--threads 2] [--reps 10] [--dtype float32|bfloat16]
prints: conv_features t=<threads> <dtype>: median <ms> ms, best <ms> ms, <GFLOP/s> GFLOP/s
"""
import argparse
import statistics
import time

import torch
import torch.nn.functional as F

p = argparse.ArgumentParser()
p.add_argument("--threads", type=int, default=2)
p.add_argument("--reps", type=int, default=10)
p.add_argument("--dtype", default="float32", choices=["float32", "bfloat16"])
a = p.parse_args()
torch.set_num_threads(a.threads)
gen = torch.Generator().manual_seed(1)
images = torch.rand(32, 3, 64, 64, generator=gen)
weight = torch.rand(400, 3, 8, 8, generator=gen) - 0.5
bias = torch.rand(400, generator=gen)


def run():
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=a.dtype == "bfloat16"):
        maps = torch.sigmoid(F.conv2d(images, weight, bias, stride=1))
        return F.adaptive_avg_pool2d(maps, 2).flatten(1)


run()  # warm-up
times = []
for _ in range(a.reps):
    t = time.perf_counter()
    run()
    times.append(time.perf_counter() - t)
flop = 2.0 * 32 * 57 * 57 * 8 * 8 * 3 * 400
med = statistics.median(times)
print(f"conv_features t={a.threads} {a.dtype}: median {1e3 * med:.2f} ms, best {1e3 * min(times):.2f} ms, "
      f"{flop / med / 1e9:.1f} GFLOP/s")
