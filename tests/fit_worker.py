"""Worker for tests/test_kill_resume.py: trains the tiny teacher into a run folder.

Usage: python fit_worker.py DATA RUN EPOCHS [--resume]
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiny_configs import build_task  # noqa: E402

from useek.training.loop import FitConfig, fit  # noqa: E402


def main() -> None:
    data, run, epochs = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(1)
    fit(build_task("teacher", data), run, FitConfig(epochs=epochs, batch_size=4, lr=3e-3, seed=0, progress=False), resume="--resume" in sys.argv)


if __name__ == "__main__":
    main()
