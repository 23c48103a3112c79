"""Speed and size of the student network (useek.models.invariant) on CPU.

For the CPU default config, ``InvariantNetConfig.fast()`` and ``InvariantNetConfig.original_size()``
(the SPRIN-sized student), in the same run:

* parameters;
* FLOPs of one 2048-point cloud (``torch.utils.flop_counter.FlopCounterMode``: matrix products
  only, 2 per multiply-add; includes the network's own FPS / k-NN distance products);
* inference on 1 thread, one 2048-point cloud, the network's own FPS and k-NN included: median
  and minimum of ``--repeats`` calls, and how much of it the neighbour structure (FPS + top-k)
  takes;
* a training step on 2 threads (and on 1): batch 8 x 1024 points, forward + backward of a BCE
  loss on the logits + Adam step, with indices precomputed (as a data loader caches them per
  shape) and computed inside the step; and the projected time of 2600 such steps (~30 epochs of
  ~700 shapes).

Timings depend on the machine and on whatever else runs on it; run it on an idle machine, and
compare only numbers from the same run. With 2 threads on a 2-core machine that other jobs also
use, OpenMP waits for descheduled threads and steps can take 10x longer than on 1 thread; the
1-thread column shows that case.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/student_network_speed.py [--repeats 10] [--quick] \
        [--json docs/results/student_speed.json]

``--json`` writes ``{"command", "code_version", "packages", "omp_num_threads", "cpus", "rows"}``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "2")

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from useek.models.invariant import (  # noqa: E402
    InvariantNet,
    InvariantNetConfig,
    compute_invariant_indices,
    farthest_point_sampling_rows,
    normalize_clouds,
)

try:  # the teacher's helpers, when present
    from useek.models.profiling import count_parameters, estimate_flops
except ImportError:  # pragma: no cover - fallback with the same definitions
    from torch.utils.flop_counter import FlopCounterMode

    def count_parameters(model: torch.nn.Module, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)

    def estimate_flops(model: torch.nn.Module, example_input, *, backward: bool = False) -> int:
        counter = FlopCounterMode(display=False)
        with torch.no_grad(), counter:
            model(example_input)
        return int(counter.get_total_flops())


def cloud_batch(batch: int, n: int, seed: int) -> torch.Tensor:
    """Elongated Gaussian blobs (shape does not matter for timing, only N)."""
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, n, 3, generator=g) * torch.tensor([1.0, 0.4, 0.15])


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_config(name: str, cfg: InvariantNetConfig, repeats: int, train_steps: int) -> dict:
    torch.manual_seed(0)
    model = InvariantNet(cfg).eval()
    row: dict = {"config": name, "params": count_parameters(model)}
    x2048 = cloud_batch(1, 2048, 0)

    torch.set_num_threads(1)
    row["gflop_per_cloud"] = estimate_flops(model, x2048) / 1e9
    with torch.no_grad():
        model(x2048)  # warm-up
        infer = timed(lambda: model(x2048), repeats)
        ind = timed(lambda: compute_invariant_indices(x2048, cfg), repeats)
        X = normalize_clouds(x2048)
        fps = timed(lambda: farthest_point_sampling_rows(X, cfg.levels[0].centres), repeats)
    row["infer_ms_median"] = 1e3 * statistics.median(infer)
    row["infer_ms_min"] = 1e3 * min(infer)
    row["indices_ms_median"] = 1e3 * statistics.median(ind)
    row["fps_ms_median"] = 1e3 * statistics.median(fps)

    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = cloud_batch(8, 1024, 1)
    y = (torch.rand(8, 1024, cfg.num_keypoints, generator=torch.Generator().manual_seed(2)) < 0.03).float()
    cached = model.compute_indices(x)

    def step(indices) -> None:
        loss = F.binary_cross_entropy_with_logits(model(x, indices), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    torch.set_num_threads(1)
    step(cached)  # warm-up
    row["train_step_1thread_s_median"] = statistics.median(timed(lambda: step(cached), train_steps))
    torch.set_num_threads(2)
    step(cached)
    pre = timed(lambda: step(cached), train_steps)
    inside = timed(lambda: step(None), train_steps)
    row["train_step_s_median"] = statistics.median(pre)
    row["train_step_s_min"] = min(pre)
    row["train_step_indices_inside_s_median"] = statistics.median(inside)
    row["train_2600_steps_min"] = 2600 * statistics.median(pre) / 60
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=10, help="inference calls per config (median reported)")
    ap.add_argument("--train-steps", type=int, default=5, help="timed training steps per config")
    ap.add_argument("--quick", action="store_true", help="fewer repeats for the original-size config")
    ap.add_argument("--default-only", action="store_true", help="skip the original-size config")
    ap.add_argument("--json", type=str, default=None, help="also write the rows to this JSON file")
    args = ap.parse_args()

    rows = [bench_config("cpu default", InvariantNetConfig(), args.repeats, args.train_steps)]
    if not args.default_only:
        rows.append(bench_config("fast", InvariantNetConfig.fast(), args.repeats, args.train_steps))
        big_rep = 3 if args.quick else args.repeats
        big_steps = 2 if args.quick else args.train_steps
        rows.append(bench_config("original_size", InvariantNetConfig.original_size(), big_rep, big_steps))

    columns = [
        ("config", "{config}", 14),
        ("params", "{params:,d}", 11),
        ("GFLOP/cloud", "{gflop_per_cloud:.3f}", 11),
        ("infer ms", "{infer_ms_median:.1f}", 9),
        ("(min)", "{infer_ms_min:.1f}", 7),
        ("idx ms", "{indices_ms_median:.1f}", 7),
        ("FPS ms", "{fps_ms_median:.1f}", 7),
        ("step s 2thr", "{train_step_s_median:.3f}", 11),
        ("(min)", "{train_step_s_min:.3f}", 7),
        ("idx inside", "{train_step_indices_inside_s_median:.3f}", 10),
        ("step s 1thr", "{train_step_1thread_s_median:.3f}", 11),
        ("2600 steps", "{train_2600_steps_min:.1f} min", 11),
    ]
    print("  ".join(f"{name:>{w}}" for name, _, w in columns))
    for r in rows:
        print("  ".join(f"{fmt.format(**r):>{w}}" for _, fmt, w in columns))
    print(
        "\ninfer ms: one 2048-point cloud, 1 thread, median of the repeats (own FPS + k-NN included; "
        "'idx ms' of it is FPS + top-k alone, 'FPS ms' the 2048 -> first-level FPS).\n"
        "step s: Adam step on a BCE loss, batch 8 x 1024 points, indices precomputed as a loader would "
        "cache them ('idx inside': computed in the step); '2600 steps' = 2600 x the 2-thread median."
    )
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        print(
            f"\nFLOP ratio original/default: {b['gflop_per_cloud'] / a['gflop_per_cloud']:.1f}x; "
            f"inference speed-up: {b['infer_ms_median'] / a['infer_ms_median']:.1f}x; "
            f"training speed-up (2 threads): {b['train_step_s_median'] / a['train_step_s_median']:.1f}x"
        )
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs visible; other processes may share them.")
    if args.json:
        from useek.provenance import script_provenance

        report = {**script_provenance(sys.argv), "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "cpus": os.cpu_count(), "rows": rows}
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()
