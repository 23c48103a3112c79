"""Neural Descriptor Fields: exact SO(3) equivariance of the encoder, invariance of descriptors
under a joint rotation of cloud and queries, occupancy labels, training through the shared loop,
and the pose optimisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from repo_scripts import load_repo_script

from useek.baselines.ndf.model import NDFNet, normalize
from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings, _so3_exp
from useek.geometry import random_transform
from useek.geometry.transforms import make_transform, pose_error


def _net():
    torch.manual_seed(0)
    return NDFNet().double().eval()


def test_descriptors_of_rotated_queries_on_the_rotated_cloud_are_equal():
    net = _net()
    P = torch.randn(2, 300, 3, dtype=torch.float64) * torch.tensor([0.3, 0.1, 0.2], dtype=torch.float64)
    q = torch.randn(2, 50, 3, dtype=torch.float64) * 0.4
    for seed in range(5):
        T = torch.from_numpy(random_transform(seed))
        R, t = T[:3, :3], T[:3, 3]
        Pn, c, s = normalize(P)
        moved, c2, s2 = normalize(P @ R.T + t)
        z, z2 = net.encode(Pn), net.encode(moved)
        assert torch.allclose(z @ R.T, z2, atol=1e-10)  # equivariant latent
        # the same physical query, expressed in each normalised frame
        q_world = q * s + c
        q2 = ((q_world @ R.T + t) - c2) / s2
        assert torch.allclose(net.descriptors(z, q), net.descriptors(z2, q2), atol=1e-10)


def test_the_latent_tells_shapes_apart():
    """Regression: an encoder fed each point alone gave every centred cloud the same null latent,
    so the equivariance test above held trivially and the decoder saw no shape at all."""
    net = _net()
    gen = torch.Generator().manual_seed(1)
    slab = torch.randn(1, 400, 3, generator=gen, dtype=torch.float64) * torch.tensor([0.4, 0.1, 0.05], dtype=torch.float64)
    rod = torch.randn(1, 400, 3, generator=gen, dtype=torch.float64) * torch.tensor([0.05, 0.05, 0.4], dtype=torch.float64)
    za, zb = net.encode(normalize(slab)[0]), net.encode(normalize(rod)[0])
    assert torch.isfinite(za).all() and za.norm(dim=-1).mean() > 0.1
    assert (za - zb).norm() > 0.1 * za.norm()
    q = torch.randn(1, 30, 3, generator=gen, dtype=torch.float64) * 0.4
    assert (net.descriptors(za, q) - net.descriptors(zb, q)).abs().max() > 1e-3


def test_runs_of_the_old_encoder_are_refused():
    from useek.baselines.ndf.model import NDFConfig

    old = {"hidden": 64, "latent": 32, "decoder": [128, 128, 128]}
    with pytest.raises(ValueError, match="retrain"):
        NDFConfig.from_dict(old)
    assert NDFConfig.from_dict(NDFConfig().to_dict()) == NDFConfig()
    with pytest.raises(ValueError, match="more than 16 points"):
        _net().encode(torch.randn(1, 10, 3, dtype=torch.float64))


def test_so3_exp_is_a_rotation():
    R = _so3_exp(torch.tensor([[0.3, -1.2, 0.5], [0.0, 0.0, 1e-12]], dtype=torch.float64))
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-12)
    assert torch.allclose(torch.det(R), torch.ones(2, dtype=torch.float64))


@pytest.fixture(scope="module")
def ndf_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("ndf_data")
    generate_dataset("knife", 12, root, seed=9, workers=1, progress=False)
    return root


def test_ndf_overfit_command_records_the_network_it_fitted(ndf_data, tmp_path):
    """`useek ndf overfit --no-whitened` fits the ablation network and says so in its JSON."""
    import json

    from typer.testing import CliRunner

    from useek.cli import app

    out = tmp_path / "overfit.json"
    args = ["ndf", "overfit", "--data", str(ndf_data), "--category", "knife", "--labels", str(tmp_path), "--shapes", "2", "--steps", "2", "--threads", "1"]
    result = CliRunner().invoke(app, [*args, "--out", str(out), "--no-whitened"])
    assert result.exit_code == 0, result.output
    saved = json.loads(out.read_text())
    assert saved["model"]["whitened"] is False and len(saved["history"]) == 2 and saved["code_version"]
    assert CliRunner().invoke(app, [*args, "--out", str(out)]).exit_code == 0
    assert json.loads(out.read_text())["model"]["whitened"] is True
    assert CliRunner().invoke(app, [*args, "--out", str(out), "--latent", "8", "--decoder", "32, 16"]).exit_code == 0
    assert {k: json.loads(out.read_text())["model"][k] for k in ("latent", "decoder")} == {"latent": 8, "decoder": [32, 16]}
    for bad in ("32,x", "32,0", ","):
        result = CliRunner().invoke(app, [*args, "--out", str(out), "--decoder", bad])
        assert result.exit_code == 2 and "--decoder must be comma-separated positive integers" in result.output


@pytest.mark.slow
def test_occupancy_labels_and_training(ndf_data, tmp_path):
    from useek.baselines.ndf.training import OCCUPANCY_FILE, NDFSettings, NDFTask, evaluate_occupancy, load_ndf
    from useek.training.loop import FitConfig, fit

    task = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=1024), cache_dir=tmp_path)
    clouds, queries, occ = task.data["train"]
    assert clouds.shape[1:] == (1, 512, 3) and queries.shape[1:] == (1, 1024, 3)  # one variant: the complete cloud
    assert 0.02 < float(occ.mean()) < 0.5  # near-surface and free-space samples, some inside
    assert (tmp_path / OCCUPANCY_FILE).is_file()
    again = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=1024), cache_dir=tmp_path)  # from the cache
    assert torch.equal(again.data["train"][2], occ)
    result = fit(task, tmp_path / "run", FitConfig(epochs=4, batch_size=4, lr=3e-3, seed=0, progress=False))
    assert result.best_val_loss < 0.69  # below chance (log 2)
    net, config = load_ndf(tmp_path / "run", "knife")
    assert config["kind"] == "ndf"
    _the_trained_run_drives_the_simulator_method(tmp_path / "run", clouds[0, 0].double().numpy())
    with pytest.raises(ValueError, match="partial_views > 0"):  # a complete-cloud task has no views to score
        evaluate_occupancy(net, task, inputs="views")
    _the_evaluate_command_scores_complete_clouds_or_views(tmp_path / "run", ndf_data, tmp_path)
    with pytest.raises(ValueError, match="procedural"):
        NDFSettings("bathtub")


def _the_evaluate_command_scores_complete_clouds_or_views(run, data, tmp_path) -> None:
    """`useek ndf evaluate` records what the encoder read; `--views 2` scores two ring views of
    each validation shape against the same labels."""
    import json

    from typer.testing import CliRunner

    from useek.cli import app

    reports = {}
    for extra in ([], ["--views", "2"]):
        out = tmp_path / f"evaluate{len(extra)}.json"
        result = CliRunner().invoke(app, ["ndf", "evaluate", "--run", str(run), "--data", str(data), "--labels", str(tmp_path), "--threads", "1", "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        reports[len(extra)] = json.loads(out.read_text())
    complete, views = reports[0], reports[2]
    assert complete["inputs"] == "complete" and views["inputs"] == "2 ring views"
    assert views["clouds"] == 2 * complete["clouds"] == 2 * complete["shapes"]
    assert views["inside_rate"] == pytest.approx(complete["inside_rate"]) and views["bce"] != pytest.approx(complete["bce"])
    assert views["descriptor_gap"] > 0 and "descriptor_gap" not in complete


def test_table_views_are_their_own_cache_and_recorded_in_the_run(ndf_data, tmp_path):
    from useek.baselines.ndf.training import NDFSettings, NDFTask, cached_views, views_file

    table = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=1, view_kind="table"), cache_dir=tmp_path)
    assert views_file(1, "table") == "views_table_1.npz" and views_file(1) == "views_1.npz"
    assert (tmp_path / "views_table_1.npz").is_file() and not (tmp_path / "views_1.npz").exists()
    assert table.run_config()["view_kind"] == "table" and table.data["train"][0].shape[1] == 2
    ring = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=1), cache_dir=tmp_path)
    assert "view_kind" not in ring.run_config()  # ring runs keep the config they always had
    assert not torch.equal(ring.data["train"][0][:, 1], table.data["train"][0][:, 1])
    with pytest.raises(ValueError, match="view_kind must be one of"):
        NDFSettings("knife", partial_views=1, view_kind="bogus")
    with pytest.raises(ValueError, match="view kind must be one of"):
        cached_views(ndf_data, "03624134", [], 1, 64, kind="bogus")


def test_partial_view_training_draws_ring_views_with_the_complete_cloud(ndf_data, tmp_path):
    from useek.baselines.ndf.training import NDFSettings, NDFTask, views_file

    settings = NDFSettings("knife", samples_per_shape=256, partial_views=2)
    task = NDFTask(ndf_data, settings, cache_dir=tmp_path)
    clouds, queries, occ = task.data["train"]
    assert clouds.shape[1:] == (3, 512, 3) and queries.shape[1:] == (3, 256, 3)
    assert (tmp_path / views_file(2)).is_file() and task.run_config()["partial_views"] == 2
    # every variant is centred and scaled on its own: a view's centroid is not the complete cloud's
    assert torch.allclose(clouds.mean(dim=2), torch.zeros(3), atol=1e-5)
    assert torch.allclose(clouds.norm(dim=-1).amax(dim=2), torch.ones(1), atol=1e-5)
    assert not torch.allclose(queries[:, 0], queries[:, 1])  # so the same queries differ per variant
    # the views are of the shape itself, in its cloud's frame: every view point is near the complete cloud
    from scipy.spatial import cKDTree

    from useek.data.keypointnet import load_category

    first = list(load_category(ndf_data, "knife", split="train", semantic_ids=None).shapes)[0].points
    views = np.load(tmp_path / views_file(2))["views"]
    gap, _ = cKDTree(first).query(views[0].reshape(-1, 3))
    assert gap.max() < 0.05 * np.ptp(first, axis=0).max()
    again = NDFTask(ndf_data, settings, cache_dir=tmp_path)  # views from the cache
    assert torch.equal(again.data["train"][0], clouds)
    # another view count (as `useek ndf evaluate --views 1` on this folder) has its own cache file
    saved = (tmp_path / views_file(2)).read_bytes()
    one = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=1), cache_dir=tmp_path)
    assert one.data["train"][0].shape[1] == 2 and (tmp_path / views_file(1)).is_file()
    assert (tmp_path / views_file(2)).read_bytes() == saved
    batch = task.batch("train", torch.arange(6), torch.Generator().manual_seed(0))
    assert batch["points"].shape == (6, 512, 3) and batch["queries"].shape == (6, settings.queries, 3) and batch["occupancy"].shape == (6, settings.queries)
    drawn = [int(next(v for v in range(3) if torch.equal(batch["points"][i], clouds[i, v]))) for i in range(6)]
    assert len(set(drawn)) > 1  # variants are drawn, not always the complete cloud
    for i, v in enumerate(drawn):  # the queries come normalised for the cloud that was drawn
        assert all(any(torch.equal(q, row) for row in queries[i, v]) for q in batch["queries"][i][:5])
    with pytest.raises(ValueError, match="partial_views"):
        NDFSettings("knife", partial_views=-1)
    _occupancy_is_scored_on_each_view(task)


def _occupancy_is_scored_on_each_view(task) -> None:
    """``evaluate_occupancy(inputs="views")`` encodes each ring view in turn, with the queries
    normalised by that view, against the whole shape's labels: its BCE is the mean of the views'."""
    from useek.baselines.ndf.training import evaluate_occupancy

    torch.manual_seed(0)
    net = task.build_model().eval()
    clouds, queries, occ = task.data["train"]
    complete = evaluate_occupancy(net, task, "train")
    on_views = evaluate_occupancy(net, task, "train", inputs="views")
    assert complete["clouds"] == len(clouds) and on_views["clouds"] == 2 * len(clouds)
    assert on_views["inside_rate"] == pytest.approx(complete["inside_rate"])  # the same labels
    with torch.no_grad():
        per_view = [float(torch.nn.functional.binary_cross_entropy_with_logits(net.occupancy_logits(net.encode(clouds[:, v]), queries[:, v]), occ)) for v in (1, 2)]
    assert on_views["bce"] == pytest.approx(sum(per_view) / 2, rel=1e-4)
    assert on_views["bce"] != pytest.approx(complete["bce"], rel=1e-4)
    # how far each view's descriptors are from the complete cloud's, at the same queries
    from useek.baselines.ndf.model import descriptor_gap

    with torch.no_grad():
        whole = net.descriptors(net.encode(clouds[:, 0]), queries[:, 0])
        gaps = [descriptor_gap(net.descriptors(net.encode(clouds[:, v]), queries[:, v]), whole) for v in (1, 2)]
    assert on_views["descriptor_gap"] == pytest.approx(float(torch.cat(gaps).mean()), rel=1e-4) and on_views["descriptor_gap"] > 0
    assert "descriptor_gap" not in complete
    with pytest.raises(ValueError, match="inputs"):
        evaluate_occupancy(net, task, "train", inputs="partial")


def _the_trained_run_drives_the_simulator_method(run, cloud: np.ndarray) -> None:
    """``build_frame_method("ndf")`` and ``("ndf-object")``: the object frame and the pick are
    rigid poses. ``ndf``'s frame is the gripper query's match, so its pick is that match with no
    second search; ``ndf-object`` searches the object query, then the gripper. Without a run
    each asks for one."""
    from useek.baselines.ndf.pose import NDFPoseFinder
    from useek.manipulation.frames import frame_rule
    from useek.sim.methods import NDFFrameMethod, build_frame_method, needs_ndf_run

    assert NDFPoseFinder.from_run(run, resample=True).n_points == 512  # opt-in: the run's training size

    grip = make_transform(None, cloud[0])
    moved = cloud + [0.1, 0.0, 0.0]
    for name in ("ndf", "ndf-object"):
        method = build_frame_method(name, frame_rule("knife"), cloud, grip, {}, model=str(run), ndf_settings=(2, 32, 5))
        assert isinstance(method, NDFFrameMethod) and method.name == name and needs_ndf_run(name)
        assert method.finder.n_points is None  # clouds are encoded as observed
        frame, frame_s = method.frame(moved, {})
        pick, pick_s = method.pick(moved, frame)
        for pose in (frame, pick):
            np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-5)
        assert frame_s > 0
        if name == "ndf":  # the frame is the grasp's motion: the pick is the demo grasp moved by it
            assert pick_s == 0.0 and method.frame_query is method.grasp
            np.testing.assert_allclose(pick, frame @ grip, atol=1e-9)
            searched, _, _ = method.finder.find(moved, method.grasp)
            np.testing.assert_allclose(pick, searched, atol=1e-9)
        else:
            assert pick_s > 0 and method.frame_query is method.demo_object
        with pytest.raises(ValueError, match="--model"):
            build_frame_method(name, frame_rule("knife"), cloud, grip, {})
        assert method.target_frame(moved, {})[0] == pytest.approx(method.frame(moved, {})[0])  # no place demo: the same search
    assert not needs_ndf_run("useek")
    _the_place_demo_gives_the_target_frame(run, cloud, grip)


def _the_place_demo_gives_the_target_frame(run, cloud: np.ndarray, grip: np.ndarray) -> None:
    """``ndf-place-demo``: the pick as ``ndf``'s; the target frame is the search of the gripper
    query encoded on the place demonstration (the demo cloud and gripper moved together), times
    the inverse demo gripper, so the place puts the executed pick on that match."""
    from useek.geometry.transforms import invert_transform
    from useek.manipulation.frames import frame_rule
    from useek.manipulation.imitation import GraspTransfer
    from useek.sim.methods import build_frame_method, needs_place_demo

    rng = np.random.default_rng(4)
    to_place, to_target = random_transform(rng, 0.2), random_transform(rng, 0.2)
    placed = cloud @ to_place[:3, :3].T + to_place[:3, 3]
    target = cloud @ to_target[:3, :3].T + to_target[:3, 3]
    with pytest.raises(ValueError, match="place demonstration"):
        build_frame_method("ndf-place-demo", frame_rule("knife"), cloud, grip, {}, model=str(run), ndf_settings=(2, 32, 5))
    method = build_frame_method("ndf-place-demo", frame_rule("knife"), cloud, grip, {}, model=str(run), ndf_settings=(2, 32, 5), place=(placed, to_place @ grip))
    assert needs_place_demo("ndf-place-demo") and not needs_place_demo("ndf")
    assert method.finder.distance(placed, method.place, to_place @ grip) == pytest.approx(0.0, abs=1e-6)  # encoded on the placed view
    assert method.frame_query is method.grasp  # the pick is ndf's
    frame, _ = method.frame(cloud, {})
    target_frame, seconds = method.target_frame(target, {})
    found, _, _ = method.finder.find(target, method.place)
    np.testing.assert_allclose(target_frame, found @ invert_transform(grip), atol=1e-9)
    assert seconds > 0
    pick, _ = method.pick(cloud, frame)
    np.testing.assert_allclose(GraspTransfer.place(target_frame, frame, pick), found, atol=1e-6)


def test_the_descriptor_gap_is_relative_and_zero_on_equal_descriptors():
    from useek.baselines.ndf.model import descriptor_gap

    ref = torch.rand(2, 5, 4) + 0.5
    other = ref + 0.1 * torch.randn(2, 5, 4)
    assert torch.equal(descriptor_gap(ref, ref), torch.zeros(2))
    torch.testing.assert_close(descriptor_gap(3 * other, 3 * ref), descriptor_gap(other, ref))  # shrinking both cannot lower it
    torch.testing.assert_close(descriptor_gap(other, ref)[0], (other[0] - ref[0]).abs().mean() / ref[0].abs().mean())
    with pytest.raises(ValueError, match="same shape"):
        descriptor_gap(ref[:, :4], ref)


def test_the_centred_gap_is_not_lowered_by_an_offset_every_query_shares():
    """A descriptor offset common to every query lowers the plain relative gap (its denominator
    grows) but not the centred one; both ignore a common rescaling and are 0 on equal descriptors."""
    from useek.baselines.ndf.model import centred_descriptor_gap, descriptor_gap
    from useek.baselines.ndf.training import NDFSettings

    ref = torch.rand(2, 5, 4) + 0.5
    other = ref + 0.1 * torch.randn(2, 5, 4)
    offset = 20 * torch.ones(1, 1, 4)
    assert torch.equal(centred_descriptor_gap(ref, ref), torch.zeros(2))
    assert (descriptor_gap(other + offset, ref + offset) < 0.1 * descriptor_gap(other, ref)).all()
    torch.testing.assert_close(centred_descriptor_gap(other + offset, ref + offset), centred_descriptor_gap(other, ref))
    torch.testing.assert_close(centred_descriptor_gap(3 * other, 3 * ref), centred_descriptor_gap(other, ref))
    spread = (ref[0] - ref[0].mean(dim=0)).abs().mean()
    torch.testing.assert_close(centred_descriptor_gap(other, ref)[0], (other[0] - ref[0]).abs().mean() / spread)
    with pytest.raises(ValueError, match="same shape"):
        centred_descriptor_gap(ref[:, :4], ref)
    with pytest.raises(ValueError, match="consistency_gap"):
        NDFSettings("knife", partial_views=3, consistency=0.3, consistency_gap="absolute")


def test_the_contrastive_gap_asks_where_a_query_is():
    """Low when each view descriptor is nearest its own query's reference, high when the
    references are shuffled between far queries; unchanged by a common rescaling; queries
    nearer than the radius are no negatives; malformed input refused."""
    from useek.baselines.ndf.model import contrastive_descriptor_gap as gap

    gen = torch.Generator().manual_seed(0)
    positions = torch.rand(2, 60, 3, generator=gen) * 2 - 1
    ref = torch.randn(2, 60, 16, generator=gen)
    near = ref + 0.1 * torch.randn(2, 60, 16, generator=gen)
    shuffled = near[:, torch.randperm(60, generator=gen)]
    assert (gap(near, ref, positions) < 0.1).all() and (gap(shuffled, ref, positions) > 2.0).all()
    torch.testing.assert_close(gap(3 * near, 3 * ref, positions), gap(near, ref, positions))
    # every other query within the radius: no negatives left, so nothing to tell apart
    assert torch.allclose(gap(shuffled, ref, positions, radius=10.0), torch.zeros(2))
    assert gap(near, ref, positions, count=10).shape == (2,)
    with pytest.raises(ValueError, match="positions"):
        gap(near, ref, positions[:, :, :2])
    with pytest.raises(ValueError, match="positive"):
        gap(near, ref, positions, temperature=0.0)


def test_the_layer_balanced_distance_weighs_every_layer_the_same():
    """Per-layer magnitudes read each layer's block; a layer grown 100 times rules the plain L1
    distance but not the balanced one, which is unchanged by rescaling one layer of both and is
    the mean of the layers' relative gaps; mismatched widths and shapes are refused."""
    from useek.baselines.ndf.model import layer_balanced_distance, layer_magnitudes

    gen = torch.Generator().manual_seed(0)
    target = torch.rand(5, 6, generator=gen) + 0.5  # two layers of widths 2 and 4
    moved = target[None] + 0.1 * torch.randn(3, 5, 6, generator=gen)
    torch.testing.assert_close(layer_magnitudes(target, (2, 4)), torch.stack([target[:, :2].abs().mean(), target[:, 2:].abs().mean()]))
    assert layer_magnitudes(moved, [2, 4]).shape == (3, 2)
    grow = torch.tensor([1.0, 1.0, 100.0, 100.0, 100.0, 100.0])
    plain = lambda d, t: (d - t[None]).abs().mean(dim=(1, 2))  # noqa: E731
    torch.testing.assert_close(layer_balanced_distance(moved * grow, target * grow, (2, 4)), layer_balanced_distance(moved, target, (2, 4)))
    assert (plain(moved * grow, target * grow) > 50 * plain(moved, target)).all()
    by_layer = [(moved[..., s] - target[None, :, s]).abs().mean(dim=(1, 2)) / target[:, s].abs().mean() for s in (slice(0, 2), slice(2, 6))]
    torch.testing.assert_close(layer_balanced_distance(moved, target, (2, 4)), (by_layer[0] + by_layer[1]) / 2)
    assert torch.equal(layer_balanced_distance(target[None], target, (2, 4)), torch.zeros(1))
    with pytest.raises(ValueError, match="add up"):
        layer_balanced_distance(moved, target, (2, 3))
    with pytest.raises(ValueError, match=r"\(P, M, D\)"):
        layer_balanced_distance(moved[0], target, (2, 4))


