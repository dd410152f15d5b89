"""Viewer layouts (``rerun.blueprint``) of the project's recordings, for the Rerun viewer 0.23.x.

Every writer sends its blueprint into the ``.rrd`` file with :func:`send`, so the viewer opens each
recording on the same layout at every load (no views added or arranged by the viewer); every view has
an explicit name, unique in its blueprint (:func:`view_names`). One factory per recording kind:

- :func:`tabletop_blueprint`: tabletop evaluation (:class:`~lavaman_rl.viz.rerun_tabletop.TabletopRecorder`);
- :func:`pairs_blueprint`: goal-image pretraining (``pretrain.rrd``) and the pretext evaluation
  (``pretext.rrd``);
- :func:`kitchen_blueprint`: Franka Kitchen rollouts (``recipes/bc_franka_kitchen.py``).

Series names and colours are part of the data: :func:`send` logs them as static ``SeriesLines`` /
``SeriesPoints`` (:func:`series_style`) on the scalar entities.

Timelines. The 0.23 viewer opens a recording on its alphabetically first timeline, and a 0.23 blueprint
cannot choose one, so the recordings name theirs to put ``step`` first: ``step``, ``step_in_episode``
and ``trial`` (the episode index).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import rerun as rr
import rerun.blueprint as rrb

__all__ = ["STEP", "STEP_IN_EPISODE", "TRIAL", "PREDICTION_COLORS", "PAIR_COLUMNS", "PRETEXT_PLOTS", "KitchenEpisode",
           "series_style", "send", "view_names", "tabletop_blueprint", "tabletop_series", "pairs_blueprint",
           "pairs_series", "kitchen_blueprint"]

STEP, STEP_IN_EPISODE, TRIAL = "step", "step_in_episode", "trial"

# one colour per goal-image prediction of the pretext evaluation, the same in every plot
PREDICTION_COLORS = {"model": (31, 119, 180), "copy_start": (127, 127, 127), "shuffled_instruction": (255, 127, 14),
                     "empty_instruction": (214, 39, 40), "chance": (44, 160, 44)}
# (entity leaf under pairs/<i>/, view title) of one pretraining pair row, left to right
PAIR_COLUMNS = (("start", "start"), ("goal_masked", "masked goal (model input)"), ("goal_pred", "predicted goal"),
                ("goal_true", "true goal"), ("change_pred", "predicted change"))
# (metric family under pretext/, plot title): one plot per family, one series per prediction
PRETEXT_PLOTS = (("mse", "masked-patch MSE (lower is better)"), ("changed_mse", "changed-patch MSE (lower is better)"),
                 ("loc", "change localisation, precision at k (higher is better)"))
_UNIT_AXIS = rrb.ScalarAxis(range=(-0.05, 1.1), zoom_lock=True)  # rewards and success in [0, 1], 1.0 in sight
_TIME_PANEL = rrb.TimePanel(state="expanded")


def series_style(name: str, color: tuple[int, int, int], points: bool = False) -> rr.AsComponents:
    """Static style of one scalar series: a named, coloured line, or markers when ``points``."""
    if points:
        return rr.SeriesPoints(names=name, colors=[color], markers="circle", marker_sizes=4.0)
    return rr.SeriesLines(names=name, colors=[color], widths=1.5)


def send(rec: rr.RecordingStream, blueprint: rrb.Blueprint, series: dict[str, rr.AsComponents] | None = None) -> None:
    """Send ``blueprint`` (made active and default) and log the ``{entity: series_style}`` statically."""
    rec.send_blueprint(blueprint)
    for entity, style in (series or {}).items():
        rec.log(entity, style, static=True)


def view_names(part) -> list[str]:
    """Names of the views of a blueprint, container or view, depth first."""
    if isinstance(part, rrb.Blueprint):
        part = part.root_container
    if isinstance(part, rrb.View):
        return [part.name]
    return [n for child in part.contents for n in view_names(child)]


def _blueprint(root) -> rrb.Blueprint:
    names = view_names(root)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup or None in names:
        raise ValueError(f"blueprint views need unique names, got duplicates {dup}" if dup else "a view has no name")
    return rrb.Blueprint(root, _TIME_PANEL, auto_layout=False, auto_views=False, collapse_panels=False)


# -- tabletop evaluation ---------------------------------------------------------------------------
def _tabletop_method(m: str) -> rrb.Container:
    images = rrb.Horizontal(
        rrb.Spatial2DView(origin=f"{m}/image", name=f"{m}: observation, pick (green) and place (magenta)"),
        rrb.Spatial2DView(origin=f"{m}/pick_heatmap", name=f"{m}: pick heatmap"),
        rrb.Spatial2DView(origin=f"{m}/place_heatmap", name=f"{m}: place heatmap (max over rotations)"),
        rrb.Spatial2DView(origin=f"{m}/goal_pred", name=f"goal image predicted by {m}"),
        name=f"{m}: images",
    )
    below = rrb.Horizontal(
        rrb.Vertical(rrb.TextDocumentView(origin=f"{m}/instruction", name=f"{m}: instruction"),
                     rrb.TextLogView(origin=f"{m}/episode", name=f"{m}: episodes"), name=f"{m}: text"),
        rrb.TimeSeriesView(origin=m, contents=["$origin/reward", "$origin/episode_reward"], name=f"{m}: reward",
                           axis_y=_UNIT_AXIS),
        rrb.TimeSeriesView(origin=m, contents=["$origin/success", "$origin/episode_success"], name=f"{m}: success",
                           axis_y=_UNIT_AXIS),
        rrb.Spatial3DView(origin=f"{m}/world", name=f"{m}: height map and actions (3D)"),
        name=f"{m}: text, plots and 3D",
    )
    return rrb.Vertical(images, below, row_shares=[3, 2], name=m)


def tabletop_blueprint(methods: Sequence[str]) -> rrb.Blueprint:
    """Per method (a tab each when several): observation with the pick and place markers, pick heatmap,
    place heatmap and the goal image predicted by the method side by side; below, the instruction and
    the episode log, the reward plot (per step and episode totals), the success plot and the 3D height
    map with the actions."""
    if not methods:
        raise ValueError("tabletop_blueprint: no methods")
    panes = [_tabletop_method(m) for m in methods]
    return _blueprint(panes[0] if len(panes) == 1 else rrb.Tabs(*panes, name="methods"))


def tabletop_series(m: str) -> dict[str, rr.AsComponents]:
    """Series styles of one method: per-step lines, episode totals as markers, four distinct colours."""
    return {f"{m}/reward": series_style("reward (step)", (31, 119, 180)),
            f"{m}/episode_reward": series_style("episode reward", (255, 127, 14), points=True),
            f"{m}/success": series_style("success (step)", (44, 160, 44)),
            f"{m}/episode_success": series_style("episode success", (214, 39, 40), points=True)}


# -- pretraining and pretext evaluation ------------------------------------------------------------
def _pair_row(i: int) -> rrb.Container:
    views = [rrb.Spatial2DView(origin=f"pairs/{i}/{leaf}", name=f"pair {i}: {title}") for leaf, title in PAIR_COLUMNS]
    views.append(rrb.TextDocumentView(origin=f"pairs/{i}/instruction", name=f"pair {i}: instruction"))
    return rrb.Horizontal(*views, name=f"pair {i}")


def pairs_blueprint(n_pairs: int, training: bool) -> rrb.Blueprint:
    """One row per pair (start | masked goal | predicted goal | true goal | predicted change |
    instruction), then the plots: with ``training`` the loss curves (``loss/train``, ``loss/heldout``),
    the held-out changed-patch MSE of the model against copy-start and the learning rate; always the
    pretext metrics, one plot per family with every prediction (the baselines beside the model)."""
    rows = rrb.Vertical(*[_pair_row(i) for i in range(n_pairs)], name="pairs")
    plots = [rrb.TimeSeriesView(origin=f"pretext/{fam}", name=f"pretext: {title}") for fam, title in PRETEXT_PLOTS]
    if training:
        plots = [rrb.TimeSeriesView(origin="loss", name="loss (masked-patch MSE): train and held-out"),
                 rrb.TimeSeriesView(origin="heldout/changed_mse", name="held-out changed-patch MSE: model and copy-start"),
                 rrb.TimeSeriesView(origin="lr", name="learning rate"), *plots]
    return _blueprint(rrb.Vertical(rows, rrb.Grid(*plots, grid_columns=3, name="plots"),
                                   row_shares=[max(n_pairs, 1), 1 + training], name="pairs and plots"))


def pairs_series(training: bool) -> dict[str, rr.AsComponents]:
    """Series styles: the pretext metrics as coloured markers (one evaluation each), the training curves as lines."""
    out = {f"pretext/{fam}/{p}": series_style(p.replace("_", " "), c, points=True)
           for fam, _ in PRETEXT_PLOTS for p, c in PREDICTION_COLORS.items() if p != "chance" or fam == "loc"}
    if training:
        out.update({"loss/train": series_style("train", (31, 119, 180)),
                    "loss/heldout": series_style("held-out", (255, 127, 14)),
                    "lr": series_style("learning rate", (127, 127, 127)),
                    "heldout/changed_mse/model": series_style("model", PREDICTION_COLORS["model"]),
                    "heldout/changed_mse/copy_start": series_style("copy start", PREDICTION_COLORS["copy_start"])})
    return out


# -- Franka Kitchen --------------------------------------------------------------------------------
class KitchenEpisode(NamedTuple):
    """A recorded kitchen episode: its task, backbone label, entity path and display name."""

    task: str
    backbone: str
    path: str
    name: str


def kitchen_blueprint(episodes: Sequence[KitchenEpisode], cameras: Sequence[str] = ("left_cap", "right_cap"),
                      titles: dict[str, str] | None = None) -> rrb.Blueprint:
    """A tab per task (``titles`` maps task → tab title): per backbone a column with, per episode, both
    cameras side by side and the action components; under them the task's success plot (one series per
    episode) and its instruction."""
    tabs = []
    for task in dict.fromkeys(e.task for e in episodes):
        mine = [e for e in episodes if e.task == task]
        columns = []
        for b in dict.fromkeys(e.backbone for e in mine):
            rows = [rrb.Horizontal(*[rrb.Spatial2DView(origin=f"{e.path}/{c}", name=f"{task}: {e.name}: {c}") for c in cameras],
                                   rrb.TimeSeriesView(origin=f"{e.path}/action", name=f"{task}: {e.name}: action"),
                                   name=f"{task}: {e.name}") for e in mine if e.backbone == b]
            columns.append(rrb.Vertical(*rows, name=f"{task}: {b}"))
        bottom = rrb.Horizontal(
            rrb.TimeSeriesView(origin="/", contents=[f"/{e.path}/success" for e in mine], name=f"{task}: success",
                               axis_y=_UNIT_AXIS),
            rrb.TextDocumentView(origin=f"{mine[0].path}/instruction", name=f"{task}: instruction"),
            column_shares=[3, 1], name=f"{task}: success and instruction")
        tabs.append(rrb.Vertical(rrb.Horizontal(*columns, name=f"{task}: backbones"), bottom, row_shares=[3, 1],
                                 name=(titles or {}).get(task, task)))
    return _blueprint(rrb.Tabs(*tabs, name="tasks"))
