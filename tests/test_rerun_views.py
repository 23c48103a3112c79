"""Rerun recordings hold the logged entities: read back with Rerun's own reader."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rerun")

from rerun.chunk import RrdReader  # noqa: E402

from useek.geometry.transforms import make_transform  # noqa: E402


def entities(path) -> dict[str, list]:
    """Entity path -> the record batches logged to it."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def test_a_detection_holds_its_cloud_and_keypoints_by_channel(tmp_path):
    from useek.rerun_views import log_detection

    cloud = np.random.default_rng(0).normal(size=(300, 3))
    keypoints = cloud[[3, 50, 100]]
    found = entities(log_detection(tmp_path / "d.rrd", cloud, keypoints))
    assert {"/world/cloud", "/world/keypoints"} <= set(found)
    batch = found["/world/keypoints"][0]
    positions = np.asarray(batch.column("Points3D:positions").to_pylist()[0])
    np.testing.assert_allclose(positions, keypoints, atol=1e-6)
    assert batch.column("Points3D:class_ids").to_pylist()[0] == [0, 1, 2]
    assert len(found["/world/cloud"][0].column("Points3D:positions").to_pylist()[0]) == 300


def test_an_episode_log_holds_the_hand_path_and_the_stages_on_sim_time(tmp_path):
    from useek.rerun_views import EpisodeLog

    class FakeScene:
        steps = 0
        step_hooks: list = []

    scene = FakeScene()
    log = EpisodeLog(tmp_path / "e.rrd", every=2)
    pose = {"T": make_transform(None, [0.5, 0.0, 0.3])}
    log.attach(scene, lambda: pose["T"])
    log.stage("approach")
    for step in range(1, 7):
        scene.steps = step
        pose["T"] = make_transform(None, [0.5, 0.0, 0.3 - 0.01 * step])
        for hook in scene.step_hooks:
            hook(step)
    log.stage("lift")
    log.close()
    found = entities(tmp_path / "e.rrd")
    assert {"/world/hand", "/world/hand_path", "/stage"} <= set(found)
    path = found["/world/hand_path"][-1].column("LineStrips3D:strips").to_pylist()[-1][-1]
    np.testing.assert_allclose(np.asarray(path)[:, 2], [0.28, 0.26, 0.24], atol=1e-6)  # every 2nd step
    texts = [t for b in found["/stage"] for t in b.column("TextDocument:text").to_pylist()]
    assert [t[0] if isinstance(t, list) else t for t in texts] == ["approach", "lift"]
    assert "sim_time" in found["/world/hand"][0].schema.names


def test_a_recording_must_be_an_rrd_file(tmp_path):
    from useek.rerun_views import recording

    with pytest.raises(ValueError, match="a Rerun recording is a .rrd file"):
        recording(tmp_path / "view.html")
