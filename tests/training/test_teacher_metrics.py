"""The teacher's validation keypoint metrics: channel separation (collapse), hit rates, the kept
channels, and mIoU of a teacher whose weights put each channel on a known point."""

from __future__ import annotations

import json
import numpy as np
import pytest
import torch

from useek.training.curves import read_log
from useek.training.teacher_metrics import (
    COLLAPSE_SEPARATION,
    TeacherValidation,
    best_channels,
    channel_separation,
    hit_rates,
)


def test_channel_separation_finds_the_collapsed_pair():
    rng = np.random.default_rng(0)
    kp = rng.normal(size=(20, 4, 3))
    kp[:, 3] = kp[:, 1] + 0.01 * rng.normal(size=(20, 3))  # channels 1 and 3 on one part
    separation, pair = channel_separation(kp)
    assert pair == (1, 3) and separation < COLLAPSE_SEPARATION
    spread = np.eye(3)[None].repeat(5, axis=0)  # three channels on the unit axes of every shape
    assert channel_separation(spread)[0] == pytest.approx(np.sqrt(2))
    with pytest.raises(ValueError, match=r"\(S, K>=2, 3\)"):
        channel_separation(np.zeros((5, 1, 3)))


def test_hit_rates_and_best_channels():
    gts = [np.array([[0.0, 0, 0], [1, 0, 0]])] * 4
    kp = [np.array([[0.0, 0, 0.05], [5, 5, 5], [1, 0, 0.2 if i % 2 else 0.0]]) for i in range(4)]
    rates = hit_rates(kp, gts, np.full(4, 0.1))
    assert rates.tolist() == [1.0, 0.0, 0.5]
    assert best_channels(rates, 2) == [0, 2]
    assert best_channels(np.array([0.5, 0.5, 0.5]), 1) == [0]  # ties: the lower channel
    with pytest.raises(ValueError, match="cannot keep 4 of 3"):
        best_channels(rates, 4)


class _PointingTeacher(torch.nn.Module):
    """Channel c puts all its weight on point ``targets[c]`` of every cloud."""

    def __init__(self, targets: list[int], n: int) -> None:
        super().__init__()
        self.targets, self.n = targets, n

    def keypoint_weights(self, points, indices=None):
        w = torch.zeros(points.shape[0], len(self.targets), self.n)
        for c, t in enumerate(self.targets):
            w[:, c, t] = 1.0
        return w, None, None


def test_validation_metrics_of_a_teacher_on_known_points():
    rng = np.random.default_rng(1)
    clouds = rng.normal(size=(6, 50, 3)).astype(np.float32)
    centers, scales = rng.normal(size=(6, 3)), rng.uniform(0.5, 2.0, size=6)
    gts = [c[[3, 7]].astype(np.float64) * s + m for c, s, m in zip(clouds, scales, centers, strict=True)]
    val = TeacherValidation(torch.from_numpy(clouds), centers, scales, gts, np.full(6, 1e-6), keep=2)
    # channels 0 and 2 on the annotated points, channel 1 elsewhere: kept [0, 2] are exact
    m = val.metrics(_PointingTeacher([3, 20, 7], 50))
    assert m["val_miou_kept"] == pytest.approx(1.0)
    assert m["val_miou"] == pytest.approx(2 / 3)
    assert m["separation_all"] <= m["separation"]
    collapsed = val.metrics(_PointingTeacher([3, 3], 50))
    assert collapsed["separation"] == 0.0 and collapsed["val_miou_kept"] == pytest.approx(0.5)  # one of two annotated points found, no false positive
    # a spare channel next to a kept one is no collapse: only the kept channels' separation counts
    spare = val.metrics(_PointingTeacher([3, 7, 3], 50))  # kept: channels 0 and 1 (ties go to the lower)
    assert spare["separation_all"] == 0.0 and spare["separation"] > COLLAPSE_SEPARATION
    # without annotations every channel is kept, and only the separation is measured
    label_free = TeacherValidation(torch.from_numpy(clouds), centers, scales, None, np.zeros(6), keep=2).metrics(_PointingTeacher([3, 3], 50))
    assert set(label_free) == {"separation", "separation_all"} and label_free["separation"] == 0.0


