"""What the Python tests share: running a command and failing with its output, finding
robosuite's assets in a Python environment, and the IoU of two masks."""

from __future__ import annotations

import glob
import os
import pathlib
import subprocess

import numpy as np


def run(argv, expect=0, **kwargs):
    """Runs argv (paths allowed) and returns the CompletedProcess; its exit code must be expect."""
    result = subprocess.run([str(a) for a in argv], capture_output=True, text=True, **kwargs)
    if result.returncode != expect:
        raise AssertionError(f"{' '.join(map(str, argv))} exited {result.returncode}, not "
                             f"{expect}:\n{result.stdout}\n{result.stderr}")
    return result


def robosuite_assets(prefix: str | os.PathLike, made_by: str) -> pathlib.Path:
    """robosuite's models/assets folder in the Python environment at prefix (made_by says what
    puts robosuite there, for the message when it is missing)."""
    found = glob.glob(str(pathlib.Path(prefix) / "lib" / "python3*" / "site-packages" /
                          "robosuite" / "models" / "assets"))
    if len(found) != 1:
        raise AssertionError(f"robosuite's assets are not in {prefix} ({made_by}): {found}")
    return pathlib.Path(found[0])


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks; 1 when both are empty."""
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
