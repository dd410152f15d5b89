"""Tabletop evaluation harness, CLIPort's protocol (paper Tables 1 and 2, "Evaluation details").

For each task, ``n_episodes`` episodes on the split's seeds (val for choosing a checkpoint, test for
the reported number), each running until the env reports done or the task's ``max_steps``; an
episode's total reward is its partial-credit score, the task score is the mean × 100 and the success
rate the fraction of episodes whose total reward exceeds 0.99. Every step, and each episode's final
observation and totals, can be streamed to Rerun (:class:`~lavaman_rl.viz.rerun_tabletop.TabletopRecorder`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.core.device import resolve_device
from lavaman_rl.data.seeds import split_seeds
from lavaman_rl.modules.heads.affordance import load_affordance
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.workspace import pixels_to_xyz
from lavaman_rl.evaluate.tables import bootstrap_interval, summarise, write_json
from lavaman_rl.instructions import plain_text

MAX_UNBUILDABLE = 20  # seeds beyond 2 n tried before an evaluation gives up

__all__ = ["split_seeds", "run_episode", "evaluate_policy", "select_checkpoint", "evaluate_checkpoint"]

def _make_env(task: str, split: str, mode: str | None):
    from lavaman_rl.envs.tabletop import TabletopEnv

    kwargs = {"task": task, "split": split}
    if mode is not None:
        kwargs["mode"] = mode
    return TabletopEnv(**kwargs)


def run_episode(env, policy: AffordancePolicy, seed: int, recorder=None, method: str = "policy",
                task: str = "", max_steps: int | None = None) -> dict:
    """Roll out one episode from ``seed`` with ``env.rollout`` (until done, at most the scene's own step
    limit ``env.max_steps``); returns ``{seed, total_reward, success, steps}``, success being the env's
    own (``("next", "success")`` of the last step, which terminates the episode). With a ``recorder``,
    every step of the rollout and then the final observation (``next`` of the last step) with the totals."""
    env.set_seed(seed)
    first = env.reset()
    td = env.rollout(max_steps=max_steps or env.max_steps, policy=policy, auto_reset=False, tensordict=first,
                     break_when_any_done=True)
    rewards = td.get(("next", keys.REWARD)).reshape(-1).tolist()
    success = bool(td.get(("next", keys.SUCCESS))[-1].item())
    if recorder is not None:
        _record(recorder, policy, td, method, task, seed)
    return {"seed": seed, "total_reward": float(sum(rewards)), "success": success, "steps": len(rewards)}


def _record(recorder, policy: AffordancePolicy, td: TensorDictBase, method: str, task: str, seed: int) -> None:
    """Every step of a rollout ``td [T]`` (observation, affordance maps, actions, predicted goal, reward,
    success so far), then the final observation with the episode totals."""
    recorder.start_episode(method, task, seed, plain_text(td[0].get(keys.INSTRUCTION)))
    total = 0.0
    for t in range(td.batch_size[0]):
        step = td[t]
        nxt = step.get("next")
        reward = float(nxt.get(keys.REWARD).reshape(-1)[0])
        total += reward
        height = step.get(keys.OBS_HEIGHT)
        pick_pix, place_pix = step.get(keys.AFFORD_PICK_PIX), step.get(keys.AFFORD_PLACE_PIX)
        pick_xyz = pixels_to_xyz(pick_pix[None], height[None])[0].float().tolist()
        place_xyz = pixels_to_xyz(place_pix[None], height[None])[0].float().tolist()
        goal = step.get(keys.GOAL_PRED, None)
        goal_u8 = policy.model.backbone.head.to_uint8(goal[None])[0] if goal is not None else None
        pick, place = step.get(keys.AFFORD_PICK).float(), step.get(keys.AFFORD_PLACE).float()
        pick_prob = torch.softmax(pick.reshape(-1), 0).reshape(pick.shape)
        place_prob = torch.softmax(place.reshape(-1), 0).reshape(place.shape)
        stride = height.shape[-2] // pick.shape[-2]  # maps of a map_stride > 1 head: one cell per stride² pixels
        if stride > 1:
            pick_prob = pick_prob.repeat_interleave(stride, -2).repeat_interleave(stride, -1)
            place_prob = place_prob.repeat_interleave(stride, -2).repeat_interleave(stride, -1)
        recorder.log_step(
            step.get(keys.OBS_IMAGE), height, plain_text(step.get(keys.INSTRUCTION)), pick_prob, place_prob,
            tuple(pick_pix.tolist()), tuple(place_pix.tolist()), pick_xyz, place_xyz, reward,
            bool(nxt.get(keys.SUCCESS).item()), goal_pred=goal_u8, pixel_to_world=_grid_xyz,
        )
    last = td[-1].get("next")
    recorder.end_episode(total, bool(last.get(keys.SUCCESS).item()), last.get(keys.OBS_IMAGE),
                         last.get(keys.OBS_HEIGHT, None), _grid_xyz)


def _grid_xyz(rows: torch.Tensor, cols: torch.Tensor, height: torch.Tensor):
    """World points of pixel lists through one height map ``[H, W]`` → numpy ``[K, 3]``."""
    return pixels_to_xyz(torch.stack([rows, cols], -1), height.expand(len(rows), 1, *height.shape)).float().numpy()


def evaluate_policy(policy: AffordancePolicy, tasks: list[str], split: str = "test", n_episodes: int = 100,
                    mode: str | None = None, recorder=None, method: str = "policy", progress: bool = True,
                    episodes_path: str | os.PathLike | None = None, seeds: list[int] | None = None,
                    device: str = "auto") -> dict:
    """Evaluate on ``n_episodes`` seeds of ``split`` per task → results dict (see ``tables.summarise``),
    with ``seconds`` and ``score_interval`` (95 % bootstrap interval of the score over the episodes,
    ``tables.bootstrap_interval``) per task; per-episode rows are appended to ``episodes_path`` (JSON
    lines) if given. The episodes are the split's first ``n_episodes`` seeds (in CLIPort's order) whose
    scene builds: a seed whose random layout leaves no free pose for an object (``SceneBuildError``,
    e.g. 4 of the first 50 val seeds of packing-boxes-pairs) is skipped for the next one and listed
    under ``unbuildable_seeds``. ``seeds`` replaces the split's seeds (e.g. the seeds of the training
    demonstrations, to score a policy on its own training scenes). ``device``: where the policy's
    network runs (``lavaman_rl.core.device.resolve_device``; the environments stay on the CPU)."""
    from lavaman_rl.envs.tabletop import SceneBuildError

    if getattr(policy, "model", None) is not None:  # a network-free policy (e.g. a scripted one) stays as it is
        policy.model.to(resolve_device(device))
    rewards, successes, seconds, unbuildable = {}, {}, {}, {}
    for task in tasks:
        env = _make_env(task, split, mode)
        t0 = time.time()
        rows, unbuildable[task] = [], []
        bar = tqdm(total=n_episodes, desc=f"eval {method} {task} [{split}]", disable=not progress, dynamic_ncols=True)
        for seed in (seeds if seeds is not None else split_seeds(split, 2 * n_episodes + MAX_UNBUILDABLE)):
            if len(rows) == n_episodes:
                break
            try:
                rows.append(run_episode(env, policy, seed, recorder, method, task))
            except SceneBuildError:
                unbuildable[task].append(seed)
                continue
            bar.update()
        bar.close()
        env.close()
        if len(rows) < n_episodes:
            raise RuntimeError(f"task {task!r} [{split}]: only {len(rows)} of the first {len(rows) + len(unbuildable[task])} "
                               f"seeds build a scene; {n_episodes} episodes were asked for")
        seconds[task] = time.time() - t0
        rewards[task] = [r["total_reward"] for r in rows]
        successes[task] = [r["success"] for r in rows]
        if episodes_path is not None:
            with open(episodes_path, "a") as f:
                for r in rows:
                    f.write(json.dumps({"method": method, "task": task, "split": split, **r}) + "\n")
    res = summarise(rewards, successes)
    for task in tasks:
        res[task]["seconds"] = seconds[task]
        res[task]["score_interval"] = list(bootstrap_interval([100.0 * r for r in rewards[task]]))
        if unbuildable[task]:
            res[task]["unbuildable_seeds"] = unbuildable[task]
    return res


def evaluate_checkpoint(ckpt: str | os.PathLike, tasks: list[str], split: str, n_episodes: int, **kw) -> dict:
    """Load an affordance checkpoint (``save_affordance`` directory) and evaluate it."""
    return evaluate_policy(AffordancePolicy(load_affordance(ckpt)), tasks, split, n_episodes, **kw)


def select_checkpoint(ckpts: list[str | os.PathLike], tasks: list[str], n_val: int, method: str = "policy",
                      progress: bool = True, **kw) -> tuple[Path, dict]:
    """CLIPort's protocol: evaluate every checkpoint on ``n_val`` val seeds per task, return the one with
    the best average score (the latest on ties) and ``{checkpoint name: val results}``."""
    if not ckpts:
        raise ValueError("ckpts: no checkpoints to choose from")
    val: dict = {}
    best, best_score = None, -1.0
    for c in ckpts:
        c = Path(c)
        res = evaluate_checkpoint(c, tasks, "val", n_val, method=f"{method}:{c.name}", progress=progress, **kw)
        val[c.name] = res
        if res["average"]["score"] >= best_score:
            best, best_score = c, res["average"]["score"]
    return best, val


def split_episode_scores(run_dir: str | os.PathLike, task: str, split: str = "test") -> list[float]:
    """Episode totals × 100 of ``task`` on ``split`` from ``run_dir/episodes.jsonl`` (written by
    ``finetune_and_evaluate``), in episode order."""
    path = Path(run_dir) / "episodes.jsonl"
    rows = [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
    return [100.0 * r["total_reward"] for r in rows if r["task"] == task and r["split"] == split]


def load_results(path: str | os.PathLike) -> dict:
    return json.loads(Path(path).read_text())


__all__ += ["load_results", "split_episode_scores"]
