"""The Skeleton Merger variants of the paper's table: the SPRIN-encoder teacher and the ICP
wrapper (RANSAC on FPFH + ICP registration to a template)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from useek.baselines.registration import RegistrationSettings, register
from useek.baselines.skeleton_merger import TeacherICPDetector
from useek.data.synthetic import generate_shape, sample_annotated_cloud
from useek.geometry import apply_transform, invert_transform, random_transform, rotation_angle
from useek.models.config import SkeletonMergerConfig
from useek.models.invariant import InvariantNetConfig
from useek.models.skeleton_merger import SkeletonMerger
from useek.training.teacher import TEACHER_SIZES, teacher_model_config


def _sprin_teacher(k: int = 4) -> SkeletonMerger:
    torch.manual_seed(0)
    cfg = SkeletonMergerConfig(num_keypoints=k, encoder=InvariantNetConfig.tiny(k), head_hidden=(16,), activation_mlp=(16,))
    return SkeletonMerger(cfg).eval()


def _cloud(n: int = 512, seed: int = 0) -> np.ndarray:
    return sample_annotated_cloud(generate_shape("airplane", seed), n_points=n, seed=seed)[0].points.astype(np.float64)


def test_sprin_teacher_keypoints_are_exactly_equivariant():
    model = _sprin_teacher()
    P = torch.from_numpy(_cloud().astype(np.float32))[None]
    P = P - P.mean(1, keepdim=True)
    P = P / P.norm(dim=-1).max()
    R = torch.from_numpy(random_transform(3)[:3, :3].astype(np.float32))
    with torch.no_grad():
        a, b = model(P), model(P @ R.T)
    assert torch.allclose(a.weights, b.weights, atol=1e-5)
    assert torch.allclose(a.activations, b.activations, atol=1e-5)
    assert torch.allclose(a.keypoints @ R.T, b.keypoints, atol=1e-4)


def test_sprin_teacher_trains_one_step():
    model = _sprin_teacher().train()
    P = torch.from_numpy(_cloud(256).astype(np.float32))[None].repeat(2, 1, 1)
    out = model(P)
    (out.keypoints.square().sum() + out.activations.sum()).backward()
    grads = [p.grad for p in model.encoder.parameters() if p.requires_grad and p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_encoder_kind_round_trips_and_old_configs_load():
    for size in TEACHER_SIZES:
        cfg = teacher_model_config(5, size, 1024)
        again = SkeletonMergerConfig.from_dict(cfg.to_dict())
        assert again == cfg and again.encoder_kind == cfg.encoder_kind
    assert teacher_model_config(5, "sprin").encoder_kind == "invariant"
    old = teacher_model_config(5, "cpu").to_dict()
    del old["encoder_kind"]  # written before the encoder choice existed
    assert SkeletonMergerConfig.from_dict(old).encoder_kind == "pointnet2"
    bad = teacher_model_config(5, "cpu").to_dict()
    bad["encoder_kind"] = "transformer"
    with pytest.raises(ValueError, match="encoder_kind"):
        SkeletonMergerConfig.from_dict(bad)
    with pytest.raises(ValueError, match="teacher size"):
        teacher_model_config(5, "huge")


def test_registration_recovers_a_random_pose():
    P = _cloud(2048, seed=1)
    for i in range(5):
        T = random_transform(np.random.default_rng(i))
        result = register(apply_transform(T, P), P, RegistrationSettings(seed=i))
        # the same points moved: recovered to rounding, every point matched
        np.testing.assert_allclose(result.transform @ T, np.eye(4), atol=1e-6, err_msg=f"transform {i}")
        assert result.fitness == 1.0 and result.rmse < 1e-6


def test_registration_recovers_a_known_pose_between_two_samplings():
    # two disjoint halves of one cloud (no point in common), one moved by a known transform
    P = _cloud(4096, seed=3)
    half = np.random.default_rng(0).permutation(len(P))
    a, b = P[half[:2048]], P[half[2048:]]
    T = random_transform(np.random.default_rng(11))
    result = register(apply_transform(T, a), b)
    E = result.transform @ T  # the identity for a perfect registration
    assert rotation_angle(E[:3, :3]) < 0.03, rotation_angle(E[:3, :3])
    assert np.linalg.norm(E[:3, 3]) < 0.01 * np.ptp(P, axis=0).max()
    assert result.fitness > 0.9 and 0.0 < result.rmse < 0.02 * np.ptp(P, axis=0).max()


def _registration_case() -> tuple[np.ndarray, np.ndarray]:
    """A moved airplane onto another airplane (the ICP keypoint row's case: not an exact fit)."""
    return apply_transform(random_transform(np.random.default_rng(5)), _cloud(2048, seed=4)), _cloud(2048, seed=2)


_REGISTER_IN_SUBPROCESS = """
import sys
import numpy as np
from useek.baselines.registration import register
r = register(np.load(sys.argv[1]), np.load(sys.argv[2]))
print(r.transform.tobytes().hex(), np.float64([r.fitness, r.rmse]).tobytes().hex())
"""


def test_registration_repeats_exactly(tmp_path):
    source, target = _registration_case()
    first, second = register(source, target), register(source, target)
    assert np.array_equal(first.transform, second.transform)
    assert first.fitness == second.fitness and first.rmse == second.rmse
    # and in a fresh process on two threads (Open3D's own RANSAC differs from run to run there)
    np.save(tmp_path / "source.npy", source)
    np.save(tmp_path / "target.npy", target)
    env = dict(os.environ, OMP_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", _REGISTER_IN_SUBPROCESS, str(tmp_path / "source.npy"), str(tmp_path / "target.npy")],
                         capture_output=True, text=True, env=env, check=True).stdout.split()
    assert out == [first.transform.tobytes().hex(), np.float64([first.fitness, first.rmse]).tobytes().hex()]


def test_registration_bad_input():
    P = _cloud(256)
    with pytest.raises(ValueError, match="source"):
        register(P[:5], P)
    bad = P.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="target"):
        register(P, bad)


class _FixedTeacher:
    """Stands in for a teacher: returns fixed keypoints in the template's frame."""

    name = "fixed"

    def __init__(self, keypoints: np.ndarray) -> None:
        self.keypoints = keypoints

    def detect(self, points: np.ndarray) -> np.ndarray:
        return self.keypoints.copy()


def test_icp_wrapper_maps_template_keypoints_back_to_the_moved_cloud():
    template = _cloud(2048, seed=2)
    fixed = template[[0, 100, 500]]
    detector = TeacherICPDetector(_FixedTeacher(fixed), template)  # type: ignore[arg-type]
    T = random_transform(7)
    found = detector.detect(apply_transform(T, template))
    np.testing.assert_allclose(found, apply_transform(T, fixed), atol=1e-2)
    np.testing.assert_allclose(apply_transform(invert_transform(T), found), fixed, atol=1e-2)


def test_iss_fills_up_with_fps_when_it_finds_too_few_points():
    from useek.baselines.iss import ISSDetector, iss_keypoint_indices

    P = _cloud(512)
    found = iss_keypoint_indices(P)
    k = len(found) + 5
    kp = ISSDetector(k).detect(P)
    assert kp.shape == (k, 3) and len(np.unique(kp, axis=0)) == k
    assert all(np.isclose(P, row).all(axis=1).any() for row in kp)  # input points
