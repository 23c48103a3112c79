"""What limits the teacher: seeds, K and training length, per category (not part of the tests).

Two sub-commands, so that training runs can go in the background one at a time and the report is
made from their logs with no retraining:

    # train one chain: K=5, seed 0, snapshots after 15, 40 and 80 epochs (each a run folder;
    # the longer ones resume a copy of the shorter, which equals an uninterrupted run)
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/teacher_diagnosis.py train \\
        --data data/procedural --category airplane --runs runs/teacher_diag --k 5 --seed 0 --epochs 15 40 80

    # the report of every run under --runs: test mIoU on canonical clouds with the kept channels
    # chosen on the validation split, the validation curves from log.csv, pictures
    .venv/bin/python benchmarks/teacher_diagnosis.py report --runs runs/teacher_diag \\
        --data airplane=data/procedural --data bathtub=../shared/data/keypointnet --out docs/results/teacher/diagnosis

Run folders are ``RUNS/<category>/k<K>_s<seed>_e<epochs>``. The report's wall time is the sum of
the logged epoch times (one thread per run; runs that shared the machine's two cores were slower
than alone, so compare wall times only within one category's chain).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

from useek.io import category_path, unique_pairs
from useek.training.curves import curve_summary, read_log
from useek.training.teacher_metrics import COLLAPSE_SEPARATION

RUN_NAME = re.compile(r"^k(\d+)_s(\d+)_e(\d+)$")


def run_dir(runs: Path, category: str, k: int, seed: int, epochs: int) -> Path:
    return runs / category / f"k{k}_s{seed}_e{epochs}"


def train(args: argparse.Namespace) -> None:
    from rich.console import Console

    from useek.data.categories import resolve_category
    from useek.pipeline import train_teacher_stage
    from useek.training.loop import FitConfig, completed_epochs

    torch.set_num_threads(args.threads)
    resolve_category(args.category, args.data)
    console = Console()
    previous: Path | None = None
    for epochs in sorted(args.epochs):
        out = run_dir(args.runs, args.category, args.k, args.seed, epochs)
        if previous is not None and completed_epochs(out) == 0:
            shutil.copytree(previous, out, dirs_exist_ok=True)  # resume the shorter run's copy
        cfg = FitConfig(epochs, 16, 1e-3, seed=args.seed, progress=False)
        t0 = time.perf_counter()
        train_teacher_stage(args.data, args.category, out, args.k, "cpu", 1024, "none", cfg, console)
        console.print(f"{out}: {time.perf_counter() - t0:.0f} s")
        previous = out


def evaluate_run(run: Path, data: Path, category: str) -> dict:
    """Canonical test mIoU/DAS of one teacher run with channels chosen on the validation split,
    the channel separation on the test split, and the log's summary."""
    from useek.data.categories import resolve_category
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method
    from useek.training.channels import channel_hit_rates
    from useek.training.teacher_metrics import best_channels, channel_separation

    cat = resolve_category(category, data)
    k = int(json.loads((run / "config.json").read_text())["num_keypoints"])
    keep = min(k, cat.student_keypoints or len(cat.eval_semantic_ids))
    rates = channel_hit_rates(run, data)
    kept = best_channels(rates, keep)
    shapes = list(load_category(data, cat.name, split="test").shapes)
    result = evaluate_method(build_method("teacher", cat.name, model=str(run), channels=kept), shapes, cat.name, "test", 0, transform=False)
    all_channels = evaluate_method(build_method("teacher", cat.name, model=str(run)), shapes, cat.name, "test", 0, transform=False)
    from useek.geometry.normalization import normalize_unit_sphere

    normed = []
    for shape, kp in zip(shapes, all_channels.pred, strict=True):
        _, norm = normalize_unit_sphere(shape.points)
        normed.append(norm.apply(kp))
    normed = np.stack(normed)
    separation_all, _ = channel_separation(normed)
    separation, pair = channel_separation(normed[:, kept]) if len(kept) > 1 else (float("nan"), (0, 0))
    pair = (kept[pair[0]], kept[pair[1]])
    # per annotated id: how often some kept channel is within the threshold (recall), and the
    # median distance of the nearest kept channel, in units of the shape's longest span
    d = np.stack([np.linalg.norm(p[:, None] - g[None], axis=-1).min(axis=0) / s.canonical_span() for p, g, s in zip(result.pred, result.gt, shapes, strict=True)])
    from useek.evaluation.protocol import THRESHOLD_FACTOR

    id_recall = {int(i): float(np.mean(d[:, j] <= THRESHOLD_FACTOR)) for j, i in enumerate(cat.eval_semantic_ids)}
    id_distance = {int(i): float(np.median(d[:, j])) for j, i in enumerate(cat.eval_semantic_ids)}
    log = read_log(run)
    summary = curve_summary(log)
    return {
        "run": run.name,
        "k": k,
        "kept": kept,
        "val_hit_rates": [round(float(r), 4) for r in rates],
        "test_miou": result.miou,
        "test_das": result.das,
        "test_miou_all_channels": all_channels.miou,
        "test_separation": separation,
        "test_separation_all": separation_all,
        "closest_pair": list(pair),
        "epochs": len(log),
        "best_epoch": int(summary["best_epoch"]) - 1,
        "seconds": summary["seconds"],
        "log": log,
        "n_test": len(shapes),
        "id_recall": id_recall,
        "id_median_distance": id_distance,
    }


