"""The shipped mug and airplane students on real ShapeNet shapes, under SE(3), beside their
procedural test split.

The real shapes are the ShapeNet meshes of ``--root`` (``../shared/data/real_objects``) that
KeypointNet annotates (three mugs, one airplane); their annotations (``--keypointnet``) give the
keypoints' ``xyz`` in the mesh's frame. Each mesh is sampled as KeypointNet's clouds are: points
uniform on the surface (seeded, 20,000), farthest-point sampled down to 2048 with the annotated
keypoints among them (a KeypointNet cloud holds its keypoints as points). Each shape is scored in
``--poses`` random SE(3) poses (the protocol's seeded transforms), mIoU pooled over them; the
procedural column is the shipped model's own card (``metrics.json``: its test split, seed 0).

    python benchmarks/real_shapes_keypoints.py --root ../shared/data/real_objects --keypointnet ../shared/data/keypointnet \
        --out docs/results/keypoints/real_shapes
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

#: (category, the real_objects folder of each annotated ShapeNet mesh)
SHAPES = (
    ("mug", "mug/shapenet_1d18255a"),
    ("mug", "mug/shapenet_3143a4ac"),
    ("mug", "mug/shapenet_c39fb750"),
    ("airplane", "airplane/shapenet_d605a53c"),
)
#: Surface samples drawn before farthest-point sampling to the cloud size.
DENSE_SAMPLES = 20000


def annotated_shape(category: str, mesh_folder: Path, annotations: list[dict[str, Any]], n_points: int = 2048, seed: int = 0):
    """The :class:`~useek.data.records.KeypointShape` of one annotated ShapeNet mesh: its cloud
    sampled as described in the module docstring, keypoints of the category's evaluated ids.

    Raises:
        ValueError: the mesh is not annotated, or an evaluated id is missing or repeated.
    """
    import trimesh

    from useek.data.categories import get_category
    from useek.data.records import KeypointShape
    from useek.geometry.sampling import farthest_point_sampling

    prefix = mesh_folder.name.split("_", 1)[1]
    entries = [a for a in annotations if a["model_id"].startswith(prefix)]
    if len(entries) != 1:
        raise ValueError(f"{mesh_folder}: {len(entries)} KeypointNet annotations start with {prefix!r} (want one)")
    entry = entries[0]
    cat = get_category(category)
    ids = [int(i) for i in cat.eval_semantic_ids]
    by_id: dict[int, list[list[float]]] = {}
    for kp in entry["keypoints"]:
        by_id.setdefault(int(kp["semantic_id"]), []).append(kp["xyz"])
    bad = [i for i in ids if len(by_id.get(i, [])) != 1]
    if bad:
        raise ValueError(f"{mesh_folder}: evaluated ids {bad} are not annotated exactly once")
    keypoints = np.asarray([by_id[i][0] for i in ids], dtype=np.float64)
    mesh = trimesh.load(mesh_folder / "model_normalized.obj", force="mesh", process=False)
    dense, _ = trimesh.sample.sample_surface(mesh, DENSE_SAMPLES, seed=seed)
    chosen = np.asarray(dense)[farthest_point_sampling(np.asarray(dense), n_points - len(ids))]
    points = np.concatenate([chosen, keypoints]).astype(np.float32)
    return KeypointShape(entry["class_id"], entry["model_id"], points, np.asarray(ids), np.arange(len(chosen), len(points)), keypoints.astype(np.float32))


def real_shapes_table(results: dict[str, Any]) -> str:
    lines = [
        "# Shipped students on real ShapeNet shapes (KeypointNet annotations), under SE(3)",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; each shape in {results['poses']} random SE(3) poses (seed {results['seed']}), mIoU / DAS % pooled over them;",
        "the procedural column is the shipped model's card (its procedural test split, seed 0).",
        "",
        "| category | shape (ShapeNet model id) | mIoU / DAS % | shipped student on its procedural test split |",
        "|---|---|---|---|",
    ]
    for row in results["rows"]:
        lines.append(f"| {row['category']} | {row['model_id']} | {100 * row['miou']:.1f} / {100 * row['das']:.1f} | {100 * row['procedural_miou']:.1f} / {100 * row['procedural_das']:.1f} |")
    for category, pooled in results["pooled"].items():
        lines.append(f"| {category} | all {pooled['shapes']} pooled | {100 * pooled['miou']:.1f} / {100 * pooled['das']:.1f} | |")
    lines += ["", "One shape's DAS over its own poses is 100 for an exactly equivariant detector; the pooled rows' DAS compares shapes.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="the real objects (../shared/data/real_objects)")
    parser.add_argument("--keypointnet", type=Path, required=True, help="the KeypointNet root with annotations/ (../shared/data/keypointnet)")
    parser.add_argument("--out", type=Path, default=Path("docs/results/keypoints/real_shapes"))
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from useek.baselines.useek_method import DetectorMethod
    from useek.detector import ZOO_DIR, Detector
    from useek.evaluation import evaluate_method
    from useek.provenance import script_provenance

    results: dict[str, Any] = {**script_provenance(sys.argv if argv is None else ["benchmarks/real_shapes_keypoints.py", *argv]), "poses": args.poses, "seed": args.seed, "rows": [], "pooled": {}}
    by_category: dict[str, list] = {}
    for category, folder in SHAPES:
        annotations = json.loads((args.keypointnet / "annotations" / f"{category}.json").read_text())
        by_category.setdefault(category, []).append(annotated_shape(category, args.root / folder, annotations, seed=args.seed))
    for category, shapes in by_category.items():
        method = DetectorMethod(Detector.load(category, category=category))
        card = json.loads((ZOO_DIR / category / "metrics.json").read_text())
        for shape in shapes:
            r = evaluate_method(method, [shape] * args.poses, category, "real", args.seed)
            results["rows"].append({"category": category, "model_id": shape.model_id, "miou": r.miou, "das": r.das, "procedural_miou": card["miou"], "procedural_das": card["das"]})
        pooled = evaluate_method(method, [s for s in shapes for _ in range(args.poses)], category, "real", args.seed)
        results["pooled"][category] = {"shapes": len(shapes), "miou": pooled.miou, "das": pooled.das}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "table.md").write_text(real_shapes_table(results))
    print(real_shapes_table(results))


if __name__ == "__main__":
    main()
