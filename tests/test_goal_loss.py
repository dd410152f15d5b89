"""Fine-tuning options that keep the backbone's goal-image prediction meaningful: the auxiliary
pretext loss on (observation, next observation) and a frozen decoder + goal head."""

import pytest
import torch

from lavaman_rl import keys


@pytest.fixture(scope="module")
def demos(tmp_path_factory, one_thread):
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.data.affordance_samples import AffordanceDemos

    store = collect_oracle_demos("put-block-in-bowl", "train", 2, tmp_path_factory.mktemp("demos"), progress=False)
    return AffordanceDemos([store])


def _model(seed: int = 0):
    from lavaman_rl.train.affordance import build_model

    torch.manual_seed(seed)
    return build_model(None, "tiny", image_size=(160, 80))  # direct goal head: it starts far from the goal


def _goal_loss(model, td) -> float:
    from lavaman_rl.train.affordance import goal_image_loss

    torch.manual_seed(123)  # the same goal mask every time
    with torch.no_grad():
        return float(goal_image_loss(model, td.clone()))


def test_batch_carries_the_next_observation(demos):

    td = demos.batch([0], goal=True)
    episode = demos.episodes[demos.index[0][0]][0]
    assert torch.equal(td.get(keys.LABEL_GOAL_IMAGE)[0], episode.get(("next", *keys.OBS_IMAGE))[demos.index[0][1]])
    assert not torch.equal(td.get(keys.LABEL_GOAL_IMAGE), td.get(keys.OBS_IMAGE))  # the action moved something
    assert keys.LABEL_GOAL_IMAGE not in demos.batch([0]).keys(include_nested=True)


def test_augmentation_moves_the_goal_with_the_observation(demos):
    from lavaman_rl.train.affordance import augment_demo_batch

    td = demos.batch([0, 1], goal=True)
    td.set(keys.LABEL_GOAL_IMAGE, td.get(keys.OBS_IMAGE).clone())  # goal == observation before the transform ...
    before = td.get(keys.OBS_IMAGE).clone()
    augment_demo_batch(td, 3.14, 0.1, torch.Generator().manual_seed(0))
    assert not torch.equal(td.get(keys.OBS_IMAGE), before)
    assert torch.equal(td.get(keys.LABEL_GOAL_IMAGE), td.get(keys.OBS_IMAGE))  # ... and after it


def test_goal_loss_trains_the_goal_prediction(demos, tmp_path):
    from lavaman_rl.core.metrics_log import read_metrics
    from lavaman_rl.train.affordance import FinetuneConfig, finetune

    fixed = demos.batch(list(range(len(demos))), goal=True)
    cfg = dict(steps=15, batch_size=2, lr=1e-3, backbone_lr=1e-3, warmup_steps=1, augment=False, amp="fp32",
               save_every=15, log_every=5)
    with_aux, without = _model(), _model()
    start = _goal_loss(with_aux, fixed)
    assert start == pytest.approx(_goal_loss(without, fixed))
    finetune(with_aux, demos, FinetuneConfig(**cfg, goal_loss=10.0), tmp_path / "aux", progress=False)
    finetune(without, demos, FinetuneConfig(**cfg), tmp_path / "plain", progress=False)
    aux, plain = _goal_loss(with_aux, fixed), _goal_loss(without, fixed)
    assert aux < 0.5 * start and aux < 0.5 * plain
    logged = read_metrics(tmp_path / "aux")
    assert "goal_loss" in logged[-1] and logged[-1]["goal_loss"] < logged[0]["goal_loss"]
    assert "goal_loss" not in read_metrics(tmp_path / "plain")[-1]
    with pytest.raises(ValueError, match="goal_loss"):
        FinetuneConfig(goal_loss=-1.0)


def test_freeze_goal_keeps_the_decoder_and_goal_head(demos, tmp_path):
    from lavaman_rl.train.affordance import FinetuneConfig, finetune

    model = _model()
    frozen = {k: v.clone() for k, v in [*model.backbone.decoder.state_dict().items(),
                                        *model.backbone.head.state_dict().items()]}
    encoder = {k: v.clone() for k, v in model.backbone.encoder.state_dict().items()}
    finetune(model, demos, FinetuneConfig(steps=3, batch_size=2, warmup_steps=1, save_every=3, amp="fp32", freeze_goal=True),
             tmp_path / "run", progress=False)
    after = dict([*model.backbone.decoder.state_dict().items(), *model.backbone.head.state_dict().items()])
    assert all(torch.equal(after[k], v) for k, v in frozen.items())
    assert any(not torch.equal(model.backbone.encoder.state_dict()[k], v) for k, v in encoder.items())
