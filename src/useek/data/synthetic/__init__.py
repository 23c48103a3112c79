"""Procedural categories with ground-truth semantic keypoints (a ShapeNet stand-in).

One module per category (:mod:`.airplane`, :mod:`.chair`, :mod:`.guitar`, :mod:`.knife`,
:mod:`.mug`) builds an object from convex parts at a metric, table-top size in the ShapeNet
canonical frame (y up), with KeypointNet's semantic ids. :func:`generate_shape` dispatches by
name; :func:`sample_annotated_cloud` turns a shape into a KeypointNet-frame record;
:mod:`.dataset` writes whole data sets.
"""

from __future__ import annotations

from collections.abc import Callable

from useek.data.categories import get_category
from useek.data.synthetic import airplane, chair, guitar, knife, mug
from useek.data.synthetic.base import ProceduralShape, sample_annotated_cloud

#: category name -> generator ``seed -> ProceduralShape``
GENERATORS: dict[str, Callable[[int], ProceduralShape]] = {
    "airplane": airplane.generate,
    "chair": chair.generate,
    "guitar": guitar.generate,
    "knife": knife.generate,
    "mug": mug.generate,
}


def generate_shape(category: str, seed: int) -> ProceduralShape:
    """Generate the ``category`` shape of ``seed`` (deterministic: same seed, same shape).

    Raises:
        ValueError: unknown category, or one without a procedural generator (the message
            names the known ones).
    """
    name = get_category(category).name
    if name not in GENERATORS:
        known = ", ".join(sorted(GENERATORS))
        raise ValueError(f"category {category!r} has no procedural generator; procedural categories: {known}")
    return GENERATORS[name](int(seed))


__all__ = ["GENERATORS", "ProceduralShape", "generate_shape", "sample_annotated_cloud"]
