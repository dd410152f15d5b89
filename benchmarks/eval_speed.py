"""Episodes per second of the tabletop evaluation harness, and where an episode's time goes.

    python benchmarks/eval_speed.py --tasks put-block-in-bowl packing-objects-seq --seeds 5 --checkpoints 2

The pattern of checkpoint selection (``lavaman_rl.evaluate.tabletop.select_checkpoint``): each of
``--checkpoints`` policies (randomly initialised affordance models, the ``tiny`` backbone at 160 × 80)
is scored on the same ``--seeds`` val seeds of every task, through ``evaluate_policy``. Two settings,
run in turn per task in one process:

- ``baseline``: the full-resolution head (``map_stride=1``) and the OOPP footprints triangulated at
  every scene build (the memo cleared before each episode: the behaviour before it existed);
- ``fast``: the half-resolution head (``map_stride=2``) and the memoised footprints
  (``envs.oopp.scene.footprint_points``).

Per setting: episodes/s and the seconds spent in the policy, the env's reset (scene build and
settling), its step (the primitive's physics) and rendering (part of both reset and step), timed by
wrapping those methods. Prints a markdown table and
the ratio; ``--json`` writes the same numbers. Randomly initialised policies rarely succeed, so
episodes run to their step limit: the policy share is the largest it gets.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from envs.oopp import scene as oopp_scene
from lavaman_rl.envs.tabletop.env import TabletopEnv
from lavaman_rl.envs.tabletop.world import World
from lavaman_rl.evaluate.tabletop import evaluate_policy
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.train.affordance import build_model


class _Clock:
    """Seconds spent inside wrapped methods, by name."""

    def __init__(self):
        self.s: dict[str, float] = {}

    def wrap(self, owner, attr: str, name: str) -> None:
        fn = getattr(owner, attr)

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.s[name] = self.s.get(name, 0.0) + time.perf_counter() - t

        setattr(owner, attr, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["put-block-in-bowl", "packing-objects-seq"])
    ap.add_argument("--seeds", type=int, default=5, help="val seeds per task and policy")
    ap.add_argument("--checkpoints", type=int, default=2, help="policies scored on the same seeds")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    clock = _Clock()
    clock.wrap(TabletopEnv, "_reset", "reset")
    clock.wrap(TabletopEnv, "_step", "step")
    clock.wrap(World, "render", "render")
    clock.wrap(AffordancePolicy, "forward", "policy")
    clear_memo = oopp_scene._footprint_points.cache_clear
    settings = {"baseline": 1, "fast": 2}
    policies = {}
    for name, stride in settings.items():
        policies[name] = []
        for k in range(args.checkpoints):
            torch.manual_seed(k)
            policies[name].append(AffordancePolicy(build_model(None, "tiny", image_size=(160, 80),
                                                               model_overrides={"goal_residual": True},
                                                               map_stride=stride)))
    rows = {name: {"episodes": 0, "seconds": 0.0, "parts": {}} for name in settings}
    base_reset = TabletopEnv._reset
    for task in args.tasks:
        for name in settings:
            if name == "baseline":
                def reset(self, *a, **k):
                    clear_memo()
                    return base_reset(self, *a, **k)
                TabletopEnv._reset = reset
            else:
                TabletopEnv._reset = base_reset
                clear_memo()
            clock.s.clear()
            t = time.perf_counter()
            for pol in policies[name]:
                res = evaluate_policy(pol, [task], "val", args.seeds, progress=False)
                rows[name]["episodes"] += res[task]["n_episodes"]
            rows[name]["seconds"] += time.perf_counter() - t
            for part, s in clock.s.items():
                rows[name]["parts"][part] = rows[name]["parts"].get(part, 0.0) + s
    TabletopEnv._reset = base_reset
    print(f"tasks {args.tasks}, {args.seeds} val seeds x {args.checkpoints} policies per task, "
          f"threads {args.threads}\n")
    print("| setting | episodes/s | seconds | policy s | reset s | step s | render s |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        r["episodes_per_s"] = r["episodes"] / r["seconds"]
        p = r["parts"]
        print(f"| {name} | {r['episodes_per_s']:.3f} | {r['seconds']:.1f} | {p.get('policy', 0):.1f} | "
              f"{p.get('reset', 0):.1f} | {p.get('step', 0):.1f} | {p.get('render', 0):.1f} |")
    ratio = rows["fast"]["episodes_per_s"] / rows["baseline"]["episodes_per_s"]
    print(f"\nfast / baseline: {ratio:.2f}x episodes/s")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "settings": rows, "ratio": ratio}, indent=1))


if __name__ == "__main__":
    main()
