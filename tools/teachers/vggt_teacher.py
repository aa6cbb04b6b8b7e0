#!/usr/bin/env python3
"""Reference VGGT teacher for the teacher_features stage (giftprep-teacher/1), for a GPU machine.

UNTESTED IN CI with the real model: CI has no GPU, no VGGT weights and no vggt package. CI runs
`python3 -m py_compile` on this file, and, when torch is installed, the external-teacher test
(tests/stages/teacher_features/external_teacher_test.cc) runs this script on the CPU against a
stand-in `vggt` package, which checks the glue (resize, view order, special tokens dropped, grid
orientation, F16 reply) but not VGGT itself. The protocol side is giftprep_teacher.py, shared with
the tested numpy_teacher.py. Install torch and the official package (git clone
https://github.com/facebookresearch/vggt && pip install -e vggt), then in giftprep.yaml:

    teacher_features:
      teacher: external
      external:
        # relative paths are relative to the workspace folder, where the teacher runs
        command: [python3, /path/to/giftprep/tools/teachers/vggt_teacher.py]  # [--weights model.pt]

Per frame, every view (upright RGB) is resized to 518x518 in [0, 1] (bilinear, as VGGT's
demo_colmap.run_VGGT does); all views go through `model.aggregator` together as one sequence
[1, V, 3, 518, 518], primary view first (it gets VGGT's reference-frame tokens). The final layer's
tokens [1, V, P, 2048] (frame-attention ⊕ global-attention output) lose their camera and register
tokens (the first `patch_start_idx` = 5) and become the patch grid [V, 37, 37, 2048], sent as F16
(--dtype F32 for fp32). Every patch is valid. teacher_id: vggt-1b/final-layer.

The VGGT API used here was checked in the public code of the vggt package (the released
vggt/models/vggt.py and aggregator.py as found in forks of facebookresearch/vggt, and scripts
that call them):
  - vggt/models/vggt.py: `class VGGT(nn.Module, PyTorchModelHubMixin)` (so
    `VGGT.from_pretrained("facebook/VGGT-1B")` works); its forward does
    `aggregated_tokens_list, patch_start_idx = self.aggregator(images)` with images
    [B, S, 3, H, W] in [0, 1] (a 4-D [S, 3, H, W] gets the batch dimension added).
  - vggt/models/aggregator.py: `Aggregator.forward` normalises with the ResNet mean / std itself
    and returns `output_list, self.patch_start_idx`: one [B, S, P, 2C] tensor per layer (frame
    and global intermediates concatenated, 2C = 2048), `patch_start_idx = 1 + num_register_tokens`
    (camera token + 4 registers = 5). An early commit returned (output_list, None,
    patch_start_idx); the first and last values are taken, which fits both.
  - usage in the README and demos: `VGGT()` + `load_state_dict(...)` of
    https://huggingface.co/facebook/VGGT-1B/resolve/main/model.pt, and autocast in bfloat16 on
    compute capability >= 8, float16 below.
"""

import argparse
import os
import sys

sys.dont_write_bytecode = True  # keep the source tree (or the user's checkout) clean
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import giftprep_teacher as gt  # noqa: E402

IMAGE_SIZE = 518
PATCH_SIZE = 14
GRID = IMAGE_SIZE // PATCH_SIZE  # 37
TOKEN_DIM = 2048


def load_dependencies():
    """Imports torch and vggt, or exits with a message saying what to install."""
    try:
        import torch
        import torch.nn.functional as functional
        from vggt.models.vggt import VGGT
    except ImportError as e:
        gt.log(f"vggt_teacher: cannot import {e.name or e}: this teacher needs torch and the "
               "official vggt package (pip install torch; git clone "
               "https://github.com/facebookresearch/vggt && pip install -e vggt)")
        sys.exit(2)
    return torch, functional, VGGT


