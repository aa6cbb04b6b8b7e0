#!/usr/bin/python3
"""A small deterministic teacher for tests and CPU-only trials (numpy only).

Per view: the RGB image (as float in [0, 1]) is area-averaged (adaptive average pooling) over a
--grid Hg Wg patch grid; each patch gets a descriptor (mean r, g, b, the std of its luminance,
its normalised row and column centre, with --depth also its mean valid depth, and a constant 1)
that a fixed-seed random matrix projects to --dim D channels, times --scale. The same input
always gives the same features, on any machine.

Fault injection, for the tests of the stage's external-teacher client: --fail MODE misbehaves at
frame --fail-at-frame N of the episodes whose id matches --fail-episode GLOB (fnmatch):

  wrong-shape    features with D + 1 channels        wrong-dtype   features sent as U16
  nan / inf      one NaN / Inf at the last view, patch row 2, col 3 (clamped), channel 0
  exit           exits with status 3                  hang          stops answering
  error          an `error` reply                     wrong-frame   the reply names frame N + 1
  short-payload  half the payload, then exit 3        bad-json      a line that is not JSON first
  no-valid       no `valid` tensor (the stage takes every patch as valid; not a failure)
  bad-hello      a hello with the wrong protocol (at start, whatever the frame)

Usage: numpy_teacher.py [--grid H W] [--dim D] [--depth] [--dtype F32|F16] [--scale S]
                        [--invalid-border] [--fail MODE [--fail-at-frame N] [--fail-episode G]]
"""

import argparse
import fnmatch
import os
import sys
import time

sys.dont_write_bytecode = True  # keep the source tree (or the user's checkout) clean
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import giftprep_teacher as gt  # noqa: E402

FAULTS = ["wrong-shape", "wrong-dtype", "nan", "inf", "exit", "hang", "error", "bad-hello",
          "wrong-frame", "short-payload", "bad-json", "no-valid"]
PROJECTION_SEED = 20240611
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float64)


