"""Contact sheet of the tabletop tasks: first and last observation of one oracle demo per task.

    python scripts/tabletop_contact_sheet.py                       # -> docs/img/tabletop_tasks.png
    python scripts/tabletop_contact_sheet.py --out sheet.png --seed 10003 --split test

Each column pair is (first, last) colour observation (320 x 160, rows along y, columns along x),
titled with the task name and its first instruction.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from lavaman_rl import keys  # noqa: E402
from lavaman_rl.atomic import save_figure  # noqa: E402
from lavaman_rl.envs.tabletop import TASKS, TabletopEnv  # noqa: E402

OWN_TASKS = ["put-block-in-bowl", "stack-block-pyramid-seq", "towers-of-hanoi-seq",
             "packing-boxes-pairs", "assembling-kits-seq", "separating-piles"]


def first_last(task: str, split: str, seed: int):
    env = TabletopEnv(task, split=split)
    env.set_seed(seed)
    td = env.reset()
    first, instruction = td[keys.OBS_IMAGE].permute(1, 2, 0).numpy(), td[keys.INSTRUCTION]
    for _ in range(env.max_steps):
        td = env.step(td.update(env.oracle()))["next"]
        if td[keys.DONE].item():
            break
    last = td[keys.OBS_IMAGE].permute(1, 2, 0).numpy()
    total = env.total_reward
    env.close()
    return first, last, instruction, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/img/tabletop_tasks.png")
    ap.add_argument("--split", default="test")
    ap.add_argument("--seed", type=int, default=10001)
    ap.add_argument("--tasks", nargs="*", default=None,
                    help="task names (default: the six Ravens tasks plus any other registered)")
    args = ap.parse_args()
    tasks = args.tasks or OWN_TASKS + sorted(t for t in TASKS if t not in OWN_TASKS)
    cols = min(len(tasks), 8)
    rows = (len(tasks) + cols - 1) // cols
    fig, axes = plt.subplots(rows, 2 * cols, figsize=(2 * cols * 1.2, rows * 3.3), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for i, task in enumerate(tasks):
        first, last, instruction, total = first_last(task, args.split, args.seed)
        r, c = divmod(i, cols)
        for k, (img, tag) in enumerate(((first, "first"), (last, f"last, reward {total:.2f}"))):
            ax = axes[r, 2 * c + k]
            ax.imshow(img)
            ax.set_title(f"{task}\n{tag}" if k == 0 else tag, fontsize=5)
        axes[r, 2 * c].text(0, 335, "\n".join(textwrap.wrap(instruction, 34)), fontsize=4.5, va="top")
        print(f"{task}: {instruction!r} total reward {total:.3f}", flush=True)
    fig.tight_layout()
    out = Path(args.out)
    save_figure(fig, out, dpi=150)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
