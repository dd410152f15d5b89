"""Studies that train and then evaluate: one fine-tuned method end to end (``finetune_eval``), the
data-efficiency grid (``data_efficiency``) and the Fig. 6 ablations (``ablations``). The layer above
``train`` and ``evaluate``, which never import each other."""
