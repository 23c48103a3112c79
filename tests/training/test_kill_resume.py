"""A training run killed with SIGKILL mid-epoch leaves only whole files behind, resumes, and ends
where an uninterrupted run with the same seed ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from useek.training.checkpoints import load_state
from useek.training.loop import completed_epochs

HERE = Path(__file__).resolve().parents[1]  # tests/: the worker scripts
EPOCHS = 4


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    from tiny_configs import N_POINTS

    root = tmp_path_factory.mktemp("kill_data")
    generate_dataset("airplane", 30, root, seed=5, n_points=N_POINTS, workers=1, progress=False)
    return root


def _worker(data: Path, run: Path, resume: bool = False, slow: bool = False) -> subprocess.Popen:
    cmd = [sys.executable, str(HERE / "fit_worker.py"), str(data), str(run), str(EPOCHS)] + (["--resume"] if resume else []) + (["--slow"] if slow else [])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _final_val_loss(run: Path) -> list[float]:
    lines = (run / "log.csv").read_text().strip().splitlines()
    col = lines[0].split(",").index("val_loss")
    return [float(line.split(",")[col]) for line in lines[1:]]


@pytest.mark.slow
def test_sigkill_mid_epoch_then_resume_matches_uninterrupted(tiny_data, tmp_path):
    clean = tmp_path / "clean"
    proc = _worker(tiny_data, clean)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()

    killed = tmp_path / "killed"
    proc = _worker(tiny_data, killed, slow=True)  # epochs of at least 0.1 s per step: the kill lands inside one
    deadline = time.monotonic() + 300
    while completed_epochs(killed) < 1:  # let one epoch finish, then kill inside the next
        assert proc.poll() is None, "the worker finished before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    done = completed_epochs(killed)
    assert 1 <= done < EPOCHS, f"kill landed after {done} epochs"
    # nothing half-written: the checkpoint and the weights load (a kill during a write can only
    # leave a stray ".<name>.*.tmp" beside them, which nothing reads)
    load_state(killed / "last.ckpt")
    from safetensors.torch import load_file

    assert load_file(str(killed / "model.safetensors"))

    proc = _worker(tiny_data, killed, resume=True)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    assert completed_epochs(killed) == EPOCHS
    clean_losses, resumed_losses = _final_val_loss(clean), _final_val_loss(killed)
    assert len(resumed_losses) == EPOCHS
    assert resumed_losses == pytest.approx(clean_losses, rel=1e-5)
