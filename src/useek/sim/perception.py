"""``useek sim perception``: how far each method's transferred grasp is from the oracle's, on
camera clouds and on complete clouds, without physics.

An episode's outcome mixes perception (the transferred pose) with physics (IK, planning, slips).
This study isolates perception. For each test instance in a random initial pose of the task,
every method transfers the task's first demo grasp from the same demo object; the error is the
distance between that pick pose and the oracle's (ground-truth keypoints): position (m) and
rotation angle (rad). Each method is run on two observations of the same object (and of the demo):

- ``camera``: the fused cloud of the four table-corner depth cameras, as in episodes (partial:
  the side on the table and self-occluded parts are missing);
- ``complete``: ``n_points`` samples of the whole surface (what the students were trained on).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from useek.checks import check_fields
from useek.geometry.transforms import pose_error
from useek.sim.cameras import CameraSettings

OBSERVATIONS = ("camera", "complete")
#: A transferred pick within this of the oracle's counts as "close" (metres, radians).
CLOSE_POSITION, CLOSE_ROTATION = 0.02, 0.2


@dataclass
class PerceptionSettings:
    """What the study runs on."""

    instances: int = 50
    seed: int = 0
    camera: CameraSettings = field(default_factory=CameraSettings)
    n_points: int = 2048

    def __post_init__(self) -> None:
        check_fields(self)


def _complete_cloud(obj, client, n_points: int) -> np.ndarray:
    from useek.geometry.sampling import resample_cloud

    surface = obj.world_surface(client)
    return surface[resample_cloud(surface, n_points)]


def _observations(scene, obj, settings: PerceptionSettings, rng: np.random.Generator) -> dict[str, np.ndarray]:
    from useek.sim.cameras import observe_cloud

    return {
        "camera": observe_cloud(scene.client, obj.body, settings.camera, rng, settings.n_points),
        "complete": _complete_cloud(obj, scene.client, settings.n_points),
    }


def keypoint_errors(detected: dict[int, np.ndarray], truth: dict[int, np.ndarray]) -> dict[str, float]:
    """``{semantic id (as a string): distance (m)}`` of each detected keypoint from the annotated
    one, over the ids both name (the ids a frame rule reads, for a keypoint method)."""
    return {str(sid): float(np.linalg.norm(np.asarray(detected[sid]) - np.asarray(truth[sid]))) for sid in sorted(detected) if sid in truth}


def axis_errors(frame: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """``{"x", "y", "z": angle (rad)}`` between each axis of the 4x4 ``frame`` and the same axis
    of ``reference``: for two frames built by one rule, which axis a rotation error is in."""
    cos = np.clip(np.sum(np.asarray(frame)[:3, :3] * np.asarray(reference)[:3, :3], axis=0), -1.0, 1.0)
    return {axis: float(np.arccos(c)) for axis, c in zip("xyz", cos)}


def transfer_errors(
    category: str, methods: Sequence[str], data_root: Path, settings: PerceptionSettings | None = None, models: dict[str, str] | None = None
) -> list[dict[str, Any]]:
    """One row per (instance, method, observation): ``pos_err_m``, ``rot_err_rad`` of the pick
    pose against the oracle's, ``seconds`` of inference, ``failure`` (a method that raised) and,
    for a detector's keypoints (``useek``), ``keypoint_err_m``: :func:`keypoint_errors` of the ids
    its frame reads, which says which keypoint a far pick comes from, and ``axis_err_rad``
    (:func:`axis_errors` of its frame against the oracle's), which says which axis.

    Raises:
        ValueError: unknown task or method, or no test/train shapes.
    """
    from useek.data.keypointnet import load_category
    from useek.geometry.transforms import make_transform
    from useek.manipulation.frames import frame_rule
    from useek.sim.episode import DEMO_POSITION
    from useek.sim.methods import METHODS, build_frame_method
    from useek.sim.scene import Scene, lowest_point_lift
    from useek.sim.tasks import demo_gripper_pose, task_spec

    s = settings or PerceptionSettings()
    task, rule = task_spec(category), frame_rule(category)
    unknown = [m for m in methods if m not in METHODS or m == "oracle"]
    if unknown:
        raise ValueError(f"methods {unknown} cannot be compared with the oracle; choose among {[m for m in METHODS if m != 'oracle']}")
    root = Path(data_root)
    tests = sorted(sh.model_id for sh in load_category(root, category, split="test", semantic_ids=None).shapes)
    demos = sorted(sh.model_id for sh in load_category(root, category, split="train", semantic_ids=None).shapes)
    if not tests or not demos:
        raise ValueError(f"{root} has no {category} test/train shapes")
    rng = np.random.default_rng(s.seed)
    rows: list[dict[str, Any]] = []
    with Scene(s.seed) as scene:
        z = lowest_point_lift(root, category, demos[0], task.demo_rotation, clearance=0.0)
        demo = scene.add_procedural_object(root, category, demos[0], make_transform(task.demo_rotation, np.asarray(DEMO_POSITION) + [0, 0, z]))
        demo_clouds = _observations(scene, demo, s, rng)
        truth = demo.world_keypoints(scene.client)
        scene.client.removeBody(demo.body)
        gripper = demo_gripper_pose(task.grasps[0], truth, task.demo_rotation)
        oracle = build_frame_method("oracle", rule, demo_clouds["complete"], gripper, truth)
        built = {
            (m, kind): build_frame_method(m, rule, demo_clouds[kind], gripper, truth, (models or {}).get(m))
            for m in methods
            for kind in OBSERVATIONS
        }
        for i in range(s.instances):
            model_id = tests[i % len(tests)]
            R = task.initial_rotation(rng)
            lift = lowest_point_lift(root, category, model_id, R, clearance=0.0)
            obj = scene.add_procedural_object(root, category, model_id, make_transform(R, task.initial_position(rng, lift)))
            clouds = _observations(scene, obj, s, rng)
            world_truth = obj.world_keypoints(scene.client)
            reference_frame = oracle.frame(clouds["complete"], world_truth)[0]
            reference = oracle.pick(clouds["complete"], reference_frame)[0]
            for (m, kind), method in built.items():
                row: dict[str, Any] = {"instance": model_id, "episode": i, "method": m, "observation": kind, "failure": None}
                start = time.perf_counter()
                try:
                    frame = method.frame(clouds[kind], world_truth)[0]
                    pose = method.pick(clouds[kind], frame)[0]
                    row["pos_err_m"], row["rot_err_rad"] = pose_error(pose, reference)
                except ValueError as exc:  # a degenerate frame: recorded, the study goes on
                    row["pos_err_m"] = row["rot_err_rad"] = None
                    row["failure"] = str(exc)
                row["seconds"] = time.perf_counter() - start
                source = getattr(method, "detector_source", None)
                if source is not None:  # after the timing: the detector is deterministic
                    row["keypoint_err_m"] = keypoint_errors(source.semantic_keypoints(clouds[kind]), world_truth)
                    if row["failure"] is None:  # the same rule as the oracle's frame: its axes compare
                        row["axis_err_rad"] = axis_errors(frame, reference_frame)
                rows.append(row)
            scene.client.removeBody(obj.body)
    return rows


def summarize_perception(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (method, observation): medians of the errors, the fraction of picks within
    ``CLOSE_POSITION`` and ``CLOSE_ROTATION`` of the oracle's (failures count as far), failures."""
    out = []
    keys = sorted({(r["method"], r["observation"]) for r in rows}, key=lambda k: (k[0], OBSERVATIONS.index(k[1])))
    for method, kind in keys:
        rs = [r for r in rows if r["method"] == method and r["observation"] == kind]
        ok = [r for r in rs if r["failure"] is None]
        pos = np.array([r["pos_err_m"] for r in ok]) if ok else np.zeros(0)
        rot = np.array([r["rot_err_rad"] for r in ok]) if ok else np.zeros(0)
        close = int(((pos <= CLOSE_POSITION) & (rot <= CLOSE_ROTATION)).sum())
        out.append(
            {
                "method": method,
                "observation": kind,
                "n": len(rs),
                "median_pos_err_m": float(np.median(pos)) if len(pos) else None,
                "median_rot_err_rad": float(np.median(rot)) if len(rot) else None,
                "close_fraction": close / len(rs),
                "failures": len(rs) - len(ok),
                "mean_seconds": float(np.mean([r["seconds"] for r in rs])),
                **_keypoint_error_medians(rs),
            }
        )
    return out


def _keypoint_error_medians(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``{"median_keypoint_err_m": {id: median distance (m)}, "median_axis_err_rad": {axis:
    median angle}}`` over rows that carry them (none: empty)."""
    per_id: dict[str, list[float]] = {}
    per_axis: dict[str, list[float]] = {}
    for r in rows:
        for sid, err in r.get("keypoint_err_m", {}).items():
            per_id.setdefault(sid, []).append(err)
        for axis, err in r.get("axis_err_rad", {}).items():
            per_axis.setdefault(axis, []).append(err)
    if not per_id:
        return {}
    return {
        "median_keypoint_err_m": {sid: float(np.median(v)) for sid, v in sorted(per_id.items(), key=lambda kv: int(kv[0]))},
        "median_axis_err_rad": {axis: float(np.median(v)) for axis, v in sorted(per_axis.items())},
    }


def perception_table(results: dict[str, Any]) -> str:
    """Markdown of a study's ``results.json`` contents."""
    lines = [
        "# Grasp transfer without physics: distance to the oracle's pick pose",
        "",
        f"Command: `{results.get('command', 'useek sim perception')}`  ",
        f"{results['instances']} test instances per category in the task's random initial poses, seed {results['seed']}. A pick is",
        f"close when within {CLOSE_POSITION * 100:.0f} cm and {CLOSE_ROTATION} rad of the pick the oracle (ground-truth keypoints) transfers.",
        "camera: the four depth cameras' fused cloud (as in episodes); complete: samples of the whole surface.",
        "",
        "| category | method | observation | close | median position error (m) | median rotation error (rad) | failures | s / cloud |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for category, summary in results["categories"].items():
        for s in summary:
            pos = "-" if s["median_pos_err_m"] is None else f"{s['median_pos_err_m']:.3f}"
            rot = "-" if s["median_rot_err_rad"] is None else f"{s['median_rot_err_rad']:.3f}"
            lines.append(
                f"| {category} | {s['method']} | {s['observation']} | {s['close_fraction']:.2f} | {pos} | {rot} | {s['failures']} | {s['mean_seconds']:.3f} |"
            )
    keypoint_rows = [(c, s) for c, summary in results["categories"].items() for s in summary if s.get("median_keypoint_err_m")]
    if keypoint_rows:
        lines += [
            "",
            "Keypoint methods: the median distance (cm) of each keypoint that the frame rule reads from its annotated position,",
            "and the median angle (rad) between each axis of the frame and the same axis of the oracle's frame:",
            "",
            "| category | method | observation | keypoint error by id (cm) | frame axis error (rad) |",
            "|---|---|---|---|---|",
        ]
        for category, s in keypoint_rows:
            errs = ", ".join(f"{sid}: {100 * e:.1f}" for sid, e in s["median_keypoint_err_m"].items())
            axes = ", ".join(f"{axis}: {e:.3f}" for axis, e in s.get("median_axis_err_rad", {}).items())
            lines.append(f"| {category} | {s['method']} | {s['observation']} | {errs} | {axes} |")
    return "\n".join(lines) + "\n"


def run_perception_study(
    categories: Sequence[str], methods: Sequence[str], data_root: Path, out: Path, settings: PerceptionSettings | None = None,
    models: dict[str, dict[str, str]] | None = None, command: str = "useek sim perception",
) -> dict[str, Any]:
    """Run :func:`transfer_errors` per category; write ``rows.jsonl``, ``results.json`` and
    ``table.md`` under ``out``. ``models``: category -> method -> model (default: shipped)."""
    s = settings or PerceptionSettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from useek.provenance import provenance

    results: dict[str, Any] = {"command": command, **provenance(), "instances": s.instances, "seed": s.seed, "categories": {}}
    with open(out / "rows.jsonl", "w") as sink:
        for category in categories:
            rows = transfer_errors(category, methods, data_root, s, (models or {}).get(category))
            for r in rows:
                sink.write(json.dumps({"category": category, **r}) + "\n")
            results["categories"][category] = summarize_perception(rows)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "table.md").write_text(perception_table(results))
    return results


__all__ = ["OBSERVATIONS", "PerceptionSettings", "axis_errors", "keypoint_errors", "perception_table", "pose_error", "run_perception_study", "summarize_perception", "transfer_errors"]
