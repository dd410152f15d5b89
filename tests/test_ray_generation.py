"""Scale-out of data generation (lavaman_rl.data.executors): local processes and Ray give the same
episodes and pairs as one process, a worker killed mid-task loses and duplicates nothing, failures
are named, reruns add nothing."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, Quota, TaskFailures, fill_quotas, run_tasks
from lavaman_rl.data.pairs import PairDataset, shard_origins
from lavaman_rl.data.seeded_demos import tabletop_demo_task

TASK = "put-block-in-bowl"
SEEDS = [0, 2, 4, 6]  # CLIPort train seeds


# ------------------------------------------------------------------------------------- helpers
def _leaves(td) -> dict:
    return {k: td.get(k) for k in td.keys(include_nested=True, leaves_only=True)}


def assert_same_stores(a, b) -> None:
    """Same seeds, metadata and step arrays (episode indices may differ: writers finish in any order)."""
    ea = {m["seed"]: (td, m) for td, m in DemoStore(a).by_seed()}
    eb = {m["seed"]: (td, m) for td, m in DemoStore(b).by_seed()}
    assert sorted(ea) == sorted(eb)
    assert len(DemoStore(a)) == len(ea) and len(DemoStore(b)) == len(eb)  # one episode per seed
    for seed in ea:
        (ta, ma), (tb, mb) = ea[seed], eb[seed]
        assert ma == mb, seed
        la, lb = _leaves(ta), _leaves(tb)
        assert la.keys() == lb.keys(), seed
        for k in la:
            x, y = la[k], lb[k]
            if isinstance(x, torch.Tensor):
                assert torch.equal(x, y), (seed, k)
            else:
                assert list(x.tolist()) == list(y.tolist()), (seed, k)


def pair_rows(root) -> list[tuple]:
    """Every pair as (instruction, source, start, goal, pick, place), in a canonical order."""
    ds = PairDataset(root)
    b = ds.__getitems__(list(range(len(ds))))
    rows = []
    for i in range(len(ds)):
        rows.append((ds.instruction(i), b["source"][i], b["observation", "image"][i].numpy().tobytes(),
                     b["goal", "image"][i].numpy().tobytes(), b["action", "pick"][i].numpy().tobytes(),
                     b["action", "place"][i].numpy().tobytes()))
    return sorted(rows)


def _dies_after_first_seed(root: str, task: str, split: str, mode: str, seeds: list[int]) -> list[dict]:
    """``tabletop_demo_task``, except that the first task to run (the one that creates the file
    ``killed`` beside ``root``) stores its first seed and then SIGKILLs its own process, mid-task."""
    marker = Path(root).parent / "killed"
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        return tabletop_demo_task(root, task, split, mode, seeds)
    tabletop_demo_task(root, task, split, mode, seeds[:1])
    os.kill(os.getpid(), signal.SIGKILL)


def _quota(root):
    return {TASK: Quota((str(root), TASK, "train", "seen"), list(SEEDS), len(SEEDS))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The four seeds in this process, one after the other."""
    root = tmp_path_factory.mktemp("reference") / "demos"
    recs = fill_quotas(tabletop_demo_task, _quota(root), Executor(progress=False), seeds_per_task=len(SEEDS))
    assert [r["seed"] for r in recs[TASK]] == SEEDS and all(r["saved"] for r in recs[TASK])
    return root


# ------------------------------------------------------------------------------ local processes
def test_local_worker_killed_mid_task_loses_and_duplicates_nothing(reference, tmp_path):
    root = tmp_path / "demos"
    marker = tmp_path / "killed"
    recs = fill_quotas(_dies_after_first_seed, _quota(root),
                       Executor(workers=2, max_retries=2, progress=False), seeds_per_task=2)
    assert marker.exists()  # a worker died mid-task ...
    assert any(r.get("stored_before") for r in recs[TASK])  # ... and its task was run again
    assert sorted(r["seed"] for r in recs[TASK]) == SEEDS and all(r["saved"] for r in recs[TASK])
    assert_same_stores(root, reference)
    # a rerun finds every seed stored and adds nothing
    again = fill_quotas(tabletop_demo_task, _quota(root), Executor(workers=2, progress=False), seeds_per_task=2)
    assert all(r.get("stored_before") for r in again[TASK]) and len(DemoStore(root)) == len(SEEDS)


def _fails_on_three(x: int) -> int:
    if x == 3:
        raise ValueError(f"bad input {x}")
    return 2 * x


def test_failures_are_named_after_the_other_tasks_ran():
    done = []
    with pytest.raises(TaskFailures, match=r"1 of 5 tasks failed(.|\n)*task 3 \(3,\): ValueError: bad input 3") as err:
        run_tasks(_fails_on_three, [(i,) for i in range(5)], Executor(progress=False),
                  on_result=lambda i, r: done.append((i, r)))
    assert sorted(done) == [(0, 0), (1, 2), (2, 4), (4, 8)]
    assert [f[0] for f in err.value.failures] == [3]
    assert isinstance(err.value.__cause__, ValueError)  # the task's own traceback is kept


