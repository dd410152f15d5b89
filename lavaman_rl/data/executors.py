"""Where generation work runs: local processes or a Ray cluster, behind one function.

A generator splits its seeds into tasks (``seed_chunks``); every task is a call ``fn(*args)`` of a
module-level function that writes its output into the shared output root itself (``DemoStore`` and
``PairWriter`` take several writers) and returns a small, JSON-like report. ``run_tasks`` runs the
tasks and returns their reports in task order:

- ``backend="local"``: ``workers`` spawned processes (``workers=1``: in this process);
- ``backend="ray"``: one Ray task each, on the cluster at ``address`` (``"auto"``: the cluster this
  node belongs to; ``None``: a Ray instance started here with ``workers`` CPUs).

Tasks whose process dies (segfault, OOM kill, lost node) are run again, at most ``max_retries``
times; so are tasks that raise ``OSError`` (I/O trouble on a shared output root). Other exceptions
are not retried. A retried task must not duplicate output: every generator's task skips the seeds
already in its store. When some tasks still fail, the others run to the end and one
``TaskFailures`` names the failed tasks; a rerun of the same command redoes only what is missing.

``fill_quotas`` drives generators that keep only successful episodes: it tries the first untried
seeds in rounds of at most as many seeds as successes are missing, so it never stores more than
asked and stores the same seeds whatever the backend, the number of workers or the task size.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Sequence

from tqdm import tqdm

__all__ = ["Executor", "TaskFailures", "run_tasks", "seed_chunks", "Quota", "fill_quotas", "import_ray"]

BACKENDS = ("local", "ray")
# environment variables handed to the workers of a Ray cluster (which do not inherit the driver's environment)
ENV_PREFIXES = ("LAVAMAN_", "MUJOCO_GL", "MS_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass
class Executor:
    """How to run generation tasks.

    Attributes:
        backend: ``"local"`` (processes on this machine) or ``"ray"``.
        workers: local processes; for a Ray instance started here, its CPU count.
        address: Ray cluster address (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``); None starts
            a local Ray instance (when none is running in this process already).
        max_retries: how often a task whose process died (or that raised ``OSError``) is run again.
        cpus_per_task: CPUs Ray reserves per task (a simulator rollout uses one core).
        progress: a tqdm bar over finished tasks.
    """

    backend: str = "local"
    workers: int = 1
    address: str | None = None
    max_retries: int = 3
    cpus_per_task: float = 1.0
    progress: bool = True

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"executor: expected one of {BACKENDS}, got {self.backend!r}")
        if int(self.workers) < 1:
            raise ValueError(f"workers: expected >= 1, got {self.workers}")
        if int(self.max_retries) < 0:
            raise ValueError(f"max_retries: expected >= 0, got {self.max_retries}")
        self.workers, self.max_retries = int(self.workers), int(self.max_retries)

    @classmethod
    def from_cfg(cls, cfg, workers: int | None = None) -> "Executor":
        """From a recipe config with ``executor`` (local | ray), ``workers`` and a ``ray`` group
        (``address``, ``max_retries``, ``cpus_per_task``) and optional ``progress``."""
        ray_cfg = cfg.get("ray") or {}
        return cls(backend=str(cfg.get("executor", "local")),
                   workers=int(workers if workers is not None else cfg.get("workers", 1)),
                   address=ray_cfg.get("address"), max_retries=int(ray_cfg.get("max_retries", 3)),
                   cpus_per_task=float(ray_cfg.get("cpus_per_task", 1.0)), progress=bool(cfg.get("progress", True)))


class TaskFailures(RuntimeError):
    """Some tasks failed after their retries; ``failures`` = ``[(task index, args, error text)]``."""

    def __init__(self, desc: str, failures: list[tuple[int, tuple, str]], n_tasks: int):
        self.failures = failures
        lines = [f"  task {i} {_short(args)}: {err}" for i, args, err in failures[:10]]
        more = f"\n  ... and {len(failures) - 10} more" if len(failures) > 10 else ""
        super().__init__(f"{desc}: {len(failures)} of {n_tasks} tasks failed (rerun to redo only these):\n"
                         + "\n".join(lines) + more)


def _short(args: tuple) -> str:
    text = repr(args)
    return text if len(text) <= 160 else text[:157] + "..."


def seed_chunks(seeds: Sequence[int], size: int) -> list[list[int]]:
    """``seeds`` split in order into lists of at most ``size`` (>= 1) seeds."""
    if int(size) < 1:
        raise ValueError(f"seeds_per_task: expected >= 1, got {size}")
    seeds = [int(s) for s in seeds]
    return [seeds[i:i + int(size)] for i in range(0, len(seeds), int(size))]


def import_ray():
    """``ray``, or an ImportError saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError("executor=ray needs the 'ray' package: pip install 'lavaman-rl[scale]' "
                          "(or pip install 'ray[default]')") from err
    return ray


