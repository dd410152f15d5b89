"""The ablations of paper Fig. 6: which parts of the goal-image pretraining matter?

Every variant is the pretraining recipe's configuration (``recipes/pretrain_goal_image.py``, the
*base*) with one switch changed, pretrained on the same pairs, scored on the same held-out pairs with
the pretext metrics (:mod:`lavaman_rl.evaluate.pretext_metrics`) and fine-tuned on the same demonstrations
with the same steps and seed (:func:`lavaman_rl.studies.data_efficiency.run_cell`).

Axes (one panel each in the plot, one table each in ``table.md``):

- ``strategy`` (paper Fig. 6a): ``base`` (every component), ``no_fusion`` (``pretrain.fusion=false``:
  no fusion blocks, the text reaches the decoder only as cross-attention memory), ``no_oopp`` (the
  pairs of source ``oopp`` dropped: ``pretrain.source_weights`` gives them weight 0 and every other source
  its pair count, so the remaining pairs are drawn as in the base), ``symmetric_mask``
  (``pretrain.asymmetric_mask=false``: the start image is masked too, at ``pretrain.start_mask_ratio``);
- ``mask_ratio`` (paper Fig. 6b): ``mask_<r>`` (``pretrain.mask_ratio=r``); the base's own ratio is the
  base itself, which sits on both panels.

Scores per variant:

- pretext: :func:`~lavaman_rl.evaluate.pretext_metrics.evaluate_pretext` of the variant's model on the
  held-out pairs with the goal hidden at one common ratio for every variant (``PretextSpec.mask_ratio``)
  and the start image whole, as the model sees it when fine-tuned (a variant's own training masks
  would make the mask-ratio variants incomparable). The ranking metric is
  ``changed_gain_vs_copy_start`` (1 − changed-patch MSE / copy-start's, higher is better);
- fine-tuning: the test score of the checkpoint chosen on val seeds, per task and averaged over tasks,
  with 95 % bootstrap intervals over episodes, and the lift over the base with its interval.

Layout of a study directory ``out``::

    out/data/                               pair sets (the pretraining recipe's simulator pairs)
    out/demos/<task>/                       fine-tuning demonstrations (DemoStore)
    out/variants/<name>/pretrain/           the pretraining run (lavaman_rl.train.pretrain)
    out/variants/<name>/pretext/            results.json, grid.png, pretext.rrd at the common ratio
    out/variants/<name>/result.json         the variant's scores; present = finished
    out/finetune/<n>demos/<name>/<task>/    fine-tuning cells (lavaman_rl.studies.data_efficiency)
    out/results.json  out/table.md  out/ablations.png

A variant whose ``result.json`` holds the same settings is skipped on a rerun; an unfinished one
resumes inside its stages (pretraining checkpoints, fine-tuning cells).
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

from lavaman_rl.atomic import read_json, save_figure
from lavaman_rl.evaluate.pretext_metrics import PretextSpec
from lavaman_rl.evaluate.tables import average_interval, format_score, lift, write_json, write_results

__all__ = [
    "AXES", "BASE", "OOPP_SOURCE", "Variant", "fig6_variants", "select_variants", "switches", "variant_config",
    "config_diff", "check_run_dir", "score_pretext", "FinetuneSpec", "Study", "exclusive", "run_variant", "read_variant",
    "aggregate", "markdown", "plot_series", "plot", "write_outputs",
]

BASE = "base"
OOPP_SOURCE = "oopp"  # pair source of the OOPP simulator tasks (lavaman_rl.data.sim_pairs.source_name)
AXES = {
    "strategy": "Effect of the pre-training strategy (paper Fig. 6a)",
    "mask_ratio": "Effect of the masking ratio (paper Fig. 6b)",
}
RANK_PRETEXT = "changed_gain_vs_copy_start"  # higher is better
# PretrainConfig fields that change neither the data, the model nor the optimisation
_BOOKKEEPING = {"log_every", "eval_every", "viz_every", "save_every", "keep_last", "stop_after",
                "eval_batches", "threads", "num_workers", "device", "final_eval"}


@dataclass
class Variant:
    """One pretraining configuration of the study.

    Attributes:
        name: directory and Hydra name (``base``, ``no_fusion``, ``mask_0.5``, ...).
        label: row label in the paper's wording.
        axes: the panels it appears on (``AXES`` keys).
        set: pretraining-config switches, dotted key → value (e.g. ``{"pretrain.fusion": False}``).
        drop_sources: pair sources left out of training (their ``pretrain.source_weights`` entry is 0).
    """

    name: str
    label: str
    axes: tuple[str, ...]
    set: dict[str, Any] = field(default_factory=dict)
    drop_sources: tuple[str, ...] = ()


def _ratio_name(r: float) -> str:
    return f"mask_{r:g}"


def fig6_variants(mask_ratios=(0.5, 0.75, 0.9, 0.95), base_mask_ratio: float = 0.95) -> list[Variant]:
    """The variants of paper Fig. 6 in panel order: the strategy axis, then one variant per mask ratio
    other than ``base_mask_ratio`` (the base's own ratio, where the base is the point)."""
    ratios = [float(r) for r in mask_ratios]
    bad = [r for r in ratios if not 0.0 <= r <= 1.0]
    if bad:
        raise ValueError(f"mask_ratios: expected values in [0, 1], got {bad}")
    if len(set(ratios)) != len(ratios):
        raise ValueError(f"mask_ratios: repeated values in {ratios}")
    out = [
        Variant(BASE, "LaVA-Man (every component)", ("strategy", "mask_ratio")),
        Variant("no_fusion", "w/o fusion module", ("strategy",), {"pretrain.fusion": False}),
        Variant("no_oopp", "w/o OOPP data", ("strategy",), drop_sources=(OOPP_SOURCE,)),
        Variant("symmetric_mask", "w/o asym. mask", ("strategy",), {"pretrain.asymmetric_mask": False}),
    ]
    out += [Variant(_ratio_name(r), f"mask ratio {r:g}", ("mask_ratio",), {"pretrain.mask_ratio": r})
            for r in sorted(ratios) if not math.isclose(r, float(base_mask_ratio))]
    return out


def select_variants(variants: list[Variant], names) -> list[Variant]:
    """The variants named in ``names`` (None: all), in study order; a ``ValueError`` names unknown ones."""
    if names is None:
        return list(variants)
    names = [str(n) for n in names]
    known = [v.name for v in variants]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"variants: unknown {unknown}; this study has {known} (mask_<r> for each of `mask_ratios` "
                         f"but the base's own ratio, which is `{BASE}`)")
    return [v for v in variants if v.name in names]


