"""The executors measured: the local process pool against Ray on the same episodes, Ray with one
worker against two, and a Ray worker killed in the middle of a run.

1. equivalence: a small benchmark (``--categories`` x ``--methods``, ``--episodes`` each, closed
   loop) on the local pool and on a local Ray, both with ``--workers`` workers; every episode's
   outcome (grasp, overall, failure, errors) compared, episode for episode;
2. throughput: the first category and method on Ray with 1 worker and with 2 (episodes per
   second), in the same run, with Ray's start-up time;
3. faults: the same episodes on Ray with 2 workers while one Ray worker process is killed
   (SIGKILL) after a few episodes: every episode must be present once.

Writes ``results.json`` and ``table.md`` into ``--out`` (episode files under it).

    python benchmarks/executors.py --data data/procedural --out docs/results/executors
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

#: What an episode's outcome is, for the equivalence check (timings are not outcomes).
OUTCOME_KEYS = ("episode", "instance", "grasp_success", "overall_success", "failure", "pos_err_m", "rot_err_rad", "candidate", "place_source")


def outcomes(path: Path) -> list[dict[str, Any]]:
    """Each episode's outcome fields from an ``episodes.jsonl``, by episode."""
    records = [json.loads(line) for line in Path(path).read_text().splitlines()]
    return sorted(({k: r.get(k) for k in OUTCOME_KEYS} for r in records), key=lambda r: r["episode"])


def _configs(category: str, method: str, data: Path, episodes: int, seed: int):
    from useek.sim.runner import plan_episodes, with_loop, with_method

    return with_loop(with_method(plan_episodes(category, "oracle", data, episodes, seed), method), True)


def _kill_a_ray_worker_after(path: Path, lines: int, done: threading.Event, report: dict[str, Any]) -> None:
    while not done.is_set():
        if path.is_file() and len(path.read_text().splitlines()) >= lines:
            found = subprocess.run(["pgrep", "-f", "ray::run_job"], capture_output=True, text=True).stdout.split()
            if found:
                os.kill(int(found[0]), signal.SIGKILL)
                report["killed_after_episodes"] = len(path.read_text().splitlines())
                return
        time.sleep(0.2)


def executors_table(results: dict[str, Any]) -> str:
    """Markdown of the report's ``results.json``."""
    eq, tp, fault = results["equivalence"], results["throughput"], results["fault"]
    lines = [
        "# Executors: the local pool against Ray",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; ray {results['ray_version']}; closed loop, seed {results['seed']}, on a {results['cpus']}-core machine.",
        "",
        "## Equivalence (the same episodes on either backend, outcome for outcome)",
        "",
        "| category | method | episodes | local overall | ray overall | episodes with the same outcome |",
        "|---|---|---|---|---|---|",
    ]
    for row in eq:
        lines.append(f"| {row['category']} | {row['method']} | {row['episodes']} | {row['local_overall']:.2f} | {row['ray_overall']:.2f} | {row['same']} / {row['episodes']} |")
    lines += [
        "",
        "## Throughput (Ray, the same episodes)",
        "",
        "| workers | wall s | episodes / s | speed-up |",
        "|---|---|---|---|",
    ]
    base = tp["rows"][0]["episodes_per_s"]
    for row in tp["rows"]:
        lines.append(f"| {row['workers']} | {row['wall_s']:.1f} | {row['episodes_per_s']:.3f} | {row['episodes_per_s'] / base:.2f}x |")
    lines += [
        "",
        f"Ray's start-up (a local Ray started for the run): {tp['startup_s']:.1f} s with 1 worker, {tp['startup_s_2']:.1f} s with 2.",
        "",
        "## A Ray worker killed mid-run",
        "",
        f"{fault['episodes']} episodes, one Ray worker process killed (SIGKILL) after {fault.get('killed_after_episodes', '-')} episodes: "
        f"{fault['present']} episodes present, {fault['duplicates']} duplicated, {fault['retried']} run again (`attempts` 2); "
        f"outcomes equal to the undisturbed run: {fault['same']} / {fault['episodes']}.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/procedural"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/executors"))
    parser.add_argument("--categories", default="airplane,knife")
    parser.add_argument("--methods", default="icp,useek")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import ray

    from useek.executors import LocalExecutor, RayExecutor
    from useek.provenance import script_provenance
    from useek.sim.runner import run_episodes

    out = args.out
    results: dict[str, Any] = {
        **script_provenance(sys.argv if argv is None else ["benchmarks/executors.py", *argv]),
        "ray_version": ray.__version__, "seed": args.seed, "cpus": os.cpu_count(), "equivalence": [],
    }
    cats, methods = args.categories.split(","), args.methods.split(",")
    configs = {(c, m): _configs(c, m, args.data, args.episodes, args.seed) for c in cats for m in methods}
    for (c, m), cfgs in configs.items():
        run_episodes(cfgs, out / "local" / c / m, progress=False, executor=LocalExecutor(args.workers))
    with RayExecutor(workers=args.workers) as pool:
        for (c, m), cfgs in configs.items():
            run_episodes(cfgs, out / "ray" / c / m, progress=False, executor=pool)
    for c, m in configs:
        a, b = outcomes(out / "local" / c / m / "episodes.jsonl"), outcomes(out / "ray" / c / m / "episodes.jsonl")
        results["equivalence"].append({
            "category": c, "method": m, "episodes": len(a), "same": sum(x == y for x, y in zip(a, b)),
            "local_overall": sum(r["overall_success"] for r in a) / len(a), "ray_overall": sum(r["overall_success"] for r in b) / len(b),
        })
    first = configs[(cats[0], methods[0])]
    rows, startups = [], {}
    for workers in (1, 2):
        with RayExecutor(workers=workers) as pool:
            startups[workers] = pool.startup_s
            start = time.perf_counter()
            run_episodes(first, out / "throughput" / f"workers_{workers}", progress=False, executor=pool)
            wall = time.perf_counter() - start
        rows.append({"workers": workers, "wall_s": wall, "episodes_per_s": len(first) / wall})
    results["throughput"] = {"category": cats[0], "method": methods[0], "rows": rows, "startup_s": startups[1], "startup_s_2": startups[2]}
    fault: dict[str, Any] = {"episodes": len(first)}
    path = out / "fault" / "episodes.jsonl"
    done = threading.Event()
    killer = threading.Thread(target=_kill_a_ray_worker_after, args=(path, 3, done, fault), daemon=True)
    with RayExecutor(workers=2) as pool:
        killer.start()
        run_episodes(first, path.parent, progress=False, executor=pool)
        done.set()
    records = [json.loads(line) for line in path.read_text().splitlines()]
    episodes = [r["episode"] for r in records]
    undisturbed = outcomes(out / "throughput" / "workers_2" / "episodes.jsonl")
    fault.update({
        "present": len(set(episodes)), "duplicates": len(episodes) - len(set(episodes)), "retried": sum((r.get("attempts") or 1) > 1 for r in records),
        "same": sum(x == y for x, y in zip(outcomes(path), undisturbed)),
    })
    results["fault"] = fault
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(executors_table(results))
    print(executors_table(results))


if __name__ == "__main__":
    main()
