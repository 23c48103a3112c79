"""DDP: two CPU processes (torchrun, gloo) compute the same step as one process.

The student normalises per point (LayerNorm), so a 2-process step equals a single-process step
on the whole batch. The teacher uses BatchNorm, whose statistics are per process under DDP (as
on GPUs without SyncBatchNorm), so its 2-process step equals the mean of single-process steps on
each half of the batch. A last test runs `useek train-teacher` itself under torchrun.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tiny_configs import build_task
from useek.training.labels import make_labels
from useek.training.loop import FitConfig, fit

HERE = Path(__file__).resolve().parents[1]  # tests/: the worker scripts


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(*args: str, timeout: int = 180) -> subprocess.CompletedProcess:
    import useek  # the workers import the same useek as this process (a source tree or a worktree)

    source = Path(useek.__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(HERE), str(source)])}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _single_process_grads(task, index_sets):
    torch.manual_seed(0)
    model = task.build_model()
    model.train()
    total = None
    for idx in index_sets:
        model.zero_grad()
        loss, _ = task.loss(model, task.batch("train", idx, torch.Generator().manual_seed(0)))
        loss.backward()
        grads = {n: p.grad.detach().clone() for n, p in model.named_parameters() if p.grad is not None}
        total = grads if total is None else {n: total[n] + grads[n] for n in grads}
    return {n: g / len(index_sets) for n, g in total.items()}


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("ddp_data")
    generate_dataset("airplane", 14, root, seed=11, n_points=256, workers=1, progress=False)
    return root


def _compare(expected, got):
    assert set(expected) == set(got)
    for name in expected:
        assert torch.allclose(expected[name], got[name], rtol=1e-4, atol=1e-6), name


@pytest.mark.slow
def test_student_ddp_gradients_equal_full_batch(tiny_data, tmp_path):
    teacher = build_task("teacher", tiny_data)
    fit(teacher, tmp_path / "teacher", FitConfig(epochs=1, batch_size=8, progress=False))
    make_labels(tmp_path / "teacher", tiny_data, channels=[0, 1], n_points=256, progress=False).save(tmp_path / "labels")
    _torchrun(str(HERE / "ddp_worker.py"), "student", str(tmp_path / "labels"), str(tmp_path / "grads.pt"))
    got = torch.load(tmp_path / "grads.pt", weights_only=True)
    expected = _single_process_grads(build_task("student", tmp_path / "labels"), [torch.arange(8)])
    _compare(expected, got)


@pytest.mark.slow
def test_teacher_ddp_gradients_equal_mean_of_shards(tiny_data, tmp_path):
    _torchrun(str(HERE / "ddp_worker.py"), "teacher", str(tiny_data), str(tmp_path / "grads.pt"))
    got = torch.load(tmp_path / "grads.pt", weights_only=True)
    expected = _single_process_grads(build_task("teacher", tiny_data), [torch.arange(4), torch.arange(4, 8)])
    _compare(expected, got)


@pytest.mark.slow
def test_train_teacher_cli_runs_under_torchrun(tiny_data, tmp_path):
    _torchrun(
        "-m", "useek.cli", "train-teacher", "--data", str(tiny_data), "--category", "airplane", "--out",
        str(tmp_path / "run"), "--keypoints", "3", "--epochs", "1", "--batch-size", "4", "--points", "256",
        "--max-steps", "1", "--threads", "1", "--no-progress",
    )
    assert (tmp_path / "run" / "model.safetensors").is_file()
