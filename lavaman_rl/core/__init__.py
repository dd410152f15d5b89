"""What every trainer and evaluator shares, below the models and the data: checkpoints (``checkpoint``),
the device helper (``device``), the scalar log (``metrics_log``), minibatch sampling through TorchRL's
replay buffer (``sampling``), mixed precision (``precision``) and learning-rate schedules
(``schedules``). It imports only the first layer (atomic writes), so any layer above may use it
(``tests/test_layering.py``)."""
