"""Command line: `python3 -m giftprep_cache info INDEX` and `... verify INDEX`.

`verify` is what the C++ end-to-end test calls on a cache built by the pipeline. It prints one
JSON object to stdout and nothing else there:

    {"index": ..., "episodes": N, "frames": N, "bytes": N, "failed": N, "skipped": N,
     "digests_checked": bool, "dataset_checked": bool, "notes": [...], "problems": [...]}

Exit status: 0 when `problems` is empty, 1 when not, 2 when the index itself cannot be read
(the JSON is still printed, with the reason as the only problem).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Sequence

import numpy as np

from .cache import (CacheError, CacheIndex, EpisodeFile, xxh3_128_file_hexdigest,
                    xxhash_available)

EXIT_OK, EXIT_PROBLEMS, EXIT_BAD_INDEX = 0, 1, 2

# Exponent bits all ones = infinity or NaN, checked on the raw bits so that neither format
# needs converting (and BF16, which numpy lacks, costs nothing extra).
_NONFINITE_MASK = {"F16": 0x7C00, "BF16": 0x7F80}


def _first_where(mask: np.ndarray) -> list[int]:
    return [int(i) for i in np.argwhere(mask)[0]]


def _check_binary(ep: EpisodeFile, name: str, problems: list[str]) -> None:
    if name not in ep:
        return
    data = np.asarray(ep[name])
    bad = data > 1
    if bad.any():
        at = _first_where(bad)
        problems.append(f"{ep.path}: tensor {name!r} has values outside {{0,1}} "
                        f"({int(bad.sum())} of them; first {int(data[tuple(at)])} at {at})")


def _check_episode_values(ep: EpisodeFile, problems: list[str]) -> None:
    """Value checks the header cannot make: validity flags are 0/1, floats are finite, the
    source rows increase. (`goal/mask` ≤ 255 holds by its U8 dtype.)"""
    for name in ("affordance/valid", "geometry/valid", "goal/mask_binary"):
        _check_binary(ep, name, problems)

    tokens = np.asarray(ep["affordance/tokens"])
    bad = ~np.isfinite(tokens)
    if bad.any():
        problems.append(f"{ep.path}: tensor 'affordance/tokens' has {int(bad.sum())} non-finite "
                        f"values (first at {_first_where(bad)})")

    features = ep["geometry/features"]
    mask = np.uint16(_NONFINITE_MASK[ep.geometry_dtype])
    count, first = 0, None
    for t in range(features.shape[0]):  # a frame at a time: bounded memory on big caches
        bits = features[t].view(np.uint16)
        bad = (bits & mask) == mask
        n = int(bad.sum())
        if n and first is None:
            first = [t] + _first_where(bad)
        count += n
    if count:
        problems.append(f"{ep.path}: tensor 'geometry/features' ({ep.geometry_dtype}) has "
                        f"{count} non-finite values (first at {first})")

    rows = np.asarray(ep["frame_index"])
    if rows.size and (rows[0] < 0 or np.any(np.diff(rows) <= 0)):
        problems.append(f"{ep.path}: tensor 'frame_index' is not non-negative and strictly "
                        f"increasing (starts {rows[:8].tolist()})")


def _check_dataset(index: CacheIndex, bad_episodes: set[int], problems: list[str],
                   notes: list[str]) -> bool:
    """Loads the first and last frame through GiftCacheDataset and compares with numpy."""
    try:
        import torch  # noqa: F401
    except ImportError:
        notes.append("dataset not checked: torch is not importable by this interpreter")
        return False
    from .dataset import TENSOR_KEYS, GiftCacheDataset

    try:
        ds = GiftCacheDataset(index.path)
    except Exception as e:  # noqa: BLE001 - report whatever the dataset raised
        problems.append(f"GiftCacheDataset({index.path!r}) failed: {type(e).__name__}: {e}")
        return True
    if len(ds) == 0:
        notes.append("dataset not checked: the cache has no frames")
        return False
    for i in sorted({0, len(ds) - 1}):
        position, frame = ds.locate(i)
        if position in bad_episodes:
            notes.append(f"dataset frame {i} not checked: its episode already has a problem")
            continue
        try:
            item = ds[i]
            ep = ds.episode(position)
            for name in [k for k in item if k in TENSOR_KEYS]:
                got = item[name]
                if got.dtype == torch.bfloat16:
                    got_np = got.view(torch.int16).numpy().view(np.uint16)
                else:
                    got_np = got.numpy()
                want = np.asarray(ep[name][frame])
                # Byte equality: exact, and NaN-safe for the float tensors.
                if got_np.shape != want.shape or got_np.tobytes() != want.tobytes():
                    problems.append(f"{ep.path}: dataset item {i} (frame {frame}) tensor "
                                    f"{name!r} differs from the file")
            if item["instruction"] != ep.instruction or item["views"] != ep.views:
                problems.append(f"{ep.path}: dataset item {i} has instruction "
                                f"{item['instruction']!r} and views {item['views']}, the file "
                                f"{ep.instruction!r} and {ep.views}")
            if item["episode_id"] != ep.episode_id or item["frame"] != frame:
                problems.append(f"{ep.path}: dataset item {i} is ({item['episode_id']!r}, "
                                f"{item['frame']}), expected ({ep.episode_id!r}, {frame})")
        except Exception as e:  # noqa: BLE001
            problems.append(f"dataset item {i} (episode {ds.entries[position].episode_id!r}, "
                            f"frame {frame}) failed: {type(e).__name__}: {e}")
    return True


def verify(index_path: str, digest: str = "auto") -> tuple[dict[str, Any], int]:
    """Checks a whole cache; returns (JSON summary, exit status). See the module docstring."""
    summary: dict[str, Any] = {"index": index_path, "episodes": 0, "frames": 0, "bytes": 0,
                               "failed": 0, "skipped": 0, "digests_checked": False,
                               "dataset_checked": False, "notes": [], "problems": []}
    problems: list[str] = summary["problems"]
    notes: list[str] = summary["notes"]
    try:
        index = CacheIndex(index_path)
    except CacheError as e:
        problems.append(str(e))
        return summary, EXIT_BAD_INDEX
    summary.update(episodes=len(index), frames=index.total_frames,
                   bytes=sum(e.bytes for e in index), failed=len(index.failed),
                   skipped=len(index.skipped))
    problems.extend(index.consistency_problems())

    check_digest = digest == "require" or (digest == "auto" and xxhash_available())
    if digest == "require" and not xxhash_available():
        problems.append("digests requested but the 'xxhash' Python module is not importable")
        check_digest = False
    elif digest == "auto" and not check_digest:
        notes.append("digests not checked: the 'xxhash' Python module (XXH3-128) is not "
                     "importable by this interpreter")
    summary["digests_checked"] = check_digest

    bad_episodes: set[int] = set()
    for position in range(len(index)):
        before = len(problems)
        opened = False
        try:
            with index.open(position) as ep:
                opened = True
                _check_episode_values(ep, problems)
        except CacheError as e:
            problems.append(str(e))
        # The digest apart from the checks above, so a file that differs from its record still
        # gets its values checked (every problem of a file is reported, not only the first).
        if check_digest and opened:
            entry = index.episodes[position]
            path = index.file_path(entry)
            try:
                actual = xxh3_128_file_hexdigest(path)
            except (CacheError, OSError) as e:
                problems.append(f"{path}: {e}")
            else:
                if actual != entry.digest:
                    problems.append(f"{path}: XXH3-128 is {actual}, the index says {entry.digest}")
        if len(problems) != before:
            bad_episodes.add(position)

    summary["dataset_checked"] = _check_dataset(index, bad_episodes, problems, notes)
    return summary, EXIT_PROBLEMS if problems else EXIT_OK


def info(index_path: str, as_json: bool, list_episodes: bool) -> int:
    """Prints a summary of the index (no episode file is opened)."""
    try:
        index = CacheIndex(index_path)
    except CacheError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INDEX
    doc = {"index": index.path, "views": index.views, "teacher_id": index.teacher_id,
           "geometry_grid": list(index.geometry_grid), "goal_grid": list(index.goal_grid),
           "dim": index.dim, "slots": index.slots, "totals": index.totals,
           "episodes": len(index), "frames": index.total_frames, "failed": index.failed,
           "skipped": index.skipped}
    if as_json:
        if list_episodes:
            doc["episode_list"] = [e.__dict__ for e in index]
        print(json.dumps(doc, indent=2))
        return EXIT_OK
    h, w = index.geometry_grid
    hm, wm = index.goal_grid
    total_bytes = sum(e.bytes for e in index)
    print(f"index:     {index.path}")
    print(f"teacher:   {index.teacher_id}")
    print(f"views:     {', '.join(index.views)}")
    print(f"grids:     geometry {h}x{w} (dim {index.dim}), goal {hm}x{wm}, {index.slots} slots")
    print(f"episodes:  {len(index)}, frames {index.total_frames}, "
          f"{total_bytes} bytes ({total_bytes / 2**20:.1f} MiB)")
    print(f"skipped:   {len(index.skipped)}")
    print(f"failed:    {len(index.failed)}")
    for f in index.failed:
        print(f"  {f.get('episode_id')}: {f.get('error')}")
    if list_episodes:
        for e in index:
            print(f"  {e.episode_id}  frames={e.frames}  bytes={e.bytes}  {e.path}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m giftprep_cache",
                                     description="Inspect and verify a giftprep training cache.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="summary of index.json")
    p_info.add_argument("index")
    p_info.add_argument("--json", action="store_true", help="print JSON instead of text")
    p_info.add_argument("--episodes", action="store_true", help="list every episode")
    p_verify = sub.add_parser("verify", help="check every episode file; JSON summary on stdout")
    p_verify.add_argument("index")
    group = p_verify.add_mutually_exclusive_group()
    group.add_argument("--digest", dest="digest", action="store_const", const="require",
                       default="auto", help="require digest checks (default: when xxhash is "
                       "importable)")
    group.add_argument("--no-digest", dest="digest", action="store_const", const="skip",
                       help="skip digest checks")
    args = parser.parse_args(argv)
    if args.command == "info":
        return info(args.index, args.json, args.episodes)
    summary, code = verify(args.index, args.digest)
    print(json.dumps(summary, indent=2))
    return code


if __name__ == "__main__":
    sys.exit(main())
