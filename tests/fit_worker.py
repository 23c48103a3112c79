"""Worker for tests/training/test_kill_resume.py: trains the tiny teacher into a run folder.

Usage: python fit_worker.py DATA RUN EPOCHS [--resume] [--slow]

``--slow`` sleeps 0.1 s before each training batch (nothing else changes), so that an epoch lasts
long enough for the test to kill the worker inside one.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiny_configs import build_task  # noqa: E402

from useek.training.loop import FitConfig, fit  # noqa: E402


def main() -> None:
    data, run, epochs = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(1)
    task = build_task("teacher", data)
    if "--slow" in sys.argv:
        batch = task.batch

        def slow_batch(split, indices, generator):
            if split == "train":
                time.sleep(0.1)
            return batch(split, indices, generator)

        task.batch = slow_batch
    fit(task, run, FitConfig(epochs=epochs, batch_size=4, lr=3e-3, seed=0, progress=False), resume="--resume" in sys.argv)


if __name__ == "__main__":
    main()
