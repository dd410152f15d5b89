#!/usr/bin/env bash
# Checks lavaman_rl.data.lerobot_export against LeRobot itself, in a virtualenv of its own (LeRobot 0.4.x
# needs torch < 2.11 and torchvision, which cannot live beside the project's torch):
#
#   1. the project's .venv exports a DemoStore (default: 2 fresh oracle episodes of put-block-in-bowl;
#      or the store given as $1) with export_lerobot;
#   2. LeRobot loads it with lerobot.datasets.lerobot_dataset.LeRobotDataset(repo_id=..., root=...):
#      episodes, frames, every frame's task and values against the store, a DataLoader batch;
#   3. LeRobot writes a small dataset of its own (LeRobotDataset.create / add_frame / save_episode, images
#      in the parquet, and one with an h264 video where the encoder is there) and the project's
#      import_lerobot_store reads it back (images exact; video frames within a lossy-codec tolerance).
#
# Usage: scripts/check_lerobot_export.sh [DEMO_STORE_DIR]
# Environment: LEROBOT_VENV (default $HOME/.cache/lavaman-lerobot-venv), LEROBOT_BASE_PYTHON (python3.11),
#   LEROBOT_SPEC (pip requirement, default 'lerobot>=0.4,<0.5'), PROJECT_PYTHON (default <repo>/.venv/bin/python),
#   WORK_DIR (default: a new temporary directory, removed on success unless KEEP_WORK=1).
# The first run downloads LeRobot and its dependencies from PyPI (a CUDA torch wheel: some GB).
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PROJECT_PY=${PROJECT_PYTHON:-$REPO/.venv/bin/python}
VENV=${LEROBOT_VENV:-$HOME/.cache/lavaman-lerobot-venv}
BASE_PY=${LEROBOT_BASE_PYTHON:-python3.11}
SPEC=${LEROBOT_SPEC:-lerobot>=0.4,<0.5}
STORE=${1:-}
WORK=${WORK_DIR:-$(mktemp -d -t lavaman-lerobot-check.XXXXXX)}
mkdir -p "$WORK"

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating $VENV with $BASE_PY"
    "$BASE_PY" -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
fi
if ! "$VENV/bin/python" -c "import lerobot.datasets.lerobot_dataset" >/dev/null 2>&1; then
    echo "== pip install '$SPEC' into $VENV"
    nice -n 19 "$VENV/bin/python" -m pip install --progress-bar off "$SPEC"
fi
"$VENV/bin/python" -c "import importlib.metadata as m, sys; print('== LeRobot env: python', sys.version.split()[0], \
*(f'{p} {m.version(p)}' for p in ('lerobot', 'torch', 'torchvision', 'datasets', 'pyarrow')))"
# LeRobot must read the local copies only, and keep its caches in the work directory
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_DATASETS_CACHE="$WORK/hf_datasets" HF_LEROBOT_HOME="$WORK/hf_lerobot"
export WANDB_MODE=disabled

echo "== 1. export a DemoStore with the project's env ($PROJECT_PY)"
"$PROJECT_PY" - "$STORE" "$WORK" <<'PY'
import hashlib, json, sys
from pathlib import Path
import torch
from lavaman_rl.data.demos import DemoStore, episode_instructions
from lavaman_rl.data.lerobot_export import export_lerobot
from lavaman_rl.instructions import plain_texts

store_dir, work = sys.argv[1], Path(sys.argv[2])
if not store_dir:
    from lavaman_rl.data.collect import collect_oracle_demos
    store = collect_oracle_demos("put-block-in-bowl", "train", 2, work / "store", progress=False)
else:
    store = DemoStore(store_dir)
summary = export_lerobot(store, work / "exported", fps=10, robot_type="ur5e")
print("export:", json.dumps({k: v for k, v in summary.items() if k != "features"}))
info = json.loads((work / "exported" / "meta" / "info.json").read_text())
frames = []  # what LeRobotDataset[i] must return for every frame
for td, meta in store:
    texts = episode_instructions(td, meta)
    for t in range(td.batch_size[0]):
        row = {"task": texts[t], "values": {}, "png_sha": {}}
        for name, ft in info["features"].items():
            parts = tuple(name.split("."))
            key = parts if len(parts) > 1 else parts[0]
            if key not in td.keys(True, True):
                continue
            if ft["dtype"] == "string":
                row["values"][name] = plain_texts(td.get(key))[t]
                continue
            v = td.get(key)[t]
            if ft["dtype"] == "image":  # LeRobot returns float [3, H, W] in [0, 1]
                row["png_sha"][name] = hashlib.sha256(v.contiguous().numpy().tobytes()).hexdigest()
            elif v.numel() <= 16:
                row["values"][name] = v.reshape(-1).tolist()
        frames.append(row)
(work / "expected.json").write_text(json.dumps({"episodes": len(store), "frames": frames,
                                                "features": info["features"]}))
PY

echo "== 2. load it with LeRobot ($VENV)"
"$VENV/bin/python" - "$WORK" <<'PY'
import hashlib, json, sys
from pathlib import Path
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

