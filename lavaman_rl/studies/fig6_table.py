"""Paper Fig. 6 in the reproduce protocol (``recipes/reproduce.py table=fig6``), as committed records.

Which parts of the goal-image pretraining matter? Every variant of ``lavaman_rl.studies.ablations``
(the pretraining recipe with one switch changed) is pretrained at the scale of the shipped weights
(the ``tiny_tabletop`` preset: its pairs and its 12,000-step schedule, ended at step ``end_at``) and
scored in two kinds of cell:

- ``PretrainCell``: pretrain (``lavaman_rl.train.pretrain``, resumable inside ``work``), keep the
  checkpoint with the lowest held-out pretext loss (the rule that chose the shipped weights), write
  its weights to ``<records>/fig6/weights/<variant>/`` (committed: a later clone's fine-tuning cells
  load them), and score it with the pretext metrics at one goal mask ratio for every variant, the
  start image whole (``ablations.score_pretext``), on the held-out pairs and on the held-out OOPP
  classes. The base is the shipped backbone itself (this recipe made it): its cell only scores it.
- fine-tuning cells: the lift study's ``Replicate`` cells (same tasks, runs, demonstrations, steps,
  selection and test seeds) from the variant's weights. The base's cells are the lift study's own
  ``shipped`` records, read where that study keeps them (``base_records``); ``read_record`` refuses
  them if the protocol differs.

Records::

    <records>/fig6/pretrain/<variant>.json                        a pretraining cell
    <records>/fig6/weights/<variant>/{config.json,model.safetensors}   its chosen checkpoint
    <records>/fig6/finetune/<n>demos/<variant>/<task>/run<r>.json    a fine-tuning cell (replicates)

``summarise`` rebuilds Fig. 6 from the records alone: per variant the pretext metrics and the
fine-tuning score over tasks and runs (rliable run-episode bootstrap), and each variant's paired
difference from the base, in ``ablations.aggregate``'s layout (so ``ablations.markdown`` and
``ablations.plot`` draw it).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from lavaman_rl.atomic import read_json
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import lift_study
from lavaman_rl.evaluate.pretext_metrics import PretextSpec
from lavaman_rl.studies.ablations import BASE, Variant, aggregate, check_run_dir, config_diff, score_pretext
from lavaman_rl.studies.replicates import Replicate, read_record, study_status, weights_sha256

__all__ = ["Fig6Target", "PretrainCell", "BASE_ROW", "pretrain_cells", "finetune_cells", "weights_dir", "pretrain_record_path",
           "pretrain_settings", "read_pretrain_record", "read_finetune_record", "lowest_heldout_checkpoint",
           "run_pretrain_cell", "run_pretrain_cell_with", "status", "summarise"]

RECORD_VERSION = 1
BASE_ROW = "shipped"  # the base variant's backbone name in the lift study's records
# PretrainConfig fields that change neither the data, the model nor the optimisation
BOOKKEEPING = {"log_every", "eval_every", "viz_every", "save_every", "keep_last", "stop_after", "eval_batches",
               "threads", "num_workers", "device", "final_eval"}


@dataclass(frozen=True)
class PretrainCell:
    """One variant's pretraining and pretext scores."""

    variant: str
    init: str | None = None  # the base: the shipped weights it scores; None: pretrained by the cell

    @property
    def name(self) -> str:
        return f"pretrain/{self.variant}"


def pretrain_cells(variants: list[Variant], base_init: str) -> list[PretrainCell]:
    return [PretrainCell(v.name, base_init if v.name == BASE else None) for v in variants]


def weights_dir(records: str | os.PathLike, variant: str) -> Path:
    return Path(records) / "fig6" / "weights" / variant


def pretrain_record_path(records: str | os.PathLike, cell: PretrainCell) -> Path:
    return Path(records) / "fig6" / f"{cell.name}.json"


def finetune_cells(variants: list[Variant], records: str | os.PathLike, base_init: str, tasks: list[str],
                   demo_task: dict, runs: int, n_demos: int, steps: int, save_every: int) -> list[Replicate]:
    """The lift study's cells (run-major) with one backbone per variant: the base as ``BASE_ROW`` with
    ``base_init``, every other variant from its committed weights."""
    inits = {(BASE_ROW if v.name == BASE else v.name): (base_init if v.name == BASE else str(weights_dir(records, v.name)))
             for v in variants}
    return lift_study.cells(inits, tasks, demo_task, runs, n_demos, steps, save_every)


def variant_of(cell: Replicate) -> str:
    return BASE if cell.backbone == BASE_ROW else cell.backbone


