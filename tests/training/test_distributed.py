"""DDP: two CPU processes (torchrun, gloo) compute the same step as one process.

The student normalises per point (LayerNorm), so a 2-process step equals a single-process step
on the whole batch. The teacher uses BatchNorm, whose statistics are per process under DDP (as
on GPUs without SyncBatchNorm), so its 2-process step equals the mean of single-process steps on
each half of the batch. Another runs `useek train-teacher` itself under torchrun. A launch that
torch's gloo backend aborts (rare) is launched once more, and a last test checks that relaunch.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import warnings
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


# torch's gloo backend rarely aborts a worker this way (std::terminate, SIGABRT): seen in two
# clean-clone CI runs of this project, the second after useek.training.distributed began destroying
# the process group before interpreter teardown (03a4744), and in none of 90 launches of the teacher
# worker in a loop (idle, under load, with cold bytecode caches).
GLOO_ABORT = "terminate called without an active exception"


def _torchrun(*args: str, outputs: tuple[Path, ...], timeout: int = 180) -> subprocess.CompletedProcess:
    """Run ``args`` under torchrun with two CPU processes and assert that it succeeds.

    ``outputs`` (files or folders the launch writes) are removed before every launch. A launch
    that fails with torch's own abort (:data:`GLOO_ABORT`) is launched once more, with a warning;
    the second launch must succeed, and the caller checks what it wrote as before. Any other
    failure, or the abort twice, fails the test."""
    import useek  # the workers import the same useek as this process (a source tree or a worktree)

    source = Path(useek.__file__).resolve().parents[1]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(HERE), str(source)])}

    def launch() -> subprocess.CompletedProcess:
        for path in outputs:
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr",
               "127.0.0.1", "--master_port", str(_free_port()), *args]
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)

    proc = launch()
    if proc.returncode != 0 and GLOO_ABORT in proc.stdout + proc.stderr:
        warnings.warn(f"torchrun worker aborted ({GLOO_ABORT!r}); launching once more", stacklevel=2)
        proc = launch()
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
    _torchrun(str(HERE / "ddp_worker.py"), "student", str(tmp_path / "labels"), str(tmp_path / "grads.pt"),
              outputs=(tmp_path / "grads.pt",))
    got = torch.load(tmp_path / "grads.pt", weights_only=True)
    expected = _single_process_grads(build_task("student", tmp_path / "labels"), [torch.arange(8)])
    _compare(expected, got)


@pytest.mark.slow
def test_teacher_ddp_gradients_equal_mean_of_shards(tiny_data, tmp_path):
    _torchrun(str(HERE / "ddp_worker.py"), "teacher", str(tiny_data), str(tmp_path / "grads.pt"),
              outputs=(tmp_path / "grads.pt",))
    got = torch.load(tmp_path / "grads.pt", weights_only=True)
    expected = _single_process_grads(build_task("teacher", tiny_data), [torch.arange(4), torch.arange(4, 8)])
    _compare(expected, got)


@pytest.mark.slow
def test_train_teacher_cli_runs_under_torchrun(tiny_data, tmp_path):
    _torchrun(
        "-m", "useek.cli", "train-teacher", "--data", str(tiny_data), "--category", "airplane", "--out",
        str(tmp_path / "run"), "--keypoints", "3", "--epochs", "1", "--batch-size", "4", "--points", "256",
        "--max-steps", "1", "--threads", "1", "--no-progress", outputs=(tmp_path / "run",),
    )
    assert (tmp_path / "run" / "model.safetensors").is_file()


@pytest.mark.slow
def test_torchrun_relaunches_once_after_the_gloo_abort_and_no_more(tmp_path):
    """The relaunch above: a worker that aborts like gloo on its first launch passes on the second,
    with a warning and its outputs cleared; one that aborts every time fails the test."""
    script = tmp_path / "aborts_once.py"
    script.write_text(
        "import os, sys\n"
        "from pathlib import Path\n"
        "flag, out = Path(sys.argv[1]), Path(sys.argv[2])\n"
        "if os.environ['RANK'] == '1' and not flag.exists():\n"
        "    flag.write_text('x')\n"
        f"    sys.stderr.write({GLOO_ABORT!r} + chr(10)); sys.stderr.flush(); os.abort()\n"
        "if os.environ['RANK'] == '0':\n"
        "    assert not out.exists(), 'outputs are cleared before a launch'\n"
        "    out.write_text('done')\n"
    )
    out = tmp_path / "out.txt"
    with pytest.warns(UserWarning, match="launching once more"):
        _torchrun(str(script), str(tmp_path / "flag"), str(out), outputs=(out,))
    assert out.read_text() == "done"
    always = tmp_path / "always_aborts.py"
    always.write_text(f"import os, sys\nsys.stderr.write({GLOO_ABORT!r} + chr(10)); sys.stderr.flush(); os.abort()\n")
    with pytest.warns(UserWarning), pytest.raises(AssertionError, match="terminate called"):
        _torchrun(str(always), outputs=())
