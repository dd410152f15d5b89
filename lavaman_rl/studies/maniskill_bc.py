"""Behaviour cloning on ManiSkill3 tasks as committed per-cell records (``recipes/bc_maniskill.py``).

A cell (``BCCell``) is one method × demonstration budget × BC seed × task: the task's first ``n_demos``
motion-planned demonstrations (``ManiSkillEnv.demo``, under the study's controller), frozen features of
their frames (``LavaManTransform``; none for the state-only method), the MLP of
``lavaman_rl.modules.heads.mlp_policy`` (optionally on an observation history with action chunks)
trained by ``lavaman_rl.train.bc`` with the cell's seed; every ``bc.eval_every`` steps the policy runs
``n_val`` val episodes (scenes ``VAL_SEED + i``), the best one (the latest on ties) then runs ``n_test``
test episodes (``TEST_SEED + i``) once. Demonstration scenes are 0, 1, … (below 100,000), so the three
sets never meet, and every cell of a task sees the same val and test scenes: methods compare paired.

``run_cell`` writes ``<records>/<n>demos/<method>/<task>/seed<s>.json``: the cell, the backbone
weights' SHA-256, the settings, the demonstrations' seeds, every val evaluation, the chosen step, every
test episode, the machine and the wall times. ``summarise`` rebuilds the tables from the records
alone: per budget and method the success rate per task and on average with rliable's stratified
run-episode interval (BC seeds as runs), and the paired differences between methods.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.evaluate import results, study_stats
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies.replicates import read_record_as, weights_sha256

__all__ = ["VAL_SEED", "TEST_SEED", "METHODS", "BCCell", "cells", "demo_dir", "task_demos", "record_path",
           "read_record", "run_cell", "run_cell_with", "horizon", "state_index", "check_actions", "coded_dataset",
           "summarise", "results_table", "plot_success", "plot_curve"]

RECORD_VERSION = 1
VAL_SEED = 100_000  # val episode i: scene VAL_SEED + i (demonstrations use scenes from 0)
TEST_SEED = 200_000  # test episode i: scene TEST_SEED + i, read once per cell
METHODS = {"pretrained": "the backbone's weights", "random": "the same architecture randomly initialised",
           "state_only": "no image: the MLP on the state alone"}
ACTION_CODINGS = {"absolute": 0, "joint_delta": 7}  # coding -> leading state entries (arm qpos) added back
CAMERA = "base_camera"


@dataclass(frozen=True)
class BCCell:
    """One BC run of the study."""

    method: str  # pretrained | random | state_only
    init: str | None  # the backbone (a shipped name or a save_lavaman directory); None: state only
    task: str
    n_demos: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.n_demos}demos/{self.method}/{self.task}/seed{self.seed}"


def cells(methods: list[str], backbone: str, tasks: list[str], budgets: list[int], seeds: int) -> list[BCCell]:
    """Every method × budget × seed × task, seed-major (a partial study holds whole seeds first)."""
    from lavaman_rl.envs.maniskill import TASKS

    bad = [m for m in methods if m not in METHODS] + [t for t in tasks if t not in TASKS]
    if bad:
        raise ValueError(f"methods / tasks: unknown {bad}; methods are {sorted(METHODS)}, tasks {sorted(TASKS)}")
    return [BCCell(m, None if m == "state_only" else backbone, t, int(n), s)
            for s in range(int(seeds)) for n in budgets for m in methods for t in tasks]


def record_path(records: str | os.PathLike, cell: BCCell) -> Path:
    return Path(records) / f"{cell.name}.json"


def read_record(records: str | os.PathLike, cell: BCCell, settings: dict | None = None) -> dict | None:
    """The cell's record (None when absent), checked against the cell, its weights and the settings."""
    return read_checked(record_path(records, cell), cell, settings)


def read_checked(path: Path, cell: BCCell, settings: dict | None) -> dict | None:
    return read_record_as(path, cell, {"settings": settings})


