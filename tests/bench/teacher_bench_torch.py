"""(b) of the teacher resampling benchmark: torch F.interpolate (bilinear, align_corners=True)
from channel-last [V, 37, 37, 2048] teacher features plus a numpy fp16 cast, per frame, on eight
cycled random frames. Prints the seconds for FRAMES frames (best of 3)."""
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

grid, frames = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(1)
inputs = [torch.from_numpy(rng.normal(0, 2, (2, 37, 37, 2048)).astype(np.float32)) for _ in range(8)]
best = float("inf")
for _ in range(3):
    t0 = time.perf_counter()
    for f in range(frames):
        x = inputs[f % 8].permute(0, 3, 1, 2)  # the teacher's [V, Hg, Wg, D] as NCHW
        y = F.interpolate(x, size=(grid, grid), mode="bilinear", align_corners=True)
        out = y.permute(0, 2, 3, 1).contiguous().numpy().astype(np.float16)
    best = min(best, time.perf_counter() - t0)
print(best)