def finetune_root(records: str | os.PathLike, base_records: str | os.PathLike, cell: Replicate) -> Path:
    """Where a fine-tuning cell's record lives: the lift study's for the base, ``records/fig6/finetune`` else."""
    return Path(base_records) if cell.backbone == BASE_ROW else Path(records) / "fig6" / "finetune"


def read_finetune_record(records, base_records, cell: Replicate, train: dict | None = None,
                         model: dict | None = None) -> dict | None:
    return read_record(finetune_root(records, base_records, cell), cell, train, model)


def pretrain_settings(pcfg, end_at: int, pretext: PretextSpec, generate: dict) -> dict:
    """What a pretraining record was measured with: the ``PretrainConfig`` (without bookkeeping fields),
    the step the schedule ends at, the common pretext evaluation and the pair sets' generation spec."""
    pre = {k: v for k, v in json.loads(json.dumps(asdict(pcfg), default=str)).items() if k not in BOOKKEEPING}
    return json.loads(json.dumps({"pretrain": pre, "end_at": int(end_at), "pretext": asdict(pretext),
                                  "generate": generate}, default=str))


def read_pretrain_record(records, cell: PretrainCell, settings: dict | None = None) -> dict | None:
    """The cell's record (None when absent), checked against the cell, the SHA-256 of the weights it
    wrote or scored and (when given) the settings; a mismatch is an error naming the difference."""
    path = pretrain_record_path(records, cell)
    rec = read_json(path, "fig6 pretraining record", missing=None)
    if rec is None:
        return None
    if rec["cell"] != asdict(cell):
        raise ValueError(f"{path}: recorded for {rec['cell']}, the study now asks for {asdict(cell)}")
    if settings is not None and rec["settings"] != settings:
        diff = config_diff(rec["settings"], settings)
        raise ValueError(f"{path}: recorded with other settings (recorded, now): {diff}; move the old record and "
                         f"weights away or restore the configuration")
    init = cell.init if cell.init is not None else str(weights_dir(records, cell.variant))
    if rec["weights"]["sha256"] != weights_sha256(init):
        raise ValueError(f"{path}: recorded for weights {rec['weights']['sha256']}, but {init} holds other weights")
    return rec


def lowest_heldout_checkpoint(run_dir: Path, end_at: int) -> tuple[int, dict[int, float]]:
    """``(step, {step: held-out loss})``: among the checkpoints up to ``end_at`` that have a held-out
    loss in ``metrics.jsonl``, the one with the lowest loss (the later on ties)."""
    from lavaman_rl.core.checkpoint import list_checkpoints
    from lavaman_rl.core.metrics_log import read_metrics

    losses = {int(r["step"]): float(r["heldout_loss"]) for r in read_metrics(run_dir / "metrics.jsonl")
              if "heldout_loss" in r and int(r["step"]) <= end_at}
    saved = {int(p.name[5:]) for p in list_checkpoints(run_dir / "checkpoints")}
    have = {s: v for s, v in losses.items() if s in saved}
    if not have:
        raise RuntimeError(f"{run_dir}: no checkpoint up to step {end_at} has a held-out loss")
    return min(have, key=lambda s: (have[s], -s)), dict(sorted(losses.items()))


def export_weights(ckpt: Path, dst: Path) -> None:
    """``config.json`` and ``model.safetensors`` of checkpoint ``ckpt`` into ``dst`` (written next to
    it, then renamed: a crash leaves the old directory or the new one)."""
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in ("config.json", "model.safetensors"):
        shutil.copy2(ckpt / f, tmp / f)
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)


