"""Oracle success and speed of the OOPP packing tasks through ``TabletopEnv``.

    python benchmarks/oopp_oracle.py [--split test] [--seeds 20] [--tasks a,b,...]

Prints one JSON line per task: {task, split, seeds, success, fails [(seed, total_reward)],
s_per_episode}. Seeds follow CLIPort (train 0, 2, ...; val 1, 3, ...; test 10001, 10003, ...).
"""

from __future__ import annotations

import argparse
import json
import time


from lavaman_rl.data.seeds import SUCCESS_THRESHOLD, split_seeds
from lavaman_rl.envs.tabletop import OraclePolicy, TabletopEnv
from lavaman_rl.envs.tabletop.tasks.packing_objects import PACKING_TASKS
from lavaman_rl.threads import set_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="test", choices=("train", "val", "test"))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tasks", default=",".join(c.name for c in PACKING_TASKS))
    args = ap.parse_args()
    set_threads(1)
    for task in args.tasks.split(","):
        env = TabletopEnv(task=task, split=args.split)
        t0, ok, fails = time.time(), 0, []
        for seed in split_seeds(args.split, args.seeds):
            env.set_seed(seed)
            env.rollout(max_steps=50, policy=OraclePolicy(env), break_when_any_done=True)
            if env.total_reward > SUCCESS_THRESHOLD:
                ok += 1
            else:
                fails.append((seed, round(env.total_reward, 3)))
        env.close()
        print(json.dumps({"task": task, "split": args.split, "seeds": args.seeds, "success": ok / args.seeds,
                          "fails": fails, "s_per_episode": round((time.time() - t0) / args.seeds, 2)}), flush=True)


if __name__ == "__main__":
    main()