def test_quota_rounds_store_the_first_successes_only():
    """With failing seeds, rounds top up only what is missing: the first successes in seed order."""
    calls = []
    recs = fill_quotas(_odd_seeds_succeed, {"k": Quota((), iter(range(100)), 5, max_tries=30)},
                       Executor(progress=False), seeds_per_task=3,
                       on_records=lambda k, r: calls.append(len(r)))
    saved = [r["seed"] for r in recs["k"] if r["saved"]]
    assert saved == [1, 3, 5, 7, 9]
    assert max(r["seed"] for r in recs["k"]) == 9  # nothing tried past the fifth success
    assert sum(calls) == 10


def _odd_seeds_succeed(seeds):
    return [{"seed": s, "saved": s % 2 == 1, "total_reward": float(s % 2)} for s in seeds]


def test_recipe_options_and_missing_ray(monkeypatch):
    cfg = OmegaConf.create({"executor": "ray", "workers": 3, "progress": False,
                            "ray": {"address": "auto", "max_retries": 5, "cpus_per_task": 1}})
    ex = Executor.from_cfg(cfg)
    assert (ex.backend, ex.workers, ex.address, ex.max_retries, ex.progress) == ("ray", 3, "auto", 5, False)
    assert Executor.from_cfg(OmegaConf.create({})).backend == "local"
    with pytest.raises(ValueError, match="executor: expected one of .*'dask'"):
        Executor(backend="dask")
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    with pytest.raises(ImportError, match=r"lavaman-rl\[scale\]"):
        run_tasks(_fails_on_three, [(1,)], Executor(backend="ray", progress=False))


# ------------------------------------------------------------------------------------------ Ray
@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    # the workers import this module's task functions (``_dies_after_first_seed``) by name
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(Path(__file__).parent)}})
    yield ray
    ray.shutdown()


def test_ray_demos_equal_local_and_rerun_adds_nothing(ray_local, reference, tmp_path):
    """The tabletop demos of four seeds as Ray tasks (two seeds each) equal one local process."""
    root = tmp_path / "demos"
    ex = Executor(backend="ray", progress=False)
    recs = fill_quotas(tabletop_demo_task, _quota(root), ex, seeds_per_task=2)
    assert [r["seed"] for r in recs[TASK]] == SEEDS and not any(r.get("stored_before") for r in recs[TASK])
    assert_same_stores(root, reference)
    again = fill_quotas(tabletop_demo_task, _quota(root), ex, seeds_per_task=2)
    assert all(r.get("stored_before") for r in again[TASK]) and len(DemoStore(root)) == len(SEEDS)


@pytest.mark.slow
def test_ray_pairs_equal_local_and_rerun_adds_nothing(ray_local, tmp_path):
    """Tabletop and OOPP pretraining pairs on Ray (one seed per task) equal one local process."""
    from lavaman_rl.data.sim_pairs import generate_sim_pairs

    episodes = {TASK: 3, "packing-seen-objects-seq": 1}
    local = generate_sim_pairs(tmp_path / "l" / "pairs", tmp_path / "l" / "demos", episodes,
                               executor=Executor(progress=False))
    ray_ex = Executor(backend="ray", progress=False)
    on_ray = generate_sim_pairs(tmp_path / "r" / "pairs", tmp_path / "r" / "demos", episodes, executor=ray_ex,
                                seeds_per_task=1)
    assert on_ray == local and sum(r["new_pairs"] for r in local.values()) >= 4
    for task in episodes:
        assert_same_stores(tmp_path / "r" / "demos" / task, tmp_path / "l" / "demos" / task)
    assert pair_rows(tmp_path / "r" / "pairs") == pair_rows(tmp_path / "l" / "pairs")
    origins = shard_origins(tmp_path / "r" / "pairs")
    converted = sorted((o["task"], s) for o in origins for s in o["seeds"])
    first = 1_000_000  # generate_sim_pairs' default: the first pretraining seed
    assert converted == sorted((t, s) for t, n in episodes.items() for s in range(first, first + n))  # each episode once
    again = generate_sim_pairs(tmp_path / "r" / "pairs", tmp_path / "r" / "demos", episodes, executor=ray_ex,
                               seeds_per_task=1)
    assert all(r["new_pairs"] == 0 for r in again.values())
    assert pair_rows(tmp_path / "r" / "pairs") == pair_rows(tmp_path / "l" / "pairs")


@pytest.mark.slow
def test_ray_worker_killed_mid_task_is_retried(ray_local, reference, tmp_path):
    root = tmp_path / "demos"
    marker = tmp_path / "killed"
    recs = fill_quotas(_dies_after_first_seed, _quota(root),
                       Executor(backend="ray", max_retries=2, progress=False), seeds_per_task=2)
    assert marker.exists()
    assert any(r.get("stored_before") for r in recs[TASK])  # the killed task ran again and skipped its stored seeds
    assert sorted(r["seed"] for r in recs[TASK]) == SEEDS
    assert_same_stores(root, reference)
