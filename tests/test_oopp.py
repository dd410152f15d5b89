"""OOPP: importer, library splits, determinism, language variety, packing tasks and oracle."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    """A private cache so the tests build the default library themselves."""
    d = tmp_path_factory.mktemp("lavaman_cache")
    old = os.environ.get("LAVAMAN_CACHE")
    os.environ["LAVAMAN_CACHE"] = str(d)
    yield d
    if old is None:
        os.environ.pop("LAVAMAN_CACHE", None)
    else:
        os.environ["LAVAMAN_CACHE"] = old


@pytest.fixture(scope="session")
def lib(cache):
    from lavaman_rl.envs.oopp import default_library

    return default_library()


# ------------------------------------------------------------------------------------ importer
def _write_scan(root: Path, cls: str, inst: str, mesh: trimesh.Trimesh | None, text: str | None = None,
                raw: str | None = None, texture: bool = False):
    from lavaman_rl.envs.oopp.meshio import atomic_save_png, write_textured_obj

    scan = root / cls / inst / "Scan"
    scan.mkdir(parents=True)
    if raw is not None:
        (scan / "Scan.obj").write_text(raw)
    else:
        uv = None
        if texture:
            v = mesh.vertices
            uv = np.c_[(v[:, 0] - v[:, 0].min()) / np.ptp(v[:, 0]), (v[:, 1] - v[:, 1].min()) / np.ptp(v[:, 1])]
            img = np.zeros((16, 16, 3), np.uint8)
            img[:, :8] = (200, 30, 30)
            atomic_save_png(scan / "Scan.png", img)
        write_textured_obj(scan / "Scan.obj", mesh.vertices, mesh.faces, uv, "Scan.png" if texture else None)
    if text:
        (root / cls / inst / "description.txt").write_text(text)


def test_importer_decimates_filters_and_skips_broken(tmp_path, cache):
    import pybullet as p

    from lavaman_rl.envs.oopp.importer import import_omniobject3d
    from lavaman_rl.envs.oopp.library import Library

    src = tmp_path / "omni"
    big = trimesh.creation.icosphere(subdivisions=6)  # 81,920 faces
    big.apply_scale(40.0)  # millimetres: 8 cm ball
    _write_scan(src, "apple", "apple_001", big, "A small red apple with a glossy skin. It is a fruit.", texture=True)
    _write_scan(src, "apple", "apple_002", trimesh.creation.box(extents=(60, 50, 45)), "A green apple.")
    _write_scan(src, "cup", "cup_001", trimesh.creation.cylinder(radius=35, height=90, sections=24),
                "A white ceramic cup used for tea.")
    _write_scan(src, "cup", "cup_002", trimesh.creation.box(extents=(10, 10, 10)))  # 1 cm: too small
    _write_scan(src, "cup", "cup_003", trimesh.creation.box(extents=(800, 100, 100)))  # 80 cm: too large
    _write_scan(src, "soap", "soap_001", None, raw="")  # empty file
    _write_scan(src, "soap", "soap_002", None, raw="v 0 0 0\nv nan 1 2\nf 1 2 3\n")  # broken
    _write_scan(src, "soap", "soap_003", trimesh.creation.box(extents=(80, 50, 25)), "A pink bar of soap.")

    out = tmp_path / "lib"
    lib, skipped = import_omniobject3d(src, out, progress=False)
    ids = {i.instance_id for i in lib.instances}
    assert ids == {"apple_001", "apple_002", "cup_001", "soap_003"}
    reasons = "\n".join(skipped)
    for bad in ("cup_002", "cup_003", "soap_001", "soap_002"):
        assert f"{bad}/Scan/Scan.obj" in reasons, reasons
    assert "outside [4, 40] cm" in reasons
    ball = lib.by_id["apple_001"]
    faces = len(trimesh.load(lib.path(ball.visual), force="mesh", process=False).faces)
    assert faces <= 20_000
    assert np.allclose(sorted(ball.size), [0.08] * 3, atol=0.004)
    assert ball.texture is not None and lib.path(ball.texture).is_file()
    assert ball.attributes["colour"] == "red" and "glossy" in ball.description
    assert lib.by_id["soap_003"].group == "Daily-use" and lib.by_id["soap_003"].split == "inter"  # Table 6 unseen
    # loads in PyBullet, rests on the table centred
    c = p.connect(p.DIRECT)
    try:
        for inst in lib.instances:
            b = p.loadURDF(lib.absolute_urdf(inst), [0, 0, 0.2], physicsClientId=c)
            lo, hi = p.getAABB(b, physicsClientId=c)
            assert np.allclose((np.array(lo) + hi)[:2] / 2, 0, atol=0.01)
    finally:
        p.disconnect(c)
    # manifest round trip and cached re-import
    again = Library.load(out / "manifest.json")
    assert [i.instance_id for i in again.instances] == [i.instance_id for i in lib.instances]
    lib2, skipped2 = import_omniobject3d(src, out, progress=False)
    assert len(lib2) == len(lib) and len(skipped2) == len(skipped)
    with pytest.raises(FileNotFoundError, match="no meshes found"):
        import_omniobject3d(tmp_path / "lib", tmp_path / "x", progress=False)


# ------------------------------------------------------------------------------------ library
def test_an_env_given_a_library_builds_its_scenes_from_it(tmp_path, lib):
    """``TabletopEnv(library=manifest)`` draws every object from that manifest, in this process and
    without any environment variable; the default env still draws from the embedded library."""
    from lavaman_rl.envs.oopp.library import Library
    from lavaman_rl.envs.tabletop import TabletopEnv

    keep = sorted(lib.classes("train"))[:3]  # a library of three train classes
    sub = Library([i for i in lib.instances if i.cls in keep], lib.root, lib.meta)
    sub.save(tmp_path / "manifest.json")
    env = TabletopEnv("packing-objects-seq", split="train", library=str(tmp_path / "manifest.json"))
    assert {i.cls for i in env.task.object_pool()} == set(keep)
    env.set_seed(0)
    env.reset()
    assert env.task.goals  # a scene built from the three classes
    default = TabletopEnv("packing-objects-seq", split="train")
    assert {i.cls for i in default.task.object_pool()} == set(lib.classes("train")) != set(keep)
    env.close(), default.close()


def test_default_library_contents(lib):
    from lavaman_rl.envs.oopp.procedural import GROUPS

    classes = lib.classes()
    assert len(classes) >= 40
    for g in GROUPS:
        assert len(lib.classes(group=g)) >= 5, g
    for name in ("duck", "teddy_bear", "mug"):
        assert any(i.source == "pybullet_data" for i in lib.select(cls=name))
    per_class = [len(lib.select(cls=c)) for c in classes]
    assert min(per_class) >= 2
    for inst in lib.instances:
        assert len([s for s in inst.description.split(". ") if s]) >= 3
        assert 0.02 <= max(inst.size) <= 0.40, inst.instance_id
        assert lib.path(inst.urdf).is_file()


def test_splits_are_disjoint_and_follow_table6(lib):
    from lavaman_rl.envs.oopp import table6

    train_classes = set(lib.classes("train"))
    inter_classes = set(lib.classes("inter"))
    assert inter_classes and not (inter_classes & train_classes)
    assert not (inter_classes & set(lib.classes("intra")))
    train_ids = {i.instance_id for i in lib.select(split="train")}
    intra = lib.select(split="intra")
    assert intra and not ({i.instance_id for i in intra} & train_ids)
    intra_classes = {i.cls for i in intra}
    assert len(intra_classes) == 20 and intra_classes <= train_classes  # held-out instances of 20 train classes
    unseen = {c for g in table6().values() for c in g["unseen"]}
    present = unseen & set(lib.classes())
    assert present and present <= inter_classes
    for g in ("Food", "Daily-use", "Entertainment", "Others"):
        assert lib.classes("inter", group=g), g


def test_procedural_generation_is_deterministic(tmp_path):
    from lavaman_rl.envs.oopp.library import build_procedural_instance
    from lavaman_rl.envs.oopp.procedural import SPECS_BY_NAME

    for name in ("apple", "toy_car", "bowl"):
        a = build_procedural_instance(SPECS_BY_NAME[name], 1, 0, tmp_path / "a")
        b = build_procedural_instance(SPECS_BY_NAME[name], 1, 0, tmp_path / "b")
        c = build_procedural_instance(SPECS_BY_NAME[name], 2, 0, tmp_path / "c")
        assert a.description == b.description and a.size == b.size
        for f in ("visual.obj", "collision.obj", "texture.png"):
            assert (tmp_path / "a" / a.visual).with_name(f).read_bytes() == (tmp_path / "b" / b.visual).with_name(f).read_bytes()
        assert (tmp_path / "a" / a.visual).read_bytes() != (tmp_path / "c" / c.visual).read_bytes()


def test_kdtree_partition_covers_container():
    from lavaman_rl.envs.oopp.scene import kdtree_partition

    rng = np.random.default_rng(0)
    cells = kdtree_partition([0.24, 0.32], 0.07, rng, margin=0.0)
    assert len(cells) >= 4
    assert np.isclose(sum(np.prod(c.size) for c in cells), 0.24 * 0.32)
    for c in cells:
        assert (c.size >= 0.07 - 1e-9).all()
        assert (np.abs(c.centre) + c.size / 2 <= np.array([0.12, 0.16]) + 1e-9).all()
    with pytest.raises(ValueError, match="smaller than the cell size"):
        kdtree_partition([0.05, 0.3], 0.07, rng)


# ------------------------------------------------------------------------------------ language
def test_language_variety(lib):
    from lavaman_rl.envs.oopp import language

    rng = np.random.default_rng(0)
    mug = lib.select(cls="cup")[0]
    forms = language.referring_forms(mug)
    assert any(len(f.split()) >= 4 for f in forms)  # e.g. "small glossy red cup"
    assert any(mug.attributes["colour"] in f for f in forms)
    assert language.instruction("seq", mug, rng, names_only=True) == "pack the cup in the brown box"
    assert language.instruction("group", mug, rng, names_only=True) == "pack all the cup objects in the brown box"
    assert language.plural("box") == "boxes" and language.plural("strawberry") == "strawberries"
    reports = {s: language.instruction_report(lib, s, n=600) for s in ("train", "intra", "inter")}
    for s, r in reports.items():
        assert r["distinct"] >= 0.4 * r["n"], r
        assert r["vocab"] >= 80, r
    names = language.instruction_report(lib, "train", n=600, names_only=True)
    assert names["distinct"] < reports["train"]["distinct"] / 3  # descriptions add variety beyond names
    with pytest.raises(ValueError, match="no instances in split"):
        language.instruction_report(type(lib)([], lib.root), "train")


def test_stats_table(lib, capsys):
    from lavaman_rl.envs.oopp.stats import format_table, library_stats

    st = library_stats(lib)
    assert st["groups"]["all"]["all"] == [len(lib.classes()), len(lib)]
    assert sum(st["groups"]["all"][s][1] for s in ("train", "intra", "inter")) == len(lib)
    assert "Entertainment" in format_table(st)


# ------------------------------------------------------------------------------------ tasks
SIX = ["packing-objects-seq", "packing-objects-intra-seq", "packing-objects-inter-seq",
       "packing-objects-group", "packing-objects-intra-group", "packing-objects-inter-group"]
CLIPORT = ["packing-seen-objects-seq", "packing-unseen-objects-seq", "packing-seen-objects-group",
           "packing-unseen-objects-group"]


def _solve(env, seed):
    from lavaman_rl.envs.tabletop import OraclePolicy

    env.set_seed(seed)
    td = env.rollout(max_steps=20, policy=OraclePolicy(env), break_when_any_done=True)
    return td, env.total_reward


@pytest.mark.parametrize("task", SIX)
def test_oracle_solves_task(lib, task):
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task=task, split="test")
    try:
        td, total = _solve(env, 10001 + 2 * SIX.index(task))
        assert total > 0.99, (task, total, td.get(("next", "reward")).flatten().tolist())
        assert bool(td.get(("next", "success"))[-1])
        assert np.isclose(td.get(("next", "reward")).sum().item(), total, atol=1e-5)
        pool = "train" if "-intra-" not in task and "-inter-" not in task else task.split("-")[2]
        ids = [iid for iid, _ in env.task.targets_info]
        assert all(lib.by_id[i].split == pool for i in ids), (task, ids)
    finally:
        env.close()


def test_cliport_variants_and_determinism(lib):
    from torchrl.envs.utils import check_env_specs

    from lavaman_rl.envs.tabletop import TASKS, TabletopEnv

    for name in SIX + CLIPORT:
        assert name in TASKS
    env = TabletopEnv(task="packing-unseen-objects-group", split="test")
    try:
        check_env_specs(env)
        env.set_seed(10003)
        a = env.reset()
        text = a["language_instruction"]
        assert text.startswith("pack all the ") and text.endswith(" objects in the brown box")
        assert all(lib.by_id[i].split == "inter" for i, _ in env.task.targets_info)
        env.set_seed(10003)
        b = env.reset()
        assert torch.equal(a.get(("observation", "image")), b.get(("observation", "image")))
        assert b["language_instruction"] == text
    finally:
        env.close()
    env = TabletopEnv(task="packing-seen-objects-seq", split="train")
    try:
        td, total = _solve(env, 0)
        assert total > 0.99
        assert td[0]["language_instruction"].startswith("pack the ")
    finally:
        env.close()


def test_generate_oopp_recipe(tmp_path, cache, lib):
    import subprocess
    import sys

    from lavaman_rl.data.pairs import PairDataset

    repo = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, str(repo / "recipes" / "generate_oopp.py"), "tasks=[packing-objects-group]", "n=1",
           f"out={tmp_path}", "progress=false"]
    env = dict(os.environ, LAVAMAN_CACHE=str(cache))
    subprocess.run(cmd, check=True, cwd=repo, env=env, capture_output=True, timeout=240)
    summary = json.loads((tmp_path / "packing-objects-group" / "summary.json").read_text())
    assert summary["n_saved"] == 1 and summary["oracle_success_rate"] == 1.0
    pairs = PairDataset(tmp_path / "pairs")
    assert len(pairs) == 1 and pairs.instruction(0)  # group task: one sub-goal per episode
    # resume: nothing new to do
    out = subprocess.run(cmd, check=True, cwd=repo, env=env, capture_output=True, text=True, timeout=240)
    assert '"episodes_tried_this_run": 0' in out.stdout


@pytest.mark.slow
@pytest.mark.parametrize("task", SIX + CLIPORT)
def test_oracle_success_20_seeds(lib, task):
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task=task, split="test")
    try:
        ok = sum(_solve(env, 10001 + 2 * i)[1] > 0.99 for i in range(20))
    finally:
        env.close()
    assert ok >= 19, (task, ok)


def test_memoised_footprints_build_the_same_scene(lib):
    """A scene built with the footprint memo warm (as when a second checkpoint is scored on the same
    seed) is the scene built with it empty: the same observation and the same footprints."""
    from lavaman_rl.envs.oopp import scene
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task="packing-objects-seq", split="val")
    try:
        scene._footprint_points.cache_clear()
        env.set_seed(7)
        cold = env.reset()
        cold_fp = {b: info.footprint.copy() for b, info in env.world.objects.items()}
        assert scene._footprint_points.cache_info().misses > 0
        env.set_seed(7)
        warm = env.reset()
        assert scene._footprint_points.cache_info().hits >= scene._footprint_points.cache_info().misses
        assert torch.equal(cold.get(("observation", "image")), warm.get(("observation", "image")))
        assert torch.equal(cold.get(("observation", "height")), warm.get(("observation", "height")))
        warm_fp = {b: info.footprint for b, info in env.world.objects.items()}
        assert cold_fp.keys() == warm_fp.keys()
        assert all(np.array_equal(cold_fp[b], warm_fp[b]) for b in cold_fp)
    finally:
        env.close()
    fresh = scene._footprint_points.__wrapped__(str(lib.path(lib.instances[0].collision)), 0.8, 7)
    memo = scene.footprint_points(str(lib.path(lib.instances[0].collision)), 0.8)
    assert np.array_equal(fresh, memo) and not memo.flags.writeable