# -- demonstrations ----------------------------------------------------------------------------------
def demo_dir(demo_root: str | os.PathLike, task: str, control_mode: str) -> Path:
    """A task's demonstrations under one controller: ``<root>/<task>`` for the planner's own
    ``pd_joint_pos``, ``<root>/<task>@<control_mode>`` for the replayed ones."""
    return Path(demo_root) / (task if control_mode == "pd_joint_pos" else f"{task}@{control_mode}")


def task_demos(root: Path, n: int, image_size, control_mode: str = "pd_joint_pos") -> list[tuple[TensorDict, dict]]:
    """The first ``n`` stored demos of a task by scene seed; their frames must be ``image_size`` and their
    actions of ``control_mode``."""
    from lavaman_rl.data.demos import DemoStore

    demos = sorted(DemoStore(Path(root) / "episodes"), key=lambda d: d[1]["seed"])[:n]
    for steps, meta in demos:
        if meta.get("control_mode", "pd_joint_pos") != control_mode:
            raise ValueError(f"demo {root} seed {meta['seed']}: recorded under {meta.get('control_mode', 'pd_joint_pos')}, "
                             f"the study's control_mode is {control_mode}")
        got = tuple(steps.get(keys.OBS_IMAGE).shape[-2:])
        if got != tuple(image_size):
            raise ValueError(f"demo {root} seed {meta['seed']}: frames are {got}, the config's image_size is "
                             f"{tuple(image_size)} (the evaluation env must render what the policy was trained on)")
    return demos


def check_actions(data: TensorDict, env) -> None:
    """The demos' actions must be actions the evaluation env accepts: same size, within its bounds."""
    spec = env.full_action_spec[keys.ACTION]
    a = data.get(keys.ACTION)
    if a.shape[-1:] != spec.shape:
        raise ValueError(f"demo actions have {a.shape[-1]} components, the env's {getattr(env, 'base_env', env).task} action "
                         f"spec {tuple(spec.shape)}: the demos were recorded with another control mode")
    low, high = spec.space.low, spec.space.high
    out = ((a < low - 1e-4) | (a > high + 1e-4)).any(dim=0)
    if out.any():
        raise ValueError(f"demo actions leave the env's bounds in components {out.nonzero().flatten().tolist()}")


def state_index(env, exclude) -> list[int]:
    """Indices of the state entries the MLP reads: every part of ``env.state_layout`` except ``exclude``."""
    layout = getattr(env, "base_env", env).state_layout
    unknown = sorted(set(exclude) - set(layout))
    if unknown:
        raise ValueError(f"state_exclude: {unknown} are not parts of the state (parts: {list(layout)})")
    return [i for part, (a, b) in layout.items() if part not in exclude for i in range(a, b)]


def coded_dataset(data: TensorDict, coding: str):
    """``(codec, data with "action" = codec.encode(...))``: ``absolute`` the demos' actions, standardised
    per component; ``joint_delta`` each arm-joint target minus the joint's position (the first 7 state
    entries, ManiSkill's qpos), standardised, the gripper as it is. Fitted on ``data``."""
    from lavaman_rl.modules.heads.mlp_policy import ActionCodec

    if coding not in ACTION_CODINGS:
        raise ValueError(f"action_coding: expected one of {sorted(ACTION_CODINGS)}, got {coding!r}")
    codec = ActionCodec(data.get(keys.ACTION).shape[-1], residual_dims=ACTION_CODINGS[coding])
    codec.fit(data.get(keys.ACTION), data.get(keys.OBS_STATE))
    return codec, data.clone(False).set(keys.ACTION, codec.encode(data.get(keys.ACTION), data.get(keys.OBS_STATE)))


# -- one cell ------------------------------------------------------------------------------------------
def check_settings(s: dict) -> None:
    h, k, x = int(s["obs_horizon"]), int(s["pred_horizon"]), int(s["act_horizon"])
    if h < 1 or k < 1 or not 1 <= x <= k:
        raise ValueError(f"obs_horizon, pred_horizon, act_horizon: expected >= 1 with act_horizon <= pred_horizon, "
                         f"got {h}, {k}, {x}")
    if s["action_coding"] not in ACTION_CODINGS:
        raise ValueError(f"action_coding: expected one of {sorted(ACTION_CODINGS)}, got {s['action_coding']!r}")
    if s["action_coding"] == "joint_delta" and s["control_mode"] != "pd_joint_pos":
        raise ValueError(f"action_coding=joint_delta codes pd_joint_pos targets; control_mode={s['control_mode']} "
                         f"acts in deltas already: use action_coding=absolute")


