"""What the Python tests share: running a command and failing with its output."""

from __future__ import annotations

import subprocess


def run(argv, expect=0, **kwargs):
    """Runs argv (paths allowed) and returns the CompletedProcess; its exit code must be expect."""
    result = subprocess.run([str(a) for a in argv], capture_output=True, text=True, **kwargs)
    if result.returncode != expect:
        raise AssertionError(f"{' '.join(map(str, argv))} exited {result.returncode}, not "
                             f"{expect}:\n{result.stdout}\n{result.stderr}")
    return result
