"""Affordance samples from tabletop / OOPP demonstration stores: every step with its pick, place and
rotation labels (the fine-tuning data of the affordance head, paper Sec. 3.2)."""

from __future__ import annotations

import os

import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.data.demos import DemoStore, episode_instructions
from lavaman_rl.modules.heads.affordance_policy import pose_labels

__all__ = ["AffordanceDemos"]


class AffordanceDemos:
    """Every step of the episodes in one or more ``DemoStore``\\ s, with its affordance labels.

    ``batch(idx)`` → TensorDict ``[B]`` with ``OBS_IMAGE`` uint8 ``[B, 3, H, W]``, ``OBS_HEIGHT``
    ``[B, 1, H, W]``, ``INSTRUCTION``, ``LABEL_PICK`` / ``LABEL_PLACE`` long ``[B, 2]``
    (row, col) and ``LABEL_ROT`` long ``[B]``; with ``goal=True`` also ``LABEL_GOAL_IMAGE`` uint8
    ``[B, 3, H, W]``, the observation after the step's action. Episodes stay memory-mapped.
    """

    def __init__(self, stores, max_episodes: int | None = None, rotations: int = 36, first_episode: int = 0):
        """``stores``: one or more ``DemoStore`` (or roots); each contributes its episodes
        ``first_episode … first_episode + max_episodes - 1`` (all from ``first_episode`` when None)."""
        if isinstance(stores, (str, os.PathLike, DemoStore)):
            stores = [stores]
        self.episodes: list[tuple[TensorDict, dict]] = []
        self.index: list[tuple[int, int]] = []
        self._texts: dict[int, list[str]] = {}
        picks, places = [], []
        for s in stores:
            store = s if isinstance(s, DemoStore) else DemoStore(s)
            if len(store) == 0:
                raise ValueError(f"demo store {store.root} holds no episodes")
            if first_episode >= len(store):
                raise ValueError(f"demo store {store.root} holds {len(store)} episodes; asked to start at episode "
                                 f"{first_episode}")
            stop = len(store) if max_episodes is None else min(len(store), first_episode + max_episodes)
            for i in range(first_episode, stop):
                td, meta = store[i]
                for k in (keys.OBS_IMAGE, keys.OBS_HEIGHT, keys.ACTION_PICK, keys.ACTION_PLACE):
                    if k not in td.keys(include_nested=True):
                        raise KeyError(f"episode {i} of {store.root}: missing step key {k!r}")
                e = len(self.episodes)
                self.episodes.append((td, meta))
                for t in range(td.batch_size[0]):
                    self.index.append((e, t))
                picks.append(td.get(keys.ACTION_PICK).float())
                places.append(td.get(keys.ACTION_PLACE).float())
        pick, place = torch.cat(picks), torch.cat(places)
        self.pick_pix, self.place_pix, self.rot = pose_labels(pick, place, rotations)

    def __len__(self) -> int:
        return len(self.index)

    def _instruction(self, e: int, t: int) -> str:
        if e not in self._texts:
            self._texts[e] = episode_instructions(*self.episodes[e])
        return self._texts[e][t]

    def batch(self, idx: list[int], goal: bool = False) -> TensorDict:
        imgs, hgts, texts, goals = [], [], [], []
        for i in idx:
            e, t = self.index[i]
            td = self.episodes[e][0]
            imgs.append(td.get(keys.OBS_IMAGE)[t])
            hgts.append(td.get(keys.OBS_HEIGHT)[t])
            texts.append(self._instruction(e, t))
            if goal:
                if ("next", *keys.OBS_IMAGE) not in td.keys(include_nested=True):
                    raise KeyError(f"episode {e}: no next observation {('next', *keys.OBS_IMAGE)!r} for the goal-image loss")
                goals.append(td.get(("next", *keys.OBS_IMAGE))[t])
        ids = torch.as_tensor(idx)
        out = TensorDict(
            {
                keys.OBS_IMAGE: torch.stack(imgs).to(torch.uint8),
                keys.OBS_HEIGHT: torch.stack(hgts).float(),
                keys.INSTRUCTION: texts,
                keys.LABEL_PICK: self.pick_pix[ids],
                keys.LABEL_PLACE: self.place_pix[ids],
                keys.LABEL_ROT: self.rot[ids],
            },
            batch_size=[len(idx)],
        )
        if goal:
            out.set(keys.LABEL_GOAL_IMAGE, torch.stack(goals).to(torch.uint8))
        return out