def test_the_view_consistency_term_pulls_views_toward_the_complete_cloud(ndf_data, tmp_path):
    """``NDFSettings(consistency=w)``: each batch also carries the complete cloud and the same
    queries normalised by it, without changing the random stream; the loss is the BCE plus ``w``
    times the descriptor gap (0 when the drawn cloud is the complete one); a few steps on one
    batch with the term leave the views closer to the complete cloud than the same steps without."""
    from useek.baselines.ndf.model import NDFConfig, NDFNet
    from useek.baselines.ndf.training import NDFSettings, NDFTask, occupancy_loss

    small = NDFConfig(hidden=16, latent=8, decoder=(32, 32))
    plain = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=2, model=small), cache_dir=tmp_path)
    task = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=2, model=small, consistency=1.0), cache_dir=tmp_path)
    assert task.run_config()["consistency"] == 1.0 and "consistency" not in plain.run_config()  # runs made before the option resume
    centred = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=2, model=small, consistency=1.0, consistency_gap="centred"), cache_dir=tmp_path)
    assert centred.run_config()["consistency_gap"] == "centred" and "consistency_gap" not in task.run_config()
    decayed = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=2, model=small, consistency=1.0, descriptor_decay=0.01), cache_dir=tmp_path)
    assert decayed.run_config()["descriptor_decay"] == 0.01 and "descriptor_decay" not in task.run_config()
    indices = torch.arange(6)
    batch = task.batch("train", indices, torch.Generator().manual_seed(0))
    before = plain.batch("train", indices, torch.Generator().manual_seed(0))
    assert all(torch.equal(batch[k], before[k]) for k in before) and set(batch) - set(before) == {"complete_points", "complete_queries"}
    clouds, queries, occ = task.data["train"]
    assert torch.equal(batch["complete_points"], clouds[indices, 0])
    assert all(any(torch.equal(q, row) for row in queries[i, 0]) for i in range(6) for q in batch["complete_queries"][i][:3])
    torch.manual_seed(0)
    net = NDFNet(small)
    loss, parts = task.loss(net, batch)
    assert float(loss.detach()) == pytest.approx(parts["bce"] + parts["descriptor_gap"], rel=1e-5) and parts["descriptor_gap"] > 0
    from useek.baselines.ndf.model import centred_descriptor_gap

    with torch.no_grad():
        drawn = net.decode(net.encode(batch["points"]), batch["queries"])[1]
        whole = net.descriptors(net.encode(batch["complete_points"]), batch["complete_queries"])
    c_loss, c_parts = centred.loss(net, batch)
    assert c_parts["descriptor_gap"] == pytest.approx(float(centred_descriptor_gap(drawn, whole).mean()), rel=1e-5)
    assert float(c_loss.detach()) == pytest.approx(c_parts["bce"] + c_parts["descriptor_gap"], rel=1e-5)
    from useek.baselines.ndf.model import contrastive_descriptor_gap

    contrastive = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, partial_views=2, model=small, consistency=1.0, consistency_gap="contrastive"), cache_dir=tmp_path)
    _, k_parts = contrastive.loss(net, batch)
    assert k_parts["descriptor_gap"] == pytest.approx(float(contrastive_descriptor_gap(drawn, whole, batch["complete_queries"]).mean()), rel=1e-5)
    _, same = occupancy_loss(net, {**batch, "points": batch["complete_points"], "queries": batch["complete_queries"]}, 1.0)
    assert same["descriptor_gap"] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="complete_points"):
        occupancy_loss(net, before, 1.0)
    views = {"points": clouds[indices, 1], "queries": queries[indices, 1], "occupancy": occ[indices], "complete_points": clouds[indices, 0], "complete_queries": queries[indices, 0]}

    def gap_after(weight: float) -> float:
        torch.manual_seed(0)
        model = NDFNet(small)
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
        for _ in range(30):
            loss, _ = occupancy_loss(model, views, weight)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        return occupancy_loss(model, views, 1.0)[1]["descriptor_gap"]

    assert gap_after(5.0) < 0.8 * gap_after(0.0)  # measured: 0.26 against 0.39
    for bad, match in (({"consistency": -1.0}, "consistency"), ({"consistency": 1.0, "partial_views": 0}, "ring views")):
        with pytest.raises(ValueError, match=match):
            NDFSettings("knife", **{"partial_views": 2, **bad})


