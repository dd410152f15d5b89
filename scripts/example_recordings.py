"""Two small Rerun recordings made with the project's own code, for screenshots of the viewer layouts.

    python scripts/example_recordings.py /tmp/lavaman_rrd      # -> eval.rrd, pretext/pretext.rrd
    python scripts/screenshot_rrd.py /tmp/lavaman_rrd/eval.rrd docs/img/rerun_tabletop.png

* ``OUT/eval.rrd``: one put-block-in-bowl test episode (``--steps`` actions at most) of the shipped
  ``tiny-tabletop`` backbone with a freshly initialised affordance head (``--seed``), written by
  ``lavaman_rl.evaluate.tabletop.run_episode`` through ``TabletopRecorder``. The head is untrained, so
  its pick and place maps show the layout, not a skill; the predicted goal image is the shipped
  backbone's.
* ``OUT/pretext/pretext.rrd``: the pretext evaluation (``lavaman_rl.evaluate.pretext_metrics.evaluate_pretext``)
  of the shipped weights on the sub-goal pairs of ``--demos`` oracle put-block-in-bowl test episodes.

Both take a couple of minutes on 2 CPU cores; existing demonstrations under ``OUT/demos`` are reused.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import torch
from lavaman_rl.threads import set_threads


def tabletop_recording(out: Path, steps: int, seed: int, episode_seed: int) -> Path:
    from lavaman_rl.envs.tabletop import TabletopEnv
    from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
    from lavaman_rl.evaluate.tabletop import run_episode
    from lavaman_rl.train.affordance import build_model
    from lavaman_rl.viz.rerun_tabletop import TabletopRecorder

    torch.manual_seed(seed)
    policy = AffordancePolicy(build_model("tiny-tabletop"))
    env = TabletopEnv("put-block-in-bowl", split="test")
    path = out / "eval.rrd"
    rec = TabletopRecorder(path, app_id="lavaman_example_tabletop")
    try:
        res = run_episode(env, policy, episode_seed, rec, "lavaman", "put-block-in-bowl", max_steps=steps)
    finally:
        rec.close()
        env.close()
    print(f"tabletop episode (seed {episode_seed}): {res}; wrote {path}")
    return path


def pretext_recording(out: Path, demos: int) -> Path:
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.data.importers import pairs_from_demos
    from lavaman_rl.data.pairs import PairDataset, PairWriter
    from lavaman_rl.evaluate.pretext_metrics import evaluate_pretext
    from lavaman_rl.modules import load_lavaman

    store = collect_oracle_demos("put-block-in-bowl", "test", demos, out / "demos")
    pairs = out / "pairs"
    if not (pairs / "DONE").is_file():
        shutil.rmtree(pairs, ignore_errors=True)  # an interrupted write starts over
        with PairWriter(pairs) as w:
            pairs_from_demos(store, w, source="put_block_in_bowl")
        (pairs / "DONE").write_text("")
    ds = PairDataset(pairs)
    res = evaluate_pretext(load_lavaman("tiny-tabletop"), ds, out / "pretext", batch_size=4, seed=0,
                           grid_rows=min(len(ds), 3))
    print(f"pretext evaluation on {len(ds)} pairs: changed-patch MSE model {res['changed_model_mse']:.4f}, "
          f"copy-start {res['changed_copy_start_mse']:.4f}; wrote {out / 'pretext' / 'pretext.rrd'}")
    return out / "pretext" / "pretext.rrd"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path, help="output directory")
    ap.add_argument("--steps", type=int, default=3, help="actions of the tabletop episode at most")
    ap.add_argument("--seed", type=int, default=0, help="seed of the affordance head's initialisation")
    ap.add_argument("--episode-seed", type=int, default=10001, help="test seed of the tabletop episode")
    ap.add_argument("--demos", type=int, default=3,
                    help="oracle episodes whose sub-goal pairs the pretext evaluation uses")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    if args.steps < 1 or args.demos < 1:
        ap.error(f"--steps and --demos must be >= 1, got {args.steps} and {args.demos}")
    set_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    tabletop_recording(args.out, args.steps, args.seed, args.episode_seed)
    pretext_recording(args.out, args.demos)


if __name__ == "__main__":
    main()
