"""Success rate of a policy in a TorchRL env, with a 95 % bootstrap interval over episodes.

``RolloutEvaluator(make_env, transform, max_steps)`` holds ``TransformedEnv(make_env(), transform)`` (e.g.
a ``ManiSkillEnv`` and a :class:`~lavaman_rl.transforms.LavaManTransform`) and runs
``evaluate(policy, episodes, seed)``: episode ``i`` is seeded with ``seed + i`` (``env.set_seed``, then
the rollout's reset builds that scene) and runs until the env says ``done`` or for ``max_steps`` steps
(``env.rollout(..., break_when_any_done=True)``). An episode succeeds when any of its steps has
``("next", "success")`` true. With ``clip_actions`` the policy's actions are clamped to the env's
action bounds (a behaviour-cloning MLP is unbounded).

:func:`success_summary` turns the 0/1 outcomes of one task into ``{"success": %, "interval": [lo, hi],
"episodes": n, "outcomes": [...]}`` (percentile bootstrap of the mean, episodes resampled,
:func:`lavaman_rl.evaluate.tables.bootstrap_interval`); :func:`summarise_tasks` adds the average over
tasks with its interval (episodes resampled within each task) and :func:`success_lift` the difference
of two methods' averages with the interval of the difference.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.envs import EnvBase, TransformedEnv

from lavaman_rl import keys
from lavaman_rl.evaluate.tables import average_interval, bootstrap_interval, lift

__all__ = ["RolloutEvaluator", "success_summary", "summarise_tasks", "success_lift"]


def _check_outcomes(outcomes, name: str = "outcomes") -> list[int]:
    """0/1 (bools, ints or one-element tensors) per episode → ``[0/1, ...]``; errors name ``name``."""
    vals = list(outcomes)
    if not vals:
        raise ValueError(f"{name}: expected at least one episode outcome, got none")
    bad = [o for o in vals if float(o) not in (0.0, 1.0)]
    if bad:
        raise ValueError(f"{name}: expected 0/1 (or bool) per episode, got {bad[:5]}")
    return [int(float(o)) for o in vals]


def success_summary(outcomes, level: float = 0.95) -> dict:
    """0/1 outcomes of one task's episodes → ``{"success": % , "interval": [lo, hi] (%), "episodes": n,
    "outcomes": [0/1, ...]}``."""
    vals = _check_outcomes(outcomes)
    lo, hi = bootstrap_interval([100.0 * v for v in vals], level=level)
    return {"success": 100.0 * sum(vals) / len(vals), "interval": [lo, hi], "episodes": len(vals), "outcomes": vals}


def summarise_tasks(outcomes_by_task: dict[str, list]) -> dict:
    """``{task: [0/1 per episode]}`` → ``{task: success_summary, "average": {"success", "interval",
    "n_tasks"}}``: the average is the mean of the tasks' success rates, its interval a bootstrap with
    the episodes resampled within their task."""
    if not outcomes_by_task:
        raise ValueError("outcomes_by_task: expected at least one task")
    out = {t: success_summary(_check_outcomes(o, f"outcomes of {t!r}")) for t, o in outcomes_by_task.items()}
    groups = [[100.0 * v for v in out[t]["outcomes"]] for t in outcomes_by_task]
    out["average"] = {"success": sum(out[t]["success"] for t in outcomes_by_task) / len(outcomes_by_task),
                      "interval": list(average_interval(groups)), "n_tasks": len(outcomes_by_task)}
    return out


def success_lift(a: dict[str, list], b: dict[str, list]) -> dict:
    """Average success (%) of method ``a`` minus method ``b`` over the tasks both have (``{task: [0/1]}``
    each): ``{"delta", "delta_interval", "tasks"}``, the interval of the difference by bootstrap."""
    tasks = [t for t in a if t in b]
    if not tasks:
        raise ValueError(f"success_lift: the two methods share no task ({sorted(a)} vs {sorted(b)})")
    pct = lambda o, t: [100.0 * v for v in _check_outcomes(o[t], f"outcomes of {t!r}")]  # noqa: E731
    return {**lift([pct(a, t) for t in tasks], [pct(b, t) for t in tasks]), "tasks": tasks}


class _Clamp(nn.Module):
    """``action [*B, A]`` → clamped to ``[low, high]`` (``[A]`` each)."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        self.register_buffer("low", low.float().clone())
        self.register_buffer("high", high.float().clone())

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(action, self.high), self.low)


class RolloutEvaluator:
    """Seeded evaluation episodes of a policy on ``TransformedEnv(make_env(), transform)``.

    Args:
        make_env: builds the base env (a TorchRL ``EnvBase`` with a ``("next", "success")`` entry and
            the seeding rule "after ``set_seed(s)`` the next reset builds scene ``s``").
        transform: appended to the env (e.g. a ``LavaManTransform``); None: the base env as it is.
        max_steps: steps per episode at most (the env may end an episode earlier).
        clip_actions: clamp the policy's ``"action"`` to the env's bounded action spec.
    """

    def __init__(self, make_env: Callable[[], EnvBase], transform=None, max_steps: int = 100,
                 clip_actions: bool = True):
        if int(max_steps) < 1:
            raise ValueError(f"max_steps: expected >= 1, got {max_steps}")
        base = make_env()
        self.env = TransformedEnv(base, transform) if transform is not None else base
        self.max_steps = int(max_steps)
        spec = self.env.full_action_spec[keys.ACTION]
        self._clamp = None
        if clip_actions and isinstance(spec, Bounded):
            self._clamp = TensorDictModule(_Clamp(spec.space.low, spec.space.high), in_keys=[keys.ACTION],
                                           out_keys=[keys.ACTION])

    def _actor(self, policy: TensorDictModule):
        return policy if self._clamp is None else TensorDictSequential(policy, self._clamp)

    @torch.no_grad()
    def episode(self, policy: TensorDictModule, seed: int):
        """One episode on scene ``seed``: ``(success, rollout td [T])``."""
        self.env.set_seed(int(seed))
        td = self.env.rollout(self.max_steps, self._actor(policy), break_when_any_done=True, auto_reset=True)
        return bool(td.get(("next", keys.SUCCESS)).any()), td

    def evaluate(self, policy: TensorDictModule, episodes: int, seed: int = 0,
                 on_episode: Callable[[int, object], None] | None = None, progress=None) -> dict:
        """:func:`success_summary` of ``episodes`` episodes on scenes ``seed, seed + 1, ...`` plus
        ``"lengths"`` (steps per episode); ``on_episode(i, td)`` sees every rollout; ``progress`` (e.g.
        a tqdm bar) is advanced once per episode."""
        if int(episodes) < 1:
            raise ValueError(f"episodes: expected >= 1, got {episodes}")
        was_training = policy.training
        policy.eval()
        outcomes, lengths = [], []
        try:
            for i in range(int(episodes)):
                ok, td = self.episode(policy, seed + i)
                outcomes.append(int(ok))
                lengths.append(int(td.batch_size[0]))
                if on_episode is not None:
                    on_episode(i, td)
                if progress is not None:
                    progress.update(1)
        finally:
            policy.train(was_training)
        return {**success_summary(outcomes), "lengths": lengths}

    def close(self) -> None:
        if not self.env.is_closed:
            self.env.close()