def test_the_descriptor_decay_adds_the_mean_squared_descriptor_and_holds_its_size():
    """``occupancy_loss(descriptor_decay=w)`` is the BCE plus w times the drawn cloud's mean
    squared descriptor (logged), with or without a consistency term; steps with it leave smaller
    descriptors than the same steps without; a negative weight is refused."""
    from useek.baselines.ndf.model import NDFConfig
    from useek.baselines.ndf.training import NDFSettings, occupancy_loss

    small = NDFConfig(hidden=16, latent=8, decoder=(32, 32))
    gen = torch.Generator().manual_seed(0)
    points = torch.randn(3, 64, 3, generator=gen) * torch.tensor([0.6, 0.2, 0.1])
    queries = torch.rand(3, 96, 3, generator=gen) * 2 - 1
    batch = {"points": points, "queries": queries, "occupancy": (queries.norm(dim=-1) < 0.4).float(),
             "complete_points": points, "complete_queries": queries}
    torch.manual_seed(0)
    net = NDFNet(small)
    plain, _ = occupancy_loss(net, batch)
    with torch.no_grad():
        square = net.decode(net.encode(points), queries)[1].square().mean()
    decayed, parts = occupancy_loss(net, batch, descriptor_decay=0.5)
    assert parts["descriptor_square"] == pytest.approx(float(square), rel=1e-5) and parts["bce"] == pytest.approx(float(plain.detach()), rel=1e-6)
    assert float(decayed.detach()) == pytest.approx(float(plain.detach()) + 0.5 * float(square), rel=1e-5)
    both, both_parts = occupancy_loss(net, batch, 1.0, "contrastive", descriptor_decay=0.5)
    assert float(both.detach()) == pytest.approx(both_parts["bce"] + both_parts["descriptor_gap"] + 0.5 * both_parts["descriptor_square"], rel=1e-5)

    def square_after(decay: float) -> float:
        torch.manual_seed(0)
        model = NDFNet(small)
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
        for _ in range(20):
            loss, _ = occupancy_loss(model, batch, 1.0, "contrastive", descriptor_decay=decay)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        return occupancy_loss(model, batch, descriptor_decay=1.0)[1]["descriptor_square"]

    assert square_after(1.0) < 0.5 * square_after(0.0)
    with pytest.raises(ValueError, match="descriptor_decay"):
        NDFSettings("knife", descriptor_decay=-0.1)


