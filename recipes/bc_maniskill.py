"""ManiSkill3 behaviour cloning on frozen LaVA-Man features: PickCube, StackCube and PushCube from
motion-planned demonstrations.

    python recipes/bc_maniskill.py                                    # 10 demos per task, 1 BC seed, 20 rollouts
    python recipes/bc_maniskill.py backbone_ckpt=runs/pretrain/model  # another backbone (save_lavaman directory)

Steps (each reused when ``out`` already holds it):

1. demonstrations: ManiSkill's motion-planning solution of each task (:meth:`ManiSkillEnv.plan_demo`,
   ``pd_joint_pos``) on scenes ``demos.seed0, demos.seed0 + 1, ...`` until ``demos.per_task`` succeed, in a
   ``DemoStore`` per task (``<root>/<task>/episodes``, the layout of ``recipes/generate_maniskill_demos.py``;
   ``<root>/<task>/attempts.jsonl`` lists the scenes tried, so a rerun plans no scene twice);
2. backbones: ``backbone_ckpt`` (shipped weights by name, default ``tiny-tabletop``, or a ``save_lavaman``
   directory) and the same architecture randomly initialised;
3. per backbone × task × BC seed: frozen features of every demo frame (``LavaManTransform``, frames
   resized to ``backbone_image_size``), the BatchNorm → 256 → 256 → 8 MLP on embedding ⊕ state without
   the ``state_exclude`` parts (``make_mlp_policy``) regressing the demo's actions in the ``action``
   coding (MSE, Adam, ``train_bc``), then rollouts on the
   evaluation scenes ``eval.seed0, ...`` (disjoint from the demo scenes) through
   :class:`~lavaman_rl.evaluate.rollouts.RolloutEvaluator`: success rate with a 95 % bootstrap interval;
4. ``results.json`` (runs, per-task and average success with intervals, the pretrained − random lift),
   ``table.md``, ``success.png``, ``rollouts.rrd``.

Actions. The planner drives ``pd_joint_pos`` and the demos record what it sent: 7 absolute arm-joint
targets (rad) and the gripper (1 open, -1 closed). With ``action=joint_delta`` (default) the MLP regresses
each arm target minus the joint's current position and the gripper, standardised per component
(:class:`~lavaman_rl.modules.heads.mlp_policy.ActionCodec`, fitted on the demo steps), and the policy adds
the position back; ``action=absolute`` regresses the recorded targets (standardised). Either way the policy
writes absolute targets for an env with the same controller, clamped to the action spec's bounds (the joint
limits and [-1, 1]). The state input is the env's ``("observation", "state")`` (qpos, qvel and the task's
non-privileged extras: tcp pose, goal position where the task has one) less the ``state_exclude`` parts
(default the joint velocities, which make the policy drift off its demos; docs/maniskill.md).

``rollouts.rrd`` (Rerun viewer 0.23.x; newer viewers open it too, see docs/maniskill.md) holds the first
``eval.record`` episodes of each final evaluation trained in this invocation (an invocation that trains
nothing leaves it as it was) at ``<backbone>/<task>/seed<s>/ep<k>``: the camera frame, the 8 action
components, success and the instruction, on the timelines ``step`` (within the episode) and ``trial``;
its layout (:func:`~lavaman_rl.viz.blueprints.kitchen_blueprint` with the one ``base_camera``) has a tab
per task with a column per backbone.
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from functools import partial
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.atomic import save_figure
from lavaman_rl.data.bc_samples import bc_dataset, history_keys, history_transform, with_action_chunks, with_history
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.collect import collect_maniskill_demos
from lavaman_rl.envs.maniskill import TASKS, ManiSkillEnv
from lavaman_rl.evaluate.kitchen import log_rollout
from lavaman_rl.evaluate import study_stats
from lavaman_rl.evaluate.rollouts import RolloutEvaluator
from lavaman_rl.evaluate.tables import format_score, write_json, write_results
from lavaman_rl.modules import load_lavaman, random_like
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.modules.heads.mlp_policy import ActionCodec, ActionQueue, make_chunk_policy, make_mlp_policy, with_action_codec
from lavaman_rl.train.bc import train_bc
from lavaman_rl.transforms import LavaManTransform
from lavaman_rl.viz.blueprints import KitchenEpisode, kitchen_blueprint
from lavaman_rl.viz.rerun_log import RerunLog
from lavaman_rl.train.configs import register_configs
from lavaman_rl.threads import set_threads

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)

CAMERA = "base_camera"
TITLES = {"PickCube-v1": "PickCube", "StackCube-v1": "StackCube", "PushCube-v1": "PushCube",
          "PullCube-v1": "PullCube", "PlaceSphere-v1": "PlaceSphere", "StackPyramid-v1": "StackPyramid",
          "PegInsertionSide-v1": "PegInsertionSide"}


# -- 1. demonstrations ------------------------------------------------------------------------------
def demo_dir(demo_root: Path, task: str, control_mode: str) -> Path:
    """A task's demonstrations under one controller: ``<root>/<task>`` for the planner's own
    ``pd_joint_pos``, ``<root>/<task>@<control_mode>`` for the replayed ones."""
    return demo_root / (task if control_mode == "pd_joint_pos" else f"{task}@{control_mode}")


def task_demos(root: Path, n: int, image_size, control_mode: str = "pd_joint_pos") -> list[tuple[TensorDict, dict]]:
    """The first ``n`` stored demos of a task by scene seed; their frames must be ``image_size`` and their
    actions of ``control_mode``."""
    demos = sorted(DemoStore(root / "episodes"), key=lambda d: d[1]["seed"])[:n]
    for steps, meta in demos:
        if meta.get("control_mode", "pd_joint_pos") != control_mode:
            raise ValueError(f"demo {root} seed {meta['seed']}: recorded under {meta.get('control_mode', 'pd_joint_pos')}, "
                             f"the config's control_mode is {control_mode}")
        got = tuple(steps.get(keys.OBS_IMAGE).shape[-2:])
        if got != tuple(image_size):
            raise ValueError(f"demo {root} seed {meta['seed']}: frames are {got}, the config's image_size is "
                             f"{tuple(image_size)} (the evaluation env must render what the policy was trained on)")
    return demos


# -- 2. backbones and features ----------------------------------------------------------------------


def backbone_size(cfg: DictConfig, model):
    """``backbone_image_size`` → the transform's ``image_size`` (None: frames as rendered)."""
    v = cfg.backbone_image_size
    if v == "model":
        return tuple(model.config.image_size)
    if v in (None, "native"):
        return None
    return tuple(int(x) for x in v)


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


