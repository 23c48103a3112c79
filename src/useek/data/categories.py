"""Category registry: ShapeNet synset ids, evaluated semantic ids and default keypoint counts.

One place answers "what does category X mean" for the loaders, the generators, the evaluator
and the trainers. Semantic ids follow KeypointNet (ShapeNetCore.v2 ``model_normalized`` frame,
y up); procedural generators use the same ids so that real and generated data mean the same.

The built-in entries hold only what is really known per category (names of ids, tuned K). Any
other category of a KeypointNet-format root works by name or by synset id, with no code change:
:func:`category_from_annotations` reads its class id from the data, evaluates the semantic ids
annotated exactly once on at least :data:`EVAL_ID_COVERAGE` of its shapes, and gives the teacher
:func:`default_teacher_keypoints` channels, of which the student keeps as many as there are
evaluated ids (chosen on the validation split). :func:`resolve_category` registers it for the
process; a run folder stores it (``category.json``) so that later commands find it again.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

#: A semantic id is evaluated when it is annotated exactly once on at least this share of shapes.
EVAL_ID_COVERAGE = 0.95
#: File a run folder keeps its category in (for categories the registry does not know).
CATEGORY_FILE = "category.json"


@dataclass(frozen=True)
class Category:
    """Static facts about one object category.

    Attributes:
        name: lower-case category name (``"airplane"``).
        class_id: ShapeNet synset id used by KeypointNet (``"02691156"``).
        eval_semantic_ids: the ground-truth semantic ids used for evaluation; a shape is kept
            only when each of them is annotated exactly once.
        teacher_keypoints: default number K of keypoints the teacher discovers.
        student_keypoints: how many teacher channels the student keeps (``None``: all). Which
            ones is decided per teacher run on the validation split
            (:func:`useek.training.channels.select_channels`): channel numbers of a freshly
            trained teacher carry no fixed meaning, so the paper's hand-picked lists (guitar
            [1,2,3,5], knife [0,2,3]) cannot be reused.
        procedural: whether :mod:`useek.data.synthetic` can generate it.
        keypoint_names: human names of the semantic ids (documentation and plots).
    """

    name: str
    class_id: str
    eval_semantic_ids: tuple[int, ...]
    teacher_keypoints: int
    student_keypoints: int | None = None
    procedural: bool = False
    keypoint_names: dict[int, str] = field(default_factory=dict)

    @property
    def detector_keypoints(self) -> int:
        """How many keypoints a detector outputs for this category (the student's channels)."""
        return self.student_keypoints or self.teacher_keypoints


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in (
        Category(
            "airplane",
            "02691156",
            (0, 2, 3, 5, 6),
            teacher_keypoints=5,
            procedural=True,
            keypoint_names={
                0: "nose",
                1: "cockpit top",
                2: "tail",
                3: "left wingtip",
                4: "left wing root",
                5: "right wingtip",
                6: "right wing root",
                7: "left tailplane tip",
                8: "right tailplane tip",
                9: "fin top",
            },
        ),
        Category(
            "chair",
            "03001627",
            (0, 1, 2, 3, 4, 5, 17, 18, 20),
            teacher_keypoints=10,
            # the rule of every other category: keep as many channels as evaluated ids. The tenth
            # channel is a false positive on every shape: the best 9 of seed 1's 10 channels score
            # 66.3 % on the test split against 60.5 % for all 10 (docs/results/teacher/diagnosis)
            student_keypoints=9,
            procedural=True,
            keypoint_names={
                # KeypointNet's "left" is +x (the viewer's left, facing the chair's front at -z)
                0: "back top left (+x)",
                1: "back top right (-x)",
                2: "back-seat joint left (+x)",
                3: "back-seat joint right (-x)",
                4: "seat front left (+x)",
                5: "seat front right (-x)",
                17: "foot front left (+x, -z)",
                18: "foot back left (+x, +z)",
                19: "foot back right (-x, +z)",
                20: "foot front right (-x, -z)",
            },
        ),
        Category(
            "guitar",
            "03467517",
            (0, 1, 4, 5),
            teacher_keypoints=6,
            student_keypoints=4,
            procedural=True,
            keypoint_names={
                0: "head",
                1: "neck-body joint",
                2: "body upper left (+x)",
                3: "body upper right (-x)",
                4: "body bottom left (+x)",
                5: "body bottom right (-x)",
            },
        ),
        Category(
            "knife",
            "03624134",
            (0, 1, 2),
            teacher_keypoints=4,
            student_keypoints=3,
            procedural=True,
            keypoint_names={
                0: "tip",
                1: "handle end",
                2: "blade-handle junction (spine side, +z)",
                3: "blade heel (edge side, -z)",
            },
        ),
        Category(
            "mug",
            "03797390",
            (0, 2, 4, 6, 8, 10),
            # a round rim gives no cue where its diagonals are: a 12-point teacher covers the
            # rim and base densely and the best 6 channels on the validation split are kept
            teacher_keypoints=12,
            student_keypoints=6,
            procedural=True,
            keypoint_names={
                # rim / bottom points sit on the diagonals, handle at -z (as in KeypointNet)
                0: "rim front left (-x, -z)",
                1: "rim front right (+x, -z)",
                2: "rim back right (+x, +z)",
                3: "rim back left (-x, +z)",
                4: "bottom front left (-x, -z)",
                5: "bottom front right (+x, -z)",
                6: "bottom back right (+x, +z)",
                7: "bottom back left (-x, +z)",
                8: "handle top",
                9: "handle middle",
                10: "handle bottom",
            },
        ),
        Category(
            "bathtub",
            "02808440",
            (8, 9, 10, 11),
            teacher_keypoints=8,
            student_keypoints=4,
            procedural=False,
            keypoint_names={8: "rim corner 1", 9: "rim corner 2", 10: "rim corner 3", 11: "rim corner 4"},
        ),
    )
}

