"""scripts/instruction_sensitivity.py: the pick shift under a swapped instruction tells a policy that
reads its instruction from one that ignores it."""

import importlib.util
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.instructions import plain_text

_spec = importlib.util.spec_from_file_location(
    "instruction_sensitivity", Path(__file__).parents[1] / "scripts" / "instruction_sensitivity.py")
sensitivity = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sensitivity)

COLOURS = {"red": 0.1, "green": -0.2, "blue": 0.3}


def _scene(colour: str) -> TensorDict:
    td = TensorDict({keys.OBS_IMAGE: torch.zeros(3, 4, 4)})
    td.set_non_tensor(keys.INSTRUCTION, f"put the {colour} blocks in a yellow bowl")
    return td


def _reads(td):  # picks at the x of the named colour
    colour = next(c for c in COLOURS if c in plain_text(td.get(keys.INSTRUCTION)))
    td.set(keys.ACTION_PICK, torch.tensor([COLOURS[colour], 0.0, 0.0]))
    return td


def _ignores(td):  # picks the same place whatever it is told
    td.set(keys.ACTION_PICK, torch.tensor([0.1, 0.0, 0.0]))
    return td


def test_swapped_instructions_are_another_scene_s_and_differ():
    own = ["a", "a", "b", "c"]
    other = sensitivity.swapped_instructions(own)
    assert other == ["b", "b", "c", "a"]
    assert all(o != s for o, s in zip(own, other))
    with pytest.raises(ValueError, match="same instruction"):
        sensitivity.swapped_instructions(["a", "a"])


def test_pick_shift_separates_a_policy_that_reads_the_instruction():
    obs = [_scene(c) for c in ("red", "green", "blue", "red")]
    own = sensitivity.instructions(obs)
    assert own[0] == "put the red blocks in a yellow bowl"  # the text, not a NonTensorData repr
    others = sensitivity.swapped_instructions(own)
    reads = sensitivity.pick_shift(_reads, obs, others)
    ignores = sensitivity.pick_shift(_ignores, obs, others)
    assert torch.allclose(reads, torch.tensor([0.3, 0.5, 0.2, 0.3]))
    assert torch.equal(ignores, torch.zeros(4))
    assert sensitivity.instructions(obs) == own  # the scenes keep their own instructions
