"""How well NDF occupancy networks fit: old runs beside new ones, on the same validation queries.

For each category, every run given (``--runs NAME=DIR``, one folder per category under DIR) is
evaluated with :func:`useek.baselines.ndf.training.evaluate_occupancy` on the validation shapes'
occupancy labels cached in ``LABELS/C/occupancy.npz`` (the current query protocol: half near the
surface, half uniform in the bounding cube), so every run is scored on the same queries. The
table gives IoU, accuracy and BCE beside the label prior (inside rate, the BCE of always
predicting it, the accuracy of always answering "outside"), the epochs run with their logged
learning rates, the summed training seconds of the log (validation excluded) and the median
latent singular values s2/s1 and s3/s1 over the validation shapes (0: the latent's vectors all
lie on one axis). With ``--views V`` every run is also scored with the encoder reading each of V
four-camera ring views of every validation shape (seeded, cached beside the labels as
``views_<V>.npz``; the queries normalised by the view, as in the simulator), against the same labels.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/ndf_occupancy_report.py --data data/procedural \\
        --runs old=runs/ndf --runs new=runs/ndf_v2 --labels runs/ndf_v2 --out docs/results/ndf/occupancy [--views 3]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch

from useek.baselines.ndf.training import NDFSettings, NDFTask, evaluate_occupancy, load_ndf
from useek.io import labelled_path, unique_pairs
from useek.provenance import portable_command, portable_path, provenance
from useek.training.curves import read_log


def training_log(run: Path) -> tuple[int, float, str]:
    """``(epochs run, summed epoch seconds, learning-rate schedule)`` from the run's ``log.csv``;
    the schedule groups consecutive epochs by their logged rate ("4 unlogged, 8 at 0.0001":
    epochs logged before the loop recorded its rate)."""
    rows = read_log(run)
    groups: list[list] = []
    for r in rows:
        lr = r.get("lr", math.nan)
        label = "unlogged" if math.isnan(lr) else f"at {lr:g}"
        if groups and groups[-1][0] == label:
            groups[-1][1] += 1
        else:
            groups.append([label, 1])
    return len(rows), sum(r["seconds"] for r in rows), ", ".join(f"{n} {label}" for label, n in groups)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--runs", action="append", required=True, type=labelled_path, help="NAME=DIR (DIR/C is a `useek ndf train` run); repeat")
    ap.add_argument("--labels", required=True, type=Path, help="DIR/C/occupancy.npz holds (or receives) the labels")
    ap.add_argument("--categories", default="airplane,guitar,knife,mug")
    ap.add_argument("--views", type=int, default=0, help="also score on V ring views per validation shape")
    ap.add_argument("--out", required=True, type=Path)
    args = ap.parse_args()
    try:
        runs = unique_pairs(args.runs, "--runs").items()
    except ValueError as exc:
        ap.error(str(exc))
    torch.set_num_threads(1)
    rows = []
    for category in [c for c in args.categories.split(",") if c]:
        task = None
        for name, folder in runs:
            run = Path(folder) / category
            if not (run / "model.safetensors").is_file():
                print(f"skip {run}: no trained model", file=sys.stderr)
                continue
            model, config = load_ndf(run, category)
            if task is None or task.settings.model.radius != model.config.radius:  # the run's input scale normalises the clouds
                task = NDFTask(args.data, NDFSettings(category, n_points=int(config["n_points"]), partial_views=args.views, model=model.config), cache_dir=args.labels / category)
            epochs, seconds, schedule = training_log(run)
            metrics = evaluate_occupancy(model, task, "val")
            if args.views:
                on_views = evaluate_occupancy(model, task, "val", inputs="views")
                metrics |= {f"views_{key}": on_views[key] for key in ("iou", "accuracy", "bce", "clouds")}
            rows.append({"category": category, "run": name, "path": portable_path(run.resolve()), "epochs": epochs, "train_seconds": seconds, "lr_schedule": schedule, "partial_views": int(config.get("partial_views", 0)), "model": config["model"], **metrics})
            print(category, name, {k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()}, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    command = "python " + portable_command(sys.argv)
    (args.out / "results.json").write_text(json.dumps({"command": command, **provenance(), "rows": rows}, indent=1))
    lines = [
        "# NDF occupancy: validation fit",
        "",
        f"`{command}`",
        "",
        "| category | run | trained on | epochs | learning rate per epoch | train s | val IoU | val accuracy | val BCE | inside rate | prior BCE | always-outside accuracy | latent s2/s1 | latent s3/s1 |"
        + (" ring-view IoU | ring-view accuracy | ring-view BCE |" if args.views else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|---|" if args.views else ""),
    ]
    for r in rows:
        trained_on = f"complete + {r['partial_views']} ring views" if r["partial_views"] else "complete"
        lines.append(
            f"| {r['category']} | {r['run']} | {trained_on} | {r['epochs']} | {r['lr_schedule']} | {r['train_seconds']:.0f} | {r['iou']:.3f} | {r['accuracy']:.3f} | {r['bce']:.3f} | "
            f"{r['inside_rate']:.3f} | {r['prior_bce']:.3f} | {r['outside_accuracy']:.3f} | {r['latent_s2']:.3f} | {r['latent_s3']:.3f} |"
            + (f" {r['views_iou']:.3f} | {r['views_accuracy']:.3f} | {r['views_bce']:.3f} |" if args.views else "")
        )
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print(f"report -> {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
