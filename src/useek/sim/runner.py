"""The episode runner: many episodes in worker processes, each under a time limit, crash-proof.

An episode that raises, exceeds its time limit, or kills its worker process is recorded as a
failure with its reason, and the run goes on. Results stream to ``episodes.jsonl`` (one JSON
object per episode) and a ``summary.json`` closes the run.
"""

from __future__ import annotations

import json
import signal
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from useek.executors import Executor
from useek.sim.cameras import CameraSettings
from useek.sim.episode import EpisodeConfig, EpisodeResult, run_episode


#: Other test instances an episode may move on to when its own has no feasible pose.
SPARE_INSTANCES = 8


class EpisodeTimeout(Exception):
    """An episode ran past its time limit."""


def _alarm(signum, frame):  # pragma: no cover - exercised in worker processes
    raise EpisodeTimeout()


def guarded_episode(cfg: EpisodeConfig, time_limit: float) -> dict[str, Any]:
    """Run one episode; an exception or a timeout becomes a failure record."""
    start = time.perf_counter()
    use_alarm = time_limit > 0 and hasattr(signal, "SIGALRM")
    if use_alarm:
        signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, time_limit)
    try:
        return run_episode(cfg).to_dict()
    except EpisodeTimeout:
        failure = f"timeout (over {time_limit:.0f} s)"
    except Exception as exc:  # noqa: BLE001 - any episode error is a recorded failure
        failure = f"error: {type(exc).__name__}: {exc}"
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
    return EpisodeResult(cfg.episode, cfg.instance_model, failure=failure, wall_s=time.perf_counter() - start).to_dict()