METHODS = {"pretrained": "the backbone of backbone_ckpt", "random": "the same architecture randomly initialised",
           "state_only": "no image, the MLP on the state alone"}


def env_transform(cfg: DictConfig, features: LavaManTransform | None):
    """What the evaluation env appends: the frozen features (none for the state-only policy) and, for a
    chunked policy, the observation history (``CatFrames``, as the samples were built) and TorchRL's
    ``InitTracker`` (the episode starts at which ``ActionQueue`` drops its queue)."""
    parts = [features] if features is not None else []
    if chunked(cfg):
        parts += [history_transform(int(cfg.obs_horizon), *history_keys(features is not None)), InitTracker()]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else Compose(*parts)


# -- 3. runs ------------------------------------------------------------------------------------------
def horizon(cfg: DictConfig, task: str) -> int:
    """``eval.max_steps`` for ``task``: one number for all tasks, or ``{task: steps, "default": steps}``."""
    v = cfg.eval.max_steps
    if isinstance(v, (int, float)):
        return int(v)
    if task in v:
        return int(v[task])
    if "default" not in v:
        raise KeyError(f"eval.max_steps: no entry for {task!r} and no 'default' (has {sorted(v)})")
    return int(v["default"])


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")


def variant(cfg: DictConfig) -> str:
    """The settings a finished run is reused under besides backbone, task and seed (in its file name)."""
    parts = [cfg.action, *[f"no_{p}" for p in cfg.state_exclude]]
    if cfg.control_mode != "pd_joint_pos":
        parts.append(str(cfg.control_mode))
    if chunked(cfg):
        parts.append(f"h{cfg.obs_horizon}k{cfg.pred_horizon}x{cfg.act_horizon}")
    return "__".join(parts)


