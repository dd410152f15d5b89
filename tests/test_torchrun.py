"""Pretraining under torchrun (2 CPU processes, gloo): the recipe's ranks end with identical weights,
a run killed after a checkpoint resumes from it and reaches the final step, and the samplers give
the ranks disjoint shares of each epoch."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from torch.utils.data import DistributedSampler

from lavaman_rl.data.pairs import MixtureSampler, PairDataset, PairWriter
from lavaman_rl.train.pretrain import _epoch_batches

REPO = Path(__file__).resolve().parents[1]
TORCHRUN = Path(sys.executable).with_name("torchrun")
STEPS, CKPT_EVERY = 40, 4
COLORS = ("red", "green", "blue")


def write_pairs(root: Path, n: int = 32, size: int = 32) -> None:
    """Two sources of synthetic pairs: a coloured bar moves left or right as the instruction says."""
    g = torch.Generator().manual_seed(0)
    with PairWriter(root, shard_size=8) as w:
        for i in range(n):
            c, x = int(torch.randint(0, 3, (1,), generator=g)), int(torch.randint(8, size - 12, (1,), generator=g))
            d = ("left", "right")[i % 2]
            x2 = x - 6 if d == "left" else x + 6
            s = torch.full((3, size, size), 30, dtype=torch.uint8)
            t = s.clone()
            s[c, 8:16, x:x + 4] = 250
            t[c, 8:16, x2:x2 + 4] = 250
            w.add(s, t, f"move the {COLORS[c]} bar {d}", ("synth_a", "synth_b")[i % 4 == 0])


def recipe_cmd(pairs: Path, out: Path, *extra: str) -> list[str]:
    return [str(TORCHRUN), "--standalone", "--nproc_per_node=2", str(REPO / "recipes" / "pretrain_goal_image.py"),
            f"out={out}", f"data.pairs={pairs}", "pretrain.val_fraction=0.2", "pretrain.preset=tiny", "pretrain.image_size=[32,32]",
            "pretrain.batch_size=2", f"pretrain.steps={STEPS}", "pretrain.warmup_steps=2", "pretrain.base_lr=0.128",
            "pretrain.log_every=1", "pretrain.eval_every=20", "pretrain.viz_every=40", f"pretrain.save_every={CKPT_EVERY}",
            "pretrain.keep_last=2", "pretrain.amp=fp32", "pretrain.eval_batches=1", "pretrain.threads=1", *extra]


def env() -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1")


def launch(pairs: Path, out: Path, *extra: str) -> subprocess.Popen:
    """torchrun in its own process group (so the launcher and its workers can be killed together)."""
    log = open(out.parent / f"{out.name}.log", "ab")
    return subprocess.Popen(recipe_cmd(pairs, out, *extra), cwd=REPO, env=env(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def finish(proc: subprocess.Popen, out: Path, timeout: float = 900) -> None:
    try:
        rc = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 0, (out.parent / f"{out.name}.log").read_text()[-3000:]


def losses(out: Path) -> dict[int, float]:
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines() if x.strip()]
    steps = [r["step"] for r in rows if "loss" in r]
    assert len(steps) == len(set(steps)), f"steps logged twice: {steps}"
    return {r["step"]: r["loss"] for r in rows if "loss" in r}


@pytest.fixture(scope="module")
def pairs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pairs")
    write_pairs(root)
    return root


@pytest.fixture(scope="module")
def full_run(pairs, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "full"
    finish(launch(pairs, out), out)
    return out


def test_two_ranks_end_with_identical_weights(full_run):
    summary = json.loads((full_run / "summary.json").read_text())
    assert summary["finished"] and summary["step"] == STEPS and summary["world_size"] == 2
    assert json.loads((full_run / "run.json").read_text())["world_size"] == 2
    last = f"step_{STEPS:08d}"
    w0 = load_file(str(full_run / "checkpoints" / last / "model.safetensors"))
    w1 = load_file(str(full_run / "checkpoints" / "rank1" / last / "model.safetensors"))
    assert w0.keys() == w1.keys() and len(w0) > 10
    for k in w0:  # gradients were averaged over the ranks
        assert torch.equal(w0[k], w1[k]), k
    before = load_file(str(full_run / "checkpoints" / f"step_{STEPS - CKPT_EVERY:08d}" / "model.safetensors"))
    assert any(not torch.equal(before[k], w0[k]) for k in w0)  # and they were being trained
    assert sorted(losses(full_run)) == list(range(1, STEPS + 1))  # rank 0 logs every step once


@pytest.mark.slow
def test_killed_launcher_resumes_from_its_checkpoint(pairs, full_run, tmp_path):
    out = tmp_path / "killed"
    proc = launch(pairs, out)
    latest = out / "checkpoints" / "latest"
    while proc.poll() is None and not latest.is_file():
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the launcher and both workers, as a lost node
    proc.wait()
    assert not (out / "summary.json").exists(), "the run ended before it could be killed"
    step = int(latest.read_text().strip()[5:])
    assert 0 < step < STEPS
    finish(launch(pairs, out), out)  # the same command again
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] and summary["step"] == STEPS
    resumed = sorted(p.name for p in out.glob("pretrain_resume_*.rrd"))
    assert resumed and int(resumed[0][len("pretrain_resume_"):-4]) >= step  # not from step 0
    a, b = losses(full_run), losses(out)
    assert sorted(b) == list(range(1, STEPS + 1))
    for k in range(1, STEPS + 1):  # the data order and the masks continue where they stopped
        assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-6), (k, a[k], b[k])


@pytest.mark.slow
def test_ranks_resume_from_the_newest_step_they_all_have(pairs, full_run, tmp_path):
    """Killed while rank 0 was still evaluating: rank 1 saved step 8, rank 0 only step 4. Both resume
    from step 4 (each from its own ``latest`` would put the ranks 4 steps apart)."""
    out = tmp_path / "uneven"
    finish(launch(pairs, out, "pretrain.stop_after=8"), out)
    ck = out / "checkpoints"
    shutil.rmtree(ck / "step_00000008")
    (ck / "latest").write_text("step_00000004\n")
    assert (ck / "rank1" / "latest").read_text().strip() == "step_00000008"
    finish(launch(pairs, out), out)
    assert (out / "pretrain_resume_00000004.rrd").is_file()
    a, b = losses(full_run), losses(out)
    assert sorted(b) == list(range(1, STEPS + 1))
    for k in range(1, STEPS + 1):
        assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-6), (k, a[k], b[k])


def test_ranks_see_disjoint_shares_of_an_epoch(pairs):
    ds = PairDataset(pairs, image_size=(32, 32))
    batch = 2
    for epoch in (0, 3):
        ranks = [sum(_epoch_batches(DistributedSampler(ds, num_replicas=2, rank=r, shuffle=True, seed=0, drop_last=True),
                                    epoch, batch, 0), []) for r in (0, 1)]
        assert len(ranks[0]) == len(ranks[1]) == len(ds) // 2
        assert not set(ranks[0]) & set(ranks[1])  # no pair on both ranks
        assert len(set(ranks[0]) | set(ranks[1])) == len(ds)
    # weighted mixing draws with replacement: the ranks take alternate positions of one shared draw
    w = {"synth_a": 1.0, "synth_b": 1.0}
    one = list(MixtureSampler(ds, w, num_samples=32, rank=0, world_size=1, seed=5))
    two = [list(MixtureSampler(ds, w, num_samples=32, rank=r, world_size=2, seed=5)) for r in (0, 1)]
    assert two[0] == one[0::2] and two[1] == one[1::2]
    # and the resumed skip drops exactly the batches already seen
    full = _epoch_batches(DistributedSampler(ds, num_replicas=2, rank=1, shuffle=True, seed=0, drop_last=True), 2, batch, 0)
    assert _epoch_batches(DistributedSampler(ds, num_replicas=2, rank=1, shuffle=True, seed=0, drop_last=True),
                          2, batch, 3) == full[3:]
