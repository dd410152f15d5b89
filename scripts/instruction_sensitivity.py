"""Does a fine-tuned affordance policy read its instruction? For each of the first ``--n`` scenes of a
split, the pick is taken once with the scene's own instruction and once with another scene's
(the next scene whose instruction differs); the policy reads the instruction if its pick moves.

    python scripts/instruction_sensitivity.py put-block-in-bowl \
        runs/de_rest/100demos/{pretrained,scratch,no_language}/put-block-in-bowl

Each argument is a fine-tuning run directory whose ``results.json`` names its chosen checkpoint
(the data-efficiency cells). Printed per run: the fraction of scenes whose pick moves by more than
``--moved`` metres, with a 95 % bootstrap interval over scenes, and the mean pick displacement.
On put-block-in-bowl the instruction names the block colour, so a policy that ignores it picks the
same block whatever it is told.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch


def scenes(task: str, split: str, n: int) -> list:
    """The first ``n`` buildable scenes of ``split``: reset observations (unbatched TensorDicts)."""
    from lavaman_rl.data.seeds import split_seeds
    from lavaman_rl.envs.tabletop import SceneBuildError, TabletopEnv
    from lavaman_rl.evaluate.tabletop import MAX_UNBUILDABLE

    env = TabletopEnv(task=task, split=split)
    out = []
    for seed in split_seeds(split, 2 * n + MAX_UNBUILDABLE):  # the seeds the evaluation harness tries
        env.set_seed(seed)
        try:
            out.append(env.reset())
        except SceneBuildError:  # a scene the task cannot build (the harness skips it too)
            continue
        if len(out) == n:
            break
    env.close()
    return out


def instructions(obs: list) -> list[str]:
    """The instruction of every scene, as plain text."""
    from lavaman_rl import keys
    from lavaman_rl.instructions import plain_text

    return [plain_text(td.get(keys.INSTRUCTION)) for td in obs]


def swapped_instructions(texts: list[str]) -> list[str]:
    """For scene i, the instruction of the next scene (cyclically) whose instruction differs from i's."""
    n = len(texts)
    out = []
    for i, own in enumerate(texts):
        other = next((texts[(i + k) % n] for k in range(1, n) if texts[(i + k) % n] != own), None)
        if other is None:
            raise ValueError("every scene has the same instruction; nothing to swap")
        out.append(other)
    return out


def pick_shift(policy, obs: list, others: list[str]) -> torch.Tensor:
    """``[N]`` distance (m) between the picks of ``policy`` (a TensorDict module writing
    ``ACTION_PICK``) under each scene's own and swapped instruction."""
    from lavaman_rl import keys

    shifts = []
    for td, other in zip(obs, others):
        own = policy(td.clone()).get(keys.ACTION_PICK)[..., :2]
        swapped = td.clone()
        swapped.set_non_tensor(keys.INSTRUCTION, other)
        moved = policy(swapped).get(keys.ACTION_PICK)[..., :2]
        shifts.append((own - moved).norm(dim=-1).reshape(()))
    return torch.stack(shifts)


def chosen_policy(run: Path):
    """The affordance policy of the checkpoint a run's ``results.json`` chose."""
    from lavaman_rl.atomic import read_json
    from lavaman_rl.modules.heads.affordance import load_affordance
    from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy

    ckpt = read_json(run / "results.json", "cell results")["checkpoint"]
    return AffordancePolicy(load_affordance(run / "checkpoints" / ckpt))


def main() -> None:
    from lavaman_rl.evaluate.tables import bootstrap_interval

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("task")
    p.add_argument("runs", nargs="+", type=Path, help="fine-tuning run directories (results.json names the checkpoint)")
    p.add_argument("--split", default="val")
    p.add_argument("--n", type=int, default=50, help="scenes")
    p.add_argument("--moved", type=float, default=0.02, help="pick displacement (m) that counts as moved")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    obs = scenes(args.task, args.split, args.n)
    others = swapped_instructions(instructions(obs))
    print(f"{args.task} [{args.split}], {len(obs)} scenes, pick moved > {args.moved} m when the instruction is swapped")
    for run in args.runs:
        shift = pick_shift(chosen_policy(run), obs, others)
        moved = (shift > args.moved).float().mul(100).tolist()
        lo, hi = bootstrap_interval(moved)
        print(f"{run}: moved {sum(moved) / len(moved):.1f} % [{lo:.1f}, {hi:.1f}], mean shift {shift.mean():.3f} m")


if __name__ == "__main__":
    main()
