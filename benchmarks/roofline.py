"""The machine's own ceiling for Z2Color: sgemm GFLOP/s and the network's FLOPs, measured here.

Shared by `predict_roofline.py` and `train_roofline.py`: a moment costs its forward FLOPs
(counted by torch's FlopCounterMode on the real network, not a number written down), so fp32
inference cannot beat sgemm / forward FLOPs moments/s, and training (forward + backward, the
usual 3x forward) sgemm / (3 x forward FLOPs) samples/s.
"""

from __future__ import annotations

import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from multinet.nets import NetConfig, build_net, mode_tensor

SGEMM_N = 2048  # a square fp32 matmul large enough to run at the BLAS's peak


def sgemm_gflops(n: int = SGEMM_N, repeats: int = 10) -> float:
    """Median GFLOP/s of an n x n fp32 matmul on the current torch threads (2 n^3 FLOPs)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t)
    return 2 * n**3 / statistics.median(times) / 1e9


def forward_flops(kind: str = "multinet") -> int:
    """FLOPs of one moment's forward pass through Z2Color, counted on the network itself."""
    net = build_net(NetConfig(kind=kind)).eval()  # type: ignore[arg-type]
    x = torch.zeros((1, 12, 94, 168))
    mode = mode_tensor(torch.zeros(1, dtype=torch.int64), 3)
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        net(x, mode)
    return int(counter.get_total_flops())


def train_step_flops(kind: str = "multinet") -> int:
    """FLOPs of one moment's forward + backward, counted (conv1 needs no input gradient)."""
    net = build_net(NetConfig(kind=kind)).train()  # type: ignore[arg-type]
    x = torch.zeros((2, 12, 94, 168))  # 2: BatchNorm needs more than one value per channel
    mode = mode_tensor(torch.zeros(2, dtype=torch.int64), 3)
    counter = FlopCounterMode(display=False)
    with counter:
        net(x, mode).sum().backward()
    return int(counter.get_total_flops()) // 2


def interleaved(fns: dict[str, callable], repeats: int) -> dict[str, float]:
    """Median seconds per call of each fn, calls interleaved so load from other work hits
    every variant alike."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}
