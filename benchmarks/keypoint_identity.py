"""Keypoints of every shipped model on fixed test clouds, saved once and compared later.

A refactor of the networks' geometry (FPS, k-NN, gathers) must not move a single keypoint. This
script runs :class:`useek.Detector` of every shipped model (``src/useek/models_zoo``) on test
clouds of its category, each in its canonical pose and in a random SE(3) pose, and records the
keypoint indices and xyz, the raw logits, and the networks' neighbour indices
(``compute_invariant_indices`` for the shipped configs and ``InvariantNetConfig.fast()``, the
teacher's ``PointNet2`` ``compute_indices`` for the default config).

    # 1. reference, from the code before the change (e.g. a checkout of main):
    PYTHONPATH=OTHER_CHECKOUT/src python benchmarks/keypoint_identity.py save kp_reference.npz
    # 2. after the change, on the same clouds (read back from the file):
    PYTHONPATH=src python benchmarks/keypoint_identity.py check kp_reference.npz

Clouds: the first ``--per-model`` shapes of the test split, from ``--procedural`` (airplane,
guitar, knife, mug; 2048-point PCDs), generated procedurally for chair (seeds 0, 1, ...: there
is no chair data set on disk), and from ``--keypointnet`` for bathtub. ``save`` stores the clouds
in the file, so ``check`` needs no data and compares on exactly the same float32 inputs.
``check`` exits with 1 when any keypoint differs.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

PROCEDURAL = Path("data/procedural")  # relative to the repository, as every command takes it
KEYPOINTNET = Path("../shared/data/keypointnet")


def _test_ids(root: Path, class_id: str) -> list[str]:
    lines = (root / "splits" / "test.txt").read_text().split()
    return [ln.split("-", 1)[1] for ln in lines if ln.startswith(class_id + "-")]


def _pcd_clouds(root: Path, class_id: str, count: int) -> list[np.ndarray]:
    from useek.data.pcd import read_pcd

    out = []
    for model_id in _test_ids(root, class_id):
        path = root / "pcds" / class_id / f"{model_id}.pcd"
        if path.is_file():
            out.append(np.asarray(read_pcd(path), dtype=np.float32))
        if len(out) == count:
            break
    if len(out) < count:
        raise SystemExit(f"only {len(out)} test clouds of {class_id} under {root}")
    return out


def _procedural_clouds(category: str, count: int) -> list[np.ndarray]:
    from useek.data.synthetic import generate_shape, sample_annotated_cloud

    out = []
    for seed in range(count):
        record, _ = sample_annotated_cloud(generate_shape(category, seed), 2048, seed=seed)
        out.append(np.asarray(record.points, dtype=np.float32))
    return out


def _clouds(category: str, class_id: str, count: int, procedural: Path, keypointnet: Path) -> list[np.ndarray]:
    if category == "chair":
        return _procedural_clouds("chair", count)
    if (procedural / "pcds" / class_id).is_dir():
        return _pcd_clouds(procedural, class_id, count)
    return _pcd_clouds(keypointnet, class_id, count)


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return T


def make_clouds(args: argparse.Namespace) -> dict[str, np.ndarray]:
    from useek.detector import Detector, shipped_models

    rng = np.random.default_rng(1234)
    data: dict[str, np.ndarray] = {}
    for name in shipped_models():
        det = Detector.load(name)
        class_id = str(det.config.get("class_id", ""))
        if not class_id:
            from useek.data.categories import get_category

            class_id = get_category(det.category).class_id
        base = _clouds(det.category, class_id, args.per_model, args.procedural, args.keypointnet)
        clouds = []
        for P in base:
            T = _random_pose(rng)
            clouds.append(P)
            clouds.append((P.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32))
        data[f"{name}/clouds"] = np.stack(clouds)
    return data


def run_outputs(clouds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Everything compared, per model: keypoints, logits and neighbour indices."""
    from useek.detector import Detector
    from useek.models.config import PointNet2Config
    from useek.models.invariant import InvariantNetConfig, compute_invariant_indices
    from useek.models.pointnet2 import compute_indices

    torch.set_num_threads(1)
    out: dict[str, np.ndarray] = {}
    for key, C in clouds.items():
        name = key.split("/")[0]
        det = Detector.load(name)
        kps = [det.detect(P) for P in C]
        out[f"{name}/kp_indices"] = np.stack([k.indices for k in kps])
        out[f"{name}/kp_xyz"] = np.stack([k.xyz for k in kps])
        X = torch.from_numpy(C)
        with torch.no_grad():
            out[f"{name}/logits"] = det.model(X).numpy()
        for label, cfg in (("shipped", det.model.config), ("fast", InvariantNetConfig.fast())):
            ind = compute_invariant_indices(X, cfg)
            for li, c in enumerate(ind.centres):
                out[f"{name}/inv_{label}/centres{li}"] = c.numpy()
            for k, v in ind.neighbors.items():
                out[f"{name}/inv_{label}/{k}"] = v.numpy()
        pind = compute_indices(X[:8], PointNet2Config())
        for li, c in enumerate(pind.centres):
            out[f"{name}/pn2/centres{li}"] = c.numpy()
            out[f"{name}/pn2/interp{li}"] = pind.interp[li].numpy()
            for si, g in enumerate(pind.groups[li]):
                out[f"{name}/pn2/groups{li}_{si}"] = g.numpy()
        print(f"{name}: {len(C)} clouds", flush=True)
    return out


