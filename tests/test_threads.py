"""One thread setting for torch and the BLAS under numpy/scipy (``lavaman_rl.threads``), and a policy
that leaves its network's mode as it found it."""

import os

import numpy as np
import pytest
import torch
from scipy.spatial import Delaunay
from threadpoolctl import threadpool_info, threadpool_limits

from lavaman_rl import keys
from lavaman_rl.threads import set_threads


@pytest.fixture
def restore_threads():
    torch_threads, env = torch.get_num_threads(), os.environ.get("OPENBLAS_NUM_THREADS")
    with threadpool_limits(limits=None):  # restores every BLAS pool on exit
        yield
    torch.set_num_threads(torch_threads)
    if env is None:
        os.environ.pop("OPENBLAS_NUM_THREADS", None)
    else:
        os.environ["OPENBLAS_NUM_THREADS"] = env


def test_set_threads_limits_torch_and_every_loaded_blas(restore_threads):
    Delaunay(np.random.default_rng(0).random((8, 2)))  # scipy's own OpenBLAS is loaded by now
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    assert blas, "numpy/scipy should have loaded a BLAS"
    set_threads(1)
    assert torch.get_num_threads() == 1
    assert {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"} == {1}
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"  # a BLAS loaded later, or a child process, reads this


def test_set_threads_rejects_zero():
    with pytest.raises(ValueError, match="threads"):
        set_threads(0)


def test_policy_runs_in_eval_mode_and_restores_the_mode():
    from lavaman_rl.envs.tabletop import TabletopEnv
    from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
    from lavaman_rl.train.affordance import build_model

    torch.manual_seed(0)
    model = build_model(None, "tiny", model_overrides={"fusion_block": "biattn", "fusion_attn_drop": 0.5})
    policy = AffordancePolicy(model)
    env = TabletopEnv("put-block-in-bowl", split="test")
    env.set_seed(10001)
    obs = env.reset()
    env.close()
    model.train()
    a = policy(obs.clone())
    assert model.training and model.backbone.training and model.head.training
    b = policy(obs.clone())  # dropout would make two training-mode calls differ
    assert torch.equal(a[keys.AFFORD_PICK], b[keys.AFFORD_PICK])
    model.eval()
    c = policy(obs.clone())
    assert not any(m.training for m in model.modules())
    assert torch.equal(a[keys.AFFORD_PICK], c[keys.AFFORD_PICK])
