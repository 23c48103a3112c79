"""Shared behaviour of the precomputed neighbour structures of the networks.

Neighbour indices depend only on a cloud's shape, not its pose, so data loaders compute them
once per shape and batch them. Subclasses hold tensors whose first dimension is the batch and
implement :meth:`_map` (apply a function to every tensor).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

import torch
from torch import Tensor

T = TypeVar("T", bound="BatchedIndices")


class BatchedIndices:
    """Mixin: ``batch_size``, ``to(device)`` and ``select(batch_index)`` from ``_map``."""

    centres: tuple[Tensor, ...]

    @property
    def batch_size(self) -> int:
        return int(self.centres[0].shape[0])

    def _map(self: T, fn: Callable[[Tensor], Tensor]) -> T:  # pragma: no cover - abstract
        raise NotImplementedError

    def to(self: T, device: torch.device | str) -> T:
        return self._map(lambda t: t.to(device))

    def select(self: T, batch_index: Tensor | Sequence[int]) -> T:
        """The indices of the clouds ``batch_index`` (a sub-batch, in that order)."""
        bi = torch.as_tensor(batch_index, dtype=torch.long)
        return self._map(lambda t: t.index_select(0, bi.to(t.device)))