def episode_key(cfg: EpisodeConfig) -> str:
    """The identity of an episode: a digest of its whole config (the episode index, its instance,
    poses, method, model and every setting), so that a resumed run reuses only records of the
    same episode under the same settings."""
    import hashlib
    from dataclasses import asdict

    text = json.dumps(asdict(cfg), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def finished_records(path: Path, keys: dict[int, str]) -> dict[int, dict[str, Any]]:
    """The records of ``path`` (an ``episodes.jsonl``) whose ``episode_key`` is the one ``keys``
    (episode -> :func:`episode_key`) gives their episode; a line cut off by a kill, or a record of
    other settings, is skipped."""
    wanted = {key: episode for episode, key in keys.items()}
    out: dict[int, dict[str, Any]] = {}
    if not Path(path).is_file():
        return out
    for line in Path(path).read_text().splitlines():
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and wanted.get(record.get("episode_key")) == record.get("episode"):
            out[record["episode"]] = record
    return out


def plan_episodes(
    category: str,
    method: str,
    data_root: Path,
    episodes: int,
    seed: int = 0,
    model: str | None = None,
    split: str = "test",
    camera: CameraSettings | None = None,
    ndf_settings: tuple[float, ...] | None = None,
    scanned_root: Path | None = None,
    scanned_scale: float = 1.0,
    objects_file: Path | None = None,
    perception: str = "segmentation",
) -> list[EpisodeConfig]:
    """Episode ``i`` uses test instance ``i`` (cycling when there are fewer), the first
    training shape as the demo, and the same instance as the target (its cloud at the target
    pose gives the place frame). With ``scanned_root`` the instances are the declared objects of
    ``category`` in ``objects_file`` (default: the shipped scanned mug and cups,
    :mod:`useek.sim.scanned`), their folders under ``scanned_root``, scaled by
    ``scanned_scale``; the demo stays procedural, unless ``data_root`` has no shapes of this
    category: then the first declared object is the demo (and, when there are others, not an
    instance). ``perception``: what methods see (:data:`useek.sim.recording.PERCEPTIONS`).

    Raises:
        ValueError: no shapes to run on, or no declared objects of this category (or some
            without keypoints to score them).
    """
    from useek.data.keypointnet import load_category
    from useek.sim.scanned import declared_objects

    if scanned_root is not None:
        declared = declared_objects(objects_file, scanned_root, category)
        if not declared:
            raise ValueError(f"no declared objects of category {category!r} in {objects_file or 'the shipped scanned objects'}")
        missing = [n for n, d in declared.items() if not d.folder.is_dir()]
        if missing:
            raise ValueError(f"{scanned_root} lacks the declared objects {missing}")
        unscored = [n for n, d in declared.items() if d.keypoint_rule is None and not d.keypoints and d.keypointnet is None]
        if unscored:
            raise ValueError(f"declared objects {unscored} have no keypoints: episodes could not be scored")
        instances = sorted(declared)
    else:
        instances = sorted(s.model_id for s in load_category(data_root, category, split=split, semantic_ids=None).shapes)
    try:
        demos = sorted(s.model_id for s in load_category(data_root, category, split="train", semantic_ids=None).shapes)
    except (ValueError, FileNotFoundError):
        if scanned_root is None:
            raise
        demos = []
    demo_declared = not demos and scanned_root is not None
    if demo_declared:  # a category with no procedural shapes: the first declared object is the demo
        demos = instances[:1]
        instances = instances[1:] or instances
    if not instances or not demos:
        raise ValueError(f"{data_root} has no {category} {split}/train shapes to run episodes on")
    cam = camera or CameraSettings()
    n = len(instances)
    primaries = {instances[i % n] for i in range(episodes)}
    pool = [m for m in instances if m not in primaries] or list(instances)

    def spares(i: int) -> tuple[str, ...]:
        # instances no episode starts with (while there are any), a different run of them per
        # episode, tried in turn when the episode's own instance has no feasible pose
        picked = [pool[(i * SPARE_INSTANCES + j) % len(pool)] for j in range(SPARE_INSTANCES)]
        return tuple(dict.fromkeys(m for m in picked if m != instances[i % n]))

    return [
        EpisodeConfig(
            category, method, str(data_root), demos[0], instances[i % n], instances[i % n], i, seed, model, cam,
            ndf_settings=ndf_settings, scanned_root=None if scanned_root is None else str(scanned_root), scanned_scale=float(scanned_scale),
            objects_file=None if objects_file is None else str(objects_file), demo_declared=demo_declared,
            spare_models=spares(i), perception=perception,
        )
        for i in range(episodes)
    ]


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rates, errors of the placed episodes, failure counts, timings, how many pose
    draws the feasibility filter rejected, the median slip of the object in the hand and the median
    offsets of the transferred grasp and of the commanded place from the exact ones."""
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to summarize")
    placed = [r for r in records if r["pos_err_m"] is not None]
    kinds = Counter((r["failure"] or "none").split(" (")[0].split(":")[0] for r in records)
    return {
        "episodes": n,
        "grasp_success": sum(r["grasp_success"] for r in records) / n,
        "overall_success": sum(r["overall_success"] for r in records) / n,
        "mean_pos_err_m": float(np.mean([r["pos_err_m"] for r in placed])) if placed else None,
        "mean_rot_err_rad": float(np.mean([r["rot_err_rad"] for r in placed])) if placed else None,
        "failures": dict(sorted(kinds.items())),
        "mean_inference_s": float(np.mean([r["inference_s"] for r in records])),
        "mean_wall_s": float(np.mean([r["wall_s"] for r in records])),
        **_filter_slip_and_offset(records),
        **_looks(records),
    }


def _looks(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The closed loop's looks: their inference time per episode (mean over the episodes that
    looked), how often each look corrected the place or found nothing, which relation the
    executed places used, and the occlusion diagnostic (how often, and by how much, the robot
    in view moved the keypoints and the frame)."""
    looked = [r for r in records if r.get("looks")]
    out: dict[str, Any] = {"mean_reperception_s": float(np.mean([r["reperception_s"] for r in looked])) if looked else None}
    per_look: dict[str, Counter] = {}
    for r in looked:
        for look in r["looks"]:
            kind = "failed" if "error" in look else ("corrected" if look.get("corrected") else ("implausible" if look.get("implausible") else "kept"))
            per_look.setdefault(look["look"], Counter())[kind] += 1
    out["looks"] = {name: dict(sorted(c.items())) for name, c in per_look.items()}
    out["place_sources"] = dict(sorted(Counter(r.get("place_source") or "none" for r in records).items()))
    shifts = [r["occlusion_keypoint_m"] for r in records if r.get("occlusion_keypoint_m") is not None]
    out["occlusion"] = {
        "episodes": sum(1 for r in records if r.get("occlusion_frame_m") is not None),
        "median_hidden": _median(r.get("occlusion_hidden") for r in records),
        "median_frame_m": _median(r.get("occlusion_frame_m") for r in records),
        "median_frame_rad": _median(r.get("occlusion_frame_rad") for r in records),
        "keypoints_moved_over_1cm": sum(1 for v in shifts if v > 0.01),
        "median_keypoint_shift_m": _median(shifts),
        "max_keypoint_shift_m": float(max(shifts)) if shifts else None,
    }
    return out


def _median(values) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def _filter_slip_and_offset(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    draws = sum(r.get("pose_draws") or 0 for r in records)
    feasible = sum(1 for r in records if r.get("pose_draws") and not (r.get("failure") or "").startswith("infeasible"))
    out: dict[str, Any] = {
        "pose_draws": draws,
        "pose_rejection_rate": (1.0 - feasible / draws) if draws else None,
        "skipped_instances": sum(r.get("skipped_instances") or 0 for r in records),
        "mean_planning_s": float(np.mean([r.get("planning_s") or 0.0 for r in records])),
    }
    for key in (
        "slip_lift_m", "slip_lift_rad", "slip_carry_m", "slip_carry_rad", "pick_offset_m", "pick_offset_rad", "place_offset_m", "place_offset_rad",
        "final_place_offset_m", "final_place_offset_rad",
    ):
        out[f"median_{key}"] = _median(r.get(key) for r in records)
    return out


def run_episodes(
    configs: Sequence[EpisodeConfig], out: Path, workers: int = 2, time_limit: float = 60.0, progress: bool = True,
    provenance: dict[str, Any] | None = None, executor: Executor | None = None, resume: bool = False,
) -> dict[str, Any]:
    """Run ``configs`` on ``executor`` (default: ``workers`` local processes; 1: in this
    process), write ``out/episodes.jsonl`` and ``out/summary.json``; returns the summary.
    ``provenance`` (the command and code version, for a run that is a report of its own) opens
    the summary. With ``resume``, the episodes that ``out/episodes.jsonl`` already holds for the
    same configs (:func:`episode_key`) are kept and not run again. Records are written as they
    come and sorted by episode at the end, so the file does not depend on the backend or the
    order of completion."""
    from useek.executors import Job, LocalExecutor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = {c.episode: episode_key(c) for c in configs}
    kept = finished_records(out / "episodes.jsonl", keys) if resume else {}
    todo = [c for c in configs if c.episode not in kept]
    records: list[dict[str, Any]] = list(kept.values())
    start = time.perf_counter()
    pool = executor or LocalExecutor(max(1, workers))
    by_key = {f"episode {c.episode}": c for c in todo}
    with open(out / "episodes.jsonl", "w") as sink:
        for record in records:
            sink.write(json.dumps(record) + "\n")

        def keep(outcome) -> None:
            cfg = by_key[outcome.key]
            if outcome.ok:
                record = outcome.value
            else:
                failure = "error: the episode killed its worker process" if "killed its worker" in outcome.error else f"error: {outcome.error}"
                record = EpisodeResult(cfg.episode, cfg.instance_model, failure=failure).to_dict()
            record = {**record, "episode_key": keys[cfg.episode], **({"attempts": outcome.attempts} if outcome.attempts > 1 else {})}
            records.append(record)
            sink.write(json.dumps(record) + "\n")
            sink.flush()
            if progress:
                ok = sum(r["overall_success"] for r in records)
                print(f"\r{len(records)}/{len(configs)} episodes, {ok} successful", end="", flush=True)

        pool.run([Job(key, guarded_episode, (cfg, time_limit)) for key, cfg in by_key.items()], keep)
        if progress:
            print()
    records.sort(key=lambda r: r["episode"])
    (out / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    summary = {**(provenance or {}), **summarize(records), "run_wall_s": time.perf_counter() - start, "workers": pool.workers, "executor": pool.name}
    if kept:
        summary["resumed_episodes"] = len(kept)
    if configs:
        c = configs[0]
        summary.update({"category": c.category, "method": c.method, "seed": c.seed, "demo_model": c.demo_model})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def with_method(configs: Sequence[EpisodeConfig], method: str) -> list[EpisodeConfig]:
    """The same episodes for another method."""
    return [replace(c, method=method) for c in configs]


def with_loop(configs: Sequence[EpisodeConfig], closed: bool = True, protocol: str = "executed", cameras: str | None = None) -> list[EpisodeConfig]:
    """The same episodes with the closed loop on or off, under ``protocol``, the looks taken by
    ``cameras`` (default: as configured)."""
    out = []
    for c in configs:
        loop = replace(c.execution.closed_loop, enabled=closed, **({} if cameras is None else {"cameras": cameras}))
        out.append(replace(c, protocol=protocol, execution=replace(c.execution, closed_loop=loop)))
    return out


__all__ = ["EpisodeTimeout", "episode_key", "finished_records", "guarded_episode", "plan_episodes", "run_episodes", "summarize", "with_loop", "with_method"]
