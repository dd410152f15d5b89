"""``TabletopEnv``: the PyBullet tabletop tasks as a TorchRL ``EnvBase``.

One step is one primitive (pick-and-place, or a push for push tasks). Unbatched env
(``batch_size=[]``); run several with ``ParallelEnv``.

Observation: ``("observation", "image")`` uint8 ``[3, 320, 160]`` in ``[0, 255]``,
``("observation", "height")`` float32 ``[1, 320, 160]`` (metres above the table),
``"language_instruction"`` (str), ``"success"`` bool ``[1]`` (an observation entry, False at reset: the
task is solved). Action: ``("action", "pick")`` and ``("action", "place")`` float32 ``[3]`` = (x, y, yaw)
in metres / radians (for a push: start and end of the sweep; yaw unused). Positions outside the
workspace are clipped to it. ``reward`` float32 ``[1]`` is the step's gain in task progress;
``terminated`` is set on success, ``truncated`` after the task's ``max_steps``, ``done`` = either.

Seeding (the rule of every env in ``lavaman_rl.envs``): after ``env.set_seed(s)`` the next reset builds
scene ``s`` and each further reset the next one (``s + 1``, ``s + 2``, ...), whatever the env did before;
``env.episode_seed`` is the seed of the current episode (scene ``s`` is built from
``numpy.random.default_rng(s)``). ``set_seed`` returns TorchRL's next seed
(``torchrl._utils.seed_generator(s)``), the one ``ParallelEnv`` gives its next worker. Before the first
``set_seed`` the scenes start at a random seed.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Categorical, Composite, NonTensor, Unbounded
from torchrl.envs import EnvBase

from lavaman_rl import keys

from .camera import BOUNDS, HEIGHT_PX, WIDTH_PX
from .tasks import TASKS
from .world import World

_LOW = torch.tensor([BOUNDS[0, 0], BOUNDS[1, 0], -np.pi], dtype=torch.float32)
_HIGH = torch.tensor([BOUNDS[0, 1], BOUNDS[1, 1], np.pi], dtype=torch.float32)


class TabletopEnv(EnvBase):
    """A tabletop task (``task`` in ``TASKS``) for ``split`` ("train" | "val" | "test") and
    ``mode`` (the task's variant: "seen" | "unseen" | "full" colours/objects); ``library``: the manifest
    of an imported OOPP object library for the packing-objects tasks (None: the embedded one).

    ``env.set_seed(s)`` makes the next reset build scene ``s`` (then ``s+1``, ...; ``episode_seed``), so
    the same seed gives a bit-identical first observation and the same oracle demonstration.
    ``env.oracle()`` returns the oracle's next action as a TensorDict.
    """

    def __init__(self, task: str = "put-block-in-bowl", split: str = "train", mode: str = "seen",
                 device: str | torch.device = "cpu", strict_replace: bool = False, library: str | None = None):
        if task not in TASKS:
            raise ValueError(f"task: unknown task {task!r}; known tasks: {sorted(TASKS)}")
        self.task_name, self.split, self.mode = task, split, mode
        self.task = TASKS[task](split=split, mode=mode, strict_replace=strict_replace, library=library)
        super().__init__(device=device, batch_size=[])
        self.world = World()
        self._next_seed = int(np.random.SeedSequence().entropy % (2**31))
        self.episode_seed: int | None = None
        self._steps = 0
        self._make_spec()

    # -- specs -------------------------------------------------------------------------------------
    def _make_spec(self) -> None:
        self.observation_spec = Composite(
            observation=Composite(
                image=Bounded(0, 255, shape=(3, HEIGHT_PX, WIDTH_PX), dtype=torch.uint8,
                              device=self.device),
                height=Unbounded(shape=(1, HEIGHT_PX, WIDTH_PX), dtype=torch.float32,
                                 device=self.device),
                shape=(),
            ),
            language_instruction=NonTensor(shape=(), example_data="put the red blocks in a blue bowl",
                                           device=self.device),
            success=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            shape=(),
        )
        pose = Bounded(_LOW, _HIGH, shape=(3,), dtype=torch.float32, device=self.device)
        self.action_spec = Composite(action=Composite(pick=pose, place=pose.clone(), shape=()),
                                     shape=())
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            shape=(),
        )

    # -- core --------------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._next_seed = int(seed) if seed is not None else 0

    def _observe(self, success: bool) -> TensorDict:
        color, height = self.world.render()
        return TensorDict(
            {
                keys.OBS_IMAGE: torch.from_numpy(np.ascontiguousarray(color.transpose(2, 0, 1))),
                keys.OBS_HEIGHT: torch.from_numpy(height)[None],
                keys.INSTRUCTION: self.task.instruction,
                keys.SUCCESS: torch.tensor([success]),
            },
            batch_size=[],
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self.episode_seed = self._next_seed
        self._next_seed += 1
        rng = np.random.default_rng(self.episode_seed)
        self.task.reset(self.world, rng)
        self._steps = 0
        out = self._observe(False)
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        out.update({keys.DONE: false, keys.TERMINATED: false.clone(), keys.TRUNCATED: false.clone()})
        return out

    def _read_action(self, td: TensorDictBase, key) -> np.ndarray:
        if key not in td.keys(True):
            raise KeyError(f"action: missing {key!r}; expected ('action','pick') and ('action','place') float32 [3]")
        a = td.get(key)
        if not isinstance(a, torch.Tensor) or not a.dtype.is_floating_point:
            raise TypeError(f"action {key}: expected a float32 tensor, got "
                            f"{getattr(a, 'dtype', type(a).__name__)}")
        if tuple(a.shape) != (3,):
            raise ValueError(f"action {key}: expected shape [3] (x, y, yaw), got {list(a.shape)}")
        if not torch.isfinite(a).all():
            raise ValueError(f"action {key}: expected finite values, got {a.tolist()}")
        a = torch.maximum(torch.minimum(a.detach().float().cpu(), _HIGH), _LOW)
        return a.numpy().astype(np.float64)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        pick = self._read_action(tensordict, keys.ACTION_PICK)
        place = self._read_action(tensordict, keys.ACTION_PLACE)
        if self.task.primitive == "push":
            self.world.push(pick[:2], place[:2])
        else:
            self.world.pick_place(pick, place)
        self._steps += 1
        reward = self.task.reward(self.world)
        success = self.task.done()
        truncated = (not success) and self._steps >= self.task.max_steps
        out = self._observe(success)
        out.update({
            keys.REWARD: torch.tensor([reward], dtype=torch.float32, device=self.device),
            keys.DONE: torch.tensor([success or truncated], device=self.device),
            keys.TERMINATED: torch.tensor([success], device=self.device),
            keys.TRUNCATED: torch.tensor([truncated], device=self.device),
        })
        return out

    # -- oracle and helpers ------------------------------------------------------------------------
    def oracle(self) -> TensorDict:
        """The oracle's next action ``{("action","pick"), ("action","place")}`` float32 [3]. When
        the task is already solved it returns a no-op pick on empty space."""
        act = self.task.oracle(self.world)
        if act is None:
            act = (np.array([BOUNDS[0, 0], BOUNDS[1, 0], 0.0]), np.array([BOUNDS[0, 0], BOUNDS[1, 0], 0.0]))
        pick, place = (torch.as_tensor(np.asarray(a, dtype=np.float32)) for a in act)
        return TensorDict({keys.ACTION_PICK: pick, keys.ACTION_PLACE: place}, batch_size=[],
                          device=self.device)

    @property
    def total_reward(self) -> float:
        return self.task.total_reward

    @property
    def max_steps(self) -> int:
        return self.task.max_steps

    def close(self, *, raise_if_closed: bool = True) -> None:
        if getattr(self, "world", None) is not None:
            self.world.close()
        super().close(raise_if_closed=raise_if_closed)


class OraclePolicy(TensorDictModuleBase):
    """The env's scripted expert as a TorchRL policy (``env.rollout(policy=OraclePolicy(env))``, a
    collector): writes ``env.oracle()``'s ``ACTION_PICK`` / ``ACTION_PLACE`` into the input TensorDict.
    It reads the simulator state, not the observation, so ``in_keys`` is empty."""

    in_keys: list = []
    out_keys = [keys.ACTION_PICK, keys.ACTION_PLACE]

    def __init__(self, env: TabletopEnv):
        super().__init__()
        self.env = env

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return td.update(self.env.oracle())
