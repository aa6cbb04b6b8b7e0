"""A strict, numpy-only safetensors reader that memory-maps tensors.

Written from the safetensors specification rather than on top of the
`safetensors` package, so that the training side needs nothing beyond numpy and so that
every malformed file is rejected with a message naming the file and the tensor or field
at fault. The rules checked are the ones the C++ writer (pipeline/tensor_file.cc) promises:

* the first 8 bytes are the header length N as an unsigned 64-bit little-endian integer;
* the next N bytes are a UTF-8 JSON object (possibly padded with trailing spaces);
* `__metadata__`, when present, maps strings to strings;
* every other key is a tensor with exactly `dtype`, `shape` and `data_offsets`, where the
  offsets are relative to the data buffer that starts at byte 8 + N, and
  `end - begin == prod(shape) * itemsize(dtype)`;
* the tensors tile the data buffer: contiguous from 0, no holes, no overlaps, and the file
  ends exactly where the last tensor ends (file size == 8 + N + data end).

Tensors come back as read-only `numpy.memmap` views of one mapping of the file, so opening a
file costs one header parse and reading a frame touches only that frame's pages. numpy has no
bfloat16, so BF16 tensors are exposed as their raw uint16 bits; `bf16_to_float32` widens them.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

__all__ = [
    "DTYPES",
    "SafetensorsError",
    "SafetensorsFile",
    "TensorInfo",
    "bf16_to_float32",
]

#: safetensors dtype name -> the numpy dtype its bytes are viewed as (little-endian, as stored).
#: BF16 maps to uint16 (the raw bits): see `bf16_to_float32`.
DTYPES: dict[str, np.dtype] = {
    "BOOL": np.dtype(np.bool_),
    "U8": np.dtype("u1"),
    "I8": np.dtype("i1"),
    "U16": np.dtype("<u2"),
    "I16": np.dtype("<i2"),
    "U32": np.dtype("<u4"),
    "I32": np.dtype("<i4"),
    "U64": np.dtype("<u8"),
    "I64": np.dtype("<i8"),
    "F16": np.dtype("<f2"),
    "BF16": np.dtype("<u2"),
    "F32": np.dtype("<f4"),
    "F64": np.dtype("<f8"),
}

METADATA_KEY = "__metadata__"
# The reference implementation refuses headers above 100 MB; a larger length is corruption.
MAX_HEADER_BYTES = 100_000_000
_ENTRY_FIELDS = ("dtype", "shape", "data_offsets")


class SafetensorsError(ValueError):
    """A file is not a valid safetensors file. The message starts with the file's path."""


@dataclass(frozen=True)
class TensorInfo:
    """Where one tensor lives, as declared in the header (already validated)."""

    name: str
    dtype: str  # the safetensors name, e.g. "F16"
    shape: tuple[int, ...]
    data_offsets: tuple[int, int]  # [begin, end) relative to the data buffer
    file_offset: int  # absolute byte offset of the first element: 8 + N + begin

    @property
    def nbytes(self) -> int:
        return self.data_offsets[1] - self.data_offsets[0]

    @property
    def numpy_dtype(self) -> np.dtype:
        """The dtype `SafetensorsFile[name]` has (uint16 for BF16)."""
        return DTYPES[self.dtype]


def bf16_to_float32(a: np.ndarray) -> np.ndarray:
    """Widens bfloat16 bits (uint16, as returned for BF16 tensors) to float32 exactly.

    bfloat16 is the high half of an IEEE float32, so shifting the bits into the upper 16 bits
    of a uint32 and reinterpreting gives the same value (NaN and infinities included).
    Returns a new array (never a memmap).
    """
    bits = np.asarray(a)
    if bits.dtype != np.uint16:
        raise TypeError(f"bf16_to_float32 expects the uint16 bits of a BF16 tensor, got {bits.dtype}")
    return (bits.astype(np.uint32) << np.uint32(16)).view(np.float32)


def _is_uint(value: Any) -> bool:
    # JSON true/false arrive as bool, which is an int subclass: not a size.
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


class _DuplicateKey(Exception):
    pass


def _pairs_no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # json keeps the last of duplicate keys, which would silently hide a conflicting entry.
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