def switches(v: Variant, sources: dict[str, int] | None) -> dict[str, Any]:
    """The dotted-key settings ``v`` changes in the base pretraining config. ``drop_sources`` becomes
    ``pretrain.source_weights``: 0 for a dropped source, its pair count for every other one of
    ``sources`` ({source: pairs}, the training pair set's ``PairDataset.summary()``)."""
    out = dict(v.set)
    if v.drop_sources:
        if sources is None:
            raise ValueError(f"variant {v.name}: the pair counts per source are needed to drop {list(v.drop_sources)}")
        missing = [s for s in v.drop_sources if s not in sources]
        if missing:
            raise ValueError(f"variant {v.name}: drops source(s) {missing}, but the training pairs have only "
                             f"{sorted(sources)}; add OOPP tasks (packing-*) to the pair set")
        if all(s in v.drop_sources for s in sources):
            raise ValueError(f"variant {v.name}: dropping {list(v.drop_sources)} leaves no training pairs "
                             f"(sources {sorted(sources)})")
        out["pretrain.source_weights"] = {s: (0 if s in v.drop_sources else int(n)) for s, n in sorted(sources.items())}
    return out


_ABSENT = object()


def variant_config(base: DictConfig, v: Variant, sources: dict[str, int] | None, out_dir) -> DictConfig:
    """A copy of the pretraining recipe's composed config ``base`` with ``v``'s switches and
    ``out=out_dir``. A switch naming a key the config does not have is a ``KeyError``."""
    cfg = copy.deepcopy(base)
    for key, value in switches(v, sources).items():
        if OmegaConf.select(cfg, key, default=_ABSENT) is _ABSENT:
            raise KeyError(f"variant {v.name}: the pretraining config has no key {key!r}")
        with open_dict(cfg):
            OmegaConf.update(cfg, key, value, merge=False)
    with open_dict(cfg):
        cfg.out = str(out_dir)
    return cfg


