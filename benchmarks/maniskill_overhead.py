"""Per-step overhead of the TorchRL wrapper (``lavaman_rl.envs.maniskill.ManiSkillEnv``) over raw ManiSkill.

Both sides drive the same ManiSkill env (the wrapper's own ``gym`` env) with the same fixed sequence of
``pd_joint_pos`` actions (the arm holding its start pose plus a small sinusoid, gripper open) from the
same scene: raw = ``gym_env.step(numpy action [1, 8])``; wrapper = ``env.step_and_maybe_reset(td)``,
what TorchRL's rollouts and collectors call (action checks, observation conversion to the project's
keys, TensorDict building, TorchRL's step bookkeeping). Blocks of ``--steps`` steps alternate raw /
wrapper ``--repeats`` times, so that load from other processes hits both alike; the ratio is
median(wrapper) / median(raw) of the per-step block times, on the wall clock and on the process's CPU
time (``time.process_time``, all its threads; unlike the wall clock it does not count the time other
processes hold the cores, so it is the steadier measure on a shared machine).

    python benchmarks/maniskill_overhead.py [--task PickCube-v1] [--steps 100] [--repeats 5] [--modes rgb,state]

``rgb`` renders the 128 x 128 base camera every step (the setting of the demos and the BC evaluation);
``state`` renders nothing, the case where the wrapper's fixed cost weighs most. A last line times the
wrapper alone: the same ``step_and_maybe_reset`` loop with ManiSkill's step replaced by a cached result;
and one more TorchRL's step loop alone: an ``EnvBase`` with the wrapper's specs whose ``_step`` clones a
prepared result (what any TorchRL env pays per step, whatever it wraps), with and without the
instruction entry.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
import torch
from torchrl.data import Composite
from torchrl.envs import EnvBase

from lavaman_rl import keys
from lavaman_rl.envs.maniskill import ManiSkillEnv
from lavaman_rl.threads import set_threads


def action_sequence(env: ManiSkillEnv, steps: int) -> np.ndarray:
    """``[steps, 8]`` float32 valid ``pd_joint_pos`` actions: start qpos of the arm + 0.05 rad sinusoids."""
    qpos = env._gym.unwrapped.agent.robot.get_qpos()[0, :7].cpu().numpy()
    t = np.arange(steps)[:, None]
    arm = qpos[None] + 0.05 * np.sin(0.2 * t + np.arange(7)[None])
    return np.concatenate([arm, np.ones((steps, 1))], axis=1).astype(np.float32)


def raw_block(env: ManiSkillEnv, actions: np.ndarray) -> tuple[float, float]:
    """``(wall s, CPU s)`` per raw ManiSkill step."""
    gym_env = env._gym
    gym_env.reset(seed=0)
    t, c = time.perf_counter(), time.process_time()
    for a in actions:
        gym_env.step(a[None])
    return (time.perf_counter() - t) / len(actions), (time.process_time() - c) / len(actions)


def wrapper_block(env: ManiSkillEnv, actions: torch.Tensor) -> tuple[float, float]:
    """``(wall s, CPU s)`` per wrapper step."""
    env.set_seed(0)
    td = env.reset()
    t, c = time.perf_counter(), time.process_time()
    for a in actions:
        td.set(keys.ACTION, a)
        _, td = env.step_and_maybe_reset(td)
    return (time.perf_counter() - t) / len(actions), (time.process_time() - c) / len(actions)


class _Cached:
    """Stands in for the ManiSkill env: every step returns one cached real step result (no physics, no
    rendering), so that a wrapper block times the wrapper alone."""

    def __init__(self, gym_env, action: np.ndarray):
        self._gym, self._out = gym_env, gym_env.step(action[None])

    def step(self, action):
        return self._out

    def reset(self, **kwargs):
        return self._gym.reset(**kwargs)


def wrapper_alone(env: ManiSkillEnv, actions: torch.Tensor, repeats: int) -> float:
    """Median CPU ms per ``step_and_maybe_reset`` with the ManiSkill step replaced by :class:`_Cached`."""
    real = env._gym
    env._gym = _Cached(real, actions[0].numpy())
    try:
        return 1e3 * statistics.median(wrapper_block(env, actions)[1] for _ in range(repeats))
    finally:
        env._gym = real


class _NoOpEnv(EnvBase):
    """TorchRL's own step loop: an ``EnvBase`` with the wrapper's specs (state, success, instruction, done
    flags) whose ``_step`` only clones one prepared result, so a block of it times what TorchRL's
    ``step_and_maybe_reset`` costs around any ``_step``."""

    batch_locked = True

    def __init__(self, like: ManiSkillEnv, instruction: bool = True):
        super().__init__(device="cpu", batch_size=[])
        drop = [] if instruction else [keys.INSTRUCTION]
        self.observation_spec = Composite({k: v.clone() for k, v in like.observation_spec.items() if k not in drop})
        self.action_spec = like.action_spec.clone()
        self.reward_spec = like.reward_spec.clone()
        self.done_spec = like.done_spec.clone()
        self._out = like.rollout(1).get("next")[0].exclude(keys.ACTION, *drop)

    def _reset(self, tensordict=None, **kwargs):
        return self._out.exclude(keys.REWARD).clone()

    def _step(self, tensordict):
        return self._out.clone()

    def _set_seed(self, seed):
        pass


def torchrl_alone(env: ManiSkillEnv, actions: torch.Tensor, repeats: int, instruction: bool = True) -> float:
    """Median CPU ms per ``step_and_maybe_reset`` of :class:`_NoOpEnv` (the floor any EnvBase pays)."""
    noop = _NoOpEnv(env, instruction)
    wrapper_block(noop, actions[:10])
    return 1e3 * statistics.median(wrapper_block(noop, actions)[1] for _ in range(repeats))


def measure(task: str, pixels: bool, steps: int, repeats: int) -> dict:
    env = ManiSkillEnv(task, pixels=pixels, image_size=(128, 128), max_steps=10 * steps)
    try:
        env.reset()
        actions = action_sequence(env, steps)
        actions_t = torch.from_numpy(actions)
        raw_block(env, actions[: min(10, steps)])  # warm-up of both paths
        wrapper_block(env, actions_t[: min(10, steps)])
        raw, wrapped = [], []
        for _ in range(repeats):
            raw.append(raw_block(env, actions))
            wrapped.append(wrapper_block(env, actions_t))
        alone = wrapper_alone(env, actions_t, repeats)
        floor = torchrl_alone(env, actions_t, repeats)
        floor_no_text = torchrl_alone(env, actions_t, repeats, instruction=False)
    finally:
        env.close()
    out = {}
    for i, clock in enumerate(("wall", "cpu")):
        r, w = statistics.median(x[i] for x in raw), statistics.median(x[i] for x in wrapped)
        out[clock] = {"raw_ms": 1e3 * r, "wrapper_ms": 1e3 * w, "ratio": w / r,
                      "pairwise": [b[i] / a[i] for a, b in zip(raw, wrapped)]}
    out["alone_cpu_ms"], out["torchrl_cpu_ms"], out["torchrl_no_text_cpu_ms"] = alone, floor, floor_no_text
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="PickCube-v1")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--modes", default="rgb,state")
    args = ap.parse_args()
    set_threads(1)
    print(f"{args.task}, {args.repeats} alternating blocks of {args.steps} steps; {platform.processor() or platform.machine()}, "
          f"torch threads 1\n")
    print("| observations | clock | raw ManiSkill step (ms) | wrapper step (ms) | wrapper / raw | per-block ratios |")
    print("|---|---|---:|---:|---:|---|")
    alone, floor, floor_no_text = [], [], []
    for mode in args.modes.split(","):
        res = measure(args.task, mode == "rgb", args.steps, args.repeats)
        label = "rgb 128 x 128 + state" if mode == "rgb" else "state only"
        for clock in ("wall", "cpu"):
            r = res[clock]
            print(f"| {label} | {clock} | {r['raw_ms']:.2f} | {r['wrapper_ms']:.2f} | {r['ratio']:.3f} | "
                  f"{', '.join(f'{x:.3f}' for x in r['pairwise'])} |", flush=True)
        alone.append((label, res["alone_cpu_ms"]))
        floor.append((label, res["torchrl_cpu_ms"]))
        floor_no_text.append((label, res["torchrl_no_text_cpu_ms"]))
    print("\nthe wrapper alone (ManiSkill's step replaced by a cached result), CPU ms per step: "
          + "; ".join(f"{label} {ms:.3f}" for label, ms in alone))
    print("TorchRL's step loop alone (an EnvBase with the same specs whose _step clones one result), CPU ms per step: "
          + "; ".join(f"{label} {ms:.3f}" for label, ms in floor))
    print("the same without the instruction entry, CPU ms per step: "
          + "; ".join(f"{label} {ms:.3f}" for label, ms in floor_no_text))


if __name__ == "__main__":
    main()
