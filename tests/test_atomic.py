"""A failed write never corrupts an existing file and leaves no temporary file behind."""

import pytest

from lavaman_rl.atomic import atomic_write, atomic_write_text, read_json, save_figure


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "sub" / "state.json"
    atomic_write_text(target, '{"step": 1}')
    assert target.read_text() == '{"step": 1}'

    def crash(tmp):
        with open(tmp, "w") as f:
            f.write('{"st')  # half a file, then the writer dies
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, crash)
    assert target.read_text() == '{"step": 1}'
    assert sorted(p.name for p in target.parent.iterdir()) == ["state.json"]


def test_temporary_file_keeps_the_suffix(tmp_path):
    seen = []
    atomic_write(tmp_path / "image.png", lambda tmp: (seen.append(tmp), open(tmp, "wb").close()))
    assert seen[0].endswith(".png") and (tmp_path / "image.png").is_file()


def test_save_figure_writes_the_suffix_format_and_closes_the_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    save_figure(fig, tmp_path / "a.png", dpi=50)
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.number not in plt.get_fignums()
    fig, _ = plt.subplots()
    save_figure(fig, tmp_path / "a.pdf")
    assert (tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pdf", "a.png"]  # no temporary file left


def test_written_file_has_a_new_files_permissions(tmp_path):
    import stat

    path = atomic_write_text(tmp_path / "results.json", "{}")
    plain = tmp_path / "plain.json"
    plain.write_text("{}")  # a file made by open() under the process's umask
    assert stat.S_IMODE(path.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)  # not mkstemp's 0600
    # a writer that makes its own private file (safetensors' save_file writes 0600)
    import torch
    from safetensors.torch import save_file

    weights = atomic_write(tmp_path / "model.safetensors", lambda tmp: save_file({"w": torch.zeros(2)}, tmp))
    assert stat.S_IMODE(weights.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)


def test_read_json_returns_missing_only_for_an_absent_file(tmp_path):
    path = tmp_path / "val.json"
    assert read_json(path, "val results", missing={}) == {}
    assert read_json(path, missing=None) is None
    with pytest.raises(FileNotFoundError, match="val results"):
        read_json(path, "val results")
    path.write_text('{"a": ')
    with pytest.raises(ValueError, match="corrupt"):
        read_json(path, "val results", missing={})  # a corrupt file is never taken for a missing one
    atomic_write_text(path, '{"a": 1}')
    assert read_json(path, missing={}) == {"a": 1}
