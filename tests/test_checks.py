"""useek.checks: the one strict validator of config and settings fields."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from useek.checks import as_bool, as_float, as_int, as_ints, check_config_keys, check_fields


def test_scalars_are_strict_and_name_the_field():
    assert as_int(256, "centres") == 256 and as_int(256.0, "centres") == 256 and as_int(np.int64(3), "k") == 3
    for bad in (256.7, True, "256", None):
        with pytest.raises(ValueError, match=r"centres: expected an integer"):
            as_int(bad, "centres")
    with pytest.raises(ValueError, match=r"centres must be >= 1, got 0"):
        as_int(0, "centres", 1)
    assert as_float(3, "lr") == 3.0 and isinstance(as_float(np.float32(0.5), "lr"), float)
    for bad in (True, "0.1", None):
        with pytest.raises(ValueError, match=r"lr: expected a number"):
            as_float(bad, "lr")
    with pytest.raises(ValueError, match=r"lr must be a finite number"):
        as_float(float("nan"), "lr")
    with pytest.raises(ValueError, match=r"taper must be in \(0, 1\], got 0"):
        as_float(0.0, "taper", 0.0, 1.0, low_open=True)
    assert as_bool(np.bool_(True), "chiral") is True
    with pytest.raises(ValueError, match=r"chiral: expected a bool, got 1"):
        as_bool(1, "chiral")
    assert as_ints([1, 2.0], "mlp") == (1, 2)
    with pytest.raises(ValueError, match=r"mlp entry must be >= 1, got 0"):
        as_ints([4, 0], "mlp")
    with pytest.raises(ValueError, match=r"mlp: expected a sequence of integers"):
        as_ints("12", "mlp")


@dataclass
class _Settings:
    data: Path
    epochs: int = 3
    lr: float = 1e-3
    grad_clip: float | None = None
    progress: bool = True
    channels: list[int] | None = None
    box: tuple[float, float, float] = (1.0, 2.0, 3.0)
    names: list[str] | None = None

    def __post_init__(self) -> None:
        check_fields(self)


def test_check_fields_follows_the_annotations():
    s = _Settings(Path("x"), epochs=4.0, lr=1, channels=[np.int64(2), 3], box=(1, 2, 3), names=["a"])
    assert s.epochs == 4 and type(s.epochs) is int and type(s.lr) is float
    assert s.channels == [2, 3] and type(s.channels[0]) is int and s.box == (1.0, 2.0, 3.0)
    for kwargs, message in (
        ({"epochs": 2.5}, r"epochs: expected an integer, got 2.5"),
        ({"progress": 0}, r"progress: expected a bool"),
        ({"grad_clip": "1"}, r"grad_clip: expected a number"),
        ({"channels": [1, True]}, r"channels entry: expected an integer, got True"),
        ({"box": (1.0, 2.0)}, r"box: expected 3 values, got 2"),
    ):
        with pytest.raises(ValueError, match=message):
            _Settings(Path("x"), **kwargs)


def test_every_settings_dataclass_is_checked():
    from useek.pipeline import PipelineSettings
    from useek.sim.cameras import CameraSettings
    from useek.training.loop import FitConfig

    with pytest.raises(ValueError, match=r"student_batch: expected an integer, got 8.5"):
        PipelineSettings(Path("d"), "mug", Path("o"), student_batch=8.5)
    with pytest.raises(ValueError, match=r"width: expected an integer, got True"):
        CameraSettings(width=True)
    with pytest.raises(ValueError, match=r"progress: expected a bool"):
        FitConfig(progress="yes")
    assert not hasattr(PipelineSettings(Path("d"), "mug", Path("o")), "extra")


def test_check_config_keys():
    assert check_config_keys(_Settings, {"data": 1}) == {"data": 1}
    with pytest.raises(ValueError, match=r"_Settings.from_dict: unknown keys \['bogus'\]"):
        check_config_keys(_Settings, {"bogus": 1})
    with pytest.raises(ValueError, match=r"expected a dict, got list"):
        check_config_keys(_Settings, [])
