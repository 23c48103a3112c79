"""Is NDF's place lost by its descriptors or by its search? Replays NDF's two pose searches on
episodes' saved observations (``useek sim evaluate --save-observations N``), without physics.

    python benchmarks/ndf_place_descriptors.py ../runs/obs_knife/observations \\
        --ndf-run ../runs/ndf_seed0/knife --out docs/results/ndf/place_descriptors_knife_seed0.md

In an ``ndf`` episode the demo gripper's query cloud is searched on the observed cloud (the
pick, ``G``) and on the target cloud (``G_target``); the place carries the object so that the
grasp lands on ``G_target``. The exact place is ``M @ G``, with ``M`` the object's true motion
from its initial to its target pose. For every episode this script measures the mean L1
descriptor distance of the query at ``G_target`` (what the search found) and at ``M @ G`` (where
it should have landed), and refines from ``M @ G`` (every start begins there) to see whether the
exact place sits in a basin of its own. Each search runs on the camera clouds the method saw, on
complete surface samples of the same objects, and on the camera cloud with a complete target,
which tells the partial views from the descriptors themselves.

- found distance < exact distance: the descriptors rank the wrong pose first (search is not the
  cause);
- exact distance < found distance: a better pose exists and the search missed it.

With ``--normalization``, no NDF runs: the script reports how much the encoder's input
normalisation (each cloud centred on its centroid and scaled by its farthest point) differs
between the initial and the target camera cloud of one object, the other suspect for
view-dependent descriptors:

    python benchmarks/ndf_place_descriptors.py ../runs/obs_knife/observations --normalization --episodes 50

With ``--at-truth``, no search runs either: the demo query is compared at the instance's scripted
grasp on the initial camera cloud and at the same grasp moved by ``M`` on the target camera
cloud, and each camera cloud's descriptors there are compared with the complete surface's
(:func:`useek.baselines.ndf.model.descriptor_gap`): how far the field depends on the view on the
episodes' own clouds.

With ``--place-demo``, ``ndf-place-demo``'s two searches (observations saved by a run of that
method, which hold the demo object's view at the place pose): the pick ``G`` (the demo query on
the initial cloud) and the place grasp ``P`` (the place demo's query on the target cloud). Each
is compared with the instance's scripted grasp ``T`` (``P`` brought back by ``M``), in the
scripted gripper's axes, and the commanded place ``P`` with the exact ``M @ G``: whether the two
searches land on the same part of the object.

With ``--pick-profile``, no search: the pick query's mean L1 distance along a line through each
episode's scripted grasp ``T`` (``T`` moved along its own x axis, on the knife the handle's
axis, by ``--span``), with the demo query encoded on camera views or on complete surfaces and
searched on either: the simulator's own demo (its view of the demo object), and the first saved
episode's object at its scripted grasp as the demo for the other episodes. Where the profile's
minimum lies tells a field that puts the demo grasp elsewhere on the object (the search only
finds that minimum) from a search that misses it. Its table gives the demo descriptors' mean
magnitude per decoder layer too; with ``--layer-balanced`` the profile's distance weighs every
layer the same (:func:`useek.baselines.ndf.model.layer_balanced_distance`): whether a field is
lost by one layer outgrowing the others.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path

import numpy as np

from useek.baselines.ndf.model import layer_magnitudes
from useek.geometry.normalization import normalize_unit_sphere
from useek.geometry.transforms import pose_error
from useek.io import atomic_write_text, print_or_write
from useek.provenance import portable_command

#: A place within this of the exact one counts as right (metres, radians).
NEAR_M, NEAR_RAD = 0.05, 0.2
#: observation kind: (the initial cloud, the target cloud) of the saved episode
OBSERVATIONS = {"camera": ("cloud", "target_cloud"), "complete": ("surface", "target_surface"), "camera, complete target": ("cloud", "target_surface")}


def _same_instance_episode(path: Path):
    """The saved episode at ``path``, whose target must be the picked instance (else the exact
    place, the initial grasp moved by the true motion, is unknown)."""
    saved = np.load(path)
    if str(saved["target_model"]) != str(saved["instance"]):
        raise ValueError(f"{path}: the target is another instance ({saved['target_model']}): its exact place is unknown")
    return saved


def episode_rows(path: Path, finder, demo_name: str | None = None, kinds: tuple[str, ...] = tuple(OBSERVATIONS)) -> list[dict]:
    """One row per observation kind of ``kinds`` (keys of :data:`OBSERVATIONS`) of one saved episode."""
    unknown = [k for k in kinds if k not in OBSERVATIONS]
    if unknown:
        raise ValueError(f"unknown observation kinds {unknown}; choose among {list(OBSERVATIONS)}")
    saved = _same_instance_episode(path)
    name = _demo_name(saved, path, demo_name)
    query = finder.encode_gripper(saved[f"demo_cloud/{name}"], saved[f"demo_gripper/{name}"])
    motion = saved["target"] @ np.linalg.inv(saved["initial"])
    rows, picks = [], {}
    for kind in kinds:
        initial_key, target_key = OBSERVATIONS[kind]
        cloud, target = saved[initial_key], saved[target_key]
        if initial_key not in picks:
            picks[initial_key] = finder.find(cloud, query)[:2]
        pick, pick_distance = picks[initial_key]
        found, found_distance, _ = finder.find(target, query)
        exact = motion @ pick
        refined, refined_distance, _ = finder.find(target, query, around=exact)
        found_m, found_rad = pose_error(found, exact)
        refined_m, refined_rad = pose_error(refined, exact)
        truth_m, truth_rad = pose_error(pick, saved[f"truth_pick/{name}"])
        rows.append({
            "episode": path.stem, "observation": kind, "pick_distance": pick_distance, "found_distance": found_distance,
            "exact_distance": finder.distance(target, query, exact), "refined_distance": refined_distance,
            "found_offset_m": found_m, "found_offset_rad": found_rad, "refined_offset_m": refined_m, "refined_offset_rad": refined_rad,
            "pick_offset_m": truth_m, "pick_offset_rad": truth_rad,
        })
    return rows


_FINDER = None
_KINDS: tuple[str, ...] = tuple(OBSERVATIONS)


#: pick-profile pairing: (the demo's cloud, the searched cloud) of the saved episodes; "demo" is
#: the simulator's demo view with its gripper, the other kinds are the first episode's clouds
#: at its scripted grasp.
PROFILE_PAIRINGS = {
    "simulator demo to view": ("demo", "cloud"), "view to view": ("cloud", "cloud"), "complete to complete": ("surface", "surface"),
    "view to complete": ("cloud", "surface"), "complete to view": ("surface", "cloud"),
}


def _demo_name(saved, path: Path, demo_name: str | None, prefix: str = "demo_gripper/") -> str:
    """The demo grasp ``demo_name`` (default: the first) among the saved keys starting with ``prefix``."""
    names = sorted(k.split("/", 1)[1] for k in saved.files if k.startswith(prefix))
    name = demo_name or (names[0] if names else None)
    if name not in names:
        raise ValueError(f"{path}: no demo grasp {name!r} (keys {prefix}*); it has {names}")
    return name


def distance_profile(
    finder, cloud: np.ndarray, query, pose: np.ndarray, shifts: np.ndarray, axis: int = 0, layer_balanced: bool = False
) -> np.ndarray:
    """The query's mean L1 distance (or its layer-balanced one) on ``cloud`` with its frame at
    ``pose`` moved by each of ``shifts`` (metres) along the pose's own ``axis``."""
    poses = np.repeat(np.asarray(pose, dtype=np.float64)[None], len(shifts), axis=0)
    poses[:, :3, 3] += np.asarray(shifts, dtype=np.float64)[:, None] * poses[:, :3, axis]
    return finder.distances(cloud, query, poses, layer_balanced=layer_balanced)


