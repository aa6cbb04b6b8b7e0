"""Every safetensors file the pipeline writes opens in Hugging Face's `safetensors` library.

Builds a small sample world through every stage (replay, goal masks, affordance, teacher
features, cache, ingest, object poses, report), then opens each `*.safetensors` under the
workspace's out/ with `safetensors.safe_open` in the numpy and torch frameworks and compares names,
dtypes, shapes, values and metadata with the project's own reader
(tools/python/giftprep_cache/safetensors_reader.py).

torch 1.13 (Debian's python3-torch) has no uint16 / uint32 / uint64 dtype, and safetensors' torch
framework refuses such tensors (the instance ids are uint16): for them the test asserts that
refusal and checks the values through the numpy framework only.

Run (after tools/bootstrap): .venv/bin/python -m unittest tests/python/test_safetensors_interop.py
with GIFTPREP_BINARY_DIR pointing at build/ (CTest sets it).
"""

import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import unittest

import numpy as np
import torch
from safetensors import safe_open

SOURCE_DIR = pathlib.Path(os.environ.get("GIFTPREP_SOURCE_DIR", pathlib.Path(__file__).parents[2]))
BINARY_DIR = pathlib.Path(os.environ.get("GIFTPREP_BINARY_DIR", SOURCE_DIR / "build"))
sys.path.insert(0, str(SOURCE_DIR / "tools" / "python"))

from giftprep_cache.safetensors_reader import SafetensorsFile  # noqa: E402

TORCH_LACKS = {"U16", "U32", "U64"}  # no torch dtype before torch 2.3


def run(argv, **kwargs):
    result = subprocess.run(argv, capture_output=True, text=True, **kwargs)
    if result.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, argv))} exited {result.returncode}:\n"
                             f"{result.stdout}\n{result.stderr}")
    return result


class SafetensorsInterop(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="giftprep-interop-")
        world = pathlib.Path(cls.tmp) / "world"
        run([BINARY_DIR / "giftprep-samples", world, "--tasks", "pick_place", "--demos", "1"])
        shutil.copy(SOURCE_DIR / "samples" / "configs" / "sample_world.yaml",
                    world / "giftprep.yaml")
        run([BINARY_DIR / "giftprep", "-w", world, "make", "-j", "2", "--progress", "plain"])
        cls.out = world / "out"
        cls.files = sorted(cls.out.rglob("*.safetensors"))

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_every_stage_wrote_files(self):
        written = {p.relative_to(self.out).parts[0] for p in self.files}
        for stage in ("replay", "ingest", "goal_masks", "affordance", "teacher_features",
                      "object_poses", "cache"):
            self.assertIn(stage, written, f"no safetensors file under out/{stage}")
        self.assertGreaterEqual(len(self.files), 20)

    def test_numpy_framework_reads_what_our_reader_reads(self):
        tensors = 0
        for path in self.files:
            with self.subTest(file=str(path)), SafetensorsFile(path) as ours, \
                    safe_open(str(path), framework="numpy") as theirs:
                self.assertEqual(sorted(theirs.keys()), sorted(ours.keys()))
                self.assertEqual(theirs.metadata() or {}, ours.metadata)
                for name in ours.keys():
                    info = ours.info(name)
                    if info.dtype == "BF16":  # numpy has no bfloat16; the torch test covers it
                        continue
                    got = theirs.get_tensor(name)
                    want = np.asarray(ours[name])
                    self.assertEqual(got.dtype, want.dtype, name)
                    self.assertEqual(got.shape, want.shape, name)
                    np.testing.assert_array_equal(got, want, err_msg=f"{path}: {name}")
                    tensors += 1
        self.assertGreater(tensors, 100)

    def test_torch_framework_reads_what_our_reader_reads(self):
        checked = refused = 0
        for path in self.files:
            with self.subTest(file=str(path)), SafetensorsFile(path) as ours, \
                    safe_open(str(path), framework="pt") as theirs:
                self.assertEqual(sorted(theirs.keys()), sorted(ours.keys()))
                for name in ours.keys():
                    info = ours.info(name)
                    if info.dtype in TORCH_LACKS:
                        with self.assertRaises(Exception, msg=f"{path}: {name} ({info.dtype})"):
                            theirs.get_tensor(name)
                        refused += 1
                        continue
                    got = theirs.get_tensor(name)
                    raw = np.ascontiguousarray(ours[name])
                    if info.dtype == "BF16":
                        want_dtype, got_bits = torch.bfloat16, got.view(torch.int16)
                    else:
                        want_dtype, got_bits = torch.from_numpy(raw[:0].copy()).dtype, got
                    self.assertEqual(got.dtype, want_dtype, name)
                    self.assertEqual(tuple(got.shape), tuple(raw.shape), name)
                    # Bit for bit: NaN (an unknown closure, say) equals NaN here.
                    self.assertEqual(got_bits.contiguous().numpy().tobytes(), raw.tobytes(),
                                     f"{path}: {name}")
                    checked += 1
        self.assertGreater(checked, 100)
        self.assertGreater(refused, 0, "the instance ids (uint16) were expected")


if __name__ == "__main__":
    unittest.main()