def run_pretrain_cell(cell: PretrainCell, records: str, work: str, pcfg, pair_roots: dict[str, str], end_at: int,
                      pretext: dict, generate: dict, threads: int = 1, switches: dict | None = None) -> dict:
    """Pretrain the cell's variant (``pcfg``: its ``PretrainConfig``) to step ``end_at`` of its schedule
    in ``work/variants/<variant>/pretrain`` (resuming), export the checkpoint with the lowest held-out
    loss, score it (or, for the base, the shipped weights) with the pretext metrics on every held-out
    set of ``pair_roots`` (``heldout``, ``heldout_inter``), write and return the record. A cell with a
    record of the same settings is read back."""
    from lavaman_rl.core.precision import machine_info
    from lavaman_rl.data.pairs import PairDataset
    from lavaman_rl.threads import set_threads
    from lavaman_rl.train.pretrain import pretrain

    spec = PretextSpec(**pretext)
    settings = pretrain_settings(pcfg, end_at, spec, generate)
    if (rec := read_pretrain_record(records, cell, settings)) is not None:
        return rec
    set_threads(int(threads))
    vdir = Path(work) / "variants" / cell.variant
    wall, chosen, precision = {}, {}, "fp32"  # the pretext evaluation runs in fp32
    if cell.init is None:
        run_dir = vdir / "pretrain"
        run_cfg = replace(pcfg, stop_after=int(end_at), threads=int(threads))
        check_run_dir(run_dir, run_cfg)
        t = time.time()
        summary = pretrain(run_cfg, pair_roots["train"], run_dir, heldout_root=pair_roots["heldout"])
        wall["pretrain_s"] = time.time() - t
        precision = str(summary.get("amp", pcfg.amp))
        if int(summary["step"]) < end_at:
            raise RuntimeError(f"{cell.name}: pretraining stopped at step {summary['step']}, before {end_at}")
        step, losses = lowest_heldout_checkpoint(run_dir, int(end_at))
        export_weights(run_dir / "checkpoints" / f"step_{step:08d}", weights_dir(records, cell.variant))
        chosen = {"checkpoint": step, "heldout_loss": {str(s): v for s, v in losses.items()},
                  "first_loss": summary.get("first_loss"), "last_logged_loss": summary.get("last_logged_loss")}
    init = cell.init if cell.init is not None else str(weights_dir(records, cell.variant))
    t = time.time()
    scores = {name: score_pretext(init, PairDataset(root, image_size=pcfg.image_size), spec, vdir / "pretext" / name)
              for name, root in pair_roots.items() if name != "train"}
    wall["pretext_s"] = time.time() - t
    rec = {
        "version": RECORD_VERSION,
        "cell": asdict(cell),
        "settings": settings,
        "switches": json.loads(json.dumps(switches or {}, default=str)),
        "data": {name: PairDataset(root).summary() for name, root in pair_roots.items()},
        "pretrain": chosen,
        "weights": {"init": init, "sha256": weights_sha256(init)},
        "pretext": scores,
        "machine": {**machine_info(), "threads": int(threads), "precision": precision},
        "wall_s": wall,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(rec, pretrain_record_path(records, cell))
    return rec


def run_pretrain_cell_with(cell: PretrainCell, kwargs: dict) -> dict:
    """``run_pretrain_cell(cell, **kwargs)``: one task of a process pool."""
    return run_pretrain_cell(cell, **kwargs)


def status(pcells: list[PretrainCell], fcells: list[Replicate], precs: dict, frecs: dict) -> dict:
    """``replicates.study_status`` of both kinds of cell (records given as ``{cell: record or None}``);
    a left cell's estimate is the mean of the done cells of its kind (pretraining) or task."""
    return study_status(pcells + fcells, {**precs, **frecs},
                        lambda c: "pretrain" if isinstance(c, PretrainCell) else c.task)


def summarise(variants: list[Variant], tasks: list[str], precs: dict[str, dict | None],
              frecs: dict[Replicate, dict | None], reps: int | None = None) -> dict:
    """Fig. 6 from the records: ``precs`` ``{variant: pretraining record or None}``, ``frecs``
    ``{fine-tuning cell: record or None}``. A variant's fine-tuning score counts the runs it has for
    every task; its lift over the base counts the runs both have (paired)."""
    by_variant: dict[str, dict] = {}
    for c, rec in frecs.items():
        if rec is not None:
            by_variant.setdefault(variant_of(c), {})[c.task, c.run] = rec
    kw = {} if reps is None else {"reps": reps}
    ft = lift_study.summarise_records(by_variant, [v.name for v in variants], tasks, BASE, **kw)
    variant_results = {}
    for v in variants:
        p = precs.get(v.name)
        if p is None:
            variant_results[v.name] = None
            continue
        b = ft["rows"].get(v.name)
        n_test = len(next(iter(by_variant[v.name].values()))["test"]["episodes"]) if b else 0
        variant_results[v.name] = {
            "mask_ratio": float(p["settings"]["pretrain"]["mask_ratio"]), "switches": p["switches"],
            "pretrain": {**p["pretrain"], "weights_sha256": p["weights"]["sha256"], "wall_s": p["wall_s"]},
            "pretext": p["pretext"]["heldout"],
            "finetune": None if b is None else {
                "n_demos": next(iter(by_variant[v.name].values()))["cell"]["n_demos"], "runs": b["runs"],
                "tasks": {t: {"score": b["per_task"][t]["mean"], "score_interval": b["per_task"][t]["interval"],
                              "n_episodes": len(b["runs"]) * n_test} for t in tasks},
                "average": {"score": b["mean"], "score_interval": b["interval"], "iqm": b["iqm"],
                            "iqm_interval": b["iqm_interval"]}},
        }
    lifts = {d["of"]: {"delta": d["delta"], "delta_interval": d["interval"], "p_improvement": d["p_improvement"],
                       "p_improvement_interval": d["p_improvement_interval"], "runs": d["runs"]}
             for d in ft["differences"].values() if d["over"] == BASE}  # the ablation table's lift fields
    res = aggregate(variant_results, variants, tasks, lifts=lifts)
    res["pretext_heldout_inter"] = {v: (p["pretext"].get("heldout_inter") if p else None) for v, p in precs.items()}
    res["finetune_statistics"] = ft
    return res


class Fig6Target:
    """Fig. 6 as a target of ``recipes/reproduce.py``: the base pretraining config ``base`` (the composed
    ``pretrain_goal_image`` config), its variants (``mask_ratios`` for panel (b)), the lift study's
    composed config ``lift`` (the fine-tuning protocol and where the base's records are), both kinds of
    cell and their records under ``records/fig6``; scratch under ``work/fig6``. ``aggregate`` runs after
    every cell that lands."""

    def __init__(self, base, lift, base_init: str, end_at: int, mask_ratios: list[float], pretext: dict,
                 records: str, work: str, demos_root: str | None = None, workers: int = 1, threads: int = 1,
                 config: dict | None = None):
        from omegaconf import OmegaConf

        from lavaman_rl.studies.ablations import fig6_variants
        from lavaman_rl.studies.replicates import study_settings

        self.base, self.lift, self.base_init, self.end_at = base, lift, str(base_init), int(end_at)
        self.config = dict(config or {})  # the recipe's own settings, written with the results
        self.records, self.work, self.workers, self.threads = str(records), Path(work), int(workers), int(threads)
        self.demos_root = Path(demos_root) if demos_root else self.work / "demos"
        self.variants = fig6_variants(list(mask_ratios), float(base.pretrain.mask_ratio))
        self.settings = study_settings(lift)
        gen = OmegaConf.to_container(base.data.generate, resolve=True)
        self.generate = {k: gen[k] for k in ("train", "heldout", "heldout_inter", "seed", "heldout_seed") if k in gen}
        self.pretext = dict(pretext)
        self.pcells = pretrain_cells(self.variants, self.base_init)
        self.fcells = finetune_cells(self.variants, self.records, self.base_init, list(lift.tasks),
                                     OmegaConf.to_container(lift.demo_task), int(lift.runs), int(lift.n_demos),
                                     int(lift.steps), int(lift.save_every))

    def variant(self, name: str) -> Variant:
        return next(v for v in self.variants if v.name == name)

    def pretrain_config(self, v: Variant, sources: dict | None):
        """The variant's ``PretrainConfig`` (``sources``: the training pairs per source, for ``no_oopp``)."""
        from omegaconf import OmegaConf

        from lavaman_rl.studies.ablations import variant_config

        return OmegaConf.to_object(variant_config(self.base, v, sources, self.work / "fig6" / "variants" / v.name).pretrain)

    def pretrain_records(self) -> dict:
        """``{cell: record or None}``, each record checked against the settings asked for now (a no-OOPP
        variant's source weights from the pair counts its record holds)."""
        out = {}
        for c in self.pcells:
            rec = read_pretrain_record(self.records, c)
            if rec is not None:
                want = pretrain_settings(self.pretrain_config(self.variant(c.variant), rec["data"]["train"]), self.end_at,
                                         PretextSpec(**self.pretext), self.generate)
                rec = read_pretrain_record(self.records, c, want)
            out[c] = rec
        return out

    def finetune_records(self) -> dict:
        return {c: read_finetune_record(self.records, self.lift.records, c, **self.settings) for c in self.fcells}

    def pair_roots(self) -> dict[str, str]:
        """The pair sets: the base's own ``data.pairs`` / ``data.heldout``, or generated (resumed) once
        under ``work/fig6/data`` from its ``data.generate``."""
        from omegaconf import OmegaConf

        from lavaman_rl.data.sim_pairs import generate_pair_sets

        data = self.base.data
        if data.pairs is not None:
            if data.heldout is None:
                raise ValueError("fig6: with data.pairs in fig6.pretrain_overrides, give data.heldout too (the pretext scores' pairs)")
            return {"train": str(data.pairs), "heldout": str(data.heldout)}
        gen = {**OmegaConf.to_container(data.generate, resolve=True), "workers": max(self.workers, 1)}
        return {k: str(v) for k, v in generate_pair_sets(gen, self.work / "fig6" / "data").items()}

    def run_pretraining(self, todo: list[PretrainCell]) -> None:
        """The pretraining cells ``todo``: one per process, ``workers`` at a time."""
        from lavaman_rl.data.executors import Executor, run_tasks
        from lavaman_rl.data.pairs import PairDataset
        from lavaman_rl.studies.ablations import switches

        roots = self.pair_roots()
        sources = PairDataset(roots["train"]).summary()
        jobs = [(c, dict(records=self.records, work=str(self.work / "fig6"),
                         pcfg=self.pretrain_config(self.variant(c.variant), sources), pair_roots=roots,
                         end_at=self.end_at, pretext=self.pretext, generate=self.generate, threads=self.threads,
                         switches=switches(self.variant(c.variant), sources))) for c in todo]

        def landed(i: int, rec: dict) -> None:
            g = rec["pretext"]["heldout"]["changed_gain_vs_copy_start"]
            print(f"fig 6 {todo[i].name}: changed-patch gain vs copy-start {100 * g:.1f} % "
                  f"({sum(rec['wall_s'].values()) / 60:.1f} min)", flush=True)
            self.aggregate()

        run_tasks(run_pretrain_cell_with, jobs, Executor(workers=max(self.workers, 1)), desc="fig 6 pretraining",
                  on_result=landed)

    def run(self, only=None) -> None:
        """Every cell matching ``only`` without a record: first the pretraining cells, then the fine-tuning
        cells of the variants whose weights are committed (the base's are the lift study's: refused here)."""
        from lavaman_rl.studies.replicates import run_replicates, select_cells

        precs = self.pretrain_records()
        todo = [c for c in select_cells(self.pcells, only) if precs[c] is None]
        if todo:
            self.run_pretraining(todo)
        ready = {c.variant for c, r in self.pretrain_records().items() if r is not None}
        recs = self.finetune_records()
        left = [c for c in select_cells(self.fcells, only) if recs[c] is None]
        if base := [c.name for c in left if c.backbone == BASE_ROW]:
            raise ValueError(f"fig 6: the base's fine-tuning cells are the lift study's records ({self.lift.records}); "
                             f"run recipes/lift_study.py for {base}")
        waiting = [c for c in left if variant_of(c) not in ready]
        if waiting:
            print(f"fig 6: {len(waiting)} fine-tuning cells wait for their variant's pretraining cell", flush=True)

        def landed(cells_: list, recs_: list[dict]) -> None:
            for c, rec in zip(cells_, recs_):
                print(f"fig 6 {c.name}: test {rec['test']['score']:.1f} (checkpoint {rec['checkpoint']})", flush=True)
            self.aggregate()

        if todo_f := [c for c in left if c not in waiting]:
            run_replicates(todo_f, Path(self.records) / "fig6" / "finetune", self.work / "fig6" / "finetune",
                           self.demos_root, **self.settings, n_val=int(self.lift.eval.n_val),
                           n_test=int(self.lift.eval.n_test), mode=self.lift.mode, threads=self.threads,
                           workers=self.workers, on_result=landed)

    def status(self) -> dict:
        return status(self.pcells, self.fcells, self.pretrain_records(), self.finetune_records())

    def aggregate(self) -> dict:
        """``records/fig6/{results.json, table.md, fig6.png}`` from the records alone; returns the results."""
        from omegaconf import OmegaConf

        from lavaman_rl.atomic import atomic_write_text
        from lavaman_rl.studies.ablations import markdown, plot

        precs, frecs = self.pretrain_records(), self.finetune_records()
        res = summarise(self.variants, list(self.lift.tasks), {c.variant: r for c, r in precs.items()}, frecs)
        st = status(self.pcells, self.fcells, precs, frecs)
        res["status"] = {k: v for k, v in st.items() if k != "rows"}
        lift = {k: OmegaConf.to_container(self.lift[k]) if OmegaConf.is_config(self.lift[k]) else self.lift[k]
                for k in ("tasks", "runs", "n_demos", "steps", "save_every", "eval", "train", "records")}
        res["config"] = {**self.config, "finetune": lift}
        out = Path(self.records) / "fig6"
        write_json(res, out / "results.json")
        atomic_write_text(out / "table.md", markdown(res))
        if any(r["finished"] for r in res["variants"]):
            plot(res, out / "fig6.png")
        return res
