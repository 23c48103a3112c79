"""``useek sim benchmark``: the paper's manipulation table (grasp / overall success per category
and method, the paper's numbers beside ours), every method on the same episodes."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from useek.executors import Executor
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


#: The row kinds of the headline table: a label's loop or protocol tag -> its column.
ROW_KINDS = {"": "closed loop", "open loop": "open loop", "teleport": "teleport"}


def row_kind(label: str) -> tuple[str, str]:
    """``(method with its perception, row kind)`` of a results row label:
    ``"useek (scene, open loop)"`` -> ``("useek (scene)", "open loop")``; ``"icp"`` -> ``("icp", "")``."""
    method, _, tags = label.partition(" (")
    parts = [t for t in tags.rstrip(")").split(", ") if t]
    kind = next((t for t in parts if t in ROW_KINDS), "")
    rest = [t for t in parts if t != kind]
    return (f"{method} ({', '.join(rest)})" if rest else method), kind


def grouped_rows(per_method: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """One category's results rows grouped by method (with its perception), then by row kind:
    ``{"useek": {"": closed loop, "open loop": ..., "teleport": ...}}``."""
    groups: dict[str, dict[str, Any]] = {}
    for label, summary in per_method.items():
        name, kind = row_kind(label)
        groups.setdefault(name, {})[kind] = summary
    return groups


def headline_table(results: dict[str, Any]) -> list[str]:
    """Markdown lines: per category and method (and perception), grasp / overall success of the
    closed loop, the open loop and the teleport protocol side by side, the paper's beside them,
    with the closed loop's re-perception time."""
    present = sorted({row_kind(label)[1] for per in results["categories"].values() for label in per}, key=list(ROW_KINDS).index)
    lines = [
        "| category | method | paper grasp / overall | " + " | ".join(f"{ROW_KINDS[k]} grasp / overall" for k in present) + " | re-perception s / episode |",
        "|---|---|---|" + "---|" * len(present) + "---|",
    ]
    for category, per_method in results["categories"].items():
        for name, rows in grouped_rows(per_method).items():
            paper = PAPER_SUCCESS.get(name, {}).get(category)
            cells = [f"{rows[k]['grasp_success']:.2f} / {rows[k]['overall_success']:.2f}" if k in rows else "-" for k in present]
            looking = rows.get("", {}).get("mean_reperception_s")
            lines.append(
                f"| {category} | {name} | {'-' if paper is None else f'{paper[0]:.2f} / {paper[1]:.2f}'} | " + " | ".join(cells)
                + f" | {'-' if looking is None else f'{looking:.3f}'} |"
            )
    return lines


