"""Success rate of the scripted Franka Kitchen experts (state only, no rendering).

Uses the demo generator's seeds (``10_000 * task_index + i``) and prints a table per task.

    python benchmarks/kitchen_expert.py [--seeds 20] [--tasks turn_knob,slide_door]
"""

from __future__ import annotations

import argparse


from lavaman_rl import keys
from lavaman_rl.data.kitchen_demos import demo_seed
from lavaman_rl.envs.kitchen import TASKS, KitchenEnv
from lavaman_rl.envs.kitchen_expert import KitchenExpert
from lavaman_rl.threads import set_threads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    print("| task | success | mean length (steps) | horizon | failed seeds |\n|---|---|---|---|---|")
    for task in args.tasks.split(","):
        env = KitchenEnv(task, views=())
        ok, lens, failed = 0, [], []
        for i in range(args.seeds):
            seed = demo_seed(task, i)
            env.set_seed(seed)
            td = env.rollout(env.horizon, KitchenExpert(env, seed=seed), break_when_any_done=True)
            success = bool(td.get(("next", keys.SUCCESS)).any())
            ok += success
            if not success:
                failed.append(seed)
            lens.append(td.batch_size[0])
        env.close()
        print(f"| {task} | {ok}/{args.seeds} ({100 * ok / args.seeds:.0f} %) | {sum(lens) / len(lens):.1f} | "
              f"{TASKS[task].horizon} | {failed} |", flush=True)


if __name__ == "__main__":
    set_threads(1)
    main()
