"""Where a fine-tuning step's time goes: per-stage wall time of the affordance fine-tuning step.

    python benchmarks/finetune_step.py --demos runs/lift_demos/put-block-in-bowl --threads 1

One process, one machine load, the same batches for every variant. Stages of one step (the loop of
``lavaman_rl.train.affordance.finetune``): sampling the batch from the demonstrations, augmentation
(random rotation + shift of image, height map and labels), backbone forward (encoder + fusion +
decoder at the backbone's size), head forward split into the pick branch and the place branch (the
36-rotation expanded map, or CLIPort's transport), the loss, backward and the optimiser step. Forward
stages are timed with module hooks; the variants are: bf16 autocast and fp32 with the backbone trained,
and, in the precision the default ``amp=auto`` picks on this CPU, a frozen backbone (no backbone
backward) and the transport place head. Prints a markdown table of median milliseconds per stage and
the share of the step.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import torch

from lavaman_rl import keys
from lavaman_rl.core.precision import autocast_dtype, cpu_has_bf16
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.train.affordance import AffordanceDemos, FinetuneConfig, _optimizer, affordance_loss, build_model
from lavaman_rl.train.augment import augment_batch


class _Timer:
    """Forward wall time of named modules via pre/post hooks (accumulated per step)."""

    def __init__(self, modules: dict):
        self.ms: dict[str, float] = defaultdict(float)
        self._t: dict[str, float] = {}
        for name, fn in modules.items():
            fn.register_forward_pre_hook(lambda m, a, n=name: self._t.__setitem__(n, time.perf_counter()))
            fn.register_forward_hook(lambda m, a, o, n=name: self.ms.__setitem__(
                n, self.ms[n] + 1e3 * (time.perf_counter() - self._t[n])))


def profile(init: str | None, demos: str, cfg: FinetuneConfig, steps: int, warmup: int, place_head: str) -> dict:
    model = build_model(init, "tiny", image_size=(160, 80), freeze_backbone=cfg.freeze_backbone,
                        model_overrides={"goal_residual": True}, place_head=place_head)
    data = AffordanceDemos([DemoStore(demos)])
    opt = _optimizer(model, cfg)
    head = model.head
    timer = _Timer({"backbone forward": model.backbone})
    # pick / place branches of the head (methods, not modules): wrap them
    for name, attr in (("head pick", "pick_logits"), ("head place", "place_logits")):
        fn = getattr(head, attr)

        def wrapped(*a, _fn=fn, _n=name, **k):
            t = time.perf_counter()
            out = _fn(*a, **k)
            timer.ms[_n] += 1e3 * (time.perf_counter() - t)
            return out

        setattr(head, attr, wrapped)
    gen = torch.Generator().manual_seed(0)
    rows: list[dict] = []
    model.train()
    for i in range(warmup + steps):
        timer.ms.clear()
        rec: dict[str, float] = {}
        t = time.perf_counter()
        td = data.batch(torch.randint(len(data), (cfg.batch_size,), generator=gen).tolist())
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
        dtype = autocast_dtype(cfg.amp, torch.device("cpu"))
        with torch.autocast("cpu", dtype=dtype or torch.bfloat16, enabled=dtype is not None):
            model(td)
        fwd = 1e3 * (time.perf_counter() - t)
        rec.update(timer.ms)
        rec["head other"] = fwd - sum(timer.ms.values())
        t = time.perf_counter()
        l_pick, l_place = affordance_loss(td)
        loss = l_pick + l_place
        rec["loss"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        rec["backward"] = 1e3 * (time.perf_counter() - t)
        t = time.perf_counter()
        torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], cfg.grad_clip)
        opt.step()
        rec["optimiser"] = 1e3 * (time.perf_counter() - t)
        if i >= warmup:
            rows.append(rec)
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demos", required=True, help="one task's DemoStore directory")
    ap.add_argument("--init", default="tiny-tabletop", help="backbone: shipped name or save_lavaman dir")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch-size", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    auto = "fp32" if autocast_dtype("auto", torch.device("cpu")) is None else "bf16"  # what amp=auto runs here
    variants = {
        "bf16, backbone trained": (FinetuneConfig(batch_size=args.batch_size, amp="bf16"), "expanded"),
        "fp32, backbone trained": (FinetuneConfig(batch_size=args.batch_size, amp="fp32"), "expanded"),
        f"{auto} (default), backbone frozen": (FinetuneConfig(batch_size=args.batch_size, freeze_backbone=True),
                                               "expanded"),
        f"{auto} (default), transport place head": (FinetuneConfig(batch_size=args.batch_size,
                                                                   place_head="transport"), "transport"),
    }
    results = {name: profile(args.init, args.demos, cfg, args.steps, args.warmup, ph)
               for name, (cfg, ph) in variants.items()}
    stages = list(next(iter(results.values())))
    names = list(results)
    print(f"threads {args.threads}, batch {args.batch_size}, median of {args.steps} steps (ms; share of the step); "
          f"native bf16 (AVX512-BF16 / AMX): {'yes' if cpu_has_bf16() else 'no'}, so amp=auto runs {auto}\n")
    print("| stage | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    totals = {n: sum(results[n].values()) for n in names}
    for s in stages:
        print(f"| {s} | " + " | ".join(f"{results[n][s]:.0f} ({100 * results[n][s] / totals[n]:.0f} %)" for n in names)
              + " |")
    print("| **step** | " + " | ".join(f"**{totals[n]:.0f}**" for n in names) + " |")


if __name__ == "__main__":
    main()
