"""Behaviour-cloning MLP policy on a frozen embedding ⊕ proprioception (R3M / Voltron / MPI head).

``BatchNorm1d(E + S) → Linear 256 → ReLU → Linear 256 → ReLU → Linear A`` (R3M's evaluation policy: an
MLP with hidden sizes (256, 256) and a batch norm in front). As a ``TensorDictModule`` it reads
``("lavaman", "embedding")`` ``[B, E]`` and ``("observation", "state")`` ``[B, S]`` and writes
``"action"`` ``[B, A]``. :class:`ActionCodec` changes what it regresses (e.g. joint targets relative to
the joint positions, standardised) and maps its output back to env actions. Both save with
``save_pretrained(directory)`` and load with ``from_pretrained(directory)`` (:mod:`~lavaman_rl.modules.pretrained`).

Observation history and action chunks (the convention of ManiSkill's BC / diffusion-policy baselines
and of ACT): ``make_chunk_policy`` reads the last ``H`` embeddings and states (``("history", ...)``,
TorchRL's ``CatFrames``) and writes ``K`` actions ``[K, A]``; :class:`ActionQueue` runs it when an
episode starts or its queue is empty and executes the first ``act_horizon`` actions of each chunk.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

from lavaman_rl import keys

from ..pretrained import Pretrained

__all__ = ["ActionCodec", "ActionQueue", "MLPPolicy", "make_chunk_policy", "make_mlp_policy", "with_action_codec"]


class MLPPolicy(Pretrained, nn.Module):
    """``forward(embedding [*B, E], state [*B, S]) -> action [*B, A]`` (unbounded; envs clip).

    ``state_index``: the state entries the MLP sees (e.g. positions without velocities; ``state_dim`` is
    then ``len(state_index)``); None: all ``state_dim`` entries."""

    def __init__(self, embed_dim: int, state_dim: int = 9, action_dim: int = 9,
                 hidden: tuple[int, ...] = (256, 256), state_index: list[int] | None = None):
        super().__init__()
        if state_index is not None:
            if len(state_index) != state_dim or min(state_index, default=0) < 0:
                raise ValueError(f"state_index: expected {state_dim} (state_dim) non-negative indices, got {state_index}")
            self.register_buffer("state_index", torch.as_tensor(state_index, dtype=torch.long))
        else:
            self.state_index = None
        if embed_dim < 0 or state_dim < 0 or embed_dim + state_dim == 0:
            raise ValueError(f"embed_dim/state_dim: expected non-negative with a positive sum, got {embed_dim}, {state_dim}")
        self.embed_dim, self.state_dim, self.action_dim = int(embed_dim), int(state_dim), int(action_dim)
        self.hidden = tuple(int(h) for h in hidden)
        layers: list[nn.Module] = [nn.BatchNorm1d(embed_dim + state_dim)]
        width = embed_dim + state_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, action_dim))
        self.net = nn.Sequential(*layers)

    def pretrained_config(self) -> dict:
        return {"embed_dim": self.embed_dim, "state_dim": self.state_dim, "action_dim": self.action_dim,
                "hidden": list(self.hidden),
                "state_index": None if self.state_index is None else self.state_index.tolist()}

    @classmethod
    def from_config(cls, config: dict, directory, map_location="cpu") -> "MLPPolicy":
        return cls(**{**config, "hidden": tuple(config["hidden"])})

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``(embedding, state)``, ``(embedding,)`` with ``state_dim=0``, or ``(state,)`` with ``embed_dim=0``."""
        if self.embed_dim == 0:
            return self._forward(None, inputs[0])
        return self._forward(inputs[0], inputs[1] if len(inputs) > 1 else None)

    def _forward(self, embedding: torch.Tensor | None, state: torch.Tensor | None) -> torch.Tensor:
        if embedding is not None and embedding.shape[-1] != self.embed_dim:
            raise ValueError(f"embedding: expected last dim {self.embed_dim}, got {list(embedding.shape)}")
        if self.state_dim and self.state_index is not None:
            if state.shape[-1] <= int(self.state_index.max()):
                raise ValueError(f"state: expected more than {int(self.state_index.max())} entries (state_index), "
                                 f"got {list(state.shape)}")
            state = state[..., self.state_index]
        if embedding is None:
            x = state.float()
        else:
            x = embedding if self.state_dim == 0 else torch.cat([embedding, state.to(embedding.dtype)], dim=-1)
        batch = x.shape[:-1]
        out = self.net(x.reshape(-1, x.shape[-1]))
        return out.reshape(*batch, self.action_dim)


