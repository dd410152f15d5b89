"""Episodes per second of the tabletop evaluation harness, and where an episode's time goes.

    python benchmarks/eval_speed.py --tasks put-block-in-bowl packing-objects-seq --seeds 5 --checkpoints 2

The pattern of checkpoint selection (``lavaman_rl.evaluate.tabletop.select_checkpoint``): each of
``--checkpoints`` policies (randomly initialised affordance models, the ``tiny`` backbone at 160 × 80)
is scored on the same ``--seeds`` val seeds of every task, through ``evaluate_policy``. Two settings,
run in turn per task in one process:

- ``baseline``: the behaviour before the levers existed: the full-resolution head (``map_stride=1``),
  the OOPP footprints triangulated at every scene build (the memo cleared before each episode), the
  network switched to eval mode and back on every policy call, and the BLAS under numpy/scipy at its
  own thread count (one per core, whatever ``--threads`` says);
- ``fast``: the half-resolution head (``map_stride=2``), the memoised footprints
  (``envs.oopp.scene.footprint_points``), the mode left alone when it is already eval, and the BLAS at
  ``--threads`` (``lavaman_rl.threads``);
- ``fast, BLAS per core``: ``fast`` with the BLAS left at its own thread count, to show that lever alone.

The BLAS setting matters when the cores are busy, as they are when a study runs two workers on two
cores: run the benchmark beside such a load to see the study's case, on an idle machine for the
other, and say which.

Per setting: episodes/s and the seconds spent in the policy, the env's reset (scene build and
settling), its step (the primitive's physics) and rendering (part of both reset and step), timed by
wrapping those methods. Prints a markdown table and
the ratio; ``--json`` writes the same numbers. Randomly initialised policies rarely succeed, so
episodes run to their step limit: the policy share is the largest it gets.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import Delaunay
from threadpoolctl import threadpool_limits

from lavaman_rl.envs.oopp import scene as oopp_scene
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


class _ToggledPolicy(AffordancePolicy):
    """The policy as it was: its network switched to eval mode and back on every call."""

    def forward(self, td):
        self.model.eval()
        out = super().forward(td)
        self.model.train(False)
        return out


@dataclass(frozen=True)
class Setting:
    map_stride: int
    footprint_memo: bool
    toggle_mode: bool  # switch the network to eval mode and back on every call
    blas_per_core: bool  # leave the BLAS at its own thread count instead of --threads


SETTINGS = {
    "baseline": Setting(1, False, True, True),
    "fast, BLAS per core": Setting(2, True, False, True),
    "fast": Setting(2, True, False, False),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["put-block-in-bowl", "packing-objects-seq"])
    ap.add_argument("--seeds", type=int, default=5, help="val seeds per task and policy")
    ap.add_argument("--checkpoints", type=int, default=2, help="policies scored on the same seeds")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)  # the BLAS threads are set per setting below
    Delaunay(np.random.default_rng(0).random((8, 2))).find_simplex(np.zeros((1, 2)))  # load scipy's BLAS now
    clock = _Clock()
    clock.wrap(TabletopEnv, "_reset", "reset")
    clock.wrap(TabletopEnv, "_step", "step")
    clock.wrap(World, "render", "render")
    clock.wrap(AffordancePolicy, "forward", "policy")
    clear_memo = oopp_scene._footprint_points.cache_clear
    policies = {}
    for name, st in SETTINGS.items():
        policies[name] = []
        for k in range(args.checkpoints):
            torch.manual_seed(k)
            policy_cls = _ToggledPolicy if st.toggle_mode else AffordancePolicy
            policies[name].append(policy_cls(build_model(None, "tiny", image_size=(160, 80),
                                                         model_overrides={"goal_residual": True},
                                                         map_stride=st.map_stride)))
    rows = {name: {"setting": asdict(st), "episodes": 0, "seconds": 0.0, "parts": {}} for name, st in SETTINGS.items()}
    base_reset = TabletopEnv._reset

    def reset_without_memo(self, *a, **k):
        clear_memo()
        return base_reset(self, *a, **k)

    for task in args.tasks:
        for name, st in SETTINGS.items():
            TabletopEnv._reset = base_reset if st.footprint_memo else reset_without_memo
            clear_memo()
            clock.s.clear()
            with threadpool_limits(limits=os.cpu_count() if st.blas_per_core else args.threads, user_api="blas"):
                t = time.perf_counter()
                for pol in policies[name]:
                    res = evaluate_policy(pol, [task], "val", args.seeds, progress=False)
                    rows[name]["episodes"] += res[task]["n_episodes"]
                rows[name]["seconds"] += time.perf_counter() - t
            for part, sec in clock.s.items():
                rows[name]["parts"][part] = rows[name]["parts"].get(part, 0.0) + sec
    TabletopEnv._reset = base_reset
    print(f"tasks {args.tasks}, {args.seeds} val seeds x {args.checkpoints} policies per task, "
          f"threads {args.threads}, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| setting | episodes/s | seconds | policy s | reset s | step s | render s |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        r["episodes_per_s"] = r["episodes"] / r["seconds"]
        p = r["parts"]
        print(f"| {name} | {r['episodes_per_s']:.3f} | {r['seconds']:.1f} | {p.get('policy', 0):.1f} | "
              f"{p.get('reset', 0):.1f} | {p.get('step', 0):.1f} | {p.get('render', 0):.1f} |")
    ratio = rows["fast"]["episodes_per_s"] / rows["baseline"]["episodes_per_s"]
    blas = rows["fast"]["episodes_per_s"] / rows["fast, BLAS per core"]["episodes_per_s"]
    print(f"\nfast / baseline: {ratio:.2f}x episodes/s; fast / fast with the BLAS per core: {blas:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "load_average": os.getloadavg()[0],
                                               "settings": rows, "ratio": ratio,
                                               "blas_ratio": blas}, indent=1))


if __name__ == "__main__":
    main()
