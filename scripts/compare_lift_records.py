"""Two settings of the same lift-study cells, compared paired: per task and on average, each setting's
test score and the difference, from the committed records alone.

    python scripts/compare_lift_records.py \
        --a docs/results/lift_study --a-name "map stride 2" \
        --b docs/results/map_stride_check/full_resolution --b-name "map stride 1" \
        --backbone scratch --tasks put-block-in-bowl packing-objects-seq packing-objects-inter-seq

Cells are matched by (task, run) under ``<n>demos/<backbone>/``; both must have trained on the same
demonstrations and been tested on the same seeds (``lift_study.summarise_records`` checks it). The
statistics are ``lavaman_rl.evaluate.study_stats``' (rliable: run-episode bootstrap, paired difference,
P(improvement)). Prints the markdown table; ``--json`` writes the numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lavaman_rl.atomic import read_json
from lavaman_rl.studies.lift_study import markdown, summarise_records


def records(root: Path, n_demos: int, backbone: str, tasks: list[str]) -> dict:
    """``{(task, run): record}`` of every record under ``root/<n>demos/<backbone>/<task>/run<r>.json``."""
    out = {}
    for task in tasks:
        for path in sorted((root / f"{n_demos}demos" / backbone / task).glob("run*.json")):
            out[task, int(path.stem[3:])] = read_json(path, "cell record")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", required=True, type=Path)
    ap.add_argument("--b", required=True, type=Path, help="the baseline setting")
    ap.add_argument("--a-name", default="a")
    ap.add_argument("--b-name", default="b")
    ap.add_argument("--backbone", default="scratch")
    ap.add_argument("--n-demos", type=int, default=10)
    ap.add_argument("--tasks", nargs="+", required=True)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    recs = {args.a_name: records(args.a, args.n_demos, args.backbone, args.tasks),
            args.b_name: records(args.b, args.n_demos, args.backbone, args.tasks)}
    for name, r in recs.items():
        if not r:
            raise SystemExit(f"{name}: no records of {args.n_demos}demos/{args.backbone} for {args.tasks}")
    res = summarise_records(recs, [args.a_name, args.b_name], args.tasks, baseline=args.b_name)
    res.pop("targets", None)
    print(markdown(res))
    ta, tb = (next(iter(recs[n].values()))["train"] for n in (args.a_name, args.b_name))
    differ = {k: (ta.get(k), tb.get(k)) for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k) and k != "seed"}
    print(f"{len(recs[args.a_name])} and {len(recs[args.b_name])} records; fine-tuning settings that differ "
          f"({args.a_name}, {args.b_name}): {differ}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