def run_tasks(fn: Callable[..., Any], tasks: Sequence[tuple], executor: Executor | None = None,
              desc: str = "tasks", on_result: Callable[[int, Any], None] | None = None) -> list:
    """Run ``fn(*args)`` for every ``args`` in ``tasks``; returns the results in task order.

    ``fn`` must be a module-level function (pickled by reference into the workers) and its results
    small. ``on_result(i, result)`` is called in this process as each task finishes (in finishing
    order), e.g. to log attempts. Raises ``TaskFailures`` after all tasks ran when some failed."""
    ex = executor or Executor()
    tasks = [tuple(t) for t in tasks]
    if not tasks:
        return []
    if ex.backend == "ray":
        return _run_ray(fn, tasks, ex, desc, on_result)
    if ex.workers == 1 or len(tasks) == 1:
        return _run_inline(fn, tasks, ex, desc, on_result)
    return _run_pool(fn, tasks, ex, desc, on_result)


def _finish(results: dict, failures: list, tasks: list, desc: str, causes: list) -> list:
    """The results in task order, or ``TaskFailures`` chained to the first failure's exception."""
    if failures:
        raise TaskFailures(desc, sorted(failures), len(tasks)) from causes[0]
    return [results[i] for i in range(len(tasks))]


def _run_inline(fn, tasks, ex, desc, on_result) -> list:
    results, failures, causes = {}, [], []
    for i, args in enumerate(tqdm(tasks, desc=desc, disable=not ex.progress, dynamic_ncols=True)):
        for attempt in range(ex.max_retries + 1):
            try:
                results[i] = fn(*args)
                break
            except OSError as err:
                if attempt == ex.max_retries:
                    failures.append((i, args, f"{type(err).__name__}: {err}"))
                    causes.append(err)
            except Exception as err:
                failures.append((i, args, f"{type(err).__name__}: {err}"))
                causes.append(err)
                break
        if i in results and on_result is not None:
            on_result(i, results[i])
    return _finish(results, failures, tasks, desc, causes)


def _one_thread() -> None:
    """Worker start: one core per task, torch and BLAS alike (Ray does the same through ``OMP_NUM_THREADS``)."""
    from lavaman_rl.threads import set_threads

    set_threads(1)


def _run_pool(fn, tasks, ex, desc, on_result) -> list:
    """Spawned processes; a pool broken by a dead worker is rebuilt and its unfinished tasks resubmitted."""
    results, failures, causes = {}, [], []
    attempts = [0] * len(tasks)
    todo = list(range(len(tasks)))
    bar = tqdm(total=len(tasks), desc=desc, disable=not ex.progress, dynamic_ncols=True)
    try:
        while todo:
            retry = []
            with cf.ProcessPoolExecutor(min(ex.workers, len(todo)), mp_context=mp.get_context("spawn"),
                                        initializer=_one_thread) as pool:
                futures = {}
                for i in todo:
                    attempts[i] += 1
                    futures[pool.submit(fn, *tasks[i])] = i
                for fut in cf.as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except (cf.process.BrokenProcessPool, OSError) as err:
                        if attempts[i] <= ex.max_retries:
                            retry.append(i)
                        else:
                            failures.append((i, tasks[i], f"{type(err).__name__}: {err}"))
                            causes.append(err)
                        continue
                    except Exception as err:
                        failures.append((i, tasks[i], f"{type(err).__name__}: {err}"))
                        causes.append(err)
                        continue
                    bar.update(1)
                    if on_result is not None:
                        on_result(i, results[i])
            todo = sorted(retry)
    finally:
        bar.close()
    return _finish(results, failures, tasks, desc, causes)


