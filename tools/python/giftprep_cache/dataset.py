"""A PyTorch `Dataset` over a training cache: one item per (episode, frame) in index order.

The only module of the package that imports torch, so the numpy reader works without it.

Worker safety: `__init__` reads index.json and keeps plain data only (paths, entries, frame
offsets). Episode files are opened lazily, in the process that reads them, and kept in a small
per-process cache; the cache is dropped when the object is pickled (DataLoader workers with the
spawn start method) and ignored after a fork (workers with fork), so no mapping or file handle
is ever shared between processes.
"""

from __future__ import annotations

import bisect
import fnmatch
import os
from collections import OrderedDict
from typing import Any, Callable, Iterable

import numpy as np
import torch
from torch.utils.data import Dataset

from .cache import OPTIONAL_TENSORS, REQUIRED_TENSORS, CacheError, CacheIndex, EpisodeEntry, \
    EpisodeFile

__all__ = ["GiftCacheDataset", "TENSOR_KEYS"]


def _select(index: CacheIndex, patterns: Iterable[str] | None) -> list[EpisodeEntry]:
    """The index's entries whose ids match one of `patterns` (ids or fnmatch globs), in index
    order; all of them when `patterns` is None."""
    if patterns is None:
        return list(index.episodes)
    if isinstance(patterns, str):
        raise TypeError("episodes: expected a list of episode ids or globs, got one string")
    patterns = list(patterns)
    if any(not isinstance(p, str) for p in patterns):
        raise TypeError("episodes: expected a list of episode ids or globs")
    for p in patterns:
        if not any(fnmatch.fnmatchcase(e.episode_id, p) for e in index.episodes):
            raise ValueError(f"episodes: {p!r} matches no episode of {index.path}")
    return [e for e in index.episodes if any(fnmatch.fnmatchcase(e.episode_id, p)
                                             for p in patterns)]

#: The per-frame tensors an item can hold (the cache's tensor names).
TENSOR_KEYS: tuple[str, ...] = REQUIRED_TENSORS + OPTIONAL_TENSORS


class GiftCacheDataset(Dataset):
    """Frames of a cache as dicts of torch tensors.

    Item `i` is frame `f` of episode `e`, counting frames through the episodes in index order.
    Keys (tensor names of the cache; `keys` selects a subset, default all present):

    * `goal/mask` uint8 [V, hm, wm] (and `goal/mask_binary` when the cache has it)
    * `affordance/tokens` float32 [K, 20], `affordance/valid` uint8 [K]
    * `geometry/features` [V, h, w, D]: torch.float16, or torch.bfloat16 for BF16 caches
    * `geometry/valid` uint8 [V, h, w]
    * `frame_index` int64 scalar (source row)
    * always `episode_id` (str), `frame` (int, position within the episode), `instruction`
      (str, the episode's language instruction) and `views` (list of view names, the order of
      the V axis)

    `episodes` selects a subset: episode ids or globs (`fnmatch`, e.g. "lift/*"), in index
    order; a pattern that matches no episode is a ValueError naming it.

    Tensors are copies of the frame (not views of the mapping), so they are writable and
    survive collation and transfer between processes. `transform`, when given, is applied to
    the item dict and its result returned.
    """

    def __init__(self, index_path: str | os.PathLike[str], keys: Iterable[str] | None = None,
                 transform: Callable[[dict[str, Any]], Any] | None = None,
                 max_open_files: int = 16, episodes: Iterable[str] | None = None) -> None:
        index = CacheIndex(index_path)
        self.index_path: str = index.path
        self.entries: list[EpisodeEntry] = _select(index, episodes)
        self.paths: list[str] = [index.file_path(e) for e in self.entries]
        # starts[i] = global position of episode i's first frame.
        self.starts: list[int] = []
        total = 0
        for entry in self.entries:
            self.starts.append(total)
            total += entry.frames
        self._length = total
        if keys is None:
            self.keys: tuple[str, ...] | None = None
        else:
            self.keys = tuple(keys)
            unknown = [k for k in self.keys if k not in TENSOR_KEYS]
            if unknown:
                raise ValueError(f"unknown item key(s) {unknown}; the cache has {TENSOR_KEYS}")
        self.transform = transform
        self.max_open_files = max(1, max_open_files)
        self.index: CacheIndex = index  # plain data (no mapping): cheap and safe to pickle
        self._open: OrderedDict[int, EpisodeFile] = OrderedDict()
        self._owner_pid = os.getpid()

    def __len__(self) -> int:
        return self._length

    def statistics(self) -> dict[str, Any]:
        """The index's totals and shape (`CacheIndex.statistics`), with `selected_episodes` and
        `selected_frames` for the subset this dataset reads."""
        return {**self.index.statistics(),
                "selected_episodes": len(self.entries),
                "selected_frames": self._length}

    def locate(self, i: int) -> tuple[int, int]:
        """(episode position, frame within it) of global item `i`."""
        if i < 0:
            i += self._length
        if not 0 <= i < self._length:
            raise IndexError(f"frame {i} out of range ({self._length} frames)")
        episode = bisect.bisect_right(self.starts, i) - 1
        # Episodes with zero frames share a start with the next one; bisect_right skips them.
        return episode, i - self.starts[episode]

    def episode(self, position: int) -> EpisodeFile:
        """The (lazily opened, per-process cached) checked file of episode `position`."""
        if os.getpid() != self._owner_pid:  # forked worker: never reuse the parent's mappings
            self._open = OrderedDict()
            self._owner_pid = os.getpid()
        ep = self._open.get(position)
        if ep is not None:
            self._open.move_to_end(position)
            return ep
        ep = EpisodeFile(self.paths[position], self.entries[position], self.index)
        self._open[position] = ep
        while len(self._open) > self.max_open_files:
            _, old = self._open.popitem(last=False)
            old.close()
        return ep

    def __getitem__(self, i: int) -> Any:
        position, frame = self.locate(int(i))
        ep = self.episode(position)
        names = self.keys if self.keys is not None else [k for k in TENSOR_KEYS if k in ep]
        item: dict[str, Any] = {}
        for name in names:
            if name not in ep:
                raise CacheError(f"{ep.path}: tensor {name!r} was requested but the file has "
                                 f"none (has {ep.keys()})")
            item[name] = self._frame_tensor(ep, name, frame)
        item["episode_id"] = ep.episode_id
        item["frame"] = frame
        item["instruction"] = ep.instruction
        item["views"] = list(ep.views)
        return self.transform(item) if self.transform is not None else item

    @staticmethod
    def _frame_tensor(ep: EpisodeFile, name: str, frame: int) -> torch.Tensor:
        data = np.array(ep[name][frame])  # copy one frame out of the mapping
        if name == "geometry/features" and ep.geometry_dtype == "BF16":
            # torch cannot take uint16 from numpy; int16 has the same bits, then reinterpret.
            return torch.from_numpy(data.view(np.int16)).view(torch.bfloat16)
        if data.dtype.byteorder == ">":  # big-endian host: torch wants native order
            data = data.astype(data.dtype.newbyteorder("="))
        return torch.from_numpy(data)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_open"] = OrderedDict()  # mappings stay in the process that made them
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._owner_pid = os.getpid()

    def __repr__(self) -> str:
        return (f"GiftCacheDataset({self.index_path!r}, episodes={len(self.entries)}, "
                f"frames={self._length})")
