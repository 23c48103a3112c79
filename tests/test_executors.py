"""Independent jobs give the same results on either backend; a killed worker is retried; a run
resumed skips what it holds."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from useek.executors import Job, LocalExecutor, make_executor


def seeded_value(seed: int) -> float:
    """A job whose value depends only on its own identity."""
    return float(np.random.default_rng(seed).normal())


def die_once(marker: str, value: int) -> int:
    """Kill the worker process on the first attempt (no marker yet), succeed on the next."""
    if not Path(marker).exists():
        Path(marker).write_text("attempted")
        os.kill(os.getpid(), signal.SIGKILL)
    return value


def always_die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def raise_error() -> None:
    raise ArithmeticError("bad job")


def _seeded_jobs(n: int = 6) -> list[Job]:
    return [Job(f"seed {s}", seeded_value, (s,)) for s in range(n)]


def test_the_local_pool_gives_the_same_values_in_one_process_or_two():
    one = LocalExecutor(1).map(_seeded_jobs())
    two = LocalExecutor(2).map(_seeded_jobs())
    assert {k: o.value for k, o in one.items()} == {k: o.value for k, o in two.items()}
    assert set(one) == {f"seed {s}" for s in range(6)} and all(o.ok and o.attempts == 1 for o in two.values())


def test_a_killed_worker_is_retried_and_every_job_is_reported_once(tmp_path):
    jobs = [*_seeded_jobs(4), Job("dies once", die_once, (str(tmp_path / "marker"), 7))]
    seen: list[str] = []
    LocalExecutor(2).run(jobs, lambda o: seen.append(o.key))
    assert sorted(seen) == sorted(j.key for j in jobs)  # complete, no duplicates
    out = LocalExecutor(2).map([Job("dies once", die_once, (str(tmp_path / "marker2"), 7)), *_seeded_jobs(3)])
    assert out["dies once"].value == 7 and out["dies once"].attempts == 2
    assert all(out[f"seed {s}"].value == seeded_value(s) for s in range(3))


def test_a_job_that_always_kills_its_worker_is_given_up_and_the_rest_complete():
    out = LocalExecutor(2, max_retries=1).map([Job("killer", always_die), *_seeded_jobs(3)])
    assert not out["killer"].ok and "killed its worker" in out["killer"].error and out["killer"].attempts == 2
    assert all(out[f"seed {s}"].ok for s in range(3))


def test_a_raising_job_is_an_outcome_not_a_retry():
    for workers in (1, 2):
        out = LocalExecutor(workers).map([Job("raises", raise_error), *_seeded_jobs(2)])
        assert out["raises"].error == "ArithmeticError: bad job" and out["raises"].attempts == 1
        assert out["seed 1"].ok


def test_bad_executor_settings_are_refused():
    with pytest.raises(ValueError, match="two jobs share the key"):
        LocalExecutor(1).map([Job("a", seeded_value, (1,)), Job("a", seeded_value, (2,))])
    with pytest.raises(ValueError, match="unknown executor 'slurm'"):
        make_executor("slurm")
    with pytest.raises(ValueError, match="--ray-address is for the ray executor"):
        make_executor("local", 2, "auto")
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        LocalExecutor(0)
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        Job("a", seeded_value, (1,), threads=0)


def test_a_resumed_run_keeps_what_it_holds_and_runs_only_the_rest(tmp_path, monkeypatch):
    """run_episodes with resume: records of the same configs are kept (not run again), a record
    of other settings and a line cut off by a kill are not; the file ends sorted and complete."""
    from dataclasses import replace

    from useek.sim import runner
    from useek.sim.episode import EpisodeConfig, EpisodeResult

    calls: list[int] = []

    def fake_episode(cfg, time_limit):
        calls.append(cfg.episode)
        return EpisodeResult(cfg.episode, cfg.instance_model, grasp_success=True, overall_success=cfg.episode % 2 == 0).to_dict()

    monkeypatch.setattr(runner, "guarded_episode", fake_episode)
    configs = [EpisodeConfig("knife", "useek", "data", "demo", f"i{e}", f"i{e}", e) for e in range(5)]
    first = runner.run_episodes(configs[:3], tmp_path, workers=1, progress=False)
    assert calls == [0, 1, 2] and first["episodes"] == 3
    path = tmp_path / "episodes.jsonl"
    lines = path.read_text().splitlines()
    stale = json.loads(lines[2])
    stale["episode_key"] = runner.episode_key(replace(configs[2], seed=9))  # episode 2 under other settings
    path.write_text("\n".join([lines[0], lines[1], json.dumps(stale), '{"episode": 3, "cut off'] ) + "\n")
    calls.clear()
    summary = runner.run_episodes(configs, tmp_path, workers=1, progress=False, resume=True)
    assert calls == [2, 3, 4]
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["episode"] for r in records] == [0, 1, 2, 3, 4]
    assert summary["resumed_episodes"] == 2 and summary["episodes"] == 5
    assert all(r["episode_key"] == runner.episode_key(c) for r, c in zip(records, configs))





@pytest.fixture(scope="module")
def ray_pool():
    pytest.importorskip("ray")
    import ray as ray_module

    ray_module.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import the tests
    from useek.executors import RayExecutor

    pool = RayExecutor(workers=2)
    yield pool
    pool.close()


@pytest.mark.slow
def test_ray_gives_the_local_pool_s_values_and_retries_a_killed_worker(ray_pool, tmp_path):
    local = LocalExecutor(2).map(_seeded_jobs())
    remote = ray_pool.map(_seeded_jobs())
    assert {k: o.value for k, o in remote.items()} == {k: o.value for k, o in local.items()}
    assert ray_pool.startup_s > 0
    out = ray_pool.map([Job("dies once", die_once, (str(tmp_path / "marker"), 7)), *_seeded_jobs(2), Job("raises", raise_error)])
    assert out["dies once"].value == 7 and out["dies once"].attempts == 2
    assert out["raises"].error == "ArithmeticError: bad job" and out["seed 1"].ok


def test_values_by_key_here_or_on_an_executor():
    from useek.executors import values

    jobs = _seeded_jobs(3)
    assert values(jobs, None) == values(jobs, LocalExecutor(2)) == {f"seed {s}": seeded_value(s) for s in range(3)}
    with pytest.raises(ArithmeticError, match="bad job"):  # in this process: the job's own error
        values([Job("raises", raise_error)], None)
    with pytest.raises(RuntimeError, match="categories failed: raises: ArithmeticError: bad job"):
        values([Job("raises", raise_error), *jobs], LocalExecutor(2), "categories")