def pick_profile_rows(
    path: Path, finder, reference: Path, shifts: np.ndarray, demo_name: str | None = None, layer_balanced: bool = False
) -> list[dict]:
    """One row per :data:`PROFILE_PAIRINGS` entry for one saved episode: the shift along the
    scripted grasp's x axis at which the pick query's distance is lowest, the distances there
    and at the scripted grasp itself, and the whole profile. ``reference`` is the saved episode
    whose object, at its scripted grasp, is the demo of the pairings other than the simulator's;
    ``layer_balanced``: the profile of :func:`distance_profile` with every layer weighed the same."""
    saved, ref = np.load(path), np.load(reference)
    name = _demo_name(saved, path, demo_name)
    truth = saved[f"truth_pick/{name}"]
    rows = []
    for pairing, (demo_kind, kind) in PROFILE_PAIRINGS.items():
        if demo_kind == "demo":
            query = finder.encode_gripper(saved[f"demo_cloud/{name}"], saved[f"demo_gripper/{name}"])
        else:
            query = finder.encode_gripper(ref[demo_kind], ref[f"truth_pick/{name}"])
        at_truth, *profile = distance_profile(finder, saved[kind], query, truth, np.concatenate([[0.0], shifts]), layer_balanced=layer_balanced)
        profile = np.asarray(profile)
        best = int(np.argmin(profile))
        rows.append({
            "episode": path.stem, "pairing": pairing, "best_shift_m": float(shifts[best]), "min_distance": float(profile[best]),
            "scripted_distance": float(at_truth), "demo_magnitude": float(query.target.abs().mean()),
            "demo_layer_magnitudes": layer_magnitudes(query.target, finder.model.config.decoder).tolist(),
            "profile": profile.round(5).tolist(),
        })
    return rows


