"""Milliseconds per tabletop action (pick + place) of the affordance policy on CPU.

    python benchmarks/affordance_latency.py [--presets tiny small b16] [--repeats 10] [--threads 2]
    python benchmarks/affordance_latency.py --presets tiny --place-head transport

One action = the full policy on one 320×160 observation: backbone (goal fully masked), the pick map,
the pick-conditioned 36-rotation place map (``--place-head``: the expanded map or CLIPort's
transport), argmaxes and pixel → pose. The instruction's text tokens are cached after the first call
(an episode repeats its instruction); the uncached text encoding is reported separately. ``tiny`` is
timed as the CPU default (``recipes/config/backbone/tiny_cpu.yaml``: patch 16 on the 160×80 map), at
patch 8 on the 160×80 map and at patch 16 on the full map; ``small`` and ``b16`` at patch 16 on the
full map (b16 with the offline MiniLM text encoder; its CLIP tokens are not available offline).
Target: <= 100 ms for ``small``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
from tensordict import TensorDict


from lavaman_rl import keys
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.train.affordance import build_model
from lavaman_rl.threads import set_threads

CONFIGS = {
    "tiny": [("tiny (CPU default: patch 16, 160x80)", (160, 80), {"goal_residual": True}),
             ("tiny (patch 8, 160x80)", (160, 80), {"patch_size": 8}), ("tiny (patch 16, 320x160)", (320, 160), {})],
    "small": [("small (patch 16, 320x160)", (320, 160), {})],
    "b16": [("b16 (patch 16, 320x160)", (320, 160), {})],
}


def _obs(g: torch.Generator) -> TensorDict:
    return TensorDict({
        keys.OBS_IMAGE: torch.randint(0, 256, (3, 320, 160), dtype=torch.uint8, generator=g),
        keys.OBS_HEIGHT: torch.rand(1, 320, 160, generator=g) * 0.1,
        keys.INSTRUCTION: "put the red blocks in a green bowl",
    }, batch_size=[])


def time_policy(policy: AffordancePolicy, repeats: int) -> float:
    g = torch.Generator().manual_seed(0)
    policy(_obs(g))  # warm-up (also fills the text cache)
    ts = []
    for _ in range(repeats):
        td = _obs(g)
        t0 = time.perf_counter()
        policy(td)
        ts.append(time.perf_counter() - t0)
    return 1000 * statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "b16"], choices=sorted(CONFIGS))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--place-head", default="expanded", choices=["expanded", "transport"])
    args = ap.parse_args()
    set_threads(args.threads)
    rows = []
    for preset in args.presets:
        for name, size, over in CONFIGS[preset]:
            model = build_model(None, preset, "minilm", size, model_overrides=over, place_head=args.place_head)
            params = sum(p.numel() for p in model.parameters() if p.requires_grad) / 1e6
            fp32 = time_policy(AffordancePolicy(model), args.repeats)
            bf16 = time_policy(AffordancePolicy(model, bf16=True), args.repeats)
            text = model.backbone.text
            text.clear_cache()
            t0 = time.perf_counter()
            text.encode(["put the blue blocks in a yellow bowl"])
            text_ms = 1000 * (time.perf_counter() - t0)
            rows.append({"model": name, "params_M": round(params, 2), "fp32_ms": round(fp32, 1),
                         "bf16_ms": round(bf16, 1), "text_uncached_ms": round(text_ms, 1)})
            del model
    print(f"threads={args.threads}, place head {args.place_head}, median of {args.repeats} actions (pick + place), batch 1")
    print("| model | trainable params (M) | fp32 ms/action | bf16 ms/action | + new instruction (ms) |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['model']} | {r['params_M']} | {r['fp32_ms']} | {r['bf16_ms']} | {r['text_uncached_ms']} |")
    small = [r for r in rows if r["model"].startswith("small")]
    if small:
        best = min(small[0]["fp32_ms"], small[0]["bf16_ms"])
        print(f"small: {best} ms/action (target <= 100 ms): {'met' if best <= 100 else 'not met'}")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
