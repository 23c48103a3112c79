"""A folder of plain meshes against the same shapes in KeypointNet format (not part of the tests).

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/objects_folder.py --work runs/objects_bench \\
        --test-data data/procedural --count 100 --out docs/results/objects_folder

1. ``useek generate --category airplane --count 100`` (seed 11) into ``WORK/gen``: a
   KeypointNet-format root with meshes;
2. every shape's ``mesh.obj`` copied to ``WORK/meshes/`` (no annotations, no splits);
3. ``useek pipeline --objects WORK/meshes --name plane_objects --keypoints 5`` (the airplane's K, so
   that both detectors output five keypoints) and ``useek pipeline --data WORK/gen --category
   airplane``, both with the default settings (three teacher seeds), timed;
4. both students scored against the annotations of ``--test-data``'s airplane test split (other
   shapes than the 100, seed 0, random SE(3)), the same protocol as every keypoint table.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--test-data", type=Path, required=True)
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch
    from rich.console import Console

    from useek.data.categories import get_category
    from useek.data.keypointnet import load_category
    from useek.data.synthetic.dataset import generate_dataset
    from useek.evaluation import build_method, evaluate_method
    from useek.pipeline import PipelineSettings, run_pipeline
    from useek.provenance import portable_path, script_provenance

    torch.set_num_threads(args.threads)
    console = Console()
    gen, meshes = args.work / "gen", args.work / "meshes"
    if not (gen / "annotations" / "airplane.json").is_file():
        generate_dataset("airplane", args.count, gen, seed=11, workers=1, progress=False)
    meshes.mkdir(parents=True, exist_ok=True)
    for d in sorted((gen / "meshes" / get_category("airplane").class_id).iterdir()):
        shutil.copy(d / "mesh.obj", meshes / f"{d.name}.obj")
    runs = {
        "objects folder (.obj meshes)": PipelineSettings(
            data=args.work / "run_objects" / "objects", category="plane_objects", out=args.work / "run_objects", objects=meshes, keypoints=5,
            progress=False,
        ),
        "KeypointNet format": PipelineSettings(data=gen, category="airplane", out=args.work / "run_keypointnet", progress=False),
    }
    test = list(load_category(args.test_data, "airplane", split="test").shapes)
    rows = []
    for label, settings in runs.items():
        t0 = time.perf_counter()
        run_pipeline(settings, console)
        seconds = time.perf_counter() - t0
        student = Path(settings.out) / "student"
        result = evaluate_method(build_method("useek", settings.category, model=str(student)), test, "airplane", "test", 0, True)
        from useek.training.curves import read_log

        train_s = sum(sum(r["seconds"] for r in read_log(d)) for d in sorted(Path(settings.out).glob("teacher*")) + [student] if (d / "log.csv").is_file())
        rows.append({"path": label, "train_shapes": args.count, "wall_s": seconds, "training_s": train_s, "miou": result.miou, "das": result.das, "run": portable_path(settings.out)})
        console.print(f"{label}: mIoU {100 * result.miou:.1f}, DAS {100 * result.das:.1f}, {seconds:.0f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    meta = script_provenance(sys.argv, Path(sys.executable).name)
    (args.out / "results.json").write_text(json.dumps({**meta, "test_shapes": len(test), "rows": rows}, indent=1))
    lines = [
        "# Own objects (plain meshes) against the KeypointNet-format path",
        "",
        f"Command: `{meta['command']}`  ",
        f"Code version {meta['code_version']}. {args.count} generated airplanes (seed 11) trained both ways with the default settings "
        "(three teacher seeds, the best kept); "
        f"both students scored on {len(test)} other airplanes (`{portable_path(args.test_data)}` test split), random SE(3), seed 0. "
        "Training time: the teacher and student epochs of the runs' logs; wall time: this invocation of the whole pipeline "
        f"(objects read, teacher, labels, student, its own evaluation; stages finished by an earlier invocation are reused), {args.threads} threads.",
        "",
        "| path | training shapes | mIoU / DAS (%) | training time (min) | wall time of this invocation (min) |",
        "|---|---|---|---|---|",
        *[f"| {r['path']} | {r['train_shapes']} | {100 * r['miou']:.1f} / {100 * r['das']:.1f} | {r['training_s'] / 60:.1f} | {r['wall_s'] / 60:.1f} |" for r in rows],
        "",
    ]
    (args.out / "table.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