def pick_profile_table(rows: list[dict], command: str, settings, tolerance: float = 0.02, layer_balanced: bool = False) -> str:
    """Per pairing: the medians and spread of the profile minimum's shift, and how many
    episodes have it within ``tolerance`` of the scripted grasp or beyond it on either side;
    the demo descriptors' mean magnitude (``|descriptor|``, all layers and per decoder layer)
    sets the distances' scale. ``layer_balanced`` names the distance the rows were made with."""
    mm = f"{tolerance * 1000:.0f}"
    lines = [
        "# NDF's pick: the demo query's distance along the handle through the scripted grasp", "",
        f"Command: `{command}`", "",
        f"Query: {settings.queries} points in the box {settings.box} m about the gripper. Shift: along the scripted gripper's x axis "
        "(on the knife the handle's axis, + toward the handle's end), metres; the profile's lowest point.",
        "Distance: " + ("the mean over decoder layers of each layer's mean L1 distance over its demo magnitude (layer-balanced)." if layer_balanced else "the mean L1 distance over all descriptor channels (the method's)."), "",
        f"| demo to searched cloud | episodes | median shift (mm) | 10 % / 90 % (mm) | within {mm} mm | below -{mm} mm | above +{mm} mm | "
        "median distance at the scripted grasp / at the minimum | mean demo descriptor magnitude | per decoder layer, first to last |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for pairing in PROFILE_PAIRINGS:
        rs = [r for r in rows if r["pairing"] == pairing]
        if not rs:
            continue
        shift = np.array([r["best_shift_m"] for r in rs])
        lines.append(
            f"| {pairing} | {len(rs)} | {1000 * np.median(shift):+.0f} | {1000 * np.percentile(shift, 10):+.0f} / {1000 * np.percentile(shift, 90):+.0f} | "
            f"{int((np.abs(shift) <= tolerance + 1e-9).sum())} | {int((shift < -tolerance - 1e-9).sum())} | {int((shift > tolerance + 1e-9).sum())} | "
            f"{np.median([r['scripted_distance'] for r in rs]):.3f} / {np.median([r['min_distance'] for r in rs]):.3f} | "
            f"{np.mean([r['demo_magnitude'] for r in rs]):.3f} | {' / '.join(f'{m:.3f}' for m in np.mean([r['demo_layer_magnitudes'] for r in rs], axis=0))} |"
        )
    return "\n".join(lines) + "\n"


def _start_worker(run: Path, settings, kinds: tuple[str, ...], resample: bool) -> None:
    global _FINDER, _KINDS
    import torch

    from useek.baselines.ndf.pose import NDFPoseFinder

    torch.set_num_threads(1)
    _FINDER, _KINDS = NDFPoseFinder.from_run(run, settings, resample=resample), kinds


def _episode_rows(path: Path) -> list[dict]:
    return episode_rows(path, _FINDER, kinds=_KINDS)


def _truth_rows(path: Path) -> list[dict]:
    return [truth_row(path, _FINDER)]


def _place_demo_rows(path: Path) -> list[dict]:
    return [place_demo_row(path, _FINDER)]


def _pick_profile_rows(path: Path, reference: Path, shifts: np.ndarray, layer_balanced: bool) -> list[dict]:
    return pick_profile_rows(path, _FINDER, reference, shifts, layer_balanced=layer_balanced)


def place_demo_row(path: Path, finder, demo_name: str | None = None) -> dict:
    """``ndf-place-demo`` replayed on one saved episode: the pick ``G``'s and the place grasp
    ``P``'s offsets from the scripted grasp ``T`` (translation in ``T``'s axes, x along the
    gripper's first axis; ``P`` taken back to the initial pose by the true motion ``M``), and the
    commanded place ``P`` against the exact ``M @ G``."""
    saved = _same_instance_episode(path)
    if not any(k.startswith("demo_place_cloud/") for k in saved.files):
        raise ValueError(f"{path}: no place demonstration (save observations from a run of --method ndf-place-demo)")
    name = _demo_name(saved, path, demo_name, prefix="demo_place_cloud/")
    pick_query = finder.encode_gripper(saved[f"demo_cloud/{name}"], saved[f"demo_gripper/{name}"])
    place_query = finder.encode_gripper(saved[f"demo_place_cloud/{name}"], saved[f"demo_place_gripper/{name}"])
    truth, motion = saved[f"truth_pick/{name}"], saved["target"] @ np.linalg.inv(saved["initial"])
    pick = finder.find(saved["cloud"], pick_query)[0]
    place = finder.find(saved["target_cloud"], place_query)[0]
    back = np.linalg.inv(motion) @ place
    in_truth = lambda pose: truth[:3, :3].T @ (pose[:3, 3] - truth[:3, 3])  # noqa: E731
    place_m, place_rad = pose_error(place, motion @ pick)
    return {
        "episode": path.stem, "pick_shift_m": in_truth(pick).tolist(), "place_shift_m": in_truth(back).tolist(),
        "pick_rad": pose_error(pick, truth)[1], "place_rad": pose_error(back, truth)[1],
        "commanded_place_offset_m": place_m, "commanded_place_offset_rad": place_rad,
    }


def place_demo_table(rows: list[dict], command: str, settings) -> str:
    """Medians over the episodes of :func:`place_demo_row`."""
    col = {k: np.array([r[k] for r in rows]) for k in rows[0] if k != "episode"}
    near = lambda m, rad: int(((m <= NEAR_M) & (rad <= NEAR_RAD)).sum())  # noqa: E731
    shift = lambda key, axis: f"{1000 * np.median(col[key][:, axis]):+.1f}"  # noqa: E731
    lines = [
        "# ndf-place-demo replayed: where the pick and the place grasp land on the object", "",
        f"Command: `{command}`", "",
        f"Search: {settings.starts} starts x {settings.queries} query points x {settings.iterations} iterations.",
        "Shifts: from the instance's scripted grasp, in its gripper axes (x, y: closing, z: approach), signed medians in mm.",
        f"Near: within {NEAR_M * 1000:.0f} mm and {NEAR_RAD} rad.", "",
        "| episodes | pick shift x / y / z | place grasp shift x / y / z | median pick, place angle to the scripted grasp (rad) | pick near scripted | place grasp near scripted | median commanded place offset (mm / rad) | commanded place near exact |",
        "|---|---|---|---|---|---|---|---|",
        f"| {len(rows)} | {' / '.join(shift('pick_shift_m', a) for a in range(3))} | {' / '.join(shift('place_shift_m', a) for a in range(3))} | "
        f"{np.median(col['pick_rad']):.3f}, {np.median(col['place_rad']):.3f} | "
        f"{near(np.linalg.norm(col['pick_shift_m'], axis=1), col['pick_rad'])} | {near(np.linalg.norm(col['place_shift_m'], axis=1), col['place_rad'])} | "
        f"{1000 * np.median(col['commanded_place_offset_m']):.1f} / {np.median(col['commanded_place_offset_rad']):.3f} | "
        f"{near(col['commanded_place_offset_m'], col['commanded_place_offset_rad'])} |",
    ]
    return "\n".join(lines) + "\n"


def summarize(rows: list[dict]) -> list[dict]:
    """Per observation kind: medians and counts over the episodes."""
    out = []
    for kind in OBSERVATIONS:
        rs = [r for r in rows if r["observation"] == kind]
        if not rs:
            continue
        col = {k: np.array([r[k] for r in rs]) for k in rs[0] if k not in ("episode", "observation")}
        near = lambda m, rad: int(((col[m] <= NEAR_M) & (col[rad] <= NEAR_RAD)).sum())  # noqa: E731
        out.append({
            "observation": kind, "episodes": len(rs),
            **{f"median_{k}": float(np.median(v)) for k, v in col.items()},
            "found_near_exact": near("found_offset_m", "found_offset_rad"),
            "refined_stays_near_exact": near("refined_offset_m", "refined_offset_rad"),
            "exact_below_found": int((col["exact_distance"] < col["found_distance"]).sum()),
            "refined_below_found": int((col["refined_distance"] < col["found_distance"]).sum()),
        })
    return out


def truth_row(path: Path, finder, demo_name: str | None = None) -> dict:
    """At the scripted grasp ``T`` of one saved episode: the demo query's mean L1 distance on the
    initial camera cloud at ``T`` and on the target camera cloud at ``M @ T``, and the relative
    descriptor gaps there of each camera cloud from the complete surface and of the target camera
    cloud from the initial one (the same grasp on the same object, seen twice)."""
    from useek.baselines.ndf.model import descriptor_gap

    saved = _same_instance_episode(path)
    name = _demo_name(saved, path, demo_name, prefix="truth_pick/")
    query = finder.encode_gripper(saved[f"demo_cloud/{name}"], saved[f"demo_gripper/{name}"])
    truth = saved[f"truth_pick/{name}"]
    placed = saved["target"] @ np.linalg.inv(saved["initial"]) @ truth
    seen = {k: finder.encode_gripper(saved[k], pose).target[None] for k, pose in (("cloud", truth), ("surface", truth), ("target_cloud", placed), ("target_surface", placed))}
    gap = lambda a, b: float(descriptor_gap(seen[a], seen[b])[0])  # noqa: E731
    return {
        "episode": path.stem,
        "initial_distance": finder.distance(saved["cloud"], query, truth), "target_distance": finder.distance(saved["target_cloud"], query, placed),
        "complete_distance": finder.distance(saved["surface"], query, truth),
        "initial_view_gap": gap("cloud", "surface"), "target_view_gap": gap("target_cloud", "target_surface"), "initial_target_gap": gap("target_cloud", "cloud"),
    }


def truth_table(rows: list[dict], command: str) -> str:
    lines = [
        "# NDF's descriptors at the scripted grasp: initial and target camera clouds, complete surfaces", "",
        f"Command: `{command}`", "",
        "Distances: the demo query's mean L1 at the scripted grasp (initial cloud) and at it moved by the true motion (target cloud).",
        "Gaps: relative L1 (`mean |a - b| / mean |b|`) between two clouds' descriptors of the same query points.", "",
        "| episodes | initial camera distance | target camera distance | complete distance | target above initial | camera / complete gap, initial | camera / complete gap, target | target / initial camera gap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    col = {k: np.array([r[k] for r in rows]) for k in rows[0] if k != "episode"}
    med = {k: float(np.median(v)) for k, v in col.items()}
    above = int((col["target_distance"] > col["initial_distance"]).sum())
    lines.append(
        f"| {len(rows)} | {med['initial_distance']:.4f} | {med['target_distance']:.4f} | {med['complete_distance']:.4f} | {above} | "
        f"{med['initial_view_gap']:.3f} | {med['target_view_gap']:.3f} | {med['initial_target_gap']:.3f} |"
    )
    return "\n".join(lines) + "\n"


def normalization_row(path: Path) -> dict:
    """How the encoder's normalisation of the target camera cloud differs from the initial
    one's: the ratio of their radii (farthest point from the centroid), the target's centroid
    against the initial centroid moved by the true motion (as a fraction of the initial radius),
    the initial radius against the complete surface's, and the initial camera cloud's centroid
    against the complete surface's along the scripted grasp's x axis (metres; on the knife the
    handle's axis, + toward the handle's end)."""
    saved = np.load(path)
    motion = saved["target"] @ np.linalg.inv(saved["initial"])
    initial, target, surface = (normalize_unit_sphere(saved[k])[1] for k in ("cloud", "target_cloud", "surface"))
    shift = np.linalg.norm(motion[:3, :3] @ initial.center + motion[:3, 3] - target.center) / initial.scale
    truth = saved[f"truth_pick/{_demo_name(saved, path, None, prefix='truth_pick/')}"]
    along = float((initial.center - surface.center) @ truth[:3, 0])
    return {
        "episode": path.stem, "radius_ratio": target.scale / initial.scale, "centroid_shift": float(shift), "camera_to_complete_radius": initial.scale / surface.scale,
        "camera_centroid_along_grasp_x_m": along,
    }


def normalization_table(rows: list[dict], command: str) -> str:
    lines = [
        "# Input normalisation of the initial and the target camera cloud", "",
        f"Command: `{command}`", "",
        "| episodes | quantity | median | 10 % | 90 % |", "|---|---|---|---|---|",
    ]
    quantities = (
        ("radius_ratio", "target / initial radius"), ("centroid_shift", "centroid shift / initial radius"), ("camera_to_complete_radius", "initial / complete radius"),
        ("camera_centroid_along_grasp_x_m", "initial camera centroid - complete centroid, along the scripted grasp's x (m)"),
    )
    for key, name in quantities:
        v = np.array([r[key] for r in rows])
        lines.append(f"| {len(rows)} | {name} | {np.median(v):.3f} | {np.percentile(v, 10):.3f} | {np.percentile(v, 90):.3f} |")
    return "\n".join(lines) + "\n"


def table(summary: list[dict], command: str, settings) -> str:
    lines = [
        "# NDF's place: descriptor distance at the found and at the exact target grasp", "",
        f"Command: `{command}`", "",
        f"Search: {settings.starts} starts x {settings.queries} query points x {settings.iterations} iterations.",
        f"Near: within {NEAR_M * 1000:.0f} mm and {NEAR_RAD} rad of the exact place `M @ G`.", "",
        "| observation | episodes | pick distance | found distance | exact distance | refined distance | found near exact | exact below found | refined stays near exact | refined below found | median found offset (mm / rad) | median pick offset to truth (mm / rad) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        lines.append(
            f"| {s['observation']} | {s['episodes']} | {s['median_pick_distance']:.4f} | {s['median_found_distance']:.4f} | {s['median_exact_distance']:.4f} | "
            f"{s['median_refined_distance']:.4f} | {s['found_near_exact']} | {s['exact_below_found']} | {s['refined_stays_near_exact']} | {s['refined_below_found']} | "
            f"{1000 * s['median_found_offset_m']:.1f} / {s['median_found_offset_rad']:.3f} | {1000 * s['median_pick_offset_m']:.1f} / {s['median_pick_offset_rad']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("observations", type=Path, help="folder of episode_XXXX.npz written by --save-observations")
    parser.add_argument("--ndf-run", type=Path, help="the NDF run (useek ndf train --out); required unless --normalization")
    parser.add_argument("--normalization", action="store_true", help="only compare the input normalisation of the initial and target clouds (no NDF)")
    parser.add_argument("--at-truth", action="store_true", help="no search: descriptor distances and view gaps at the scripted grasp")
    parser.add_argument("--place-demo", action="store_true", help="replay ndf-place-demo's pick and place searches (observations of a run of that method)")
    parser.add_argument("--pick-profile", action="store_true", help="no search: the pick query's distance along the scripted grasp's x axis, views and complete clouds")
    parser.add_argument("--span", type=float, default=0.2, help="--pick-profile: the profile runs from -SPAN to +SPAN metres (10 mm steps)")
    parser.add_argument("--layer-balanced", action="store_true", help="--pick-profile: weigh every decoder layer of the descriptor the same (a diagnostic)")
    parser.add_argument("--ndf", default=None, help="STARTS,QUERIES,ITERATIONS[,BOX_X,BOX_Y,BOX_Z] (default: the simulator's)")
    parser.add_argument("--resample", action="store_true", help="encode every cloud at the run's training size (FPS), not as observed (the simulator's default)")
    parser.add_argument("--episodes", type=int, default=None, help="only the first N files")
    parser.add_argument("--kinds", default=",".join(OBSERVATIONS), help=f"comma-separated observation kinds among {list(OBSERVATIONS)}")
    parser.add_argument("--workers", type=int, default=1, help="processes (one torch thread each)")
    parser.add_argument("--out", type=Path, help="markdown file; its rows go to the same name with .jsonl (default: print)")
    args = parser.parse_args()
    from concurrent.futures import ProcessPoolExecutor

    from useek.baselines.ndf.pose import NDFPoseSettings
    from useek.cli.common import _ndf_settings

    files = sorted(args.observations.glob("episode_*.npz"))[: args.episodes]
    if not files:
        raise SystemExit(f"{args.observations}: no episode_*.npz (write them with useek sim evaluate --save-observations N)")
    if args.normalization:
        text = normalization_table([normalization_row(f) for f in files], portable_command(["python", *sys.argv]))
        _write(text, args.out, None)
        return
    if args.ndf_run is None:
        raise SystemExit("--ndf-run is required (or --normalization)")
    settings = NDFPoseSettings.from_values(_ndf_settings(args.ndf))
    kinds = tuple(k.strip() for k in args.kinds.split(","))
    if args.pick_profile and len(files) < 2:
        raise SystemExit("--pick-profile needs at least two saved episodes (the first is the demo of the others)")
    if args.layer_balanced and not args.pick_profile:
        raise SystemExit("--layer-balanced applies to --pick-profile only")
    if args.span <= 0:
        raise SystemExit(f"--span must be positive, got {args.span}")
    with ProcessPoolExecutor(args.workers, initializer=_start_worker, initargs=(args.ndf_run, settings, kinds, args.resample)) as pool:
        if args.pick_profile:
            shifts = np.linspace(-args.span, args.span, 2 * int(round(args.span / 0.01)) + 1)
            replay, files = partial(_pick_profile_rows, reference=files[0], shifts=shifts, layer_balanced=args.layer_balanced), files[1:]
        else:
            replay = _truth_rows if args.at_truth else _place_demo_rows if args.place_demo else _episode_rows
        rows = [row for rs in pool.map(replay, files) for row in rs]
    command = portable_command(["python", *sys.argv])
    if args.pick_profile:
        text = pick_profile_table(rows, command, settings, layer_balanced=args.layer_balanced)
    elif args.at_truth:
        text = truth_table(rows, command)
    elif args.place_demo:
        text = place_demo_table(rows, command, settings)
    else:
        text = table(summarize(rows), command, settings)
    _write(text, args.out, rows)


def _write(text: str, out: Path | None, rows: list[dict] | None) -> None:
    """Print ``text``, or write it to ``out`` with ``rows`` (if any) beside it as ``.jsonl``."""
    if out is not None and rows is not None:
        atomic_write_text(out.with_suffix(".jsonl"), "".join(json.dumps(r) + "\n" for r in rows))
    print_or_write(text, out)


if __name__ == "__main__":
    main()
