"""Hostile input to the public entry points that take arrays: each call either works (finite
output of the documented shape) or raises the documented ValueError naming the problem; model
files that were tampered with are refused."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from useek.detector import Detector
from useek.manipulation.frames import FrameError, frame_rule, task_frame
from useek.training.checkpoints import CheckpointError

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)
SCALES = st.sampled_from([1e-6, 1.0, 1e3, 1e6, 1e15])


@pytest.fixture(scope="module")
def detector():
    return Detector.load("knife")


def _clouds():
    shapes = st.tuples(st.integers(0, 300), st.sampled_from([3, 3, 3, 2, 4]))
    dtypes = st.sampled_from([np.float32, np.float64, np.float16, np.int32])
    return st.one_of(
        hnp.arrays(dtypes, shapes, elements=st.integers(-1000, 1000)),
        hnp.arrays(np.float32, shapes, elements=FLOATS),
        st.builds(lambda n, s, d: (np.random.default_rng(n).normal(size=(n, 3)) * s).astype(d), st.integers(1, 400), SCALES, st.sampled_from([np.float32, np.float64])),
        st.builds(lambda n: np.ones((n, 3)), st.integers(1, 100)),  # all duplicates
        st.builds(lambda n: np.repeat(np.random.default_rng(n).normal(size=(max(1, n // 10), 3)), 10, axis=0), st.integers(20, 400)),
    )


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(cloud=_clouds())
def test_detector_works_or_names_the_problem(detector, cloud):
    try:
        kp = detector.detect(cloud)
    except ValueError as exc:
        assert str(exc)  # a message naming the problem
        return
    assert kp.xyz.shape == (detector.num_keypoints, 3)
    assert np.isfinite(kp.xyz).all() and np.isfinite(kp.scores).all()
    P = np.asarray(cloud, dtype=np.float64)
    np.testing.assert_allclose(kp.xyz, P[kp.indices], rtol=1e-6)  # keypoints are input points


@settings(max_examples=60, deadline=None)
@given(values=hnp.arrays(np.float64, (5, 3), elements=FLOATS), scale=SCALES)
def test_frames_work_or_raise_frame_errors(values, scale):
    kp = {i: values[j] * scale for j, i in enumerate((0, 2, 3, 5, 6))}
    try:
        frame = task_frame(frame_rule("airplane"), kp, None, 0.3)
    except (FrameError, ValueError) as exc:
        assert str(exc)
        return
    assert np.isfinite(frame).all()
    np.testing.assert_allclose(frame[:3, :3].T @ frame[:3, :3], np.eye(3), atol=1e-6)


def test_tampered_and_truncated_model_files_are_refused(tmp_path):
    import shutil

    from useek.detector import resolve_model

    src = resolve_model("knife")
    for case in ("truncated", "garbage", "config"):
        run = tmp_path / case
        shutil.copytree(src, run)
        weights = run / "model.safetensors"
        data = weights.read_bytes()
        if case == "truncated":
            weights.write_bytes(data[: len(data) // 2])
        elif case == "garbage":
            weights.write_bytes(b"\x80\x04import os; os.system('echo pwned')" + data[100:200])
        else:
            (run / "config.json").write_text("{not json")
        expected = "config.json is not valid JSON" if case == "config" else "model.safetensors are corrupted or not safetensors"
        with pytest.raises((CheckpointError, ValueError), match=re.escape(expected)) as info:
            Detector.load(run)
        assert str(run) in str(info.value) or "config" in str(info.value) or "safetensors" in str(info.value).lower()