class VggtTeacher:
    def __init__(self, args, torch, functional, vggt_class):
        self.torch, self.functional = torch, functional
        self.device = torch.device(args.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            gt.log("vggt_teacher: --device cuda but torch sees no CUDA device (use --device cpu "
                   "to run, very slowly, on the CPU)")
            sys.exit(2)
        if args.weights:
            gt.log(f"vggt_teacher: loading weights from {args.weights}")
            model = vggt_class()
            state = torch.load(args.weights, map_location="cpu")
            model.load_state_dict(state.get("model", state) if isinstance(state, dict) else state)
        else:
            gt.log(f"vggt_teacher: loading {args.model} (Hugging Face)")
            model = vggt_class.from_pretrained(args.model)
        self.model = model.eval().to(self.device)
        if self.device.type == "cuda":
            major = torch.cuda.get_device_capability(self.device)[0]
            self.autocast_dtype = torch.bfloat16 if major >= 8 else torch.float16
        else:
            self.autocast_dtype = torch.bfloat16
        self.out_dtype = np.float16 if args.dtype == "F16" else np.float32
        self.teacher_id = args.teacher_id
        self.layer = args.layer

    def hello(self):
        return {"teacher_id": self.teacher_id, "grid": [GRID, GRID], "dim": TOKEN_DIM,
                "inputs": ["rgb"]}

    def infer(self, frame):
        torch, functional = self.torch, self.functional
        images = []
        for view in frame.views:
            rgb = torch.from_numpy(np.array(view.rgb, copy=True)).to(self.device)  # [H, W, 3] u8
            image = rgb.permute(2, 0, 1).float().div_(255.0)[None]           # [1, 3, H, W]
            images.append(functional.interpolate(image, size=(IMAGE_SIZE, IMAGE_SIZE),
                                                 mode="bilinear", align_corners=False))
        batch = torch.cat(images)[None]                                        # [1, V, 3, 518, 518]
        with torch.inference_mode(), torch.autocast(device_type=self.device.type,
                                                    dtype=self.autocast_dtype):
            result = self.model.aggregator(batch)
        tokens_per_layer, patch_start_idx = result[0], result[-1]
        tokens = tokens_per_layer[self.layer][0, :, patch_start_idx:, :]        # [V, 1369, 2048]
        views = len(frame.views)
        if tokens.shape != (views, GRID * GRID, TOKEN_DIM):
            raise gt.TeacherError(f"aggregator tokens {tuple(tokens.shape)} after dropping "
                                  f"{patch_start_idx} special tokens, expected "
                                  f"({views}, {GRID * GRID}, {TOKEN_DIM})")
        # Patch tokens are row-major over the 37x37 grid (PatchEmbed flattens (h, w)).
        features = tokens.reshape(views, GRID, GRID, TOKEN_DIM).float()
        if not torch.isfinite(features).all():
            raise gt.TeacherError("VGGT produced non-finite features (autocast overflow?)")
        if self.out_dtype == np.float16 and float(features.abs().max()) > 65504.0:
            raise gt.TeacherError("features exceed the fp16 range; use --dtype F32")
        wire = torch.float16 if self.out_dtype == np.float16 else torch.float32
        return {"features": features.to(wire).cpu().numpy()}  # converted on the device


def parse_args(argv):
    p = argparse.ArgumentParser(description="VGGT teacher for giftprep (giftprep-teacher/1)")
    p.add_argument("--model", default="facebook/VGGT-1B", help="Hugging Face model id")
    p.add_argument("--weights", help="a local model.pt state dict instead of --model")
    p.add_argument("--device", default="cuda")
    p.add_argument("--dtype", choices=["F16", "F32"], default="F16", help="features on the wire")
    p.add_argument("--layer", type=int, default=-1,
                   help="aggregator layer (default -1: the final one); change --teacher-id too")
    p.add_argument("--teacher-id", default="vggt-1b/final-layer")
    return p.parse_args(argv)


def main(argv):
    args = parse_args(argv)
    stdout = sys.stdout.buffer
    sys.stdout = sys.stderr  # library prints (Hugging Face, torch) must not reach the protocol
    torch, functional, vggt_class = load_dependencies()
    teacher = VggtTeacher(args, torch, functional, vggt_class)
    gt.log(f"vggt_teacher: ready on {teacher.device} (autocast {teacher.autocast_dtype})")
    return gt.serve(teacher.hello(), teacher.infer, stdout=stdout)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
