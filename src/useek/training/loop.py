"""One training loop for every learned model (teacher, student, NDF).

A :class:`TrainingTask` says how to build the model, what a batch is and what the loss is; the
loop adds what every run needs: seeded, resumable epochs; selection on the validation split;
atomic checkpoints; a CSV log; a progress bar with ETA; DDP; a clear stop on NaN losses.

Reproducibility: the permutation and the task's randomness of epoch ``e`` come from a generator
seeded with ``(seed, e)``, so a run resumed at epoch ``e`` continues exactly as an uninterrupted
run would.

A resume may change the optimiser settings (epochs, learning rate, weight decay): this run's
values replace the saved optimiser state's, and the log records each epoch's rate, so a
step-decayed schedule is a run resumed at a lower rate.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from useek.checks import check_fields
from useek.training.checkpoints import (
    CONFIG_FILE,
    MODEL_FILE,
    STATE_FILE,
    CheckpointError,
    atomic_write_json,
    load_state,
    read_json,
    save_state,
    save_weights,
)
from useek.training.distributed import DistributedContext, unwrap

LOG_FILE = "log.csv"


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss, unusable data)."""


@dataclass
class FitConfig:
    """Optimisation settings shared by every trainer."""

    epochs: int = 15
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float | None = 10.0
    seed: int = 0
    progress: bool = True
    max_steps_per_epoch: int | None = None  # for smoke tests and time-boxed runs

    def __post_init__(self) -> None:
        check_fields(self)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("progress")
        return d


class TrainingTask(Protocol):
    """What a trainer supplies to :func:`fit`."""

    kind: str
    n_train: int
    n_val: int

    def build_model(self) -> torch.nn.Module: ...

    def batch(self, split: str, indices: torch.Tensor, generator: torch.Generator) -> dict[str, Any]:
        """The batch of the shapes ``indices``; values are tensors (dim 0 = batch) or index
        structures with ``select`` and ``batch_size``. Losses must be means over the batch's
        clouds, so that DDP (which averages per-process gradients) equals one process."""
        ...

    def loss(self, model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]: ...

    def run_config(self) -> dict[str, Any]: ...

    # Optional: ``epoch_metrics(model) -> dict[str, float]``, measured after every epoch on the
    # main process and added to the log row (e.g. the teacher's validation keypoint metrics).


@dataclass
class FitResult:
    """Where the run is and how it went."""

    run_dir: Path
    best_epoch: int
    best_val_loss: float
    epochs_run: int
    seconds: float
    history: list[dict[str, float]] = field(default_factory=list)


def _epoch_generator(seed: int, epoch: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, epoch + 1]).generate_state(1)[0]))
    return g


def _same_but_path_spelling(saved: Any, now: Any) -> bool:
    """Whether two config values differ only in how paths are written: runs saved before paths
    were recorded portable hold absolute ones (``/x/repo/data`` against ``data`` now)."""
    from useek.provenance import portable_text

    return portable_text(json.dumps(saved, sort_keys=True)) == portable_text(json.dumps(now, sort_keys=True))


def _same_data_elsewhere(saved: Any, now: Any) -> bool:
    """Whether two ``data`` records name the same data under different roots: the same
    fingerprint and counts (a data set moved, or its root spelled through a link)."""
    if not (isinstance(saved, dict) and isinstance(now, dict)) or "fingerprint" not in saved:
        return False
    return {k: v for k, v in saved.items() if k != "root"} == {k: v for k, v in now.items() if k != "root"}


def _same_record(saved: Any, now: Any) -> bool:
    """Whether a saved run-config entry and this run's are the same: equal, equal but for how
    paths are written, or the same fingerprinted data under another root."""
    return saved == now or _same_but_path_spelling(saved, now) or _same_data_elsewhere(saved, now)


def _check_run_dir(run_dir: Path, config: dict, resume: bool) -> dict | None:
    """Refuse to overwrite a run; on resume, check the saved run is this run."""
    cfg_path, state_path = run_dir / CONFIG_FILE, run_dir / STATE_FILE
    if not resume:
        if cfg_path.exists() or state_path.exists():
            raise CheckpointError(
                f"{run_dir} already holds a training run; pass --resume to continue it or choose another --out"
            )
        return None
    saved = read_json(cfg_path, "run config")
    for key in sorted((set(saved) | set(config)) - {"fit"}):  # optimiser settings may change
        if not _same_record(saved.get(key), config.get(key)):
            raise CheckpointError(
                f"cannot resume {run_dir}: its {key!r} differs from this run's "
                f"(saved {saved.get(key)!r}, now {config.get(key)!r})"
            )
    if (run_dir / LOG_FILE).is_file():  # a log the appends cannot extend is refused before any epoch runs
        from useek.training.curves import read_log

        try:
            read_log(run_dir)
        except ValueError as exc:
            raise CheckpointError(f"cannot resume {run_dir}: {exc}; repair its log first") from exc
    return load_state(state_path)