def _plot_curves(results: dict, path: Path) -> None:
    from useek.visualization import pyplot, save_figure

    plt = pyplot()

    cats = sorted(results)
    fig, axes = plt.subplots(len(cats), 3, figsize=(13, 3.2 * len(cats)), squeeze=False)
    for row, cat in zip(axes, cats, strict=True):
        longest = {}
        for r in results[cat]:
            key = (r["k"], r["run"].split("_")[1])
            if key not in longest or r["epochs"] > longest[key]["epochs"]:
                longest[key] = r
        for (k, seed), r in sorted(longest.items()):
            ep = [x["epoch"] + 1 for x in r["log"]]
            label = f"K={k} {seed}"
            if "val_miou_kept" in r["log"][0]:
                row[0].plot(ep, [100 * x["val_miou_kept"] for x in r["log"]], label=label)
                row[1].plot(ep, [x["separation"] for x in r["log"]], label=label)
            row[2].plot(ep, [x["val_loss"] for x in r["log"]], label=label)
        row[0].set_title(f"{cat}: validation mIoU (kept channels)")
        row[1].set_title(f"{cat}: channel separation (unit sphere)")
        row[1].axhline(COLLAPSE_SEPARATION, color="k", ls=":", lw=1)
        row[2].set_title(f"{cat}: validation loss")
        for ax in row:
            ax.set_xlabel("epoch")
        row[0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_loss_terms(results: dict, path: Path) -> None:
    from useek.visualization import pyplot, save_figure

    plt = pyplot()

    cats = sorted(results)
    fig, axes = plt.subplots(1, len(cats), figsize=(4.5 * len(cats), 3.4), squeeze=False)
    for ax, cat in zip(axes[0], cats, strict=True):
        r = max(results[cat], key=lambda x: x["epochs"])
        ep = [x["epoch"] + 1 for x in r["log"]]
        for term in ("train_fidelity", "train_coverage", "train_uncovered", "train_offsets"):
            if term in r["log"][0]:
                ax.semilogy(ep, [max(x[term], 1e-6) for x in r["log"]], label=term[6:])
        ax.set_title(f"{cat} {r['run']}: loss terms")
        ax.set_xlabel("epoch")
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_channels(best: dict[str, tuple[Path, Path, list[int]]], path: Path, shapes_per_category: int = 3) -> None:
    """Where each kept channel lands on the first test shapes of each category (side views)."""
    from useek.visualization import pyplot, save_figure

    plt = pyplot()

    from useek.baselines.skeleton_merger import TeacherDetector
    from useek.data.keypointnet import load_category

    cats = sorted(best)
    fig, axes = plt.subplots(len(cats), shapes_per_category, figsize=(4 * shapes_per_category, 3.6 * len(cats)), squeeze=False, subplot_kw={"projection": "3d"})
    for row, cat in zip(axes, cats, strict=True):
        run, data, kept = best[cat]
        detector = TeacherDetector(run, channels=kept)
        shapes = list(load_category(data, cat, split="test").shapes)[:shapes_per_category]
        for ax, shape in zip(row, shapes, strict=False):
            kp = detector.detect(shape.points)
            p = shape.points
            ax.scatter(p[:, 0], p[:, 2], p[:, 1], s=0.4, c="0.7")
            gt = shape.keypoints_xyz
            ax.scatter(gt[:, 0], gt[:, 2], gt[:, 1], s=40, marker="x", c="k", label="annotated")
            for c, point in zip(kept, kp, strict=True):
                ax.scatter([point[0]], [point[2]], [point[1]], s=50, label=f"ch {c}")
            ax.set_title(f"{cat} {shape.model_id[-12:]}", fontsize=8)
            ax.set_axis_off()
        row[0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    save_figure(fig, path)


def _table(results: dict) -> list[str]:
    lines = [
        "| category | K | seed | epochs | kept channels | test canonical mIoU / DAS | all channels mIoU | separation: kept (closest pair) / all | best epoch | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cat in sorted(results):
        for r in sorted(results[cat], key=lambda x: (x["k"], x["epochs"], x["run"])):
            seed = r["run"].split("_")[1][1:]
            lines.append(
                f"| {cat} | {r['k']} | {seed} | {r['epochs']} | {r['kept']} | {100 * r['test_miou']:.1f} / {100 * r['test_das']:.1f} | "
                f"{100 * r['test_miou_all_channels']:.1f} | {r['test_separation']:.3f} {tuple(r['closest_pair'])} / {r['test_separation_all']:.3f} | {r['best_epoch'] + 1} | {r['seconds']:.0f} |"
            )
    return lines


def _seed_spread(results: dict) -> list[str]:
    lines = ["| category | K | epochs | seeds | test mIoU mean | min | max |", "|---|---|---|---|---|---|---|"]
    for cat in sorted(results):
        groups: dict[tuple[int, int], list[float]] = {}
        for r in results[cat]:
            groups.setdefault((r["k"], r["epochs"]), []).append(100 * r["test_miou"])
        for (k, e), values in sorted(groups.items()):
            if len(values) > 1:
                lines.append(f"| {cat} | {k} | {e} | {len(values)} | {np.mean(values):.1f} | {min(values):.1f} | {max(values):.1f} |")
    return lines


def _id_table(results: dict) -> list[str]:
    from useek.data.categories import get_category

    lines = ["| category | best run | annotated id: recall % (median distance of the nearest kept channel, % of span) |", "|---|---|---|"]
    for cat in sorted(results):
        r = max(results[cat], key=lambda x: x["test_miou"])
        names = get_category(cat).keypoint_names
        cells = ", ".join(f"{i} {names.get(int(i), '')}: {100 * v:.0f} ({100 * r['id_median_distance'][i]:.0f})" for i, v in r["id_recall"].items())
        lines.append(f"| {cat} | {r['run']} | {cells} |")
    return lines


def report(args: argparse.Namespace) -> None:
    from useek.provenance import script_provenance

    meta = script_provenance(sys.argv)  # before any output is written: they would make the tree dirty
    torch.set_num_threads(args.threads)
    roots = args.data
    results: dict[str, list[dict]] = {}
    for cat_dir in sorted(p for p in args.runs.iterdir() if p.is_dir()):
        if cat_dir.name not in roots:
            continue
        for run in sorted(cat_dir.iterdir()):
            if RUN_NAME.match(run.name) and (run / "log.csv").is_file() and (run / "model.safetensors").is_file():
                results.setdefault(cat_dir.name, []).append(evaluate_run(run, roots[cat_dir.name], cat_dir.name))
                print(f"{cat_dir.name}/{run.name}: {100 * results[cat_dir.name][-1]['test_miou']:.1f}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    _plot_curves(results, args.out / "curves.png")
    _plot_loss_terms(results, args.out / "loss_terms.png")
    best = {}
    for cat, rs in results.items():
        r = max(rs, key=lambda x: x["test_miou"])
        best[cat] = (args.runs / cat / r["run"], roots[cat], r["kept"])
    _plot_channels(best, args.out / "channels.png")
    (args.out / "results.json").write_text(json.dumps({**meta, "results": results}, indent=1))
    text = [
        "# Teacher diagnosis: seeds, K and training length",
        "",
        f"Command: `{meta['command']}`  ",
        f"Code version {meta['code_version']}. Test split, canonical clouds, seed 0 protocol; the kept channels are the best "
        "on the validation split by hit rate. Separation: the smallest mean distance between two kept channels' keypoints (and "
        f"between any two channels) on the test clouds, unit-sphere units; below {COLLAPSE_SEPARATION} two channels share one part. Wall time: logged epoch seconds, one thread.",
        "",
        *_table(results),
        "",
        "## Run-to-run spread",
        "",
        *_seed_spread(results),
        "",
        "## Which annotated parts the best run finds (test split, canonical)",
        "",
        *_id_table(results),
        "",
        "Curves: `curves.png` (validation mIoU of the kept channels, separation, validation loss per epoch); "
        "`loss_terms.png` (Skeleton Merger loss terms of the longest run); `channels.png` (where the best run's kept "
        "channels land on three test shapes; crosses: annotated keypoints).",
        "",
    ]
    (args.out / "table.md").write_text("\n".join(text))
    print("\n".join(text))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--data", type=Path, required=True)
    t.add_argument("--category", required=True)
    t.add_argument("--runs", type=Path, required=True)
    t.add_argument("--k", type=int, required=True)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--epochs", type=int, nargs="+", default=[15])
    t.add_argument("--threads", type=int, default=1)
    r = sub.add_parser("report")
    r.add_argument("--runs", type=Path, required=True)
    r.add_argument("--data", action="append", required=True, type=category_path, help="CATEGORY=ROOT, repeated")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.command == "report":
        try:
            args.data = unique_pairs(args.data, "--data")
        except ValueError as exc:
            ap.error(str(exc))
    train(args) if args.command == "train" else report(args)


if __name__ == "__main__":
    main()
