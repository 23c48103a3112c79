"""Training curves from a run's ``log.csv``: no retraining, no weights needed.

Every run of :func:`useek.training.loop.fit` logs one row per epoch (losses, loss terms, seconds
and the task's ``epoch_metrics``, e.g. the teacher's validation mIoU and channel separation).
:func:`read_log` reads it back; :func:`curve_summary` condenses it; :func:`plot_training_curves`
draws any logged column of several runs against the epoch.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from useek.training.loop import LOG_FILE


def read_log(run: str | Path) -> list[dict[str, float]]:
    """The rows of ``run/log.csv`` as floats, in epoch order.

    Raises:
        FileNotFoundError: the run has no log.
        ValueError: the log is empty or holds a value that is not a number (named with its line).
    """
    path = Path(run) / LOG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no training log (is {run} a training run folder?)")
    rows = []
    with path.open(newline="") as fh:
        for line, row in enumerate(csv.DictReader(fh), start=2):
            if None in row:
                raise ValueError(f"{path}, line {line}: {len(row) - 1 + len(row[None])} values under a header of {len(row) - 1} columns")
            try:
                rows.append({k: float(v) for k, v in row.items()})
            except (TypeError, ValueError) as err:
                raise ValueError(f"{path}, line {line}: not a number ({err})") from None
    if not rows:
        raise ValueError(f"{path}: the log has no epochs")
    return sorted(rows, key=lambda r: r["epoch"])


def curve_summary(rows: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """``epochs``, ``seconds`` (sum), ``best_epoch`` (lowest validation loss, 1-based; the epoch
    whose weights the run keeps) and, for every other logged column, its value at that epoch."""
    score = [r["val_loss"] if not math.isnan(r["val_loss"]) else r["train_loss"] for r in rows]
    best = min(range(len(rows)), key=score.__getitem__)
    out = {"epochs": float(len(rows)), "seconds": float(sum(r["seconds"] for r in rows)), "best_epoch": float(best + 1)}
    out.update({k: float(v) for k, v in rows[best].items() if k not in ("epoch", "seconds")})
    return out


def plot_training_curves(runs: Mapping[str, str | Path], columns: Sequence[str], path: str | Path) -> Path:
    """One panel per column, one line per run (label -> run folder), against the epoch; a column
    a run did not log is left out of that run's panel. Writes and returns ``path``."""
    from useek.visualization import pyplot, save_figure

    plt = pyplot()
    if not runs or not columns:
        raise ValueError("plot_training_curves needs at least one run and one column")
    logs = {label: read_log(run) for label, run in runs.items()}
    fig, axes = plt.subplots(1, len(columns), figsize=(4.2 * len(columns), 3.3), squeeze=False)
    for ax, column in zip(axes[0], columns, strict=True):
        for label, rows in logs.items():
            if column in rows[0]:
                ax.plot([r["epoch"] + 1 for r in rows], [r[column] for r in rows], label=label)
        ax.set_title(column)
        ax.set_xlabel("epoch")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


__all__ = ["curve_summary", "plot_training_curves", "read_log"]
