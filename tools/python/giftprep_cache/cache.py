"""The training cache (`schemas/cache/README.md`): `index.json` plus one safetensors file per
episode, read with numpy memmaps.

`CacheIndex` loads and checks the index; `CacheIndex.open` returns an `EpisodeFile` whose file
has been checked against the index (size, frame count, views, grids, slots, feature width)
before any tensor is touched, so a training job fails at open with the file and the tensor named
instead of deep inside a batch with a shape error.
"""

from __future__ import annotations

import importlib.util
import json
import os
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from .safetensors_reader import SafetensorsError, SafetensorsFile, TensorInfo, bf16_to_float32

__all__ = [
    "CacheError",
    "CacheIndex",
    "EpisodeEntry",
    "EpisodeFile",
    "INDEX_SCHEMA",
    "EPISODE_SCHEMA",
    "REQUIRED_TENSORS",
    "OPTIONAL_TENSORS",
    "xxh3_128_file_hexdigest",
    "xxhash_available",
]

INDEX_SCHEMA = "giftprep.cache_index"
EPISODE_SCHEMA = "giftprep.cache"
SCHEMA_VERSION = 1
TOKEN_WIDTH = 20  # schemas/affordance: [role, p(3), r6(6), p(3), r6(6), f]

REQUIRED_TENSORS = (
    "frame_index",
    "goal/mask",
    "affordance/tokens",
    "affordance/valid",
    "geometry/features",
    "geometry/valid",
)
OPTIONAL_TENSORS = ("goal/mask_binary",)
FEATURE_DTYPES = ("F16", "BF16")


class CacheError(ValueError):
    """The index or an episode file breaks the cache contract. Names the file and the field."""


@dataclass(frozen=True)
class EpisodeEntry:
    """One `episodes[]` entry of index.json."""

    episode_id: str
    path: str  # relative to the index's folder
    frames: int
    bytes: int
    digest: str  # XXH3-128 of the file, 32 lowercase hex characters


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_grid(value: Any) -> bool:
    return (isinstance(value, list) and len(value) == 2
            and all(_is_int(v) and v > 0 for v in value))


def xxh3_128_file_hexdigest(path: str) -> str:
    """XXH3-128 of a file as 32 hex characters (canonical, big-endian: matches the C++ HashFile).

    Needs the `xxhash` Python module; raises CacheError saying so when it is not importable.
    """
    try:
        import xxhash  # type: ignore[import-not-found]
    except ImportError:
        raise CacheError(
            "digest verification needs the 'xxhash' Python module (XXH3-128), which is not "
            "importable by this interpreter; install python3-xxhash or verify without digests"
        ) from None
    hasher = xxhash.xxh3_128()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


def xxhash_available() -> bool:
    """Whether `xxh3_128_file_hexdigest` can run (the `xxhash` module is importable)."""
    return importlib.util.find_spec("xxhash") is not None


