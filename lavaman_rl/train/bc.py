"""Behaviour cloning on precomputed frozen features (R3M's protocol, paper Table 3b).

``train_bc(policy, data, cfg, evaluate=...)`` regresses ``"action"`` from the policy's inputs with an
MSE loss and Adam (lr 1e-3, batch 32; R3M samples each minibatch uniformly with replacement). Every
``cfg.eval_every`` steps it calls ``evaluate(policy, step) -> dict`` (e.g. success rate of rollouts)
and appends a JSON line to ``metrics_path``.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.core.device import resolve_device, to_device
from lavaman_rl.core.metrics_log import MetricsLog
from lavaman_rl.core.sampling import uniform_buffer

__all__ = ["BCConfig", "BestOnVal", "train_bc"]


@dataclass
class BCConfig:
    steps: int = 20_000
    batch_size: int = 32
    lr: float = 1e-3
    eval_every: int = 1_000
    log_every: int = 100
    seed: int = 0
    threads: int = 1  # torch threads for the optimisation steps (a tiny MLP: more threads only add overhead)
    device: str = "auto"  # optimisation steps on "auto" (CUDA when present) | "cpu" | "cuda[:i]"; rollouts on the CPU


def train_bc(policy: TensorDictModule, data: TensorDictBase, cfg: BCConfig,
             evaluate: Callable[[TensorDictModule, int], dict] | None = None,
             metrics_path: str | os.PathLike | None = None, desc: str = "bc") -> list[dict]:
    """Trains ``policy`` in place on ``data`` (batch ``[N]`` with the policy's in_keys and ``"action"``
    ``[N, A]``) on ``cfg.device``; returns the evaluation rows ``{"step", "loss", **evaluate(...)}``.
    ``evaluate`` and the caller get the policy back on the CPU."""
    if data.batch_dims != 1 or data.batch_size[0] < 1:
        raise ValueError(f"data: expected a TensorDict with batch size [N], N >= 1, got {list(data.batch_size)}")
    missing = [k for k in [*policy.in_keys, keys.ACTION] if k not in data.keys(include_nested=True)]
    if missing:
        raise KeyError(f"data: missing keys {missing} (has {list(data.keys(include_nested=True, leaves_only=True))})")
    if cfg.steps < 0 or cfg.batch_size < 1 or cfg.eval_every < 1:
        raise ValueError(f"cfg: expected steps >= 0, batch_size >= 1, eval_every >= 1, got {cfg}")
    metrics = MetricsLog(metrics_path, append=True) if metrics_path is not None else None  # one file, rows per run
    gen = torch.Generator().manual_seed(cfg.seed)
    device = resolve_device(cfg.device)
    policy.to(device)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    rows: list[dict] = []
    running = 0.0
    bar = tqdm(range(1, cfg.steps + 1), desc=desc, leave=False, mininterval=2.0)
    batches = uniform_buffer(data.select(*policy.in_keys, keys.ACTION), cfg.batch_size, gen)
    outer_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    policy.train()
    for step in bar:
        batch = to_device(batches.sample(), device)
        target = batch.get(keys.ACTION).float()
        pred = policy(batch.exclude(keys.ACTION)).get(keys.ACTION)
        loss = torch.nn.functional.mse_loss(pred, target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        running = 0.98 * running + 0.02 * loss.item() if step > 1 else loss.item()
        if step % cfg.log_every == 0:
            bar.set_postfix(loss=f"{running:.4f}")
        if step % cfg.eval_every == 0 or step == cfg.steps:
            row = {"step": step, "loss": running}
            if evaluate is not None:
                torch.set_num_threads(outer_threads)  # rollouts run the backbone
                policy.eval().to("cpu")  # the rollouts' observations are host tensors
                row.update(evaluate(policy, step))
                torch.set_num_threads(cfg.threads)
                policy.to(device).train()
            rows.append(row)
            if metrics is not None:
                metrics.log({"run": desc, **row})
    torch.set_num_threads(outer_threads)
    policy.eval().to("cpu")
    if metrics is not None:
        metrics.close()
    return rows


class BestOnVal:
    """``train_bc``'s ``evaluate`` for checkpoint selection on val episodes: ``run_val()`` returns an
    evaluation ``{"success", "outcomes", ...}``; the state of ``module`` at the best one (the latest on
    ties) is kept, ``restore()`` loads it back. ``step`` / ``success``: the chosen evaluation."""

    def __init__(self, module: torch.nn.Module, run_val: Callable[[], dict]):
        self.module, self.run_val = module, run_val
        self.success, self.step, self.state = -1.0, None, None

    def __call__(self, _policy, step: int) -> dict:
        res = self.run_val()
        if res["success"] >= self.success:  # the latest on ties
            self.success, self.step, self.state = res["success"], step, copy.deepcopy(self.module.state_dict())
        return {"success": res["success"], "outcomes": res["outcomes"]}

    def restore(self) -> None:
        if self.state is None:
            raise RuntimeError("BestOnVal.restore: no val evaluation has run")
        self.module.load_state_dict(self.state)
