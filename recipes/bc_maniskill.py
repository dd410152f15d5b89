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
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.atomic import save_figure
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.collect import collect_maniskill_demos
from lavaman_rl.envs.maniskill import TASKS, ManiSkillEnv
from lavaman_rl.evaluate.kitchen import log_rollout
from lavaman_rl.evaluate.rollouts import RolloutEvaluator, success_lift, summarise_tasks
from lavaman_rl.evaluate.tables import format_score, write_json, write_results
from lavaman_rl.modules import load_lavaman, random_like
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.modules.heads.mlp_policy import ActionCodec, make_mlp_policy, with_action_codec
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
def task_demos(root: Path, n: int, image_size) -> list[tuple[TensorDict, dict]]:
    """The first ``n`` stored demos of a task by scene seed; their frames must be ``image_size``."""
    demos = sorted(DemoStore(root / "episodes"), key=lambda d: d[1]["seed"])[:n]
    for steps, meta in demos:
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


def bc_dataset(demos: list[tuple[TensorDict, dict]], transform: LavaManTransform) -> TensorDict:
    """Every demo step → TensorDict ``[N]``: ``("lavaman", "embedding")`` ``[N, E]``,
    ``("observation", "state")`` ``[N, S]``, ``"action"`` ``[N, A]``."""
    rows = []
    for steps, meta in demos:
        images = torch.as_tensor(steps.get(keys.OBS_IMAGE))
        rows.append(TensorDict({
            keys.EMBEDDING: transform.embed(images, [meta["instruction"]] * images.shape[0]),
            keys.OBS_STATE: torch.as_tensor(steps.get(keys.OBS_STATE)).float(),
            keys.ACTION: torch.as_tensor(steps.get(keys.ACTION)).float(),
        }, batch_size=[images.shape[0]]))
    return torch.cat(rows)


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
    return "__".join([cfg.action, *[f"no_{p}" for p in cfg.state_exclude]])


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
    mlp = make_mlp_policy(data.get(keys.EMBEDDING).shape[-1], state_dim=len(index),
                          action_dim=data.get(keys.ACTION).shape[-1], state_index=index)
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
def summarise(runs: list[dict]) -> dict:
    """Final evaluations of ``runs`` → ``{"per_backbone": {backbone: summarise_tasks(...)}, "lift": ...}``;
    a task's outcomes are the final evaluation's episodes of all its BC seeds."""
    outcomes: dict[str, dict[str, list]] = {}
    for r in runs:
        outcomes.setdefault(r["backbone"], {}).setdefault(r["task"], []).extend(r["evals"][-1]["outcomes"])
    out = {"per_backbone": {b: summarise_tasks(o) for b, o in outcomes.items()}}
    names = list(outcomes)
    if len(names) == 2:
        out["lift"] = {"of": names[0], "over": names[1], **success_lift(outcomes[names[0]], outcomes[names[1]]),
                       "per_task": {t: success_lift({t: outcomes[names[0]][t]}, {t: outcomes[names[1]][t]})
                                    for t in outcomes[names[0]] if t in outcomes[names[1]]}}
    return out


def results_table(summary: dict, tasks: list[str]) -> str:
    """Markdown: a row per backbone (success % [95 % interval]) per task and on average, then the lift."""
    head = ["Backbone", *[TITLES.get(t, t) for t in tasks], "Average"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for name, res in summary["per_backbone"].items():
        cells = [format_score(res[t]["success"], res[t]["interval"]) if t in res else "–" for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {format_score(res['average']['success'], res['average']['interval'])} |")
    if "lift" in summary:
        lift = summary["lift"]
        cells = [format_score(lift["per_task"][t]["delta"], lift["per_task"][t]["delta_interval"])
                 if t in lift["per_task"] else "–" for t in tasks]
        lines.append(f"| lift: {lift['of']} − {lift['over']} | " + " | ".join(cells)
                     + f" | {format_score(lift['delta'], lift['delta_interval'])} |")
    n = sorted({res[t]["episodes"] for res in summary["per_backbone"].values() for t in tasks if t in res})
    return "\n".join(lines) + f"\n\nsuccess % [95 % bootstrap interval over episodes]; n = {', '.join(map(str, n))} episodes per task\n"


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
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    demo_root = Path(cfg.demos.root) if cfg.demos.root else out / "demos"
    planner = {t: collect_maniskill_demos(t, demo_root / t, cfg.demos.per_task, cfg.image_size, cfg.demos.seed0,
                                          cfg.demos.max_tries) for t in cfg.tasks}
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
    size = backbone_size(cfg, model)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    state = {"trial": 0, "recorded": [], "log": None}
    runs = []
    try:
        for task in cfg.tasks:
            demos = task_demos(demo_root / task, cfg.demos.per_task, cfg.image_size)
            for name, m in backbones.items():
                done = [run_path(runs_dir, name, task, variant(cfg), int(seed)) for seed in cfg.seeds]
                if all(d.is_file() for d in done):  # finished earlier: no features, no env
                    runs += [json.loads(d.read_text()) for d in done]
                    continue
                transform = LavaManTransform(m, pool=cfg.pool, image_size=size)
                data = bc_dataset(demos, transform)
                steps = horizon(cfg, task)
                evaluator = RolloutEvaluator(partial(ManiSkillEnv, task, pixels=True, image_size=tuple(cfg.image_size),
                                                     control_mode="pd_joint_pos", max_steps=steps),
                                             transform, max_steps=steps)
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
    summary = summarise(runs)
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