CLASS_ID_TO_NAME: dict[str, str] = {c.class_id: c.name for c in CATEGORIES.values()}


def get_category(name: str) -> Category:
    """Return the :class:`Category` called ``name`` (or whose ShapeNet synset id is ``name``).

    Raises:
        ValueError: not a known category (the message lists the known ones and says how a
            category of a data root is made known).
    """
    key = str(name).strip().lower()
    key = CLASS_ID_TO_NAME.get(key, key)
    if key not in CATEGORIES:
        known = ", ".join(sorted(CATEGORIES))
        raise ValueError(
            f"unknown category {name!r}; known categories: {known} "
            "(any category of a KeypointNet-format root works once named with --data ROOT)"
        )
    return CATEGORIES[key]


def register_category(category: Category) -> Category:
    """Make ``category`` known to this process (by name and synset id).

    Raises:
        ValueError: another category already has this name or synset id with other facts.
    """
    for existing in (CATEGORIES.get(category.name), CATEGORIES.get(CLASS_ID_TO_NAME.get(category.class_id, ""))):
        if existing is not None and existing != category:
            raise ValueError(f"category {category.name!r} ({category.class_id}) conflicts with the known {existing.name!r} ({existing.class_id})")
    CATEGORIES[category.name] = category
    CLASS_ID_TO_NAME[category.class_id] = category.name
    return category


LABEL_FREE_KEYPOINTS = 8
"""The teacher's K for a category with no annotation at all (a folder of the user's objects)."""


def default_teacher_keypoints(n_eval_ids: int) -> int:
    """The teacher's K for a category without a tuned one: twice the evaluated ids, within
    [4, 16] (the student then keeps the ``n_eval_ids`` best channels on the validation split;
    a teacher with spare channels spreads over the parts more easily: bathtub 8 for 4 ids)."""
    return int(min(16, max(4, 2 * int(n_eval_ids))))


def eval_ids_from_entries(entries: Sequence[dict], coverage: float = EVAL_ID_COVERAGE) -> tuple[int, ...]:
    """The semantic ids annotated exactly once on at least ``coverage`` of the shapes.

    Raises:
        ValueError: no entries, or no id meets the rule.
    """
    if not entries:
        raise ValueError("no annotated shapes to choose evaluation ids from")
    once: Counter[int] = Counter()
    for entry in entries:
        counts = Counter(int(k["semantic_id"]) for k in entry["keypoints"])
        once.update(sid for sid, n in counts.items() if n == 1)
    ids = tuple(sorted(sid for sid, n in once.items() if n >= coverage * len(entries)))
    if not ids:
        raise ValueError(f"no semantic id is annotated exactly once on {100 * coverage:.0f} % of the {len(entries)} shapes; pass --eval-ids")
    return ids


def _annotation_file(root: Path, name_or_id: str) -> tuple[str, list[dict]]:
    """``(category name, entries)`` of the annotation file for a name or a synset id."""
    from useek.data.keypointnet import load_annotations

    key = str(name_or_id).strip().lower()
    if (root / "annotations" / f"{key}.json").is_file():
        return key, load_annotations(root, key)
    if key.isdigit():
        for path in sorted((root / "annotations").glob("*.json")):
            entries = load_annotations(root, path.stem)
            if entries and str(entries[0].get("class_id")) == key:
                return path.stem, entries
    have = sorted(p.stem for p in (root / "annotations").glob("*.json")) if (root / "annotations").is_dir() else []
    raise ValueError(f"{root} has no annotations for {name_or_id!r} (by name or synset id); annotated there: {', '.join(have) or 'none'}")


