"""Observation history and action chunks for behaviour cloning (``lavaman_rl.data.bc_samples``,
``make_chunk_policy``, ``ActionQueue``): the windows built from demonstrations are the ones TorchRL's
``CatFrames`` gives the policy on the env, episode boundaries respected; a chunk policy learns a
fixed problem; the queue executes ``act_horizon`` actions per prediction and starts afresh on every
episode; (ManiSkill) a planned demonstration replayed into the end-effector controller still solves
its scene."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import Compose, InitTracker, TransformedEnv

from lavaman_rl import keys
from lavaman_rl.data.bc_samples import bc_dataset, history_keys, history_transform, with_action_chunks, with_history
from lavaman_rl.modules.heads.mlp_policy import ActionQueue, make_chunk_policy
from lavaman_rl.train.bc import BCConfig, train_bc


def _episode(n: int, offset: float) -> tuple[TensorDict, dict]:
    steps = TensorDict({keys.OBS_IMAGE: torch.zeros(n, 3, 4, 4, dtype=torch.uint8),
                        keys.OBS_STATE: torch.arange(n, dtype=torch.float32)[:, None] + offset,
                        keys.ACTION: torch.arange(n, dtype=torch.float32)[:, None] + offset + 0.5}, [n])
    return steps, {"instruction": "push", "task": "t", "seed": int(offset)}


class _Embed:
    """Stands in for ``LavaManTransform.embed``: the frame index within its episode."""

    def embed(self, images, texts):
        return torch.arange(images.shape[0], dtype=torch.float32)[:, None] * 10


def test_windows_stay_inside_their_episode_and_pad_like_catframes():
    data = bc_dataset([_episode(3, 0.0), _episode(4, 100.0)], _Embed())
    assert data[("next", keys.DONE)].flatten().tolist() == [False, False, True, False, False, False, True]
    h = with_history(data, 2)
    # the second episode's first window repeats its own first state, not the first episode's last
    assert h[keys.HISTORY_STATE].tolist() == [[0, 0], [0, 1], [1, 2], [100, 100], [100, 101], [101, 102], [102, 103]]
    assert h[keys.HISTORY_EMBEDDING][3].tolist() == [0, 0] and h[keys.HISTORY_EMBEDDING][4].tolist() == [0, 10]
    c = with_action_chunks(data, 3)
    assert c[keys.ACTION_CHUNK][1].tolist() == [1.5, 2.5, 2.5] and c[keys.ACTION_CHUNK][2].tolist() == [2.5] * 3
    assert c[keys.ACTION_IS_PAD][1].tolist() == [False, False, True]
    assert c[keys.ACTION_CHUNK][3].tolist() == [100.5, 101.5, 102.5]
    state_only = with_history(bc_dataset([_episode(2, 0.0)], None), 2)
    assert keys.HISTORY_EMBEDDING not in state_only.keys(True) and state_only[keys.HISTORY_STATE].tolist() == [[0, 0], [0, 1]]


def test_the_env_history_equals_the_demonstration_windows():
    from torchrl.data import Composite, Unbounded
    from torchrl.envs import EnvBase

    class Line(EnvBase):
        """state = t, for 4 steps."""

        def __init__(self):
            super().__init__(batch_size=[])
            self.observation_spec = Composite({keys.OBS_STATE: Unbounded(shape=(1,))})
            self.action_spec = Composite({keys.ACTION: Unbounded(shape=(1,))})
            self.reward_spec = Composite({keys.REWARD: Unbounded(shape=(1,))})

        def _reset(self, td=None):
            self.t = 0
            return TensorDict({keys.OBS_STATE: torch.zeros(1), keys.DONE: torch.zeros(1, dtype=torch.bool),
                               keys.TERMINATED: torch.zeros(1, dtype=torch.bool)}, [])

        def _step(self, td):
            self.t += 1
            end = torch.tensor([self.t >= 3])
            return TensorDict({keys.OBS_STATE: torch.tensor([float(self.t)]), keys.REWARD: torch.zeros(1),
                               keys.DONE: end, keys.TERMINATED: end}, [])

        def _set_seed(self, seed):
            pass

    env = TransformedEnv(Line(), Compose(history_transform(3, *history_keys(False)), InitTracker()))
    policy = TensorDictModule(lambda s: torch.zeros(1), in_keys=[keys.OBS_STATE], out_keys=[keys.ACTION])
    online = []
    for _ in range(2):  # two episodes: the history restarts
        td = env.rollout(10, policy, break_when_any_done=True)
        online += td[keys.HISTORY_STATE].tolist()
        assert td[keys.IS_INIT].flatten().tolist() == [True] + [False] * (td.batch_size[0] - 1)
    demo = TensorDict({keys.OBS_STATE: torch.arange(3.0)[:, None], keys.ACTION: torch.zeros(3, 1)}, [3])
    offline = with_history(bc_dataset([(demo, {}), (demo, {})], None), 3)[keys.HISTORY_STATE].tolist()
    assert online == offline == [[0, 0, 0], [0, 0, 1], [0, 1, 2]] * 2


def test_a_chunk_policy_learns_the_next_actions_from_its_history(one_thread):
    torch.manual_seed(0)
    # the next K actions are a fixed function of the last two states: learnable only with the history
    n, k = 512, 4
    s = torch.randn(n, 2, 3)
    target = torch.stack([s[:, 1] - s[:, 0] + j for j in range(k)], 1)  # [N, K, 3]
    data = TensorDict({keys.HISTORY_STATE: s.reshape(n, 6), keys.ACTION: target.reshape(n, k * 3)}, [n])
    policy = make_chunk_policy(0, 3, 3, obs_horizon=2, pred_horizon=k)
    first = torch.nn.functional.mse_loss(policy[0](data.exclude(keys.ACTION))[keys.ACTION], data[keys.ACTION]).item()
    rows = train_bc(policy[0], data, BCConfig(steps=600, batch_size=64, eval_every=600, lr=3e-3))
    assert rows[-1]["loss"] < 0.1 * first
    out = policy.eval()(data[:2].exclude(keys.ACTION))[keys.ACTION]
    assert out.shape == (2, k, 3) and torch.allclose(out, target[:2], atol=0.5)


def test_the_queue_runs_the_policy_once_per_act_horizon_and_restarts_on_a_new_episode():
    calls = []

    class Chunk(torch.nn.Module):
        def forward(self, state):
            calls.append(float(state))
            return torch.arange(4.0)[:, None] + 10 * len(calls)  # [K=4, A=1]

    queue = ActionQueue(TensorDictModule(Chunk(), in_keys=[keys.OBS_STATE], out_keys=[keys.ACTION]), act_horizon=2)
    acts = []
    for t, init in enumerate([True, False, False, False, False, True, False]):
        td = TensorDict({keys.OBS_STATE: torch.tensor(float(t)), keys.IS_INIT: torch.tensor([init])}, [])
        acts.append(float(queue(td)[keys.ACTION]))
    assert calls == [0.0, 2.0, 4.0, 5.0]  # steps 0, 2, 4 predict; step 5 starts an episode mid-chunk
    assert acts == [10, 11, 20, 21, 30, 40, 41]
    with pytest.raises(KeyError, match="InitTracker"):
        queue(TensorDict({keys.OBS_STATE: torch.tensor(0.0)}, []))
    with pytest.raises(ValueError, match="act_horizon"):
        ActionQueue(queue.policy, act_horizon=0)


@pytest.mark.slow
def test_a_planned_demo_replayed_into_the_end_effector_controller_still_solves_its_scene():
    from lavaman_rl.envs.maniskill import ManiSkillEnv

    env = ManiSkillEnv("PickCube-v1", pixels=True, image_size=(32, 32), control_mode="pd_ee_delta_pos")
    try:
        demo = env.demo(0)
        assert env.last_plan_status == "solved" and bool(demo[keys.SUCCESS][-1])
        assert demo[keys.ACTION].shape[-1] == 4 and demo[keys.ACTION].abs().max() <= 1.0  # dx, dy, dz, gripper
        assert demo[keys.OBS_IMAGE].shape[-2:] == (32, 32)
        # the recorded actions solve the scene again from its reset
        env.set_seed(0)
        td = env.reset()
        ok = False
        for a in demo[keys.ACTION]:
            td = env.step(td.set(keys.ACTION, a))["next"]
            ok = ok or bool(td[keys.SUCCESS])
        assert ok
        with pytest.raises(ValueError, match=r"\[T, 8\]"):
            env.replay_demo(torch.zeros(3, 4), 0)
    finally:
        env.close()


def test_best_on_val_keeps_the_best_evaluation_latest_on_ties_and_restores_it():
    from lavaman_rl.train.bc import BestOnVal

    net = torch.nn.Linear(1, 1)
    scores = iter([20.0, 50.0, 50.0, 10.0])
    best = BestOnVal(net, lambda: {"success": next(scores), "outcomes": []})
    with pytest.raises(RuntimeError, match="no val evaluation"):
        best.restore()
    kept = None
    for step in (1, 2, 3, 4):
        with torch.no_grad():
            net.weight.fill_(float(step))
        assert best(None, step)["success"] in (20.0, 50.0, 10.0)
        if step == 3:
            kept = net.weight.detach().clone()
    best.restore()
    assert best.step == 3 and best.success == 50.0 and torch.equal(net.weight, kept)
