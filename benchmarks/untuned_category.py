"""A real category the registry does not know: the KeypointNet bathtubs under a new name and synset id.

    .venv/bin/python benchmarks/untuned_category.py --real ../shared/data/keypointnet --out ../data/untuned --name tub --class-id 92808440
    useek pipeline --data ../data/untuned --category tub --out runs/untuned_tub

Only bathtub has enough real clouds here, and the registry tunes it (ids 8-11, K 8). This writes a
root outside the repository where the same shapes are a category nobody tuned: the annotation
file renamed and its class id changed, the split lines rewritten, and the clouds linked (not
copied) from ``--real``. The pipeline then applies its rules (evaluated ids annotated exactly
once on 95 % of the shapes, K twice their number within 4..16).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--name", default="tub")
    ap.add_argument("--class-id", default="92808440")
    ap.add_argument("--source", default="bathtub")
    args = ap.parse_args()

    from useek.data.categories import get_category

    old = get_category(args.source).class_id
    entries = json.loads((args.real / "annotations" / f"{args.source}.json").read_text())
    for e in entries:
        e["class_id"] = args.class_id
    (args.out / "annotations").mkdir(parents=True, exist_ok=True)
    (args.out / "annotations" / f"{args.name}.json").write_text(json.dumps(entries))
    (args.out / "pcds").mkdir(exist_ok=True)
    link = args.out / "pcds" / args.class_id
    if not link.exists():
        link.symlink_to((args.real / "pcds" / old).resolve(), target_is_directory=True)
    (args.out / "splits").mkdir(exist_ok=True)
    for split in ("train", "val", "test"):
        lines = [ln.replace(f"{old}-", f"{args.class_id}-") for ln in (args.real / "splits" / f"{split}.txt").read_text().splitlines() if ln.startswith(f"{old}-")]
        (args.out / "splits" / f"{split}.txt").write_text("\n".join(lines) + "\n")
    print(f"{args.out}: {len(entries)} {args.source} shapes as {args.name!r} ({args.class_id})")


if __name__ == "__main__":
    main()