def test_read_log_names_the_bad_line(tmp_path):
    (tmp_path / "log.csv").write_text("epoch,train_loss,val_loss,seconds\n0,1.0,1.0,2.0\n1,oops,1.0,2.0\n")
    with pytest.raises(ValueError, match=r"log.csv, line 3: not a number"):
        read_log(tmp_path)
    with pytest.raises(FileNotFoundError, match="no training log"):
        read_log(tmp_path / "missing")


def _cand(seed, miou, separation, val_loss=1.0):
    from useek.training.teacher_selection import TeacherCandidate

    return TeacherCandidate(seed, f"run{seed}", val_loss, miou, separation)


def test_teacher_choice_rejects_collapses_and_keeps_the_best_validation_channels():
    from useek.training.teacher_selection import choose_teacher, seeds_to_train

    ok_low, collapsed_high, ok_high = _cand(0, 0.5, 0.3), _cand(1, 0.9, 0.01), _cand(2, 0.7, 0.2)
    assert collapsed_high.collapsed and not ok_low.collapsed
    assert choose_teacher([ok_low, ok_high]).seed == 2  # the best validation mIoU of the kept channels
    assert choose_teacher([ok_low, collapsed_high, ok_high]).seed == 1  # with labels the mIoU decides, collapse or not
    unlabelled = [_cand(0, None, 0.3, val_loss=0.2), _cand(1, None, 0.3, val_loss=0.1), _cand(2, None, 0.01, val_loss=0.05)]
    assert choose_teacher(unlabelled).seed == 1  # no annotations: the lowest validation loss among the uncollapsed
    assert choose_teacher([_cand(0, None, 0.01, val_loss=0.2), _cand(1, None, 0.02, val_loss=0.1)]).seed == 1  # all collapsed
    # 2 seeds wanted from seed 10; each collapse earns one more, at most 2 more
    assert seeds_to_train(10, 2, 2, []) == 10
    assert seeds_to_train(10, 2, 2, [ok_low, ok_high]) is None
    assert seeds_to_train(10, 2, 2, [ok_low, collapsed_high]) == 12
    three_collapses = [collapsed_high] * 4
    assert seeds_to_train(10, 2, 2, three_collapses) is None
    # all at once: the seeds to train before a result is needed (independent jobs)
    from useek.training.teacher_selection import seeds_wanted

    assert seeds_wanted(10, 3, 2, []) == [10, 11, 12]
    assert seeds_wanted(10, 2, 2, [ok_low, collapsed_high]) == [12]
    assert seeds_wanted(10, 2, 2, [collapsed_high, collapsed_high]) == [12, 13]
    assert seeds_wanted(10, 2, 2, three_collapses) == []
    with pytest.raises(ValueError, match="no teacher candidates"):
        choose_teacher([])
    with pytest.raises(ValueError, match="seeds >= 1"):
        seeds_to_train(0, 0, 2, [])


def test_chosen_teacher_run_reads_the_selection_file(tmp_path):
    from useek.training.teacher_selection import SELECTION_FILE, chosen_teacher_run

    assert chosen_teacher_run(tmp_path) == tmp_path / "teacher"  # one seed: no selection file
    (tmp_path / "teacher_seed2").mkdir()
    (tmp_path / SELECTION_FILE).write_text(json.dumps({"chosen": "teacher_seed2", "candidates": []}))
    assert chosen_teacher_run(tmp_path) == tmp_path / "teacher_seed2"
    (tmp_path / SELECTION_FILE).write_text(json.dumps({"chosen": "teacher_seed7", "candidates": []}))
    with pytest.raises(ValueError, match="names no run folder"):
        chosen_teacher_run(tmp_path)
