"""Model size and cost: parameter counts and a rough FLOP count (``torch.utils.flop_counter``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

__all__ = ["count_parameters", "estimate_flops"]


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    """Number of scalar parameters of ``model`` (only those with ``requires_grad`` by default)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def estimate_flops(model: nn.Module, example_input: Any, *, backward: bool = False) -> int:
    """FLOPs of one call ``model(example_input)`` (a tensor, or a tuple of positional arguments).

    Counted by :class:`torch.utils.flop_counter.FlopCounterMode`: matrix products and
    convolutions only (2 FLOPs per multiply-add); element-wise ops, normalisation, gathers and
    top-k are not counted, so this is a lower bound of the work. With ``backward=True`` the
    backward pass of the sum of every floating-point output is included. The model's train/eval
    mode is left as is; divide by the batch size for a per-cloud figure.
    """
    args = example_input if isinstance(example_input, tuple) else (example_input,)
    counter = FlopCounterMode(display=False)
    if backward:
        with counter:
            out = model(*args)
            tensors = [t for t in (out if isinstance(out, (tuple, list)) else (out,)) if isinstance(t, torch.Tensor)]
            loss = sum(t.float().sum() for t in tensors if t.is_floating_point() and t.requires_grad)
            if isinstance(loss, torch.Tensor):
                loss.backward()
        model.zero_grad(set_to_none=True)
    else:
        with torch.no_grad(), counter:
            model(*args)
    return int(counter.get_total_flops())
