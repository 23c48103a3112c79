"""Every shipped model loads by name offline, matches its folder and detects equivariantly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from useek.data.categories import get_category
from useek.data.synthetic import generate_shape, sample_annotated_cloud
from useek.detector import ZOO_DIR, Detector, shipped_models
from useek.geometry import apply_transform, random_transform


def test_at_least_one_model_is_shipped():
    assert "airplane" in shipped_models()


@pytest.mark.parametrize("name", shipped_models())
def test_shipped_model(name):
    metrics = json.loads((ZOO_DIR / name / "metrics.json").read_text())
    assert metrics["method"] == "useek" and 0 <= metrics["miou"] <= 1
    assert (ZOO_DIR / name / "TRAINED_WITH.md").is_file()
    assert (ZOO_DIR / name / "model.safetensors").stat().st_size < 8_000_000  # "a few MB"
    det = Detector.load(name)
    assert det.category == name
    if get_category(name).procedural:
        cloud = sample_annotated_cloud(generate_shape(name, 123_456), seed=1)[0].points
    else:  # equivariance holds on any cloud; a real one is not needed
        cloud = np.random.default_rng(7).normal(size=(2048, 3)).astype(np.float32) * [0.4, 0.2, 0.25]
    base = det.detect(cloud)
    assert base.xyz.shape == (det.num_keypoints, 3)
    for seed in range(5):
        T = random_transform(seed)
        kp = det.detect(apply_transform(T, cloud).astype(np.float32))
        assert np.array_equal(kp.indices, base.indices)
        assert np.allclose(kp.xyz, apply_transform(T, base.xyz), atol=1e-4)