def test_a_run_starts_from_another_runs_weights(ndf_data, tmp_path):
    """``NDFTask(init=RUN)`` (`useek ndf train --init`): the network starts as the run's, the
    config records where from, and a run of another network is refused; `--latent` and
    `--decoder` size the network a run trains."""
    import json

    from useek.baselines.ndf.model import NDFConfig
    from useek.baselines.ndf.training import NDFSettings, NDFTask, load_ndf
    from useek.training.checkpoints import CheckpointError
    from useek.training.loop import FitConfig, fit

    small = NDFConfig(hidden=16, latent=8, decoder=(32, 32))
    settings = NDFSettings("knife", samples_per_shape=256, model=small)
    fit(NDFTask(ndf_data, settings, cache_dir=tmp_path), tmp_path / "first", FitConfig(epochs=1, batch_size=4, seed=0, progress=False, max_steps_per_epoch=2))
    trained, _ = load_ndf(tmp_path / "first", "knife")
    task = NDFTask(ndf_data, settings, cache_dir=tmp_path, init=tmp_path / "first")
    started = task.build_model()
    assert all(torch.equal(a, b) for a, b in zip(started.state_dict().values(), trained.state_dict().values()))
    assert task.run_config()["init"].endswith("first") and "init" not in NDFTask(ndf_data, settings, cache_dir=tmp_path).run_config()
    with pytest.raises(CheckpointError, match="differs"):
        NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, model=NDFConfig(hidden=16, latent=8, decoder=(16, 16))), cache_dir=tmp_path, init=tmp_path / "first")
    with pytest.raises(CheckpointError):
        NDFTask(ndf_data, settings, cache_dir=tmp_path, init=tmp_path / "nothing")
    from typer.testing import CliRunner

    from useek.cli import app

    args = ["ndf", "train", "--data", str(ndf_data), "--category", "knife", "--out", str(tmp_path / "second"), "--threads", "1", "--no-progress"]
    result = CliRunner().invoke(app, [*args, "--init", str(tmp_path / "first")])  # the default network is not the small one
    assert result.exit_code != 0 and "differs" in result.output
    sized = ["--latent", "8", "--decoder", "32,32", "--epochs", "1", "--max-steps", "1", "--batch-size", "2"]
    assert CliRunner().invoke(app, [*args, *sized]).exit_code == 0  # the network's size from the options, recorded in the run
    model = json.loads((tmp_path / "second" / "config.json").read_text())["model"]
    assert (model["latent"], model["decoder"], model["hidden"]) == (8, [32, 32], NDFConfig().hidden)


