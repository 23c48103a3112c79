"""The keypoint benchmark report: ``table.md``, ``results.json``, ``curves.png``, ``qualitative.png``.

Input is the results dictionary built by :func:`useek.benchmark.keypoints.run_keypoint_benchmark`
(``categories -> {data, n_test, rows -> metrics, ablations, stage_seconds}``, ``paper_miou``,
``row_labels``, ``timings_seconds``, optional ``real_airplanes``); nothing here trains or evaluates.
Labels and paper numbers are those the results recorded; which rows are baselines comes from
the row table :data:`useek.benchmark.rows.KEYPOINT_ROWS`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from useek.benchmark.rows import KEYPOINT_ROWS
from useek.io import atomic_write_json, atomic_write_text

Panel = tuple[np.ndarray, np.ndarray, np.ndarray]


def _pct(value: float | None) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{100 * value:.1f}"


def _miou_table(results: Mapping[str, Any]) -> list[str]:
    cats = list(results["categories"])
    labels, paper = results["row_labels"], results["paper_miou"]
    head = ["method"]
    for c in cats:
        entry = results["categories"][c]
        head.append(f"{c} ({entry['data']}, n={entry['n_test']})")
        if any(c in paper[r] for r in paper):
            head.append(f"{c}: paper")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = [r for r in labels if any(r in results["categories"][c]["rows"] for c in cats)]
    for row in rows:
        cells = [labels[row]]
        for c in cats:
            m = results["categories"][c]["rows"].get(row)
            cells.append(f"{_pct(m['miou'])} / {_pct(m['das'])}" if m else "-")
            if any(c in paper[r] for r in paper):
                p = paper.get(row, {}).get(c)
                cells.append("-" if p is None else f"{p:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _margins(results: Mapping[str, Any]) -> list[str]:
    """USEEK against the best baseline under SE(3) and against the canonical teacher."""
    baselines = [row.key for row in KEYPOINT_ROWS if row.baseline]
    lines = ["| category | USEEK | best baseline under SE(3) | margin | teacher canonical | USEEK - teacher canonical | USEEK / Skeleton Merger |", "|---|---|---|---|---|---|---|"]
    for c, entry in results["categories"].items():
        rows = entry["rows"]
        if "useek" not in rows:
            continue
        u = rows["useek"]["miou"]
        present = [b for b in baselines if b in rows]
        best = max(present, key=lambda b: rows[b]["miou"]) if present else None
        best_txt = f"{results['row_labels'][best]} {_pct(rows[best]['miou'])}" if best else "-"
        margin = f"{100 * (u - rows[best]['miou']):+.1f}" if best else "-"
        tc = rows.get("teacher_canonical", {}).get("miou")
        gap = "-" if tc is None else f"{100 * (u - tc):+.1f}"
        sm = rows.get("skeleton_merger", {}).get("miou")
        ratio = "-" if not sm else f"{u / sm:.1f}x"
        lines.append(f"| {c} | {_pct(u)} | {best_txt} | {margin} | {_pct(tc)} | {gap} | {ratio} |")
    return lines


def _time_table(results: Mapping[str, Any]) -> list[str]:
    cats = list(results["categories"])
    labels = results["row_labels"]
    lines = ["| method | " + " | ".join(cats) + " |", "|---|" + "---|" * len(cats)]
    for row in labels:
        if not any(row in results["categories"][c]["rows"] for c in cats):
            continue
        cells = []
        for c in cats:
            m = results["categories"][c]["rows"].get(row)
            cells.append("-" if m is None else f"{1000 * m['seconds_per_cloud']:.1f}")
        lines.append(f"| {labels[row]} | " + " | ".join(cells) + " |")
    return lines


def _ablation_tables(results: Mapping[str, Any]) -> list[str]:
    cats = [c for c, e in results["categories"].items() if "ablations" in e]
    if not cats:
        return []
    out: list[str] = []
    for key, title in (("points", "input points (FPS)"), ("nms_radius", "NMS radius (unit-sphere units)")):
        values = list(results["categories"][cats[0]]["ablations"][key])
        out += [f"USEEK mIoU / DAS (%) against {title}:", "", f"| {key} | " + " | ".join(cats) + " |", "|---|" + "---|" * len(cats)]
        for v in values:
            cells = []
            for c in cats:
                m = results["categories"][c]["ablations"][key].get(v)
                cells.append("-" if m is None else f"{_pct(m['miou'])} / {_pct(m['das'])}")
            out.append(f"| {v} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _training_ablation_tables(results: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for c, entry in results["categories"].items():
        found = entry.get("training_ablations")
        if not found:
            continue
        out += [
            f"USEEK on {c}, students trained {found['epochs']} epochs each (the baseline too):",
            "",
            "| variant | negatives per positive | label threshold | expansion | mIoU | DAS |",
            "|---|---|---|---|---|---|",
        ]
        for name, m in found["variants"].items():
            out.append(f"| {name} | {m['negatives']:g} | {m['threshold']:g} | {m['expansion']:g} | {_pct(m['miou'])} | {_pct(m['das'])} |")
        out.append("")
    return out


def _timings(results: Mapping[str, Any]) -> list[str]:
    lines = ["| category | stage | seconds |", "|---|---|---|"]
    for c, entry in results["categories"].items():
        for stage, sec in entry.get("stage_seconds", {}).items():
            lines.append(f"| {c} | {stage} | {sec:.0f} |")
        t = results["timings_seconds"].get(c, {})
        for stage in ("data", "evaluation", "total"):
            if stage in t:
                lines.append(f"| {c} | {stage} (this run) | {t[stage]:.0f} |")
    lines.append(f"| all | whole benchmark (this run) | {results['timings_seconds'].get('total', float('nan')):.0f} |")
    return lines


def keypoint_table_markdown(results: Mapping[str, Any]) -> str:
    """The report's ``table.md``."""
    s = results["settings"]
    lines = [
        "# Keypoint benchmark: mIoU / DAS (%) under random SE(3)",
        "",
        f"Command: `{results.get('command') or 'useek benchmark keypoints'}`  ",
        f"Code version {results['code_version']}, seed {s['seed']}, threshold 0.1 x the longest canonical span.",
        "Columns marked *procedural* are this project's procedural shapes, not ShapeNet: compare their ranking",
        "with the paper's, not their values. *real* columns are KeypointNet's own clouds.",
        "",
        *_miou_table(results),
        "",
        "## USEEK against the baselines",
        "",
        *_margins(results),
        "",
        "## Inference time per cloud (ms, this machine, same run)",
        "",
        *_time_table(results),
        "",
    ]
    real = results.get("real_airplanes")
    if real:
        lines += [
            f"## Real-shape transfer: trained on procedural airplanes, tested on the {real['n']} real KeypointNet airplanes",
            "",
            "| method | mIoU | DAS |",
            "|---|---|---|",
            *[f"| {results['row_labels'][r]} | {_pct(m['miou'])} | {_pct(m['das'])} |" for r, m in real["rows"].items()],
            "",
        ]
    ablations = _ablation_tables(results) + _training_ablation_tables(results)
    if ablations:
        lines += ["## Ablations (USEEK)", "", *ablations]
    lines += ["## Where the time goes", "", *_timings(results), ""]
    return "\n".join(lines)