def manipulation_table(results: dict[str, Any]) -> str:
    """Markdown of a benchmark's ``results.json`` contents: the headline table (closed loop, open
    loop and teleport side by side), then every row in full."""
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
        "Rows: the executed protocol with the closed loop (the headline: the held object is looked at again after the lift and",
        "at the pre-place pose, and the place corrected); `(open loop)`: the place from the commanded grasp; `(teleport)`: NDF's",
        "protocol, the lifted object put at the commanded place in the commanded grasp's relation and scored there.",
        "",
        *headline_table(results),
        "",
        "Every row in full:",
        "",
        "| category | method | grasp | overall | paper grasp / overall | mean position error (m) | mean rotation error (rad) | inference s / execution | re-perception s / episode | wall s / episode | planning s / episode | median slip in hand (mm / rad) | median offset of pick; place; executed place (mm / rad) | failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for category, per_method in results["categories"].items():
        for method, s in per_method.items():
            paper = PAPER_SUCCESS.get(method, {}).get(category)
            paper_txt = "-" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}"
            pos = "-" if s["mean_pos_err_m"] is None else f"{s['mean_pos_err_m']:.3f}"
            rot = "-" if s["mean_rot_err_rad"] is None else f"{s['mean_rot_err_rad']:.3f}"
            fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if k != "none")
            slip = _mm_rad(s, "median_slip_carry")
            offset = f"{_mm_rad(s, 'median_pick_offset')}; {_mm_rad(s, 'median_place_offset')}; {_mm_rad(s, 'median_final_place_offset')}"
            planning = "-" if s.get("mean_planning_s") is None else f"{s['mean_planning_s']:.3f}"
            looking = "-" if s.get("mean_reperception_s") is None else f"{s['mean_reperception_s']:.3f}"
            lines.append(
                f"| {category} | {method} | {s['grasp_success']:.2f} | {s['overall_success']:.2f} | {paper_txt} | {pos} | {rot} | "
                f"{s['mean_inference_s'] / 2:.3f} | {looking} | {s['mean_wall_s']:.2f} | {planning} | {slip} | {offset} | {fails} |"
            )
    rejection = [
        f"{category} {s['pose_rejection_rate']:.2f} ({s['pose_draws']} draws, {s['skipped_instances']} instances replaced)"
        for category, per_method in results["categories"].items()
        for s in list(per_method.values())[:1]
        if s.get("pose_rejection_rate") is not None
    ]
    if rejection and results.get("episodes_kind") == "feasible":
        lines += ["", "Pose draws rejected by the feasibility filter (the ground-truth grasp not executable): " + "; ".join(rejection) + "."]
    lines += ["", *failures_table(results)]
    lines += ["", *loop_table(results)]
    lines += [
        "",
        "Slip: the object's motion in the hand from closing the fingers to the place pose (median over the episodes that got there).",
        "Pick offset: the transferred grasp against the instance's own ground-truth grasp (the scripted demo grasp put on its",
        "annotated keypoints), the smaller over the gripper's half turn; median over the episodes with a transferred grasp.",
        "Place offset: the commanded place pose against the one that moves the object exactly from its initial to its target",
        "pose with the executed pick (the method's place error before any slip); median over the episodes that got a place pose.",
        "Executed place offset: the place pose executed after the looks against the exact one for the object's true pose in the",
        "hand before the descent (what the closed loop leaves of the error); median over the episodes that got there.",
        "Re-perception: the method's inference on the looks at the held object (not the cameras' rendering), per episode that looked.",
        "",
        "Inference per execution = half an episode's inference (each episode perceives two clouds: the observed",
        "object and the target). Keypoint methods and ICP: detection (or registration) plus the frame, per cloud.",
        "NDF: one pose search of the demo gripper's query cloud per cloud, whose match on the observed cloud is the pick (two per",
        "episode); ndf-object: a search of the demo object's points per cloud plus one gripper search for the pick (three);",
        "ndf-place-demo: as ndf, the target cloud searched for the gripper's query encoded on the demo object shown at a place pose (two).",
        "",
    ]
    return "\n".join(lines)


#: The failure kinds of :func:`failures_table`, in the order an episode meets them.
FAILURE_STAGES = ("infeasible", "grasp", "ik", "planning", "dropped on the way", "placed off target")


def failures_table(results: dict[str, Any]) -> list[str]:
    """Markdown lines: per category and method, the failed episodes by stage for the open loop,
    the closed loop and the teleport protocol side by side (``open / closed / teleport``)."""
    present = sorted({row_kind(label)[1] for per in results["categories"].values() for label in per}, key=list(ROW_KINDS).index)
    order = [k for k in ("open loop", "", "teleport") if k in present]
    if len(order) < 2:
        return []
    rows = []
    for category, per_method in results["categories"].items():
        for name, by_kind in grouped_rows(per_method).items():
            cells = []
            for stage in (*FAILURE_STAGES, "other"):
                counts = []
                for kind in order:
                    failures = by_kind.get(kind, {}).get("failures", {})
                    value = failures.get(stage, 0) if stage != "other" else sum(v for k, v in failures.items() if k not in (*FAILURE_STAGES, "none"))
                    counts.append(str(value) if kind in by_kind else "-")
                cells.append(" / ".join(counts))
            rows.append(f"| {category} | {name} | " + " | ".join(cells) + " |")
    names = " / ".join(ROW_KINDS[k] for k in order)
    return [
        f"Failed episodes by stage ({names}; the same episodes):",
        "",
        "| category | method | " + " | ".join(FAILURE_STAGES) + " | other |",
        "|---|---|" + "---|" * (len(FAILURE_STAGES) + 1),
        *rows,
    ]