def test_convex_part_occupancy_equals_the_union_mesh_inside_test(ndf_data):
    from useek.baselines.ndf.training import convex_parts_contain, occupancy_samples, procedural_occupancy_input
    from useek.data.keypointnet import load_category

    shapes = list(load_category(ndf_data, "knife", split="train", semantic_ids=None).shapes)[:2]
    for sh in shapes:
        mesh, parts = procedural_occupancy_input(ndf_data, "03624134", sh.model_id)
        queries, inside = occupancy_samples(mesh, 2000, np.random.default_rng(1), parts=parts)
        assert 0.02 < inside.mean() < 0.6
        assert (inside == mesh.contains(queries)).mean() > 0.999  # ray parity on the watertight union
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    q = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [1.9, 0.1, 0.1], [-0.1, 0.0, 0.0]])
    assert convex_parts_contain([cube, cube + [1.0, 0, 0]], q).tolist() == [True, True, True, False]


@pytest.mark.slow
def test_pose_finder_returns_rigid_poses_and_lowers_the_distance():
    net = _net().float()
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(400, 3)) * [0.2, 0.05, 0.1] + [0.5, 0.0, 0.2]
    grip = random_transform(3)
    grip[:3, 3] = [0.55, 0.0, 0.22]
    settings = NDFPoseSettings(starts=3, queries=64, iterations=40)
    finder = NDFPoseFinder(net, settings)
    grasp = finder.encode_gripper(cloud, grip)
    assert grasp.local.shape == (64, 3)
    # the queries fill the box, axis by axis (element-wise, not a lexicographic list comparison)
    reach = np.abs(grasp.local).max(axis=0)
    assert np.all(reach <= np.asarray(settings.box)) and np.all(reach >= 0.8 * np.asarray(settings.box)), reach
    pose, dist, seconds = finder.find(cloud, grasp)
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-5)
    assert seconds > 0 and np.isfinite(dist)
    no_steps = NDFPoseFinder(net, NDFPoseSettings(starts=3, queries=64, iterations=1, noise=0.0))
    assert dist <= no_steps.find(cloud, no_steps.encode_gripper(cloud, grip))[1] + 1e-6