def _flatten(x, prefix: str = "") -> dict[str, Any]:
    if isinstance(x, dict) and x:
        out = {}
        for k, val in x.items():
            out.update(_flatten(val, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: x}


def config_diff(a, b) -> dict[str, tuple[Any, Any]]:
    """``{dotted key: (value in a, value in b)}`` for every leaf where two configs (DictConfig or
    dict) differ; a key present on one side only has ``None`` on the other."""
    fa = _flatten(OmegaConf.to_container(a, resolve=True) if OmegaConf.is_config(a) else a)
    fb = _flatten(OmegaConf.to_container(b, resolve=True) if OmegaConf.is_config(b) else b)
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


@dataclass
class FinetuneSpec:
    """Tabletop fine-tuning shared by every variant: the same demos budget, steps, seed and episodes."""

    tasks: list[str] = field(default_factory=lambda: ["put-block-in-bowl"])  # []: pretext only
    n_demos: int = 10
    steps: int = 600
    save_every: int = 200
    n_val: int = 20
    n_test: int = 50
    n_train_scenes: int = 0
    mode: str = "seen"
    train: dict = field(default_factory=dict)  # FinetuneConfig fields (steps / save_every from above)
    model: dict = field(default_factory=dict)  # the backbone shape run_cell needs for a scratch init

    def __post_init__(self):
        self.tasks = [str(t) for t in self.tasks]
        if self.tasks and (int(self.n_demos) < 1 or int(self.steps) < 1 or int(self.save_every) < 1 or int(self.n_test) < 1):
            raise ValueError(f"finetune: n_demos, steps, save_every and n_test must be >= 1, got {self.n_demos}, "
                             f"{self.steps}, {self.save_every}, {self.n_test}")


@dataclass
class Study:
    """Where a study's shared inputs live and how each variant is scored."""

    out: Path
    pairs: Path  # training pair root
    heldout: Path | None  # held-out pair root; None: the pretraining's val_fraction split of ``pairs``
    extra_heldout: dict = field(default_factory=dict)  # {name: pair root}, evaluated at the end of pretraining
    demos_root: Path | None = None  # <root>/<task>/ DemoStores; None: out/demos
    pretext: PretextSpec = field(default_factory=PretextSpec)
    finetune: FinetuneSpec = field(default_factory=FinetuneSpec)
    threads: int = 1  # torch threads of the fine-tuning

    def __post_init__(self):
        self.out, self.pairs = Path(self.out), Path(self.pairs)
        self.heldout = Path(self.heldout) if self.heldout is not None else None
        self.demos_root = Path(self.demos_root) if self.demos_root is not None else self.out / "demos"

    def variant_dir(self, name: str) -> Path:
        return self.out / "variants" / name


@contextmanager
def exclusive(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if needed) for the block: the jobs of a sweep
    that share ``out`` build the shared pair set and demonstrations one at a time."""
    import fcntl

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _json_plain(x):
    return json.loads(json.dumps(x, default=str))


def check_run_dir(run_dir: Path, pcfg) -> None:
    """A pretraining run directory trained with other settings than ``pcfg`` (apart from bookkeeping
    fields such as ``stop_after`` or ``threads``) is a ``ValueError`` naming the difference."""
    meta = Path(run_dir) / "run.json"
    if meta.is_file():
        have = read_json(meta, "pretraining run metadata").get("config", {})
        diff = {k: v for k, v in config_diff(have, _json_plain(asdict(pcfg))).items() if k not in _BOOKKEEPING}
        if diff:
            raise ValueError(f"{run_dir}: pretrained with other settings {diff} (recorded, wanted); "
                             f"use another `out` or remove the directory")


def _pretrain_stage(pcfg, study: Study, run_dir: Path) -> dict | None:
    """Pretrain (resuming) in ``run_dir``; the finished run's summary, or None when this call stopped
    early (``stop_after``). A run directory trained with other settings is a ``ValueError``."""
    from lavaman_rl.train.pretrain import pretrain

    check_run_dir(run_dir, pcfg)
    summary_path = run_dir / "summary.json"
    if summary_path.is_file():
        summary = read_json(summary_path, "pretraining summary")
        if summary.get("finished") and (run_dir / "model" / "config.json").is_file():
            return summary
    summary = pretrain(pcfg, study.pairs, run_dir, heldout_root=study.heldout, extra_heldout=study.extra_heldout)
    return summary if summary.get("finished") else None


def heldout_pairs(pcfg, study: Study):
    """The held-out ``PairDataset`` the variant is scored on: ``study.heldout``, or the split the
    pretraining itself holds out (``val_fraction`` with its seed)."""
    from lavaman_rl.data.pairs import PairDataset

    if study.heldout is not None:
        return PairDataset(study.heldout, image_size=pcfg.image_size)
    return PairDataset(study.pairs, image_size=pcfg.image_size).split(pcfg.val_fraction, pcfg.seed)[1]


def _pretext_stage(pcfg, study: Study, model_dir: Path, out_dir: Path) -> dict:
    """``score_pretext`` of the model in ``model_dir`` on the variant's held-out pairs."""
    return score_pretext(model_dir, heldout_pairs(pcfg, study), study.pretext, out_dir)


def score_pretext(init: str | os.PathLike, ds, spec: PretextSpec, out_dir: Path) -> dict:
    """``evaluate_pretext`` of the backbone ``init`` (a shipped name or a ``save_lavaman`` directory) on
    the pairs ``ds`` at ``spec``'s common goal mask ratio, the start image whole; reuses
    ``out_dir/results.json`` written with the same settings."""
    import torch

    from lavaman_rl.evaluate.pretext_metrics import evaluate_pretext
    from lavaman_rl.modules import load_lavaman

    n = len(ds) if not spec.batches else min(len(ds), spec.batches * spec.batch_size)
    res_path = Path(out_dir) / "results.json"
    if res_path.is_file():
        old = read_json(res_path, "pretext results")
        if (old.get("n_pairs"), old.get("seed")) == (n, spec.seed) and math.isclose(old.get("mask_ratio", -1), spec.mask_ratio):
            return old
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model = load_lavaman(init).to(device)
    model.masker.mask_ratio = float(spec.mask_ratio)
    model.masker.mask_start_ratio = 0.0
    return evaluate_pretext(model, ds, out_dir, batch_size=spec.batch_size, n_batches=spec.batches or None,
                            seed=spec.seed, device=device)


def _finetune_stage(v: Variant, study: Study, model_dir: Path) -> dict | None:
    """Every fine-tuning task of the study from the variant's pretrained backbone (``run_cell``)."""
    from lavaman_rl.studies.data_efficiency import Cell, run_cell

    f = study.finetune
    if not f.tasks:
        return None
    rows = {}
    for task in f.tasks:
        cell = Cell(int(f.n_demos), v.name, task, str(model_dir), int(f.steps), int(f.save_every))
        rows[task] = run_cell(cell, str(study.out / "finetune"), str(study.demos_root), dict(f.train), dict(f.model),
                              int(f.n_val), int(f.n_test), int(f.n_train_scenes), f.mode, threads=study.threads,
                              progress=True)
    groups = [rows[t]["episode_scores"] for t in f.tasks]
    keep = ("score", "score_interval", "success_rate", "n_episodes", "checkpoint", "val_score", "n_val", "final_loss",
            "train_scenes_score", "episode_scores")
    return {"n_demos": int(f.n_demos), "tasks": {t: {k: rows[t][k] for k in keep} for t in f.tasks},
            "average": {"score": float(np.mean([rows[t]["score"] for t in f.tasks])),
                        "score_interval": list(average_interval(groups)), "n_tasks": len(f.tasks)}}


def _fingerprint(pcfg, study: Study) -> dict:
    pre = {k: v for k, v in _json_plain(asdict(pcfg)).items() if k not in _BOOKKEEPING}
    return _json_plain({"pretrain": pre, "pretext": asdict(study.pretext), "finetune": asdict(study.finetune)})


def run_variant(v: Variant, pcfg, study: Study, resolved: dict | None = None) -> dict | None:
    """Pretrain ``v`` (``pcfg``: its ``PretrainConfig``), score it on the pretext task and by
    fine-tuning, write ``variants/<name>/result.json`` and return it. A variant whose result was written
    with the same settings is read back, not rerun; None when the pretraining stopped early
    (``stop_after``; a rerun continues). ``resolved``: the switches as applied (for the record)."""
    vdir = study.variant_dir(v.name)
    fp = _fingerprint(pcfg, study)
    res_path = vdir / "result.json"
    if res_path.is_file():
        old = read_json(res_path, "variant result")
        if old.get("fingerprint") == fp:
            return old
    seconds = {}
    t = time.time()
    summary = _pretrain_stage(pcfg, study, vdir / "pretrain")
    seconds["pretrain"] = time.time() - t
    if summary is None:
        return None
    model_dir = vdir / "pretrain" / "model"
    t = time.time()
    pretext = _pretext_stage(pcfg, study, model_dir, vdir / "pretext")
    seconds["pretext"] = time.time() - t
    t = time.time()
    finetune = _finetune_stage(v, study, model_dir)
    seconds["finetune"] = time.time() - t
    res = {
        "name": v.name, "label": v.label, "axes": list(v.axes), "mask_ratio": float(pcfg.mask_ratio),
        "switches": _json_plain(resolved if resolved is not None else v.set),
        "pretrain": {k: summary.get(k) for k in ("step", "total_steps", "first_loss", "last_loss", "amp")}
        | {"pretext_own_masks": summary.get("pretext")},
        "pretext": pretext, "finetune": finetune, "seconds": seconds, "fingerprint": fp,
    }
    write_json(res, res_path)
    return res


def read_variant(out: str | os.PathLike, name: str) -> dict | None:
    """A finished variant's ``result.json`` (None when absent)."""
    path = Path(out) / "variants" / name / "result.json"
    return read_json(path, "variant result", missing=None)


# ---------------------------------------------------------------------------------------------
# aggregation, table, plot
# ---------------------------------------------------------------------------------------------
def _rank_key(row: dict, by: str):
    if by == "finetune":
        return (row["finetune"]["average"]["score"], row["pretext"].get(RANK_PRETEXT, float("-inf")))
    return (row["pretext"].get(RANK_PRETEXT, float("-inf")),)


def aggregate(results: dict[str, dict | None], variants: list[Variant], tasks: list[str],
              lifts: dict[str, dict] | None = None) -> dict:
    """The study's results from per-variant results (``{name: result or None}``, ``run_variant`` /
    ``read_variant``): per variant its pretext and fine-tuning scores and its lift over the base (the
    difference of the task-averaged test scores with a 95 % interval); per axis the variants in panel
    order and ranked best first, by the fine-tuning average when every finished variant of the axis
    has one, else by the pretext ``changed_gain_vs_copy_start``. ``lifts`` (``{variant: {delta,
    delta_interval, ...}}``, e.g. paired run-episode differences of replicated fine-tuning) replaces the
    episode-bootstrap lift of a single fine-tuning per task."""
    base = results.get(BASE)
    rows = []
    for v in variants:
        r = results.get(v.name)
        row = {"name": v.name, "label": v.label, "axes": list(v.axes), "finished": r is not None}
        if "pretrain.mask_ratio" in v.set:  # known before the variant has run (its row's place on panel (b))
            row["mask_ratio"] = float(v.set["pretrain.mask_ratio"])
        if r is not None:
            row.update(mask_ratio=r["mask_ratio"], switches=r.get("switches", {}), pretext=r["pretext"],
                       pretrain={k: val for k, val in r["pretrain"].items() if k != "pretext_own_masks"},
                       seconds=r.get("seconds", {}))
            ft = r.get("finetune")
            row["finetune"] = None if ft is None else {
                "n_demos": ft["n_demos"], "average": ft["average"],
                "tasks": {t: {k: val for k, val in c.items() if k != "episode_scores"} for t, c in ft["tasks"].items()}}
            row["lift"] = None if lifts is None else lifts.get(v.name)
            bft = base.get("finetune") if base is not None else None
            if lifts is None and ft is not None and bft is not None and v.name != BASE and set(ft["tasks"]) == set(bft["tasks"]):
                ts = sorted(ft["tasks"])
                row["lift"] = lift([ft["tasks"][t]["episode_scores"] for t in ts], [bft["tasks"][t]["episode_scores"] for t in ts])
            if base is not None and RANK_PRETEXT in r["pretext"] and RANK_PRETEXT in base["pretext"]:
                row["pretext_delta"] = r["pretext"][RANK_PRETEXT] - base["pretext"][RANK_PRETEXT]
        rows.append(row)
    by_name = {r["name"]: r for r in rows}
    panels, ranking, ranked_by = {}, {}, {}
    for axis in AXES:
        names = [r["name"] for r in rows if axis in r["axes"]]
        if not names:
            continue
        if axis == "strategy":  # the paper's row order: the ablations, then the full model
            names = [n for n in names if n != BASE] + [n for n in names if n == BASE]
        else:
            names = sorted(names, key=lambda n: by_name[n].get("mask_ratio", math.inf))
        panels[axis] = names
        done = [by_name[n] for n in names if by_name[n]["finished"]]
        by = "finetune" if done and all(r["finetune"] is not None for r in done) else "pretext"
        ranked_by[axis] = "fine-tuning average score" if by == "finetune" else f"pretext {RANK_PRETEXT}"
        ranking[axis] = [r["name"] for r in sorted(done, key=lambda r: _rank_key(r, by), reverse=True)]
    return {"base": BASE, "tasks": list(tasks), "axes": {a: AXES[a] for a in panels}, "variants": rows,
            "panels": panels, "ranking": ranking, "ranked_by": ranked_by,
            "missing": [r["name"] for r in rows if not r["finished"]]}


def _pct(x) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def _interval_pct(x, ci) -> str:
    if x is None:
        return "—"
    s = _pct(x)
    if ci and all(c == c for c in ci):
        s += f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"
    return s


def markdown(res: dict) -> str:
    """One table per axis, rows in the paper's order (Fig. 6a: the ablations, then the full model;
    Fig. 6b: by mask ratio): fine-tuning test score per task and averaged, the lift over the base, and
    the pretext metrics at the common goal mask ratio; then the ranking per axis."""
    tasks = res["tasks"]
    rows = {r["name"]: r for r in res["variants"]}
    lines = []
    for axis, names in res["panels"].items():
        first = "variant" if axis == "strategy" else "mask ratio"
        head = [first] + tasks + (["average", "lift over base"] if tasks else []) + [
            "changed-patch MSE", "gain vs copy-start", "gain vs shuffled text", "localisation (chance)"]
        lines += [f"### {res['axes'][axis]}", "", "| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        for n in names:
            r = rows[n]
            name = (r["label"] if axis == "strategy" else f"{r.get('mask_ratio', float('nan')):g}") + (
                " (base)" if n == BASE else "")
            if not r["finished"]:
                lines.append(f"| {name} | " + " | ".join(["not run"] * (len(head) - 1)) + " |")
                continue
            cells = []
            ft = r["finetune"]
            for t in tasks:
                c = (ft or {}).get("tasks", {}).get(t)
                cells.append(format_score(c["score"], c["score_interval"]) + f" (n={c['n_episodes']})" if c else "—")
            if tasks:
                cells.append(format_score(ft["average"]["score"], ft["average"]["score_interval"]) if ft else "—")
                lf = r.get("lift")
                cells.append(format_score(lf["delta"], lf["delta_interval"]) if lf else "—")
            p = r["pretext"]
            cells += [f"{p['changed_model_mse']:.4f} (copy {p['changed_copy_start_mse']:.4f})",
                      _interval_pct(p.get("changed_gain_vs_copy_start"), p.get("changed_gain_vs_copy_start_ci95")),
                      _interval_pct(p.get("changed_gain_vs_shuffled"), p.get("changed_gain_vs_shuffled_ci95")),
                      f"{_pct(p.get('loc_model'))} ({_pct(p.get('loc_chance'))})"]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        order = " > ".join(res["ranking"].get(axis, [])) or "—"
        lines += ["", f"Ranked by {res['ranked_by'][axis]}: {order}", ""]
    if res.get("missing"):
        lines += [f"Not finished: {', '.join(res['missing'])}", ""]
    return "\n".join(lines)


def plot_series(res: dict) -> dict[str, dict[str, list[dict]]]:
    """What ``plot`` draws: ``{metric: {axis: [{name, label, x, y, lo, hi}]}}`` for metric
    ``finetune`` (average test score, its interval) and ``pretext`` (changed-patch gain vs copy-start
    in %, its interval), finished variants only, in panel order; x is the mask ratio on the
    ``mask_ratio`` axis and the row index on the ``strategy`` axis."""
    rows = {r["name"]: r for r in res["variants"]}
    out: dict = {"finetune": {}, "pretext": {}}
    for axis, names in res["panels"].items():
        for metric in out:
            pts = []
            for i, n in enumerate(names):
                r = rows[n]
                if not r["finished"]:
                    continue
                if metric == "finetune":
                    if r["finetune"] is None:
                        continue
                    y, (lo, hi) = r["finetune"]["average"]["score"], r["finetune"]["average"]["score_interval"]
                else:
                    p = r["pretext"]
                    if RANK_PRETEXT not in p:
                        continue
                    ci = p.get(f"{RANK_PRETEXT}_ci95") or [float("nan")] * 2
                    y, lo, hi = 100 * p[RANK_PRETEXT], 100 * ci[0], 100 * ci[1]
                x = r["mask_ratio"] if axis == "mask_ratio" else i
                pts.append({"name": n, "label": r["label"], "x": float(x), "y": float(y), "lo": float(lo), "hi": float(hi)})
            if pts:
                out[metric][axis] = pts
    return out


def plot(res: dict, path: str | os.PathLike) -> None:
    """PNG in the layout of paper Fig. 6: one column per axis ((a) strategy as bars, (b) mask ratio
    as a line over a log axis), one row per metric (fine-tuning score, pretext gain), 95 % intervals
    as error bars, the base in a highlight colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = plot_series(res)
    metrics = [m for m in ("finetune", "pretext") if series[m]]
    axes_names = [a for a in res["panels"] if any(a in series[m] for m in metrics)]
    if not metrics or not axes_names:
        raise ValueError("ablations plot: no finished variant to plot")
    ylabels = {"finetune": "fine-tuning test score ↑", "pretext": "changed-patch gain\nvs copy-start (%) ↑"}
    fig, grid = plt.subplots(len(metrics), len(axes_names), figsize=(4.6 * len(axes_names), 3.0 * len(metrics)),
                             squeeze=False)
    for i, metric in enumerate(metrics):
        for j, axis in enumerate(axes_names):
            ax = grid[i][j]
            pts = series[metric].get(axis, [])
            if not pts:
                ax.set_axis_off()
                continue
            y = np.array([p["y"] for p in pts])
            err = np.array([[p["y"] - p["lo"] for p in pts], [p["hi"] - p["y"] for p in pts]])
            err = np.where(np.isfinite(err), np.maximum(err, 0), 0)
            colours = ["#e07a5f" if p["name"] == BASE else "#8ecae6" for p in pts]
            if axis == "strategy":
                pos = np.arange(len(pts))
                ax.barh(pos, y, xerr=err, color=colours, capsize=3)
                ax.set_yticks(pos, [p["label"] for p in pts], fontsize=8)
                ax.set_xlabel(ylabels[metric], fontsize=8)
                ax.grid(axis="x", alpha=0.3)
                if metric == "finetune":
                    ax.set_xlim(0, 100)
            else:
                x = np.array([p["x"] for p in pts])
                ax.errorbar(x, y, yerr=err, color="#8ecae6", marker="o", capsize=3, linestyle="--")
                for p, c in zip(pts, colours):
                    ax.plot([p["x"]], [p["y"]], "o", color=c, zorder=3)
                ax.set_xscale("log")
                ax.set_xticks(x, [f"{v:g}" for v in x])
                ax.minorticks_off()
                ax.set_xlabel("mask ratio", fontsize=8)
                ax.set_ylabel(ylabels[metric], fontsize=8)
                ax.grid(alpha=0.3)
                if metric == "finetune":
                    ax.set_ylim(0, 100)
            if i == 0:
                ax.set_title(f"({'abcdefgh'[j]}) {res['axes'][axis]}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def write_outputs(res: dict, out: str | os.PathLike) -> None:
    """``results.json``, ``table.md`` and (when a variant has finished) ``ablations.png`` under ``out``."""
    write_results(out, res, markdown(res))
    if any(r["finished"] for r in res["variants"]):
        plot(res, Path(out) / "ablations.png")
