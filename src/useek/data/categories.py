"""Category registry: ShapeNet synset ids, evaluated semantic ids and default keypoint counts.

One place answers "what does category X mean" for the loaders, the generators, the evaluator
and the trainers. Semantic ids follow KeypointNet (ShapeNetCore.v2 ``model_normalized`` frame,
y up); procedural generators use the same ids so that real and generated data mean the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field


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
    """Return the :class:`Category` called ``name``.

    Raises:
        ValueError: the name is not a known category (the message lists the known ones).
    """
    key = name.strip().lower()
    if key not in CATEGORIES:
        known = ", ".join(sorted(CATEGORIES))
        raise ValueError(f"unknown category {name!r}; known categories: {known}")
    return CATEGORIES[key]


def procedural_categories() -> list[str]:
    """Names of the categories the procedural generator can build."""
    return [c.name for c in CATEGORIES.values() if c.procedural]
