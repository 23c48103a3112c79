"""Several teacher seeds, collapses rejected, the best kept.

Skeleton Merger's result varies from seed to seed far more than from epoch to epoch (see
``docs/results/teacher/diagnosis``): some seeds put two channels on one part (a *collapse*),
others land consistently between the annotated parts. The pipeline therefore trains ``seeds``
candidates and keeps one:

1. a candidate whose channel separation at its kept epoch is under
   :data:`~useek.training.teacher_metrics.COLLAPSE_SEPARATION` has collapsed; each collapse
   earns one extra seed, up to ``restarts`` extra seeds;
2. the candidate with the highest validation mIoU of its kept channels wins (that measure
   already counts a collapse: two channels on one part find one annotated part, not two; a
   collapsed chair teacher with 10 channels still beat an uncollapsed one, 0.66 against 0.51);
   a category without annotated validation shapes (no mIoU logged) keeps, among the candidates
   that did not collapse (all of them, if every one did), the lowest validation loss, which
   needs no labels.

The validation annotations are the ones :mod:`useek.training.channels` already uses to pick the
kept channels; the test split is never read. The choice is written to
``teacher_selection.json`` beside the chosen ``teacher/`` folder.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from useek.training.curves import curve_summary, read_log
from useek.training.teacher_metrics import COLLAPSE_SEPARATION

SELECTION_FILE = "teacher_selection.json"


@dataclass(frozen=True)
class TeacherCandidate:
    """One trained teacher seed, summarised from its log at its kept (best validation loss) epoch."""

    seed: int
    run: str
    val_loss: float
    val_miou_kept: float | None
    separation: float | None

    @property
    def collapsed(self) -> bool:
        return self.separation is not None and self.separation < COLLAPSE_SEPARATION

    @classmethod
    def from_run(cls, seed: int, run: Path) -> "TeacherCandidate":
        s = curve_summary(read_log(run))
        return cls(seed, str(run), s["val_loss"], s.get("val_miou_kept"), s.get("separation"))

    def to_dict(self) -> dict:
        return {**asdict(self), "collapsed": self.collapsed}


def choose_teacher(candidates: list[TeacherCandidate]) -> TeacherCandidate:
    """The candidate to keep (see the module docstring, step 2)."""
    if not candidates:
        raise ValueError("no teacher candidates to choose from")
    if all(c.val_miou_kept is not None and not math.isnan(c.val_miou_kept) for c in candidates):
        return max(candidates, key=lambda c: (c.val_miou_kept, -c.seed))
    pool = [c for c in candidates if not c.collapsed] or list(candidates)
    return min(pool, key=lambda c: (c.val_loss, c.seed))


def seeds_to_train(base_seed: int, seeds: int, restarts: int, trained: list[TeacherCandidate]) -> int | None:
    """The next seed to train, or None when done: ``seeds`` candidates, plus one per collapse
    among them, at most ``restarts`` extra (step 1)."""
    if seeds < 1 or restarts < 0:
        raise ValueError(f"need seeds >= 1 and restarts >= 0, got {seeds} and {restarts}")
    wanted = seeds + min(restarts, sum(c.collapsed for c in trained))
    return base_seed + len(trained) if len(trained) < wanted else None


def seeds_wanted(base_seed: int, seeds: int, restarts: int, trained: list[TeacherCandidate]) -> list[int]:
    """Every seed to train now, in order (empty when done): the ones :func:`seeds_to_train` would
    give one at a time before it needs a result it does not have yet. They are independent
    jobs: ``seeds`` of them at first, then one more per collapse among the trained."""
    seeds_to_train(base_seed, seeds, restarts, trained)  # validates the counts
    wanted = seeds + min(restarts, sum(c.collapsed for c in trained))
    return [base_seed + i for i in range(len(trained), wanted)]


def chosen_teacher_run(pipeline_out: Path) -> Path:
    """The teacher run a pipeline folder kept: the one ``teacher_selection.json`` names, or
    ``teacher/`` when a single seed was trained (no selection file)."""
    from useek.io import read_json

    out = Path(pipeline_out)
    if not (out / SELECTION_FILE).is_file():
        return out / "teacher"
    chosen = read_json(out / SELECTION_FILE).get("chosen")
    if not isinstance(chosen, str) or not (out / chosen).is_dir():
        raise ValueError(f"{out / SELECTION_FILE}: 'chosen' names no run folder of {out} (got {chosen!r})")
    return out / chosen


def teacher_seed_runs(pipeline_out: Path) -> list[Path]:
    """Every teacher seed the pipeline run in ``pipeline_out`` trained (the candidates of its
    ``teacher_selection.json``; just ``teacher/`` without one)."""
    from useek.io import read_json

    out = Path(pipeline_out)
    if not (out / SELECTION_FILE).is_file():
        return [out / "teacher"]
    return [out / c["run"] for c in read_json(out / SELECTION_FILE)["candidates"]]


__all__ = ["SELECTION_FILE", "TeacherCandidate", "choose_teacher", "chosen_teacher_run", "seeds_to_train", "seeds_wanted", "teacher_seed_runs"]