def _chunked(s: dict) -> bool:
    return int(s["obs_horizon"]) > 1 or int(s["pred_horizon"]) > 1


def env_transform(s: dict, features):
    """What the evaluation env appends: the frozen features (none for the state-only method) and, for a
    chunked policy, the observation history (``CatFrames``, as the samples were built) and TorchRL's
    ``InitTracker`` (the episode starts at which ``ActionQueue`` drops its queue)."""
    from torchrl.envs import Compose, InitTracker

    from lavaman_rl.data.bc_samples import history_keys, history_transform

    parts = [features] if features is not None else []
    if _chunked(s):
        parts += [history_transform(int(s["obs_horizon"]), *history_keys(features is not None)), InitTracker()]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else Compose(*parts)


def build_policy(data: TensorDict, s: dict, index: list[int]):
    """``(trained module, its samples, rollout policy)``: the MLP (on the history, predicting chunks when
    ``s`` asks for them) and the policy that writes env actions (codec, ``ActionQueue``)."""
    from lavaman_rl.data.bc_samples import with_action_chunks, with_history
    from lavaman_rl.modules.heads.mlp_policy import ActionQueue, make_chunk_policy, make_mlp_policy, with_action_codec

    codec, coded = coded_dataset(data, s["action_coding"])
    embed = data.get(keys.EMBEDDING).shape[-1] if keys.EMBEDDING in data.keys(include_nested=True) else 0
    action_dim = data.get(keys.ACTION).shape[-1]
    if not _chunked(s):
        mlp = make_mlp_policy(embed, state_dim=len(index), action_dim=action_dim, state_index=index)
        return mlp, coded, with_action_codec(mlp, codec)
    chunk = make_chunk_policy(embed, data.get(keys.OBS_STATE).shape[-1], action_dim, int(s["obs_horizon"]),
                              int(s["pred_horizon"]), state_index=index)
    coded = with_action_chunks(with_history(coded, int(s["obs_horizon"])), int(s["pred_horizon"]))
    coded = coded.exclude(keys.ACTION).rename_key_(keys.ACTION_CHUNK, keys.ACTION)  # flat chunks [N, K * A]
    return chunk[0], coded, ActionQueue(with_action_codec(chunk, codec), int(s["act_horizon"]))


def horizon(max_steps, task: str) -> int:
    """Steps per rollout of ``task``: one number for all tasks, or ``{task: steps, "default": steps}``."""
    if isinstance(max_steps, (int, float)):
        return int(max_steps)
    if task in max_steps:
        return int(max_steps[task])
    if "default" not in max_steps:
        raise KeyError(f"eval.max_steps: no entry for {task!r} and no 'default' (has {sorted(max_steps)})")
    return int(max_steps["default"])


def _backbone(cell: BCCell, random_init_seed: int):
    from lavaman_rl.modules import load_lavaman, random_like

    if cell.method == "state_only":
        return None
    model = load_lavaman(cell.init).eval()
    return random_like(model, int(random_init_seed)) if cell.method == "random" else model


def _image_size(s: dict, model):
    v = s["backbone_image_size"]
    if v == "model":
        return tuple(model.config.image_size)
    return None if v in (None, "native") else tuple(int(x) for x in v)