def loop_table(results: dict[str, Any]) -> list[str]:
    """Markdown lines on the closed loop's looks, per closed-loop row: how often each look
    corrected the place, kept it or saw nothing usable; which relation the executed places used;
    and what the robot in view did to the first look (the occlusion diagnostic)."""
    rows = []
    for category, per_method in results["categories"].items():
        for method, s in per_method.items():
            if not s.get("looks"):
                continue
            looks = "; ".join(f"{name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()) for name, counts in s["looks"].items())
            sources = ", ".join(f"{k} {v}" for k, v in s.get("place_sources", {}).items() if k != "none")
            o = s.get("occlusion") or {}
            hidden = "-" if o.get("median_hidden") is None else f"{100 * o['median_hidden']:.0f} %"
            frame = "-" if o.get("median_frame_m") is None else f"{1000 * o['median_frame_m']:.1f} / {o['median_frame_rad']:.3f}"
            shift = "-" if o.get("median_keypoint_shift_m") is None else f"{o['keypoints_moved_over_1cm']} of {o['episodes']}; {1000 * o['median_keypoint_shift_m']:.1f} / {1000 * o['max_keypoint_shift_m']:.1f}"
            rows.append(f"| {category} | {method} | {looks} | {sources} | {hidden} | {frame} | {shift} |")
    if not rows:
        return []
    return [
        "The closed loop's looks (corrected: the observed relation in the hand differed from the assumed one by more than the",
        "tolerance; failed: no object or no frame on the in-hand view). Occlusion: the first look rendered again with the robot",
        "out of sight: the share of the object's points the robot hid, the frame's shift (median), and the episodes whose",
        "keypoints moved more than 1 cm (the largest shift per episode: median / max).",
        "",
        "| category | method | looks | executed place from | points hidden by the robot | frame shift by the robot (mm / rad) | keypoints moved > 1 cm; shift median / max (mm) |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ]


#: The rows a method runs as: (label suffix, folder suffix, closed loop, protocol).
LOOP_VARIANTS = {
    ("closed", "executed"): ("", "", True, "executed"),
    ("open", "executed"): ("open loop", "-open-loop", False, "executed"),
    ("closed", "teleport"): ("teleport", "-teleport", False, "teleport"),
}


def loop_variants(loops: Sequence[str], protocols: Sequence[str]) -> list[tuple[str, str, bool, str]]:
    """The rows of ``loops`` x ``protocols``: the executed protocol once per loop, the teleport
    protocol once (its object is reset into the commanded relation: a loop has nothing to correct).

    Raises:
        ValueError: an unknown loop or protocol.
    """
    from useek.sim.placing import PROTOCOLS

    if not loops or any(l not in ("closed", "open") for l in loops):
        raise ValueError(f"loops must be among closed, open; got {list(loops)}")
    if not protocols or any(p not in PROTOCOLS for p in protocols):
        raise ValueError(f"protocols must be among {', '.join(PROTOCOLS)}; got {list(protocols)}")
    keys = [(l, "executed") for l in loops if "executed" in protocols] + ([("closed", "teleport")] if "teleport" in protocols else [])
    return [LOOP_VARIANTS[k] for k in keys]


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
    loops: Sequence[str] = ("closed",),
    protocols: Sequence[str] = ("executed",),
    in_hand_cameras: str = "hand",
    executor: Executor | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Run every method on the same episodes of every category; write ``results.json`` and
    ``table.md`` into ``out`` (per-run episode files under ``out/<category>/<method>/``). The
    ``ndf`` method reads its trained run from ``ndf_runs/<category>``. Each method runs once per
    perception of ``perceptions`` (:data:`useek.sim.recording.PERCEPTIONS`) and per row of
    :func:`loop_variants`; a ``scene`` run is reported as ``<method> (scene)`` and written under
    ``out/<category>/<method>-scene/``, an open-loop one as ``<method> (open loop)`` under
    ``<method>-open-loop/``, a teleport one as ``<method> (teleport)`` under ``<method>-teleport/``;
    the looks of the closed loop are taken by ``in_hand_cameras``. Episodes run on ``executor``
    (default: ``workers`` local processes); with ``resume``, each run keeps the episodes its folder
    already holds for the same settings (:func:`useek.sim.runner.run_episodes`)."""
    from useek.sim.recording import PERCEPTIONS
    from useek.sim.runner import with_loop

    unknown = [p for p in perceptions if p not in PERCEPTIONS]
    if unknown or not perceptions:
        raise ValueError(f"perceptions must be among {PERCEPTIONS}, got {list(perceptions)}")
    variants = loop_variants(loops, protocols)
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
        "loops": list(loops),
        "protocols": list(protocols),
        "in_hand_cameras": in_hand_cameras,
        "executor": "local" if executor is None else executor.name,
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
                for label, folder, closed, protocol in variants:
                    runs = with_loop([replace(c, perception=perception) for c in configs], closed, protocol, in_hand_cameras)
                    summary = run_episodes(runs, out / category / f"{method}{'-scene' if scene else ''}{folder}", workers, time_limit, progress=True, executor=executor, resume=resume)
                    tags = ", ".join(t for t in ("scene" if scene else "", label) if t)
                    results["categories"][category][f"{method} ({tags})" if tags else method] = summary
    results["wall_s"] = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(manipulation_table(results))
    return results


__all__ = ["FAILURE_STAGES", "LOOP_VARIANTS", "PAPER_SUCCESS", "ROW_KINDS", "failures_table", "grouped_rows", "headline_table", "loop_table", "row_kind", "loop_variants", "manipulation_table", "run_manipulation_benchmark"]