def _last_line(err: BaseException) -> str:
    """``Type: last line of the message`` (a Ray error carries the remote traceback before it)."""
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[-1] if lines else ''}"


def _ray_env() -> dict:
    return {k: v for k, v in os.environ.items() if k.startswith(ENV_PREFIXES)}


def _run_ray(fn, tasks, ex, desc, on_result) -> list:
    ray = import_ray()
    started = False
    opts = dict(num_cpus=ex.cpus_per_task, max_retries=ex.max_retries, retry_exceptions=[OSError])
    if not ray.is_initialized():
        if ex.address is None:  # a local instance: its workers inherit this process's environment
            ray.init(num_cpus=ex.workers, include_dashboard=False)
        else:  # a cluster: its workers get the variables the simulators read from this process
            ray.init(address=ex.address, runtime_env={"env_vars": _ray_env()})
        started = True
    try:
        remote = ray.remote(**opts)(fn)
        refs = [remote.remote(*args) for args in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        results, failures, causes = {}, [], []
        pending = list(refs)
        with tqdm(total=len(refs), desc=desc, disable=not ex.progress, dynamic_ncols=True) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = index[ref]
                    try:
                        results[i] = ray.get(ref)
                    except Exception as err:  # RayTaskError, WorkerCrashedError, ... after the retries
                        failures.append((i, tasks[i], _last_line(err)))
                        causes.append(err)
                        continue
                    bar.update(1)
                    if on_result is not None:
                        on_result(i, results[i])
        return _finish(results, failures, tasks, desc, causes)
    finally:
        if started:
            ray.shutdown()


# ------------------------------------------------------------------------------------------------
# quotas of successful episodes
# ------------------------------------------------------------------------------------------------
@dataclass
class Quota:
    """One stream of seeds to fill: ``fn(*args, seeds)`` is called on chunks of ``seeds`` (untried,
    in order) until ``missing`` successes are stored or ``max_tries`` seeds were tried."""

    args: tuple
    seeds: Iterator[int] | Iterable[int]
    missing: int
    max_tries: int | None = None


def fill_quotas(fn: Callable[..., list[dict]], quotas: dict[Any, Quota], executor: Executor | None = None,
                seeds_per_task: int = 10, desc: str = "episodes",
                on_records: Callable[[Any, list[dict]], None] | None = None) -> dict[Any, list[dict]]:
    """Run ``fn(*quota.args, seeds) -> [{"seed", "saved", ...}, ...]`` (one record per seed, seeds
    already stored reported as saved) in rounds until every quota is met or out of tries.

    Each round gives a stream at most as many new seeds as it misses successes, so no stream ever
    stores more than asked, and the stored seeds are the first successful ones in seed order (the
    same as one process trying the seeds one by one). ``on_records(key, records)`` is called in this
    process as each task finishes. Returns ``{key: all records of this call, in seed order}``."""
    ex = executor or Executor()
    state = {k: {"it": iter(q.seeds), "missing": int(q.missing), "left": q.max_tries, "records": []}
             for k, q in quotas.items()}
    rnd = 0
    while True:
        tasks, keys_of = [], []
        for k, q in quotas.items():
            st = state[k]
            take = st["missing"] if st["left"] is None else min(st["missing"], st["left"])
            seeds = [s for _, s in zip(range(max(0, take)), st["it"])]
            if st["left"] is not None:
                st["left"] -= len(seeds)
            for chunk in seed_chunks(seeds, max(1, min(seeds_per_task, -(-len(seeds) // ex.workers)))):
                tasks.append((*q.args, chunk))
                keys_of.append(k)
        if not tasks:
            break
        rnd += 1

        def handle(i, recs, _keys=keys_of):
            if on_records is not None:
                on_records(_keys[i], recs)

        results = run_tasks(fn, tasks, ex, desc=f"{desc} (round {rnd})", on_result=handle)
        for k, recs in zip(keys_of, results):
            state[k]["records"].extend(recs)
            state[k]["missing"] -= sum(1 for r in recs if r.get("saved"))
    return {k: sorted(st["records"], key=lambda r: r["seed"]) for k, st in state.items()}
