"""Worker functions for the pool tests (importable by spawned workers: they share sys.path)."""

import os
import time
from pathlib import Path


def nap(state, seconds: float) -> float:
    """Hold a worker for ``seconds``."""
    time.sleep(seconds)
    return seconds


def square_or_die(state, task: tuple[int, str]) -> int:
    """``x * x``; the first worker to see ``x == 3`` (while the marker file exists) dies at once
    (os._exit, as a kill or an out-of-memory would end it)."""
    x, marker = task
    if x == 3 and Path(marker).exists():
        Path(marker).unlink()
        os._exit(17)
    return x * x
