"""The trainers' dataclass configs in Hydra's ConfigStore, so every recipe shares one schema per
trainer (unknown keys and wrong types are errors when a recipe's config is composed):

=================  ======================================  ==============================================
group / name       dataclass                               used by (config node)
=================  ======================================  ==============================================
``pretrain/base``  :class:`~.pretrain.PretrainConfig`      pretrain_goal_image, main_job, bc_franka_kitchen
                                                           (``pretrain``)
``finetune/base``  :class:`~.affordance.FinetuneConfig`    finetune_tabletop, data_efficiency (``train``),
                                                           main_job (``finetune``), ablations
``bc/base``        :class:`~.bc.BCConfig`                  bc_franka_kitchen, bc_maniskill (``bc``)
``grounding/base`` :class:`~.grounding.GroundingConfig`    grounding_ocid (``train``)
``pretext/base``   :class:`~lavaman_rl.evaluate.            ablations (``pretext``), reproduce (``fig6.pretext``)
                   pretext_metrics.PretextSpec`
=================  ======================================  ==============================================

A recipe calls :func:`register_configs` before ``@hydra.main`` and names the node in its defaults list,
e.g. ``- pretrain@pretrain: base``. The dataclass holds every default once: a recipe's YAML lists
only the fields it changes (``tests/test_configs.py`` fails on a YAML value equal to the schema's
default), and the recipe reads the node as its dataclass with ``OmegaConf.to_object(cfg.pretrain)``. It also registers two integer resolvers for values derived from
others, ``${floordiv:${.steps},10}`` and ``${max:50,${floordiv:${.steps},3}}``. The knobs share names across the configs: ``steps``,
``warmup_steps``, ``batch_size``, ``save_every``, ``keep_last``, ``amp``, ``log_every``, ``seed``.
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from lavaman_rl.evaluate.pretext_metrics import PretextSpec
from lavaman_rl.train.affordance import FinetuneConfig
from lavaman_rl.train.bc import BCConfig
from lavaman_rl.train.grounding import GroundingConfig
from lavaman_rl.train.pretrain import PretrainConfig

__all__ = ["register_configs", "SCHEMAS"]

SCHEMAS = {"pretrain": PretrainConfig, "finetune": FinetuneConfig, "bc": BCConfig, "grounding": GroundingConfig,
           "pretext": PretextSpec}


def register_configs() -> None:
    """Store every schema of ``SCHEMAS`` as ``<group>/base`` (idempotent)."""
    cs = ConfigStore.instance()
    for group, schema in SCHEMAS.items():
        cs.store(group=group, name="base", node=schema)
    for name, fn in (("floordiv", lambda a, b: int(a) // int(b)), ("max", lambda *xs: max(int(x) for x in xs))):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


def compose_config(config_dir, name: str, overrides: list[str]):
    """Recipe config ``name`` of ``config_dir`` composed with Hydra ``overrides`` (inside a running Hydra
    app whose search path holds it, or on its own): one recipe reading another's config."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(name, overrides=list(overrides))
    with initialize_config_dir(config_dir=str(config_dir), version_base=None):
        return compose(name, overrides=list(overrides))
