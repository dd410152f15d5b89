"""The pipeline core shared by training and evaluation: checkpoints of every trainer (``checkpoint``),
the scalar log (``metrics_log``), minibatch sampling through TorchRL's replay buffer (``sampling``),
mixed precision (``precision``), learning-rate schedules (``schedules``) and the pretext-task metrics
(``pretext_metrics``). It imports only the layers below it (keys, atomic writes, images, text, modules,
envs, data, viz), never ``train``, ``evaluate`` or ``studies`` (``tests/test_layering.py``)."""
