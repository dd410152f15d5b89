"""One short run of every trainer and evaluator on a device, with its throughput (for a machine with
a GPU; on a CPU-only machine ``--device cpu`` runs the same code path).

    python scripts/gpu_check.py --device cuda [--steps 20] [--json out.json]

Data are generated here: 12 oracle put-block-in-bowl episodes from the pretraining seed range for the
pretraining pairs, 2 train-split demonstrations for fine-tuning, random frozen features for BC, and
an OCID-Ref-format set of coloured squares for grounding. Prints a markdown table (trainer, device,
precision, steps, samples/s) and writes the rows as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def timed(fn) -> float:
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    t = time.perf_counter()
    fn()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    return time.perf_counter() - t


def pretraining(root: Path, device: str, steps: int) -> dict:
    from lavaman_rl.train.pretrain import PretrainConfig, pretrain
    from lavaman_rl.data.sim_pairs import generate_sim_pairs

    generate_sim_pairs(root / "pairs", root / "pair_demos", {"put-block-in-bowl": 12})  # ~18 pairs
    cfg = PretrainConfig(preset="tiny", image_size=(160, 80), steps=steps, batch_size=8, warmup_steps=1,
                         eval_every=steps, viz_every=steps, save_every=steps, log_every=1, device=device,
                         val_fraction=0.25, model_overrides={"goal_residual": True})
    s = timed(lambda: pretrain(cfg, root / "pairs", root / "pretrain"))
    return {"trainer": "pretraining (tiny, batch 8)", "steps": steps, "samples_per_s": steps * 8 / s}


def finetuning(root: Path, device: str, steps: int) -> dict:
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.data.affordance_samples import AffordanceDemos
    from lavaman_rl.train.affordance import FinetuneConfig, build_model, finetune

    store = collect_oracle_demos("put-block-in-bowl", "train", 2, root / "demos" / "put-block-in-bowl", progress=False)
    cfg = FinetuneConfig(steps=steps, save_every=steps, batch_size=8, warmup_steps=1, device=device)
    model = build_model("tiny-tabletop")
    s = timed(lambda: finetune(model, AffordanceDemos([store]), cfg, root / "finetune", progress=False))
    return {"trainer": "fine-tuning (tiny-tabletop, batch 8)", "steps": steps, "samples_per_s": steps * 8 / s}


def tabletop_evaluation(root: Path, device: str) -> dict:
    from lavaman_rl.evaluate.tabletop import evaluate_checkpoint

    ckpt = sorted((root / "finetune" / "checkpoints").glob("step_*"))[-1]
    n = 4
    s = timed(lambda: evaluate_checkpoint(ckpt, ["put-block-in-bowl"], "val", n, progress=False, device=device))
    return {"trainer": "tabletop evaluation (put-block-in-bowl)", "steps": n, "samples_per_s": n / s}


def bc(device: str, steps: int) -> dict:
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    from lavaman_rl import keys
    from lavaman_rl.train.bc import BCConfig, train_bc

    g = torch.Generator().manual_seed(0)
    data = TensorDict({"features": torch.randn(512, 384, generator=g), keys.ACTION: torch.randn(512, 9, generator=g)}, [512])
    net = torch.nn.Sequential(torch.nn.Linear(384, 256), torch.nn.ReLU(), torch.nn.Linear(256, 9))
    policy = TensorDictModule(net, in_keys=["features"], out_keys=[keys.ACTION])
    cfg = BCConfig(steps=steps, batch_size=32, eval_every=steps, log_every=steps, device=device)
    s = timed(lambda: train_bc(policy, data, cfg))
    return {"trainer": "BC (MLP on frozen features, batch 32)", "steps": steps, "samples_per_s": steps * 32 / s}


def grounding(root: Path, device: str, steps: int) -> dict:
    from lavaman_rl.data.grounding import OCIDRefDataset, write_ocidref
    from lavaman_rl.modules import make_lavaman
    from lavaman_rl.train.grounding import GroundingConfig, train_grounding

    rng = np.random.default_rng(0)
    examples, images = [], {}
    for i in range(16):
        img = np.full((48, 64, 3), 200, np.uint8)
        rel = f"scenes/train/{i:04d}.png"
        x, y = int(rng.integers(0, 48)), int(rng.integers(0, 32))
        img[y:y + 16, x:x + 16] = (220, 40, 40)
        examples.append({"scene_path": rel, "sentence": "the red square", "bbox": [x, y, x + 16, y + 16], "take_id": 1})
        images[rel] = img
    write_ocidref(root / "ocid", "train", examples, images)
    train = OCIDRefDataset(root / "ocid", "train", image_size=(48, 64))
    model = make_lavaman("tiny", image_size=(48, 64), patch_size=8)
    cfg = GroundingConfig(steps=steps, batch_size=8, freeze_backbone=False, device=device)
    s = timed(lambda: train_grounding(model, train, cfg))
    return {"trainer": "grounding (backbone fine-tuned, batch 8)", "steps": steps, "samples_per_s": steps * 8 / s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    from lavaman_rl.core.device import resolve_device
    from lavaman_rl.core.precision import autocast_dtype

    device = resolve_device(args.device)
    precision = "bf16" if autocast_dtype("auto", device) else "fp32"
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for run in (lambda: pretraining(root, str(device), args.steps), lambda: finetuning(root, str(device), args.steps),
                    lambda: tabletop_evaluation(root, str(device)), lambda: bc(str(device), args.steps),
                    lambda: grounding(root, str(device), args.steps)):
            row = run()
            rows.append({**row, "device": name, "precision": precision})
            print(f"{row['trainer']}: {row['samples_per_s']:.1f} /s", flush=True)
    print("\n| trainer | device | precision | steps | samples (episodes) / s |\n|---|---|---|---:|---:|")
    for r in rows:
        print(f"| {r['trainer']} | {r['device']} | {r['precision']} | {r['steps']} | {r['samples_per_s']:.1f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