work = Path(sys.argv[1])
exp = json.loads((work / "expected.json").read_text())
ds = LeRobotDataset(repo_id="lavaman/check-export", root=work / "exported")
print("LeRobotDataset:", ds.num_episodes, "episodes,", ds.num_frames, "frames,", ds.meta.total_tasks, "tasks, fps", ds.fps)
assert ds.num_episodes == exp["episodes"] and ds.num_frames == len(ds) == len(exp["frames"]), "episode/frame counts"
assert set(ds.meta.stats) >= {k for k, f in exp["features"].items() if f["dtype"] != "string"}, "stats.json features"
for i, want in enumerate(exp["frames"]):
    item = ds[i]
    if i == 0:
        print("frame 0 keys and shapes:")
        for k, v in item.items():
            print(f"  {k}: {tuple(v.shape)} {v.dtype}" if torch.is_tensor(v) else f"  {k}: {type(v).__name__} {v!r}")
    assert item["task"] == want["task"], (i, item["task"], want["task"])
    assert int(item["index"]) == i
    for name, sha in want["png_sha"].items():
        u8 = (item[name] * 255).round().to(torch.uint8)
        assert hashlib.sha256(u8.contiguous().numpy().tobytes()).hexdigest() == sha, (i, name)
    for name, vals in want["values"].items():
        if isinstance(vals, str):
            assert item[name] == vals, (i, name, item[name], vals)
            continue
        got = item[name].reshape(-1)
        assert torch.equal(got, torch.tensor(vals, dtype=got.dtype)), (i, name, got, vals)
print(f"all {len(ds)} frames: task strings, images (exact uint8), strings and small tensors equal to the store's")
print("frame 0 task:", repr(ds[0]["task"]))
batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=min(2, len(ds)))))
print("DataLoader batch:", {k: tuple(v.shape) for k, v in batch.items() if torch.is_tensor(v) and v.ndim > 1})
PY

echo "== 3. LeRobot writes datasets, the project imports them"
# (the encoder's and progress bars' chatter goes to a log, shown when the step fails)
"$VENV/bin/python" - "$WORK" 2>"$WORK/lerobot_write.log" <<'PY' || { cat "$WORK/lerobot_write.log" >&2; exit 1; }
import inspect, json, sys
from pathlib import Path
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

work = Path(sys.argv[1])
def frame(e, t):
    v = 40 * e + 20 * t
    return np.stack([np.full((24, 32), v), np.full((24, 32), 255 - v), np.full((24, 32), v // 2)], -1).astype(np.uint8)
made = []
for kind in ("image", "video"):
    feats = {"observation.images.top": {"dtype": kind, "shape": (24, 32, 3), "names": ["height", "width", "channels"]},
             "observation.state": {"dtype": "float32", "shape": (4,), "names": ["a", "b", "c", "d"]},
             "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
             "next.reward": {"dtype": "float32", "shape": (1,), "names": None}}
    kw = {"vcodec": "h264"} if kind == "video" and "vcodec" in inspect.signature(LeRobotDataset.create).parameters else {}
    try:
        ds = LeRobotDataset.create(f"local/written-{kind}", fps=5, features=feats, root=work / f"written_{kind}",
                                   robot_type="toy", use_videos=kind == "video", **kw)
        for e, n in enumerate((3, 5)):
            for t in range(n):
                ds.add_frame({"observation.images.top": frame(e, t),
                              "observation.state": np.arange(4, dtype=np.float32) + 10 * e + t,
                              "action": np.array([e, t], np.float32), "next.reward": np.array([t == n - 1], np.float32),
                              "task": f"toy task {e}" if t < 2 else "second half"})
            ds.save_episode()
        ds.finalize()
        made.append(kind)
    except Exception as err:  # a video encoder may be missing: the image dataset is the check that must pass
        if kind == "image":
            raise
        print(f"LeRobot could not write the {kind} dataset here: {type(err).__name__}: {err}")
print("LeRobot wrote:", made)
(work / "written.json").write_text(json.dumps(made))
PY
"$PROJECT_PY" - "$WORK" <<'PY'
import json, sys
from pathlib import Path
import numpy as np
from lavaman_rl import keys
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.lerobot_export import import_lerobot_store
from lavaman_rl.instructions import plain_texts

work = Path(sys.argv[1])
for kind in json.loads((work / "written.json").read_text()):
    n = import_lerobot_store(work / f"written_{kind}", work / f"imported_{kind}")
    store = DemoStore(work / f"imported_{kind}")
    assert n == len(store) == 2
    worst = 0
    for e, (td, meta) in enumerate(store):
        T = td.batch_size[0]
        assert T == (3, 5)[e] and meta["seed"] == e and meta["task"] == f"toy task {e}", meta
        assert plain_texts(td.get(keys.INSTRUCTION)) == [f"toy task {e}"] * 2 + ["second half"] * (T - 2)
        assert np.array_equal(td.get(("observation", "state")).numpy(), np.arange(4) + 10 * e + np.arange(T)[:, None])
        assert np.array_equal(td.get("action").numpy(), np.stack([np.full(T, e), np.arange(T)], 1))
        assert td.get(("next", "reward")).shape == (T, 1)
        img = td.get(("observation", "images", "top"))
        for t in range(T):
            v = 40 * e + 20 * t
            want = np.array([v, 255 - v, v // 2])[:, None, None]
            worst = max(worst, int(np.abs(img[t].numpy().astype(int) - want).max()))
    assert worst == 0 if kind == "image" else worst <= 12, (kind, worst)
    print(f"imported LeRobot's {kind} dataset: {n} episodes, keys {sorted(str(k) for k in td.keys(True, True))}, "
          f"largest pixel error {worst}")
PY

echo "== OK: LeRobot reads the export, and import_lerobot_store reads what LeRobot writes"
if [ -z "${WORK_DIR:-}" ] && [ "${KEEP_WORK:-0}" != 1 ]; then rm -rf "$WORK"; else echo "work directory: $WORK"; fi
