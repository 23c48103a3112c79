"""Teacher training speed at the CPU default and the original size (not part of the tests).

    .venv/bin/python benchmarks/teacher_training_speed.py --data /path/to/procedural --category airplane

Times optimiser steps (forward, composite Chamfer loss, backward, Adam) on real batches of the
train split with the trainer's own task, and projects an epoch and a full training run
(15 epochs) for the given split size. Use --threads to match the machine's free cores.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from useek.models.config import SkeletonMergerConfig
from useek.models.profiling import count_parameters
from useek.training.teacher import TeacherSettings, TeacherTask


def time_steps(task: TeacherTask, steps: int, batch: int) -> float:
    torch.manual_seed(0)
    model = task.build_model()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(0)
    times = []
    for step in range(steps + 1):
        idx = torch.arange(step * batch, (step + 1) * batch) % task.n_train
        t0 = time.perf_counter()
        loss, _ = task.loss(model, task.batch("train", idx, g))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step:  # the first step warms up allocators
            times.append(time.perf_counter() - t0)
    return min(times), sum(times) / len(times), count_parameters(model)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--category", default="airplane")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--original-steps", type=int, default=2)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for name, points, cfg_fn, steps in (
        ("cpu default", 1024, None, args.steps),
        ("original", 2048, SkeletonMergerConfig.original, args.original_steps),
    ):
        if steps <= 0:
            continue
        k = 5
        model = cfg_fn(k) if cfg_fn else None
        task = TeacherTask(args.data, TeacherSettings(args.category, k, points, "none", model))
        best, mean, params = time_steps(task, steps, args.batch)
        per_epoch = mean * (task.n_train // args.batch)
        rows.append({
            "config": name, "points": points, "params": params, "batch": args.batch, "threads": args.threads,
            "s_per_step_min": best, "s_per_step_mean": mean, "n_train": task.n_train,
            "s_per_epoch": per_epoch, "min_per_training": per_epoch * args.epochs / 60,
        })
        print(f"{name:12s} {points:5d} pts  {params / 1e6:5.2f} M params  {mean:6.3f} s/step (min {best:.3f})  "
              f"{per_epoch:6.1f} s/epoch ({task.n_train} shapes)  {per_epoch * args.epochs / 60:5.1f} min for {args.epochs} epochs")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
