"""Train-step throughput of the LaVA-Man network on CPU, fp32 and bf16 autocast.

For each preset: samples/s of a full train step (forward, masked-patch loss, backward, AdamW step)
at 224×224, goal mask 0.95, and the achieved GFLOP/s (FLOPs of one step counted with
``torch.utils.flop_counter.FlopCounterMode``) as a fraction of the matmul GFLOP/s of the same dtype
measured in the same run. Text features come from the frozen MiniLM tower through the
per-instruction cache (warm after the first step, as in pre-training); presets with
``text_pad_features`` (``ref``, ``b16``) get 77 MiniLM tokens, as CLIP's 77 would be.

    python benchmarks/model_throughput.py            # tiny, ref, b16
    python benchmarks/model_throughput.py --quick    # short run
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import torch
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode

from lavaman_rl import keys
from lavaman_rl.modules import PRESETS, make_lavaman, make_text_encoder
from lavaman_rl.threads import set_threads
from pretrain_throughput import matmul_peak  # benchmarks/ is on sys.path when run as a script

INSTRUCTIONS = ["put the red block in the green bowl", "pack the yellow toy into the brown box",
                "stack the blue block on the red block", "move the mug to the left of the plate"]


def matmul_gflops(dtype: torch.dtype) -> float:
    return matmul_peak(dtype, reps=5) / 1e9


def make_batch(b: int, size: tuple[int, int], g: torch.Generator) -> TensorDict:
    h, w = size
    img = lambda: torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=g)  # noqa: E731
    return TensorDict({keys.OBS_IMAGE: img(), keys.GOAL_IMAGE: img(),
                       keys.INSTRUCTION: [INSTRUCTIONS[i % len(INSTRUCTIONS)] for i in range(b)]}, batch_size=[b])


def bench(preset: str, text, batch: int, steps: int, bf16: bool, size=(224, 224)) -> dict:
    torch.manual_seed(0)
    model = make_lavaman(preset, text_encoder=text, image_size=size)
    model.masker.generator = torch.Generator().manual_seed(0)
    model.train()
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(0)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model.loss(make_batch(batch, size, g))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()  # warm-up: fills the text cache, allocator, kernels
    with FlopCounterMode(display=False) as fc:
        step()
    flops = fc.get_total_flops()
    times, cpu = [], []
    for _ in range(steps):
        t, c = time.perf_counter(), time.process_time()
        step()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    sec = statistics.median(times)
    n_train = sum(p.numel() for p in model.trainable_parameters())
    return dict(preset=preset, dtype="bf16" if bf16 else "fp32", batch=batch, steps=steps, sec_per_step=sec, cpu_sec_per_step=statistics.median(cpu),
                samples_per_s=batch / sec, gflop_per_step=flops / 1e9, gflops=flops / sec / 1e9,
                trainable_params=n_train)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps, smaller b16/ref batch")
    ap.add_argument("--presets", default="tiny,ref,b16")
    ap.add_argument("--threads", type=int, default=os.cpu_count(),
                    help="torch threads; on a shared, busy machine 1 avoids oversubscription stalls")
    ap.add_argument("--out", default=None, help="append results as JSON lines to this file")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    texts = {}  # one MiniLM tower per padding mode, shared by the presets
    mm = {"fp32": matmul_gflops(torch.float32), "bf16": matmul_gflops(torch.bfloat16)}
    rows = []
    for preset in args.presets.split(","):
        big = preset in ("b16", "ref", "small")
        batch = (2 if args.quick else 8) if big else 8
        steps = (1 if args.quick else 2) if big else (3 if args.quick else 10)
        pad = PRESETS[preset].get("text_pad_features", False)
        text = texts.setdefault(pad, make_text_encoder("minilm", pad_features=pad))
        for bf16 in (False, True):
            r = bench(preset, text, batch, steps, bf16)
            rows.append(r)
            print(json.dumps(r), file=sys.stderr, flush=True)
    # matmul once more at the end: the machine is shared; fractions use the better of the two
    mm_end = {"fp32": matmul_gflops(torch.float32), "bf16": matmul_gflops(torch.bfloat16)}
    for r in rows:
        r["matmul_gflops"] = max(mm[r["dtype"]], mm_end[r["dtype"]])
        r["frac_of_matmul"] = r["gflops"] / r["matmul_gflops"]
    print(f"\nthreads={args.threads}  load average {os.getloadavg()[0]:.1f}  224x224, goal mask 0.95, train step = fwd+loss+bwd+AdamW")
    print(f"matmul 2048^2 GFLOP/s: fp32 {mm['fp32']:.0f} (end {mm_end['fp32']:.0f}), "
          f"bf16 {mm['bf16']:.0f} (end {mm_end['bf16']:.0f})")
    hdr = f"{'preset':<6} {'params':>8} {'dtype':<5} {'batch':>5} {'s/step':>7} {'cpu-s':>7} {'samples/s':>9} {'GFLOP/step':>10} {'GFLOP/s':>8} {'of matmul':>9}"
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['preset']:<6} {r['trainable_params'] / 1e6:>7.1f}M {r['dtype']:<5} {r['batch']:>5} "
              f"{r['sec_per_step']:>7.2f} {r['cpu_sec_per_step']:>7.2f} {r['samples_per_s']:>9.2f} {r['gflop_per_step']:>10.1f} "
              f"{r['gflops']:>8.1f} {r['frac_of_matmul']:>9.1%}")
    for p in dict.fromkeys(r["preset"] for r in rows):
        f32 = next(r for r in rows if r["preset"] == p and r["dtype"] == "fp32")
        b16 = next(r for r in rows if r["preset"] == p and r["dtype"] == "bf16")
        print(f"{p}: bf16/fp32 speed-up {b16['samples_per_s'] / f32['samples_per_s']:.2f}x")
    if args.out:
        with open(args.out, "a") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
