"""Pictures of clouds with keypoints coloured by channel (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` to ``path`` (its folder created), close it, return the path."""
    plt = pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def channel_colors(k: int) -> np.ndarray:
    """``k`` distinct RGBA colours, one per keypoint channel."""
    plt = pyplot()
    cmap = plt.get_cmap("tab10" if k <= 10 else "tab20")
    return np.array([cmap(i % cmap.N) for i in range(k)])


def _draw(ax, points: np.ndarray, keypoints: np.ndarray, gt: np.ndarray | None, title: str) -> None:
    ax.scatter(points[:, 0], points[:, 1], points[:, 2], s=1.0, c="0.6", alpha=0.35, depthshade=False)
    colors = channel_colors(len(keypoints))
    ax.scatter(keypoints[:, 0], keypoints[:, 1], keypoints[:, 2], s=60, c=colors, edgecolors="k", depthshade=False)
    if gt is not None and len(gt):
        ax.scatter(gt[:, 0], gt[:, 1], gt[:, 2], s=40, marker="x", c="k", depthshade=False)
    lo, hi = points.min(0), points.max(0)
    center, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center):
        setter(c - half, c + half)
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()


def plot_keypoint_grid(
    clouds: Sequence[np.ndarray],
    keypoints: Sequence[np.ndarray],
    path: Path,
    titles: Sequence[str] | None = None,
    ground_truth: Sequence[np.ndarray] | None = None,
    columns: int = 4,
    suptitle: str | None = None,
) -> Path:
    """Save a grid of 3D scatter plots: grey cloud, coloured predicted keypoints (channel
    colours are consistent across panels), black crosses for ground truth when given."""
    plt = pyplot()
    n = len(clouds)
    if n == 0:
        raise ValueError("no clouds to plot")
    cols = min(columns, n)
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(3.2 * cols, 3.2 * rows))
    for i in range(n):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        gt = None if ground_truth is None else np.asarray(ground_truth[i])
        title = titles[i] if titles is not None else ""
        _draw(ax, np.asarray(clouds[i]), np.asarray(keypoints[i]), gt, title)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def keypoints_html(points: np.ndarray, keypoints: np.ndarray, path: Path, title: str = "") -> Path:
    """Write an interactive 3D view (plotly, self-contained HTML) of a cloud and its keypoints."""
    import plotly.graph_objects as go

    P, K = np.asarray(points), np.asarray(keypoints)
    colors = [f"rgb({int(255 * c[0])},{int(255 * c[1])},{int(255 * c[2])})" for c in channel_colors(len(K))]
    fig = go.Figure(
        [
            go.Scatter3d(x=P[:, 0], y=P[:, 1], z=P[:, 2], mode="markers", marker={"size": 1.5, "color": "gray"}, name="cloud"),
            go.Scatter3d(
                x=K[:, 0], y=K[:, 1], z=K[:, 2], mode="markers+text", text=[str(i) for i in range(len(K))],
                marker={"size": 7, "color": colors}, name="keypoints",
            ),
        ]
    )
    fig.update_layout(title=title, scene={"aspectmode": "data"})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(str(path), include_plotlyjs=True)
    return path


def save_gif(images: Sequence[np.ndarray], captions: Sequence[str], path: Path, frame_ms: int = 100) -> Path:
    """Save RGB frames (H, W, 3 uint8) as a looping animated GIF, each with its caption drawn at
    the top left."""
    from PIL import Image, ImageDraw

    if not images:
        raise ValueError("no images to save")
    frames = []
    for img, caption in zip(images, captions):
        frame = Image.fromarray(np.asarray(img, dtype=np.uint8)).convert("RGB")
        if caption:
            draw = ImageDraw.Draw(frame)
            draw.rectangle((0, 0, frame.width, 14), fill=(255, 255, 255))
            draw.text((3, 2), caption, fill=(0, 0, 0))
        frames.append(frame.convert("P", palette=Image.Palette.ADAPTIVE))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=frame_ms, loop=0, optimize=True)
    return path


def save_image_strip(images: Sequence[np.ndarray], titles: Sequence[str], path: Path, suptitle: str = "") -> Path:
    """Save RGB images side by side with a title each (episode pictures)."""
    plt = pyplot()
    if not images:
        raise ValueError("no images to save")
    fig, axes = plt.subplots(1, len(images), figsize=(3.4 * len(images), 2.9), squeeze=False)
    for ax, img, title in zip(axes[0], images, titles):
        ax.imshow(img)
        ax.set_title(title, fontsize=8)
        ax.set_axis_off()
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)