def run_cell(cell: BCCell, records: str, demos_root: str, settings: dict, threads: int = 1,
             rrd: str | None = None) -> dict:
    """Train, select on val and test one cell; write its record (module docstring). ``settings``: the
    study's ``{control_mode, action_coding, state_exclude, obs_horizon, pred_horizon, act_horizon, image_size,
    backbone_image_size, pool, random_init_seed, max_steps, n_val, n_test, bc}``; ``rrd``: a Rerun file for
    the first test episode. A cell with a record is not run again."""
    from lavaman_rl.core.precision import machine_info
    from lavaman_rl.data.bc_samples import bc_dataset
    from lavaman_rl.envs.maniskill import ManiSkillEnv
    from lavaman_rl.evaluate.rollouts import RolloutEvaluator
    from lavaman_rl.threads import set_threads
    from lavaman_rl.train.bc import BCConfig, BestOnVal, train_bc
    from lavaman_rl.transforms import LavaManTransform

    if (rec := read_record(records, cell, settings)) is not None:
        return rec
    s = settings
    check_settings(s)
    set_threads(int(threads))
    wall, t = {}, time.time()
    demos = task_demos(demo_dir(demos_root, cell.task, s["control_mode"]), cell.n_demos, s["image_size"], s["control_mode"])
    if len(demos) < cell.n_demos:
        raise RuntimeError(f"{cell.name}: {len(demos)} demonstrations of {cell.task} stored, the cell needs {cell.n_demos}")
    model = _backbone(cell, s["random_init_seed"])
    features = None if model is None else LavaManTransform(model, pool=s["pool"], image_size=_image_size(s, model))
    data = bc_dataset(demos, features)
    wall["features_s"] = time.time() - t
    steps = horizon(s["max_steps"], cell.task)
    ev = RolloutEvaluator(partial(ManiSkillEnv, cell.task, pixels=True, image_size=tuple(s["image_size"]),
                                  control_mode=s["control_mode"], max_steps=steps), env_transform(s, features),
                          max_steps=steps)
    try:
        check_actions(data, ev.env)
        index = state_index(ev.env, s["state_exclude"])
        torch.manual_seed(cell.seed)
        mlp, samples, policy = build_policy(data, s, index)
        cfg = replace(BCConfig(**s["bc"]), seed=int(s["bc"].get("seed", 0)) + cell.seed)
        best = BestOnVal(mlp, lambda: ev.evaluate(policy, int(s["n_val"]), seed=VAL_SEED))
        t = time.time()
        rows = train_bc(mlp, samples, cfg, evaluate=best, desc=cell.name)
        wall["train_val_s"] = time.time() - t
        best.restore()
        t = time.time()
        on_episode = None
        if rrd:
            on_episode = partial(_log_first, rrd, cell)
        test = ev.evaluate(policy, int(s["n_test"]), seed=TEST_SEED, on_episode=on_episode)
        wall["test_s"] = time.time() - t
    finally:
        ev.close()
    rec = {
        "version": RECORD_VERSION,
        "cell": asdict(cell),
        "init_sha256": weights_sha256(cell.init),
        "settings": s,
        "demos": {"seeds": [int(m["seed"]) for _, m in demos], "steps": int(data.batch_size[0])},
        "val": {"n_episodes": int(s["n_val"]), "success": {str(r["step"]): r["success"] for r in rows},
                "loss": {str(r["step"]): r["loss"] for r in rows}},
        "checkpoint": int(best.step),
        "test": {"success": test["success"], "episodes": [{"seed": TEST_SEED + i, "success": bool(o), "length": int(n)}
                                                          for i, (o, n) in enumerate(zip(test["outcomes"], test["lengths"]))]},
        "machine": {**machine_info(), "threads": int(threads), "precision": "fp32"},
        "wall_s": wall,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(rec, record_path(records, cell))
    return rec


def _log_first(rrd: str, cell: BCCell, i: int, td) -> None:
    """The cell's first test episode into its own Rerun file ``rrd/<cell>.rrd`` (camera, actions, success)."""
    if i:
        return
    from lavaman_rl.evaluate.kitchen import log_rollout
    from lavaman_rl.viz.blueprints import KitchenEpisode, kitchen_blueprint
    from lavaman_rl.viz.rerun_log import RerunLog

    path = Path(rrd) / f"{cell.name.replace('/', '__')}.rrd"
    log = RerunLog(path, app_id="lavaman_bc_maniskill")
    ep = f"{cell.method}/{cell.task}/seed{cell.seed}/ep0"
    try:
        log_rollout(log, td, ep, 0, (CAMERA,), f"{cell.method}, {cell.n_demos} demos, seed {cell.seed}")
        log.send(kitchen_blueprint([KitchenEpisode(cell.task, cell.method, ep, ep)], cameras=(CAMERA,)))
    finally:
        log.close()


def run_cell_with(cell: BCCell, kwargs: dict) -> dict:
    """``run_cell(cell, **kwargs)``: one task of a process pool."""
    return run_cell(cell, **kwargs)


# -- summaries -----------------------------------------------------------------------------------------
def summarise(recs: dict[BCCell, dict | None], tasks: list[str], pairs=(), reps: int = study_stats.REPS) -> dict:
    """``{"tasks", "budgets": {n: summary}}`` from the records, a summary per budget in the shape of
    :func:`lavaman_rl.evaluate.results.summarise` (rows = methods, runs = BC seeds, success × 100),
    with each ``(a, b)`` of ``pairs`` that both ran compared paired by seed and test scene."""
    out: dict = {"tasks": list(tasks), "budgets": {}}
    for n in sorted({c.n_demos for c in recs}):
        entries = [(c.method, c.seed, c.task, [100.0 * e["success"] for e in r["test"]["episodes"]])
                   for c, r in recs.items() if r is not None and c.n_demos == n]
        summary = results.summarise(results.collect(entries, tasks), tasks, pairs=pairs, reps=reps)
        if summary["rows"]:
            out["budgets"][str(n)] = summary
    return out


def results_table(res: dict, titles: dict[str, str] | None = None) -> str:
    """Markdown: per budget, a row per method (success % [95 % interval]) per task and on average, then
    each paired lift with P(improvement)."""
    lines = []
    for n, b in res["budgets"].items():
        eps = sorted({e for r in b["rows"].values() for e in r["n_episodes"]})
        lines += [f"### {n} demonstrations per task", "",
                  results.markdown(b, results.percent, titles, runs="seeds", average="average"),
                  f"success % [95 % stratified run-episode bootstrap interval, BC seeds as runs (rliable)]; "
                  f"{', '.join(map(str, eps))} test episodes per task, seed and method", ""]
    return "\n".join(lines)


def plot_curve(res: dict, path: str | os.PathLike, titles: dict[str, str] | None = None) -> None:
    """PNG: test success against demonstrations per task (log axis), one line per method with its 95 %
    interval, a panel per task and one for the average."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lavaman_rl.atomic import save_figure

    titles = titles or {}
    panels = [*res["tasks"], "average"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.0), squeeze=False)
    methods = list(dict.fromkeys(m for b in res["budgets"].values() for m in b["rows"]))
    for ax, p in zip(axes[0], panels):
        for m in methods:
            pts = [(int(n), b["rows"][m] if p == "average" else b["rows"][m]["per_task"][p])
                   for n, b in res["budgets"].items() if m in b["rows"]]
            if not pts:
                continue
            xs = [x for x, _ in pts]
            ys = np.array([v["mean"] for _, v in pts])
            lo = np.array([v["interval"][0] for _, v in pts])
            hi = np.array([v["interval"][1] for _, v in pts])
            ax.errorbar(xs, ys, yerr=[ys - lo, hi - ys], marker="o", capsize=3, label=m)
        ax.set_xscale("log")
        ax.set_title(titles.get(p, p), fontsize=9)
        ax.set_xlabel("demonstrations per task", fontsize=8)
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("test success (%)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, Path(path), dpi=100)


def plot_success(res: dict, path: str | os.PathLike, titles: dict[str, str] | None = None) -> None:
    """PNG: bars of success (%) per task and on average at the largest budget, one per method, with intervals."""
    n = max(res["budgets"], key=int)
    results.plot_bars(res["budgets"][n], path, "test success (%)", titles,
                      title=f"ManiSkill BC, {n} demonstrations per task (95 % run-episode intervals; dots: one seed each)")