def chunked(cfg: DictConfig) -> bool:
    """An observation history or action chunks (``obs_horizon`` / ``pred_horizon`` above 1)."""
    return int(cfg.obs_horizon) > 1 or int(cfg.pred_horizon) > 1


def check_horizons(cfg: DictConfig) -> None:
    h, k, x = int(cfg.obs_horizon), int(cfg.pred_horizon), int(cfg.act_horizon)
    if h < 1 or k < 1 or not 1 <= x <= k:
        raise ValueError(f"obs_horizon, pred_horizon, act_horizon: expected >= 1 with act_horizon <= pred_horizon, "
                         f"got {h}, {k}, {x}")
    if cfg.action == "joint_delta" and cfg.control_mode != "pd_joint_pos":
        raise ValueError(f"action=joint_delta codes pd_joint_pos targets; control_mode={cfg.control_mode} "
                         f"acts in deltas already: use action=absolute")


def run_path(runs_dir: Path, name: str, task: str, variant: str, seed: int) -> Path:
    return runs_dir / f"{slug(name)}__{task}__{variant}__s{seed}.json"


def state_index(env, exclude) -> list[int]:
    """Indices of the state entries the MLP reads: every part of ``env.state_layout`` except ``exclude``."""
    layout = getattr(env, "base_env", env).state_layout
    unknown = sorted(set(exclude) - set(layout))
    if unknown:
        raise ValueError(f"state_exclude: {unknown} are not parts of the state (parts: {list(layout)})")
    return [i for part, (a, b) in layout.items() if part not in exclude for i in range(a, b)]


ACTION_CODINGS = {"absolute": 0, "joint_delta": 7}  # coding -> leading state entries (arm qpos) added back


def action_codec(coding: str, data: TensorDict) -> ActionCodec:
    """What the MLP regresses (``action``): ``absolute`` the demos' actions as recorded, standardised per
    component; ``joint_delta`` each arm-joint target minus the joint's position (the first 7 state entries,
    ManiSkill's qpos), standardised, the gripper standardised as it is. Fitted on ``data``."""
    if coding not in ACTION_CODINGS:
        raise ValueError(f"action: expected one of {sorted(ACTION_CODINGS)}, got {coding!r}")
    codec = ActionCodec(data.get(keys.ACTION).shape[-1], residual_dims=ACTION_CODINGS[coding])
    return codec.fit(data.get(keys.ACTION), data.get(keys.OBS_STATE))


def coded_dataset(data: TensorDict, coding: str) -> tuple[ActionCodec, TensorDict]:
    """The codec of ``coding`` fitted on ``data`` and a shallow copy of ``data`` whose ``"action"`` is what
    the MLP regresses (``codec.encode``)."""
    codec = action_codec(coding, data)
    return codec, data.clone(False).set(keys.ACTION, codec.encode(data.get(keys.ACTION), data.get(keys.OBS_STATE)))


