"""On-disk store of demonstration episodes.

Layout: ``root/ep_000000/`` … one directory per episode, holding

- ``steps/``    a ``TensorDict`` memory map of the episode's steps, batch size ``[T]`` (any keys,
  e.g. ``("observation", "image")`` uint8 ``[T, 3, H, W]``, ``("action", "pick")`` float32 ``[T, 3]``,
  ``"reward"`` float32 ``[T, 1]``; non-tensor entries such as instruction strings are allowed);
- ``meta.json`` a small JSON dict (seed, task, instruction list, total_reward, ...).

Every episode is written to a temporary directory and renamed into place, so a crash never leaves
a half-written episode, and several processes may append to the same store concurrently (a rename
onto an existing episode fails and the writer takes the next free index).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator

from tensordict import TensorDict, TensorDictBase

from lavaman_rl import keys
from lavaman_rl.atomic import read_json
from lavaman_rl.instructions import plain_texts

__all__ = ["DemoStore", "episode_instructions"]

_PREFIX = "ep_"


class DemoStore:
    """Episodes of demonstration steps, one directory each under ``root`` (created if missing).

    ``store.append(td_steps, meta)`` adds an episode; ``len(store)``, ``store[i] -> (td, meta)``,
    iteration, ``store.by_seed()`` and ``store.seeds()`` (the ``meta["seed"]`` of every stored episode, for resuming)
    read it back. Episodes are ordered by their index (insertion order).
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    # -- writing ---------------------------------------------------------------------------------
    def append(self, td_steps: TensorDictBase, meta: dict | None = None) -> int:
        """Write one episode atomically; returns its index.

        Args:
            td_steps: TensorDict with batch size ``[T]`` (one row per step), ``T >= 1``.
            meta: JSON-serialisable dict (e.g. ``seed``, ``task``, ``instruction``, ``total_reward``).
        """
        if not isinstance(td_steps, TensorDictBase):
            raise TypeError(f"td_steps: expected a TensorDict, got {type(td_steps).__name__}")
        if td_steps.batch_dims != 1 or td_steps.batch_size[0] < 1:
            raise ValueError(
                f"td_steps: expected batch size [T] with T >= 1, got {list(td_steps.batch_size)}"
            )
        meta = dict(meta or {})
        try:
            meta_text = json.dumps(meta, sort_keys=True)
        except TypeError as err:
            raise TypeError(f"meta: expected a JSON-serialisable dict ({err})") from err
        tmp = self.root / f".tmp_{uuid.uuid4().hex}"
        tmp.mkdir()
        try:
            td_steps.detach().cpu().memmap(prefix=str(tmp / "steps"))
            with open(tmp / "meta.json", "w") as f:
                f.write(meta_text)
            index = self._next_index()
            while True:
                try:
                    os.rename(tmp, self.root / f"{_PREFIX}{index:06d}")
                    return index
                except OSError:
                    # another writer took this index first
                    if not (self.root / f"{_PREFIX}{index:06d}").exists():
                        raise
                    index += 1
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    # -- reading ---------------------------------------------------------------------------------
    def _episode_dirs(self) -> list[Path]:
        dirs = [
            p
            for p in self.root.iterdir()
            if p.name.startswith(_PREFIX) and p.name[len(_PREFIX) :].isdigit() and p.is_dir()
        ]
        return sorted(dirs, key=lambda p: int(p.name[len(_PREFIX) :]))

    def _next_index(self) -> int:
        dirs = self._episode_dirs()
        return int(dirs[-1].name[len(_PREFIX) :]) + 1 if dirs else 0

    def __len__(self) -> int:
        return len(self._episode_dirs())

    def __getitem__(self, i: int) -> tuple[TensorDictBase, dict]:
        dirs = self._episode_dirs()
        if not -len(dirs) <= i < len(dirs):
            raise IndexError(f"episode index {i} out of range for a store of {len(dirs)} episodes")
        return self._load(dirs[i])

    @staticmethod
    def _load(d: Path) -> tuple[TensorDictBase, dict]:
        td = TensorDict.load_memmap(str(d / "steps"))
        return td, read_json(d / "meta.json", "episode metadata")

    def __iter__(self) -> Iterator[tuple[TensorDictBase, dict]]:
        for d in self._episode_dirs():
            yield self._load(d)

    def by_seed(self, seeds=None) -> Iterator[tuple[TensorDictBase, dict]]:
        """Episodes ordered by ``meta["seed"]`` (episodes without one last, then by index): one order
        whatever order concurrent writers stored them in. ``seeds``: only the episodes of these seeds."""
        dirs = self._episode_dirs()
        metas = [read_json(d / "meta.json", "episode metadata") for d in dirs]
        order = sorted(range(len(dirs)), key=lambda i: ("seed" not in metas[i], metas[i].get("seed", 0), i))
        if seeds is not None:
            seeds = set(seeds)
            order = [i for i in order if metas[i].get("seed") in seeds]
        for i in order:
            yield TensorDict.load_memmap(str(dirs[i] / "steps")), metas[i]

    def fingerprint(self, n: int | None = None, ignore: tuple[str, ...] = ("task",), first: int = 0) -> str:
        """SHA-256 of ``n`` episodes from episode ``first`` (all when None): every file under their
        ``steps/`` and their metadata without the keys in ``ignore``. Two stores with the same
        fingerprint give a trainer the same data, whatever task they were collected under."""
        h = hashlib.sha256()
        for d in self._episode_dirs()[first:None if n is None else first + n]:
            meta = {k: v for k, v in read_json(d / "meta.json", "episode metadata").items() if k not in ignore}
            h.update(json.dumps(meta, sort_keys=True).encode())
            for f in sorted(p for p in (d / "steps").rglob("*") if p.is_file()):
                h.update(str(f.relative_to(d)).encode())
                with open(f, "rb") as fh:
                    for chunk in iter(lambda: fh.read(1 << 20), b""):
                        h.update(chunk)
        return h.hexdigest()

    def metas(self) -> list[dict]:
        """The metadata dict of every episode, in order (reads only the JSON files)."""
        out = []
        for d in self._episode_dirs():
            out.append(read_json(d / "meta.json", "episode metadata"))
        return out

    def seeds(self) -> set:
        """Seeds (``meta["seed"]``) of all stored episodes that have one."""
        return {m["seed"] for m in self.metas() if "seed" in m}

    def __repr__(self) -> str:
        return f"DemoStore(root={str(self.root)!r}, episodes={len(self)})"


def episode_instructions(td: TensorDictBase, meta: dict) -> list[str]:
    """One instruction per step of an episode ``td [T]``: the steps' own ``INSTRUCTION`` (the TorchRL
    rollout layout every collector writes), else, for episodes stored without it, the metadata's
    ``instructions`` list (one per step, its last one repeated past its end) or single ``instruction``."""
    n = td.batch_size[0]
    if keys.INSTRUCTION in td.keys():
        texts = plain_texts(td.get(keys.INSTRUCTION))
        return texts * n if len(texts) == 1 else texts
    ins = meta.get("instructions", meta.get("instruction"))
    if isinstance(ins, str):
        return [ins] * n
    if isinstance(ins, (list, tuple)) and ins:
        texts = plain_texts(list(ins))
        return [texts[min(t, len(texts) - 1)] for t in range(n)]
    raise KeyError(f"episode (seed {meta.get('seed')}): no instruction in its steps ({keys.INSTRUCTION!r}) "
                   "or its metadata ('instructions')")