def test_pose_settings_from_values_take_an_optional_query_box():
    from useek.cli.common import _ndf_settings

    assert NDFPoseSettings.from_values(None) == NDFPoseSettings()
    assert NDFPoseSettings.from_values((10, 500, 500)) == NDFPoseSettings.original()
    wide = NDFPoseSettings.from_values(_ndf_settings("4,200,150,0.1,0.08,0.06"))
    assert (wide.starts, wide.queries, wide.iterations, wide.box) == (4, 200, 150, (0.1, 0.08, 0.06))
    assert np.abs(NDFPoseFinder(_net().float(), wide).encode_gripper(np.random.default_rng(0).normal(size=(50, 3)), np.eye(4)).local).max(axis=0)[0] > 0.08
    for text, message in [("4,200", "got 2 values"), ("4,200,150,0.1", "got 4 values"), ("4,x,150", "integers, then metres"), ("0,200,150", ">= 1"), ("4,200,150,0,0.1,0.1", "positive")]:
        with pytest.raises(ValueError, match=message):
            _ndf_settings(text)


def test_query_clouds_match_exactly_where_the_moved_demo_puts_them():
    """The optimum the search looks for is the right one: on the demo cloud moved by T, a query
    cloud (gripper box or object points) has distance 0 at T @ reference and not elsewhere."""
    net = _net().float()
    rng = np.random.default_rng(1)
    cloud = rng.normal(size=(400, 3)) * [0.2, 0.05, 0.1] + [0.5, 0.0, 0.2]
    grip = make_transform(None, [0.55, 0.0, 0.22])
    finder = NDFPoseFinder(net, NDFPoseSettings(queries=64))
    obj = finder.encode_object(cloud)
    np.testing.assert_allclose(obj.reference[:3, 3], cloud.mean(axis=0))
    assert obj.local.shape == (64, 3) and len({tuple(p) for p in obj.local.round(9)}) == 64
    T = random_transform(4, translation_range=0.3)
    moved = cloud @ T[:3, :3].T + T[:3, 3]
    for query in (finder.encode_gripper(cloud, grip), obj):
        at_truth = finder.distance(moved, query, T @ query.reference)
        off = finder.distance(moved, query, T @ query.reference @ make_transform(None, [0.03, 0.0, 0.0]))
        assert at_truth < 1e-3 * off


def test_a_search_started_at_the_exact_pose_stays_there():
    """find(around=...) refines from a given pose: on the demo cloud moved by T, every start
    begins at T @ reference, which is the optimum, so the search ends there."""
    net = _net().float()
    rng = np.random.default_rng(2)
    cloud = rng.normal(size=(400, 3)) * [0.2, 0.05, 0.1] + [0.5, 0.0, 0.2]
    finder = NDFPoseFinder(net, NDFPoseSettings(starts=2, queries=64, iterations=20, noise=0.0))
    grasp = finder.encode_gripper(cloud, make_transform(None, [0.55, 0.0, 0.22]))
    T = random_transform(5, translation_range=0.3)
    moved = cloud @ T[:3, :3].T + T[:3, 3]
    exact = T @ grasp.reference
    pose, distance, _ = finder.find(moved, grasp, around=exact)
    metres, radians = pose_error(pose, exact)
    assert metres < 5e-3 and radians < 0.05 and distance < 0.25 * finder.distance(moved, grasp, exact @ make_transform(None, [0.03, 0.0, 0.0]))
    with pytest.raises(ValueError, match="4x4 pose"):
        finder.find(moved, grasp, around=np.eye(3))


def test_the_finder_encodes_clouds_at_the_training_size():
    """With ``n_points`` every cloud is brought to that many points by FPS before it is encoded
    (the encoder's neighbourhoods depend on the density): the same descriptors as encoding the
    resampled cloud directly; a cloud already of that size is encoded as it is. FPS is
    pose-independent, so equivariance holds: the moved cloud's descriptors at the moved pose
    are the demo's."""
    from useek.geometry.sampling import resample_cloud

    net = _net().float()
    rng = np.random.default_rng(4)
    cloud = rng.normal(size=(900, 3)) * [0.2, 0.05, 0.1]
    grip = make_transform(None, [0.05, 0.0, 0.02])
    settings = NDFPoseSettings(queries=32)
    sized = NDFPoseFinder(net, settings, n_points=128)
    plain = NDFPoseFinder(net, settings)
    want = plain.encode_gripper(cloud[resample_cloud(cloud, 128)], grip).target
    torch.testing.assert_close(sized.encode_gripper(cloud, grip).target, want)
    assert not torch.allclose(plain.encode_gripper(cloud, grip).target, want, atol=1e-4)  # the density matters
    T = random_transform(3, translation_range=0.3)
    moved = cloud @ T[:3, :3].T + T[:3, 3]
    assert sized.distance(moved, sized.encode_gripper(cloud, grip), T @ grip) < 1e-4
    with pytest.raises(ValueError, match="neighbours"):
        NDFPoseFinder(net, settings, n_points=net.config.neighbours)


def _benchmark_script(name: str):
    """The module of ``benchmarks/<name>.py``."""
    return load_repo_script(f"benchmarks/{name}.py")


def _place_descriptors_script():
    return _benchmark_script("ndf_place_descriptors")