def plot_curves(results: Mapping[str, Any], path: Path) -> Path:
    """``curves.png``: mIoU against the threshold per category, one line per method."""
    from useek.visualization import pyplot

    plt = pyplot()
    cats = list(results["categories"])
    cols = min(3, len(cats))
    rows = int(np.ceil(len(cats) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, c in zip(axes.flat, cats):
        entry = results["categories"][c]
        for row, m in entry["rows"].items():
            curve = m["threshold_curve"]
            ax.plot(curve["factors_of_longest_span"], [100 * v for v in curve["miou"]], label=results["row_labels"][row])
        ax.axvline(0.1, color="0.7", lw=0.8, ls="--")
        ax.set_title(f"{c} ({entry['data']})", fontsize=9)
        ax.set_xlabel("threshold / longest canonical span", fontsize=8)
        ax.set_ylabel("mIoU (%)", fontsize=8)
        ax.set_ylim(0, 100)
    for ax in list(axes.flat)[len(cats) :]:
        ax.set_axis_off()
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    from useek.visualization import save_figure

    return save_figure(fig, path)


def plot_qualitative(panels: Mapping[str, Sequence[Panel]], path: Path) -> Path:
    """``qualitative.png``: per category (one row each) several test instances in random SE(3)
    poses with USEEK's keypoints coloured by channel and the ground truth as black crosses."""
    from useek.visualization import plot_keypoint_grid

    columns = min(len(v) for v in panels.values())
    if columns == 0:
        raise ValueError("no instances to plot")
    clouds, keypoints, gts, titles = [], [], [], []
    for c, items in panels.items():
        for i, (cloud, kp, gt) in enumerate(items[:columns]):
            clouds.append(cloud)
            keypoints.append(kp)
            gts.append(gt)
            titles.append(f"{c} #{i}")
    return plot_keypoint_grid(
        clouds, keypoints, path, titles, gts, columns=columns, suptitle="USEEK keypoints under random SE(3) (crosses: ground truth)"
    )


def write_keypoint_report(results: Mapping[str, Any], out: Path, panels: Mapping[str, Sequence[Panel]] | None = None) -> list[Path]:
    """Write ``results.json``, ``table.md``, ``curves.png`` and (with ``panels``)
    ``qualitative.png`` into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "results.json", out / "table.md"]
    atomic_write_json(written[0], results, default=float)
    atomic_write_text(written[1], keypoint_table_markdown(results))
    written.append(plot_curves(results, out / "curves.png"))
    if panels:
        written.append(plot_qualitative(panels, out / "qualitative.png"))
    return written


__all__ = ["keypoint_table_markdown", "plot_curves", "plot_qualitative", "write_keypoint_report"]
