"""pyarrow's side of the LeRobot export benchmark: the same data file, read with pyarrow and
written with pyarrow.parquet.write_table (Snappy, 65,536-row groups), without and with an fsync
(as a durable commit), REPEATS times; prints the median as giftprep-lerobot-export-bench does.

usage: python lerobot_export_bench.py DATASET [REPEATS]
"""
import os
import sys
import tempfile
import time

import pyarrow.parquet as pq

root = sys.argv[1]
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
table = pq.read_table(os.path.join(root, "data", "chunk-000", "file-000.parquet"))
out = os.path.join(tempfile.gettempdir(), f"lerobot-bench-{os.getpid()}.parquet")
for durable in (False, True):
    seconds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        pq.write_table(table, out, compression="snappy", row_group_size=65536)
        if durable:
            with open(out, "rb+") as f:
                os.fsync(f.fileno())
        seconds.append(time.perf_counter() - t0)
    size = os.path.getsize(out)
    os.remove(out)
    median = sorted(seconds)[len(seconds) // 2]
    label = "pyarrow write_table + fsync" if durable else "pyarrow write_table        "
    print(f"{label}: {table.num_rows} frames, {table.num_columns} columns, "
          f"{size / 1e6:.2f} MB: median {median * 1e3:.1f} ms over {repeats}, "
          f"{table.num_rows / median:.0f} frames/s, {size / 1e6 / median:.1f} MB/s")
