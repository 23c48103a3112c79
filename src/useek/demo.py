"""The README's main job: unseen procedural shapes in random SE(3) poses, keypoints detected,
mIoU printed, a picture written."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from useek.data.categories import get_category
from useek.data.records import KeypointShape
from useek.evaluation.protocol import EvaluationResult, evaluate_method
from useek.evaluation.registry import build_method
from useek.visualization import plot_keypoint_grid

#: Demo shapes use seeds from this offset on, far from those of generated data sets.
DEMO_SEED_OFFSET = 900_000_000


@dataclass
class DemoResult:
    """The evaluation of one category in the demo and the picture it wrote."""

    category: str
    result: EvaluationResult
    picture: Path


def unseen_shapes(category: str, count: int, seed: int = 0) -> list[KeypointShape]:
    """``count`` freshly generated shapes of ``category`` restricted to its evaluation ids."""
    from useek.data.synthetic import generate_shape, sample_annotated_cloud

    cat = get_category(category)
    shapes = []
    for i in range(count):
        shape_seed = DEMO_SEED_OFFSET + seed * 10_000 + i
        record, _ = sample_annotated_cloud(generate_shape(category, shape_seed), seed=shape_seed)
        selected = record.select(cat.eval_semantic_ids)
        if selected is None:  # generators always place every id; guard anyway
            raise RuntimeError(f"generated {category} seed {shape_seed} lacks evaluation keypoints")
        shapes.append(selected)
    return shapes


def run_demo_category(
    category: str, method: str, count: int, out_dir: Path, seed: int = 0, **method_options: object
) -> DemoResult:
    """Detect keypoints on ``count`` unseen shapes in random poses and plot the first eight."""
    shapes = unseen_shapes(category, count, seed)
    detector = build_method(method, category, **method_options)
    result = evaluate_method(detector, shapes, category, split="demo", seed=seed)
    moved = [s.points @ T[:3, :3].T + T[:3, 3] for s, T in zip(shapes, result.transforms)]
    shown = min(8, count)
    picture = plot_keypoint_grid(
        moved[:shown],
        list(result.pred[:shown]),
        Path(out_dir) / f"{category}_{method}.png",
        titles=[f"{s.model_id}" for s in shapes[:shown]],
        ground_truth=list(result.gt[:shown]),
        suptitle=f"{method} on unseen {category}s in random SE(3) poses: mIoU {100 * result.miou:.1f}%"
        " (dots: prediction by channel, x: ground truth)",
    )
    return DemoResult(category=category, result=result, picture=picture)



@dataclass
class ManipulationDemoResult:
    """Episodes of the manipulation part of the demo and their pictures."""

    summary: dict
    pictures: list[Path]


def run_manipulation_demo(out_dir: Path, episodes: int = 8, seed: int = 0, method: str = "useek", workers: int = 1) -> ManipulationDemoResult:
    """One demo airplane, ``episodes`` unseen procedural airplanes in random SE(3) poses, each
    picked and placed by the Panda with the demo's grasp transferred by ``method``; an animation
    (GIF) of the first episode and a picture strip of each other one."""
    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.runner import plan_episodes, run_episodes

    out_dir = Path(out_dir)
    data = out_dir / "sim_data"
    # 5 shapes per test instance keep at least `episodes` in the 20 % test split
    generate_dataset("airplane", max(10, 5 * episodes), data, seed=DEMO_SEED_OFFSET + seed, workers=1, progress=False)
    configs = plan_episodes("airplane", method, data, episodes, seed)
    pictures = [out_dir / f"pick_and_place_{c.episode}.{'gif' if c.episode == 0 else 'png'}" for c in configs]
    from dataclasses import replace

    configs = [replace(c, record=str(p)) for c, p in zip(configs, pictures)]
    summary = run_episodes(configs, out_dir / "pick_and_place", workers=workers, progress=False)
    return ManipulationDemoResult(summary, [p for p in pictures if p.is_file()])
