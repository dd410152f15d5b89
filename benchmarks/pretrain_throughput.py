"""Pretraining throughput: samples/s and MFU of a full train step (forward, backward, AdamW).

Configs (224×224, batch 8, goal mask 0.95 unless changed): ``tiny``, ``b16`` and ``ref`` (the
reference implementation's registered model: 6 + 6 blocks at 768, decoder 4 × 512, 8 heads). MFU is
measured FLOPs per step (``torch.utils.flop_counter``) / step time / the matmul peak of the dtype
used, the peak measured in the same run (2048² matmuls). ``ref`` also runs in fp32 with the text
cache cleared every step (the reference's work per step) so the levers are measured side by side.

    python benchmarks/pretrain_throughput.py [--presets tiny,b16,ref] [--steps 3] [--out results.json]
    python benchmarks/pretrain_throughput.py --presets tiny --size 160,80 --batch 32 --threads 1 \
        --overrides '{"goal_residual": true, "changed_weight": 20.0}'     # the shipped tiny-tabletop run

``--dtypes auto`` (the default) runs bf16 autocast only where the CPU has native bf16 (AMX or
AVX512-BF16; elsewhere it is emulated, an order of magnitude slower, and its peak is not measured).

The reference implementation was measured on these 2-core machines at 1.1–1.5 samples/s
(fp32, same shapes); ratios below are against 1.3 samples/s, and against our own fp32 uncached run.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.core.precision import cpu_has_bf16
from lavaman_rl.modules import make_lavaman
from lavaman_rl.data.pairs import make_batch
from lavaman_rl.train.pretrain import param_groups
from lavaman_rl.threads import set_threads

REFERENCE_SAMPLES_PER_S = (1.1, 1.5)  # measured fp32 on this machine type (see docs/pretraining.md)


def matmul_peak(dtype: torch.dtype, n: int = 2048, reps: int = 6) -> float:
    """Best FLOP/s of an n×n matmul in ``dtype`` over ``reps`` tries."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best


def _inputs(batch: int, size: tuple[int, int], gen: torch.Generator):
    start = torch.randint(0, 256, (batch, 3, *size), dtype=torch.uint8, generator=gen)
    goal = torch.randint(0, 256, (batch, 3, *size), dtype=torch.uint8, generator=gen)
    colours, bowls = ["red", "green", "blue", "yellow"], ["brown", "gray", "purple", "white"]
    texts = [f"put the {colours[i % 4]} block in the {bowls[(i // 4) % 4]} bowl" for i in range(batch)]
    return start, goal, texts


def bench(preset: str, amp: bool, cache_text: bool, steps: int, batch: int, size, mask: float,
          overrides: dict | None = None) -> dict:
    torch.manual_seed(0)
    model = make_lavaman(preset, image_size=size, mask_ratio=mask, **(overrides or {}))
    model.train()
    opt = torch.optim.AdamW(param_groups(model, 0.05), lr=1e-4, betas=(0.9, 0.95))
    gen = torch.Generator().manual_seed(0)
    start, goal, texts = _inputs(batch, size, gen)

    def step():
        if not cache_text:
            model.text.clear_cache()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            loss = model.loss(make_batch(start, goal, texts))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss

    step()  # warm-up (fills the text cache when caching)
    with FlopCounterMode(display=False) as fc:
        step()
    flops = fc.get_total_flops()
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    dt = sorted(times)[len(times) // 2]
    n_train = sum(p.numel() for p in model.trainable_parameters())
    return {"preset": preset, "dtype": "bf16" if amp else "fp32", "text_cache": cache_text, "batch": batch,
            "image_size": list(size), "mask_ratio": mask, "step_s": dt, "samples_per_s": batch / dt,
            "gflop_per_step": flops / 1e9, "trainable_params_m": n_train / 1e6}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default="tiny,b16,ref")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--size", default="224,224")
    ap.add_argument("--mask", type=float, default=0.95)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    ap.add_argument("--dtypes", default="auto", help="auto (bf16 only with native bf16) | fp32 | bf16 | fp32,bf16")
    ap.add_argument("--overrides", default="{}", help="LavaManConfig fields as JSON, e.g. the shipped run's")
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    a = ap.parse_args(argv)
    if a.threads:
        set_threads(a.threads)
    size = tuple(int(s) for s in a.size.split(","))
    overrides = json.loads(a.overrides)
    dtypes = (["bf16", "fp32"] if cpu_has_bf16() else ["fp32"]) if a.dtypes == "auto" else a.dtypes.split(",")
    peaks = {d: matmul_peak(torch.float32 if d == "fp32" else torch.bfloat16) for d in dtypes}
    print(f"matmul peak 2048² ({torch.get_num_threads()} threads): "
          + ", ".join(f"{d} {v / 1e9:.0f} GFLOP/s" for d, v in peaks.items())
          + ("" if "bf16" in peaks else " (no native bf16 on this CPU: bf16 not run)"))
    runs = []
    for preset in a.presets.split(","):
        variants = [(d == "bf16", True) for d in dtypes]
        if preset == "ref" and "fp32" in dtypes:
            variants.append((False, False))  # the reference's work: fp32, text tower every step
        for amp, cache in variants:
            r = bench(preset, amp, cache, a.steps, a.batch, size, a.mask, overrides)
            r["mfu"] = r["gflop_per_step"] * 1e9 / r["step_s"] / peaks[r["dtype"]]
            runs.append(r)
            print(f"{preset:5s} {r['dtype']} text_cache={cache!s:5s}: {r['samples_per_s']:.2f} samples/s, "
                  f"{r['step_s']:.2f} s/step, {r['gflop_per_step']:.0f} GFLOP/step, MFU {100 * r['mfu']:.0f}%", flush=True)
    ref = [r for r in runs if r["preset"] == "ref"]
    base = next((r for r in ref if r["dtype"] == "fp32" and not r["text_cache"]), None)
    if base is not None:
        best = max(ref, key=lambda r: r["samples_per_s"])
        mid = sum(REFERENCE_SAMPLES_PER_S) / 2
        print(f"ref best ({best['dtype']}, cache={best['text_cache']}): {best['samples_per_s'] / base['samples_per_s']:.2f}x "
              f"our fp32 uncached run, {best['samples_per_s'] / mid:.2f}x the reference's {mid} samples/s "
              f"({best['samples_per_s'] / REFERENCE_SAMPLES_PER_S[1]:.2f}x–{best['samples_per_s'] / REFERENCE_SAMPLES_PER_S[0]:.2f}x "
              f"its 1.1–1.5 range); work {best['gflop_per_step']:.0f} vs the reference's ~806 GFLOP/step")
    if a.out:
        atomic_write_text(a.out, json.dumps({"peaks_flops": peaks, "threads": torch.get_num_threads(),
                                             "overrides": overrides, "runs": runs}, indent=1))
    return runs


if __name__ == "__main__":
    main()
