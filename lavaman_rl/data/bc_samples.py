"""Behaviour-cloning samples from demonstrations, one builder for every domain (Franka Kitchen views,
ManiSkill's camera): frozen features of every demonstration frame beside its state and action.

``bc_dataset(demos, transform, image_key)`` gives one row per step ``[N]``: ``("lavaman", "embedding")``
``[N, E]``, ``("observation", "state")`` ``[N, S]``, ``"action"`` ``[N, A]`` and ``("next", "done")``
``[N, 1]`` (True on each demonstration's last step). ``with_history`` adds the last ``H`` embeddings
and states of each step and ``with_action_chunks`` the next ``K`` actions, both with TorchRL's
``CatFrames`` over the episode boundaries that ``("next", "done")`` marks: the windows a policy sees
at run time from ``CatFrames`` on the env (the first observation repeated before an episode's start;
past its end the last action repeated and flagged in ``"action_is_pad"``, the convention of
chunked-action datasets such as LeRobot's).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs.transforms import CatFrames

from lavaman_rl import keys

__all__ = ["bc_dataset", "history_keys", "history_transform", "with_history", "with_action_chunks"]


def bc_dataset(demos: list[tuple[TensorDict, dict]], transform, image_key=keys.OBS_IMAGE) -> TensorDict:
    """Frozen features (``transform.embed``, e.g. a ``LavaManTransform``) of every step of every
    demonstration ``(steps [T], meta)`` with its state and action → TensorDict ``[N]`` (module docstring);
    ``image_key``: the frames embedded (a camera view's key); ``transform=None``: no embedding (a
    state-only policy's samples)."""
    if not demos:
        raise ValueError("demos: expected at least one demonstration")
    rows = []
    for steps, meta in demos:
        n = steps.batch_size[0]
        done = torch.zeros(n, 1, dtype=torch.bool)
        done[-1] = True
        row = TensorDict({keys.OBS_STATE: torch.as_tensor(steps.get(keys.OBS_STATE)).float(),
                          keys.ACTION: torch.as_tensor(steps.get(keys.ACTION)).float(),
                          ("next", keys.DONE): done}, batch_size=[n])
        if transform is not None:
            if image_key not in steps.keys(include_nested=True):
                raise KeyError(f"demo of {meta.get('task')} (seed {meta.get('seed')}) has no {image_key} images")
            imgs = steps.get(image_key)
            imgs = imgs.as_tensor() if hasattr(imgs, "as_tensor") else imgs
            row.set(keys.EMBEDDING, transform.embed(torch.as_tensor(imgs), [meta["instruction"]] * n))
        rows.append(row)
    return torch.cat(rows)


def history_transform(obs_horizon: int, in_keys=(keys.EMBEDDING, keys.OBS_STATE),
                      out_keys=(keys.HISTORY_EMBEDDING, keys.HISTORY_STATE)) -> CatFrames:
    """``CatFrames`` of the last ``obs_horizon`` embeddings and states, oldest first, the first repeated
    before an episode's start: on an env (after its ``LavaManTransform``) and on demonstrations alike."""
    if int(obs_horizon) < 1:
        raise ValueError(f"obs_horizon: expected >= 1, got {obs_horizon}")
    return CatFrames(N=int(obs_horizon), dim=-1, in_keys=list(in_keys), out_keys=list(out_keys), padding="same")


def _episodes_named(data: TensorDict) -> TensorDict:
    if data.batch_dims != 1 or ("next", keys.DONE) not in data.keys(include_nested=True):
        raise ValueError("data: expected bc_dataset's rows [N] with ('next', 'done') marking each episode's last step")
    out = data.clone(False)
    out.names = ["time"]
    return out


def history_keys(data_or_embedded) -> tuple[list, list]:
    """``(in_keys, out_keys)`` of the history: the embedding (when there is one: a bool, or samples that
    hold it) and the state."""
    embedded = (keys.EMBEDDING in data_or_embedded.keys(include_nested=True)) if isinstance(data_or_embedded, TensorDict) \
        else bool(data_or_embedded)
    pairs = ([(keys.EMBEDDING, keys.HISTORY_EMBEDDING)] if embedded else []) + [(keys.OBS_STATE, keys.HISTORY_STATE)]
    return [a for a, _ in pairs], [b for _, b in pairs]


def with_history(data: TensorDict, obs_horizon: int) -> TensorDict:
    """``data`` (``bc_dataset``'s rows) with ``("history", "embedding")`` ``[N, H * E]`` (when ``data``
    has embeddings) and ``("history", "state")`` ``[N, H * S]``: each step's last ``H = obs_horizon``
    observations of its own episode, oldest first."""
    out = history_transform(obs_horizon, *history_keys(data))(_episodes_named(data))
    out.names = [None]
    return out


def with_action_chunks(data: TensorDict, pred_horizon: int, action_key=keys.ACTION) -> TensorDict:
    """``data`` with ``"action_chunk"`` ``[N, K * A]``: the actions (``action_key``) of steps
    t … t + K − 1 of each step's episode, ``K = pred_horizon``, the episode's last action repeated past
    its end, and ``"action_is_pad"`` ``[N, K]`` flagging those repeats."""
    if int(pred_horizon) < 1:
        raise ValueError(f"pred_horizon: expected >= 1, got {pred_horizon}")
    chunk = CatFrames(N=int(pred_horizon), dim=-1, in_keys=[action_key], out_keys=[keys.ACTION_CHUNK],
                      padding="same", future=True, mask_key=keys.ACTION_IS_PAD)
    out = chunk(_episodes_named(data))
    out.names = [None]
    return out
