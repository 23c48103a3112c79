"""Any category of a KeypointNet-format root works by name or synset id, with no code change: its
class id, evaluated ids and teacher K come from the data and documented rules."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest

from useek.data.categories import (
    CATEGORIES,
    CLASS_ID_TO_NAME,
    category_from_annotations,
    default_teacher_keypoints,
    eval_ids_from_entries,
    get_category,
    load_category_file,
    resolve_category,
)

NEW_NAME, NEW_ID = "cutter", "99999999"


@pytest.fixture()
def forget_new_category():
    yield
    CATEGORIES.pop(NEW_NAME, None)
    CLASS_ID_TO_NAME.pop(NEW_ID, None)


@pytest.fixture(scope="module")
def unknown_root(tmp_path_factory):
    """Generated knives renamed to a category and synset id the registry does not know."""
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("unknown")
    generate_dataset("knife", 20, root, seed=3, workers=1, progress=False)
    old = get_category("knife").class_id
    entries = json.loads((root / "annotations" / "knife.json").read_text())
    for e in entries:
        e["class_id"] = NEW_ID
    (root / "annotations" / f"{NEW_NAME}.json").write_text(json.dumps(entries))
    (root / "annotations" / "knife.json").unlink()
    shutil.move(root / "pcds" / old, root / "pcds" / NEW_ID)
    shutil.rmtree(root / "meshes", ignore_errors=True)
    for split in (root / "splits").glob("*.txt"):
        split.write_text(split.read_text().replace(f"{old}-", f"{NEW_ID}-"))
    return root


def test_rules_for_evaluated_ids_and_teacher_keypoints():
    entry = lambda ids: {"keypoints": [{"semantic_id": i} for i in ids]}  # noqa: E731
    # id 0 once everywhere; id 1 twice on one shape of 20 (once on 95 %: kept); id 2 on 18 of 20 (90 %: dropped)
    entries = [entry([0, 1, 2]) for _ in range(18)] + [entry([0, 1, 1]), entry([0, 1])]
    assert eval_ids_from_entries(entries) == (0, 1)
    assert eval_ids_from_entries(entries, coverage=0.9) == (0, 1, 2)
    entries[19] = entry([0, 1, 1])  # id 1 twice on two shapes: once on 90 %
    assert eval_ids_from_entries(entries) == (0,)
    with pytest.raises(ValueError, match="exactly once"):
        eval_ids_from_entries([entry([3, 3])])
    assert [default_teacher_keypoints(n) for n in (1, 2, 4, 6, 9)] == [4, 4, 8, 12, 16]


def test_every_built_in_category_keeps_as_many_channels_as_evaluated_ids():
    """The rule for new categories holds for the built-in ones: a teacher with spare channels
    hands the student (and the detector) one channel per evaluated id, never a spare one that
    can only be a false positive."""
    from useek.data.categories import CATEGORIES

    for cat in CATEGORIES.values():
        assert cat.detector_keypoints == len(cat.eval_semantic_ids) <= cat.teacher_keypoints, cat.name


def test_unknown_category_is_read_from_the_data(unknown_root, forget_new_category):
    with pytest.raises(ValueError, match="unknown category 'cutter'"):
        get_category(NEW_NAME)
    cat = category_from_annotations(unknown_root, NEW_NAME)
    assert (cat.name, cat.class_id) == (NEW_NAME, NEW_ID)
    assert cat.eval_semantic_ids == (0, 1, 2, 3)  # the generator annotates tip, handle end, junction, heel once each
    assert (cat.teacher_keypoints, cat.student_keypoints) == (8, 4)
    by_id = resolve_category(NEW_ID, unknown_root, eval_ids=[0, 1, 2], keypoints=6)  # by synset id, with overrides
    assert by_id.eval_semantic_ids == (0, 1, 2) and by_id.teacher_keypoints == 6 and get_category(NEW_ID) is by_id
    with pytest.raises(ValueError, match="no annotations for 'teapot'"):
        category_from_annotations(unknown_root, "teapot")
    with pytest.raises(ValueError, match="cannot cover"):
        category_from_annotations(unknown_root, NEW_NAME, keypoints=2)
    assert resolve_category("knife", unknown_root, keypoints=10).student_keypoints == 3  # a tuned category keeps its facts
    assert get_category("knife").teacher_keypoints == 4  # ... in the registry too


def test_unknown_category_goes_through_the_whole_pipeline(unknown_root, tmp_path, forget_new_category):
    from rich.console import Console

    from useek.detector import Detector
    from useek.pipeline import PipelineSettings, run_pipeline

    out = tmp_path / "run"
    s = PipelineSettings(
        data=unknown_root, category=NEW_NAME, out=out, teacher_epochs=1, teacher_points=256, teacher_batch=4, student_epochs=1,
        student_batch=4, student_points=256, student_size="tiny", max_steps=2, progress=False,
    )
    summary = run_pipeline(s, Console(quiet=True))
    for stage in ("teacher", "labels", "student"):
        assert any((out / stage).iterdir()), stage
    assert summary["category"] == {"name": NEW_NAME, "class_id": NEW_ID, "eval_semantic_ids": [0, 1, 2, 3], "teacher_keypoints": 8}
    assert len(summary["channels"]) == 4  # the best 4 of 8 teacher channels, chosen on the validation split
    assert {r["row"] for r in summary["results"]} == {"useek", "teacher", "teacher_canonical", "iss"}
    assert all(0.0 <= r["miou"] <= 1.0 for r in summary["results"])
    # a later process learns the category from the run folder
    CATEGORIES.pop(NEW_NAME)
    CLASS_ID_TO_NAME.pop(NEW_ID)
    assert load_category_file(out / "category.json").eval_semantic_ids == (0, 1, 2, 3)
    detector = Detector.load(out / "student", category=NEW_NAME)
    assert detector.detect(json_cloud(unknown_root)).xyz.shape == (4, 3)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="not a valid category file"):
        load_category_file(tmp_path / "bad.json")


def test_teacher_with_more_channels_than_ids_and_two_seeds(unknown_root, tmp_path, forget_new_category):
    """K = 8 teacher channels, 4 evaluated ids, 2 teacher seeds: the choice and the kept channels
    are written to the run folder and are what the labels, the student and the detector use."""
    from rich.console import Console

    from useek.detector import Detector
    from useek.pipeline import CHANNELS_FILE, PipelineSettings, train_pipeline_models
    from useek.training.teacher_selection import SELECTION_FILE

    out = tmp_path / "run"
    s = PipelineSettings(
        data=unknown_root, category=NEW_NAME, out=out, teacher_epochs=1, teacher_points=256, teacher_batch=4, teacher_seeds=2,
        student_epochs=1, student_batch=4, student_points=256, student_size="tiny", max_steps=2, progress=False,
    )
    models = train_pipeline_models(s, Console(quiet=True))
    selection = json.loads((out / SELECTION_FILE).read_text())
    assert [c["seed"] for c in selection["candidates"]][:2] == [0, 1]
    assert {c["run"] for c in selection["candidates"]} >= {"teacher", "teacher_seed1"} and models.teacher.name == selection["chosen"]
    chosen = json.loads((out / CHANNELS_FILE).read_text())
    assert chosen["teacher"] == selection["chosen"] and len(chosen["channels"]) == 4 and all(0 <= c < 8 for c in chosen["channels"])
    assert models.channels == chosen["channels"]
    assert json.loads((out / "labels" / "labels.json").read_text())["settings"]["channels"] == chosen["channels"]
    assert json.loads((out / "student" / "config.json").read_text())["channels"] == chosen["channels"]
    assert Detector.load(out / "student", category=NEW_NAME).detect(json_cloud(unknown_root)).xyz.shape == (4, 3)
    # re-running reuses every finished stage and makes the same choice
    again = train_pipeline_models(s, Console(quiet=True))
    assert again == models
    # other kept channels remake the labels: the student trained on the old ones is not reused
    other = sorted(set(range(8)) - set(chosen["channels"]))[:4]
    before = (out / "student" / "model.safetensors").read_bytes()
    remade = train_pipeline_models(dataclasses.replace(s, channels=other), Console(quiet=True))
    assert remade.channels == other and (out / "student.stale").is_dir()
    assert json.loads((out / "student" / "config.json").read_text())["channels"] == other
    assert (out / "student.stale" / "model.safetensors").read_bytes() == before


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_teacher_seeds_as_parallel_jobs_give_the_same_choice_and_weights(unknown_root, tmp_path, forget_new_category, executor):
    """Two teacher seeds trained at once, on two local processes or on a local Ray, choose the
    same seed and write the same weights, tensor for tensor, as one after another in this process
    (the files' bytes may differ: safetensors writes its metadata keys in no fixed order)."""
    from rich.console import Console
    from safetensors.numpy import load_file

    from useek.pipeline import PipelineSettings, teacher_candidates_stage
    from useek.training.teacher_selection import SELECTION_FILE

    if executor == "ray":
        pytest.importorskip("ray")
    resolve_category(NEW_NAME, unknown_root)
    base = dict(data=unknown_root, category=NEW_NAME, teacher_epochs=1, teacher_points=256, teacher_batch=4, teacher_seeds=2, teacher_restarts=0, max_steps=2, progress=False)
    found = {}
    for label, extra in (("sequential", {}), ("parallel", {"seed_workers": 2, "executor": executor})):
        out = tmp_path / label
        chosen = teacher_candidates_stage(PipelineSettings(out=out, **base, **extra), 8, Console(quiet=True))
        weights = {
            p.name: {k: v.tobytes() for k, v in load_file(p / "model.safetensors").items()} for p in sorted(out.iterdir()) if (p / "model.safetensors").is_file()
        }
        found[label] = (chosen.name, json.loads((out / SELECTION_FILE).read_text()), weights)
    assert set(found["parallel"][2]) == {"teacher", "teacher_seed1"}
    assert found["parallel"] == found["sequential"]


def json_cloud(root):
    from useek.data.keypointnet import load_category

    return load_category(root, NEW_NAME, split="test", semantic_ids=None).shapes[0].points
