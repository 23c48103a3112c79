"""``useek sim benchmark``: the paper's manipulation table (grasp / overall success per category
and method, the paper's numbers beside ours), every method on the same episodes."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from useek.sim.cameras import CameraSettings
from useek.sim.methods import needs_ndf_run
from useek.sim.runner import plan_episodes, run_episodes, with_method

#: The paper's success rates (grasp, overall) per method and task.
PAPER_SUCCESS: dict[str, dict[str, tuple[float, float]]] = {
    "useek": {"airplane": (0.90, 0.81), "guitar": (0.89, 0.69), "knife": (0.93, 0.85)},
    "ndf": {"airplane": (0.25, 0.04), "guitar": (0.22, 0.01), "knife": (0.71, 0.61)},
    "icp": {"airplane": (0.08, 0.00), "guitar": (0.00, 0.00), "knife": (0.01, 0.00)},
}


def _mm_rad(summary: dict[str, Any], prefix: str) -> str:
    """``"mm / rad"`` of a summary's ``<prefix>_m`` and ``<prefix>_rad`` ("-" when not measured)."""
    metres = summary.get(f"{prefix}_m")
    return "-" if metres is None else f"{1000 * metres:.1f} / {summary[f'{prefix}_rad']:.3f}"


def manipulation_table(results: dict[str, Any]) -> str:
    """Markdown of a benchmark's ``results.json`` contents."""
    lines = [
        "# Manipulation benchmark: grasp / overall success",
        "",
        f"Command: `{results.get('command', 'useek sim benchmark')}`  ",
        f"Code version: {results.get('code_version', 'unknown')}; packages: "
        + (", ".join(f"{k} {v}" for k, v in results.get("packages", {}).items()) or "unknown") + "  ",
        f"{results['episodes']} {results.get('episodes_kind', 'all poses')} episodes per category and method, seed {results['seed']}; procedural instances observed by four",
        f"simulated depth cameras (depth noise {results.get('camera', {}).get('depth_noise', 0.0)} m, pixel dropout "
        f"{results.get('camera', {}).get('dropout', 0.0)}). Paper numbers (ShapeNet objects, their simulator) are for reference.",
        "Methods see the object's pixels of PyBullet's segmentation buffer; a `(scene)` row sees the whole images cut by the scene",
        "path instead (`--perception scene`: workspace crop, RANSAC support plane, clusters, the cluster nearest where the object was put).",
        "",
        "| category | method | grasp | overall | paper grasp / overall | mean position error (m) | mean rotation error (rad) | inference s / execution | wall s / episode | planning s / episode | median slip in hand (mm / rad) | median offset of pick; place (mm / rad) | failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for category, per_method in results["categories"].items():
        for method, s in per_method.items():
            paper = PAPER_SUCCESS.get(method, {}).get(category)
            paper_txt = "-" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}"
            pos = "-" if s["mean_pos_err_m"] is None else f"{s['mean_pos_err_m']:.3f}"
            rot = "-" if s["mean_rot_err_rad"] is None else f"{s['mean_rot_err_rad']:.3f}"
            fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if k != "none")
            slip = _mm_rad(s, "median_slip_carry")
            offset = f"{_mm_rad(s, 'median_pick_offset')}; {_mm_rad(s, 'median_place_offset')}"
            planning = "-" if s.get("mean_planning_s") is None else f"{s['mean_planning_s']:.3f}"
            lines.append(
                f"| {category} | {method} | {s['grasp_success']:.2f} | {s['overall_success']:.2f} | {paper_txt} | {pos} | {rot} | "
                f"{s['mean_inference_s'] / 2:.3f} | {s['mean_wall_s']:.2f} | {planning} | {slip} | {offset} | {fails} |"
            )
    rejection = [
        f"{category} {s['pose_rejection_rate']:.2f} ({s['pose_draws']} draws, {s['skipped_instances']} instances replaced)"
        for category, per_method in results["categories"].items()
        for s in list(per_method.values())[:1]
        if s.get("pose_rejection_rate") is not None
    ]
    if rejection and results.get("episodes_kind") == "feasible":
        lines += ["", "Pose draws rejected by the feasibility filter (the ground-truth grasp not executable): " + "; ".join(rejection) + "."]
    lines += [
        "",
        "Slip: the object's motion in the hand from closing the fingers to the place pose (median over the episodes that got there).",
        "Pick offset: the transferred grasp against the instance's own ground-truth grasp (the scripted demo grasp put on its",
        "annotated keypoints), the smaller over the gripper's half turn; median over the episodes with a transferred grasp.",
        "Place offset: the commanded place pose against the one that moves the object exactly from its initial to its target",
        "pose with the executed pick (the method's place error before any slip); median over the episodes that got a place pose.",
        "",
        "Inference per execution = half an episode's inference (each episode perceives two clouds: the observed",
        "object and the target). Keypoint methods and ICP: detection (or registration) plus the frame, per cloud.",
        "NDF: one pose search of the demo gripper's query cloud per cloud, whose match on the observed cloud is the pick (two per",
        "episode); ndf-object: a search of the demo object's points per cloud plus one gripper search for the pick (three);",
        "ndf-place-demo: as ndf, the target cloud searched for the gripper's query encoded on the demo object shown at a place pose (two).",
        "",
    ]
    return "\n".join(lines)


