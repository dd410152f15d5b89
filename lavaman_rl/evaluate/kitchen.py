"""Franka Kitchen evaluation rollouts with TorchRL (R3M protocol, paper Table 3b).

``KitchenEvaluator(model, task, view)`` holds a ``TransformedEnv(KitchenEnv, LavaManTransform)`` and
runs ``evaluate(policy, episodes, seed)``: episode ``i`` is seeded with ``seed + i`` and runs until
success or the task's horizon (``env.rollout(..., break_when_any_done=True)``); the result is the
success rate in percent. Recorded episodes render the other camera as well and are logged to a
:class:`~lavaman_rl.viz.rerun_log.RerunLog` (:func:`log_rollout`: both cameras, the 9 action components,
success, the instruction) under ``<log_prefix>/ep<k>``, on the timelines ``step`` (the step within the
episode, so that episodes line up) and ``trial`` (the recording's episode count);
``recipes/bc_franka_kitchen.py`` names them ``<backbone>/<task>/seed<s>/ep<k>`` and lays them out with
:func:`~lavaman_rl.viz.blueprints.kitchen_blueprint`.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv

from lavaman_rl import keys
from lavaman_rl.atomic import save_figure
from lavaman_rl.envs.kitchen import VIEWS, KitchenEnv, image_key
from lavaman_rl.evaluate.rollouts import success_lift, summarise_tasks
from lavaman_rl.evaluate.tables import format_score
from lavaman_rl.transforms import LavaManTransform

__all__ = ["KitchenEvaluator", "PAPER_TABLE_3B", "TABLE_COLUMNS", "backbone_lift", "episode_groups", "kitchen_table",
           "log_rollout", "plot_success", "summarise_runs"]


def log_rollout(log, td, path: str, trial: int, views: tuple[str, ...], name: str | None = None) -> None:
    """Logs a rollout ``td`` ``[T]`` under ``path`` at ``trial``: per step ``t`` (timeline ``step``) the
    images ``{path}/<view>``, the actions ``{path}/action/<j>`` and ``{path}/success``; at step 0 the
    instruction ``{path}/instruction``. ``name`` labels the success series (default ``path``)."""
    import rerun as rr

    from lavaman_rl.viz.blueprints import TRIAL

    log.time(TRIAL, trial)
    log.step(0)
    log.text(f"{path}/instruction", td.get(keys.INSTRUCTION))  # plain text of the rollout's NonTensorData
    log.static(f"{path}/success", rr.SeriesLines(names=name or path))
    actions = td.get(keys.ACTION)
    for j in range(actions.shape[-1]):
        log.static(f"{path}/action/{j}", rr.SeriesLines(names=f"action {j}"))
    for t in range(td.batch_size[0]):
        log.step(t)
        for v in views:
            log.image(f"{path}/{v}", td.get(image_key(v, views))[t])
        for j, a in enumerate(actions[t].tolist()):
            log.scalar(f"{path}/action/{j}", a)
        log.scalar(f"{path}/success", float(td.get(("next", keys.SUCCESS))[t].item()))


class KitchenEvaluator:
    """Rollouts of a frozen-feature policy on one (task, view).

    Args:
        model: the ``LavaMan`` backbone (frozen features via :class:`LavaManTransform`).
        task, view: a ``KitchenEnv`` task and camera.
        pool: the transform's pooling; horizon: override of the task horizon.
        env_kwargs: extra ``KitchenEnv`` arguments.
    """

    def __init__(self, model, task: str, view: str, pool: str = "mean", horizon: int | None = None,
                 **env_kwargs):
        self.model, self.task, self.view, self.pool = model, task, view, pool
        self.horizon, self.env_kwargs = horizon, env_kwargs
        self.env = self._make((view,))
        self._rec_env = None

    def _make(self, views) -> TransformedEnv:
        base = KitchenEnv(self.task, views=views, horizon=self.horizon, **self.env_kwargs)
        return TransformedEnv(base, LavaManTransform(self.model, in_keys=[keys.OBS_IMAGE], pool=self.pool))

    @torch.no_grad()
    def episode(self, policy: TensorDictModule, seed: int, record: bool = False):
        """One episode; returns ``(success, rollout td)``. ``record`` renders both views."""
        if record and self._rec_env is None:
            other = tuple(v for v in VIEWS if v != self.view)
            self._rec_env = self._make((self.view, *other))
        env = self._rec_env if record else self.env
        env.set_seed(int(seed))
        td = env.rollout(env.base_env.horizon, policy, break_when_any_done=True, auto_reset=True)
        return bool(td.get(("next", keys.SUCCESS)).any()), td

    def evaluate(self, policy: TensorDictModule, episodes: int, seed: int = 0, log=None,
                 log_prefix: str = "eval", trial: int = 0, record: int = 0, first_episode: int = 0,
                 log_name: str | None = None) -> dict:
        """Success rate (%) over ``episodes``; the first ``record`` episodes go to ``log`` as
        ``{log_prefix}/ep<first_episode + i>`` at trials ``trial, trial + 1, ...``, their success series
        named ``"{log_name}, ep<k>"``. Returns ``{success, episodes, outcomes: [0/1 per episode], trial:
        the next trial, recorded: [(path, name)]}``."""
        was_training = policy.training
        policy.eval()
        succ, recorded = [], []
        for i in range(episodes):
            rec = log is not None and i < record
            ok, td = self.episode(policy, seed + i, record=rec)
            succ.append(ok)
            if rec:
                k = first_episode + i
                path = f"{log_prefix}/ep{k}"
                name = f"{log_name}, ep{k}" if log_name else path
                log_rollout(log, td, path, trial, self._rec_env.base_env.views, name)
                recorded.append((path, name))
                trial += 1
        policy.train(was_training)
        return {"success": 100.0 * sum(succ) / max(1, len(succ)), "episodes": len(succ),
                "outcomes": [int(bool(x)) for x in succ], "trial": trial, "recorded": recorded}

    def close(self) -> None:
        for env in (self.env, self._rec_env):
            if env is not None and not env.is_closed:
                env.close()


# -- tables -----------------------------------------------------------------------------------------
TABLE_COLUMNS = {  # paper Table 3(b) order and names
    "turn_knob": "Turn knob", "open_door": "Open door", "flip_switch": "Flip switch",
    "open_microwave": "Open microwave", "slide_door": "Slide door",
}
PAPER_TABLE_3B = {  # LaVA-Man (ViT-B/16, paper Table 3b), success %, max over evaluations
    "turn_knob": 90.0, "open_door": 50.7, "flip_switch": 94.0, "open_microwave": 61.3, "slide_door": 100.0,
    "average": 79.2,
}


def summarise_runs(runs: list[dict]) -> dict:
    """Runs ``{"backbone", "task", "view", "seed", "evals": [{"step", "success", "outcomes"?}, ...]}`` →
    ``{backbone: {"max": {task: %, "average": %}, "final": {...}, "n_runs": {task: n}}}``: per task the
    mean over views × seeds of the best evaluation (R3M's report) and of the last one.

    When the evaluations carry per-episode ``outcomes``, each backbone also gets ``final_interval``
    (``{task: [lo, hi], "average": [lo, hi]}``, 95 % bootstrap over the final evaluation's episodes of
    all views × seeds, resampled within task) and ``n_episodes`` (``{task: n}``); ``max`` has no
    interval (a maximum over evaluations is biased upwards)."""
    out: dict = {}
    for r in runs:
        if not r["evals"]:
            raise ValueError(f"run {r['backbone']}/{r['task']}/{r['view']}/{r['seed']} has no evaluations")
        b = out.setdefault(r["backbone"], {"max": {}, "final": {}, "n_runs": {}})
        s = [e["success"] for e in r["evals"]]
        b["max"].setdefault(r["task"], []).append(max(s))
        b["final"].setdefault(r["task"], []).append(s[-1])
    for name, b in out.items():
        for kind in ("max", "final"):
            per = {t: sum(v) / len(v) for t, v in b[kind].items()}
            b["n_runs"] = {t: len(v) for t, v in b[kind].items()}
            per["average"] = sum(per.values()) / len(per)
            b[kind] = per
        if all("outcomes" in r["evals"][-1] for r in runs if r["backbone"] == name):
            per_task = summarise_tasks(episode_groups(runs, name))
            b["final_interval"] = {t: v["interval"] for t, v in per_task.items()}
            b["n_episodes"] = {t: v["episodes"] for t, v in per_task.items() if t != "average"}
    return out


def episode_groups(runs: list[dict], backbone: str) -> dict[str, list[int]]:
    """``{task: [0/1 success of every episode of the final evaluation, all views × seeds]}`` of one backbone."""
    groups: dict[str, list[int]] = {}
    for r in runs:
        if r["backbone"] == backbone:
            outcomes = r["evals"][-1].get("outcomes")
            if outcomes is None:
                raise ValueError(f"run {backbone}/{r['task']}/{r['view']}/{r['seed']}: its final evaluation has no "
                                 "per-episode outcomes (rerun it)")
            groups.setdefault(r["task"], []).extend(outcomes)
    return groups


def backbone_lift(runs: list[dict], a: str, b: str) -> dict:
    """Final-evaluation lift of backbone ``a`` over ``b`` on the tasks both ran: ``{delta, delta_interval,
    per_task: {task: {delta, delta_interval}}}`` (95 % bootstrap of the difference, episodes resampled
    within task)."""
    ga, gb = episode_groups(runs, a), episode_groups(runs, b)
    res = success_lift(ga, gb)
    res["per_task"] = {}
    for t in res.pop("tasks"):
        one = success_lift({t: ga[t]}, {t: gb[t]})
        res["per_task"][t] = {"delta": one["delta"], "delta_interval": one["delta_interval"]}
    return res


def kitchen_table(summary: dict, paper: bool = True) -> str:
    """Markdown table in the layout of paper Table 3(b): one row per backbone × (max, final)."""
    tasks = [t for t in TABLE_COLUMNS if any(t in b["max"] for b in summary.values())]
    head = ["Method", *[TABLE_COLUMNS[t] for t in tasks], "Average"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    if paper:
        cells = [f"{PAPER_TABLE_3B[t]:.1f}" for t in tasks]
        avg = sum(PAPER_TABLE_3B[t] for t in tasks) / len(tasks)  # over the tasks shown (5 tasks: 79.2)
        lines.append("| LaVA-Man B/16, paper (max) | " + " | ".join(cells) + f" | {avg:.1f} |")
    for name, b in summary.items():
        for kind in ("max", "final"):
            iv = b.get("final_interval", {}) if kind == "final" else {}
            cells = [format_score(b[kind][t], iv.get(t)) if t in b[kind] else "-" for t in [*tasks, "average"]]
            lines.append(f"| {name} ({kind}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_success(runs: list[dict], png) -> None:
    """PNG of success (%) over BC steps: one panel per task, one line per backbone (mean over views × seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TABLE_COLUMNS if any(r["task"] == t for r in runs)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.2 * len(tasks), 2.8), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for b in sorted({r["backbone"] for r in runs}):
            rs = [r for r in runs if r["task"] == task and r["backbone"] == b]
            steps = sorted({e["step"] for r in rs for e in r["evals"]})
            mean = [sum(e["success"] for r in rs for e in r["evals"] if e["step"] == s)
                    / max(1, sum(1 for r in rs for e in r["evals"] if e["step"] == s)) for s in steps]
            ax.plot(steps, mean, marker="o", label=b)
        ax.set_title(TABLE_COLUMNS[task])
        ax.set_xlabel("BC step")
        ax.set_ylim(-5, 105)
    axes[0][0].set_ylabel("success (%)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, png, dpi=100)
