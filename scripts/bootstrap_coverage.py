"""Coverage of three bootstrap schemes for a paired difference in a 3-run study, by simulation.

    python scripts/bootstrap_coverage.py [--studies 200] [--reps 300]

Studies as in tests/test_study_stats.py (3 runs × 4 tasks × 40 Bernoulli episodes, a shared scene
effect, a run effect of SD ``run_sd``) with no true difference; for each scheme, the fraction of
studies whose 95 % interval holds 0:

- ``run-episode``: ``lavaman_rl.evaluate.study_stats.interval`` (runs, then episodes within runs);
- ``runs only``: rliable's ``StratifiedBootstrap`` on the per-run task means ``[R, T]``;
- ``rows only``: rliable's ``StratifiedBootstrap`` on (run, episode) rows ``[R·E, T]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from rliable import library as rly

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_study_stats import simulated_pair  # noqa: E402

from lavaman_rl.evaluate import study_stats  # noqa: E402


def rliable_interval(x: np.ndarray, reps: int, seed: int) -> list[float]:
    bs = rly.StratifiedBootstrap(x, seed=np.random.default_rng(seed))
    ci = bs.conf_int(lambda d: np.array([d.mean()]), reps=reps, size=0.95, method="percentile")
    return [float(ci[0, 0]), float(ci[1, 0])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--studies", type=int, default=200)
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args()
    print("| run SD (points) | run-episode | runs only | rows only |\n|---:|---:|---:|---:|")
    for run_sd in (0.0, 0.05, 0.10):
        rng = np.random.default_rng(0)
        hits = {"run-episode": 0, "runs only": 0, "rows only": 0}
        for i in range(args.studies):
            a, b = simulated_pair(rng, 0.0, run_sd=run_sd)
            d = a - b  # [R, T, E]
            ivs = {"run-episode": study_stats.interval(d, lambda x: float(x.mean()), args.reps, i),
                   "runs only": rliable_interval(d.mean(2), args.reps, i),
                   "rows only": rliable_interval(d.transpose(0, 2, 1).reshape(-1, d.shape[1]), args.reps, i)}
            for k, (lo, hi) in ivs.items():
                hits[k] += lo <= 0.0 <= hi
        print(f"| {100 * run_sd:.0f} | " + " | ".join(f"{100 * hits[k] / args.studies:.1f} %" for k in hits) + " |")


if __name__ == "__main__":
    main()