def run_manipulation_benchmark(
    categories: Sequence[str],
    methods: Sequence[str],
    data_root: Path,
    out: Path,
    episodes: int = 100,
    seed: int = 0,
    workers: int = 2,
    time_limit: float = 60.0,
    command: str = "",
    camera: CameraSettings | None = None,
    ndf_runs: Path | None = None,
    ndf_settings: tuple[float, ...] | None = None,
    all_poses: bool = False,
    perceptions: Sequence[str] = ("segmentation",),
) -> dict[str, Any]:
    """Run every method on the same episodes of every category; write ``results.json`` and
    ``table.md`` into ``out`` (per-run episode files under ``out/<category>/<method>/``). The
    ``ndf`` method reads its trained run from ``ndf_runs/<category>``. Each method runs once per
    perception of ``perceptions`` (:data:`useek.sim.recording.PERCEPTIONS`); a ``scene`` run is
    reported as ``<method> (scene)`` and written under ``out/<category>/<method>-scene/``."""
    from useek.sim.recording import PERCEPTIONS

    unknown = [p for p in perceptions if p not in PERCEPTIONS]
    if unknown or not perceptions:
        raise ValueError(f"perceptions must be among {PERCEPTIONS}, got {list(perceptions)}")
    out = Path(out)
    cam = camera or CameraSettings()
    from useek.provenance import provenance

    results: dict[str, Any] = {
        "command": command,
        **provenance(),
        "episodes": episodes,
        "seed": seed,
        "workers": workers,
        "camera": {"depth_noise": cam.depth_noise, "dropout": cam.dropout, "width": cam.width, "height": cam.height},
        "episodes_kind": "all poses" if all_poses else "feasible",
        "perceptions": list(perceptions),
        "categories": {},
    }
    start = time.perf_counter()
    for category in categories:
        base = [replace(c, all_poses=all_poses) for c in plan_episodes(category, methods[0], data_root, episodes, seed, camera=cam, ndf_settings=ndf_settings)]
        results["categories"][category] = {}
        for method in methods:
            configs = with_method(base, method)
            if needs_ndf_run(method):
                if ndf_runs is None:
                    raise ValueError(f"the {method} method needs ndf_runs (a folder with one NDF run per category)")
                configs = [replace(c, model=str(Path(ndf_runs) / category)) for c in configs]
            for perception in perceptions:
                scene = perception == "scene"
                runs = [replace(c, perception=perception) for c in configs]
                summary = run_episodes(runs, out / category / (f"{method}-scene" if scene else method), workers, time_limit, progress=True)
                results["categories"][category][f"{method} (scene)" if scene else method] = summary
    results["wall_s"] = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(manipulation_table(results))
    return results


__all__ = ["PAPER_SUCCESS", "manipulation_table", "run_manipulation_benchmark"]
