"""DistributedDataParallel plumbing: the same training code runs alone or under ``torchrun``.

Under ``torchrun`` (``WORLD_SIZE`` > 1) the process group is initialised with gloo on CPU (NCCL
when CUDA is available), each rank trains on its own slice of every global batch, and DDP
averages gradients, so a step equals a single-process step on the whole batch.
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistributedContext:
    """Rank and world size of this process (0 and 1 when not distributed)."""

    rank: int = 0
    world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @classmethod
    def from_env(cls) -> "DistributedContext":
        """Read ``RANK``/``WORLD_SIZE`` set by torchrun and initialise the process group once."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        if not dist.is_initialized():
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            dist.init_process_group(backend=backend)
            atexit.register(_destroy_process_group)
        return cls(rank=dist.get_rank(), world_size=dist.get_world_size())

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        """Wrap ``model`` in DDP when distributed."""
        if not self.enabled:
            return model
        return torch.nn.parallel.DistributedDataParallel(model)

    def shard_batch(self, batch: dict) -> dict:
        """This rank's slice of a batch built for the whole global batch.

        Building the global batch on every rank (same generator, same draws) and slicing it
        makes a DDP step use exactly the data of a single-process step. Tensors are sliced
        along dimension 0; index structures with a ``select`` method are sub-selected.
        """
        if not self.enabled:
            return batch
        out = {}
        for key, value in batch.items():
            size = len(value) if isinstance(value, torch.Tensor) else value.batch_size
            per_rank = size // self.world_size
            rows = torch.arange(self.rank * per_rank, (self.rank + 1) * per_rank)
            out[key] = value[rows] if isinstance(value, torch.Tensor) else value.select(rows)
        return out

    def mean(self, value: float) -> float:
        """Average a Python number over ranks."""
        if not self.enabled:
            return value
        t = torch.tensor([value], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item() / self.world_size)

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()


def _destroy_process_group() -> None:
    """Shut down the process group this module started, before the interpreter tears down.

    Left to the interpreter's exit, the backend's threads can be destroyed while still joinable,
    and the process aborts ("terminate called without an active exception", SIGABRT) after its
    work is done: torchrun then reports the run as failed. Destroying the group here does
    not rule it out: a torchrun test worker still aborted so once, in a clean-clone CI run."""
    if dist.is_initialized():
        dist.destroy_process_group()


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    """The module inside a DDP wrapper (or the module itself)."""
    return model.module if isinstance(model, torch.nn.parallel.DistributedDataParallel) else model
