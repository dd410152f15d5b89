"""One device helper for every trainer and evaluator: auto picks CUDA only when present, a bad name or
a missing GPU is an error naming the setting, and each trainer's config reaches it."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from lavaman_rl import keys
from lavaman_rl.core.device import resolve_device, to_device
from lavaman_rl.train.affordance import FinetuneConfig
from lavaman_rl.train.bc import BCConfig, train_bc
from lavaman_rl.train.grounding import GroundingConfig
from lavaman_rl.train.pretrain import PretrainConfig

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the CPU-only behaviour")


def test_auto_is_cuda_exactly_when_present():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device(None) == resolve_device("auto") and resolve_device("cpu") == torch.device("cpu")


def test_bad_names_are_errors():
    with pytest.raises(ValueError, match="'gpu'"):
        resolve_device("gpu")


@no_cuda
def test_cuda_without_a_gpu_is_an_error_not_a_fallback():
    with pytest.raises(ValueError, match="no CUDA device"):
        resolve_device("cuda")


def test_every_trainer_config_has_a_device_setting_defaulting_to_auto():
    for cfg in (PretrainConfig(), FinetuneConfig(), BCConfig(), GroundingConfig()):
        assert cfg.device == "auto", type(cfg).__name__


@no_cuda
def test_bc_trainer_reaches_the_helper_and_learns_on_cpu():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(256, 4, generator=g)
    data = TensorDict({"f": x, keys.ACTION: x @ torch.ones(4, 2)}, [256])
    policy = TensorDictModule(torch.nn.Linear(4, 2), in_keys=["f"], out_keys=[keys.ACTION])
    with pytest.raises(ValueError, match="no CUDA device"):
        train_bc(policy, data, BCConfig(steps=1, device="cuda"))
    rows = train_bc(policy, data, BCConfig(steps=300, batch_size=32, lr=1e-2, eval_every=100, log_every=100, device="cpu"))
    assert rows[-1]["loss"] < 0.1 * rows[0]["loss"]
    assert next(policy.parameters()).device.type == "cpu"  # handed back on the host


def test_to_device_leaves_cpu_batches_alone():
    td = TensorDict({"a": torch.zeros(2)}, [2])
    assert to_device(td, torch.device("cpu")) is td
