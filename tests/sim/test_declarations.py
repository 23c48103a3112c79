"""Declared objects without the shared data: the geometric keypoint rules on generated shapes, the
declaration's collision parts, KeypointNet keypoints and symmetry, and a score up to a symmetry."""

import json

import numpy as np
import pytest
import trimesh

from useek.geometry.transforms import axis_angle_to_matrix, make_transform
from useek.sim.keypoint_rules import airplane_keypoints, cup_keypoints, knife_keypoints
from useek.sim.scanned import load_declarations, load_declared


def _surface(mesh: trimesh.Trimesh, n: int = 6000) -> np.ndarray:
    return np.asarray(trimesh.sample.sample_surface(mesh, n, seed=0)[0])


def test_the_knife_rule_finds_tip_end_and_the_heel_on_the_edge_side():
    # a thick handle (y -0.1..0, 15 mm along x) and a thin blade (y 0..0.12, 3 mm) from the spine (z 0) down to the edge (z -0.03)
    handle = trimesh.creation.box([0.015, 0.1, 0.02], make_transform(None, [0.0, -0.05, -0.01]))
    blade = trimesh.creation.box([0.003, 0.12, 0.03], make_transform(None, [0.0, 0.06, -0.015]))
    kp = knife_keypoints(_surface(trimesh.util.concatenate([handle, blade])))
    assert kp[0][1] == pytest.approx(0.12, abs=2e-3) and kp[1][1] == pytest.approx(-0.1, abs=2e-3)
    assert kp[3][1] == pytest.approx(0.0, abs=6e-3) and kp[3][2] == pytest.approx(-0.03, abs=2e-3)  # the heel: edge end at the junction
    assert kp[2][2] > kp[3][2] + 0.02  # the spine junction above it
    with pytest.raises(ValueError, match="no blade-handle junction"):
        knife_keypoints(_surface(trimesh.creation.box([0.01, 0.2, 0.02])))  # no thinner part


def test_the_airplane_rule_puts_nose_tail_and_wingtips_on_the_extremes():
    fuselage = trimesh.creation.box([0.04, 0.04, 0.4])
    wing = trimesh.creation.box([0.36, 0.01, 0.06], make_transform(None, [0.0, 0.0, -0.02]))
    kp = airplane_keypoints(_surface(trimesh.util.concatenate([fuselage, wing])))
    assert kp[0][2] == pytest.approx(-0.2, abs=2e-3) and kp[2][2] == pytest.approx(0.2, abs=2e-3)
    assert kp[3][0] == pytest.approx(-0.18, abs=2e-3) and kp[5][0] == pytest.approx(0.18, abs=2e-3)


def test_the_cup_rule_has_a_rim_above_a_base_and_handle_keypoints_on_its_side():
    cup = trimesh.creation.cylinder(0.03, 0.08, transform=make_transform(axis_angle_to_matrix(np.array([1.0, 0, 0]), -np.pi / 2)))
    kp = cup_keypoints(_surface(cup))
    assert min(kp[i][1] for i in range(4)) > max(kp[i][1] for i in range(4, 8)) + 0.07
    assert all(kp[i][2] == pytest.approx(-0.03, abs=2e-3) for i in (8, 9, 10)) and kp[8][1] > kp[9][1] > kp[10][1]


def test_declarations_take_convex_parts_keypointnet_keypoints_and_a_symmetry(tmp_path):
    import yaml

    folder = tmp_path / "cup"
    folder.mkdir()
    trimesh.creation.box([0.05, 0.06, 0.05]).export(folder / "visual.obj")
    for i in range(2):
        trimesh.creation.box([0.05, 0.03, 0.05], make_transform(None, [0, 0.015 * (2 * i - 1), 0])).export(folder / f"part{i}.obj")
    (tmp_path / "ann.json").write_text(json.dumps([{"model_id": "abc", "keypoints": [{"semantic_id": 0, "xyz": [0.0, 0.03, 0.0]}]}]))
    entries = {"objects": [
        {"name": "parts", "category": "mug", "folder": "cup", "visual": "visual.obj", "collision": ["part0.obj", "part1.obj"], "up": "+y", "front": "+z",
         "keypoints": {"keypointnet": "ann.json", "model_id": "abc"}, "symmetry": "y", "scale": 2.0},
    ]}
    (tmp_path / "objects.yaml").write_text(yaml.safe_dump(entries))
    decl = load_declarations(tmp_path / "objects.yaml")["parts"]
    obj = load_declared(decl)
    assert [p.name for p in obj.collision_files] == ["part0.obj", "part1.obj"] and obj.symmetry == "y"
    np.testing.assert_allclose(obj.keypoints[0], [0.0, 0.06, 0.0])  # the annotation in the file's frame, scaled
    for bad, message in [
        ({"collision": []}, "non-empty list of part files"),
        ({"symmetry": "w"}, "symmetry: expected one of x, y, z"),
        ({"keypoints": {"keypointnet": "ann.json"}}, "a KeypointNet annotation is"),
    ]:
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"objects": [{**entries["objects"][0], **bad}]}))
        with pytest.raises(ValueError, match=message):
            load_declarations(tmp_path / "bad.yaml")
    (tmp_path / "other.yaml").write_text(yaml.safe_dump({"objects": [{**entries["objects"][0], "keypoints": {"keypointnet": "ann.json", "model_id": "zzz"}}]}))
    with pytest.raises(ValueError, match="does not annotate model 'zzz'"):
        load_declared(load_declarations(tmp_path / "other.yaml")["parts"])


def test_a_symmetric_object_is_scored_up_to_its_turn():
    from useek.sim.scoring import symmetric_frame

    wanted = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), 0.3), [0.1, 0.2, 0.3])
    turned = wanted @ make_transform(axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), 1.2))  # the cup turned about its own axis
    np.testing.assert_allclose(symmetric_frame(turned, wanted, "y"), wanted, atol=1e-2)
    tilted = wanted @ make_transform(axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), 0.5))
    from useek.geometry.transforms import rotation_angle

    assert rotation_angle(wanted[:3, :3].T @ symmetric_frame(tilted, wanted, "y")[:3, :3]) == pytest.approx(0.5, abs=1e-3)  # a tilt still counts
