"""Checks giftprep's feature resampling against PyTorch: for every case in the file the
C++ test wrote, F.interpolate(bilinear, align_corners=True) or adaptive_avg_pool2d of `in/<case>`
must equal `out/<case>` within 1e-5 relative (fp32). Reads the file with the repository's own
numpy reader (tools/python), written from the safetensors specification. Exit 1 on a mismatch."""
import json
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, sys.argv[2])
from giftprep_cache.safetensors_reader import SafetensorsFile  # noqa: E402

st = SafetensorsFile(sys.argv[1])
cases = json.loads(st.metadata["cases"])
worst = 0.0
failures = []
for case in cases:
    x = torch.from_numpy(np.array(st["in/" + case["name"]], dtype=np.float32))  # [Hin, Win, D]
    got = np.array(st["out/" + case["name"]], dtype=np.float32)  # [h, w, D]
    nchw = x.permute(2, 0, 1).unsqueeze(0)
    size = (case["h"], case["w"])
    if case["mode"] == "bilinear":
        ref = F.interpolate(nchw, size=size, mode="bilinear", align_corners=True)
    else:
        ref = F.adaptive_avg_pool2d(nchw, size)
    ref = ref[0].permute(1, 2, 0).numpy()
    if ref.shape != got.shape:
        failures.append(f"{case['name']}: shape {got.shape} != torch {ref.shape}")
        continue
    # Relative to the output's scale, and elementwise with rtol 1e-5 (atol for values near 0).
    scale = float(np.abs(ref).max())
    rel = float(np.abs(got - ref).max() / scale)
    worst = max(worst, rel)
    if rel > 1e-5 or not np.allclose(got, ref, rtol=1e-5, atol=1e-6 * scale):
        failures.append(f"{case['name']}: max relative error {rel:.3g}")
print(json.dumps({"cases": len(cases), "worst_relative_error": worst, "failures": failures}))
sys.exit(1 if failures else 0)
