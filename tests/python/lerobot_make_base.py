#!/usr/bin/env python3
"""Build an "existing" LeRobot v3.0 dataset with LeRobot's own writing API.

Usage: lerobot_make_base.py SOURCE_DATASET OUT_ROOT

tests/python/test_lerobot_export.py calls this to make a base dataset, written
by LeRobot itself (LeRobotDataset.create / add_frame / save_episode /
finalize), that `giftprep export lerobot --into` then augments.

SOURCE_DATASET is a LeRobot v3.0 folder exported by giftprep; it is read with
pyarrow only (meta/info.json, meta/tasks.parquet, data/chunk-*/file-*.parquet).
OUT_ROOT must not exist. The new dataset holds, per SOURCE episode in order,
every frame with only `action` and `observation.state` (float32, shapes from
SOURCE) and the episode's task string; fps from SOURCE, repo_id
"giftprep/base", robot_type "panda", no videos or images.
Prints "base: N episodes, M frames"; any failure exits non-zero.
"""
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

KEYS = ("action", "observation.state")


def main(source: Path, out_root: Path) -> None:
    if out_root.exists():
        raise SystemExit(f"error: {out_root} already exists")
    info = json.loads((source / "meta" / "info.json").read_text())
    tasks = pq.read_table(source / "meta" / "tasks.parquet").to_pydict()
    task_of = dict(zip(tasks["task_index"], tasks["task"]))
    files = sorted((source / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise SystemExit(f"error: no data files under {source / 'data'}")
    cols = ["episode_index", "frame_index", "task_index", *KEYS]
    table = pa.concat_tables([pq.read_table(f, columns=cols) for f in files])
    table = table.sort_by([("episode_index", "ascending"), ("frame_index", "ascending")])
    data = {k: table.column(k).to_numpy() for k in cols[:3]}
    vals = {k: np.asarray(table.column(k).to_pylist(), dtype=np.float32) for k in KEYS}

    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # slow import

    features = {
        k: {"dtype": "float32", "shape": tuple(info["features"][k]["shape"]),
            "names": info["features"][k].get("names")}
        for k in KEYS
    }
    ds = LeRobotDataset.create(
        repo_id="giftprep/base", fps=int(info["fps"]), features=features,
        root=out_root, robot_type="panda", use_videos=False,
        image_writer_processes=0, image_writer_threads=0, batch_encoding_size=1,
    )
    try:
        episodes = 0
        for i in range(len(table)):
            frame = {k: vals[k][i].reshape(features[k]["shape"]) for k in KEYS}
            frame["task"] = task_of[int(data["task_index"][i])]
            ds.add_frame(frame)
            if i + 1 == len(table) or data["episode_index"][i + 1] != data["episode_index"][i]:
                ds.save_episode()
                episodes += 1
    finally:
        ds.finalize()  # closes the parquet writers; without it the files lack footers
    print(f"base: {episodes} episodes, {len(table)} frames")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.split("\n\n")[1])
    main(Path(sys.argv[1]), Path(sys.argv[2]))
