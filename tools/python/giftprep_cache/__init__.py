"""Reader for giftprep's training cache (schemas/cache/README.md).

numpy-only: `SafetensorsFile`, `CacheIndex`, `EpisodeFile`. `GiftCacheDataset` (a torch
Dataset) is imported lazily on first use, so `import giftprep_cache` works without torch.
"""

from __future__ import annotations

from typing import Any

from .cache import (CacheError, CacheIndex, EpisodeEntry, EpisodeFile, xxh3_128_file_hexdigest)
from .safetensors_reader import (DTYPES, SafetensorsError, SafetensorsFile, TensorInfo,
                                 bf16_to_float32)

__all__ = [
    "CacheError",
    "CacheIndex",
    "DTYPES",
    "EpisodeEntry",
    "EpisodeFile",
    "GiftCacheDataset",
    "SafetensorsError",
    "SafetensorsFile",
    "TensorInfo",
    "bf16_to_float32",
    "xxh3_128_file_hexdigest",
]


def __getattr__(name: str) -> Any:
    # PEP 562: torch is imported only when the Dataset is actually asked for.
    if name == "GiftCacheDataset":
        from .dataset import GiftCacheDataset
        return GiftCacheDataset
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