def run_one(cfg, name, task, seed, data, evaluator, state, runs_dir: Path, index: list[int]) -> dict:
    """One BC run and its evaluations (reused when its JSON exists). The first ``eval.record`` episodes of
    its final evaluation go to ``state["log"]``, a ``RerunLog`` made on the first episode (so that a rerun
    that trains nothing leaves an earlier recording alone). ``index``: the state entries the MLP reads."""
    path = run_path(runs_dir, name, task, variant(cfg), seed)
    if path.is_file():
        return json.loads(path.read_text())
    codec, coded = coded_dataset(data, cfg.action)
    torch.manual_seed(seed)
    embed = data.get(keys.EMBEDDING).shape[-1] if keys.EMBEDDING in data.keys(include_nested=True) else 0
    action_dim = data.get(keys.ACTION).shape[-1]
    if chunked(cfg):
        chunk = make_chunk_policy(embed, data.get(keys.OBS_STATE).shape[-1], action_dim, int(cfg.obs_horizon),
                                  int(cfg.pred_horizon), state_index=index)
        mlp = chunk[0]  # trained on the flat chunks [N, K * A]
        coded = with_action_chunks(with_history(coded, int(cfg.obs_horizon)), int(cfg.pred_horizon))
        coded = coded.exclude(keys.ACTION).rename_key_(keys.ACTION_CHUNK, keys.ACTION)
        policy = ActionQueue(with_action_codec(chunk, codec), int(cfg.act_horizon))
    else:
        mlp = make_mlp_policy(embed, state_dim=len(index), action_dim=action_dim, state_index=index)
        policy = with_action_codec(mlp, codec)
    bc = dataclasses.replace(OmegaConf.to_object(cfg.bc), seed=seed)
    prefix = f"{slug(name)}/{task}/seed{seed}"

    def record(i, td):
        if i < cfg.eval.record:
            if state["log"] is None:
                state["log"] = RerunLog(Path(cfg.out) / cfg.rrd, app_id="lavaman_bc_maniskill")
            ep = f"{prefix}/ep{i}"
            log_rollout(state["log"], td, ep, state["trial"], (CAMERA,), f"{name}, seed {seed}, ep{i}")
            state["recorded"].append(KitchenEpisode(task, name, ep, f"{name}, seed {seed}, ep{i}"))
            state["trial"] += 1

    def evaluate(pol, step):
        final = step == bc.steps
        with tqdm(total=cfg.eval.episodes, desc=f"eval {task} {name}", leave=False) as bar:
            return evaluator.evaluate(pol, cfg.eval.episodes, seed=cfg.eval.seed0,
                                      on_episode=record if final else None, progress=bar)

    rows = train_bc(mlp, coded, bc, evaluate=lambda _, step: evaluate(policy, step),
                    metrics_path=Path(cfg.out) / "metrics.jsonl", desc=f"{slug(name)}:{task}:{seed}")
    run = {"backbone": name, "task": task, "seed": seed, "action": cfg.action,
           "state_exclude": list(cfg.state_exclude), "demos": cfg.demos.per_task,
           "bc_samples": data.batch_size[0], "max_steps": evaluator.max_steps, "evals": rows}
    write_json(run, path)
    return run


# -- 4. results ---------------------------------------------------------------------------------------
def outcome_scores(runs: list[dict], backbone: str, tasks: list[str]) -> tuple[list[int], np.ndarray]:
    """``(seeds, scores [R, T, E])`` of one backbone's final evaluations (success × 100), the BC seeds
    that have a run of every task as the runs (``lavaman_rl.evaluate.study_stats``)."""
    by = {(r["task"], r["seed"]): r["evals"][-1]["outcomes"] for r in runs if r["backbone"] == backbone}
    seeds = sorted({s for (_, s) in by if all((t, s) in by for t in tasks)})
    return seeds, np.asarray([[[100.0 * o for o in by[t, s]] for t in tasks] for s in seeds], dtype=np.float64)


def summarise(runs: list[dict], tasks: list[str], pairs: list[tuple[str, str]] = (), reps: int = study_stats.REPS) -> dict:
    """Final evaluations of ``runs`` → ``{"per_backbone": {backbone: {task: {"success", "interval",
    "episodes"}, "average": {...}, "iqm", "seeds"}}, "lifts": [...]}``: rliable's stratified run-episode
    bootstrap with the BC seeds as runs; for each ``(a, b)`` of ``pairs`` that both ran, ``a − b`` paired
    by seed and episode (the same evaluation scenes) with P(improvement)."""
    out: dict = {"per_backbone": {}, "lifts": []}
    scores = {}
    for b in dict.fromkeys(r["backbone"] for r in runs):
        seeds, x = outcome_scores(runs, b, tasks)
        if not seeds:
            continue
        scores[b] = (seeds, x)
        agg = study_stats.aggregate(x, reps)
        out["per_backbone"][b] = {
            **{t: {"success": pt["mean"], "interval": pt["interval"], "episodes": int(x.shape[0] * x.shape[2])}
               for t, pt in zip(tasks, agg["per_task"])},
            "average": {"success": agg["mean"], "interval": agg["mean_interval"], "n_tasks": len(tasks)},
            "iqm": {"value": agg["iqm"], "interval": agg["iqm_interval"]}, "seeds": seeds}
    for a, b in pairs:
        if a not in scores or b not in scores:
            continue
        common = sorted(set(scores[a][0]) & set(scores[b][0]))
        if not common:
            continue
        pick = lambda name: scores[name][1][[scores[name][0].index(s) for s in common]]  # noqa: E731
        d = study_stats.paired_difference(pick(a), pick(b), reps)
        out["lifts"].append({"of": a, "over": b, "seeds": common, "delta": d["delta"], "delta_interval": d["delta_interval"],
                             "p_improvement": d["p_improvement"], "p_improvement_interval": d.get("p_improvement_interval"),
                             "per_task": {t: {"delta": pt["delta"], "delta_interval": pt["interval"]}
                                          for t, pt in zip(tasks, d["per_task"])}})
    return out


