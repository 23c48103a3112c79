"""Where do an NDF run's descriptors grow? Per decoder layer, the mean magnitude of the demo
grasp's query descriptors on the simulator's demo views of saved episodes, and how much of the
last layer's spread over the queries lies along the direction the occupancy head reads.

    python benchmarks/ndf_layer_growth.py ../runs/obs_knife_place_demo/observations \\
        --runs baseline=../runs/ndf_base_seed0/knife --runs contrastive=../runs/ndf_contrast_seed0/knife \\
        --out docs/results/ndf/place_demo/layer_growth_knife.md

The descriptor concatenates the decoder's hidden layers and the occupancy head is a linear read
of the last. A consistency term met by growing the last layer in directions the head does not
read leaves the occupancy as it was and rules the descriptor distance; the head-direction
share (the last layer's variance over the queries along the head's weight vector, over its
total variance) and the logits' size tell that from a head that reads the growth.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from useek.baselines.ndf.model import layer_magnitudes
from useek.io import labelled_path, print_or_write, unique_pairs
from useek.provenance import portable_command


def head_direction_share(last: torch.Tensor, weight: torch.Tensor) -> float:
    """Share of the variance over the queries of the last layer's activations ``last`` (M, W)
    that lies along the occupancy head's weight vector ``weight`` (W,): 1 when they vary only
    along it, 0 when only across it.

    Raises:
        ValueError: the shapes do not match, or there are fewer than two queries.
    """
    if last.ndim != 2 or weight.shape != (last.shape[1],) or last.shape[0] < 2:
        raise ValueError(f"last {tuple(last.shape)} must be (M >= 2, W) with the weight's W {tuple(weight.shape)}")
    centred = last - last.mean(dim=0)
    total = centred.square().sum()
    if total <= 0:
        return 0.0
    return float((centred @ (weight / weight.norm())).square().sum() / total)


def run_rows(finder, files: list[Path]) -> list[dict]:
    """One row per saved episode: the first demo grasp's query descriptors on its demo view,
    their magnitude per layer, the head-direction share of the last layer, the mean |logit| and
    the head's mean |weight|."""
    widths = finder.model.config.decoder
    head = finder.model.occupancy
    rows = []
    for path in files:
        saved = np.load(path)
        names = sorted(k.split("/", 1)[1] for k in saved.files if k.startswith("demo_gripper/"))
        if not names:
            raise ValueError(f"{path}: no demo grasp (demo_gripper/*): save observations with useek sim evaluate --save-observations")
        query = finder.encode_gripper(saved[f"demo_cloud/{names[0]}"], saved[f"demo_gripper/{names[0]}"])
        last = query.target[:, -widths[-1]:]
        with torch.no_grad():
            logits = head(last).squeeze(-1)
        rows.append({
            "episode": path.stem, "layer_magnitudes": layer_magnitudes(query.target, widths).tolist(),
            "head_share": head_direction_share(last, head.weight[0].detach()), "mean_abs_logit": float(logits.abs().mean()),
            "head_weight": float(head.weight.detach().abs().mean()),
        })
    return rows


def growth_table(results: dict[str, list[dict]], command: str) -> str:
    """Means over the episodes, one line per run, the first run's magnitudes as the reference."""
    lines = [
        "# NDF descriptors per decoder layer on the demo views", "", f"Command: `{command}`", "",
        "Magnitude: mean |activation| of the demo grasp's query descriptors, per layer (first to last), and its ratio to the first run's.",
        "Head share: the last layer's variance over the queries along the occupancy head's weights, over its total variance.", "",
        "| run | episodes | magnitude per layer | ratio to the first run | head share (median) | mean abs logit (median) | head's mean abs weight |",
        "|---|---|---|---|---|---|---|",
    ]
    reference = None
    for label, rows in results.items():
        mags = np.mean([r["layer_magnitudes"] for r in rows], axis=0)
        reference = mags if reference is None else reference
        lines.append(
            f"| {label} | {len(rows)} | {' / '.join(f'{m:.3g}' for m in mags)} | {' / '.join(f'{m:.3g}' for m in mags / reference)} | "
            f"{np.median([r['head_share'] for r in rows]):.2e} | {np.median([r['mean_abs_logit'] for r in rows]):.2f} | {rows[0]['head_weight']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("observations", type=Path, help="folder of episode_XXXX.npz written by --save-observations")
    parser.add_argument("--runs", action="append", required=True, type=labelled_path, help="LABEL=PATH of an NDF run (useek ndf train --out); repeat (the last = splits); the first is the reference")
    parser.add_argument("--episodes", type=int, default=None, help="only the first N files")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, help="markdown file (default: print)")
    args = parser.parse_args()
    try:
        runs = unique_pairs(args.runs, "--runs")
    except ValueError as exc:
        parser.error(str(exc))
    from useek.baselines.ndf.pose import NDFPoseFinder

    torch.set_num_threads(args.threads)
    files = sorted(args.observations.glob("episode_*.npz"))[: args.episodes]
    if not files:
        raise SystemExit(f"{args.observations}: no episode_*.npz (write them with useek sim evaluate --save-observations N)")
    results = {}
    for label, path in runs.items():
        results[label] = run_rows(NDFPoseFinder.from_run(path), files)
    text = growth_table(results, portable_command(["python", *sys.argv]))
    print_or_write(text, args.out)


if __name__ == "__main__":
    main()
