"""What the ManiSkill BC policy regresses and sees, one variant at a time, on PushCube-v1 planner demos.

    python scripts/maniskill_bc_variants.py --demos runs/msbc/demos/PushCube-v1 --n 40 --action joint_delta --state-exclude qvel
    python scripts/maniskill_bc_variants.py ... --no-image          # the embedding replaced by a constant

Trains the MLP of ``recipes/bc_maniskill.py`` (shipped ``tiny-tabletop`` features, 2000 steps, seed 0)
on the first ``--n`` stored demos, then rolls it out on the scenes of its first three demos and on
``--episodes`` evaluation scenes from 100000. Prints one JSON line: the variant, the final running
training loss (in the coded action units), the outcomes on the demo scenes and on the evaluation scenes.
The demos come from ``recipes/generate_maniskill_demos.py task=PushCube-v1 n=40 pairs=false out=DIR``.
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential

from lavaman_rl import keys
from lavaman_rl.data.bc_samples import bc_dataset
from lavaman_rl.envs.maniskill import ManiSkillEnv
from lavaman_rl.evaluate.rollouts import RolloutEvaluator
from lavaman_rl.modules import load_lavaman
from lavaman_rl.modules.heads.mlp_policy import make_mlp_policy, with_action_codec
from lavaman_rl.studies.maniskill_bc import ACTION_CODINGS, coded_dataset, state_index, task_demos
from lavaman_rl.train.bc import BCConfig, train_bc
from lavaman_rl.transforms import LavaManTransform
from lavaman_rl.threads import set_threads


class _Constant(torch.nn.Module):
    """Replaces the embedding ``[*B, E]`` by zeros ``[*B, 1]``: a policy that sees no image."""

    def forward(self, embedding: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(embedding[..., :1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=Path, required=True, help="a task directory holding episodes/ (DemoStore)")
    ap.add_argument("--task", default="PushCube-v1")
    ap.add_argument("--n", type=int, default=10, help="demos to train on (the first by seed)")
    ap.add_argument("--action", choices=sorted(ACTION_CODINGS), default="joint_delta")
    ap.add_argument("--state-exclude", nargs="*", default=[], help="state parts the MLP does not see, e.g. qvel")
    ap.add_argument("--no-image", action="store_true")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--max-steps", type=int, default=100)
    args = ap.parse_args()
    set_threads(1)

    model = load_lavaman("tiny-tabletop").eval()
    demos = task_demos(args.demos, args.n, (128, 128))
    transform = LavaManTransform(model, image_size=tuple(model.config.image_size))
    data = bc_dataset(demos, transform)
    evaluator = RolloutEvaluator(partial(ManiSkillEnv, args.task, image_size=(128, 128), max_steps=args.max_steps),
                                 transform, max_steps=args.max_steps)
    index = state_index(evaluator.env, args.state_exclude)
    codec, coded = coded_dataset(data, args.action)
    pre = []
    if args.no_image:
        coded.set(keys.EMBEDDING, torch.zeros_like(coded[keys.EMBEDDING][:, :1]))
        pre.append(TensorDictModule(_Constant(), in_keys=[keys.EMBEDDING], out_keys=[keys.EMBEDDING]))
    torch.manual_seed(0)
    mlp = make_mlp_policy(coded[keys.EMBEDDING].shape[-1], state_dim=len(index), action_dim=8, state_index=index)
    rows = train_bc(mlp, coded, BCConfig(steps=args.steps, batch_size=32, lr=1e-3, eval_every=args.steps, seed=0))
    policy = with_action_codec(TensorDictSequential(*pre, mlp) if pre else mlp, codec).eval()
    t0 = time.time()
    try:
        own = [evaluator.evaluate(policy, 1, seed=m["seed"])["outcomes"][0] for _, m in demos[:3]]
        test = evaluator.evaluate(policy, args.episodes, seed=100000)["outcomes"]
    finally:
        evaluator.close()
    print(json.dumps({"task": args.task, "n": args.n, "action": args.action, "state_exclude": args.state_exclude,
                      "image": not args.no_image, "loss": rows[-1]["loss"], "demo_scenes": own, "test": test,
                      "rollout_s": round(time.time() - t0)}), flush=True)


if __name__ == "__main__":
    main()