def make_mlp_policy(embed_dim: int, state_dim: int = 9, action_dim: int = 9,
                    hidden: tuple[int, ...] = (256, 256), embedding_key=keys.EMBEDDING,
                    state_key=keys.OBS_STATE, action_key=keys.ACTION,
                    state_index: list[int] | None = None) -> TensorDictModule:
    """The :class:`MLPPolicy` as a ``TensorDictModule`` (``state_dim=0``: embedding only; ``embed_dim=0``:
    state only, no image; ``state_index``: the state entries it reads, ``state_dim = len(state_index)``)."""
    net = MLPPolicy(embed_dim, state_dim, action_dim, hidden, state_index)
    in_keys = ([embedding_key] if embed_dim else []) + ([state_key] if state_dim else [])
    return TensorDictModule(net, in_keys=in_keys, out_keys=[action_key])


def make_chunk_policy(embed_dim: int, state_dim: int, action_dim: int, obs_horizon: int, pred_horizon: int,
                      state_index: list[int] | None = None, hidden: tuple[int, ...] = (256, 256),
                      action_key=keys.ACTION) -> TensorDictSequential:
    """The MLP on the last ``H = obs_horizon`` observations → the next ``K = pred_horizon`` actions:
    reads ``("history", "embedding")`` ``[*B, H * E]`` (none with ``embed_dim=0``) and ``("history",
    "state")`` ``[*B, H * S]`` (``state_index``: the entries of one state it reads, taken from each of the
    ``H``), writes ``action_key`` ``[*B, K, A]``. Trained on ``"action_chunk"`` targets ``[*B, K * A]``
    through its first module (``policy[0]``), which writes them flat."""
    h, k = int(obs_horizon), int(pred_horizon)
    if h < 1 or k < 1:
        raise ValueError(f"obs_horizon / pred_horizon: expected >= 1, got {obs_horizon}, {pred_horizon}")
    n_state = len(state_index) if state_index is not None else state_dim
    index = None if state_index is None else [i + j * state_dim for j in range(h) for i in state_index]
    flat = make_mlp_policy(h * embed_dim, h * n_state, k * action_dim, hidden, embedding_key=keys.HISTORY_EMBEDDING,
                           state_key=keys.HISTORY_STATE, action_key=action_key, state_index=index)
    return TensorDictSequential(flat, TensorDictModule(nn.Unflatten(-1, (k, int(action_dim))), in_keys=[action_key],
                                                       out_keys=[action_key]))


class ActionQueue(TensorDictModuleBase):
    """Executes action chunks one step at a time: on an episode's first step (``"is_init"``, TorchRL's
    ``InitTracker``) or when the queue is empty, ``policy`` writes a chunk ``action`` ``[K, A]`` and its
    first ``act_horizon`` actions are queued; each call writes the next one as ``action`` ``[A]``
    (ManiSkill's diffusion-policy baseline executes chunks this way). Unbatched envs only."""

    def __init__(self, policy: TensorDictModuleBase, act_horizon: int, action_key=keys.ACTION):
        super().__init__()
        if int(act_horizon) < 1:
            raise ValueError(f"act_horizon: expected >= 1, got {act_horizon}")
        self.policy, self.act_horizon, self.action_key = policy, int(act_horizon), action_key
        self.in_keys = list(dict.fromkeys([*policy.in_keys, keys.IS_INIT]))
        self.out_keys = [action_key]
        self._queue: list[torch.Tensor] = []

    def reset(self) -> None:
        self._queue = []

    def forward(self, tensordict):
        if tensordict.batch_dims:
            raise ValueError(f"ActionQueue: expected an unbatched tensordict (one env), got batch {list(tensordict.batch_size)}")
        init = tensordict.get(keys.IS_INIT, None)
        if init is None:
            raise KeyError("ActionQueue: no 'is_init' entry; append torchrl.envs.InitTracker() to the env's transforms")
        if bool(init.any()):
            self._queue = []
        if not self._queue:
            chunk = self.policy(tensordict.clone(False)).get(self.action_key)
            if chunk.ndim != 2:
                raise ValueError(f"ActionQueue: the policy wrote {self.action_key!r} {list(chunk.shape)}, expected [K, A]")
            self._queue = list(chunk[: self.act_horizon].unbind(0))
        return tensordict.set(self.action_key, self._queue.pop(0))