def test_the_place_descriptor_check_finds_the_exact_place_on_a_moved_copy(tmp_path):
    """benchmarks/ndf_place_descriptors.py on a saved episode whose target cloud is the initial
    cloud moved by the true motion: the exact place M @ G is as good as the pick G itself
    (equivariance); with a learning rate of 0 the refinement stays on the exact place, so its
    offset is measured from there; an episode whose target is another instance is refused."""
    script = _place_descriptors_script()
    net = _net().float()
    rng = np.random.default_rng(3)
    cloud = (rng.normal(size=(300, 3)) * [0.2, 0.05, 0.1] + [0.5, 0.0, 0.2]).astype(np.float32)
    initial, target = make_transform(None, [0.5, 0.0, 0.2]), random_transform(6, translation_range=0.3)
    motion = target @ np.linalg.inv(initial)
    moved = (cloud @ motion[:3, :3].T + motion[:3, 3]).astype(np.float32)
    grip = make_transform(None, [0.55, 0.0, 0.22])
    saved = {"cloud": cloud, "target_cloud": moved, "surface": cloud, "target_surface": moved, "initial": initial, "target": target,
             "instance": np.asarray("a"), "target_model": np.asarray("a"), "category": np.asarray("knife"),
             "demo_cloud/handle": cloud, "demo_gripper/handle": grip, "truth_pick/handle": grip}
    np.savez(tmp_path / "episode_0000.npz", **saved)
    finder = NDFPoseFinder(net, NDFPoseSettings(starts=2, queries=64, iterations=3, lr=0.0, noise=0.0))
    rows = script.episode_rows(tmp_path / "episode_0000.npz", finder)
    assert [r["observation"] for r in rows] == list(script.OBSERVATIONS)
    for r in rows:
        assert r["exact_distance"] == pytest.approx(r["pick_distance"], rel=1e-3), r
        assert r["refined_offset_m"] < 1e-5 and r["refined_offset_rad"] < 1e-3 and r["refined_distance"] == pytest.approx(r["exact_distance"], rel=1e-3)
    summary = script.summarize(rows)
    assert [s["refined_stays_near_exact"] for s in summary] == [1, 1, 1]
    assert "| camera | 1 |" in script.table(summary, "cmd", finder.s)
    same = script.normalization_row(tmp_path / "episode_0000.npz")  # the target is the moved cloud: the same normalisation
    assert same["radius_ratio"] == pytest.approx(1.0, abs=1e-5) and same["centroid_shift"] < 1e-5 and same["camera_to_complete_radius"] == pytest.approx(1.0)
    assert "| 1 | target / initial radius | 1.000 |" in script.normalization_table([same], "cmd")
    assert abs(same["camera_centroid_along_grasp_x_m"]) < 1e-6
    # a camera cloud missing the points beyond the grasp along its x axis has its centroid on the other side
    one_sided = dict(saved, cloud=cloud[cloud[:, 0] < 0.55])
    np.savez(tmp_path / "episode_0001.npz", **one_sided)
    half = script.normalization_row(tmp_path / "episode_0001.npz")
    expected = float(cloud[cloud[:, 0] < 0.55, 0].mean() - cloud[:, 0].mean())
    assert expected < -0.05 and half["camera_centroid_along_grasp_x_m"] == pytest.approx(expected, abs=1e-5)
    # at the scripted grasp (here the demo's own grasp on the demo cloud, and its moved copy) nothing differs
    truth = script.truth_row(tmp_path / "episode_0000.npz", finder)
    assert truth["initial_distance"] < 1e-6 and truth["target_distance"] < 1e-3 and truth["complete_distance"] < 1e-6
    assert max(truth["initial_view_gap"], truth["target_view_gap"], truth["initial_target_gap"]) < 1e-3
    assert "| 1 | 0.0000 |" in script.truth_table([truth], "cmd")
    np.savez(tmp_path / "episode_0001.npz", **{**saved, "target_model": np.asarray("b")})
    for check in (script.episode_rows, script.truth_row):
        with pytest.raises(ValueError, match="another instance"):
            check(tmp_path / "episode_0001.npz", finder)
    assert [r["observation"] for r in script.episode_rows(tmp_path / "episode_0000.npz", finder, kinds=("camera",))] == ["camera"]
    with pytest.raises(ValueError, match="unknown observation kinds"):
        script.episode_rows(tmp_path / "episode_0000.npz", finder, kinds=("lidar",))
    with pytest.raises(ValueError, match="no place demonstration"):
        script.place_demo_row(tmp_path / "episode_0000.npz", finder)
    # a place demo (the demo cloud and gripper moved together): the row holds the two searches'
    # offsets, the shifts in the scripted grasp's axes and the place taken back by the motion
    place_motion = random_transform(9, translation_range=0.3)
    placed_demo = {"demo_place_cloud/handle": (cloud @ place_motion[:3, :3].T + place_motion[:3, 3]).astype(np.float32), "demo_place_gripper/handle": place_motion @ grip}
    np.savez(tmp_path / "episode_0002.npz", **saved, **placed_demo)
    row = script.place_demo_row(tmp_path / "episode_0002.npz", finder)
    pick = finder.find(cloud, finder.encode_gripper(cloud, grip))[0]
    place = finder.find(moved, finder.encode_gripper(placed_demo["demo_place_cloud/handle"], placed_demo["demo_place_gripper/handle"]))[0]
    np.testing.assert_allclose(row["pick_shift_m"], grip[:3, :3].T @ (pick[:3, 3] - grip[:3, 3]), atol=1e-6)
    np.testing.assert_allclose(row["place_shift_m"], grip[:3, :3].T @ ((np.linalg.inv(motion) @ place)[:3, 3] - grip[:3, 3]), atol=1e-5)
    assert (row["commanded_place_offset_m"], row["commanded_place_offset_rad"]) == pytest.approx(pose_error(place, motion @ pick), abs=1e-5)
    assert "| 1 |" in script.place_demo_table([row], "cmd", finder.s)


def test_the_pick_profile_is_lowest_where_the_demo_grasp_sits_on_the_moved_object(tmp_path):
    """benchmarks/ndf_place_descriptors.py --pick-profile: on the demo object moved rigidly, every
    pairing's profile is ~0 where the demo grasp moved with it sits; with the episode's scripted
    grasp put 30 mm further along its x axis, the minimum is found 30 mm back (the sign of the
    shift); the profile values are the finder's distances; the table counts the shifts."""
    script = _place_descriptors_script()
    net = _net().float()
    rng = np.random.default_rng(4)
    cloud = (rng.normal(size=(300, 3)) * [0.2, 0.05, 0.1] + [0.5, 0.0, 0.2]).astype(np.float32)
    grip = make_transform(None, [0.55, 0.0, 0.22])
    motion = random_transform(7, translation_range=0.3)
    moved = (cloud @ motion[:3, :3].T + motion[:3, 3]).astype(np.float32)
    demo = {"demo_cloud/handle": cloud, "demo_gripper/handle": grip, "instance": np.asarray("a"), "target_model": np.asarray("a")}
    np.savez(tmp_path / "episode_0000.npz", cloud=cloud, surface=cloud, **{"truth_pick/handle": grip}, **demo)
    along = motion @ grip @ make_transform(None, [0.03, 0.0, 0.0])
    np.savez(tmp_path / "episode_0001.npz", cloud=moved, surface=moved, **{"truth_pick/handle": along}, **demo)
    finder = NDFPoseFinder(net, NDFPoseSettings(queries=64))
    shifts = np.linspace(-0.05, 0.05, 11)
    rows = script.pick_profile_rows(tmp_path / "episode_0001.npz", finder, tmp_path / "episode_0000.npz", shifts)
    assert [r["pairing"] for r in rows] == list(script.PROFILE_PAIRINGS)
    for r in rows:
        assert r["best_shift_m"] == pytest.approx(-0.03) and r["min_distance"] < 1e-4 < r["scripted_distance"], r
    query = finder.encode_gripper(cloud, grip)
    np.testing.assert_allclose(rows[0]["profile"], script.distance_profile(finder, moved, query, along, shifts), atol=1e-5)
    assert rows[0]["profile"][5] == pytest.approx(finder.distance(moved, query, along), abs=1e-5)
    poses = np.stack([along, motion @ grip, random_transform(8, translation_range=0.3)])  # batched = one encoding per pose
    one_by_one = [float((finder.encode(moved, P, query.local).target - query.target).abs().mean()) for P in poses]
    np.testing.assert_allclose(finder.distances(moved, query, poses), one_by_one, atol=1e-6)
    with pytest.raises(ValueError, match=r"\(P, 4, 4\)"):
        finder.distances(moved, query, along)
    assert "| view to view | 1 | -30 | -30 / -30 | 0 | 1 | 0 |" in script.pick_profile_table(rows, "cmd", finder.s)
    assert rows[0]["demo_magnitude"] == pytest.approx(float(query.target.abs().mean()))
    widths = net.config.decoder
    assert len(rows[0]["demo_layer_magnitudes"]) == len(widths)
    # the layers' magnitudes, weighed by their widths, make up the whole descriptor's
    assert np.dot(rows[0]["demo_layer_magnitudes"], widths) / sum(widths) == pytest.approx(rows[0]["demo_magnitude"], rel=1e-5)
    balanced = script.pick_profile_rows(tmp_path / "episode_0001.npz", finder, tmp_path / "episode_0000.npz", shifts, layer_balanced=True)
    for r in balanced:  # the balanced distance is 0 where the moved demo grasp sits too
        assert r["best_shift_m"] == pytest.approx(-0.03) and r["min_distance"] < 1e-4 < r["scripted_distance"], r
    np.testing.assert_allclose(balanced[0]["profile"], script.distance_profile(finder, moved, query, along, shifts, layer_balanced=True), atol=1e-5)
    assert "(layer-balanced)" in script.pick_profile_table(balanced, "cmd", finder.s, layer_balanced=True)
    with pytest.raises(ValueError, match="no demo grasp 'blade'"):
        script.pick_profile_rows(tmp_path / "episode_0001.npz", finder, tmp_path / "episode_0000.npz", shifts, demo_name="blade")


