"""Where a fine-tuning step's time goes: per-stage wall time of the affordance fine-tuning step.

    python benchmarks/finetune_step.py --demos runs/lift_demos/put-block-in-bowl --threads 1

One process, one machine load, the same batches for every variant. Stages of one step (the loop of
``lavaman_rl.train.affordance.finetune``): sampling the batch from the demonstrations, augmentation
(random rotation + shift of image, height map and labels), backbone forward (encoder + fusion +
decoder at the backbone's size), head forward split into the pick branch and the place branch (the
36-rotation expanded map, or CLIPort's transport), the loss, backward and the optimiser step. Forward
stages are timed with module hooks; the variants are: bf16 autocast and fp32 with the backbone trained,
and, in the precision the default ``amp=auto`` picks on this CPU: the full-resolution head (map stride 1,
the baseline), the half-resolution head (``map_stride=2``), a frozen backbone (no backbone backward),
the transport place head and, on a CPU with native bf16, fp32 (``--emulated-bf16`` adds bf16 where it
is emulated). The variants step in turn (one step of each, then the
next), so a change of machine load reaches all of them alike. Prints a markdown table of median
milliseconds per stage, the share of the step, samples/s and the speed-up over the baseline; ``--json``
writes the same numbers.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

import torch

from lavaman_rl import keys
from lavaman_rl.core.precision import autocast_dtype, cpu_has_bf16
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.affordance_samples import AffordanceDemos
from lavaman_rl.train.affordance import FinetuneConfig, _optimizer, affordance_loss, build_model
from lavaman_rl.train.augment import augment_batch
from lavaman_rl.threads import set_threads


class _Timer:
    """Forward wall time of named modules via pre/post hooks (accumulated per step)."""

    def __init__(self, modules: dict):
        self.ms: dict[str, float] = defaultdict(float)
        self._t: dict[str, float] = {}
        for name, fn in modules.items():
            fn.register_forward_pre_hook(lambda m, a, n=name: self._t.__setitem__(n, time.perf_counter()))
            fn.register_forward_hook(lambda m, a, o, n=name: self.ms.__setitem__(
                n, self.ms[n] + 1e3 * (time.perf_counter() - self._t[n])))


class _Variant:
    """One fine-tuning setting, stepped on its own model and optimiser: per-stage milliseconds of each step."""

    def __init__(self, init: str | None, demos: str, cfg: FinetuneConfig):
        self.cfg = cfg
        self.model = build_model(init, "tiny", image_size=(160, 80), freeze_backbone=cfg.freeze_backbone,
                                 model_overrides={"goal_residual": True}, **cfg.head_options())
        self.data = AffordanceDemos([DemoStore(demos)])
        self.opt = _optimizer(self.model, cfg)
        self.dtype = autocast_dtype(cfg.amp, torch.device("cpu"))
        self.gen = torch.Generator().manual_seed(0)  # the same batches and augmentations for every variant
        self.rows: list[dict] = []
        head = self.model.head
        self.timer = _Timer({"backbone forward": self.model.backbone})
        # pick / place branches of the head (methods, not modules): wrap them
        for name, attr in (("head pick", "pick_logits"), ("head place", "place_logits")):
            fn = getattr(head, attr)

            def wrapped(*a, _fn=fn, _n=name, **k):
                t = time.perf_counter()
                out = _fn(*a, **k)
                self.timer.ms[_n] += 1e3 * (time.perf_counter() - t)
                return out

            setattr(head, attr, wrapped)
        self.model.train()

    def step(self, keep: bool) -> None:
        cfg, gen, timer = self.cfg, self.gen, self.timer
        timer.ms.clear()
        rec: dict[str, float] = {}
        t = time.perf_counter()
        td = self.data.batch(torch.randint(len(self.data), (cfg.batch_size,), generator=gen).tolist())
        rec["batch sampling"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        img, hgt, (pp, qp), _ = augment_batch(td.get(keys.OBS_IMAGE), td.get(keys.OBS_HEIGHT),
                                              [td.get(keys.LABEL_PICK), td.get(keys.LABEL_PLACE)],
                                              cfg.max_angle, cfg.max_shift, generator=gen)
        td.set(keys.OBS_IMAGE, img)
        td.set(keys.OBS_HEIGHT, hgt)
        td.set(keys.LABEL_PICK, pp)
        td.set(keys.LABEL_PLACE, qp)
        td.set(keys.AFFORD_PICK_PIX, pp)
        rec["augmentation"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=self.dtype or torch.bfloat16, enabled=self.dtype is not None):
            self.model(td)
        fwd = 1e3 * (time.perf_counter() - t)
        rec.update(timer.ms)
        rec["head other"] = fwd - sum(timer.ms.values())
        t = time.perf_counter()
        l_pick, l_place = affordance_loss(td)
        loss = l_pick + l_place
        rec["loss"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        rec["backward"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        torch.nn.utils.clip_grad_norm_([p for g in self.opt.param_groups for p in g["params"]], cfg.grad_clip)
        self.opt.step()
        rec["optimiser"] = 1e3 * (time.perf_counter() - t)
        if keep:
            self.rows.append(rec)

    def median(self) -> dict[str, float]:
        return {k: statistics.median(r[k] for r in self.rows) for k in self.rows[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demos", required=True, help="one task's DemoStore directory")
    ap.add_argument("--init", default="tiny-tabletop", help="backbone: shipped name or save_lavaman dir")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--json", default=None, help="write the per-variant medians and ratios to this JSON file")
    ap.add_argument("--emulated-bf16", action="store_true",
                    help="also time bf16 on a CPU without native bf16 (emulated; skipped by default)")
    args = ap.parse_args()
    set_threads(args.threads)
    auto = "fp32" if autocast_dtype("auto", torch.device("cpu")) is None else "bf16"  # what amp=auto runs here
    other = "bf16" if auto == "fp32" else "fp32"
    bs = args.batch_size
    baseline = f"{auto} (default), map stride 1"
    settings = {
        baseline: FinetuneConfig(batch_size=bs),
        f"{auto} (default), map stride 2": FinetuneConfig(batch_size=bs, map_stride=2),
        f"{auto} (default), backbone frozen": FinetuneConfig(batch_size=bs, freeze_backbone=True),
        f"{auto} (default), transport place head": FinetuneConfig(batch_size=bs, place_head="transport"),
    }
    if cpu_has_bf16() or args.emulated_bf16:  # bf16 without native support is emulated: ~11x slower, minutes a step
        settings[f"{other}, map stride 1"] = FinetuneConfig(batch_size=bs, amp=other)
    variants = {name: _Variant(args.init, args.demos, cfg) for name, cfg in settings.items()}
    t0 = time.time()
    for i in range(args.warmup + args.steps):  # interleaved: every variant sees the same machine load
        for v in variants.values():
            v.step(keep=i >= args.warmup)
    results = {name: v.median() for name, v in variants.items()}
    stages = list(next(iter(results.values())))
    names = list(results)
    totals = {n: sum(results[n].values()) for n in names}
    print(f"threads {args.threads}, batch {bs}, median of {args.steps} interleaved steps (ms; share of the step); "
          f"native bf16 (AVX512-BF16 / AMX): {'yes' if cpu_has_bf16() else 'no'}, so amp=auto runs {auto}; "
          f"{time.time() - t0:.0f} s\n")
    print("| stage | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for s in stages:
        print(f"| {s} | " + " | ".join(f"{results[n][s]:.0f} ({100 * results[n][s] / totals[n]:.0f} %)" for n in names)
              + " |")
    print("| **step (ms)** | " + " | ".join(f"**{totals[n]:.0f}**" for n in names) + " |")
    print("| samples/s | " + " | ".join(f"{1e3 * bs / totals[n]:.2f}" for n in names) + " |")
    print(f"| × {baseline} | " + " | ".join(f"{totals[baseline] / totals[n]:.2f}" for n in names) + " |")
    if args.json:
        out = {"threads": args.threads, "batch_size": bs, "steps": args.steps, "native_bf16": cpu_has_bf16(),
               "baseline": baseline, "variants": {n: {"stages_ms": results[n], "step_ms": totals[n],
                                                      "samples_per_s": 1e3 * bs / totals[n],
                                                      "speedup": totals[baseline] / totals[n]} for n in names}}
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