def run_matches(run_dir: Path, task: TrainingTask, cfg: FitConfig) -> bool:
    """Whether the run saved in ``run_dir`` was made by ``task`` (same inputs and architecture;
    optimiser settings may differ), i.e. whether ``fit(..., resume=True)`` would accept it."""
    try:
        _check_run_dir(Path(run_dir), {**task.run_config(), "fit": cfg.to_dict()}, resume=True)
    except CheckpointError:
        return False
    return True


def _evaluate(task: TrainingTask, model: torch.nn.Module, batch_size: int, seed: int) -> float:
    if task.n_val == 0:
        return float("nan")
    model.eval()
    total, count = 0.0, 0
    g = _epoch_generator(seed, -1)  # validation randomness: the same every epoch
    with torch.no_grad():
        for start in range(0, task.n_val, batch_size):
            idx = torch.arange(start, min(start + batch_size, task.n_val))
            loss, _ = task.loss(model, task.batch("val", idx, g))
            total += float(loss) * len(idx)
            count += len(idx)
    model.train()
    return total / count


def fit(task: TrainingTask, run_dir: Path, cfg: FitConfig, resume: bool = False) -> FitResult:
    """Train ``task`` into ``run_dir`` (see the module docstring for the guarantees)."""
    ctx = DistributedContext.from_env()
    run_dir = Path(run_dir)
    global_batch = cfg.batch_size
    if task.n_train < global_batch:
        raise TrainingError(
            f"the training split has {task.n_train} shapes, fewer than the batch size {global_batch}; "
            "lower the batch size (--batch-size; --teacher-batch or --student-batch for useek pipeline) or add data"
        )
    if global_batch % ctx.world_size:
        raise TrainingError(f"batch size {global_batch} is not divisible by the {ctx.world_size} processes")
    config = {**task.run_config(), "fit": cfg.to_dict()}
    state = _check_run_dir(run_dir, config, resume)

    torch.manual_seed(cfg.seed)
    model = task.build_model()
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start_epoch, best_val, best_epoch, history = 0, math.inf, -1, []
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        for group in optimizer.param_groups:  # the saved state carries the old run's rate: this run's wins
            group["lr"], group["weight_decay"] = cfg.lr, cfg.weight_decay
        start_epoch, best_val, best_epoch = int(state["epoch"]) + 1, float(state["best_val"]), int(state["best_epoch"])
        history = list(state.get("history", []))
    ddp_model = ctx.wrap(model)
    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(run_dir / CONFIG_FILE, config)

    steps_per_epoch = task.n_train // global_batch
    if cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps_per_epoch)
    t0 = time.perf_counter()
    progress = _Progress(cfg.epochs, steps_per_epoch, start_epoch, enabled=cfg.progress and ctx.is_main)
    with progress:
        for epoch in range(start_epoch, cfg.epochs):
            g = _epoch_generator(cfg.seed, epoch)
            perm = torch.randperm(task.n_train, generator=g)
            ddp_model.train()
            losses, parts_sum, epoch_t0 = [], {}, time.perf_counter()
            for step in range(steps_per_epoch):
                global_idx = perm[step * global_batch : (step + 1) * global_batch]
                batch = ctx.shard_batch(task.batch("train", global_idx, g))
                loss, parts = task.loss(ddp_model, batch)
                if not torch.isfinite(loss):
                    raise TrainingError(
                        f"non-finite loss {float(loss.detach())} at epoch {epoch}, step {step}; "
                        f"batch shape indices {global_idx.tolist()}"
                    )
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                losses.append(float(loss.detach()))
                for k, v in parts.items():
                    parts_sum[k] = parts_sum.get(k, 0.0) + float(v)
                progress.step(epoch, float(np.mean(losses)))
            train_loss = ctx.mean(float(np.mean(losses)))
            val_loss = _evaluate(task, unwrap(ddp_model), global_batch, cfg.seed)
            score = train_loss if math.isnan(val_loss) else val_loss  # no val split: train loss
            improved = score < best_val
            if improved:
                best_val, best_epoch = score, epoch
            row = {
                "epoch": epoch,
                "train_loss": train_loss,
                "val_loss": val_loss,
                "seconds": time.perf_counter() - epoch_t0,
                "lr": optimizer.param_groups[0]["lr"],
                **{f"train_{k}": v / max(1, len(losses)) for k, v in parts_sum.items()},
            }
            if ctx.is_main and hasattr(task, "epoch_metrics"):
                row.update(task.epoch_metrics(unwrap(ddp_model)))
            history.append(row)
            if ctx.is_main:
                if improved:
                    save_weights(run_dir / MODEL_FILE, model, {"kind": task.kind, "epoch": str(epoch)})
                save_state(
                    run_dir / STATE_FILE,
                    {
                        "model": model.state_dict(),
                        "optimizer": optimizer.state_dict(),
                        "epoch": epoch,
                        "best_val": best_val,
                        "best_epoch": best_epoch,
                        "history": history,
                    },
                )
                _append_log(run_dir / LOG_FILE, row)
            progress.epoch_done(epoch, train_loss, val_loss)
            ctx.barrier()
    return FitResult(run_dir, best_epoch, best_val, len(history), time.perf_counter() - t0, history)