class CacheIndex:
    """`index.json` of a training cache, validated against schema `giftprep.cache_index` v1.

    Raises CacheError (naming the index file and the field) for an unreadable or structurally
    invalid index. Consistency that does not stop reading (totals, order, duplicate ids) is
    reported by `consistency_problems()` instead, so a verifier can list it with the rest.
    """

    def __init__(self, index_json_path: str | os.PathLike[str]) -> None:
        self.path: str = os.fspath(index_json_path)
        self.root: str = os.path.dirname(os.path.abspath(self.path))
        try:
            with open(self.path, "rb") as f:
                doc = json.loads(f.read().decode("utf-8"))
        except OSError as e:
            raise CacheError(f"{self.path}: cannot read the index: {e.strerror or e}") from None
        except (UnicodeDecodeError, ValueError) as e:
            raise CacheError(f"{self.path}: index is not JSON: {e}") from None
        if not isinstance(doc, dict):
            raise CacheError(f"{self.path}: index is not a JSON object")
        self.document: dict[str, Any] = doc

        if doc.get("schema") != INDEX_SCHEMA:
            raise CacheError(f"{self.path}: 'schema' is {doc.get('schema')!r}, "
                             f"expected {INDEX_SCHEMA!r}")
        if doc.get("schema_version") != SCHEMA_VERSION or not _is_int(doc.get("schema_version")):
            raise CacheError(f"{self.path}: 'schema_version' is {doc.get('schema_version')!r}, "
                             f"this reader understands {SCHEMA_VERSION}")

        episodes = self._field("episodes", lambda v: isinstance(v, list), "a list")
        self.episodes: list[EpisodeEntry] = [self._entry(i, e) for i, e in enumerate(episodes)]
        totals = self._field("totals", lambda v: isinstance(v, dict) and all(
            _is_int(v.get(k)) for k in ("episodes", "frames", "bytes")),
            "an object with integer episodes, frames, bytes")
        self.totals: dict[str, int] = {k: totals[k] for k in ("episodes", "frames", "bytes")}

        # The dataset's shape. The pipeline takes it from the first good episode, so an index
        # with no episodes (all failed or filtered out) has none of these keys.
        need = bool(self.episodes)
        self.views: list[str] = list(self._field(
            "views", lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v),
            "a list of view names", need, []))
        self.teacher_id: str = self._field("teacher_id", lambda v: isinstance(v, str),
                                           "a string", need, "")
        self.geometry_grid: tuple[int, int] = tuple(self._field(  # type: ignore[assignment]
            "geometry_grid", _is_grid, "[h, w] of positive integers", need, [0, 0]))
        self.goal_grid: tuple[int, int] = tuple(self._field(  # type: ignore[assignment]
            "goal_grid", _is_grid, "[hm, wm] of positive integers", need, [0, 0]))
        self.dim: int = self._field("dim", lambda v: _is_int(v) and v > 0, "a positive integer",
                                    need, 0)
        self.slots: int = self._field("slots", lambda v: _is_int(v) and v >= 0,
                                      "a non-negative integer", need, 0)

        failed = doc.get("failed", [])
        if not isinstance(failed, list):
            raise CacheError(f"{self.path}: 'failed' is not a list")
        self.failed: list[dict[str, Any]] = failed
        skipped = doc.get("skipped", [])
        if not isinstance(skipped, list):
            raise CacheError(f"{self.path}: 'skipped' is not a list")
        #: Episodes the pipeline left out on purpose (success / no-op filters), by id.
        self.skipped: list[Any] = skipped
        self._by_id: dict[str, int] = {}
        for i, entry in enumerate(self.episodes):
            self._by_id.setdefault(entry.episode_id, i)

    def _field(self, name: str, ok: Any, expected: str, required: bool = True,
               default: Any = None) -> Any:
        if name not in self.document:
            if not required:
                return default
            raise CacheError(f"{self.path}: missing {name!r}")
        value = self.document[name]
        if not ok(value):
            raise CacheError(f"{self.path}: {name!r} is {json.dumps(value)[:200]}, "
                             f"expected {expected}")
        return value

    def _entry(self, i: int, e: Any) -> EpisodeEntry:
        where = f"{self.path}: episodes[{i}]"
        if not isinstance(e, dict):
            raise CacheError(f"{where} is not an object")
        for key, ok, expected in (
                ("episode_id", lambda v: isinstance(v, str) and v != "", "a non-empty string"),
                ("path", lambda v: isinstance(v, str) and v != "", "a non-empty string"),
                ("frames", lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
                ("bytes", lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
                ("digest", lambda v: isinstance(v, str), "a string")):
            if key not in e:
                raise CacheError(f"{where}: missing {key!r}")
            if not ok(e[key]):
                raise CacheError(f"{where} ({e.get('episode_id')!r}): {key!r} is "
                                 f"{json.dumps(e[key])[:200]}, expected {expected}")
        return EpisodeEntry(e["episode_id"], e["path"], e["frames"], e["bytes"], e["digest"])

    # ------------------------------------------------------------------------------ access
    def statistics(self) -> dict[str, Any]:
        """The dataset's totals and shape as the index states them: episodes, frames, bytes,
        views, teacher_id, geometry_grid, goal_grid, dim (D), slots (K), failed and skipped
        episode counts."""
        return {**self.totals,
                "views": list(self.views),
                "teacher_id": self.teacher_id,
                "geometry_grid": tuple(self.geometry_grid),
                "goal_grid": tuple(self.goal_grid),
                "dim": self.dim,
                "slots": self.slots,
                "failed": len(self.failed),
                "skipped": len(self.skipped)}

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[EpisodeEntry]:
        return iter(self.episodes)

    @property
    def total_frames(self) -> int:
        """Frames over the listed episodes (what a per-frame dataset iterates)."""
        return sum(e.frames for e in self.episodes)

    def entry(self, i_or_id: int | str) -> EpisodeEntry:
        """The entry at position `i` (index order) or with episode id `i_or_id`."""
        if isinstance(i_or_id, str):
            if i_or_id not in self._by_id:
                raise KeyError(f"{self.path}: no episode {i_or_id!r} in the index")
            return self.episodes[self._by_id[i_or_id]]
        if not _is_int(i_or_id):
            raise TypeError(f"episode must be an int position or a str id, got {i_or_id!r}")
        if not -len(self.episodes) <= i_or_id < len(self.episodes):
            raise IndexError(f"{self.path}: episode {i_or_id} out of range "
                             f"({len(self.episodes)} episodes)")
        return self.episodes[i_or_id]

    def file_path(self, entry: EpisodeEntry) -> str:
        """Absolute path of an entry's file; CacheError if `path` leaves the cache folder."""
        rel = entry.path
        norm = os.path.normpath(rel)
        if os.path.isabs(rel) or norm == ".." or norm.startswith(".." + os.sep):
            raise CacheError(f"{self.path}: episode {entry.episode_id!r}: path {rel!r} is not "
                             "relative to the index's folder")
        return os.path.join(self.root, norm)

    def open(self, i_or_id: int | str, verify_digest: bool = False) -> "EpisodeFile":
        """Opens and checks an episode's file (see EpisodeFile)."""
        entry = self.entry(i_or_id)
        return EpisodeFile(self.file_path(entry), entry, self, verify_digest=verify_digest)

    def consistency_problems(self) -> list[str]:
        """Index-level contract breaches that do not prevent reading, one message each."""
        problems: list[str] = []
        ids = [e.episode_id for e in self.episodes]
        seen: set[str] = set()
        for episode_id in ids:
            if episode_id in seen:
                problems.append(f"{self.path}: episode {episode_id!r} is listed twice")
            seen.add(episode_id)
        if ids != sorted(ids):
            problems.append(f"{self.path}: episodes are not sorted by id")
        actual = {"episodes": len(self.episodes), "frames": self.total_frames,
                  "bytes": sum(e.bytes for e in self.episodes)}
        for key, value in actual.items():
            if self.totals[key] != value:
                problems.append(f"{self.path}: totals.{key} is {self.totals[key]}, "
                                f"the episodes add up to {value}")
        for entry in self.episodes:
            try:
                self.file_path(entry)
            except CacheError as e:
                problems.append(str(e))
        return problems

    def __repr__(self) -> str:
        return (f"CacheIndex({self.path!r}, episodes={len(self.episodes)}, "
                f"frames={self.total_frames})")


class EpisodeFile:
    """One episode's cache file, checked against its index entry when opened.

    Checks (CacheError naming the file, and the tensor or metadata key): file size equals the
    entry's `bytes`; the safetensors header is valid; metadata `schema`, `schema_version`,
    `episode_id`, `frames`, `views`, `teacher_id`, grids and `geometry_dtype` agree with the index
    and the entry; every required tensor is present with the dtype and shape
    [T, V, hm, wm] / [T, K, 20] / [T, V, h, w, D] ... that T = frames, V = len(views), K = slots,
    D = dim give. With `verify_digest`, the file's XXH3-128 must equal the entry's digest.

    `ep[name]` is the raw read-only memmap (BF16 features as uint16 bits);
    `ep.features(frames)` gives geometry features as float16 (a memmap slice) or, for BF16
    files, converts just the selected frames to float32.
    """

    def __init__(self, path: str, entry: EpisodeEntry, index: CacheIndex,
                 verify_digest: bool = False) -> None:
        self.path = path
        self.entry = entry
        self.episode_id = entry.episode_id
        self.frames = entry.frames
        try:
            size = os.stat(path).st_size
        except OSError as e:
            raise CacheError(f"{path}: episode {entry.episode_id!r}: cannot open: "
                             f"{e.strerror or e}") from None
        if size != entry.bytes:
            raise CacheError(f"{path}: file is {size} bytes, the index says {entry.bytes} "
                             "(stale index or truncated file)")
        try:
            self.file = SafetensorsFile(path)
        except SafetensorsError as e:
            raise CacheError(str(e)) from None
        except OSError as e:
            raise CacheError(f"{path}: cannot open: {e.strerror or e}") from None
        if self.file.file_size != entry.bytes:  # replaced between stat and open
            raise CacheError(f"{path}: file is {self.file.file_size} bytes, the index says "
                             f"{entry.bytes}")
        self.metadata = self.file.metadata
        self._check_metadata(index)
        self.geometry_dtype: str = self.metadata["geometry_dtype"]
        #: View names, primary first (the order of the V axis).
        self.views: list[str] = list(self._meta_json("views"))
        details = self._meta_json("metadata")
        if not isinstance(details, dict) or not isinstance(details.get("instruction", ""), str):
            raise CacheError(f"{path}: __metadata__ 'metadata' is not an object with a string "
                             "'instruction'")
        #: The episode's language instruction ("" when the source has none).
        self.instruction: str = details.get("instruction", "")
        self._check_tensors(index)
        if verify_digest:
            digest = xxh3_128_file_hexdigest(path)
            if digest != entry.digest.lower():
                raise CacheError(f"{path}: XXH3-128 is {digest}, the index says {entry.digest}")

    # ----------------------------------------------------------------------------- checks
    def _meta(self, key: str) -> str:
        if key not in self.metadata:
            raise CacheError(f"{self.path}: __metadata__ has no {key!r}")
        return self.metadata[key]

    def _meta_json(self, key: str) -> Any:
        text = self._meta(key)
        try:
            return json.loads(text)
        except ValueError:
            raise CacheError(f"{self.path}: __metadata__ {key!r} is not JSON: {text[:200]!r}") \
                from None

    def _check_metadata(self, index: CacheIndex) -> None:
        if self._meta("schema") != EPISODE_SCHEMA:
            raise CacheError(f"{self.path}: __metadata__ 'schema' is {self._meta('schema')!r}, "
                             f"expected {EPISODE_SCHEMA!r}")
        if self._meta("schema_version") != str(SCHEMA_VERSION):
            raise CacheError(f"{self.path}: __metadata__ 'schema_version' is "
                             f"{self._meta('schema_version')!r}, this reader understands "
                             f"{SCHEMA_VERSION!r}")
        if self._meta("episode_id") != self.entry.episode_id:
            raise CacheError(f"{self.path}: __metadata__ 'episode_id' is "
                             f"{self._meta('episode_id')!r}, the index lists "
                             f"{self.entry.episode_id!r}")
        frames = self._meta("frames")
        if not frames.isdigit() or int(frames) != self.entry.frames:
            raise CacheError(f"{self.path}: __metadata__ 'frames' is {frames!r}, the index says "
                             f"{self.entry.frames}")
        views = self._meta_json("views")
        if views != index.views:
            raise CacheError(f"{self.path}: __metadata__ 'views' is {views}, the index's views "
                             f"are {index.views}")
        if self._meta("teacher_id") != index.teacher_id:
            raise CacheError(f"{self.path}: __metadata__ 'teacher_id' is "
                             f"{self._meta('teacher_id')!r}, the index's is {index.teacher_id!r}")
        for key, expected in (("geometry_grid", index.geometry_grid),
                              ("goal_grid", index.goal_grid)):
            grid = self._meta_json(key)
            if not _is_grid(grid) or tuple(grid) != tuple(expected):
                raise CacheError(f"{self.path}: __metadata__ {key!r} is {grid}, the index's is "
                                 f"{list(expected)}")
        if self._meta("geometry_dtype") not in FEATURE_DTYPES:
            raise CacheError(f"{self.path}: __metadata__ 'geometry_dtype' is "
                             f"{self._meta('geometry_dtype')!r}, expected one of "
                             f"{list(FEATURE_DTYPES)}")

    def _check_tensors(self, index: CacheIndex) -> None:
        t, v, k, d = self.entry.frames, len(index.views), index.slots, index.dim
        h, w = index.geometry_grid
        hm, wm = index.goal_grid
        expected: dict[str, tuple[tuple[str, ...], tuple[int, ...], str]] = {
            "frame_index": (("I64",), (t,), "[T]"),
            "goal/mask": (("U8",), (t, v, hm, wm), "[T,V,hm,wm]"),
            "goal/mask_binary": (("U8",), (t, v, hm, wm), "[T,V,hm,wm]"),
            "affordance/tokens": (("F32",), (t, k, TOKEN_WIDTH), "[T,K,20]"),
            "affordance/valid": (("U8",), (t, k), "[T,K]"),
            "geometry/features": ((self.geometry_dtype,), (t, v, h, w, d), "[T,V,h,w,D]"),
            "geometry/valid": (("U8",), (t, v, h, w), "[T,V,h,w]"),
        }
        dims = f"T={t}, V={v}, K={k}, h,w={h},{w}, hm,wm={hm},{wm}, D={d}"
        for name, (dtypes, shape, symbolic) in expected.items():
            if name not in self.file:
                if name in OPTIONAL_TENSORS:
                    continue
                raise CacheError(f"{self.path}: tensor {name!r} is missing "
                                 f"(has {self.file.keys()})")
            info = self.file.info(name)
            if info.dtype not in dtypes:
                why = " (metadata geometry_dtype)" if name == "geometry/features" else ""
                raise CacheError(f"{self.path}: tensor {name!r} has dtype {info.dtype}, "
                                 f"expected {' or '.join(dtypes)}{why}")
            if info.shape != shape:
                raise CacheError(f"{self.path}: tensor {name!r} has shape {list(info.shape)}, "
                                 f"expected {symbolic} = {list(shape)} ({dims})")

    # ------------------------------------------------------------------------------ access
    def keys(self) -> list[str]:
        return self.file.keys()

    def __contains__(self, name: object) -> bool:
        return name in self.file

    def info(self, name: str) -> TensorInfo:
        return self.file.info(name)

    def __getitem__(self, name: str) -> np.memmap:
        """The raw read-only memmap (no copy); BF16 geometry features are uint16 bits."""
        return self.file[name]

    def features(self, frames: int | slice = slice(None)) -> np.ndarray:
        """Geometry features [.., V, h, w, D] of the selected frames.

        F16 files: a float16 memmap slice (no copy). BF16 files: only the selected frames are
        converted, to float32 (numpy has no bfloat16), so a frame costs one frame of memory.
        """
        raw = self.file["geometry/features"]
        if frames != slice(None):
            raw = raw[frames]
        if self.geometry_dtype == "BF16":
            return bf16_to_float32(raw)
        return raw

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> "EpisodeFile":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"EpisodeFile({self.path!r}, frames={self.frames})"