class SafetensorsFile:
    """A safetensors file mapped read-only, with the whole header validated at open.

    `sf[name]` is a read-only `np.memmap` of the tensor (dtype per `DTYPES`, row-major shape);
    `sf.metadata` is the `__metadata__` map; `sf.info(name)` is its `TensorInfo`.
    Arrays handed out keep the mapping alive after `close()`. Files are replaced by rename,
    which leaves an open mapping on the old inode, so an open file never changes under a reader.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path: str = os.fspath(path)
        self._infos: dict[str, TensorInfo] = {}
        self.metadata: dict[str, str] = {}
        self._base: np.memmap | None = None
        with open(self.path, "rb") as f:
            self.file_size: int = os.fstat(f.fileno()).st_size
            self.header_size: int = self._parse(f)
            if self.file_size > 0:
                # Mapping through the open file object keeps the mapping on the inode whose
                # header was just validated, even if the path is renamed over meanwhile.
                self._base = np.memmap(f, dtype=np.uint8, mode="r", shape=(self.file_size,))

    # ----------------------------------------------------------------------------- parsing
    def _error(self, message: str) -> SafetensorsError:
        return SafetensorsError(f"{self.path}: {message}")

    def _parse(self, f: Any) -> int:
        if self.file_size < 8:
            raise self._error(
                f"file is {self.file_size} bytes, shorter than the 8-byte header length")
        header_size = int.from_bytes(f.read(8), "little", signed=False)
        if header_size > MAX_HEADER_BYTES:
            raise self._error(
                f"header length {header_size} exceeds the {MAX_HEADER_BYTES}-byte limit "
                "(corrupt or not a safetensors file)")
        if header_size > self.file_size - 8:
            raise self._error(
                f"header length {header_size} is larger than the {self.file_size - 8} bytes "
                "after the length (truncated or corrupt file)")
        raw = f.read(header_size)
        if len(raw) != header_size:
            raise self._error(f"short read of the {header_size}-byte header")
        nul = raw.find(b"\0")
        if nul >= 0:
            # json would report a confusing error; a NUL means the length runs into the data.
            raise self._error(
                f"header is not JSON: it contains a NUL byte at offset {8 + nul} "
                "(corrupt header length?)")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise self._error(f"header is not UTF-8: {e}") from None
        try:
            header = json.loads(text, object_pairs_hook=_pairs_no_duplicates,
                                parse_constant=_reject_constant)
        except _DuplicateKey as e:
            raise self._error(f"header lists key {str(e)!r} twice") from None
        except ValueError as e:  # json.JSONDecodeError is a ValueError
            raise self._error(f"header is not JSON: {e}") from None
        if not isinstance(header, dict):
            raise self._error("header is not a JSON object")

        buffer_size = self.file_size - 8 - header_size
        for name, value in header.items():
            if name == METADATA_KEY:
                self._parse_metadata(value)
                continue
            info = self._parse_entry(name, value, 8 + header_size)
            if info.data_offsets[1] > buffer_size:
                raise self._error(
                    f"tensor {name!r}: data_offsets {list(info.data_offsets)} extend past the end "
                    f"of the file (data buffer is {buffer_size} bytes; truncated file?)")
            self._infos[name] = info
        self._check_tiling(header_size, buffer_size)
        # Data order (= file order) is the natural iteration order.
        self._infos = dict(sorted(self._infos.items(),
                                  key=lambda kv: (kv[1].data_offsets, kv[0])))
        return header_size

    def _parse_metadata(self, value: Any) -> None:
        if not isinstance(value, dict):
            raise self._error(f"{METADATA_KEY} is not a JSON object (got {type(value).__name__})")
        for key, item in value.items():
            if not isinstance(item, str):
                raise self._error(
                    f"{METADATA_KEY} value for {key!r} is not a string "
                    f"(got {type(item).__name__}; JSON values must be JSON-encoded strings)")
            self.metadata[key] = item

    def _parse_entry(self, name: str, value: Any, data_start: int) -> TensorInfo:
        where = f"tensor {name!r}"
        if not isinstance(value, dict):
            raise self._error(f"{where}: header entry is not a JSON object")
        for field in _ENTRY_FIELDS:
            if field not in value:
                raise self._error(f"{where}: missing {field!r}")
        extra = sorted(set(value) - set(_ENTRY_FIELDS))
        if extra:
            raise self._error(f"{where}: unknown field(s) {extra} (only {list(_ENTRY_FIELDS)})")

        dtype = value["dtype"]
        if not isinstance(dtype, str):
            raise self._error(f"{where}: 'dtype' is not a string")
        if dtype not in DTYPES:
            raise self._error(
                f"{where}: unknown or unsupported dtype {dtype!r} (supported: {sorted(DTYPES)})")

        shape = value["shape"]
        if not isinstance(shape, list) or not all(_is_uint(d) for d in shape):
            raise self._error(
                f"{where}: 'shape' {json.dumps(shape)} is not a list of non-negative integers")

        offsets = value["data_offsets"]
        if (not isinstance(offsets, list) or len(offsets) != 2
                or not all(_is_uint(o) for o in offsets) or offsets[0] > offsets[1]):
            raise self._error(
                f"{where}: 'data_offsets' {json.dumps(offsets)} is not [begin, end] "
                "with 0 <= begin <= end")
        begin, end = offsets
        need = math.prod(shape) * DTYPES[dtype].itemsize
        if end - begin != need:
            raise self._error(
                f"{where}: data_offsets [{begin},{end}] span {end - begin} bytes, shape "
                f"{shape} of {dtype} needs {need}")
        return TensorInfo(name, dtype, tuple(shape), (begin, end), data_start + begin)

    def _check_tiling(self, header_size: int, buffer_size: int) -> None:
        covered = 0
        previous: str | None = None
        for info in sorted(self._infos.values(), key=lambda i: (i.data_offsets, i.name)):
            begin, end = info.data_offsets
            if begin > covered:
                raise self._error(
                    f"hole in the data buffer: bytes [{covered},{begin}) before tensor "
                    f"{info.name!r} belong to no tensor")
            if begin < covered:
                raise self._error(
                    f"tensor {info.name!r} overlaps tensor {previous!r} at byte {begin} "
                    "of the data buffer")
            covered = end
            previous = info.name
        if covered != buffer_size:
            raise self._error(
                f"file size {self.file_size} != 8 + header {header_size} + data end {covered} "
                f"= {8 + header_size + covered}: {buffer_size - covered} trailing bytes after "
                "the last tensor "
                "(the data buffer must end at the end of the file)")

    # ------------------------------------------------------------------------------ access
    def keys(self) -> list[str]:
        """Tensor names in file (data) order; `__metadata__` is not a tensor."""
        return list(self._infos)

    def __iter__(self) -> Iterator[str]:
        return iter(self._infos)

    def __len__(self) -> int:
        return len(self._infos)

    def __contains__(self, name: object) -> bool:
        return name in self._infos

    def info(self, name: str) -> TensorInfo:
        """The tensor's dtype, shape and offsets; KeyError naming the file if absent."""
        try:
            return self._infos[name]
        except KeyError:
            raise KeyError(f"{self.path}: tensor {name!r} not found "
                           f"(has {sorted(self._infos)})") from None

    def __getitem__(self, name: str) -> np.memmap:
        """A read-only memmap of the tensor (no copy). BF16 comes back as uint16 bits."""
        info = self.info(name)
        if self._base is None:
            raise ValueError(f"{self.path}: file is closed")
        begin = info.file_offset
        raw = self._base[begin:begin + info.nbytes]
        array = raw.view(info.numpy_dtype).reshape(info.shape)
        if not isinstance(array, np.memmap):
            # numpy demotes a zero-element view to ndarray (it shares no memory); keep the type
            # uniform. There are no bytes to map, so nothing is copied either way.
            array = array.view(np.memmap)
        return array

    def close(self) -> None:
        """Drops this object's reference to the mapping (arrays handed out stay valid)."""
        self._base = None

    def __enter__(self) -> "SafetensorsFile":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        # A mapping cannot travel to another process; reopen by path there instead.
        raise TypeError(f"{self.path}: SafetensorsFile is not picklable; pass the path and "
                        "open it in the process that reads it")

    def __repr__(self) -> str:
        return f"SafetensorsFile({self.path!r}, tensors={len(self._infos)})"
