"""The shared training loop: resume equals an uninterrupted run, refusals, NaN stop, atomic files."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from useek.training.checkpoints import CheckpointError, load_state, load_weights, save_weights
from useek.training.loop import FitConfig, TrainingError, fit


class ToyTask:
    """Fit y = x @ w with a little noise drawn from the loop's generator."""

    kind = "toy"

    def __init__(self, n_train: int = 40, n_val: int = 8, poison: bool = False) -> None:
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n_train + n_val, 4, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5, 3.0])
        self.n_train, self.n_val, self.poison = n_train, n_val, poison

    def build_model(self) -> torch.nn.Module:
        return torch.nn.Linear(4, 1)

    def batch(self, split, indices, generator):
        offset = 0 if split == "train" else self.n_train
        x = self.x[indices + offset]
        noise = 0.01 * torch.randn(x.shape, generator=generator)
        return {"x": x + noise, "y": self.y[indices + offset]}

    def loss(self, model, batch):
        pred = model(batch["x"]).squeeze(-1)
        loss = ((pred - batch["y"]) ** 2).mean()
        if self.poison:
            loss = loss * float("nan")
        return loss, {"mse": float(loss.detach())}

    def run_config(self):
        return {"kind": self.kind, "model": {"in": 4}, "data": {"n": self.n_train}}


CFG = FitConfig(epochs=4, batch_size=8, lr=0.05, seed=1, progress=False)


def test_fit_lowers_loss_and_writes_files(tmp_path):
    result = fit(ToyTask(), tmp_path / "run", CFG)
    assert result.history[-1]["train_loss"] < result.history[0]["train_loss"]
    for name in ("config.json", "model.safetensors", "last.ckpt", "log.csv"):
        assert (tmp_path / "run" / name).is_file()
    assert len((tmp_path / "run" / "log.csv").read_text().strip().splitlines()) == 5
    assert not list((tmp_path / "run").glob(".*tmp"))


def test_resume_matches_uninterrupted_run(tmp_path):
    full = fit(ToyTask(), tmp_path / "full", CFG)
    fit(ToyTask(), tmp_path / "split", dataclasses.replace(CFG, epochs=2))
    resumed = fit(ToyTask(), tmp_path / "split", CFG, resume=True)
    assert [r["train_loss"] for r in resumed.history] == pytest.approx([r["train_loss"] for r in full.history], rel=1e-6)
    a = load_state(tmp_path / "full" / "last.ckpt")["model"]
    b = load_state(tmp_path / "split" / "last.ckpt")["model"]
    assert all(torch.allclose(a[k], b[k]) for k in a)


def test_a_resume_at_another_learning_rate_trains_at_that_rate(tmp_path):
    """A step-decayed schedule is a run resumed at a lower --lr: the saved optimiser state must
    not bring the old rate back. At a rate of 1e-12 the resumed epochs leave the weights where
    the first run left them; the log records the rate of every epoch."""
    from useek.training.curves import read_log

    fit(ToyTask(), tmp_path / "run", dataclasses.replace(CFG, epochs=2))
    before = load_state(tmp_path / "run" / "last.ckpt")["model"]
    fit(ToyTask(), tmp_path / "run", dataclasses.replace(CFG, lr=1e-12), resume=True)
    after = load_state(tmp_path / "run" / "last.ckpt")["model"]
    assert all(torch.allclose(before[k], after[k], atol=1e-8) for k in before)
    assert [r["lr"] for r in read_log(tmp_path / "run")] == pytest.approx([0.05, 0.05, 1e-12, 1e-12])


def test_refuses_to_overwrite_and_mismatched_resume(tmp_path):
    fit(ToyTask(), tmp_path / "run", dataclasses.replace(CFG, epochs=1))
    with pytest.raises(CheckpointError, match="already holds"):
        fit(ToyTask(), tmp_path / "run", CFG)
    with pytest.raises(CheckpointError, match="differs"):
        fit(ToyTask(n_train=32), tmp_path / "run", CFG, resume=True)
    with pytest.raises(CheckpointError, match="no checkpoint|not found"):
        fit(ToyTask(), tmp_path / "empty", CFG, resume=True)


def test_resume_accepts_a_run_saved_with_an_absolute_data_root(tmp_path):
    """Runs saved before data roots were recorded portable hold the absolute path; the same root
    written relative to the repository resumes, another root is still refused."""
    import json

    from useek.provenance import REPO_ROOT, portable_path

    class RootedTask(ToyTask):
        def __init__(self, root: str) -> None:
            super().__init__()
            self.root = root

        def run_config(self):
            return {**super().run_config(), "data": {"n": self.n_train, "root": self.root}}

    absolute = str(REPO_ROOT / "data" / "procedural")
    fit(RootedTask(absolute), tmp_path / "run", dataclasses.replace(CFG, epochs=1))
    assert json.loads((tmp_path / "run" / "config.json").read_text())["data"]["root"] == absolute
    resumed = fit(RootedTask(portable_path(absolute)), tmp_path / "run", dataclasses.replace(CFG, epochs=2), resume=True)
    assert len(resumed.history) == 2
    with pytest.raises(CheckpointError, match="'data' differs"):
        fit(RootedTask("data/other"), tmp_path / "run", dataclasses.replace(CFG, epochs=3), resume=True)