def results_table(summary: dict, tasks: list[str]) -> str:
    """Markdown: a row per backbone (success % [95 % interval]) per task and on average, then each lift."""
    head = ["Backbone", *[TITLES.get(t, t) for t in tasks], "Average"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for name, res in summary["per_backbone"].items():
        cells = [format_score(res[t]["success"], res[t]["interval"]) if t in res else "–" for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {format_score(res['average']['success'], res['average']['interval'])} |")
    for lift in summary["lifts"]:
        cells = [format_score(lift["per_task"][t]["delta"], lift["per_task"][t]["delta_interval"])
                 if t in lift["per_task"] else "–" for t in tasks]
        lines.append(f"| lift: {lift['of']} − {lift['over']} (paired, P(improvement) {lift['p_improvement']:.2f}) | "
                     + " | ".join(cells) + f" | {format_score(lift['delta'], lift['delta_interval'])} |")
    n = sorted({res[t]["episodes"] for res in summary["per_backbone"].values() for t in tasks if t in res})
    seeds = sorted({len(res["seeds"]) for res in summary["per_backbone"].values()})
    return "\n".join(lines) + (f"\n\nsuccess % [95 % stratified run-episode bootstrap interval, BC seeds as runs "
                               f"(rliable)]; n = {', '.join(map(str, n))} episodes per task over "
                               f"{', '.join(map(str, seeds))} seed(s)\n")


def plot_success(summary: dict, tasks: list[str], png: Path) -> None:
    """Bars of success (%) per task and on average, one per backbone, with the 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [*tasks, "average"]
    names = list(summary["per_backbone"])
    fig, ax = plt.subplots(figsize=(1.6 * len(groups) + 1.5, 3.2))
    width = 0.8 / max(1, len(names))
    for j, name in enumerate(names):
        res = summary["per_backbone"][name]
        xs = [i + (j - (len(names) - 1) / 2) * width for i in range(len(groups))]
        ys = [res[g]["success"] if g in res else 0.0 for g in groups]
        err = [[y - res[g]["interval"][0] if g in res else 0.0 for g, y in zip(groups, ys)],
               [res[g]["interval"][1] - y if g in res else 0.0 for g, y in zip(groups, ys)]]
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=name)
        for x, y in zip(xs, ys):  # the value on each bar (a 0 % bar is otherwise invisible)
            ax.text(x, y + 1.5, f"{y:.0f}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(groups)), [TITLES.get(g, g) for g in groups])
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7)
    ax.set_title("ManiSkill BC on frozen features (95 % bootstrap intervals)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, png, dpi=100)


@hydra.main(config_path="config", config_name="bc_maniskill", version_base=None)
def main(cfg: DictConfig) -> dict:
    t0 = time.time()
    set_threads(int(cfg.threads))
    unknown = [t for t in cfg.tasks if t not in TASKS]
    if unknown:
        raise ValueError(f"tasks: unknown ManiSkill tasks {unknown}; known: {sorted(TASKS)}")
    check_backbone_source(cfg.backbone_ckpt, "backbone_ckpt")  # before any demo is planned or policy trained
    check_horizons(cfg)
    unknown = sorted(set(cfg.methods) - set(METHODS))
    if unknown:
        raise ValueError(f"methods: unknown {unknown}; expected names from {sorted(METHODS)}")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    demo_root = Path(cfg.demos.root) if cfg.demos.root else out / "demos"
    planner = {t: collect_maniskill_demos(t, demo_dir(demo_root, t, cfg.control_mode), cfg.demos.per_task, cfg.image_size,
                                          cfg.demos.seed0, cfg.demos.max_tries, control_mode=cfg.control_mode)
               for t in cfg.tasks}
    for t, p in planner.items():
        print(f"{t}: {p['saved']} demos from {p['tried']} scenes tried; failures {p['failures']}", flush=True)
        if p["saved"] < cfg.demos.per_task:
            raise RuntimeError(f"{t}: only {p['saved']} of {cfg.demos.per_task} demos after {p['tried']} scenes "
                               f"(raise demos.max_tries)")
    t_demos = time.time() - t0

    model = load_lavaman(cfg.backbone_ckpt).eval()
    label = f"LaVA-Man {Path(str(cfg.backbone_ckpt)).name}"
    backbones = {}
    if "pretrained" in cfg.methods:
        backbones[label] = model
    if "random" in cfg.methods:
        backbones["random init"] = random_like(model, cfg.random_init_seed)
    if "state_only" in cfg.methods:
        backbones["state only"] = None  # no image: the MLP on the state alone
    size = backbone_size(cfg, model)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    state = {"trial": 0, "recorded": [], "log": None}
    runs = []
    try:
        for task in cfg.tasks:
            demos = task_demos(demo_dir(demo_root, task, cfg.control_mode), cfg.demos.per_task, cfg.image_size,
                               cfg.control_mode)
            for name, m in backbones.items():
                done = [run_path(runs_dir, name, task, variant(cfg), int(seed)) for seed in cfg.seeds]
                if all(d.is_file() for d in done):  # finished earlier: no features, no env
                    runs += [json.loads(d.read_text()) for d in done]
                    continue
                transform = None if m is None else LavaManTransform(m, pool=cfg.pool, image_size=size)
                data = bc_dataset(demos, transform)
                steps = horizon(cfg, task)
                evaluator = RolloutEvaluator(partial(ManiSkillEnv, task, pixels=True, image_size=tuple(cfg.image_size),
                                                     control_mode=cfg.control_mode, max_steps=steps),
                                             env_transform(cfg, transform), max_steps=steps)
                try:
                    check_actions(data, evaluator.env)
                    index = state_index(evaluator.env, cfg.state_exclude)
                    for seed in cfg.seeds:
                        run = run_one(cfg, name, task, int(seed), data, evaluator, state, runs_dir, index)
                        runs.append(run)
                        final = run["evals"][-1]
                        print(f"[{name}] {task} seed {seed}: success {format_score(final['success'], final['interval'])} "
                              f"(n={final['episodes']}), loss {final['loss']:.4f}", flush=True)
                finally:
                    evaluator.close()
    finally:
        if state["log"] is not None:
            state["log"].send(kitchen_blueprint(state["recorded"], cameras=(CAMERA,), titles=TITLES))
            state["log"].close()
    names = {"pretrained": label, "random": "random init", "state_only": "state only"}
    pairs = [(names[a], names[b]) for a, b in (("pretrained", "random"), ("pretrained", "state_only"), ("random", "state_only"))
             if a in cfg.methods and b in cfg.methods]
    summary = summarise(runs, list(cfg.tasks), pairs)
    table = results_table(summary, list(cfg.tasks))
    wall = time.time() - t0
    results = {"config": OmegaConf.to_container(cfg, resolve=True), "planner": planner, "summary": summary,
               "table": table, "runs": runs, "backbone_image_size": list(size) if size else None,
               "wall_time_s": {"total": round(wall, 1), "demos": round(t_demos, 1)}}
    write_results(out, results, table)
    plot_success(summary, list(cfg.tasks), out / "success.png")
    print("\nManiSkill BC success (%), final evaluation, " f"{cfg.eval.episodes} rollouts x {len(cfg.seeds)} BC seed(s)\n")
    print(table)
    wrote = [out / "results.json", out / "table.md", out / "success.png"] + ([out / cfg.rrd] if state["log"] else [])
    print(f"wall time {wall / 60:.1f} min; wrote {', '.join(map(str, wrote))}")
    return results


if __name__ == "__main__":
    main()