def overfit_batch(task: TrainingTask, shapes: int = 8, steps: int = 300, lr: float = 1e-3, seed: int = 0, model: torch.nn.Module | None = None) -> list[dict[str, float]]:
    """Train a fresh model of ``task`` (or ``model``) on one fixed batch, the first ``shapes``
    training shapes with the task's randomness drawn once, for ``steps`` Adam steps; the loss and
    the task's metrics at every step. A model that cannot drive this near zero lacks capacity or
    is broken; one that can but does not fit the split is short of optimisation or data."""
    if not 0 < shapes <= task.n_train:
        raise ValueError(f"shapes must be in 1..{task.n_train} (the training split), got {shapes}")
    torch.manual_seed(seed)
    model = model if model is not None else task.build_model()
    model.train()
    batch = task.batch("train", torch.arange(shapes), _epoch_generator(seed, 0))
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    history = []
    for step in range(steps):
        loss, parts = task.loss(model, batch)
        if not torch.isfinite(loss):
            raise TrainingError(f"non-finite loss {float(loss.detach())} at step {step} of the one-batch fit")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        history.append({"step": step, "loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}})
    return history


def _append_log(path: Path, row: dict[str, float]) -> None:
    """Append ``row`` to the CSV log, in the header's column order (``nan`` for a column the row
    lacks). When the row has a column the header lacks (a run resumed by code that logs more
    metrics), the log is rewritten once with the union of the columns, ``nan`` where an earlier
    epoch did not log one, so every row stays aligned."""
    header: list[str] = []
    if path.exists() and path.stat().st_size > 0:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh), [])
    if header and not set(row) <= set(header):
        with path.open(newline="") as fh:
            old_rows = list(csv.DictReader(fh))  # aligned: a resume checks the log first
        fields = header + [k for k in row if k not in header]
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields, restval="nan")
            writer.writeheader()
            writer.writerows(old_rows)
            writer.writerow(row)
        tmp.replace(path)
        return
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=header or list(row), restval="nan")
        if not header:
            writer.writeheader()
        writer.writerow(row)


class _Progress:
    """A rich progress bar over all steps of the run (epoch, loss, ETA), or nothing."""

    def __init__(self, epochs: int, steps: int, start_epoch: int, enabled: bool) -> None:
        self.enabled = enabled
        self.steps = steps
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[status]}"),
                TimeRemainingColumn(),
            )
            self._task = self._bar.add_task(
                "train", total=epochs * steps, completed=start_epoch * steps, status=""
            )

    def __enter__(self) -> "_Progress":
        if self.enabled:
            self._bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self._bar.__exit__(*exc)

    def step(self, epoch: int, loss: float) -> None:
        if self.enabled:
            self._bar.update(self._task, advance=1, description=f"epoch {epoch + 1}", status=f"loss {loss:.4f}")

    def epoch_done(self, epoch: int, train_loss: float, val_loss: float) -> None:
        if self.enabled:
            self._bar.console.print(f"epoch {epoch + 1}: train {train_loss:.4f}  val {val_loss:.4f}")


def completed_epochs(run_dir: Path) -> int:
    """How many epochs the run in ``run_dir`` has finished (0 when it has no checkpoint)."""
    state_path = Path(run_dir) / STATE_FILE
    if not state_path.is_file():
        return 0
    return int(load_state(state_path)["epoch"]) + 1