class ActionCodec(Pretrained, nn.Module):
    """What the MLP regresses, and back: ``raw = (action - state[..., :R] - loc) / scale`` for training
    targets (``encode``), ``action = raw * scale + loc + state[..., :R]`` for the env (``forward``), with
    the state's first ``R = residual_dims`` entries padded with zeros to the action's size ``[A]``.

    ``R = 0`` and ``loc = 0``, ``scale = 1`` is the identity (absolute actions). With joint-position
    control and the joint positions at the front of the state, ``R = 7`` makes the MLP regress the change
    of each arm-joint target from where the joint is (what a planner's next waypoint mostly is: a small
    step), standardised per component so that a 0.01 rad joint step and a ±1 gripper command weigh
    alike in the MSE. ``fit(actions [N, A], states [N, S])`` sets ``loc`` / ``scale`` to the mean and
    standard deviation (floor ``min_scale``) of the offsets; they are buffers, saved with the policy.
    """

    def __init__(self, action_dim: int, residual_dims: int = 0, min_scale: float = 1e-3):
        super().__init__()
        if not 0 <= residual_dims <= action_dim:
            raise ValueError(f"residual_dims: expected 0..{action_dim} (the action size), got {residual_dims}")
        self.action_dim, self.residual_dims, self.min_scale = int(action_dim), int(residual_dims), float(min_scale)
        self.register_buffer("loc", torch.zeros(action_dim))
        self.register_buffer("scale", torch.ones(action_dim))

    def pretrained_config(self) -> dict:  # loc / scale are buffers, in model.safetensors
        return {"action_dim": self.action_dim, "residual_dims": self.residual_dims, "min_scale": self.min_scale}

    @classmethod
    def from_config(cls, config: dict, directory, map_location="cpu") -> "ActionCodec":
        return cls(**config)

    def _offset(self, state: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        r = self.residual_dims
        if r == 0:
            return torch.zeros_like(like)
        if state.shape[-1] < r:
            raise ValueError(f"state: expected at least {r} entries (residual_dims), got {list(state.shape)}")
        pad = torch.zeros(*state.shape[:-1], self.action_dim - r, dtype=like.dtype, device=like.device)
        return torch.cat([state[..., :r].to(like.dtype), pad], dim=-1)

    def _check(self, action: torch.Tensor, name: str) -> None:
        if action.shape[-1] != self.action_dim:
            raise ValueError(f"{name}: expected last dim {self.action_dim}, got {list(action.shape)}")

    @torch.no_grad()
    def fit(self, actions: torch.Tensor, states: torch.Tensor) -> "ActionCodec":
        """Per-component mean and std of ``actions - state offsets`` ``[N, A]``; returns self."""
        self._check(actions, "actions")
        delta = actions.float() - self._offset(states, actions.float())
        self.loc.copy_(delta.mean(0))
        self.scale.copy_(delta.std(0, unbiased=False).clamp_min(self.min_scale) if len(delta) > 1
                         else torch.ones_like(self.scale))
        return self

    def encode(self, action: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Env action ``[*B, A]`` → the MLP's regression target ``[*B, A]``."""
        self._check(action, "action")
        return (action - self._offset(state, action) - self.loc) / self.scale

    def forward(self, raw: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The MLP's output ``[*B, A]`` → the env action ``[*B, A]``."""
        self._check(raw, "raw")
        return raw * self.scale + self.loc + self._offset(state, raw)


def with_action_codec(policy: TensorDictModule, codec: ActionCodec, state_key=keys.OBS_STATE,
                      action_key=keys.ACTION) -> TensorDictSequential:
    """``policy`` (trained on ``codec.encode`` targets under ``action_key``) followed by ``codec``: a
    policy that writes env actions under ``action_key``."""
    return TensorDictSequential(policy, TensorDictModule(codec, in_keys=[action_key, state_key], out_keys=[action_key]))