def test_a_fixed_input_scale_trains_on_what_the_simulator_feeds(ndf_data, tmp_path):
    """With NDFConfig.radius the training clouds (cloud-frame units) are normalised exactly as
    the pose finder normalises the same shape in metres: centred, divided by the fixed radius;
    the radius is recorded, refused when not positive, and absent from older configs."""
    from useek.baselines.ndf.model import NDFConfig
    from useek.baselines.ndf.training import NDFSettings, NDFTask, input_normalization, metres_per_unit
    from useek.data.keypointnet import load_category
    from useek.data.synthetic.dataset import procedural_meta
    from useek.geometry.sampling import resample_cloud

    radius = 0.15
    task = NDFTask(ndf_data, NDFSettings("knife", samples_per_shape=256, model=NDFConfig(radius=radius)), cache_dir=tmp_path)
    shape = load_category(ndf_data, "knife", split="train", semantic_ids=None).shapes[0]
    meta = procedural_meta(ndf_data, "03624134", shape.model_id)["normalization"]
    metric = shape.points[resample_cloud(shape.points, 512)] * float(meta["scale"]) + np.asarray(meta["center"])  # the mesh frame, metres
    as_finder_sees, _, scale = normalize(torch.as_tensor(metric, dtype=torch.float64)[None], radius)
    np.testing.assert_allclose(task.data["train"][0][0, 0].double().numpy(), as_finder_sees[0].numpy(), atol=1e-5)
    assert float(scale) == radius and task.run_config()["normalization"] == "centred, divided by 0.15 m"
    assert metres_per_unit(ndf_data, "03624134", shape.model_id) == float(meta["scale"])
    unit, _ = input_normalization(shape.points, None, None)
    assert np.linalg.norm(unit, axis=1).max() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="metres per unit"):
        input_normalization(shape.points, radius, None)
    assert NDFConfig.from_dict(NDFConfig(radius=radius).to_dict()).radius == radius
    assert "radius" not in NDFConfig().to_dict() and NDFConfig.from_dict(NDFConfig().to_dict()).radius is None  # older runs' records, which resume
    with pytest.raises(ValueError, match="positive length"):
        NDFConfig(radius=0.0)


def test_the_layer_growth_report_tells_growth_the_head_does_not_read(tmp_path):
    """benchmarks/ndf_layer_growth.py: the head-direction share is 1 for activations varying
    along the head's weights and falls when they grow across them; a run's rows hold its
    per-layer magnitudes (those of the demo query's descriptors) and the table their ratios."""
    script = _benchmark_script("ndf_layer_growth")
    gen = torch.Generator().manual_seed(0)
    weight = torch.randn(8, generator=gen)
    along = torch.randn(20, 1, generator=gen) * weight[None]
    assert script.head_direction_share(along, weight) == pytest.approx(1.0)
    across = torch.randn(20, 8, generator=gen)
    across = across - (across @ weight)[:, None] * weight[None] / weight.square().sum()
    assert script.head_direction_share(along + 100 * across, weight) < 1e-3
    assert script.head_direction_share(torch.ones(5, 8), weight) == 0.0
    with pytest.raises(ValueError, match="must be"):
        script.head_direction_share(along, weight[:4])
    net = _net().float()
    rng = np.random.default_rng(5)
    cloud = (rng.normal(size=(300, 3)) * [0.2, 0.05, 0.1]).astype(np.float32)
    grip = make_transform(None, [0.05, 0.0, 0.02])
    np.savez(tmp_path / "episode_0000.npz", **{"demo_cloud/handle": cloud, "demo_gripper/handle": grip})
    finder = NDFPoseFinder(net, NDFPoseSettings(queries=32))
    rows = script.run_rows(finder, [tmp_path / "episode_0000.npz"])
    from useek.baselines.ndf.model import layer_magnitudes

    np.testing.assert_allclose(rows[0]["layer_magnitudes"], layer_magnitudes(finder.encode_gripper(cloud, grip).target, net.config.decoder).numpy(), rtol=1e-6)
    assert 0.0 <= rows[0]["head_share"] <= 1.0 and rows[0]["mean_abs_logit"] >= 0.0
    assert rows[0]["head_weight"] == pytest.approx(float(net.occupancy.weight.detach().abs().mean()))
    doubled = [dict(rows[0], layer_magnitudes=[2 * m for m in rows[0]["layer_magnitudes"]])]
    table = script.growth_table({"a": rows, "b": doubled}, "cmd")
    assert "| b | 1 |" in table and " / ".join(["2"] * len(net.config.decoder)) in table
    np.savez(tmp_path / "episode_0001.npz", cloud=cloud)
    with pytest.raises(ValueError, match="no demo grasp"):
        script.run_rows(finder, [tmp_path / "episode_0001.npz"])
