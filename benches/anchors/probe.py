"""Machine-speed probe: one-thread PyTorch SGEMM (1024 x 1024) for ~3 s, as one JSON line.

This machine kind is shared; its single-core speed moves by ~2x with other tenants' load. Run this next
to a criterion bench and state the bench's figure together with the probe's (the issues' reference
machine gives ~142 GFLOP/s here):

    .venv-anchors/bin/python benches/anchors/probe.py

Needs numpy and torch (the anchors venv of the README).
"""
import json
import os
import time

import torch


def main() -> None:
    torch.set_num_threads(1)
    n = 1024
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    times = []
    end = time.time() + 3.0
    while time.time() < end:
        t0 = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t0)
    times.sort()
    flop = 2 * n**3
    print(json.dumps(dict(
        utc=time.strftime("%H:%M:%S", time.gmtime()),
        load=round(os.getloadavg()[0], 2),
        sgemm1024_gflops_median=round(flop / times[len(times) // 2] / 1e9, 1),
        sgemm1024_gflops_best=round(flop / times[0] / 1e9, 1),
    )))


if __name__ == "__main__":
    main()