def pool_matrix(n_in, n_out):
    """[n_out, n_in] adaptive-average-pooling weights: bin i covers
    [floor(i * n_in / n_out), ceil((i + 1) * n_in / n_out))."""
    m = np.zeros((n_out, n_in))
    for i in range(n_out):
        start = (i * n_in) // n_out
        end = -((-(i + 1) * n_in) // n_out)
        m[i, start:end] = 1.0 / (end - start)
    return m


class NumpyTeacher:
    def __init__(self, args):
        self.grid_h, self.grid_w = args.grid
        self.dim = args.dim
        self.use_depth = args.depth
        self.dtype = np.float16 if args.dtype == "F16" else np.float32
        self.scale = args.scale
        self.invalid_border = args.invalid_border
        self.args = args
        n_descriptors = 8 if self.use_depth else 7
        rng = np.random.default_rng(PROJECTION_SEED)
        self.projection = rng.standard_normal((n_descriptors, self.dim)) / np.sqrt(n_descriptors)
        self.pools = {}
        rows = (np.arange(self.grid_h) + 0.5) / self.grid_h
        cols = (np.arange(self.grid_w) + 0.5) / self.grid_w
        self.rows, self.cols = np.meshgrid(rows, cols, indexing="ij")

    def hello(self):
        teacher_id = f"numpy-patch-stats/g{self.grid_h}x{self.grid_w}-d{self.dim}"
        teacher_id += "-depth" if self.use_depth else ""
        teacher_id += "-f16" if self.dtype == np.float16 else ""
        teacher_id += f"-x{self.scale:g}" if self.scale != 1.0 else ""
        return {"teacher_id": teacher_id, "grid": [self.grid_h, self.grid_w], "dim": self.dim,
                "inputs": ["rgb", "depth"] if self.use_depth else ["rgb"]}

    def pool(self, image, ph, pw):
        """Area average of image [H, W, C] over the grid -> [Hg, Wg, C]."""
        h, w, c = image.shape
        rows = ph @ image.reshape(h, w * c)                                 # [Hg, W * C]
        return np.einsum("jx,ixc->ijc", pw, rows.reshape(self.grid_h, w, c))

    def view_features(self, view):
        key = (view.height, view.width)
        if key not in self.pools:
            self.pools[key] = (pool_matrix(view.height, self.grid_h),
                               pool_matrix(view.width, self.grid_w))
        ph, pw = self.pools[key]
        rgb = view.rgb.astype(np.float64) / 255.0
        luma = rgb @ LUMA
        stats = self.pool(np.concatenate([rgb, luma[..., None], (luma**2)[..., None]], axis=2),
                          ph, pw)
        luma_std = np.sqrt(np.maximum(stats[..., 4] - stats[..., 3] ** 2, 0.0))
        descriptors = [stats[..., 0], stats[..., 1], stats[..., 2], luma_std, self.rows, self.cols]
        if self.use_depth:
            depth = view.depth.astype(np.float64)
            ok = np.isfinite(depth) & (depth > 0)
            sums = self.pool(np.stack([np.where(ok, depth, 0.0), ok.astype(np.float64)], axis=2),
                             ph, pw)
            descriptors.append(np.where(sums[..., 1] > 0, sums[..., 0] / np.maximum(sums[..., 1],
                                                                                    1e-12), 0.0))
        descriptors.append(np.ones_like(self.rows))
        return np.stack(descriptors, axis=-1) @ self.projection * self.scale  # [Hg, Wg, D]

    def infer(self, frame):
        features = np.stack([self.view_features(v) for v in frame.views]).astype(self.dtype)
        valid = np.ones(features.shape[:3], dtype=np.uint8)
        if self.invalid_border:
            valid[:, 0, :] = valid[:, -1, :] = valid[:, :, 0] = valid[:, :, -1] = 0
        tensors = {"features": features, "valid": valid}
        a = self.args
        if a.fail and fnmatch.fnmatchcase(frame.episode_id, a.fail_episode) \
                and frame.frame == a.fail_at_frame:
            return self.misbehave(frame, tensors)
        return tensors

    def misbehave(self, frame, tensors):
        mode = self.args.fail
        gt.log(f"numpy_teacher: injected {mode} at episode {frame.episode_id} frame {frame.frame}")
        features = tensors["features"]
        if mode == "wrong-shape":
            tensors["features"] = np.concatenate([features, features[..., :1]], axis=-1)
        elif mode == "wrong-dtype":
            tensors["features"] = features.astype(np.float16).view(np.uint16)
        elif mode in ("nan", "inf"):
            features = features.copy()
            features[-1, min(2, self.grid_h - 1), min(3, self.grid_w - 1), 0] = \
                np.nan if mode == "nan" else np.inf
            tensors["features"] = features
        elif mode == "exit":
            sys.exit(3)
        elif mode == "hang":
            time.sleep(3600)
        elif mode == "error":
            raise gt.TeacherError(f"injected error at episode {frame.episode_id} "
                                  f"frame {frame.frame}")
        elif mode == "wrong-frame":
            return gt.Reply({"frame": frame.frame + 1}, tensors)
        elif mode == "short-payload":
            data = gt.encode_message({"type": "features", "frame": frame.frame}, tensors)
            header_end = data.index(b"\n") + 1
            STDOUT.write(data[:header_end + (len(data) - header_end) // 2])
            STDOUT.flush()
            sys.exit(3)
        elif mode == "bad-json":
            STDOUT.write(b"this is not json\n")
            STDOUT.flush()
        elif mode == "no-valid":
            del tensors["valid"]
        return tensors


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", nargs=2, type=int, default=[37, 37], metavar=("H", "W"))
    p.add_argument("--dim", type=int, default=32)
    p.add_argument("--depth", action="store_true", help="ask for depth and use its patch mean")
    p.add_argument("--dtype", choices=["F32", "F16"], default="F32")
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiplies the features (small values test fp16 subnormals)")
    p.add_argument("--invalid-border", action="store_true",
                   help="mark the outermost patch ring invalid")
    p.add_argument("--fail", choices=FAULTS)
    p.add_argument("--fail-at-frame", type=int, default=0)
    p.add_argument("--fail-episode", default="*")
    args = p.parse_args(argv)
    if min(args.grid) < 1 or args.dim < 1:
        p.error("--grid and --dim must be positive")
    return args


STDOUT = sys.stdout.buffer  # the protocol stream; sys.stdout itself is pointed at stderr


def main(argv):
    args = parse_args(argv)
    sys.stdout = sys.stderr
    teacher = NumpyTeacher(args)
    hello = teacher.hello()
    if args.fail == "bad-hello":
        gt.log("numpy_teacher: injected bad-hello")
        gt.write_message(STDOUT, dict(hello, type="hello", protocol="giftprep-teacher/0"))
        time.sleep(3600)  # the stage must reject the hello, not wait for us to exit
        return 0
    gt.log(f"numpy_teacher: ready as {hello['teacher_id']}")
    return gt.serve(hello, teacher.infer, stdout=STDOUT)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
