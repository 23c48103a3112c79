"""Worker for tests/training/test_distributed.py, launched with torchrun (2 CPU processes, gloo).

Computes one training step's gradients through the project's DDP plumbing
(:class:`useek.training.distributed.DistributedContext`) and the task's own batch and loss, and
rank 0 saves them. Usage: torchrun --nproc_per_node 2 ddp_worker.py KIND DATA OUT.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiny_configs import build_task  # noqa: E402

from useek.training.distributed import DistributedContext, unwrap  # noqa: E402


def main() -> None:
    kind, data, out = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    torch.set_num_threads(1)
    ctx = DistributedContext.from_env()
    task = build_task(kind, data)
    torch.manual_seed(0)
    model = ctx.wrap(task.build_model())
    model.train()
    global_idx = torch.arange(8)
    g = torch.Generator().manual_seed(0)
    batch = ctx.shard_batch(task.batch("train", global_idx, g))
    loss, _ = task.loss(model, batch)
    loss.backward()
    if ctx.is_main:
        grads = {n: p.grad.detach().clone() for n, p in unwrap(model).named_parameters() if p.grad is not None}
        torch.save(grads, out)
    ctx.barrier()


if __name__ == "__main__":
    main()
