"""Place heads side by side: fine-tuning runs of ``recipes/finetune_tabletop.py`` → one markdown row each.

    python benchmarks/place_heads.py runs/ft_expanded runs/ft_transport --demos runs/demos --threads 1

Per run directory (its ``results.json``, ``metrics.jsonl``, ``finetune_config.json`` and the evaluated
checkpoint): the test score with its 95 % bootstrap interval over episodes, the test success rate, the
score and success on the training scenes (the seeds of the demonstrations it was trained on, re-run
with the policy), the training loss at the last logged step and the mean over the last 50 steps, the
median milliseconds per action (policy on real test observations, batch 1, fp32 as in the evaluation
harness) and the median seconds per training step (forward + backward of the run's network on its
demonstrations at its batch size, bf16 autocast as configured). All runs are timed in one process, so
their times compare under the same machine load. ``--demos`` is the ``demos_root`` of the runs
(``<root>/<task>`` stores).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch


from lavaman_rl.data.demos import DemoStore
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.evaluate.tables import bootstrap_interval, task_names
from lavaman_rl.evaluate.tabletop import run_episode, split_episode_scores
from lavaman_rl.modules.heads.affordance import load_affordance
from lavaman_rl import keys
from lavaman_rl.core.metrics_log import read_metrics
from lavaman_rl.data.affordance_samples import AffordanceDemos
from lavaman_rl.train.affordance import affordance_loss
from lavaman_rl.threads import set_threads


def _bf16(cfg: dict) -> bool:
    """Whether a run's ``finetune_config.json`` trained under bf16 (``autocast``, the precision used;
    runs before it: ``amp``, then ``bf16``)."""
    if "autocast" in cfg:
        return cfg["autocast"] == "bf16"
    return cfg["amp"] != "fp32" if "amp" in cfg else bool(cfg.get("bf16", True))


def training_scenes(policy: AffordancePolicy, task: str, seeds: list[int], mode: str) -> tuple[float, float]:
    """Score and success rate of ``policy`` on the training seeds of ``task``."""
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task=task, split="train", mode=mode)
    rows = [run_episode(env, policy, s, task=task) for s in seeds]
    env.close()
    return 100.0 * sum(r["total_reward"] for r in rows) / len(rows), sum(r["success"] for r in rows) / len(rows)


def ms_per_action(policy: AffordancePolicy, task: str, mode: str, n: int) -> float:
    """Median ms of one policy call on the first observation of ``n`` test scenes, each instruction's
    text tokens cached by a first call (an episode repeats its instruction)."""
    from lavaman_rl.data.seeds import split_seeds
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task=task, split="test", mode=mode)
    obs = []
    for s in split_seeds("test", n):
        env.set_seed(s)
        obs.append(env.reset())
    env.close()
    ts = []
    for o in obs:
        policy(o.clone())  # caches the instruction's text tokens
        t0 = time.perf_counter()
        policy(o.clone())
        ts.append(time.perf_counter() - t0)
    return 1000 * statistics.median(ts)


def s_per_train_step(model, data: AffordanceDemos, cfg: dict, n: int = 5) -> float:
    """Median seconds of ``n`` forward + backward passes (after one warm-up) at the run's batch size."""
    gen = torch.Generator().manual_seed(0)
    model.train()
    ts = []
    for i in range(n + 1):
        td = data.batch(torch.randint(len(data), (cfg["batch_size"],), generator=gen).tolist())
        td.set(keys.AFFORD_PICK_PIX, td.get(keys.LABEL_PICK))
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=_bf16(cfg)):
            model(td)
        sum(affordance_loss(td)).backward()
        model.zero_grad(set_to_none=True)
        if i:
            ts.append(time.perf_counter() - t0)
    model.eval()
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run directories of recipes/finetune_tabletop.py")
    ap.add_argument("--demos", required=True, help="demos_root of the runs (<root>/<task> DemoStores)")
    ap.add_argument("--mode", default="seen")
    ap.add_argument("--latency-scenes", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    set_threads(args.threads)
    print("| place head | task | test score (95 % CI) | test success | train-scene score / success | "
          "final loss (last 50 steps) | ms/action | s/training step |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for run in map(Path, args.runs):
        res = json.loads((run / "results.json").read_text())
        cfg = json.loads((run / "finetune_config.json").read_text())
        head = cfg.get("place_head", "expanded")
        metrics = read_metrics(run)
        last = metrics[-1]
        tail = [m["loss"] for m in metrics if m["step"] > last["step"] - 50]
        policy = AffordancePolicy(load_affordance(run / "checkpoints" / res["checkpoint"]))
        for task in task_names(res):
            scores = split_episode_scores(run, task)
            lo, hi = bootstrap_interval(scores)
            store = DemoStore(Path(args.demos) / task)
            seeds = sorted(store.seeds())  # the recipe trains on every stored episode
            tr_score, tr_succ = training_scenes(policy, task, seeds, args.mode)
            ms = ms_per_action(policy, task, args.mode, args.latency_scenes)
            step_s = s_per_train_step(policy.model, AffordanceDemos([store]), cfg)
            print(f"| {head} | {task} | {res[task]['score']:.1f} [{lo:.1f}, {hi:.1f}] (n = {len(scores)}) | "
                  f"{res[task]['success_rate']:.2f} | {tr_score:.1f} / {tr_succ:.2f} (n = {len(seeds)}) | "
                  f"{last['loss']:.3f} at step {last['step']} ({statistics.mean(tail):.3f}) | {ms:.0f} | "
                  f"{step_s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
