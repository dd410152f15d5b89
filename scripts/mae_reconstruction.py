"""How well a masked-autoencoder backbone (``pretrain.pretext=mae``) rebuilds held-out images.

    python scripts/mae_reconstruction.py --ckpt tiny-tabletop-mae --pairs runs/tt3/data/pairs_heldout

Every held-out pair's start image with ``--ratio`` of its patches hidden in both branches (seeded
masks, the same for any backbone): the MSE over hidden patches (in the goal head's target space) of
the backbone's reconstruction, against filling every hidden patch with the image's mean visible
patch. Prints one line and, with ``--out``, writes it as JSON.
"""

from __future__ import annotations

import argparse
import json

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.pairs import PairDataset
from lavaman_rl.evaluate.pretext_metrics import mae_reconstruction
from lavaman_rl.modules import load_lavaman
from lavaman_rl.threads import set_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", required=True, help="shipped name or save_lavaman directory")
    ap.add_argument("--pairs", required=True, help="held-out pair root (PairWriter format)")
    ap.add_argument("--ratio", type=float, default=0.75)
    ap.add_argument("--out", default=None, help="write the result as JSON here")
    args = ap.parse_args()
    set_threads(1)
    model = load_lavaman(args.ckpt).eval()
    res = {"ckpt": args.ckpt, **mae_reconstruction(model, PairDataset(args.pairs, image_size=tuple(model.config.image_size)),
                                              args.ratio)}
    print(f"{res['n_images']} held-out start images, {100 * args.ratio:.0f} % hidden: hidden-patch MSE "
          f"{res['mae_mse']:.4f}, mean-visible-patch fill {res['fill_mse']:.4f} ({100 * res['gain']:.1f} % below)")
    if args.out:
        atomic_write_text(args.out, json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
