"""Tests for tools/python/giftprep_cache (the training cache reader).

Everything is synthetic: the test carries its own safetensors writer, written from the
specification independently of the reader (u64 LE header length, JSON header padded with spaces
to a multiple of 8, tensors sorted by descending dtype size then name, contiguous from 0), and
builds small caches (episode files + index.json, schemas/cache/README.md) in a temp folder.

Run: PYTHONPATH=tools/python .venv/bin/python -m unittest tests/python/test_cache_reader.py -v
"""

from __future__ import annotations

import json
import math
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import unittest
from typing import Any

import numpy as np

from giftprep_cache import (CacheError, CacheIndex, EpisodeFile, SafetensorsError,
                            SafetensorsFile, bf16_to_float32)
from giftprep_cache.cache import xxhash_available

# tools/bootstrap installs torch (Debian's python3-torch, visible in the project environment):
# its absence is a broken set-up, which fails here at import rather than skipping.
import torch
from torch.utils.data import DataLoader

PYTHON = os.environ.get("GIFTPREP_PYTHON", sys.executable)
PACKAGE_DIR = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", "tools",
                                            "python"))

# ------------------------------------------------------------------ test-side safetensors writer

# dtype name -> (numpy dtype of the stored bytes, size). BF16 is passed as uint16 bits.
WRITER_DTYPES: dict[str, np.dtype] = {
    "BOOL": np.dtype("?"), "U8": np.dtype("u1"), "I8": np.dtype("i1"),
    "U16": np.dtype("<u2"), "I16": np.dtype("<i2"), "U32": np.dtype("<u4"),
    "I32": np.dtype("<i4"), "U64": np.dtype("<u8"), "I64": np.dtype("<i8"),
    "F16": np.dtype("<f2"), "BF16": np.dtype("<u2"), "F32": np.dtype("<f4"),
    "F64": np.dtype("<f8"),
}


def float32_to_bf16_bits(x: np.ndarray) -> np.ndarray:
    """Round-to-nearest-even float32 -> bfloat16 bits (NaN kept quiet)."""
    u = np.asarray(x, dtype=np.float32).view(np.uint32).astype(np.uint64)
    rounded = ((u + 0x7FFF + ((u >> 16) & 1)) >> 16).astype(np.uint16)
    nan = np.isnan(np.asarray(x, dtype=np.float32))
    return np.where(nan, np.uint16(0x7FC0), rounded).astype(np.uint16)


def header_bytes(header: dict[str, Any]) -> bytes:
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    return text + b" " * (-len(text) % 8)


def write_safetensors(path: str, tensors: dict[str, tuple[str, np.ndarray]],
                      metadata: dict[str, str] | None = None) -> None:
    """Writes `tensors` (name -> (dtype name, array)) per the safetensors spec."""
    order = sorted(tensors, key=lambda n: (-WRITER_DTYPES[tensors[n][0]].itemsize, n))
    header: dict[str, Any] = {}
    if metadata is not None:
        header["__metadata__"] = metadata
    blobs: list[bytes] = []
    offset = 0
    for name in order:
        dtype, array = tensors[name]
        data = np.ascontiguousarray(np.asarray(array).astype(WRITER_DTYPES[dtype])).tobytes()
        header[name] = {"dtype": dtype, "shape": list(np.shape(array)),
                        "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        blobs.append(data)
    write_raw(path, header_bytes(header), b"".join(blobs))


def write_raw(path: str, header: bytes, data: bytes, header_len: int | None = None) -> None:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(header) if header_len is None else header_len))
        f.write(header)
        f.write(data)


def read_header_by_hand(path: str) -> tuple[int, dict[str, Any]]:
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        return n, json.loads(f.read(n))


# ------------------------------------------------------------------------ synthetic cache builder

VIEWS = ["agentview", "robot0_eye_in_hand"]
GRID = (4, 3)   # h, w (non-square to catch transposes)
GOAL = (5, 2)   # hm, wm
DIM = 6
SLOTS = 3


