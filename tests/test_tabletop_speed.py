"""benchmarks/tabletop_speed.py: CLIPort is timed from a local checkout, or the run stops naming what is missing."""

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "tabletop_speed.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("tabletop_speed", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_checkout(root: Path, environment_source: str) -> Path:
    for f in ("cliport/tasks/__init__.py", "cliport/environments/assets/ur5/ur5.urdf",
              "cliport/environments/assets/ur5/workspace.urdf", "cliport/environments/assets/plane/plane.urdf"):
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        (root / f).write_text("")
    (root / "cliport/__init__.py").write_text("")
    (root / "cliport/environments/__init__.py").write_text("")
    (root / "cliport/environments/environment.py").write_text(environment_source)
    return root


def test_missing_checkout_files_and_dependencies_are_named(bench, tmp_path):
    with pytest.raises(bench.CLIPortUnavailable, match="no such directory"):
        bench.load_cliport(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bench.CLIPortUnavailable, match="missing cliport/environments/environment.py.*plane/plane.urdf"):
        bench.load_cliport(tmp_path / "empty")
    root = _fake_checkout(tmp_path / "cliport_checkout", "import cliport_dependency_not_installed\n")
    with pytest.raises(bench.CLIPortUnavailable, match="Python module 'cliport_dependency_not_installed'"):
        bench.load_cliport(root)
    assert not any(m == "cliport" or m.startswith("cliport.") for m in sys.modules)
    assert str(root.resolve()) not in sys.path


def test_the_cli_stops_before_any_timing_when_cliport_is_unavailable(bench, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["tabletop_speed.py", "--tasks", "put-block-in-bowl", "--cliport-root", str(tmp_path / "absent")])
    with pytest.raises(SystemExit, match="--cliport-root .*absent: no such directory"):
        bench.main()


def test_a_checkout_that_imports_is_timed_with_its_own_env_and_oracle(bench, tmp_path):
    """A stand-in checkout whose env and oracle run one two-step episode per seed: the timing loop
    reads CLIPort's interfaces (Environment(assets_root, disp, shared_memory, hz), set_task, reset,
    info, step → (obs, reward, done, info), task.oracle(env).act, task.max_steps)."""
    src = '''
class Environment:
    def __init__(self, assets_root, disp=False, shared_memory=False, hz=240):
        self.assets_root, self.hz, self.calls = assets_root, hz, []
    def set_task(self, task):
        self.task = task
    def reset(self):
        self.n = 0
        return "obs"
    @property
    def info(self):
        return {}
    def step(self, act):
        self.n += 1
        self.calls.append(act)
        return "obs", 0.5, self.n == 2, {}
'''
    root = _fake_checkout(tmp_path / "cliport_checkout", src)
    (root / "cliport/tasks/__init__.py").write_text('''
class _Oracle:
    def act(self, obs, info):
        return {"pose0": 0}
class PutBlockInBowlSeenColors:
    max_steps = 5
    def oracle(self, env):
        return _Oracle()
names = {"put-block-in-bowl-seen-colors": PutBlockInBowlSeenColors}
''')
    try:
        environment, names = bench.load_cliport(root)
        env = bench.make_cliport_env(environment, root)
        assert env.hz == 480 and env.assets_root.endswith("cliport/environments/assets")
        row = bench.bench_cliport(env, names, "put-block-in-bowl", 3)
        assert bench.bench_cliport(env, names, "packing-objects-seq", 3) is None  # no CLIPort counterpart
    finally:
        for m in [m for m in sys.modules if m == "cliport" or m.startswith("cliport.")]:
            del sys.modules[m]
    assert row["cliport_task"] == "put-block-in-bowl-seen-colors" and row["success"] == 1.0  # 0.5 + 0.5 per episode
    assert len(env.calls) == 6 and row["s_per_demo"] >= row["s_per_step"] > 0