def compare(ref: dict[str, np.ndarray], new: dict[str, np.ndarray]) -> bool:
    names = sorted({k.split("/")[0] for k in ref if k.endswith("/kp_indices")})
    ok = True
    print(f"{'model':<10} {'clouds':>6} {'keypoints':>18} {'logits':>22} {'neighbour indices':>20}")
    for name in names:
        n = len(ref[f"{name}/kp_indices"])
        same_kp = np.array_equal(ref[f"{name}/kp_indices"], new[f"{name}/kp_indices"]) and np.array_equal(
            ref[f"{name}/kp_xyz"], new[f"{name}/kp_xyz"]
        )
        diff_clouds = int(
            (
                (ref[f"{name}/kp_indices"] != new[f"{name}/kp_indices"]).any(axis=1)
                | (ref[f"{name}/kp_xyz"] != new[f"{name}/kp_xyz"]).any(axis=(1, 2))
            ).sum()
        )
        dl = float(np.abs(ref[f"{name}/logits"].astype(np.float64) - new[f"{name}/logits"]).max())
        idx_keys = [k for k in ref if k.startswith(f"{name}/") and ("/inv_" in k or "/pn2/" in k)]
        bad_idx = [k for k in idx_keys if k not in new or not np.array_equal(ref[k], new[k])]
        kp_txt = "identical" if same_kp else f"{diff_clouds} differ"
        lg_txt = "bit-identical" if dl == 0.0 else f"max |diff| {dl:.2e}"
        ix_txt = f"{len(idx_keys) - len(bad_idx)}/{len(idx_keys)} equal"
        print(f"{name:<10} {n:>6} {kp_txt:>18} {lg_txt:>22} {ix_txt:>20}")
        for k in bad_idx:
            print(f"    differs: {k}")
        ok &= same_kp
    return ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=["save", "check"])
    ap.add_argument("file", type=Path)
    ap.add_argument("--per-model", type=int, default=20, help="test shapes per model (each in 2 poses)")
    ap.add_argument("--procedural", type=Path, default=PROCEDURAL)
    ap.add_argument("--keypointnet", type=Path, default=KEYPOINTNET)
    args = ap.parse_args()
    import useek

    print(f"useek from {Path(useek.__file__).parent}")
    if args.mode == "save":
        clouds = make_clouds(args)
        out = run_outputs(clouds)
        np.savez_compressed(args.file, **clouds, **out)
        print(f"wrote {args.file}")
        return
    with np.load(args.file) as f:
        ref = {k: f[k] for k in f.files}
    clouds = {k: v for k, v in ref.items() if k.endswith("/clouds")}
    new = run_outputs(clouds)
    ok = compare(ref, new)
    total = sum(len(v) for v in clouds.values())
    print(f"{'ALL IDENTICAL' if ok else 'KEYPOINTS DIFFER'}: {len(clouds)} models, {total} clouds")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