def category_from_annotations(root: str | Path, name_or_id: str, eval_ids: Sequence[int] | None = None, keypoints: int | None = None) -> Category:
    """A :class:`Category` read from a KeypointNet-format root (see the module docstring).

    Raises:
        ValueError: no annotation file for it, mixed class ids, or no evaluable id.
    """
    name, entries = _annotation_file(Path(root), name_or_id)
    class_ids = {str(e.get("class_id")) for e in entries}
    if len(class_ids) != 1:
        raise ValueError(f"{root}/annotations/{name}.json mixes class ids {sorted(class_ids)}")
    if not eval_ids and not any(e.get("keypoints") for e in entries):  # a label-free category (useek pipeline --objects)
        return Category(name, class_ids.pop(), (), teacher_keypoints=int(keypoints) if keypoints else LABEL_FREE_KEYPOINTS)
    ids = tuple(int(i) for i in eval_ids) if eval_ids else eval_ids_from_entries(entries)
    k = int(keypoints) if keypoints else default_teacher_keypoints(len(ids))
    if k < len(ids):
        raise ValueError(f"the teacher's {k} keypoints cannot cover the {len(ids)} evaluated ids {list(ids)}")
    return Category(name, class_ids.pop(), ids, teacher_keypoints=k, student_keypoints=len(ids) if len(ids) < k else None)


def resolve_category(name_or_id: str, root: str | Path | None = None, eval_ids: Sequence[int] | None = None, keypoints: int | None = None) -> Category:
    """The category ``name_or_id``: the registry's (with ``eval_ids`` / ``keypoints`` as
    overrides, in the returned copy only: the registry keeps its facts), else one read from the
    annotations under ``root`` and registered.

    Raises:
        ValueError: unknown and not annotated under ``root`` (or no ``root``).
    """
    from dataclasses import replace

    try:
        cat = get_category(name_or_id)
    except ValueError:
        if root is None:
            raise
        return register_category(category_from_annotations(root, name_or_id, eval_ids, keypoints))
    if eval_ids or keypoints:
        ids = tuple(int(i) for i in eval_ids) if eval_ids else cat.eval_semantic_ids
        k = int(keypoints) if keypoints else cat.teacher_keypoints
        kept = cat.student_keypoints if (cat.student_keypoints and not eval_ids and cat.student_keypoints < k) else (len(ids) if len(ids) < k else None)
        cat = replace(cat, eval_semantic_ids=ids, teacher_keypoints=k, student_keypoints=kept)
    return cat


def save_category(category: Category, folder: str | Path) -> Path:
    """Write ``category`` to ``folder/category.json`` (so commands on a run folder know it)."""
    from useek.io import atomic_write_json

    path = Path(folder) / CATEGORY_FILE
    data = asdict(category)
    data["keypoint_names"] = {str(k): v for k, v in category.keypoint_names.items()}
    atomic_write_json(path, data)
    return path


def load_category_file(path: str | Path) -> Category:
    """Read a ``category.json`` and register its category.

    Raises:
        ValueError: a malformed file (named), or a conflict with a known category.
    """
    from useek.io import read_json

    path = Path(path)
    try:
        d = read_json(path)
        cat = Category(
            str(d["name"]), str(d["class_id"]), tuple(int(i) for i in d["eval_semantic_ids"]), int(d["teacher_keypoints"]),
            None if d.get("student_keypoints") is None else int(d["student_keypoints"]), bool(d.get("procedural", False)),
            {int(k): str(v) for k, v in d.get("keypoint_names", {}).items()},
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a valid category file ({exc})") from exc
    known = CATEGORIES.get(cat.name)
    if known is not None:
        if known.class_id != cat.class_id:
            raise ValueError(f"{path}: category {cat.name!r} has class id {cat.class_id}, the registry's has {known.class_id}")
        return cat  # a known category with a run's overrides: not registered over the registry's
    return register_category(cat)


__all__ = [
    "CATEGORIES", "CATEGORY_FILE", "CLASS_ID_TO_NAME", "Category", "EVAL_ID_COVERAGE", "LABEL_FREE_KEYPOINTS", "category_from_annotations", "default_teacher_keypoints",
    "eval_ids_from_entries", "get_category", "load_category_file", "procedural_categories", "register_category", "resolve_category", "save_category",
]


def procedural_categories() -> list[str]:
    """Names of the categories the procedural generator can build."""
    return [c.name for c in CATEGORIES.values() if c.procedural]