def test_resume_accepts_the_same_fingerprinted_data_under_another_root(tmp_path):
    """A data set reached through a link, or moved, keeps its fingerprint: the run resumes. A
    different fingerprint under the same root is refused."""

    class FingerprintedTask(ToyTask):
        def __init__(self, root: str, fingerprint: str) -> None:
            super().__init__()
            self.root, self.fingerprint = root, fingerprint

        def run_config(self):
            return {**super().run_config(), "data": {"n": self.n_train, "root": self.root, "fingerprint": self.fingerprint}}

    fit(FingerprintedTask("/elsewhere/procedural", "abc"), tmp_path / "run", dataclasses.replace(CFG, epochs=1))
    resumed = fit(FingerprintedTask("data/procedural", "abc"), tmp_path / "run", dataclasses.replace(CFG, epochs=2), resume=True)
    assert len(resumed.history) == 2
    with pytest.raises(CheckpointError, match="'data' differs"):
        fit(FingerprintedTask("data/procedural", "other"), tmp_path / "run", dataclasses.replace(CFG, epochs=3), resume=True)


def test_a_log_resumed_with_new_columns_is_rewritten_aligned(tmp_path):
    """Code that logs one more metric resumes an older run: the header gains the column, older
    epochs read nan there, and every row has as many values as the header."""
    import csv
    import math

    from useek.training.curves import read_log
    from useek.training.loop import _append_log

    log = tmp_path / "log.csv"
    _append_log(log, {"epoch": 0, "train_loss": 1.0, "val_loss": 1.1})
    _append_log(log, {"epoch": 1, "train_loss": 0.9, "val_loss": 1.0, "separation": 0.5})
    _append_log(log, {"epoch": 2, "train_loss": 0.8, "val_loss": 0.9, "separation": 0.6})
    with log.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["epoch", "train_loss", "val_loss", "separation"] and all(len(r) == 4 for r in rows)
    parsed = read_log(tmp_path)
    assert math.isnan(parsed[0]["separation"]) and [r["separation"] for r in parsed[1:]] == [0.5, 0.6]
    # the header's columns in another order, one missing: appended under the header, not rewritten
    _append_log(log, {"epoch": 3, "separation": 0.7, "train_loss": 0.7})
    last = read_log(tmp_path)[-1]
    assert (last["epoch"], last["train_loss"], last["separation"]) == (3, 0.7, 0.7) and math.isnan(last["val_loss"])
    log.write_text("epoch,train_loss\n0,1.0,7.0\n")  # a row longer than its header
    with pytest.raises(ValueError, match="3 values under a header of 2 columns"):
        read_log(tmp_path)


def test_resume_refuses_a_malformed_log_before_training(tmp_path):
    fit(ToyTask(), tmp_path / "run", dataclasses.replace(CFG, epochs=1))
    log = tmp_path / "run" / "log.csv"
    log.write_text(log.read_text().rstrip("\n") + ",7.0\n")  # one value more than the header
    with pytest.raises(CheckpointError, match="values under a header"):
        fit(ToyTask(), tmp_path / "run", dataclasses.replace(CFG, epochs=2), resume=True)
    assert len(log.read_text().strip().splitlines()) == 2  # no epoch ran


def test_nan_loss_stops_with_step_named(tmp_path):
    with pytest.raises(TrainingError, match="epoch 0, step 0"):
        fit(ToyTask(poison=True), tmp_path / "run", CFG)


def test_too_few_shapes_for_batch(tmp_path):
    with pytest.raises(TrainingError, match="fewer than the batch size"):
        fit(ToyTask(n_train=5), tmp_path / "run", CFG)


def test_corrupted_files_are_refused(tmp_path):
    model = torch.nn.Linear(4, 1)
    save_weights(tmp_path / "m.safetensors", model)
    data = (tmp_path / "m.safetensors").read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_weights(tmp_path / "cut.safetensors", model)
    with pytest.raises(CheckpointError, match="do not match"):
        load_weights(tmp_path / "m.safetensors", torch.nn.Linear(5, 1))
    (tmp_path / "bad.ckpt").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="corrupted"):
        load_state(tmp_path / "bad.ckpt")
