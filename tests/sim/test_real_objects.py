"""The real objects of ../shared/data/real_objects, as declared in useek/sim/real_objects.yaml: every
declaration loads (files, axes, keypoints, convex parts) and passes an oracle episode, the proof
that a declaration is right. Skipped without the shared data."""

import dataclasses
import json

import numpy as np
import pytest

from useek.sim.scanned import REAL_OBJECTS_FILE, declared_objects, load_declared

pytest.importorskip("pybullet")

_DECLARED = declared_objects(REAL_OBJECTS_FILE)
#: episodes tried per object until one places it (a feasible pose can still fail the oracle by chance)
TRIES = 3
#: declarations the oracle does not place yet, and why (strict: one that starts to pass must leave this list)
KNOWN_FAILING = {
    "3dnet_biplane": "the rear grasp pinches the crude (221-vertex, not watertight) fuselage and the plane pivots 1.1-1.7 rad on the lift, "
    "at scale 0.36 or 0.5 and 60 or 150 g",
}


@pytest.fixture(scope="module")
def procedural_demos(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("real_objects_demos")
    for category in ("airplane", "knife", "mug"):
        generate_dataset(category, 10, root, seed=3, workers=1, progress=False)
    return root


def test_every_real_object_is_declared_with_scoring_keypoints(real_objects_root):
    decls = declared_objects(REAL_OBJECTS_FILE, real_objects_root)
    assert {d.category for d in decls.values()} == {"airplane", "knife", "mug"} and len(decls) == 18
    needed = {"airplane": (0, 2, 3, 5), "knife": (0, 1, 3), "mug": (0, 2, 4, 6, 8, 10)}
    for name, decl in decls.items():
        obj = load_declared(decl)
        assert set(needed[decl.category]) <= set(obj.keypoints), name
        extent = np.ptp(obj.surface, axis=0)
        if decl.category == "mug":  # the body fits the open fingers (8 cm)
            assert min(extent[0], extent[2]) < 0.075, (name, extent)
        assert all(f.is_file() for f in obj.collision_files), name


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_FAILING[n], strict=True)) if n in KNOWN_FAILING else n for n in sorted(_DECLARED)]
)
def test_every_real_object_passes_an_oracle_episode(name, real_objects_root, procedural_demos, tmp_path):
    from useek.sim.runner import plan_episodes, run_episodes

    category = _DECLARED[name].category
    configs = plan_episodes(category, "oracle", procedural_demos, 100, seed=0, scanned_root=real_objects_root, objects_file=REAL_OBJECTS_FILE)
    mine = [dataclasses.replace(c, spare_models=()) for c in configs if c.instance_model == name][:TRIES]
    records = []
    for cfg in mine:
        run_episodes([cfg], tmp_path / str(cfg.episode), workers=1, progress=False)
        records.append(json.loads((tmp_path / str(cfg.episode) / "episodes.jsonl").read_text()))
        if records[-1]["overall_success"]:
            break
    assert records[-1]["overall_success"], records
