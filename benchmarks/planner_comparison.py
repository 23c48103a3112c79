"""The old hand-written RRT-Connect against OMPL's RRT-Connect on the same planning queries.

Queries come from the benchmark's own episodes: for each test instance of each task in its
first feasible initial pose, the path from the Panda's rest pose to the pre-grasp of the
ground-truth grasp, with the table and the object as obstacles (the collision checks are the
same PyBullet function for both planners). The old planner is read from the git history (commit
``--old-rev``, before it was deleted), so this script is the only place it still runs.

    python benchmarks/planner_comparison.py --data data/procedural --queries 25 --out docs/results/planner
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

OLD_REV = "28c522d"


def load_old_planner(rev: str):
    from useek.provenance import committed_file

    source = committed_file(rev, "src/useek/sim/planner.py").decode()
    path = Path("/tmp") / f"old_planner_{rev}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(f"old_planner_{rev}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


def queries(data: Path, category: str, count: int, seed: int):
    """Yield ``(is_free, start, goal, lower, upper)`` for up to ``count`` episodes."""
    from useek.manipulation.imitation import approach_pose
    from useek.sim import episode as E
    from useek.sim.feasibility import ground_truth_picks
    from useek.sim.panda import IKError, Panda, REST_POSE
    from useek.sim.runner import plan_episodes
    from useek.sim.scene import Scene

    task = E.task_spec(category)
    for cfg in plan_episodes(category, "oracle", data, count, seed):
        with Scene(seed) as scene:
            panda = Panda(scene, cfg.execution)
            try:
                poses = E._poses(scene, panda, task, cfg, np.random.default_rng([cfg.seed, cfg.episode]))
            except E.InfeasibleEpisode:
                continue
            obj = E._add_instance(scene, cfg, cfg.instance_model, poses.initial[:3, :3], lambda lift: poses.initial[:3, 3])
            is_free = panda.collision_checker([scene.table, obj.body])
            for name, pick in ground_truth_picks(task.grasps, obj.world_keypoints(scene.client), poses.initial[:3, :3]):
                if name != poses.feasible_grasp:
                    continue
                try:
                    goal = panda.inverse(approach_pose(pick, cfg.execution.approach_distance), is_free=is_free)
                except IKError:
                    continue
                yield category, cfg.episode, is_free, np.asarray(REST_POSE), goal, panda.lower, panda.upper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/procedural"))
    parser.add_argument("--categories", default="airplane,guitar,knife,mug")
    parser.add_argument("--queries", type=int, default=25, help="episodes per category")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--old-rev", default=OLD_REV)
    parser.add_argument("--out", type=Path, default=Path("docs/results/planner"))
    args = parser.parse_args()

    from useek.sim.planner import PlannerSettings, PlanningError, edge_is_free, plan_path

    old = load_old_planner(args.old_rev)
    rows = []
    for category in args.categories.split(","):
        for cat, episode, is_free, start, goal, lo, hi in queries(args.data, category, args.queries, args.seed):
            row = {"category": cat, "episode": episode, "direct_edge_free": bool(edge_is_free(start, goal, is_free, 0.04))}
            for name, run in (
                ("old_rrt_connect", lambda: old.rrt_connect(start, goal, is_free, lo, hi, old.PlannerSettings())),
                ("ompl_rrt_connect", lambda: plan_path(start, goal, is_free, lo, hi, PlannerSettings()).path),
            ):
                t = time.perf_counter()
                try:
                    path = run()
                    ok = all(is_free(q) for q in old.densify(path, 0.02))
                except (PlanningError, old.PlanningError):
                    path, ok = None, False
                row[name] = {"solved": path is not None, "valid": ok, "seconds": time.perf_counter() - t, "waypoints": None if path is None else len(path)}
            rows.append(row)
            print(json.dumps(row), flush=True)

    def stats(subset, name):
        if not subset:
            return None
        s = [r[name] for r in subset]
        secs = np.array([x["seconds"] for x in s])
        return {
            "queries": len(s),
            "solved": sum(x["solved"] for x in s) / len(s),
            "valid": sum(x["valid"] for x in s) / len(s),
            "median_s": float(np.median(secs)),
            "mean_s": float(secs.mean()),
            "max_s": float(secs.max()),
        }

    from useek.provenance import script_provenance

    summary = {
        **script_provenance(sys.argv),
        "old_rev": args.old_rev,
        "all": {n: stats(rows, n) for n in ("old_rrt_connect", "ompl_rrt_connect")},
        "direct_edge_blocked": {n: stats([r for r in rows if not r["direct_edge_free"]], n) for n in ("old_rrt_connect", "ompl_rrt_connect")},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (args.out / "results.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [
        "# Planner comparison: our old RRT-Connect against OMPL's, on the same queries",
        "",
        f"Command: `{summary['command']}`",
        "",
        "Queries: the Panda's rest pose to the pre-grasp of the ground-truth grasp in each episode's first feasible pose (table and object as obstacles); valid = every densified waypoint collision-free.",
        "",
        "| queries | planner | n | solved | valid | median s | mean s | max s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind in ("all", "direct_edge_blocked"):
        for name, s in summary[kind].items():
            if s:
                lines.append(f"| {kind.replace('_', ' ')} | {name.replace('_', ' ')} | {s['queries']} | {s['solved']:.2f} | {s['valid']:.2f} | {s['median_s']:.3f} | {s['mean_s']:.3f} | {s['max_s']:.3f} |")
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
