"""What the networks' encoders share (PointNet++ and the invariant network): channel widths from
their config and a pose-independent neighbour structure that callers may compute once per cloud."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torch import Tensor, nn

__all__ = ["PointEncoder"]


class PointEncoder(nn.Module):
    """Base of an encoder of (B, N, 3) clouds into per-point and global features.

    Subclasses set ``config`` (with ``point_channels`` and ``global_channels``) and the class
    attribute ``indices_function`` = ``staticmethod(f)``, ``f(points, config)`` giving the
    neighbour structure that ``forward`` accepts.
    """

    config: Any
    indices_function: Callable[[Tensor, Any], Any]

    @property
    def point_channels(self) -> int:
        """Width of the per-point features."""
        return self.config.point_channels

    @property
    def global_channels(self) -> int:
        """Width of the global feature."""
        return self.config.global_channels

    def compute_indices(self, points: Tensor) -> Any:
        """Neighbour structure of ``points`` (B, N, 3) for this encoder (pose-independent:
        compute it once per shape and pass it to ``forward`` for any pose)."""
        return type(self).indices_function(points, self.config)