def episode_tensors(seed: int, frames: int, views: int = len(VIEWS), bf16: bool = False,
                    binary: bool = False) -> dict[str, tuple[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    h, w = GRID
    hm, wm = GOAL
    features = rng.normal(0, 10, size=(frames, views, h, w, DIM)).astype(np.float32)
    tensors: dict[str, tuple[str, np.ndarray]] = {
        "frame_index": ("I64", np.arange(frames, dtype=np.int64) * 2 + seed),
        "goal/mask": ("U8", rng.integers(0, 256, size=(frames, views, hm, wm), dtype=np.uint8)),
        "affordance/tokens": ("F32", rng.normal(size=(frames, SLOTS, 20)).astype(np.float32)),
        "affordance/valid": ("U8", rng.integers(0, 2, size=(frames, SLOTS), dtype=np.uint8)),
        "geometry/features": (("BF16", float32_to_bf16_bits(features)) if bf16
                              else ("F16", features.astype(np.float16))),
        "geometry/valid": ("U8", rng.integers(0, 2, size=(frames, views, h, w), dtype=np.uint8)),
    }
    if binary:
        tensors["goal/mask_binary"] = ("U8", (tensors["goal/mask"][1] >= 128).astype(np.uint8))
    return tensors


def episode_metadata(episode_id: str, frames: int, bf16: bool = False,
                     views: list[str] | None = None) -> dict[str, str]:
    return {
        "schema": "giftprep.cache", "schema_version": "1", "episode_id": episode_id,
        "frames": str(frames), "views": json.dumps(views if views is not None else VIEWS),
        "teacher_id": "builtin-depth/1", "geometry_grid": json.dumps(list(GRID)),
        "goal_grid": json.dumps(list(GOAL)), "geometry_dtype": "BF16" if bf16 else "F16",
        "resample": "bilinear_align_corners", "rotation_layout": "columns",
        "source_digest": "0" * 32, "metadata": json.dumps({"instruction": "pick it up"}),
    }


def file_digest(path: str) -> str:
    if xxhash_available():
        from giftprep_cache import xxh3_128_file_hexdigest
        return xxh3_128_file_hexdigest(path)
    return "0" * 32  # cannot be checked without xxhash; verify says so in its notes


EPISODES = [("libero/pick_place/demo_1", 3), ("libero/pick_place/demo_2", 0),
            ("libero/stack/demo_0", 5), ("robomimic/lift/demo_7", 4)]


def build_cache(root: str, bf16: bool = False, binary: bool = False,
                episodes: list[tuple[str, int]] | None = None) -> str:
    """Writes a cache under root/cache; returns the index path."""
    episodes = EPISODES if episodes is None else episodes
    cache = os.path.join(root, "cache")
    entries = []
    for i, (episode_id, frames) in enumerate(sorted(episodes)):
        rel = f"shard-{i % 2:05d}/{episode_id}.safetensors"
        path = os.path.join(cache, rel)
        write_safetensors(path, episode_tensors(i, frames, bf16=bf16, binary=binary),
                          episode_metadata(episode_id, frames, bf16))
        entries.append({"episode_id": episode_id, "path": rel, "frames": frames,
                        "bytes": os.path.getsize(path), "digest": file_digest(path)})
    index = {
        "schema": "giftprep.cache_index", "schema_version": 1, "views": VIEWS,
        "teacher_id": "builtin-depth/1", "geometry_grid": list(GRID), "goal_grid": list(GOAL),
        "dim": DIM, "slots": SLOTS,
        "totals": {"episodes": len(entries), "frames": sum(e["frames"] for e in entries),
                   "bytes": sum(e["bytes"] for e in entries)},
        "episodes": entries,
        "failed": [{"episode_id": "libero/broken/demo_9", "error": "teacher_features: boom"}],
    }
    index_path = os.path.join(cache, "index.json")
    os.makedirs(cache, exist_ok=True)
    with open(index_path, "w") as f:
        json.dump(index, f, indent=1)
    return index_path


def edit_index(index_path: str, edit: Any) -> None:
    with open(index_path) as f:
        doc = json.load(f)
    edit(doc)
    with open(index_path, "w") as f:
        json.dump(doc, f)


def rewrite_entry_file(index_path: str, position: int, tensors: dict[str, tuple[str, np.ndarray]],
                       metadata: dict[str, str]) -> str:
    """Replaces an episode's file and fixes its `bytes` in the index; returns the file path."""
    with open(index_path) as f:
        rel = json.load(f)["episodes"][position]["path"]
    path = os.path.join(os.path.dirname(index_path), rel)
    write_safetensors(path, tensors, metadata)
    size = os.path.getsize(path)

    def fix(doc: dict[str, Any]) -> None:
        old = doc["episodes"][position]["bytes"]
        doc["episodes"][position]["bytes"] = size
        doc["totals"]["bytes"] += size - old
    edit_index(index_path, fix)
    return path


class TempDirTest(unittest.TestCase):
    def setUp(self) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="giftprep_cache_test_")
        self.tmp = self._tmp.name

    def tearDown(self) -> None:
        self._tmp.cleanup()


# ------------------------------------------------------------------------------- reader tests

class SafetensorsReaderTest(TempDirTest):
    def all_dtype_tensors(self) -> tuple[dict[str, tuple[str, np.ndarray]], np.ndarray]:
        rng = np.random.default_rng(7)
        bf16_values = np.array([[0.0, -0.0, 1.0, -2.5], [3.140625, 65536.0, 2.0**100, -(2.0**-70)],
                                [np.inf, -np.inf, 0.5, 7.0]], dtype=np.float32)
        return {
            "bool": ("BOOL", rng.integers(0, 2, size=(3, 4)).astype(bool)),
            "u8": ("U8", rng.integers(0, 256, size=(2, 3, 4), dtype=np.uint8)),
            "i8": ("I8", rng.integers(-128, 128, size=(5,), dtype=np.int8)),
            "u16": ("U16", rng.integers(0, 2**16, size=(4, 2), dtype=np.uint16)),
            "i16": ("I16", rng.integers(-2**15, 2**15, size=(3,), dtype=np.int16)),
            "u32": ("U32", rng.integers(0, 2**32, size=(2, 2), dtype=np.uint32)),
            "i32": ("I32", rng.integers(-2**31, 2**31, size=(7,), dtype=np.int32)),
            "u64": ("U64", np.array([0, 1, 2**64 - 1, 2**63], dtype=np.uint64)),
            "i64": ("I64", np.array([[-2**63, 2**63 - 1], [0, -1]], dtype=np.int64)),
            "f16": ("F16", np.array([0.0, -1.5, 65504.0, 6e-8, np.inf, -np.inf],
                                    dtype=np.float16)),
            "bf16": ("BF16", float32_to_bf16_bits(bf16_values)),
            "f32": ("F32", rng.normal(size=(2, 3, 2)).astype(np.float32)),
            "f64": ("F64", rng.normal(size=(3, 1)).astype(np.float64)),
            "scalar": ("F32", np.array(4.25, dtype=np.float32)),
            "empty": ("I64", np.zeros((0, 3), dtype=np.int64)),
        }, bf16_values

    def test_every_dtype_round_trips_as_a_readonly_memmap(self) -> None:
        tensors, bf16_values = self.all_dtype_tensors()
        path = os.path.join(self.tmp, "all.safetensors")
        write_safetensors(path, tensors, {"k": "v", "json": json.dumps([1, 2])})
        sf = SafetensorsFile(path)
        self.assertEqual(sorted(sf.keys()), sorted(tensors))
        self.assertEqual(sf.metadata, {"k": "v", "json": "[1, 2]"})
        expected_np = {"BOOL": np.bool_, "U8": np.uint8, "I8": np.int8, "U16": np.uint16,
                       "I16": np.int16, "U32": np.uint32, "I32": np.int32, "U64": np.uint64,
                       "I64": np.int64, "F16": np.float16, "BF16": np.uint16,
                       "F32": np.float32, "F64": np.float64}
        for name, (dtype, array) in tensors.items():
            with self.subTest(tensor=name, dtype=dtype):
                got = sf[name]
                self.assertIsInstance(got, np.memmap)
                self.assertFalse(got.flags.writeable)
                self.assertEqual(got.dtype, np.dtype(expected_np[dtype]))
                self.assertEqual(got.shape, np.shape(array))
                np.testing.assert_array_equal(got, array)
                info = sf.info(name)
                self.assertEqual(info.dtype, dtype)
                self.assertEqual(info.shape, tuple(np.shape(array)))
                self.assertEqual(info.nbytes, np.asarray(array).nbytes)
        np.testing.assert_array_equal(bf16_to_float32(sf["bf16"]), bf16_values)
        self.assertEqual(bf16_to_float32(sf["bf16"]).dtype, np.float32)
        # NaN survives BF16 widening too.
        self.assertTrue(np.isnan(bf16_to_float32(np.array([0x7FC0], dtype=np.uint16)))[0])
        with self.assertRaises(TypeError):
            bf16_to_float32(np.zeros(2, dtype=np.float16))

    def test_tensors_are_views_of_the_mapping_not_copies(self) -> None:
        path = os.path.join(self.tmp, "a.safetensors")
        write_safetensors(path, {"x": ("F32", np.arange(1000, dtype=np.float32)),
                                 "y": ("U8", np.arange(10, dtype=np.uint8))})
        sf = SafetensorsFile(path)
        a, b, y = sf["x"], sf["x"], sf["y"]
        self.assertIsInstance(a, np.memmap)
        self.assertIsNotNone(a.base)
        self.assertTrue(np.shares_memory(a, b))  # two reads, one mapping
        self.assertTrue(np.shares_memory(a.base, y))  # one mapping for the whole file
        with self.assertRaises(ValueError):
            a[0] = 1.0  # read-only
        sf.close()
        self.assertEqual(float(a[999]), 999.0)  # handed-out arrays outlive close()
        with self.assertRaisesRegex(ValueError, "closed"):
            sf["x"]

    def test_matches_a_hand_parsed_numpy_memmap(self) -> None:
        tensors, _ = self.all_dtype_tensors()
        path = os.path.join(self.tmp, "cross.safetensors")
        write_safetensors(path, tensors)
        n, header = read_header_by_hand(path)
        self.assertEqual(n % 8, 0)
        sf = SafetensorsFile(path)
        for name, entry in header.items():
            if name == "__metadata__":
                continue
            begin, end = entry["data_offsets"]
            dtype = WRITER_DTYPES[entry["dtype"]]
            count = math.prod(entry["shape"])
            if count == 0:
                self.assertEqual(sf[name].size, 0)
                continue
            by_hand = np.memmap(path, dtype=dtype, mode="r", offset=8 + n + begin,
                                shape=tuple(entry["shape"]))
            with self.subTest(tensor=name):
                self.assertEqual(sf.info(name).file_offset, 8 + n + begin)
                self.assertEqual(by_hand.tobytes(), sf[name].tobytes())
                self.assertEqual(end - begin, by_hand.nbytes)

    def test_keys_are_in_file_order_and_lookup_errors_name_the_file(self) -> None:
        path = os.path.join(self.tmp, "order.safetensors")
        write_safetensors(path, {"b": ("U8", np.zeros(3, np.uint8)),
                                 "a": ("F64", np.zeros(2)), "c": ("F32", np.zeros(1, np.float32))})
        sf = SafetensorsFile(path)
        self.assertEqual(sf.keys(), ["a", "c", "b"])  # descending dtype size, then name
        self.assertIn("a", sf)
        self.assertEqual(len(sf), 3)
        with self.assertRaises(KeyError) as ctx:
            sf["nope"]
        self.assertIn(path, str(ctx.exception))
        self.assertIn("nope", str(ctx.exception))
        with self.assertRaises(TypeError):
            pickle.dumps(sf)

    def test_file_without_metadata_or_tensors(self) -> None:
        path = os.path.join(self.tmp, "empty.safetensors")
        write_safetensors(path, {})
        sf = SafetensorsFile(path)
        self.assertEqual(sf.keys(), [])
        self.assertEqual(sf.metadata, {})

    # --- corruption: every case raises SafetensorsError naming the file (and tensor/field)
    def assert_rejected(self, header: bytes, data: bytes, *needles: str,
                        header_len: int | None = None) -> None:
        path = os.path.join(self.tmp, "bad.safetensors")
        write_raw(path, header, data, header_len)
        with self.assertRaises(SafetensorsError) as ctx:
            SafetensorsFile(path)
        message = str(ctx.exception)
        self.assertTrue(message.startswith(path + ": "), message)
        for needle in needles:
            self.assertIn(needle, message)

    def good_entry(self, begin: int = 0, shape: list[int] | None = None,
                   dtype: str = "F32") -> dict[str, Any]:
        shape = [2, 3] if shape is None else shape
        return {"dtype": dtype, "shape": shape,
                "data_offsets": [begin, begin + math.prod(shape) * WRITER_DTYPES[dtype].itemsize]}

    def test_rejects_a_file_shorter_than_the_length_field(self) -> None:
        path = os.path.join(self.tmp, "tiny.safetensors")
        with open(path, "wb") as f:
            f.write(b"\x01\x02\x03")
        with self.assertRaisesRegex(SafetensorsError, "shorter than the 8-byte"):
            SafetensorsFile(path)

    def test_rejects_header_length_beyond_the_file(self) -> None:
        header = header_bytes({"x": self.good_entry()})
        self.assert_rejected(header, b"\0" * 24, "header length", "larger than",
                             header_len=len(header) + 100)
        self.assert_rejected(header, b"", "exceeds", header_len=2**63)

    def test_rejects_a_header_that_is_not_json(self) -> None:
        self.assert_rejected(b'{"x": {"dtype": "F32",   ', b"", "not JSON")
        self.assert_rejected(b"[1, 2, 3]       ", b"", "not a JSON object")
        self.assert_rejected(b'{"a": 1, "a": 2}', b"", "'a' twice")
        self.assert_rejected(b'{"x": NaN}      ', b"", "not JSON")
        self.assert_rejected(b'{"\xff": 1}     ', b"", "not UTF-8")

    def test_header_length_running_into_the_data_is_caught(self) -> None:
        header = header_bytes({"x": self.good_entry()})
        self.assert_rejected(header, b"\0" * 24, "NUL byte", header_len=len(header) + 8)

    def test_rejects_an_unknown_dtype_naming_the_tensor(self) -> None:
        entry = self.good_entry()
        entry["dtype"] = "F8_E4M3"
        self.assert_rejected(header_bytes({"feat": entry}), b"\0" * 24, "'feat'", "F8_E4M3",
                             "dtype")

    def test_rejects_offsets_that_do_not_match_shape_and_dtype(self) -> None:
        entry = self.good_entry()
        entry["data_offsets"] = [0, 20]
        self.assert_rejected(header_bytes({"t": entry}), b"\0" * 20, "'t'", "span 20 bytes",
                             "needs 24")
        entry = self.good_entry(dtype="F16")  # 12 bytes declared as F16 but spans of F32
        entry["data_offsets"] = [0, 24]
        self.assert_rejected(header_bytes({"h": entry}), b"\0" * 24, "'h'", "needs 12")

    def test_rejects_malformed_fields_naming_the_tensor(self) -> None:
        for bad, needle in ((dict(shape=[2, -3]), "'shape'"), (dict(shape=[True, 3]), "'shape'"),
                            (dict(shape="2x3"), "'shape'"),
                            (dict(data_offsets=[24, 0]), "'data_offsets'"),
                            (dict(data_offsets=[0]), "'data_offsets'"),
                            (dict(dtype=5), "'dtype'"), (dict(extra=1), "unknown field")):
            with self.subTest(bad=bad):
                entry = {**self.good_entry(), **bad}
                self.assert_rejected(header_bytes({"m": entry}), b"\0" * 24, "'m'", needle)
        for missing in ("dtype", "shape", "data_offsets"):
            with self.subTest(missing=missing):
                entry = self.good_entry()
                del entry[missing]
                self.assert_rejected(header_bytes({"m": entry}), b"\0" * 24, "'m'",
                                     f"missing '{missing}'")
        self.assert_rejected(header_bytes({"m": [1, 2]}), b"", "'m'", "not a JSON object")

    def test_rejects_a_hole_between_tensors(self) -> None:
        header = header_bytes({"a": self.good_entry(0), "b": self.good_entry(32)})
        self.assert_rejected(header, b"\0" * 56, "hole", "[24,32)", "'b'")
        header = header_bytes({"a": self.good_entry(8)})  # not starting at 0
        self.assert_rejected(header, b"\0" * 32, "hole", "[0,8)", "'a'")

    def test_rejects_overlapping_tensors(self) -> None:
        header = header_bytes({"a": self.good_entry(0), "b": self.good_entry(16)})
        self.assert_rejected(header, b"\0" * 40, "overlaps", "'a'", "'b'")

    def test_rejects_trailing_bytes_after_the_last_tensor(self) -> None:
        header = header_bytes({"a": self.good_entry(0)})
        self.assert_rejected(header, b"\0" * 30, "6 trailing bytes", "file size")

    def test_rejects_data_past_the_end_of_the_file(self) -> None:
        header = header_bytes({"a": self.good_entry(0)})
        self.assert_rejected(header, b"\0" * 20, "'a'", "past the end")

    def test_rejects_non_string_metadata(self) -> None:
        header = header_bytes({"__metadata__": {"frames": 3}, "a": self.good_entry()})
        self.assert_rejected(header, b"\0" * 24, "__metadata__", "'frames'", "not a string")
        header = header_bytes({"__metadata__": ["x"], "a": self.good_entry()})
        self.assert_rejected(header, b"\0" * 24, "__metadata__", "not a JSON object")


# ----------------------------------------------------------------------------- cache tests

class PackageTest(unittest.TestCase):
    def test_installed_in_the_project_environment(self) -> None:
        # tools/bootstrap installs tools/python: the environment's interpreter finds the package
        # and its command without PYTHONPATH.
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        python = os.environ.get("GIFTPREP_PYTHON", sys.executable)
        code = ("import importlib.metadata as m, giftprep_cache; "
                "print(m.version('giftprep-cache'), giftprep_cache.__file__)")
        r = subprocess.run([python, "-c", code], env=env, capture_output=True, text=True,
                           cwd="/")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("site-packages", r.stdout)
        script = os.path.join(os.path.dirname(python), "giftprep-cache")
        r = subprocess.run([script, "--help"], env=env, capture_output=True, text=True)
        self.assertEqual(r.returncode, 0, r.stderr)


class CacheIndexTest(TempDirTest):
    def test_opens_episodes_by_position_and_id(self) -> None:
        index_path = build_cache(self.tmp, binary=True)
        index = CacheIndex(index_path)
        self.assertEqual(len(index), len(EPISODES))
        self.assertEqual(index.views, VIEWS)
        self.assertEqual(index.geometry_grid, GRID)
        self.assertEqual(index.goal_grid, GOAL)
        self.assertEqual((index.dim, index.slots), (DIM, SLOTS))
        self.assertEqual(index.total_frames, sum(f for _, f in EPISODES))
        self.assertEqual(index.totals["frames"], index.total_frames)
        self.assertEqual(len(index.failed), 1)
        self.assertEqual(index.consistency_problems(), [])
        ids = sorted(e for e, _ in EPISODES)
        self.assertEqual([e.episode_id for e in index], ids)

        for position, episode_id in enumerate(ids):
            frames = dict(EPISODES)[episode_id]
            with self.subTest(episode=episode_id):
                ep = index.open(position)
                self.assertIsInstance(ep, EpisodeFile)
                self.assertEqual(index.open(episode_id).path, ep.path)
                expected = episode_tensors(position, frames, binary=True)
                for name, (_, array) in expected.items():
                    self.assertIsInstance(ep[name], np.memmap)
                    np.testing.assert_array_equal(ep[name], array)
                self.assertEqual(ep["geometry/features"].dtype, np.float16)
                self.assertEqual(ep["goal/mask"].shape, (frames, 2) + GOAL)
                feats = ep.features()
                self.assertIsInstance(feats, np.memmap)
                self.assertEqual(feats.dtype, np.float16)
                self.assertEqual(feats.shape, (frames, 2) + GRID + (DIM,))
                self.assertEqual(ep.metadata["episode_id"], episode_id)
        self.assertEqual(index.open(-1).episode_id, ids[-1])
        with self.assertRaisesRegex(KeyError, "no episode 'nope'"):
            index.open("nope")
        with self.assertRaises(IndexError):
            index.open(len(EPISODES))

    def test_bf16_features_are_converted_on_access(self) -> None:
        index_path = build_cache(self.tmp, bf16=True)
        index = CacheIndex(index_path)
        ep = index.open("libero/stack/demo_0")
        position = [e.episode_id for e in index].index("libero/stack/demo_0")
        _, bits = episode_tensors(position, 5, bf16=True)["geometry/features"]
        self.assertEqual(ep.geometry_dtype, "BF16")
        self.assertEqual(ep["geometry/features"].dtype, np.uint16)  # raw bits, still a memmap
        np.testing.assert_array_equal(ep["geometry/features"], bits)
        one = ep.features(2)
        self.assertEqual(one.dtype, np.float32)
        self.assertEqual(one.shape, (2,) + GRID + (DIM,))
        np.testing.assert_array_equal(one, bf16_to_float32(bits[2]))
        np.testing.assert_array_equal(ep.features(), bf16_to_float32(bits))

    def assert_index_rejected(self, edit: Any, *needles: str) -> None:
        index_path = build_cache(self.tmp)
        edit_index(index_path, edit)
        with self.assertRaises(CacheError) as ctx:
            CacheIndex(index_path)
        self.assertIn(index_path, str(ctx.exception))
        for needle in needles:
            self.assertIn(needle, str(ctx.exception))

    def test_rejects_a_bad_index(self) -> None:
        self.assert_index_rejected(lambda d: d.update(schema="giftprep.episode"), "'schema'")
        self.assert_index_rejected(lambda d: d.update(schema_version=2), "'schema_version'")
        self.assert_index_rejected(lambda d: d.update(schema_version=True), "'schema_version'")
        self.assert_index_rejected(lambda d: d.pop("views"), "missing 'views'")
        self.assert_index_rejected(lambda d: d.update(geometry_grid=[16]), "'geometry_grid'")
        self.assert_index_rejected(lambda d: d["episodes"][1].pop("bytes"), "episodes[1]",
                                   "missing 'bytes'")
        self.assert_index_rejected(lambda d: d["episodes"][0].update(frames="3"), "episodes[0]",
                                   "'frames'")
        missing = os.path.join(self.tmp, "no", "index.json")
        with self.assertRaisesRegex(CacheError, "cannot read"):
            CacheIndex(missing)
        bad = os.path.join(self.tmp, "bad.json")
        with open(bad, "w") as f:
            f.write("{not json")
        with self.assertRaisesRegex(CacheError, "not JSON"):
            CacheIndex(bad)

    def test_consistency_problems_are_listed(self) -> None:
        index_path = build_cache(self.tmp)

        def edit(doc: dict[str, Any]) -> None:
            doc["totals"]["frames"] += 1
            doc["episodes"].reverse()
            doc["episodes"][0]["path"] = "../outside.safetensors"
        edit_index(index_path, edit)
        problems = CacheIndex(index_path).consistency_problems()
        text = "\n".join(problems)
        self.assertIn("totals.frames", text)
        self.assertIn("not sorted", text)
        self.assertIn("not relative", text)
        with self.assertRaisesRegex(CacheError, "not relative"):
            CacheIndex(index_path).open(0)

    def assert_open_rejected(self, index_path: str, position: int, *needles: str) -> None:
        index = CacheIndex(index_path)
        with self.assertRaises(CacheError) as ctx:
            index.open(position)
        message = str(ctx.exception)
        self.assertIn(index.file_path(index.episodes[position]), message)
        for needle in needles:
            self.assertIn(needle, message)

    def test_file_size_must_equal_the_index_bytes(self) -> None:
        index_path = build_cache(self.tmp)
        edit_index(index_path, lambda d: d["episodes"][0].update(bytes=d["episodes"][0]["bytes"]
                                                                 + 8))
        self.assert_open_rejected(index_path, 0, "bytes", "the index says")

    def test_truncated_episode_file_is_named(self) -> None:
        index_path = build_cache(self.tmp)
        index = CacheIndex(index_path)
        path = index.file_path(index.episodes[2])
        with open(path, "r+b") as f:
            f.truncate(index.episodes[2].bytes - 10)
        edit_index(index_path, lambda d: d["episodes"][2].update(bytes=d["episodes"][2]["bytes"]
                                                                 - 10))
        self.assert_open_rejected(index_path, 2, "past the end")

    def test_frames_must_equal_the_index(self) -> None:
        index_path = build_cache(self.tmp)
        edit_index(index_path, lambda d: d["episodes"][0].update(frames=4))
        self.assert_open_rejected(index_path, 0, "'frames'", "'3'", "the index says 4")

    def test_view_count_disagreeing_with_the_index_is_named(self) -> None:
        # Metadata claims the index's two views, but the tensors hold three.
        index_path = build_cache(self.tmp)
        episode_id = CacheIndex(index_path).episodes[0].episode_id
        rewrite_entry_file(index_path, 0, episode_tensors(0, 3, views=3),
                           episode_metadata(episode_id, 3))
        self.assert_open_rejected(index_path, 0, "tensor 'goal/mask'", "[3, 3, 5, 2]",
                                  "[3, 2, 5, 2]", "V=2")
        # And when the metadata itself lists other views, that is named.
        rewrite_entry_file(index_path, 0, episode_tensors(0, 3, views=3),
                           episode_metadata(episode_id, 3, views=VIEWS + ["third"]))
        self.assert_open_rejected(index_path, 0, "'views'", "third")

    def test_tensor_dtype_shape_and_metadata_checks(self) -> None:
        index_path = build_cache(self.tmp)
        episode_id = CacheIndex(index_path).episodes[0].episode_id

        tensors = episode_tensors(0, 3)
        tensors["affordance/tokens"] = ("F32", np.zeros((3, SLOTS, 19), np.float32))
        rewrite_entry_file(index_path, 0, tensors, episode_metadata(episode_id, 3))
        self.assert_open_rejected(index_path, 0, "'affordance/tokens'", "[T,K,20]")

        tensors = episode_tensors(0, 3)
        tensors["geometry/features"] = ("F32", np.zeros((3, 2) + GRID + (DIM,), np.float32))
        rewrite_entry_file(index_path, 0, tensors, episode_metadata(episode_id, 3))
        self.assert_open_rejected(index_path, 0, "'geometry/features'", "dtype F32")

        tensors = episode_tensors(0, 3, bf16=True)  # BF16 data, metadata says F16
        rewrite_entry_file(index_path, 0, tensors, episode_metadata(episode_id, 3))
        self.assert_open_rejected(index_path, 0, "'geometry/features'", "BF16",
                                  "geometry_dtype")

        tensors = episode_tensors(0, 3)
        del tensors["geometry/valid"]
        rewrite_entry_file(index_path, 0, tensors, episode_metadata(episode_id, 3))
        self.assert_open_rejected(index_path, 0, "'geometry/valid'", "missing")

        meta = episode_metadata(episode_id, 3)
        meta["episode_id"] = "someone/else"
        rewrite_entry_file(index_path, 0, episode_tensors(0, 3), meta)
        self.assert_open_rejected(index_path, 0, "'episode_id'", "someone/else")

        meta = episode_metadata(episode_id, 3)
        meta["geometry_grid"] = "[8, 8]"
        rewrite_entry_file(index_path, 0, episode_tensors(0, 3), meta)
        self.assert_open_rejected(index_path, 0, "'geometry_grid'")

        meta = episode_metadata(episode_id, 3)
        meta["schema_version"] = "2"
        rewrite_entry_file(index_path, 0, episode_tensors(0, 3), meta)
        self.assert_open_rejected(index_path, 0, "'schema_version'")

    def test_corrupt_header_in_an_episode_file_names_it(self) -> None:
        index_path = build_cache(self.tmp)
        index = CacheIndex(index_path)
        path = index.file_path(index.episodes[0])
        with open(path, "r+b") as f:
            f.seek(8)
            f.write(b"#")  # first header byte: no longer JSON, same size
        self.assert_open_rejected(index_path, 0, "not JSON")

    def test_verify_digest(self) -> None:
        index_path = build_cache(self.tmp)
        index = CacheIndex(index_path)
        if not xxhash_available():
            with self.assertRaisesRegex(CacheError, "xxhash"):
                index.open(0, verify_digest=True)
            return
        index.open(0, verify_digest=True)
        edit_index(index_path, lambda d: d["episodes"][0].update(digest="f" * 32))
        with self.assertRaisesRegex(CacheError, "XXH3-128"):
            CacheIndex(index_path).open(0, verify_digest=True)

    def test_numpy_reader_does_not_import_torch(self) -> None:
        index_path = build_cache(self.tmp)
        code = ("import sys, giftprep_cache as g; ep = g.CacheIndex(sys.argv[1]).open(0); "
                "ep['geometry/features'][0]; assert 'torch' not in sys.modules, 'torch imported'")
        result = subprocess.run([PYTHON, "-c", code, index_path], env=self.env(),
                                capture_output=True, text=True, timeout=120)
        self.assertEqual(result.returncode, 0, result.stderr)

    @staticmethod
    def env() -> dict[str, str]:
        return {**os.environ, "PYTHONPATH": PACKAGE_DIR}


# --------------------------------------------------------------------------- dataset tests

class DatasetTest(TempDirTest):
    def expected_frames(self, bf16: bool = False) -> list[tuple[str, int, dict[str, np.ndarray]]]:
        out = []
        for position, (episode_id, frames) in enumerate(sorted(EPISODES)):
            tensors = episode_tensors(position, frames, bf16=bf16)
            for t in range(frames):
                out.append((episode_id, t, {k: a[t] for k, (_, a) in tensors.items()}))
        return out

    def test_items_equal_the_files_frame_by_frame(self) -> None:
        from giftprep_cache import GiftCacheDataset
        index_path = build_cache(self.tmp)
        ds = GiftCacheDataset(index_path)
        expected = self.expected_frames()
        self.assertEqual(len(ds), sum(f for _, f in EPISODES))
        self.assertEqual(len(ds), len(expected))
        for i, (episode_id, t, arrays) in enumerate(expected):
            item = ds[i]
            self.assertEqual(item["episode_id"], episode_id)
            self.assertEqual(item["frame"], t)
            self.assertEqual(set(item) - {"episode_id", "frame", "instruction", "views"},
                             set(arrays))
            self.assertEqual(item["instruction"], "pick it up")
            self.assertEqual(item["views"], VIEWS)
            for name, array in arrays.items():
                with self.subTest(item=i, tensor=name):
                    self.assertIsInstance(item[name], torch.Tensor)
                    np.testing.assert_array_equal(item[name].numpy(), array)
        item = ds[0]
        self.assertEqual(item["goal/mask"].dtype, torch.uint8)
        self.assertEqual(tuple(item["goal/mask"].shape), (2,) + GOAL)
        self.assertEqual(item["affordance/tokens"].dtype, torch.float32)
        self.assertEqual(tuple(item["affordance/tokens"].shape), (SLOTS, 20))
        self.assertEqual(tuple(item["affordance/valid"].shape), (SLOTS,))
        self.assertEqual(item["geometry/features"].dtype, torch.float16)
        self.assertEqual(tuple(item["geometry/features"].shape), (2,) + GRID + (DIM,))
        self.assertEqual(tuple(item["geometry/valid"].shape), (2,) + GRID)
        self.assertEqual(item["frame_index"].dtype, torch.int64)
        self.assertEqual(item["frame_index"].dim(), 0)
        item["affordance/tokens"][0, 0] = 99.0  # a copy: writable, the file is untouched
        self.assertNotEqual(float(ds[0]["affordance/tokens"][0, 0]), 99.0)
        self.assertEqual(ds[-1]["frame"], expected[-1][1])
        with self.assertRaises(IndexError):
            ds[len(ds)]

    def test_bf16_features_come_back_as_bfloat16(self) -> None:
        from giftprep_cache import GiftCacheDataset
        index_path = build_cache(self.tmp, bf16=True)
        ds = GiftCacheDataset(index_path)
        for i, (_, _, arrays) in enumerate(self.expected_frames(bf16=True)):
            feats = ds[i]["geometry/features"]
            self.assertEqual(feats.dtype, torch.bfloat16)
            np.testing.assert_array_equal(feats.float().numpy(),
                                          bf16_to_float32(arrays["geometry/features"]))

    def test_keys_and_transform(self) -> None:
        from giftprep_cache import GiftCacheDataset
        index_path = build_cache(self.tmp)
        ds = GiftCacheDataset(index_path, keys=["affordance/tokens"],
                              transform=lambda item: {**item, "extra": 1})
        self.assertEqual(set(ds[0]), {"affordance/tokens", "episode_id", "frame", "instruction",
                                      "views", "extra"})
        with self.assertRaisesRegex(ValueError, "unknown item key"):
            GiftCacheDataset(index_path, keys=["rgb"])
        ds = GiftCacheDataset(index_path, keys=["goal/mask_binary"])  # absent from these files
        with self.assertRaisesRegex(CacheError, "goal/mask_binary"):
            ds[0]

    def test_an_episode_subset_by_ids_and_globs(self) -> None:
        from giftprep_cache import GiftCacheDataset
        index_path = build_cache(self.tmp)
        ds = GiftCacheDataset(index_path, episodes=["libero/*", "robomimic/lift/demo_7"])
        self.assertEqual([e.episode_id for e in ds.entries],
                         ["libero/pick_place/demo_1", "libero/pick_place/demo_2",
                          "libero/stack/demo_0", "robomimic/lift/demo_7"])
        ds = GiftCacheDataset(index_path, episodes=["libero/stack/*"])
        self.assertEqual(len(ds), 5)
        self.assertEqual({ds[i]["episode_id"] for i in range(len(ds))}, {"libero/stack/demo_0"})
        with self.assertRaisesRegex(ValueError, r"'lift/\*' matches no episode"):
            GiftCacheDataset(index_path, episodes=["lift/*"])
        with self.assertRaisesRegex(TypeError, "one string"):
            GiftCacheDataset(index_path, episodes="libero/*")

    def test_statistics_from_the_index(self) -> None:
        from giftprep_cache import GiftCacheDataset
        index_path = build_cache(self.tmp)
        stats = GiftCacheDataset(index_path, episodes=["libero/stack/*"]).statistics()
        self.assertEqual(stats["episodes"], len(EPISODES))
        self.assertEqual(stats["frames"], sum(f for _, f in EPISODES))
        self.assertEqual(stats["selected_episodes"], 1)
        self.assertEqual(stats["selected_frames"], 5)
        self.assertEqual(stats["views"], VIEWS)
        self.assertEqual(stats["geometry_grid"], GRID)
        self.assertEqual((stats["dim"], stats["slots"]), (DIM, SLOTS))
        self.assertEqual(stats["failed"], 1)

    def test_pickles_without_mappings(self) -> None:
        from giftprep_cache import GiftCacheDataset
        ds = GiftCacheDataset(build_cache(self.tmp))
        first = ds[0]
        self.assertEqual(len(ds._open), 1)
        clone = pickle.loads(pickle.dumps(ds))
        self.assertEqual(len(clone._open), 0)
        np.testing.assert_array_equal(clone[0]["geometry/features"].numpy(),
                                      first["geometry/features"].numpy())

    def test_dataloader_with_two_workers(self) -> None:
        from giftprep_cache import GiftCacheDataset
        ds = GiftCacheDataset(build_cache(self.tmp))
        ds[0]  # open a file in the parent first: workers must not reuse its mapping
        loader = DataLoader(ds, batch_size=4, num_workers=2, shuffle=False)
        expected = self.expected_frames()
        ids: list[str] = []
        frames: list[int] = []
        tokens = []
        features = []
        for batch in loader:
            self.assertLessEqual(batch["affordance/tokens"].shape[0], 4)
            self.assertEqual(tuple(batch["geometry/features"].shape[1:]), (2,) + GRID + (DIM,))
            ids.extend(batch["episode_id"])
            frames.extend(int(f) for f in batch["frame"])
            tokens.append(batch["affordance/tokens"].numpy())
            features.append(batch["geometry/features"].numpy())
        self.assertEqual(ids, [e for e, _, _ in expected])
        self.assertEqual(frames, [t for _, t, _ in expected])
        np.testing.assert_array_equal(np.concatenate(tokens),
                                      np.stack([a["affordance/tokens"] for _, _, a in expected]))
        np.testing.assert_array_equal(np.concatenate(features),
                                      np.stack([a["geometry/features"] for _, _, a in expected]))


# -------------------------------------------------------------------------------- CLI tests

class CliTest(TempDirTest):
    def run_cli(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([PYTHON, "-m", "giftprep_cache", *args],
                              env={**os.environ, "PYTHONPATH": PACKAGE_DIR},
                              capture_output=True, text=True, timeout=300)

    def verify(self, index_path: str) -> tuple[int, dict[str, Any]]:
        result = self.run_cli("verify", index_path)
        try:
            summary = json.loads(result.stdout)
        except ValueError:
            self.fail(f"verify stdout is not JSON:\n{result.stdout}\nstderr:\n{result.stderr}")
        return result.returncode, summary

    def test_verify_accepts_a_good_cache(self) -> None:
        for bf16 in (False, True):
            with self.subTest(bf16=bf16):
                index_path = build_cache(os.path.join(self.tmp, str(bf16)), bf16=bf16,
                                         binary=True)
                code, summary = self.verify(index_path)
                self.assertEqual(summary["problems"], [])
                self.assertEqual(code, 0)
                self.assertEqual(summary["episodes"], len(EPISODES))
                self.assertEqual(summary["frames"], sum(f for _, f in EPISODES))
                self.assertEqual(summary["bytes"], CacheIndex(index_path).totals["bytes"])
                self.assertEqual(summary["failed"], 1)
                self.assertEqual(summary["skipped"], 0)
                self.assertEqual(summary["digests_checked"], xxhash_available())
                self.assertEqual(summary["dataset_checked"], torch is not None)

    def test_verify_reports_a_corrupted_cache(self) -> None:
        index_path = build_cache(self.tmp)
        index = CacheIndex(index_path)
        bad_file = index.file_path(index.episodes[0])
        offset = SafetensorsFile(bad_file).info("geometry/valid").file_offset
        with open(bad_file, "r+b") as f:
            f.seek(offset + 5)
            f.write(b"\x07")  # same size, valid header, but a validity flag of 7
        truncated = index.file_path(index.episodes[2])
        with open(truncated, "r+b") as f:
            f.truncate(index.episodes[2].bytes - 1)
        code, summary = self.verify(index_path)
        self.assertEqual(code, 1)
        text = "\n".join(summary["problems"])
        self.assertIn(bad_file, text)
        self.assertIn("'geometry/valid' has values outside {0,1}", text)
        if xxhash_available():  # bootstrap installs python3-xxhash: both problems are reported
            self.assertIn(f"{bad_file}: XXH3-128 is ", text)
            self.assertTrue(summary["digests_checked"])
        self.assertIn(truncated, text)
        self.assertEqual(summary["episodes"], len(EPISODES))

    def test_verify_reports_non_finite_features_and_bad_totals(self) -> None:
        index_path = build_cache(self.tmp)
        episode_id = CacheIndex(index_path).episodes[0].episode_id
        tensors = episode_tensors(0, 3)
        feats = tensors["geometry/features"][1].copy()
        feats[1, 0, 2, 1, 3] = np.inf
        tensors["geometry/features"] = ("F16", feats)
        path = rewrite_entry_file(index_path, 0, tensors, episode_metadata(episode_id, 3))
        edit_index(index_path, lambda d: d["totals"].update(episodes=99))
        code, summary = self.verify(index_path)
        self.assertEqual(code, 1)
        text = "\n".join(summary["problems"])
        self.assertIn(path, text)
        self.assertIn("non-finite", text)
        self.assertIn("[1, 0, 2, 1, 3]", text)
        self.assertIn("totals.episodes", text)

    def test_verify_accepts_an_empty_cache(self) -> None:
        # With no good episode the pipeline writes no dataset keys (views, grids, dim, slots).
        index_path = build_cache(self.tmp, episodes=[])

        def strip(doc: dict[str, Any]) -> None:
            for key in ("views", "teacher_id", "geometry_grid", "goal_grid", "dim", "slots"):
                del doc[key]
            doc["skipped"] = ["libero/filtered/demo_3"]
        edit_index(index_path, strip)
        index = CacheIndex(index_path)
        self.assertEqual((len(index), index.views, index.skipped),
                         (0, [], ["libero/filtered/demo_3"]))
        code, summary = self.verify(index_path)
        self.assertEqual((code, summary["problems"]), (0, []))
        self.assertEqual((summary["episodes"], summary["frames"], summary["skipped"]), (0, 0, 1))

    def test_verify_exits_2_for_an_unreadable_index(self) -> None:
        code, summary = self.verify(os.path.join(self.tmp, "missing", "index.json"))
        self.assertEqual(code, 2)
        self.assertEqual(len(summary["problems"]), 1)
        self.assertIn("cannot read", summary["problems"][0])

    def test_info(self) -> None:
        index_path = build_cache(self.tmp)
        result = self.run_cli("info", index_path)
        self.assertEqual(result.returncode, 0, result.stderr)
        self.assertIn("frames 12", result.stdout)
        self.assertIn("teacher_features: boom", result.stdout)
        result = self.run_cli("info", "--json", index_path)
        self.assertEqual(json.loads(result.stdout)["frames"], 12)


if __name__ == "__main__":
    unittest.main()
