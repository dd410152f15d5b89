"""Studies: many trainings and evaluations laid out as cells with committed records (the replicated
lift study ``lift_study`` / ``replicates``, the paper's tables ``reproduce`` and ``grounding_table``),
the data-efficiency grid (``data_efficiency``) and the Fig. 6 ablations (``ablations``). The top layer,
above ``train``."""
